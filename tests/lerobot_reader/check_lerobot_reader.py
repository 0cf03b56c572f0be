"""Our LeRobot datasets read by LeRobot's own code: ``lerobot[dataset]==0.6.1`` in a Python 3.12 environment.

Run by that environment's interpreter (``make lerobot-check``, or ``.venv-lerobot/bin/python
tests/lerobot_reader/check_lerobot_reader.py``); it never imports this project. Its inputs are built in a temporary
folder by the main environment's CLIs (``--main-python``, default ``.venv/bin/python``), as a user would:

* ``vla_adapter lerobot-export --task button`` in the v3.0 layout and in the v2.1 layout (same seed: same frames);
* ``tacmamba train`` (a tiny encoder, seconds) and ``tacmamba data generate`` (one 100 Hz recording per episode),
  then ``vla_adapter lerobot-augment --replace`` of the v3.0 export with them (the export already holds the
  simulated tactile state; ``--replace`` swaps in the recordings' state, of the tiny encoder's width).

Then, with LeRobot 0.6.1 only:

* ``LeRobotDataset`` loads the v3.0 export and the augmented copy: feature names and dtypes as expected, every
  frame's tensor shape and dtype as meta/info.json declares, episode and frame counts, the values equal to the
  parquet columns (images: the PNG decoded, on [0, 1], channels first), every stats entry with
  min/max/mean/std/count and q01/q10/q50/q90/q99; the augmented copy has ``observation.tactile_state`` of the tiny
  encoder's width and ``observation.force``, every other column as in the export;
* a torch ``DataLoader`` iterates each dataset whole, through LeRobot's ``NormalizerProcessorStep`` with pi0.5's
  normalisation map (QUANTILES for state and action, identity for images) and with pi0's (MEAN_STD), over every
  feature ``lerobot-train``'s policy factory takes as an input (``dataset_to_policy_features``: all of them):
  normalised values finite, and for float features equal to 2 (x - q01) / (q99 - q01) - 1 (resp. (x - mean) / std)
  computed here from meta/stats.json;
* the v2.1 layout: LeRobot 0.6.1 reads only v3.0 (``LeRobotDataset`` refuses v2.1 with its
  BackwardCompatibilityError, asserted); its own reader of v2.1 datasets is the converter
  ``lerobot.scripts.convert_dataset_v21_to_v30`` (meta/*.jsonl, episodes_stats, one parquet per episode), which is
  run on a copy, and the converted dataset must load, normalise with QUANTILES and equal the v3.0 export frame for
  frame. (openpi's training pins a LeRobot git commit that reads v2.1 directly; it is not on PyPI.)

Exit 0 when every check passes, 1 when one fails (its message names the dataset, feature and values), 3 when the
environment is not usable (lerobot missing, the main environment's CLIs failing).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EPISODES = 3
TASK = "button"
EXPORT_TACTILE_WIDTH = 16   # lerobot-export's default encoder (seeded random init): d_model 16
TINY_D_MODEL = 8            # the encoder trained here for lerobot-augment
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
# The export's features and their info.json dtypes (the button task): what a LeRobot user gets.
EXPORT_DTYPES = {
    "observation.images.camera": "image",
    "observation.visual": "float32",
    "observation.state": "float32",
    "observation.tactile_state": "float32",
    "observation.tactile_valid": "float32",
    "observation.phase_segment": "int64",
    "action": "float32",
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
AUGMENT_DTYPES = {**EXPORT_DTYPES, "observation.force": "float32"}


class CheckFailed(Exception):
    """A check on a dataset read by LeRobot failed; the message names it."""


class EnvironmentProblem(Exception):
    """This environment cannot run the check (lerobot missing, a CLI of the main environment failing)."""


def check(cond: bool, msg: str) -> None:
    if not cond:
        raise CheckFailed(msg)


# -- inputs, built by the main environment's CLIs --------------------------------------------------------------
def run_cli(main_python: str, *args: str) -> None:
    cmd = [main_python, "-m", *args]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise EnvironmentProblem(f"{' '.join(cmd)} exited {r.returncode}: {(r.stderr or r.stdout).strip()[-2000:]}")


def build_inputs(main_python: str, work: Path) -> dict[str, Path]:
    import pyarrow.parquet as pq

    paths = {"v30": work / "export_v30", "v21": work / "export_v21", "train": work / "tiny_train",
             "recordings": work / "recordings", "augmented": work / "augmented"}
    run_cli(main_python, "vla_adapter", "lerobot-export", "--task", TASK, "--episodes", str(EPISODES),
            "--out", str(paths["v30"]), "--quiet")
    run_cli(main_python, "vla_adapter", "lerobot-export", "--task", TASK, "--episodes", str(EPISODES),
            "--format", "v2.1", "--out", str(paths["v21"]), "--quiet")
    run_cli(main_python, "tacmamba", "train", "--task", TASK, "--out", str(paths["train"]), "--quiet",
            "--stage1-steps", "1", "--short-steps", "1", "--readout-steps", "1", "--window", "500",
            "--episodes", "4", "--eval-episodes", "1", "--d-model", str(TINY_D_MODEL), "--n-layers", "1",
            "--d-state", "4")
    info = json.loads((paths["v30"] / "meta" / "info.json").read_text())
    episodes = pq.read_table(paths["v30"] / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    paths["recordings"].mkdir()
    for ep in episodes:
        # 100 Hz ticks covering the episode's frames with a margin (the recorder stopped after the robot)
        ticks = max(500, ep["length"] * 100 // info["fps"] + 20)
        run_cli(main_python, "tacmamba", "data", "generate", "--task", TASK, "--ticks", str(ticks), "--seed",
                str(ep["episode_index"]), "--out", str(paths["recordings"] / f"episode_{ep['episode_index']:06d}.npz"),
                "--quiet")
    run_cli(main_python, "vla_adapter", "lerobot-augment", "--dataset", str(paths["v30"]), "--recordings",
            str(paths["recordings"]), "--checkpoint", str(paths["train"] / "encoder.ckpt"), "--out",
            str(paths["augmented"]), "--replace", "--quiet")
    return paths


# -- LeRobot's reader ------------------------------------------------------------------------------------------
TORCH_DTYPES = {"float32": "torch.float32", "int64": "torch.int64", "bool": "torch.bool", "image": "torch.float32"}


def load(root: Path, name: str):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(f"local/{name}", root=root)


def parquet_frames(root: Path):
    """All data rows of a v3.0 dataset in index order, read with pyarrow (not LeRobot): the reference values."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.concat_tables([pq.read_table(f) for f in sorted((root / "data").glob("chunk-*/file-*.parquet"))])
    return table.sort_by("index")


