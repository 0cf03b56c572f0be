"""The openpi-client websocket path against a localhost policy-server stand-in."""

import numpy as np
import pytest
import torch

from tacwire import StateFrame
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_adapter import (
    TACTILE_KEYS,
    TACTILE_MASK_KEY,
    TACTILE_STATE_KEY,
    TACTILE_TOKEN_KEY,
    TactileOpenpiClient,
)
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy
from vla_adapter.projector import ProjectorConfig, TactileProjector


def _droid_like_obs():
    return {
        "observation/exterior_image_1_left": np.zeros((224, 224, 3), np.uint8),
        "observation/joint_position": np.zeros(7),
        "observation/gripper_position": np.zeros(1),
        "prompt": "press the buttons blue, pink, purple",
    }


def test_tactile_keys_cross_the_websocket_intact():
    torch.manual_seed(0)
    proj = TactileProjector(ProjectorConfig(state_dim=32, hidden_dim=64))
    mb = StateMailbox(MailboxConfig(staleness_limit_s=10.0))
    policy = TactileEchoPolicy()
    with PolicyServerStandIn(policy, metadata={"tactile_keys": list(TACTILE_KEYS)}) as server:
        client = TactileOpenpiClient("127.0.0.1", server.port, mb, proj, state_dim=32)
        try:
            assert client.server_metadata() == {"tactile_keys": list(TACTILE_KEYS)}
            # no state yet: mask False, zero token, still the documented keys and shapes
            act, tac = client.infer(_droid_like_obs())
            assert act["actions"].shape == (10, 8)
            assert act["tactile_mask"].tolist() == [[False]] * 10 and act["tactile_token_sum"] == 0.0
            mb.publish(StateFrame.from_float(41, 123, 1, np.linspace(-1, 1, 32)))
            act, tac = client.infer(_droid_like_obs())
        finally:
            client.close()
    seen = policy.seen[-1]
    for k in TACTILE_KEYS:
        assert k in seen and k in act["received_keys"]
    assert act["tactile_seq"] == 41 and act["tactile_mask"].tolist() == [[True]] * 10
    assert seen[TACTILE_TOKEN_KEY].shape == (1, 2048) and seen[TACTILE_TOKEN_KEY].dtype == np.float32
    np.testing.assert_array_equal(seen[TACTILE_TOKEN_KEY], tac.entries[TACTILE_TOKEN_KEY])
    np.testing.assert_array_equal(seen[TACTILE_STATE_KEY], np.linspace(-1, 1, 32).astype(np.float16))
    assert seen[TACTILE_MASK_KEY].dtype == np.bool_
    assert "server_timing" in act


def test_standin_refuses_non_loopback_host():
    with pytest.raises(ValueError, match="loopback"):
        PolicyServerStandIn(TactileEchoPolicy(), host="0.0.0.0")
