"""The observations the host sends carry every key openpi's robot input transforms read (fixture:
openpi_input_keys.json, with its source), and the tactile keys merge in without a clash."""

import json
from pathlib import Path

import numpy as np
import pytest

from vla_adapter.openpi_adapter import TACTILE_KEYS
from vla_adapter.openpi_observations import OBSERVATIONS, droid_observation

EXPECTED = json.loads((Path(__file__).with_name("openpi_input_keys.json")).read_text())


def _lookup(obs: dict, key: str):
    value = obs
    for part in key.split("/") if key.startswith("images/") else [key]:
        value = value[part]
    return value


@pytest.mark.parametrize("robot", ["droid", "libero", "aloha"])
def test_observation_has_every_key_the_transform_reads(robot):
    obs = OBSERVATIONS[robot]("press the buttons")
    for key, spec in EXPECTED[robot]["keys"].items():
        value = _lookup(obs, key)
        if spec.get("type") == "str":
            assert isinstance(value, str), key
            continue
        value = np.asarray(value)
        assert list(value.shape) == spec["shape"], key
        if "dtype" in spec:
            assert value.dtype == np.dtype(spec["dtype"]), key
    assert not set(obs) & set(TACTILE_KEYS)


def test_demo_observation_is_droid_complete():
    from vla_adapter import closed_loop_demo

    obs = droid_observation(closed_loop_demo.PROMPT)
    assert set(EXPECTED["droid"]["keys"]) <= set(obs)


def test_wrong_state_shape_is_named():
    with pytest.raises(ValueError, match=r"DROID joint_position: shape \(6,\), expected \(7,\)"):
        droid_observation("x", joint_position_rad=np.zeros(6))