def reference_value(table, key: str, row: int, spec: dict):
    """Frame `row` of column `key` as LeRobot should return it (numpy)."""
    import numpy as np
    from PIL import Image

    v = table.column(key)[row].as_py()
    if spec["dtype"] == "image":
        return np.asarray(Image.open(io.BytesIO(v["bytes"])).convert("RGB"), np.float32).transpose(2, 0, 1) / 255.0
    return np.asarray(v, dtype=np.dtype(spec["dtype"]))


def check_dataset(ds, root: Path, name: str, dtypes: dict[str, str], tactile_width: int) -> None:
    """Names, dtypes, shapes, counts, values against the parquet columns, and stats keys."""
    import numpy as np

    feats = ds.meta.features
    check(dict(sorted((k, v["dtype"]) for k, v in feats.items())) == dict(sorted(dtypes.items())),
          f"{name}: features {sorted((k, v['dtype']) for k, v in feats.items())}, expected {sorted(dtypes.items())}")
    check(ds.meta.info.codebase_version == "v3.0", f"{name}: codebase_version {ds.meta.info.codebase_version}")
    check(ds.num_episodes == EPISODES, f"{name}: {ds.num_episodes} episodes, expected {EPISODES}")
    check(feats["observation.tactile_state"]["shape"] in ([tactile_width], (tactile_width,)),
          f"{name}: observation.tactile_state shape {feats['observation.tactile_state']['shape']}, expected "
          f"[{tactile_width}]")
    table = parquet_frames(root)
    check(ds.num_frames == len(table) == ds.meta.info.total_frames,
          f"{name}: LeRobot sees {ds.num_frames} frames, the parquet files hold {len(table)}, info.json says "
          f"{ds.meta.info.total_frames}")
    tasks = set(ds.meta.tasks.index)
    check(len(tasks) == 1, f"{name}: tasks {sorted(tasks)}, expected the {TASK} task's one")
    seen_episodes = set()
    for i in range(ds.num_frames):
        item = ds[i]
        seen_episodes.add(int(item["episode_index"]))
        check(item.get("task") in tasks, f"{name}: frame {i} task {item.get('task')!r}, not one of {sorted(tasks)}")
        for key, spec in feats.items():
            check(key in item, f"{name}: frame {i} lacks {key}")
            t = item[key]
            shape = tuple(spec["shape"])
            want = (shape[2], shape[0], shape[1]) if spec["dtype"] == "image" else (() if shape == (1,) else shape)
            check(tuple(t.shape) == want, f"{name}: frame {i} {key} shape {tuple(t.shape)}, expected {want}")
            check(str(t.dtype) == TORCH_DTYPES[spec["dtype"]],
                  f"{name}: frame {i} {key} dtype {t.dtype}, expected {TORCH_DTYPES[spec['dtype']]}")
            ref = reference_value(table, key, i, spec).reshape(want)
            got = t.numpy()
            same = np.allclose(got, ref, atol=1e-6) if spec["dtype"] == "image" else np.array_equal(got, ref)
            check(same, f"{name}: frame {i} {key}: LeRobot read {got.ravel()[:6]}..., the parquet file holds "
                        f"{ref.ravel()[:6]}...")
    check(seen_episodes == set(range(EPISODES)), f"{name}: episodes seen {sorted(seen_episodes)}")
    for key, spec in feats.items():
        stats = ds.meta.stats.get(key)
        check(stats is not None, f"{name}: meta stats lack {key}")
        missing = [s for s in STAT_KEYS if s not in stats]
        check(not missing, f"{name}: stats of {key} lack {missing}")
        want = (3, 1, 1) if spec["dtype"] == "image" else tuple(spec["shape"])
        for s in STAT_KEYS:
            shape = (1,) if s == "count" else want
            check(tuple(np.shape(stats[s])) == shape, f"{name}: stats {key}/{s} shape {np.shape(stats[s])}, "
                                                      f"expected {shape}")
            check(np.all(np.isfinite(np.asarray(stats[s], np.float64))), f"{name}: stats {key}/{s} not finite")


