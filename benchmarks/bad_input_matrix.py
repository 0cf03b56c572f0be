"""Bad-input matrix: malformed files and hostile arguments against every ``python -m`` entry point.

Each case runs as a real child process (``python -m <package> ...``) in its own scratch directory, under a
wall-clock limit and an address-space limit, and is scored on what a careless or hostile user would notice:

- ``exit_code``: bad input must not exit 0 (a *silent success*), and must not be killed by the limits;
- ``stderr_first_line``: the one-line message (``error: ...``) -- a Python traceback anywhere in stderr counts;
- ``inputs_changed``: every file in the case's directory is hashed before and after; a changed or deleted file
  (an input, or the output of an earlier run the case planted) is data lost.

Writes ``reports/bad_input.json`` (``--out`` to change) and a markdown table beside it. Usage::

    python benchmarks/bad_input_matrix.py [--out reports/bad_input.json] [--only SUBSTRING] [--quiet]

The fixtures (a fresh checkpoint, its firmware image, a valid recording) are made once with the toolkit's own
commands before the cases run.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tacbase.atomic_output import atomic_write_json, atomic_write_text  # noqa: E402
from tacbase.markdown_table import markdown_table  # noqa: E402
from tacbase.progress import progress  # noqa: E402

CASE_SECONDS = 60.0  # hard kill; the target is 10 s per case, reported, not enforced
MEMORY_BYTES = 6 << 30  # address-space cap: an unbounded allocation fails here instead of swapping the machine


@dataclass(frozen=True)
class Case:
    """One hostile invocation: `args` after ``python -m``; `setup(dir)` plants its files; {dir}/{fx} expand."""

    name: str
    args: tuple[str, ...]
    setup: object = None
    expect_exit: tuple[int, ...] = (1, 2, 3)
    notes: str = ""


@dataclass
class Fixtures:
    root: Path
    ckpt: Path = field(init=False)
    image: Path = field(init=False)
    recording: Path = field(init=False)
    recordings: Path = field(init=False)  # a valid recording folder (2 labelled + 1 unlabelled) for train --data

    def __post_init__(self):
        self.ckpt = self.root / "encoder" / "encoder_init.ckpt"
        self.image = self.root / "export" / "tacmamba.fwimg"
        self.recording = self.root / "good.npz"
        self.recordings = self.root / "recs"


def _run(args, cwd, timeout=CASE_SECONDS):
    def limits():
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))

    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True,
                           timeout=timeout, preexec_fn=limits, env=env, stdin=subprocess.DEVNULL)
        return r.returncode, r.stderr, time.perf_counter() - t0
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        return None, err + f"\n[killed after {timeout:.0f} s]", time.perf_counter() - t0


def make_fixtures(root: Path) -> Fixtures:
    root.mkdir(parents=True, exist_ok=True)
    fx = Fixtures(root)
    steps = [
        ("tacmamba", "demo", "--seconds", "1", "--out", str(root / "encoder")),
        ("encoder_export", "--checkpoint", str(fx.ckpt), "--out", str(root / "export"), "--ticks", "500",
         "--calib-streams", "2", "--calib-ticks", "600", "--eval-episodes", "1", "--eval-ticks", "500"),
        ("tacmamba", "data", "generate", "--episodes", "3", "--labelled", "2", "--ticks", "600", "--out",
         str(fx.recordings)),
    ]
    for args in steps:
        code, err, _ = _run(args, root, timeout=900)
        if code != 0:
            raise SystemExit(f"fixture step failed: python -m {' '.join(args)}\n{err[-2000:]}")
    t = np.arange(500) / 100.0
    np.savez(fx.recording, t_s=t, force_N=np.sin(t).astype(np.float32))
    return fx


# ---- file planters: each writes the malformed input a case reads ----------------------------------------------

def _npz(name, **arrays):
    def plant(d: Path, fx: Fixtures):
        np.savez(d / name, **arrays)
    return plant


def _text(name, text):
    def plant(d: Path, fx: Fixtures):
        (d / name).write_text(text)
    return plant


def _bytes(name, data):
    def plant(d: Path, fx: Fixtures):
        (d / name).write_bytes(data)
    return plant


def _truncated_copy(name, source_attr, keep_fraction=0.5):
    def plant(d: Path, fx: Fixtures):
        data = getattr(fx, source_attr).read_bytes()
        (d / name).write_bytes(data[: int(len(data) * keep_fraction)])
    return plant


def _flipped_copy(name, source_attr, offset_fraction=0.6):
    def plant(d: Path, fx: Fixtures):
        data = bytearray(getattr(fx, source_attr).read_bytes())
        i = int(len(data) * offset_fraction)
        data[i] ^= 0x40
        (d / name).write_bytes(bytes(data))
    return plant


def _copy(name, source_attr):
    def plant(d: Path, fx: Fixtures):
        shutil.copy(getattr(fx, source_attr), d / name)
    return plant


def _huge_header_npz(name):
    """An NPZ whose force_N member claims 1e12 float32 elements (4 TB) but holds a few bytes."""
    def plant(d: Path, fx: Fixtures):
        header = np.lib.format.header_data_from_array_1_0(np.zeros(1, np.float32))
        header["shape"] = (10 ** 12,)
        import io
        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, header)
        buf.write(b"\0" * 64)
        with zipfile.ZipFile(d / name, "w") as z:
            z.writestr("force_N.npy", buf.getvalue())
            tb = io.BytesIO()
            np.save(tb, np.arange(5) / 100.0)
            z.writestr("t_s.npy", tb.getvalue())
    return plant


def _pickle_npz(name):
    def plant(d: Path, fx: Fixtures):
        np.savez(d / name, t_s=np.arange(10) / 100.0, force_N=np.array([{"evil": 1}] * 10, dtype=object))
    return plant


def _user_dir(name):
    """A directory holding a user's own files, which no toolkit command wrote: it must never be emptied."""
    def plant(d: Path, fx: Fixtures):
        (d / name).mkdir()
        (d / name / "my_thesis.tex").write_text("months of work\n")
    return plant


