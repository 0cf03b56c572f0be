"""Training on a folder of the user's own recordings: Stage 1 on every recording, the readout on the labelled ones.

A folder of recordings (:mod:`tactile_data.recording_folder`, one episode per ``.csv`` / ``.npz``; a ``label_count``
column or key makes one labelled) is brought onto the encoder's 100 Hz tick grid and turned into the same
:class:`~tacmamba.window_sampling.Pool` windows the generated-task training draws from, so the one training loop
(:func:`tacmamba.training.train`) runs on it:

* Stage 1, Ternary Temporal Discrimination (Eq. 3) with Relation-Balanced Sampling, on windows of *all* training
  recordings, labelled or not: its phases are the automatic segmentation of the measured force
  (:mod:`tactile_data.phase_segmentation`), which needs no labels;
* the count / phase readout (ticks weighted by Phase-Uniform Sampling, Eq. 4) only on windows of the labelled
  training recordings; the phase target is ``label_phase`` where the recording has it, else the automatic phases;
* a held-out split *by episode*: a fraction of the labelled recordings is never trained on (neither stage) and
  scores the run (per-tick count accuracy over their valid ticks).

A user's recordings are sparse (a few presses per minute), while the readout learns counting best from dense
windows (the generated recipe's short windows hold 3-6 presses per 1000 ticks). The short readout windows are
therefore spliced from the labelled recordings' contacts (:func:`splice_pool`): pieces that run from rest through
one contact back to rest, drawn from any labelled training recording, joined level to level at rest ticks, with
their count targets summed; the long windows are plain crops, which keep the real idle stretches.

Masks and gaps are respected: a window never contains an invalid tick (a masked non-finite sample, or a tick inside
a timing gap under ``--timing-policy mask``), so no held or resampled value inside a gap is ever trained on. Windows
start at rest (the automatic segmentation says free) where such a start exists, and their count target counts the
events from the window's first tick on (the encoder starts each window from a fresh state).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tacbase.cli_runner import one_line
from tacbase.progress import progress
from tactile_data.click_model import PHASE_FREE
from tactile_data.errors import TactileDataError
from tactile_data.phase_segmentation import segment_index, segment_phases
from tactile_data.recording_folder import recording_files
from tactile_data.recordings import load_ticks

from .train_config import TrainConfig
from .window_sampling import Pool

MIN_WINDOW_TICKS = 500                  # TrainConfig's shortest window: 5 s of the 100 Hz stream
STAGE1_ONLY_KIND = "tacmamba-stage1"    # checkpoint kind of a run without labelled recordings (no readout)
# Stage-1 steps of a recordings run when --stage1-steps is not given: on a user's folder most of the data is
# unlabelled, and Stage 1 is what learns from it (the generated-task recipe's 20 steps barely start it).
RECORDING_STAGE1_STEPS = 300
_POOL_SEEDS = {"stage1": 11, "readout_short": 12, "readout_long": 13}
MAX_REST_MARGIN_TICKS = 150     # rest kept on either side of a spliced contact: at most 1.5 s
JOIN_LEVEL_TICKS = 5            # a piece's rest level at a join: the median of this many ticks


@dataclass
class TrainingRecording:
    """One recording on the 100 Hz grid: ``force_N`` (T, 1) float32 [N], ``valid`` (T,) bool, ``segments`` (T,)
    int64 (the automatic segmentation, non-decreasing segment ids), ``rest`` (T,) bool (automatically segmented
    as free), ``phase`` (T,) int64 targets (``label_phase`` or the automatic phases) and ``count`` (T,) int64 when
    labelled (``label_count``), else None."""

    name: str
    force_N: np.ndarray
    valid: np.ndarray
    segments: np.ndarray
    rest: np.ndarray
    phase: np.ndarray
    count: np.ndarray | None = None

    @property
    def labelled(self) -> bool:
        return self.count is not None

    @property
    def n_ticks(self) -> int:
        return int(self.valid.size)


@dataclass
class FolderSplit:
    """The recordings of a folder split by episode: ``train`` (every recording trained on, labelled or not) and
    ``heldout`` (labelled recordings never trained on)."""

    folder: str
    train: list[TrainingRecording]
    heldout: list[TrainingRecording]
    val_fraction: float = 0.0

    @property
    def train_labelled(self) -> list[TrainingRecording]:
        return [r for r in self.train if r.labelled]

    def describe(self) -> dict:
        """The split by file name (stored in the training log, checked again on --resume)."""
        return {"folder": self.folder, "val_fraction": self.val_fraction,
                "train_labelled": [r.name for r in self.train_labelled],
                "train_unlabelled": [r.name for r in self.train if not r.labelled],
                "heldout": [r.name for r in self.heldout]}


def valid_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [start, end) of True in `valid` (T,) bool."""
    v = np.concatenate([[False], np.asarray(valid, bool), [False]])
    edges = np.flatnonzero(np.diff(v.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2])]