def norm_maps():
    """pi0.5's and pi0's normalisation maps as LeRobot 0.6.1 defines them (their config defaults)."""
    from lerobot.configs import FeatureType
    from lerobot.policies.pi0.configuration_pi0 import PI0Config
    from lerobot.policies.pi05.configuration_pi05 import PI05Config

    out = {}
    for label, cfg in (("pi05", PI05Config), ("pi0", PI0Config)):
        default = cfg.__dataclass_fields__["normalization_mapping"].default_factory()
        out[label] = {FeatureType(k): v for k, v in default.items()}
    return out


def check_normaliser(ds, root: Path, name: str, batch_size: int = 16) -> None:
    """A DataLoader over the whole dataset through LeRobot's normaliser, pi0.5's map and pi0's."""
    import numpy as np
    import torch
    from lerobot.configs import FeatureType, NormalizationMode
    from lerobot.processor import NormalizerProcessorStep, PolicyProcessorPipeline
    from lerobot.processor.converters import batch_to_transition, transition_to_batch
    from lerobot.utils.feature_utils import dataset_to_policy_features

    raw_stats = json.loads((root / "meta" / "stats.json").read_text())
    features = dataset_to_policy_features(ds.meta.features)   # what make_policy takes as inputs and outputs
    tactile = features.get("observation.tactile_state")
    check(tactile is not None and tactile.type == FeatureType.STATE,
          f"{name}: observation.tactile_state is not a policy STATE feature: {tactile}")
    for label, norm_map in norm_maps().items():
        step = NormalizerProcessorStep.from_lerobot_dataset(ds, features, norm_map)
        pipe = PolicyProcessorPipeline(steps=[step], to_transition=batch_to_transition, to_output=transition_to_batch)
        frames = 0
        for batch in torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=0):
            raw = {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            try:
                out = pipe(batch)
            except (RuntimeError, ValueError, TypeError) as exc:
                raise CheckFailed(f"{name}: LeRobot's normaliser ({label} map) failed: {type(exc).__name__}: "
                                  f"{exc}") from None
            frames += len(raw["index"])
            for key, ft in features.items():
                mode = norm_map.get(ft.type, NormalizationMode.IDENTITY)
                got = out[key].double().numpy()
                check(np.all(np.isfinite(got)), f"{name}: {label} normalised {key} not finite")
                x = raw[key].double().numpy()
                if mode == NormalizationMode.IDENTITY:
                    check(np.array_equal(got, x), f"{name}: {label} changed {key} under IDENTITY")
                    continue
                if raw[key].dtype != torch.float32:
                    continue    # LeRobot casts the stats to an integer frame's dtype (truncated): finite is checked
                st = {s: np.asarray(raw_stats[key][s], np.float64) for s in STAT_KEYS}
                if mode == NormalizationMode.QUANTILES:
                    denom = np.where(st["q99"] - st["q01"] == 0, 1e-8, st["q99"] - st["q01"])
                    want = 2.0 * (x - st["q01"]) / denom - 1.0
                else:
                    want = (x - st["mean"]) / (st["std"] + 1e-8)
                check(np.allclose(got, want, rtol=1e-4, atol=1e-4),
                      f"{name}: {label} {mode.value} {key}: LeRobot gave {got.ravel()[:4]}, meta/stats.json gives "
                      f"{want.ravel()[:4]}")
        check(frames == ds.num_frames, f"{name}: the DataLoader gave {frames} frames, the dataset has {ds.num_frames}")


def check_augmented_matches_export(aug, export) -> None:
    """Every column of the export unchanged in the augmented copy; the tactile state taken from the recordings."""
    import numpy as np

    for i in range(export.num_frames):
        a, e = aug[i], export[i]
        for key in export.meta.features:
            if key == "observation.tactile_state":
                continue
            check(np.array_equal(a[key].numpy(), e[key].numpy()), f"augmented: frame {i} {key} differs from the export")
    h = np.stack([aug[i]["observation.tactile_state"].numpy() for i in range(aug.num_frames)])
    check(float(np.abs(h).max()) > 0, "augmented: observation.tactile_state is all zeros")


def check_v21(v21: Path, v30_ds, work: Path) -> None:
    """LeRobot 0.6.1 refuses v2.1 by name; its own v2.1 reader (the converter) reads ours; the result equals v3.0."""
    import numpy as np
    from lerobot.datasets.utils import BackwardCompatibilityError
    from lerobot.scripts.convert_dataset_v21_to_v30 import convert_dataset

    try:
        load(v21, "button_v21")
    except BackwardCompatibilityError:
        pass
    else:
        raise CheckFailed("LeRobot 0.6.1 loaded a v2.1 dataset directly; this check assumed it refuses them")
    copy = work / "converted" / "button_v21"
    shutil.copytree(v21, copy)
    convert_dataset("local/button_v21", root=copy, push_to_hub=False)
    ds = load(copy, "button_v21")
    check_dataset(ds, copy, "v2.1 converted", EXPORT_DTYPES, EXPORT_TACTILE_WIDTH)
    check_normaliser(ds, copy, "v2.1 converted")
    check(ds.num_frames == v30_ds.num_frames, f"v2.1 converted: {ds.num_frames} frames, v3.0 {v30_ds.num_frames}")
    for i in range(ds.num_frames):
        a, b = ds[i], v30_ds[i]
        for key in v30_ds.meta.features:
            check(np.array_equal(a[key].numpy(), b[key].numpy()), f"v2.1 converted: frame {i} {key} differs from v3.0")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--main-python", default=str(ROOT / ".venv" / "bin" / "python"),
                   help="the project's environment, whose CLIs build the inputs (default .venv/bin/python)")
    p.add_argument("--work", default=None, help="keep the inputs in this new folder (default: a temporary one)")
    args = p.parse_args(argv)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="lerobot_reader_") as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        # LeRobot and HF datasets cache under HF_HOME: keep it in the work folder, and never reach the hub
        os.environ.update(HF_HOME=str(work / "hf_home"), HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1",
                          OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        # torchcodec (LeRobot's video decoder) needs the system's FFmpeg libraries; without them LeRobot logs a long
        # traceback once per dataset and falls back to pyav. These datasets have no video features: keep it quiet.
        logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
        try:
            import lerobot
            import torch
        except ImportError as exc:
            print(f"error: this interpreter ({sys.executable}) has no lerobot: {exc} (make lerobot-env)",
                  file=sys.stderr)
            return 3
        torch.set_num_threads(1)
        try:
            work.mkdir(parents=True, exist_ok=bool(not args.work))
            paths = build_inputs(args.main_python, work)
            done = []
            v30 = load(paths["v30"], "button")
            check_dataset(v30, paths["v30"], "v3.0 export", EXPORT_DTYPES, EXPORT_TACTILE_WIDTH)
            check_normaliser(v30, paths["v30"], "v3.0 export")
            done.append("v3.0 export")
            aug = load(paths["augmented"], "button_tactile")
            check_dataset(aug, paths["augmented"], "augmented", AUGMENT_DTYPES, TINY_D_MODEL)
            check_normaliser(aug, paths["augmented"], "augmented")
            check_augmented_matches_export(aug, v30)
            done.append("lerobot-augment output")
            check_v21(paths["v21"], v30, work)
            done.append("v2.1 export (LeRobot's v2.1 -> v3.0 converter)")
        except EnvironmentProblem as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 3
        except CheckFailed as exc:
            print(f"FAILED: {exc}", file=sys.stderr)
            return 1
    print(f"lerobot {lerobot.__version__} (Python {sys.version.split()[0]}, torch {torch.__version__}) read "
          f"{'; '.join(done)}: features, shapes, dtypes, {EPISODES} episodes, values, quantile stats, a DataLoader "
          f"through NormalizerProcessorStep (pi0.5 QUANTILES, pi0 MEAN_STD) ok in {time.monotonic() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
