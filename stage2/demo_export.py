"""Export Stage-2 expert demonstrations as a LeRobot v3.0 dataset with the tactile state as a feature.

One LeRobot frame per policy step (fps = sensor rate / ticks_per_step = 10 Hz):
``observation.visual`` (camera feature), ``observation.state`` (proprioception),
``observation.tactile_state`` (frozen encoder feature h_t at the decision tick),
``observation.tactile_valid`` (False before the first force tick), ``observation.phase_segment``
(Stage-1 segmentation index, what Phase-Uniform Sampling draws from) and ``action`` (expert action id).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stage2.bench import load_encoder, make_task, record_demos
from vla_adapter.lerobot_export import Episode, ExportConfig, export_lerobot_v3, read_lerobot_v3

TASK_TEXT = {"button": "press the three buttons in the order blue, pink, purple",
             "fries": "put exactly three french fries into the box, then stop"}


def export_demos(task_name: str, n_episodes: int, out: str | Path, checkpoint: str | None = None,
                 seed: int = 0, overwrite: bool = False) -> dict:
    """Record ``n_episodes`` expert demos, write them at ``out`` and read them back; returns a summary."""
    task = make_task(task_name)
    encoder, enc_desc = load_encoder(checkpoint, seed)
    demos = record_demos(task, encoder, n_episodes, seed)
    lengths = [len(s) for s in demos.segments]
    cuts = np.cumsum([0, *lengths])
    episodes = []
    for i in range(n_episodes):
        sl = slice(cuts[i], cuts[i + 1])
        episodes.append(Episode(
            task=TASK_TEXT[task_name],
            frames={
                "observation.visual": demos.vis[sl],
                "observation.state": demos.prop[sl],
                "observation.tactile_state": demos.h[sl],
                "observation.tactile_valid": demos.h_valid[sl],
                "observation.phase_segment": demos.segments[i].astype(np.int64),
                "action": demos.action[sl],
            },
        ))
    fps = int(round(100 / task.cfg.ticks_per_step))
    root = export_lerobot_v3(out, episodes, ExportConfig(fps=fps, robot_type=f"sim_{task_name}"), overwrite=overwrite)
    back = read_lerobot_v3(root)
    if not np.array_equal(back.frames["observation.tactile_state"], demos.h):
        raise RuntimeError(f"{root}: tactile_state read back differs from what was written")
    return {"root": str(root), "episodes": n_episodes, "frames": int(back.info["total_frames"]), "fps": fps,
            "features": sorted(back.info["features"]), "encoder": enc_desc}