def longest_run(rec: TrainingRecording) -> int:
    """Length in ticks of the longest stretch of valid ticks of `rec`."""
    return max((b - a for a, b in valid_runs(rec.valid)), default=0)


def _prepare(path: Path, rec) -> TrainingRecording:
    """A loaded 100 Hz recording with its automatic segmentation (on the force as loaded: masked samples hold the
    last valid value, so the segmentation sees no NaN)."""
    f = np.asarray(rec.force_N, dtype=np.float32)
    if f.shape[0] >= MIN_WINDOW_TICKS:
        auto = segment_phases(f)
    else:   # too short to train on (no window fits), so only its labels matter, for a held-out score
        auto = np.full(f.shape[0], PHASE_FREE, dtype=np.int64)
    count = rec.labels.get("label_count")
    phase = rec.labels.get("label_phase", auto)
    return TrainingRecording(name=path.name, force_N=f, valid=np.asarray(rec.valid, bool),
                             segments=segment_index(auto).astype(np.int64), rest=auto == PHASE_FREE,
                             phase=np.asarray(phase, np.int64),
                             count=None if count is None else np.asarray(count, np.int64))


def load_training_folder(folder, nan_policy: str = "reject", timing_policy: str = "reject", n_channels: int = 1,
                         rate_hz: float = 100.0, quiet: bool = True) -> list[TrainingRecording]:
    """Every recording of `folder` validated (:mod:`tactile_data.recording_validation`) and on the `rate_hz` grid.

    An empty folder, or any refused file, is a :class:`TactileDataError` raised before anything is trained; it
    names every refused file and gives the first one's error (file, line or index, field, value).
    """
    files = recording_files(folder)
    recs, bad = [], []
    for path in progress(files, desc="recordings", quiet=quiet):
        try:
            recs.append(_prepare(path, load_ticks(path, rate_hz, n_channels, nan_policy=nan_policy,
                                                  timing_policy=timing_policy)))
        except TactileDataError as exc:
            bad.append((path, exc))
    if bad:
        raise TactileDataError(f"{folder}: {len(bad)} of {len(files)} recordings refused "
                               f"({', '.join(p.name for p, _ in bad[:20])}{', ...' if len(bad) > 20 else ''}); "
                               f"first: {one_line(bad[0][1])} (`python -m tacmamba data check {folder}` lists all)")
    return recs


def split_by_episode(recs: list[TrainingRecording], val_fraction: float, seed: int, folder: str = "") -> FolderSplit:
    """Hold out round(val_fraction x labelled) labelled recordings (at least one when val_fraction > 0 and two or
    more are labelled; never the last labelled one), drawn with `seed`; the rest, and every unlabelled recording,
    are trained on."""
    if not 0.0 <= val_fraction < 1.0:
        raise TactileDataError(f"--val-fraction {val_fraction!r}: expected a fraction in [0, 1)")
    labelled = [k for k, r in enumerate(recs) if r.labelled]
    n_val = int(round(val_fraction * len(labelled)))
    if val_fraction > 0 and len(labelled) >= 2:
        n_val = max(n_val, 1)
    n_val = max(0, min(n_val, len(labelled) - 1))
    order = np.random.default_rng([seed, 13]).permutation(len(labelled))
    held = {labelled[k] for k in order[:n_val]}
    return FolderSplit(folder=str(folder), train=[r for k, r in enumerate(recs) if k not in held],
                       heldout=[r for k, r in enumerate(recs) if k in held], val_fraction=float(val_fraction))


