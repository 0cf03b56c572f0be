"""Episodes of the paper's three tasks as 100 Hz fingertip force streams with per-tick labels.

Each episode is a long idle stream with a few sparse contact events (transient samples < 5 %):

* ``button`` - sequential button pressing on real switch curves. With ``button_presses="diverse"`` (what
  training uses, :mod:`tactile_data.button_presses`) each episode has one tactile and one linear switch and
  every press draws its own dynamics over wide ranges: tactile presses click once; failed presses stop above
  the bump (no click); overshoots drive into bottom-out; double presses click twice in quick succession;
  linear presses never click; the release passes the bump in reverse (no click); the sensor's noise, drift and
  full scale are drawn per episode. ``button_presses="narrow"`` (a bare GeneratorConfig's default) is the
  earlier process: tactile switches only, constant-speed presses at 15-35 mm/s, one sensor
  (:mod:`tactile_data.click_model`).
* ``fries`` - french-fry pick-and-place into an opaque box: grasp onset (Hertz-like ramp), hold under
  load while transporting (creep, lift transient, arm vibration), ramped release into the box. Failure
  modes: grasping air (no force at all) and drops (abrupt slip to zero during transport).
* ``cloth`` - pinching thin fabric at low force (0.12-0.4 N), hold while folding, release; failed
  pinches slip out of the fingers with a stick-slip decay.

Labels (all (L,) int64): ``label_phase`` (0 free, 1 loading, 2 hold, 3 unloading),
``label_count`` (events completed so far: clicks, fries in the box, successful pinches; incremented at
the tick of the event), ``label_state`` (0 seeking = no contact, 1 in contact, 2 done = the episode's
target count reached and not in contact).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .button_presses import ButtonPressRanges, button_stroke, episode_sensor
from .click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING, press_profile
from .errors import TactileDataError
from .sensor_model import SensorConfig, apply_sensor
from .switch_curve_warp import SwitchWarp, warp_switch_curve
from .switch_curves import SwitchCurve, click_curves
from .switch_splits import labelled_curves

TASKS = ("button", "fries", "cloth")
BUTTON_PRESSES = ("diverse", "narrow")
MAX_EPISODE_TICKS = 1_000_000   # one generated episode: 10 000 s of the 100 Hz stream
STATE_NAMES = ("seeking", "in_contact", "done")


@dataclass(frozen=True)
class GeneratorConfig:
    """What to generate. Durations in ticks of the ``sample_rate_hz`` stream."""

    task: str = "button"
    length_ticks: int = 5000
    sample_rate_hz: float = 100.0
    attempts_per_5000: tuple[int, int] = (2, 5)   # attempts per 5000 ticks, uniform inclusive range
    min_gap_ticks: int = 40                        # idle ticks between two events (>= 0.4 s)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    # the button press process, one of BUTTON_PRESSES. "narrow" stays the default of a bare GeneratorConfig so the
    # stand-in streams, calibration sets and pins built on it keep their numbers; training asks for "diverse"
    # (TrainConfig.button_presses)
    button_presses: str = "narrow"
    button_ranges: ButtonPressRanges = field(default_factory=ButtonPressRanges)   # of the diverse process
    # the diverse process's per-episode switch warp (new switches from the measured ones), which training can turn
    # on (TrainConfig.switch_warp_fraction, off by default); None keeps every generated switch a measured one
    switch_warp: SwitchWarp | None = None

    def __post_init__(self):
        if self.task not in TASKS:
            raise TactileDataError(f"GeneratorConfig.task={self.task!r} must be one of {TASKS}")
        if self.button_presses not in BUTTON_PRESSES:
            raise TactileDataError(f"GeneratorConfig.button_presses={self.button_presses!r} must be one of "
                                   f"{BUTTON_PRESSES}")
        if not 500 <= int(self.length_ticks) <= MAX_EPISODE_TICKS:
            raise TactileDataError(f"GeneratorConfig.length_ticks={self.length_ticks!r}: expected ticks in "
                                   f"[500, {MAX_EPISODE_TICKS}] (MAX_EPISODE_TICKS)")
        if self.sample_rate_hz != 100.0:
            raise TactileDataError(f"GeneratorConfig.sample_rate_hz={self.sample_rate_hz!r}: the task "
                                   "timings are written for the 100 Hz stream (resample afterwards)")
        lo, hi = self.attempts_per_5000
        if not 1 <= lo <= hi <= 60:
            raise TactileDataError(f"GeneratorConfig.attempts_per_5000={self.attempts_per_5000!r} must "
                                   "satisfy 1 <= lo <= hi <= 60")
        if int(self.min_gap_ticks) < 5:
            raise TactileDataError(f"GeneratorConfig.min_gap_ticks={self.min_gap_ticks!r} must be >= 5")


@dataclass
class Event:
    """One attempt laid out in local ticks: true force, phase ids, event ticks (count +1 each)."""

    kind: str
    force_N: np.ndarray
    phase: np.ndarray
    event_ticks: list[int]
    info: dict = field(default_factory=dict)


@dataclass
class Episode:
    """One generated stream. ``force_N`` (L,) float32 is the sensor reading, ``true_force_N`` (L,) the
    contact force before the sensor, ``labels`` maps ``label_phase/label_count/label_state`` to (L,)
    int64, ``events`` lists (start_tick, Event)."""

    task: str
    force_N: np.ndarray
    true_force_N: np.ndarray
    labels: dict[str, np.ndarray]
    events: list[tuple[int, Event]]
    target_count: int
    stale: np.ndarray
    sample_rate_hz: float = 100.0

    @property
    def boundaries(self) -> np.ndarray:
        """Ticks t where the true phase changes (phase[t] != phase[t-1])."""
        p = self.labels["label_phase"]
        return np.flatnonzero(p[1:] != p[:-1]) + 1

    @property
    def transient_fraction(self) -> float:
        """Fraction of samples in loading/unloading phases (the sparse contact events)."""
        p = self.labels["label_phase"]
        return float(np.mean((p == PHASE_LOADING) | (p == PHASE_UNLOADING)))

    @property
    def contact_fraction(self) -> float:
        """Fraction of ticks (0..1) in a contact phase (not free)."""
        return float(np.mean(self.labels["label_phase"] != PHASE_FREE))


# ----------------------------------------------------------------------------- button

def _button_event(rng: np.random.Generator, curves: list[SwitchCurve], curve: SwitchCurve) -> Event:
    kind = rng.choice(["normal", "failed", "overshoot", "double"], p=[0.6, 0.15, 0.12, 0.13])
    scale = rng.uniform(1.0, 2.5)           # button springs are stiffer than key switches
    pad = rng.uniform(15.0, 30.0)           # fingertip pad stiffness after bottom-out [N/mm]

    def one(depth):
        return press_profile(curve, depth_mm=depth, press_speed_mm_s=rng.uniform(15.0, 35.0),
                             release_speed_mm_s=rng.uniform(25.0, 50.0), hold_s=rng.uniform(0.08, 0.25),
                             force_scale=scale, pad_stiffness_N_per_mm=pad, phase_offset=rng.uniform())

    bottom = curve.travel_mm
    if kind == "failed":
        profs = [one(rng.uniform(0.35, 0.8) * curve.bump_peak_disp_mm + 0.05)]
    elif kind == "overshoot":
        profs = [one(bottom + rng.uniform(0.15, 0.35))]
    elif kind == "double":
        profs = [one(bottom + rng.uniform(0.0, 0.05)), one(bottom + rng.uniform(0.0, 0.05))]
    else:
        profs = [one(bottom + rng.uniform(0.0, 0.05))]
    gaps = [int(rng.integers(15, 40)) for _ in profs[1:]]   # double press: a short free gap between the two
    force, phase, ticks = _join_strokes(profs, gaps)
    return Event(kind=str(kind), force_N=force, phase=phase,
                 event_ticks=ticks, info={"switch": curve.slug, "force_scale": scale})


def _join_strokes(strokes, gaps: list[int]):
    """Concatenate strokes (each with `force_N`, `phase`, `click_tick`) with `gaps[k]` free ticks before stroke
    k + 1; returns force (ticks,) [N], phase (ticks,) and the click ticks in the joined time."""
    forces, phases, ticks, offset = [], [], [], 0
    for k, st in enumerate(strokes):
        if k:
            forces.append(np.zeros(gaps[k - 1]))
            phases.append(np.zeros(gaps[k - 1], np.int64))
            offset += gaps[k - 1]
        forces.append(st.force_N)
        phases.append(st.phase)
        if st.click_tick is not None:
            ticks.append(offset + st.click_tick)
        offset += st.force_N.size
    return np.concatenate(forces), np.concatenate(phases), ticks


def _diverse_button_event(rng: np.random.Generator, ranges: ButtonPressRanges, tactile: SwitchCurve | None,
                          linear: SwitchCurve | None) -> Event:
    """One attempt of the diverse process on the episode's tactile or linear switch (one of them may be None)."""
    use_linear = linear is not None and (tactile is None or rng.random() < ranges.linear_fraction)
    curve = linear if use_linear else tactile
    failed = not use_linear and rng.random() < ranges.failed_fraction
    double = not failed and rng.random() < ranges.double_fraction
    strokes = [button_stroke(rng, ranges, curve, failed) for _ in range(2 if double else 1)]
    gaps = [int(round(rng.uniform(*ranges.double_gap_ticks))) for _ in strokes[1:]]
    force, phase, ticks = _join_strokes(strokes, gaps)
    if use_linear:
        kind = "linear"
    elif double:
        kind = "double"
    elif failed or not ticks:   # a drawn peak below this switch's scaled bump force does not click either
        kind = "failed"
    else:   # drove well past the switch's travel into the fingertip pad
        kind = "overshoot" if strokes[0].depth_mm > curve.travel_mm + 0.15 else "normal"
    return Event(kind=kind, force_N=force, phase=phase, event_ticks=ticks,
                 info={"switch": curve.slug, "linear": bool(use_linear)})


