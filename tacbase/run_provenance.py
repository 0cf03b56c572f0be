"""What a measured number depends on besides its command: the code's git commit and the numeric stack it ran on.

Training is chaotic in floating point: the same recipe and seed, retrained from identical code on another day's
machine, gave another model (on the generalization benchmark, leave-switches-out per-tick accuracy moved by 5-6
points that way, in both directions; no version or CPU was recorded then to say which changed). A report that
states its commit, library versions and the CPU kernels torch chose says which runs can be compared bit for bit
and which only as draws of the same recipe.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

# a `git archive` copy, run outside the work tree, names the commit it was made from in this file
SNAPSHOT_FILE = "SNAPSHOT_OF_GIT_HEAD"
# the files whose edits change what training produces
RECIPE_FILES = ("tacmamba/train_config.py", "tacmamba/window_sampling.py", "tacmamba/stage1_training.py",
                "tacmamba/readout_training.py", "tacmamba/readout.py", "tactile_data")


def _git(root: Path, *args: str) -> str:
    try:
        p = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return p.stdout.strip() if p.returncode == 0 else ""


def run_provenance(root: Path, watched: tuple[str, ...] = RECIPE_FILES) -> dict:
    """{git_head, uncommitted_recipe_or_generator_files, run_in_snapshot, python, numpy, torch,
    torch_cpu_capability, machine} of a run of the checkout (or snapshot) at `root`."""
    root = Path(root)
    snapshot = root / SNAPSHOT_FILE
    head = _git(root, "rev-parse", "HEAD") or (snapshot.read_text().strip() if snapshot.is_file() else "")
    out = {"git_head": head,
           "uncommitted_recipe_or_generator_files": _git(root, "diff", "--name-only", "HEAD", "--",
                                                         *watched).splitlines(),
           "run_in_snapshot": snapshot.is_file(),
           "python": platform.python_version(), "machine": platform.machine()}
    for name in ("numpy", "torch"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    try:
        import torch  # which SIMD kernels torch picked on this CPU: they decide the float rounding
        out["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    except ImportError:
        out["torch_cpu_capability"] = None
    return out