def fit_config(cfg: TrainConfig, split: FolderSplit) -> TrainConfig:
    """`cfg` with its windows shortened to the longest valid stretch the recordings hold, and no readout steps when
    no training recording is labelled (then the run stops after Stage 1). Raises when no window fits at all."""
    if not split.train:
        raise TactileDataError(f"{split.folder}: no recording left to train on")
    longest_all = max(longest_run(r) for r in split.train)
    if longest_all < MIN_WINDOW_TICKS:
        raise TactileDataError(f"{split.folder}: the longest stretch of valid ticks of any training recording is "
                               f"{longest_all} ticks: expected at least {MIN_WINDOW_TICKS} (5 s at 100 Hz) for one "
                               "training window")
    short = min(cfg.short_window_ticks, longest_all)
    labelled = split.train_labelled
    if not labelled:
        return replace(cfg, short_window_ticks=short, stage2_steps=0, short_steps=0)
    longest_lab = max(longest_run(r) for r in labelled)
    if longest_lab < MIN_WINDOW_TICKS:
        raise TactileDataError(f"{split.folder}: the longest stretch of valid ticks of any labelled training "
                               f"recording is {longest_lab} ticks: expected at least {MIN_WINDOW_TICKS} for one "
                               "readout window")
    return replace(cfg, short_window_ticks=min(short, longest_lab), window_ticks=min(cfg.window_ticks, longest_lab))


def window_starts(rec: TrainingRecording, length: int, need_boundary: bool, at_rest: bool) -> np.ndarray:
    """Ticks s at which a window [s, s + length) lies inside one valid stretch of `rec` (and, if asked, starts
    at rest and holds at least one automatic phase boundary). (n,) int64."""
    ok = np.zeros(rec.n_ticks, dtype=bool)
    for a, b in valid_runs(rec.valid):
        if b - a >= length:
            ok[a: b - length + 1] = True
    if at_rest:
        ok &= rec.rest
    if need_boundary and length <= rec.n_ticks:
        n = rec.n_ticks - length + 1
        ok[:n] &= rec.segments[length - 1:] != rec.segments[:n]
    return np.flatnonzero(ok)


def crop_pool(recs: list[TrainingRecording], n: int, length: int, seed, need_boundary: bool, what: str) -> Pool:
    """`n` windows of `length` ticks cropped from `recs` (a recording drawn in proportion to its usable starts,
    then a start uniformly), as a :class:`Pool`. Count targets count the events from the window's first tick
    (zeros for unlabelled recordings, which only Stage 1 reads)."""
    rng = np.random.default_rng(seed)
    starts = [window_starts(r, length, need_boundary, at_rest=True) for r in recs]
    if sum(s.size for s in starts) == 0:    # no start at rest: any start inside a valid stretch
        starts = [window_starts(r, length, need_boundary, at_rest=False) for r in recs]
    sizes = np.array([s.size for s in starts], dtype=np.float64)
    if sizes.sum() == 0:
        need = (" holding an automatically detected phase boundary (a contact: Stage 1 discriminates phases)"
                if need_boundary else "")
        raise TactileDataError(f"{what}: no window of {length} valid ticks{need} in {len(recs)} recording(s)")
    which = rng.choice(len(recs), int(n), p=sizes / sizes.sum())
    force = np.empty((int(n), length, 1), np.float32)
    count, phase, seg = (np.zeros((int(n), length), np.int64) for _ in range(3))
    for k, ri in enumerate(which):
        r, s = recs[ri], int(starts[ri][rng.integers(starts[ri].size)])
        force[k] = r.force_N[s: s + length, :1]
        phase[k] = r.phase[s: s + length]
        seg[k] = r.segments[s: s + length]
        if r.count is not None:
            count[k] = r.count[s: s + length] - (r.count[s - 1] if s > 0 else 0)
    return Pool(force, count, phase, seg)