# ----------------------------------------------------------------------------- fries / cloth

def _ramp(n: int, power: float, up: bool) -> np.ndarray:
    s = (np.arange(1, n + 1)) / n
    return s ** power if up else (1.0 - s) ** power


def _grip_event(rng: np.random.Generator, task: str) -> Event:
    if task == "fries":
        kind = rng.choice(["success", "grasp_air", "drop"], p=[0.7, 0.12, 0.18])
        f_grip = rng.uniform(0.5, 1.6)
        n_load, n_hold, n_rel = (int(rng.integers(10, 26)), int(rng.integers(80, 200)),
                                 int(rng.integers(6, 16)))
        load_power = 1.5  # Hertz contact on a soft cylinder: F ~ compression^1.5 at constant closing speed
    else:
        kind = rng.choice(["success", "slip"], p=[0.72, 0.28])
        f_grip = rng.uniform(0.12, 0.4)
        n_load, n_hold, n_rel = int(rng.integers(8, 20)), int(rng.integers(60, 180)), int(rng.integers(5, 12))
        load_power = 1.2
    if kind == "grasp_air":
        # the gripper closes on nothing: the normal-force sensor sees no contact at all
        n = n_load + n_hold
        return Event(kind="grasp_air", force_N=np.zeros(n), phase=np.zeros(n, np.int64), event_ticks=[])
    t = np.arange(n_hold) / 100.0
    # viscoelastic relaxation of the held object
    creep = 1.0 - rng.uniform(0.02, 0.05) * (1.0 - np.exp(-t / rng.uniform(0.6, 1.2)))
    t_lift = rng.uniform(0.15, 0.4)
    lift = rng.uniform(0.0, 0.03) * np.exp(-0.5 * ((t - t_lift - 0.25) / 0.15) ** 2)   # load transfer on lift
    vib = rng.uniform(0.002, 0.006) * np.sin(2 * np.pi * rng.uniform(3.0, 6.0) * t + rng.uniform(0, 6.3))
    if task == "cloth":   # fabric tension while folding: slow random fluctuation
        k = np.ones(25) / 25
        vib = vib + 0.02 * f_grip * np.convolve(rng.standard_normal(n_hold + 24), k, mode="valid") * 3
    hold = f_grip * (creep + lift) + vib * f_grip
    load = f_grip * _ramp(n_load, load_power, up=True)
    if kind in ("drop", "slip"):
        # the object slips out during transport: an abrupt fall to zero (fries) or a stick-slip decay (cloth)
        cut = int(rng.integers(int(0.25 * n_hold), int(0.8 * n_hold)))
        n_fall = int(rng.integers(1, 3)) if task == "fries" else int(rng.integers(3, 7))
        fall = hold[cut - 1] * _ramp(n_fall, 1.0, up=False)
        if task == "cloth" and n_fall >= 3:
            fall = fall * (1.0 + 0.15 * (np.arange(n_fall) % 2))   # stick-slip steps
        force = np.concatenate([load, hold[:cut], fall])
        phase = np.concatenate([np.full(n_load, PHASE_LOADING), np.full(cut, PHASE_HOLD),
                                np.full(n_fall, PHASE_UNLOADING)])
        phase[-1] = PHASE_FREE
        tail = int(rng.integers(20, 60))   # the gripper keeps moving / opens with nothing held
        force = np.concatenate([force, np.zeros(tail)])
        phase = np.concatenate([phase, np.zeros(tail, np.int64)])
        return Event(kind=str(kind), force_N=force, phase=phase, event_ticks=[])
    rel = hold[-1] * _ramp(n_rel, 1.0, up=False)
    force = np.concatenate([load, hold, rel])
    phase = np.concatenate([np.full(n_load, PHASE_LOADING), np.full(n_hold, PHASE_HOLD),
                            np.full(n_rel, PHASE_UNLOADING)])
    phase[-1] = PHASE_FREE   # force is exactly zero on the last release tick: the object has left
    # count +1 when the object has left the fingers inside the box (end of the release ramp)
    return Event(kind="success", force_N=force, phase=phase, event_ticks=[force.size - 1])