def _both(*planters):
    def plant(d: Path, fx: Fixtures):
        for p in planters:
            p(d, fx)
    return plant


def _recording_folder(name, extra=None):
    """{dir}/name: a copy of the valid recording folder, plus one bad recording planted by `extra(folder)`."""
    def plant(d: Path, fx: Fixtures):
        shutil.copytree(fx.recordings, d / name)
        if extra is not None:
            extra(d / name)
    return plant


def _nan_episode(folder: Path):
    with np.load(folder / "episode_000000.npz") as z:
        arrays = dict(z)
    arrays["force_N"] = arrays["force_N"].astype(np.float64)
    arrays["force_N"][5] = np.nan
    np.savez(folder / "episode_000000.npz", **arrays)


def _rec_csv(rows):
    return "t_s,force_N\n" + "".join(f"{t},{f}\n" for t, f in rows)


T = np.arange(200) / 100.0
# train --data at the smallest sizes that pass TrainConfig's own checks, so each case reaches the check it names
# (and a missing check shows up as a 4-s run exiting 0, not as a batch-size refusal)
TRAIN_DATA_SMALL = ("--stage1-steps", "1", "--short-steps", "1", "--readout-steps", "1", "--episodes", "8",
                    "--window", "600", "--eval-episodes", "1")