def contact_pieces(rec: TrainingRecording) -> list[tuple[int, int, int, int]]:
    """(rest_start, contact_start, contact_end, rest_end) of every contact of `rec` (a run of ticks not segmented
    as free) that lies inside one valid stretch with at least JOIN_LEVEL_TICKS rest ticks on either side; a piece
    [a, b) with rest_start <= a <= contact_start - JOIN_LEVEL_TICKS and contact_end + JOIN_LEVEL_TICKS <= b <=
    rest_end starts and ends at rest."""
    out = []
    for a, b in valid_runs(rec.valid):
        rest = rec.rest[a:b]
        edges = np.flatnonzero(np.diff(np.concatenate([[1], rest.astype(np.int8), [1]])))
        for cs, ce in zip(edges[0::2], edges[1::2]):
            lo, hi = max(0, cs - MAX_REST_MARGIN_TICKS), min(b - a, ce + MAX_REST_MARGIN_TICKS)
            # the rest around this contact stops at the neighbouring contacts
            prev_end = int(edges[1::2][edges[1::2] <= cs].max(initial=0))
            next_start = int(edges[0::2][edges[0::2] >= ce].min(initial=b - a))
            lo, hi = max(lo, prev_end), min(hi, next_start)
            if cs - lo >= JOIN_LEVEL_TICKS and hi - ce >= JOIN_LEVEL_TICKS:
                out.append((a + lo, a + int(cs), a + int(ce), a + hi))
    return out


def splice_pool(recs: list[TrainingRecording], n: int, length: int, seed, what: str) -> Pool | None:
    """`n` windows of `length` ticks, each a chain of contact pieces (:func:`contact_pieces`) of the labelled
    `recs` joined at rest: each piece is shifted so that its first rest ticks continue the previous piece's last
    rest level (no step at a join), its count target continues the running count and its segments the running
    segment index. None when the recordings hold no such contact."""
    pieces = [(r, p) for r in recs for p in contact_pieces(r)]
    if not pieces:
        return None
    rng = np.random.default_rng(seed)
    force = np.empty((int(n), length, 1), np.float32)
    count, phase, seg = (np.zeros((int(n), length), np.int64) for _ in range(3))
    for k in range(int(n)):
        t, level, c0, s0 = 0, None, 0, 0
        while t < length:
            r, (rs, cs, ce, re) = pieces[int(rng.integers(len(pieces)))]
            a = int(rng.integers(rs, cs - JOIN_LEVEL_TICKS + 1))
            b = int(rng.integers(ce + JOIN_LEVEL_TICKS, re + 1))
            m = min(b - a, length - t)
            f = r.force_N[a: a + m, 0].astype(np.float64)
            if level is not None:
                f = f - np.median(r.force_N[a: a + JOIN_LEVEL_TICKS, 0]) + level
            force[k, t: t + m, 0] = f
            phase[k, t: t + m] = r.phase[a: a + m]
            seg[k, t: t + m] = r.segments[a: a + m] - r.segments[a] + s0
            c = r.count[a: a + m] - (r.count[a - 1] if a > 0 else 0)
            count[k, t: t + m] = c + c0
            level = float(np.median(f[-JOIN_LEVEL_TICKS:]))
            c0, s0 = int(count[k, t + m - 1]), int(seg[k, t + m - 1]) + 1
            t += m
    return Pool(force, count, phase, seg)