# ----------------------------------------------------------------------------- episode assembly

def _layout(rng: np.random.Generator, lengths: list[int], total: int, min_gap: int) -> list[int] | None:
    free = total - sum(lengths) - min_gap * (len(lengths) + 1)
    if free < 0:
        return None
    w = rng.dirichlet(np.ones(len(lengths) + 1)) * free
    gaps = np.floor(w).astype(int) + min_gap
    starts, t = [], 0
    for g, n in zip(gaps[:-1], lengths):
        t += g
        starts.append(t)
        t += n
    return starts


def generate_episode(cfg: GeneratorConfig, rng: np.random.Generator,
                     curves: list[SwitchCurve] | None = None) -> Episode:
    """One episode of ``cfg.length_ticks`` ticks (see module docstring for the labels)."""
    L = int(cfg.length_ticks)
    lo, hi = cfg.attempts_per_5000
    scale = L / 5000.0
    n_att = int(rng.integers(max(1, round(lo * scale)), max(1, round(hi * scale)) + 1))
    sensor = cfg.sensor
    if cfg.task == "button" and cfg.button_presses == "narrow":
        curves = curves if curves is not None else click_curves()
        curve = curves[int(rng.integers(len(curves)))]   # one button type per episode
        events = [_button_event(rng, curves, curve) for _ in range(n_att)]
    elif cfg.task == "button":
        tactile, linear = labelled_curves(curves)
        if not tactile and not linear:
            raise TactileDataError("generate_episode: no tactile or linear switch curve among the curves given")
        # one tactile and one linear button per episode, as on a panel a finger works through
        tac = tactile[int(rng.integers(len(tactile)))] if tactile else None
        lin = linear[int(rng.integers(len(linear)))] if linear else None
        if cfg.switch_warp is not None:
            tac = warp_switch_curve(tac, rng, cfg.switch_warp) if tac is not None else None
            lin = warp_switch_curve(lin, rng, cfg.switch_warp) if lin is not None else None
        events = [_diverse_button_event(rng, cfg.button_ranges, tac, lin) for _ in range(n_att)]
        sensor = episode_sensor(rng, cfg.button_ranges, cfg.sensor)
    else:
        events = [_grip_event(rng, cfg.task) for _ in range(n_att)]
    starts = _layout(rng, [e.force_N.size for e in events], L, int(cfg.min_gap_ticks))
    while starts is None:   # too many long events for this length: drop the last attempt
        events = events[:-1]
        starts = _layout(rng, [e.force_N.size for e in events], L, int(cfg.min_gap_ticks))
    true_f = np.zeros(L)
    phase = np.zeros(L, np.int64)
    inc = np.zeros(L, np.int64)
    for s, e in zip(starts, events):
        true_f[s: s + e.force_N.size] = e.force_N
        phase[s: s + e.phase.size] = e.phase
        for k in e.event_ticks:
            inc[s + k] += 1
    count = np.cumsum(inc)
    n_success = int(count[-1])
    target = int(rng.integers(max(1, n_success - 1), n_success + 2)) if n_success else 1
    state = np.where(phase != PHASE_FREE, 1, np.where(count >= target, 2, 0)).astype(np.int64)
    meas, stale = apply_sensor(true_f, sensor, rng)
    return Episode(task=cfg.task, force_N=meas, true_force_N=true_f.astype(np.float32),
                   labels={"label_phase": phase, "label_count": count, "label_state": state},
                   events=list(zip(starts, events)), target_count=target, stale=stale,
                   sample_rate_hz=cfg.sample_rate_hz)


def generate_batch(cfg: GeneratorConfig, n: int, seed: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``n`` episodes stacked: force (n, L, 1) float32 and labels {name: (n, L) int64}."""
    if int(n) < 1:
        raise TactileDataError(f"generate_batch: n={n!r} must be >= 1")
    rng = np.random.default_rng(seed)
    curves = click_curves() if cfg.task == "button" and cfg.button_presses == "narrow" else None
    eps = [generate_episode(cfg, rng, curves) for _ in range(int(n))]
    x = np.stack([e.force_N for e in eps])[..., None]
    labels = {k: np.stack([e.labels[k] for e in eps]) for k in eps[0].labels}
    return x, labels