def cases() -> list[Case]:
    recording_cases = [
        ("nan force", _npz("r.npz", t_s=T, force_N=np.where(np.arange(200) == 50, np.nan, 1.0))),
        ("float32 overflow", _npz("r.npz", t_s=T, force_N=np.full(200, 1e300))),
        ("complex force", _npz("r.npz", t_s=T, force_N=np.ones(200) * (1 + 1j))),
        ("time backwards", _npz("r.npz", t_s=T[::-1].copy(), force_N=np.ones(200))),
        ("duplicate timestamps", _npz("r.npz", t_s=np.repeat(T[:100], 2), force_N=np.ones(200))),
        ("1000 s gap", _npz("r.npz", t_s=np.concatenate([T[:100], T[100:] + 1000]), force_N=np.ones(200))),
        ("timing jitter 1-19 ms", _npz("r.npz", t_s=np.cumsum(np.tile([0.001, 0.019], 100)), force_N=np.ones(200))),
        ("zero channels", _npz("r.npz", t_s=T, force_N=np.ones((200, 0)))),
        ("negative labels", _npz("r.npz", t_s=T, force_N=np.ones(200), label_count=-np.ones(200, np.int64))),
        ("1e30 labels", _npz("r.npz", t_s=T, force_N=np.ones(200), label_count=np.full(200, 1e30))),
        ("sample_rate_hz wrong shape", _npz("r.npz", t_s=T, force_N=np.ones(200), sample_rate_hz=np.ones(3))),
        ("5 samples over 2e5 s", _npz("r.npz", t_s=np.linspace(0, 2e5, 5), force_N=np.ones(5))),
        ("npz claims 1e12 elements", _huge_header_npz("r.npz")),
        ("pickle-bearing npz", _pickle_npz("r.npz")),
        ("npy renamed npz", None),
        ("truncated npz", _truncated_copy("r.npz", "recording")),
        ("bit-flipped npz", _flipped_copy("r.npz", "recording")),
        ("empty file", _bytes("r.npz", b"")),
        ("binary junk", _bytes("r.npz", os.urandom(4096))),
    ]
    out = []
    for label, plant in recording_cases:
        if label == "npy renamed npz":
            def plant(d, fx):
                np.save(d / "r.npy", np.ones(10))
                os.replace(d / "r.npy", d / "r.npz")
        out.append(Case(f"data check: {label}", ("tacmamba", "data", "check", "{dir}/r.npz"), plant))
    csv_cases = [
        ("csv header only", "t_s,force_N\n"),
        ("csv 200 kB field", "t_s,force_N\n0.0," + "1" * 200_000 + "\n"),
        ("csv text in force", _rec_csv([(0.0, 1.0), (0.01, "abc")])),
        ("csv time backwards", _rec_csv([(0.02, 1.0), (0.01, 1.0), (0.0, 1.0)])),
    ]
    out += [Case(f"data check: {label}", ("tacmamba", "data", "check", "{dir}/r.csv"), _text("r.csv", text))
            for label, text in csv_cases]

    out += [
        # outputs that would destroy inputs or earlier runs
        Case("eval: predictions onto the recording", ("tacmamba", "eval", "--checkpoint", "{fx.ckpt}",
             "--data", "{dir}/r.npz", "--predictions", "{dir}/r.npz"), _copy("r.npz", "recording")),
        Case("train: --out over a user's directory", ("tacmamba", "train", "--task", "button", "--out",
             "{dir}/mine", "--stage1-steps", "1", "--short-steps", "1", "--readout-steps", "1", "--episodes", "2",
             "--window", "600", "--eval-episodes", "1"), _user_dir("mine")),
        Case("lerobot-export: --overwrite over a user's directory", ("vla_adapter", "lerobot-export", "--task",
             "button", "--episodes", "1", "--out", "{dir}/mine", "--overwrite"), _user_dir("mine")),
        Case("encoder_export: --out is the checkpoint", ("encoder_export", "--checkpoint", "{dir}/e.ckpt",
             "--out", "{dir}/e.ckpt"), _copy("e.ckpt", "ckpt")),
        Case("fingertip_cad build: --out onto a file", ("fingertip_cad", "build", "--out", "{dir}/f.txt"),
             _text("f.txt", "not a directory\n")),
        Case("fingertip_cad build: --out under /proc", ("fingertip_cad", "build", "--out", "/proc/tacmamba_out")),
        Case("firmware_sim run: --out over a user's directory", ("firmware_sim", "run", "--image", "{fx.image}",
             "--out", "{dir}/mine", "--ticks", "10", "--no-emulator"), _user_dir("mine")),
        # unbounded resources
        Case("train: window 1e9", ("tacmamba", "train", "--task", "button", "--out", "{dir}/run",
             "--window", "1000000000")),
        Case("firmware_sim run: 1e9 ticks", ("firmware_sim", "run", "--image", "{fx.image}", "--out", "{dir}/fw",
             "--ticks", "1000000000", "--no-emulator")),
        Case("firmware_sim budget: d_model 100000", ("firmware_sim", "budget", "--d-models", "100000",
             "--n-layers", "1", "--out", "{dir}/budget", "--no-emulator")),
        Case("info: n_layers 1e7", ("tacmamba", "info", "--config", "{dir}/c.json"),
             _text("c.json", '{"n_layers": 10000000}')),
        Case("demo: 0 seconds", ("tacmamba", "demo", "--seconds", "0")),
        Case("demo: NaN seconds", ("tacmamba", "demo", "--seconds", "nan")),
        # malformed checkpoints and images
        Case("eval: truncated checkpoint", ("tacmamba", "eval", "--checkpoint", "{dir}/e.ckpt", "--data",
             "{fx.recording}"), _truncated_copy("e.ckpt", "ckpt")),
        Case("eval: bit-flipped checkpoint", ("tacmamba", "eval", "--checkpoint", "{dir}/e.ckpt", "--data",
             "{fx.recording}"), _flipped_copy("e.ckpt", "ckpt")),
        Case("eval: junk checkpoint", ("tacmamba", "eval", "--checkpoint", "{dir}/e.ckpt", "--data",
             "{fx.recording}"), _bytes("e.ckpt", b"TACMCKPT" + os.urandom(200))),
        Case("export: junk checkpoint", ("encoder_export", "--checkpoint", "{dir}/e.ckpt", "--out", "{dir}/x"),
             _bytes("e.ckpt", os.urandom(300))),
        Case("verify-image: truncated image", ("encoder_export", "--verify-image", "{dir}/i.fwimg"),
             _truncated_copy("i.fwimg", "image")),
        Case("verify-image: bit-flipped image", ("encoder_export", "--verify-image", "{dir}/i.fwimg"),
             _flipped_copy("i.fwimg", "image")),
        Case("firmware_sim run: --weights unknown", ("firmware_sim", "run", "--image", "{fx.image}", "--weights",
             "ccm", "--out", "{dir}/fw", "--no-emulator", "--ticks", "10"), expect_exit=(2, 3)),
        Case("firmware_sim run: truncated image", ("firmware_sim", "run", "--image", "{dir}/i.fwimg", "--out",
             "{dir}/fw", "--no-emulator", "--ticks", "10"), _truncated_copy("i.fwimg", "image")),
        Case("firmware_sim run: 2-channel recording on a 1-channel image", ("firmware_sim", "run", "--image",
             "{fx.image}", "--input", "{dir}/r.npz", "--out", "{dir}/fw", "--no-emulator", "--ticks", "10"),
             _npz("r.npz", t_s=T, force_N=np.ones((200, 2)))),
        # CAD and FEM inputs
        Case("fingertip_cad build: non-integer count", ("fingertip_cad", "build", "--config", "{dir}/d.toml",
             "--out", "{dir}/cad"), _text("d.toml", "[body]\ntip_segments = 2.5\n"),
             notes="a count field given as a float"),
        Case("fingertip_cad build: unknown preset", ("fingertip_cad", "build", "--gripper", "nope", "--out",
             "{dir}/cad")),
        Case("fem report: missing CAD dir", ("fem", "report", "--cad", "{dir}/nope", "--out", "{dir}/fem")),
        Case("fem report: CAD dir without summary", ("fem", "report", "--cad", "{dir}/cad", "--out", "{dir}/fem"),
             _both(lambda d, fx: (d / "cad").mkdir())),
        Case("fem report: negative edge length", ("fem", "report", "--out", "{dir}/fem", "--edge-length-mm", "-1")),
        # host side
        Case("vla_adapter demo: junk wire file", ("vla_adapter", "demo", "--wire", "{dir}/w.tacwire", "--out",
             "{dir}/host"), _bytes("w.tacwire", os.urandom(2048))),
        Case("vla_adapter lerobot-export: 0 episodes", ("vla_adapter", "lerobot-export", "--task", "button",
             "--episodes", "0", "--out", "{dir}/ds")),
        Case("lerobot-augment: dataset missing", ("vla_adapter", "lerobot-augment", "--dataset", "{dir}/nope",
             "--recordings", "{dir}/recs", "--checkpoint", "{fx.ckpt}", "--out", "{dir}/ds2"),
             lambda d, fx: (d / "recs").mkdir()),
        Case("monitor: replay file missing", ("vla_adapter", "monitor", "--replay", "{dir}/nope.npz",
             "--http-port", "0")),
        Case("serve: port does not exist", ("vla_adapter", "serve", "--port", "{dir}/no_such_tty",
             "--policy-host", "127.0.0.1", "--policy-port", "1", "--steps", "1", "--connect-timeout", "2"),
             notes="--connect-timeout 2: by default serve waits 10 s for a device that is still enumerating"),
        # recorder, embedding, summaries and benchmarks
        Case("record: port does not exist", ("tacmamba", "record", "--port", "{dir}/no_such_tty", "--out",
             "{dir}/rec", "--seconds", "1", "--reconnect-timeout", "0")),
        Case("embed: junk checkpoint", ("tacmamba", "embed", "--checkpoint", "{dir}/e.ckpt", "--data",
             "{fx.recording}", "--out", "{dir}/emb"), _bytes("e.ckpt", os.urandom(300))),
        Case("embed: output onto the recording folder", ("tacmamba", "embed", "--checkpoint", "{fx.ckpt}", "--data",
             "{dir}/recs", "--out", "{dir}/recs"),
             lambda d, fx: ((d / "recs").mkdir(), shutil.copy(fx.recording, d / "recs" / "a.npz"))),
        Case("data summary: a folder with a junk file", ("tacmamba", "data", "summary", "{dir}/recs", "--plot",
             "{dir}/p.png"), lambda d, fx: ((d / "recs").mkdir(), (d / "recs" / "a.npz").write_bytes(b"junk"))),
        Case("bench-generalization: --out over a user's directory", ("tacmamba", "bench-generalization", "--out",
             "{dir}/mine", "--quick"), _user_dir("mine")),
        Case("fem sweep: unknown parameter", ("fem", "sweep", "--grid", "{dir}/g.toml", "--out", "{dir}/sw"),
             _text("g.toml", "[cad.body]\nno_such_field_mm = [1.0, 2.0]\n")),
        Case("fem sweep: empty grid", ("fem", "sweep", "--grid", "{dir}/g.toml", "--out", "{dir}/sw"),
             _text("g.toml", "")),
        Case("fem sweep: a million points", ("fem", "sweep", "--grid", "{dir}/g.toml", "--out", "{dir}/sw"),
             _text("g.toml", "[cad.body]\npad_thickness_mm = [" + ", ".join(f"{3 + i * 1e-4:.4f}" for i in range(1000))
                   + "]\ncolumn_top_diameter_mm = [" + ", ".join(f"{5 + i * 1e-4:.4f}" for i in range(1000)) + "]\n")),
        Case("firmware_sim project: unknown board", ("firmware_sim", "project", "--image", "{fx.image}", "--board",
             "nope", "--out", "{dir}/proj")),
        Case("firmware_sim hil: recording at 50 Hz", ("firmware_sim", "hil", "--image", "{fx.image}", "--recording",
             "{dir}/r.npz", "--out", "{dir}/hil"), _npz("r.npz", t_s=np.arange(100) / 50.0, force_N=np.ones(100))),
        Case("stage2 bench: malformed steps", ("stage2", "bench", "--task", "button", "--steps", "abc", "--out",
             "{dir}/s2")),
        # train --data, data generate --episodes, bench-accuracy --leave-switches-out, fem envelope_rel,
        # stage2 --policy-hz: each must refuse with exit 2 (usage) or 3 (bad input)
        Case("train --data: empty folder", ("tacmamba", "train", "--data", "{dir}/recs", "--out", "{dir}/run",
             *TRAIN_DATA_SMALL), lambda d, fx: (d / "recs").mkdir(), expect_exit=(2, 3)),
        Case("train --data: a NaN recording", ("tacmamba", "train", "--data", "{dir}/recs", "--out", "{dir}/run",
             *TRAIN_DATA_SMALL), _recording_folder("recs", _nan_episode), expect_exit=(2, 3)),
        Case("train --data: a header-only CSV", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/run", *TRAIN_DATA_SMALL),
             _recording_folder("recs", lambda f: (f / "x.csv").write_text("t_s,force_N\n")), expect_exit=(2, 3)),
        Case("train --data: a pickle-bearing npz", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/run", *TRAIN_DATA_SMALL), _both(_recording_folder("recs"), _pickle_npz("recs/evil.npz")),
             expect_exit=(2, 3)),
        Case("train --data: --init of a checkpoint with another d_model", ("tacmamba", "train", "--data",
             "{dir}/recs", "--out", "{dir}/run", "--init", "{fx.ckpt}", "--d-model", "8", *TRAIN_DATA_SMALL),
             _recording_folder("recs"), expect_exit=(2, 3), notes="the fixture checkpoint has d_model 16"),
        Case("train --data: --init of a missing file", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/run", "--init", "{dir}/nope.ckpt", *TRAIN_DATA_SMALL), _recording_folder("recs"),
             expect_exit=(2, 3)),
        Case("train --data: --init of a recording", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/run", "--init", "{dir}/recs/episode_000000.npz", *TRAIN_DATA_SMALL), _recording_folder("recs"),
             expect_exit=(2, 3)),
        Case("train --data: --val-fraction 1.5", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/run", "--val-fraction", "1.5", *TRAIN_DATA_SMALL), _recording_folder("recs"),
             expect_exit=(2, 3)),
        Case("train --data: --keep-last without --init", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/run", "--keep-last", *TRAIN_DATA_SMALL), _recording_folder("recs"), expect_exit=(2, 3)),
        Case("train --data: --out is the recording folder", ("tacmamba", "train", "--data", "{dir}/recs", "--out",
             "{dir}/recs", *TRAIN_DATA_SMALL), _recording_folder("recs"), expect_exit=(2, 3)),
        Case("data generate: --labelled 5 of --episodes 3", ("tacmamba", "data", "generate", "--episodes", "3",
             "--labelled", "5", "--out", "{dir}/gen"), expect_exit=(2, 3)),
        Case("data generate: --episodes -1", ("tacmamba", "data", "generate", "--episodes", "-1", "--out",
             "{dir}/gen"), expect_exit=(2, 3)),
        Case("data generate: --presses unknown", ("tacmamba", "data", "generate", "--episodes", "2", "--presses",
             "wide", "--out", "{dir}/gen"), expect_exit=(2, 3)),
        Case("data generate: --labelled -1", ("tacmamba", "data", "generate", "--episodes", "3", "--labelled",
             "-1", "--out", "{dir}/gen"), expect_exit=(2, 3)),
        Case("data generate: --episodes 1e9", ("tacmamba", "data", "generate", "--episodes", "1000000000",
             "--out", "{dir}/gen"), expect_exit=(2, 3)),
        Case("data generate: --labelled without --episodes", ("tacmamba", "data", "generate", "--labelled", "2",
             "--out", "{dir}/g.npz"), expect_exit=(2, 3)),
        Case("data generate: --overwrite over a user's directory", ("tacmamba", "data", "generate", "--episodes",
             "2", "--ticks", "600", "--out", "{dir}/mine", "--overwrite"), _user_dir("mine"), expect_exit=(2, 3)),
        Case("bench-accuracy --leave-switches-out: task fries", ("tacmamba", "bench-accuracy",
             "--leave-switches-out", "--task", "fries", "--tiny", "--out", "{dir}/acc"), expect_exit=(2, 3)),
        Case("bench-accuracy --leave-switches-out: unknown model", ("tacmamba", "bench-accuracy",
             "--leave-switches-out", "--models", "nope", "--tiny", "--out", "{dir}/acc"), expect_exit=(2, 3)),
        Case("bench-accuracy --leave-switches-out: --jobs 0", ("tacmamba", "bench-accuracy",
             "--leave-switches-out", "--jobs", "0", "--tiny", "--out", "{dir}/acc"), expect_exit=(2, 3)),
        Case("fem sweep: envelope_rel a string", ("fem", "sweep", "--grid", "{dir}/g.toml", "--out", "{dir}/sw"),
             _text("g.toml", '[cad.body]\npad_thickness_mm = [3.0]\n\n[fem]\nenvelope_rel = "1e-3"\n'),
             expect_exit=(2, 3)),
        Case("fem sweep: envelope_rel negative", ("fem", "sweep", "--grid", "{dir}/g.toml", "--out", "{dir}/sw"),
             _text("g.toml", "[cad.body]\npad_thickness_mm = [3.0]\n\n[fem]\nenvelope_rel = -1e-3\n"),
             expect_exit=(2, 3)),
        Case("fem sweep: envelope_rel nan", ("fem", "sweep", "--grid", "{dir}/g.toml", "--out", "{dir}/sw"),
             _text("g.toml", "[cad.body]\npad_thickness_mm = [3.0]\n\n[fem]\nenvelope_rel = [1e-3, nan]\n"),
             expect_exit=(2, 3)),
        Case("stage2 bench: --policy-hz 5", ("stage2", "bench", "--task", "button", "--policy-hz", "5", "--out",
             "{dir}/s2"), expect_exit=(2, 3)),
        Case("stage2 bench: --policy-hz abc", ("stage2", "bench", "--task", "button", "--policy-hz", "abc",
             "--out", "{dir}/s2"), expect_exit=(2, 3)),
        Case("stage2 bench: unknown task", ("stage2", "bench", "--task", "nope", "--out", "{dir}/s2"),
             expect_exit=(2, 3)),
        Case("stage2 bench: width not a multiple of 4", ("stage2", "bench", "--task", "button", "--width", "6",
             "--out", "{dir}/s2"), expect_exit=(2, 3)),
        Case("stage2 sim-encoder: --click-drop-frac 0", ("stage2", "sim-encoder", "--task", "button",
             "--click-drop-frac", "0"), expect_exit=(2, 3)),
        Case("stage2 sim-encoder: --click-drop-frac on fries", ("stage2", "sim-encoder", "--task", "fries",
             "--click-drop-frac", "0.5"), expect_exit=(2, 3)),
        Case("stage2 sim-encoder: --out exists", ("stage2", "sim-encoder", "--task", "button", "--out",
             "{dir}/earlier.json"), _text("earlier.json", "{}"), expect_exit=(2, 3)),
        Case("demo: -1 seconds", ("tacmamba", "demo", "--seconds", "-1"), expect_exit=(2, 3)),
    ]
    return out


def _tree_hashes(d: Path) -> dict[str, str]:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def run_case(case: Case, fx: Fixtures, scratch: Path) -> dict:
    d = scratch / f"case_{abs(hash(case.name)) % 10**8:08d}"
    d.mkdir()
    if case.setup is not None:
        case.setup(d, fx)
    before = _tree_hashes(d)
    fx_before = {a: hashlib.sha256(getattr(fx, a).read_bytes()).hexdigest() for a in ("ckpt", "image", "recording")}
    args = [a.format(dir=d, fx=fx) for a in case.args]
    code, stderr, seconds = _run(args, d)
    after = _tree_hashes(d)
    changed = sorted(k for k in before if after.get(k) != before[k])
    changed += [f"fixture:{a}" for a in fx_before
                if hashlib.sha256(getattr(fx, a).read_bytes()).hexdigest() != fx_before[a]]
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    traceback = "Traceback (most recent call last)" in stderr
    # the message a user reads: ours start "error:", argparse's "prog: error:" after its usage lines
    first = next((ln for ln in lines if ln.startswith("error:")),
                 next((ln for ln in lines if ": error:" in ln), lines[0] if lines else ""))
    return {
        "case": case.name,
        "command": "python -m " + " ".join(a.replace(str(d), "DIR").replace(str(fx.root), "FIXTURES") for a in args),
        "exit_code": code,
        "stderr_first_line": first[:300].replace(str(d), "DIR").replace(str(fx.root), "FIXTURES"),
        "seconds": round(seconds, 2),
        "inputs_changed": bool(changed),
        "changed_files": changed,
        "traceback": traceback,
        "silent_success": code == 0,
        "exit_expected": code in case.expect_exit,
        "expected_exit": list(case.expect_exit),
        "killed": code is None,
        "notes": case.notes,
    }


def summarize(rows: list[dict]) -> dict:
    return {
        "cases": len(rows),
        "tracebacks": sum(r["traceback"] for r in rows),
        "silent_successes": sum(r["silent_success"] for r in rows),
        "unexpected_exit_codes": sum(not r["exit_expected"] for r in rows),
        "inputs_changed": sum(r["inputs_changed"] for r in rows),
        "killed_by_limits": sum(r["killed"] for r in rows),
        "over_10_s": sum(r["seconds"] > 10 for r in rows),
        "max_seconds": max((r["seconds"] for r in rows), default=0.0),
    }


def render_markdown(report: dict) -> str:
    s = report["summary"]
    head = (f"# Bad-input matrix\n\n`python benchmarks/bad_input_matrix.py` -- {s['cases']} cases, "
            f"{s['tracebacks']} tracebacks, {s['silent_successes']} exits 0 on bad input, "
            f"{s['inputs_changed']} inputs or earlier outputs changed, {s['unexpected_exit_codes']} exit codes "
            f"outside the case's expected set, {s['killed_by_limits']} killed by the "
            f"time/memory limits, {s['over_10_s']} over 10 s (max {s['max_seconds']:.1f} s). Seconds are wall "
            f"time on a shared machine (load average {report['load_avg_start']} at the start, "
            f"{report['load_avg_end']} at the end).\n\n")
    rows = [[r["case"], r["exit_code"], f"{r['seconds']:.1f}", "yes" if r["inputs_changed"] else "",
             "yes" if r["traceback"] else "", r["stderr_first_line"][:140]] for r in report["cases"]]
    return head + markdown_table(["case", "exit", "s", "changed", "traceback", "first stderr line"], rows,
                                 ["l", "r", "r", "c", "c", "l"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "reports" / "bad_input.json"))
    ap.add_argument("--only", help="run only the cases whose name contains this text")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    selected = [c for c in cases() if not args.only or args.only in c.name]
    load_start = [round(x, 2) for x in os.getloadavg()]
    with tempfile.TemporaryDirectory(prefix="bad_input_") as tmp:
        tmp = Path(tmp)
        fx = make_fixtures(tmp / "fixtures")
        rows = []
        for case in progress(selected, desc="bad-input cases", quiet=args.quiet):
            rows.append(run_case(case, fx, tmp))
            if not args.quiet:
                r = rows[-1]
                print(f"{r['exit_code']!s:>4} {r['seconds']:5.1f}s {'TB ' if r['traceback'] else ''}"
                      f"{'CHANGED ' if r['inputs_changed'] else ''}{r['case']}: {r['stderr_first_line'][:100]}")
    report = {"cases": rows, "summary": summarize(rows), "machine": "shared (other jobs running)",
              "load_avg_start": load_start, "load_avg_end": [round(x, 2) for x in os.getloadavg()],
              "limits": {"case_seconds": CASE_SECONDS, "memory_bytes": MEMORY_BYTES, "target_seconds": 10.0}}
    out = Path(args.out)
    atomic_write_json(out, report)
    atomic_write_text(out.with_suffix(".md"), render_markdown(report))
    print(f"wrote {out} and {out.with_suffix('.md')}: {report['summary']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