def recording_pools(cfg: TrainConfig, split: FolderSplit) -> tuple[Pool, tuple[Pool, Pool]]:
    """(Stage-1 pool over every training recording, (short, long) readout pools over the labelled ones).

    Without labelled recordings the readout pools are the Stage-1 pool (cfg then has no readout steps). The pools
    depend only on cfg.seed and the recordings, so a resumed run trains on the windows the first run did.
    """
    stage1 = crop_pool(split.train, cfg.n_short_episodes, cfg.short_window_ticks, [cfg.seed, _POOL_SEEDS["stage1"]],
                       need_boundary=True, what=f"{split.folder}: Stage 1")
    labelled = split.train_labelled
    if not labelled:
        return stage1, (stage1, stage1)
    short_seed = [cfg.seed, _POOL_SEEDS["readout_short"]]
    short = splice_pool(labelled, cfg.n_short_episodes, cfg.short_window_ticks, short_seed, f"{split.folder}: readout")
    if short is None:   # no contact with rest around it: plain crops
        short = crop_pool(labelled, cfg.n_short_episodes, cfg.short_window_ticks, short_seed, need_boundary=False,
                          what=f"{split.folder}: readout")
    long = crop_pool(labelled, cfg.n_train_episodes, cfg.window_ticks, [cfg.seed, _POOL_SEEDS["readout_long"]],
                     need_boundary=False, what=f"{split.folder}: readout")
    return stage1, (short, long)


def evaluate_recordings(model, head, recs: list[TrainingRecording], n_count: int) -> dict:
    """Per-tick count accuracy (and phase accuracy) of `model` + `head` over the valid ticks of labelled `recs`,
    each run whole from a fresh state: ``{"accuracy", "phase_accuracy", "ticks", "recordings": [{"name",
    "ticks", "accuracy", "phase_accuracy", "final_count", "pred_final_count"}]}`` (fractions in [0, 1])."""
    from .readout import clip_count
    from .recording_inference import run_on_recording

    rows, correct, phase_ok, total = [], 0, 0, 0
    for r in recs:
        out = run_on_recording(model, r.force_N, head, keep_features=False)
        ok = r.valid
        n = int(ok.sum())
        if n == 0:
            continue
        c = int(np.sum(out.pred_count[ok] == clip_count(r.count, n_count)[ok]))
        p = int(np.sum(out.pred_phase[ok] == r.phase[ok]))
        rows.append({"name": r.name, "ticks": n, "accuracy": c / n, "phase_accuracy": p / n,
                     "final_count": int(r.count[-1]), "pred_final_count": int(out.pred_count[-1])})
        correct, phase_ok, total = correct + c, phase_ok + p, total + n
    return {"accuracy": correct / total if total else None, "phase_accuracy": phase_ok / total if total else None,
            "ticks": total, "recordings": rows}


def save_stage1_only(path, cfg: TrainConfig, model, disc, log: dict) -> None:
    """The final checkpoint of a run without labelled recordings: the encoder and the Stage-1 discriminator, no
    readout (an untrained head would give `eval` / `embed` meaningless counts)."""
    from .checkpoint import save_checkpoint

    extra = {"kind": STAGE1_ONLY_KIND, "train_config": cfg.to_dict(), "stage1_step": cfg.stage1_steps,
             "stage2_step": 0, "n_count": cfg.n_count, "log": log}
    save_checkpoint(path, model, extra=json.loads(json.dumps(extra)), modules={"discriminator": disc})


def train_on_recordings(cfg: TrainConfig, split: FolderSplit, progress_bars: bool = True, checkpoint_path=None,
                        resume: dict | None = None, init: dict | None = None):
    """Stage 1 on every training recording, then the readout on the labelled ones (none: Stage 1 only), through
    :func:`tacmamba.training.train`; `cfg` comes from :func:`fit_config`. Returns its TrainResult."""
    from .training import train

    stage1_pool, pools = recording_pools(cfg, split)
    res = train(cfg, progress=progress_bars, checkpoint_path=checkpoint_path, resume=resume, pools=pools,
                stage1_pool=stage1_pool, init=init, log_extra={"data": split.describe()})
    if not split.train_labelled and checkpoint_path is not None:
        save_stage1_only(checkpoint_path, cfg, res.model, res.discriminator, res.log)
    return res
