"""LeRobot's own reader on our datasets: runs check_lerobot_reader.py in the Python 3.12 environment with
``lerobot[dataset]==0.6.1`` (``make lerobot-env``), feeding it this environment's CLIs; skipped, naming the make
target, where that environment does not exist.

The check is a script run by another interpreter, not a test module, because LeRobot 0.6.1 needs Python >= 3.12 and
its own torch, while this suite runs in the project's 3.11 environment; ``LEROBOT_PYTHON`` points at another such
interpreter.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
CHECK = HERE / "check_lerobot_reader.py"
LEROBOT_ENV = ROOT / ".venv-lerobot"


def _lerobot_python() -> Path:
    return Path(os.environ.get("LEROBOT_PYTHON") or LEROBOT_ENV / "bin" / "python")


def test_lerobot_reads_export_v30_v21_and_augment_and_normalises_with_quantiles():
    py = _lerobot_python()
    if not py.exists():
        pytest.skip(f"LeRobot reader check skipped: no {py} (the Python 3.12 environment with "
                    "lerobot[dataset]==0.6.1; create it with `make lerobot-env`, or set LEROBOT_PYTHON)")
    probe = subprocess.run([str(py), "-c", "import lerobot"], capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        pytest.skip(f"LeRobot reader check skipped: {py} cannot import lerobot ({probe.stderr.strip()[-300:]}); "
                    "recreate it with `make lerobot-env`")
    r = subprocess.run([str(py), str(CHECK), "--main-python", sys.executable], capture_output=True, text=True,
                       timeout=900, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-6000:]}"
    last = r.stdout.strip().splitlines()[-1]
    assert "lerobot 0.6.1" in last and "v2.1 export" in last and "lerobot-augment output" in last, last
