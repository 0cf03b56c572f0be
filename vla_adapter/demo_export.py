"""Export simulated expert demonstrations as a LeRobot v3.0 (or v2.1) dataset with the tactile state as a feature.

One LeRobot frame per policy step (fps = sensor rate / ticks_per_step = 10 Hz):
``observation.images.camera`` (a 32 x 32 RGB frame drawn from the camera feature, a LeRobot image feature),
``observation.visual`` (the camera feature vector), ``observation.state`` (proprioception),
``observation.tactile_state`` (frozen encoder feature h_t at the decision tick),
``observation.tactile_valid`` (float32 1.0 / 0.0; 0.0 before the first force tick), ``observation.phase_segment``
(Stage-1 segmentation index, what Phase-Uniform Sampling draws from) and ``action``: by default a float32
one-hot vector over the task's actions (named), what pi0-family policies regress; ``action_format="id"`` keeps
the int64 action id.

tactile_valid is float32, not bool: LeRobot's training takes every ``observation.*`` feature as a policy input and
its normaliser (MEAN_STD for pi0, QUANTILES for pi0.5) casts the stats to the frame's dtype and subtracts, which
fails on bool tensors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim_tasks import TASK_TEXT, make_task, record_expert_demos
from sim_tasks.render import render_frames
from tacbase.atomic_output import check_output_dir, check_writable_dir, refuse_output_onto_inputs
from vla_adapter.demo_features import DemoFeatures, embed_demos
from vla_adapter.errors import LeRobotExportError
from vla_adapter.frozen_encoder import load_frozen_encoder
from vla_adapter.lerobot_export import EXPORT_COMMAND, Episode, ExportConfig, export_lerobot_v3, read_lerobot_v3
from vla_adapter.lerobot_v21 import export_lerobot_v21, read_lerobot_v21

SENSOR_RATE_HZ = 100
ACTION_FORMATS = ("vector", "id")
# v3.0: the current LeRobot layout; v2.1: the one openpi's pinned LeRobot reads
DATASET_FORMATS = {"v3.0": (export_lerobot_v3, read_lerobot_v3), "v2.1": (export_lerobot_v21, read_lerobot_v21)}


def action_frames(action_ids: np.ndarray, action_names: tuple[str, ...], action_format: str) -> np.ndarray:
    """(T,) int64 ids -> (T, n_actions) float32 one-hot ("vector") or the ids themselves ("id")."""
    if action_format == "id":
        return action_ids.astype(np.int64)
    if action_format != "vector":
        raise LeRobotExportError(f"action_format {action_format!r}: expected one of {ACTION_FORMATS}")
    return np.eye(len(action_names), dtype=np.float32)[action_ids]


def demo_episodes(task_name: str, features: DemoFeatures, action_names: tuple[str, ...],
                  action_format: str = "vector") -> list[Episode]:
    """One LeRobot episode per demonstration: the frames above, (steps_i, ...) arrays each."""
    d = features.demos
    names = {"action": list(action_names)} if action_format == "vector" else {}
    episodes = []
    for i in range(len(d.segments)):
        sl = d.rows(i)
        episodes.append(Episode(task=TASK_TEXT[task_name], frames={
            "observation.images.camera": render_frames(task_name, d.vis[sl]),
            "observation.visual": d.vis[sl],
            "observation.state": d.prop[sl],
            "observation.tactile_state": features.h[sl],
            "observation.tactile_valid": features.h_valid[sl].astype(np.float32),
            "observation.phase_segment": d.segments[i].astype(np.int64),
            "action": action_frames(d.action[sl], action_names, action_format),
        }, names=names))
    return episodes


def export_demos(task_name: str, n_episodes: int, out: str | Path, checkpoint: str | None = None,
                 seed: int = 0, overwrite: bool = False, action_format: str = "vector",
                 dataset_format: str = "v3.0") -> dict:
    """Record `n_episodes` expert demos, write them at `out` and read them back; returns a summary dict
    (root, episodes, frames, fps [Hz], features, encoder)."""
    if dataset_format not in DATASET_FORMATS:
        raise LeRobotExportError(f"dataset format {dataset_format!r}: expected one of {sorted(DATASET_FORMATS)}")
    if action_format not in ACTION_FORMATS:
        raise LeRobotExportError(f"action_format {action_format!r}: expected one of {ACTION_FORMATS}")
    inputs = [checkpoint] if checkpoint else []
    # every refusal the export would make at the end, made before recording and embedding
    refuse_output_onto_inputs([out], inputs)
    check_output_dir(out, EXPORT_COMMAND, overwrite=overwrite)
    check_writable_dir(out)
    task = make_task(task_name)
    encoder, enc_desc = load_frozen_encoder(checkpoint, seed)
    features = embed_demos(record_expert_demos(task, n_episodes, seed), encoder)
    fps = int(round(SENSOR_RATE_HZ / task.cfg.ticks_per_step))
    write, read = DATASET_FORMATS[dataset_format]
    root = write(out, demo_episodes(task_name, features, tuple(task.actions), action_format),
                             ExportConfig(fps=fps, robot_type=f"sim_{task_name}"), overwrite=overwrite,
                             inputs=inputs)
    back = read(root)
    if not np.array_equal(back.frames["observation.tactile_state"], features.h):
        raise RuntimeError(f"{root}: observation.tactile_state read back differs from what was written")
    return {"root": str(root), "episodes": n_episodes, "frames": int(back.info["total_frames"]), "fps": fps,
            "features": sorted(back.info["features"]), "encoder": enc_desc}
