"""``python -m vla_adapter``, driven in-process: lerobot-export, the demo's run length in 100 Hz ticks, the
demo's JSON (null where nothing was measured, never NaN), and the moved stage2-bench."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tacbase.atomic_output import read_manifest
from tacwire import StateFrame, encode_frame
from vla_adapter.cli import _policy_steps, build_parser, main
from vla_adapter.lerobot_export import read_lerobot_v3


def _strict_json(path):
    def refuse(name):
        raise AssertionError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_lerobot_export_writes_a_dataset_and_replaces_only_its_own(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["lerobot-export", "--task", "button", "--episodes", "2", "--out", str(out)]) == 0
    assert "2 episodes" in capsys.readouterr().out
    back = read_lerobot_v3(out)
    assert back.info["fps"] == 10 and back.info["total_episodes"] == 2
    assert back.info["features"]["observation.tactile_state"]["shape"] == [16]
    assert not back.frames["observation.tactile_valid"][0]  # no force seen before the first decision
    # float, not bool: LeRobot's normaliser (pi0 / pi0.5) subtracts its stats from every observation.* input
    assert back.info["features"]["observation.tactile_valid"]["dtype"] == "float32"
    assert set(np.unique(back.frames["observation.tactile_valid"])) == {0.0, 1.0}
    action = back.info["features"]["action"]
    assert action["dtype"] == "float32" and action["shape"] == [6] and action["names"][3] == "press"
    assert np.all(back.frames["action"].sum(1) == 1)  # one-hot over the six button actions
    camera = back.info["features"]["observation.images.camera"]
    assert camera["dtype"] == "image" and camera["shape"] == [32, 32, 3]
    from sim_tasks.render import render_frames

    np.testing.assert_array_equal(back.frames["observation.images.camera"],
                                  render_frames("button", back.frames["observation.visual"]))
    assert read_manifest(out)["command"] == "vla_adapter lerobot-export"
    # a second run needs --overwrite (exit 3, dataset intact), then replaces the dataset whole
    assert main(["lerobot-export", "--episodes", "2", "--out", str(out)]) == 3
    assert "--overwrite" in capsys.readouterr().err
    assert main(["lerobot-export", "--episodes", "3", "--out", str(out), "--overwrite", "--action-format", "id"]) == 0
    back = read_lerobot_v3(out)
    assert back.info["total_episodes"] == 3 and back.info["features"]["action"]["dtype"] == "int64"


def test_lerobot_export_v21_for_openpi(tmp_path, capsys):
    from vla_adapter.lerobot_v21 import read_lerobot_v21

    out = tmp_path / "ds21"
    assert main(["lerobot-export", "--task", "fries", "--episodes", "2", "--out", str(out), "--format", "v2.1"]) == 0
    assert "LeRobot v2.1 dataset" in capsys.readouterr().out
    back = read_lerobot_v21(out)
    assert back.info["fps"] == 10 and back.info["features"]["action"]["shape"] == [5]


def test_lerobot_export_refuses_a_foreign_directory(tmp_path, capsys):
    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("keep me")
    assert main(["lerobot-export", "--episodes", "1", "--out", str(home), "--overwrite"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: --out") and err.count("\n") == 1
    assert [p.name for p in home.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("argv, steps", [
    ([], 5),                                   # the default run: 5 policy steps at 1 Hz
    (["--ticks", "500"], 5),                   # the same run counted in 100 Hz ticks
    (["--policy-steps", "3"], 3),
    (["--ticks", "100", "--period", "0.5"], 2),
])
def test_demo_ticks_are_100hz_ticks(argv, steps):
    args = build_parser().parse_args(["demo", "--out", "x", *argv])
    assert _policy_steps(args) == steps


def test_demo_bad_lengths(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--ticks", "250"]) == 3     # not whole policy steps
    assert "multiple of the 100 device ticks" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--ticks", "500", "--policy-steps", "5"]) == 2
    assert main(["demo", "--ticks", "500"]) == 2                              # --out is required
    assert main(["demo", "--out", str(tmp_path), "--period", "nan"]) == 2
    assert list(tmp_path.iterdir()) == []


def test_demo_replaying_a_recording_writes_strict_json(tmp_path, capsys):
    frames = [StateFrame(s, 10_000 * s, 3, (np.arange(16) * s).astype(np.int16), frac_bits=12) for s in range(50)]
    wire = tmp_path / "states.tacwire"
    wire.write_bytes(b"".join(encode_frame(f) for f in frames))
    out = tmp_path / "host"
    argv = ["demo", "--wire", str(wire), "--out", str(out), "--policy-steps", "2", "--period", "0.2",
            "--replug-before-step", "-1", "--policy-compute-ms", "0", "--width", "64", "--quiet"]
    assert main(argv) == 0
    assert capsys.readouterr().out == ""
    data = _strict_json(out / "closed_loop.json")
    assert data["feature_dim"] == 16 and data["token_shape"] == [1, 64]
    assert data["config"]["n_policy_steps"] == data["config"]["n_ticks"] == 2
    # a replayed recording steps no encoder on the host: null, not NaN
    assert data["device"]["encoder_step_ms_p50"] is None and data["device"]["encoder_step_ms_max"] is None
    assert all(t["valid"] and t["sample_to_token_ms"] > 0 for t in data["consumer_ticks"])


def test_demo_refuses_to_write_over_its_input(tmp_path):
    wire = tmp_path / "closed_loop.json"
    wire.write_bytes(b"\x00")
    assert main(["demo", "--wire", str(wire), "--out", str(tmp_path)]) == 3
    assert wire.read_bytes() == b"\x00"


def test_demo_refuses_an_unwritable_out_before_running(capsys):
    assert main(["demo", "--out", "/proc/no/such/dir"]) == 3
    assert capsys.readouterr().err.startswith("error: --out /proc/no/such/dir: cannot write in /proc")


def test_stage2_bench_names_its_new_command(capsys):
    assert main(["stage2-bench", "--task", "fries", "--steps", "100"]) == 2
    err = capsys.readouterr().err
    assert err == "error: stage2-bench moved to the Stage-2 package; run: python -m stage2 bench --task fries " \
                  "--steps 100 --out reports\n"


def test_python_m_vla_adapter_smoke():
    r = subprocess.run([sys.executable, "-m", "vla_adapter", "lerobot-export", "--episodes", "0", "--out", "x"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--episodes: 0 is outside" in r.stderr
