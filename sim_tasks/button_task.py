"""Simulated Sequential Button Pressing (paper Sec. IV-C, Task 1), batched over episodes.

Three identical buttons sit in slots 0, 1, 2; the camera sees which colour label is on which slot
(the layout), so the target slot of press k is ``layout[k]`` for the order blue -> pink -> purple.

Decisions and chunks. The policy decides once per ``ticks_per_step`` force ticks (100 = the paper's 1 Hz
System 2, 10 = a 10 Hz policy) and each decision is an action chunk: the chosen primitive of ``ACTIONS``
runs for the whole decision without new policy input. A ``press`` chunk is a constant-speed descent of
``press_mm_per_step`` over the decision's ticks: the click happens somewhere inside it, and the *next*
decision must stop the descent (``retract``). Descending again after the click is an overshoot; so is a
bottom-out of the pad. A goto chunk moves at ``move_slots_per_tick`` and halts over its slot.

What makes vision alone fail is built in as in the paper:

* Visual occlusion: while the fingertip is down on a button the camera sees an "occluded" flag,
  not the button or the depth.
* State ambiguity: the click is only in the force (the real switch curves' snap-through, through
  ``tactile_data.click_model.switch_force``); it happens at a depth that varies per trial (the
  hover gap above the button and the switch type are random), so the commanded depth does not
  reveal it either.
* Perceptual aliasing: buttons look the same before and after being pressed, so "hovering above
  blue, not yet pressed" and "hovering above blue, just pressed" give near-identical images.

When a click happens: a tactile switch clicks by snapping through, the force collapsing after the bump's peak
as the leg slides over the bump. The click (the count, ``clicked``, the tick label) is placed where the press
force has fallen ``click_drop_frac`` (default half) of the curve's peak-to-valley drop: the middle of the
collapse, where the force falls steeply, so the force trace itself fixes the tick, and a causal observer sees
it then as a fall from the peak well above the sensor noise (the smallest half-drop, cherry_mx_green at force
scale 1, is 0.055 N against ~0.01 N noise). The valley, where the collapse ends, is a broad flat minimum on many
curves (0.1-0.5 mm within 5 % of its force: 10-50 ticks of a 1 Hz descent), so its tick is not observable
through the noise. Labelled at the valley, a 1 Hz encoder's count head scored 97.6 / 98.2 % per tick on 32
held-out demonstrations (two seeds; 0.8 / 0.3 % of the ticks wrong far from any click: counts that fell back
or rose early), at half the drop 99.07 / 99.05 %, every error within 30 ticks of a click
(``reports/stage2_sim_encoder``). The click happens 0.22-0.85 mm past the peak (0.25-1.64 mm at the valley).

No aliasing a policy cannot solve: the camera feature carries an "arm over a button" flag, what a camera
looking at the fingertip and the panel shows (the fingertip's shadow centred on a button). Without it a
policy sees x only through camera noise while a goto halts exactly on the slot, and "arrived" vs "a few
hundredths of a slot short" are indistinguishable yet decide whether a press lands between buttons. The
alternative (the arm on a grid) would hide the same problem instead of modelling what a camera sees.

A weak vision cue (``led_cue``): each button's indicator glows faintly once it has clicked, seen through
camera noise of std ``led_noise`` per decision, so a vision-only policy is not at 0 % by construction but
cannot read the count reliably from one frame; the count stays in the tactile history.

Atomic success (the paper's strict criterion): a press attempt (a descent that touched a button)
counts if it clicked the correct next button and the very next action was ``retract`` (no further
descent after the click = no overshoot). ``atomic_success = clean attempts / max(3, attempts)``.
Phantom presses (a click on a wrong or already pressed button) fail the episode.
Global success: the three correct clicks in order, no wrong click, no drag, then ``done``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_tasks.decision_timing import check_decision_timing
from sim_tasks.errors import SimTaskError
from sim_tasks.true_state import progress_state
from tactile_data.click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING, switch_force
from tactile_data.sensor_model import SensorConfig, apply_sensor
from tactile_data.switch_curves import SwitchCurve, click_curves

ACTIONS = ("goto_slot0", "goto_slot1", "goto_slot2", "press", "retract", "done")
GOTO0, GOTO1, GOTO2, PRESS, RETRACT, DONE = range(6)
# layout one-hot (3 colours x 3 slots), arm x, occluded flag, hover flag, over-a-button flag, 3 indicator glows
VISUAL_DIM = 16
PROPRIO_DIM = 1   # commanded depth below the hover plane
STATE_DIM = 5     # true state: correct clicks so far one-hot (0..3), "this descent has clicked"
N_SUBTASKS = 10   # ground-truth sub-tasks: approach / press / retract of button k (3k, 3k+1, 3k+2), done (9)


@dataclass(frozen=True)
class ButtonTaskConfig:
    """Kinematics and timing. ticks_per_step: force ticks per policy decision (100 = 1 Hz, 10 = 10 Hz at a
    100 Hz sensor). max_steps: time limit [decisions]. move_slots_per_tick: arm speed [slots/tick].
    press_mm_per_step: descent of one press chunk [mm]. retract_mm_per_tick: lift speed [mm/tick].
    hover_gap_mm: range of the random gap between hover plane and button top [mm].
    visual_noise: std of the camera-feature noise. led_cue: glow of a clicked button's indicator (0 = none);
    led_noise: std of the camera noise on the indicators. click_drop_frac: the click happens where the press
    force has fallen this fraction of the switch curve's peak-to-valley drop (1.0 = at the valley)."""

    ticks_per_step: int = 10
    max_steps: int = 70
    move_slots_per_tick: float = 0.034
    press_mm_per_step: float = 1.0
    retract_mm_per_tick: float = 0.3
    hover_gap_mm: tuple[float, float] = (0.3, 1.6)
    visual_noise: float = 0.03
    led_cue: float = 0.3
    led_noise: float = 0.3
    click_drop_frac: float = 0.5

    def __post_init__(self) -> None:
        check_decision_timing(self.ticks_per_step, self.max_steps)
        lo, hi = self.hover_gap_mm
        if not 0 <= lo <= hi <= 5:
            raise SimTaskError(f"hover_gap_mm must satisfy 0 <= lo <= hi <= 5 mm, got {self.hover_gap_mm}")
        if not 0 < self.press_mm_per_step <= 1.5:
            # one chunk must not descend from before the click past the pad's bottom-out (>= 2.67 mm after
            # the click at half the drop, >= 1.77 mm after the valley, for every measured switch curve)
            raise SimTaskError(f"press_mm_per_step must be in (0, 1.5] mm, got {self.press_mm_per_step}")
        if not (0 <= self.led_cue <= 1 and 0 <= self.led_noise <= 2 and 0 <= self.visual_noise <= 1):
            raise SimTaskError(f"led_cue in [0, 1], led_noise in [0, 2], visual_noise in [0, 1] expected, got "
                               f"{self.led_cue}, {self.led_noise}, {self.visual_noise}")
        if not 0 < self.click_drop_frac <= 1:
            raise SimTaskError(f"click_drop_frac must be in (0, 1], got {self.click_drop_frac}")


def click_disp_mm(curve: SwitchCurve, drop_frac: float) -> float:
    """Displacement [mm] past first contact at which the press force of `curve` has fallen `drop_frac` of its
    peak-to-valley drop (the first grid point at or past it; the valley itself at 1.0)."""
    d, f = curve.disp_mm, curve.press_force_N
    ip = int(np.argmin(np.abs(d - curve.bump_peak_disp_mm)))
    iv = int(np.argmin(np.abs(d - curve.bump_valley_disp_mm)))
    if drop_frac >= 1.0 or iv <= ip:
        return float(d[iv])
    level = f[ip] - drop_frac * (f[ip] - f[iv])
    return float(d[ip + int(np.argmax(f[ip:iv + 1] <= level))])


class ButtonTask:
    """B episodes in lock-step. ``reset(init_seeds, trial_seeds)`` then ``step(actions)`` until
    ``done.all()``. Per decision: measured force (B, ticks_per_step) [N], visual (B, 16), proprio (B, 1).
    After each step, ``tick_count`` / ``tick_phase`` (B, ticks_per_step) int64 hold the ground-truth click
    count and contact phase (``tactile_data.click_model`` ids) of each tick (the encoder's training labels)."""

    name = "button"
    actions = ACTIONS
    n_actions = len(ACTIONS)
    visual_dim = VISUAL_DIM
    proprio_dim = PROPRIO_DIM
    state_dim = STATE_DIM
    n_subtasks = N_SUBTASKS

    def __init__(self, config: ButtonTaskConfig | None = None, curves: list[SwitchCurve] | None = None) -> None:
        self.cfg = config or ButtonTaskConfig()
        self.curves = curves if curves is not None else click_curves()
        self.click_mm = np.array([click_disp_mm(c, self.cfg.click_drop_frac) for c in self.curves])

    # -- episode set-up -------------------------------------------------------------------------
    def reset(self, init_seeds: np.ndarray, trial_seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """init_seeds fix the initial position (layout, arm start); trial_seeds the rest (switch
        type, hover gap, sensor noise), as in the paper's initial positions x trials protocol."""
        cfg = self.cfg
        B = len(init_seeds)
        self.B = B
        self.layout = np.zeros((B, 3), np.int64)
        self.x = np.zeros(B)
        self.gap = np.zeros(B)
        self.curve_idx = np.zeros(B, np.int64)
        self.force_scale = np.zeros(B)
        self.pad = np.zeros(B)
        self.gain = np.zeros(B)
        n_ticks = cfg.max_steps * cfg.ticks_per_step
        self.noise = np.zeros((B, n_ticks), np.float32)
        sensor = SensorConfig(dropout_rate_per_tick=0.0)
        for b in range(B):
            r0 = np.random.default_rng(int(init_seeds[b]))
            self.layout[b] = r0.permutation(3)
            self.x[b] = r0.uniform(0.0, 2.0)
            r1 = np.random.default_rng(int(trial_seeds[b]) + 7_777_777)
            self.gap[b] = r1.uniform(*cfg.hover_gap_mm)
            self.curve_idx[b] = r1.integers(len(self.curves))
            self.force_scale[b] = r1.uniform(1.0, 2.5)
            self.pad[b] = r1.uniform(15.0, 30.0)
            self.gain[b] = 1.0 + sensor.gain_rel_std * r1.standard_normal()
            # additive part of the data stage's sensor model (offset, drift, white + 1/f noise, ADC)
            self.noise[b] = apply_sensor(np.zeros(n_ticks), sensor, r1)[0]
        self.vis_rng = np.random.default_rng(int(trial_seeds[0]) + 12345)
        self.z = np.zeros(B)                    # commanded depth below hover plane [mm]
        self.count = np.zeros(B, np.int64)      # correct clicks so far
        self.clicks = np.zeros(B, np.int64)     # every click so far (what the force shows)
        self.lit = np.zeros((B, 3), bool)       # slots whose button has clicked
        self.clicked = np.zeros(B, bool)        # this press attempt has clicked
        self.click_step = np.full(B, -10)       # decision index of that click
        self.overshoot = np.zeros(B, bool)
        self.touched = np.zeros(B, bool)        # this attempt has made contact
        self.attempts = np.zeros(B, np.int64)
        self.clean = np.zeros(B, np.int64)
        self.n_overshoot = np.zeros(B, np.int64)
        self.failed = np.zeros(B, bool)
        self.dragged = np.zeros(B, bool)
        self.phantom = np.zeros(B, bool)
        self.said_done = np.zeros(B, bool)
        self.success = np.zeros(B, bool)
        self.done = np.zeros(B, bool)
        self.t = 0
        self.tick_count = np.zeros((B, cfg.ticks_per_step), np.int64)
        self.tick_phase = np.zeros((B, cfg.ticks_per_step), np.int64)
        return self.observe()

    # -- observations ---------------------------------------------------------------------------
    def over_slot(self) -> np.ndarray:
        """(B,) bool: the arm is exactly above a button slot."""
        return np.abs(self.x - np.round(self.x)) < 1e-6

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera feature (B, 16) float32 with noise, proprio (B, 1) float32 (commanded depth / 4 mm)."""
        B, cfg = self.B, self.cfg
        vis = np.zeros((B, VISUAL_DIM), np.float32)
        onehot = np.zeros((B, 3, 3), np.float32)
        onehot[np.arange(B)[:, None], np.arange(3)[None, :], self.layout] = 1.0
        vis[:, :9] = onehot.reshape(B, 9)
        vis[:, 9] = self.x / 2.0
        vis[:, 10] = (self.z > 0) & self.over_slot()
        vis[:, 11] = self.z == 0
        vis[:, 12] = self.over_slot()
        vis[:, :13] += cfg.visual_noise * self.vis_rng.standard_normal((B, 13)).astype(np.float32)
        vis[:, 13:] = cfg.led_cue * self.lit + cfg.led_noise * self.vis_rng.standard_normal((B, 3))
        prop = (self.z / 4.0).astype(np.float32)[:, None]
        return vis, prop

    def true_state(self) -> np.ndarray:
        """(B, 5) float32 ground truth the tactile history stands for: correct clicks one-hot, clicked flag."""
        return progress_state(self.count, STATE_DIM - 1, self.clicked)

    def subtask(self) -> np.ndarray:
        """(B,) int64 ground-truth sub-task of the coming decision for button k = correct clicks so far: approach
        (3k, the arm not yet over button k), press (3k+1, over it, descending until the click), retract (3k+2 of
        the button just clicked), done (9)."""
        k = np.minimum(self.count, 3)
        target = self.layout[np.arange(self.B), np.minimum(k, 2)]
        over_target = self.over_slot() & (np.round(self.x) == target)
        out = np.where(over_target, 3 * k + 1, 3 * k)
        out = np.where(k >= 3, 9, out)
        return np.where(self.clicked & (self.z > 0), 3 * (k - 1) + 2, out).astype(np.int64)

    # -- dynamics -------------------------------------------------------------------------------
    def _force(self, b: int, d_mm: np.ndarray, release: bool) -> np.ndarray:
        c = self.curves[self.curve_idx[b]]
        return switch_force(c, d_mm, release, self.force_scale[b], self.pad[b])

    def _end_attempt(self, b: int, step_is_retract: bool) -> None:
        if self.touched[b]:
            self.attempts[b] += 1
            immediate = step_is_retract and self.click_step[b] == self.t - 1
            if self.clicked[b] and not self.overshoot[b] and immediate:
                self.clean[b] += 1
            self.n_overshoot[b] += int(self.overshoot[b])
        self.touched[b] = self.clicked[b] = self.overshoot[b] = False
        self.click_step[b] = -10

    def _press(self, b: int, k: np.ndarray, n: int) -> np.ndarray:
        cfg = self.cfg
        if self.clicked[b]:
            self.overshoot[b] = True  # descending again after the click
        z0, z1 = self.z[b], self.z[b] + cfg.press_mm_per_step
        self.z[b] = z1
        if not self.over_slot()[b]:
            return np.zeros(n)  # pressing on the panel between buttons: nothing
        d = z0 + (z1 - z0) * k / n - self.gap[b]
        force = self._force(b, d, release=False)
        if d[-1] > 0:
            self.touched[b] = True
        c = self.curves[self.curve_idx[b]]
        if d[-1] > c.travel_mm + 0.8:
            self.overshoot[b] = True  # hard bottom-out into the pad
        self.tick_phase[b] = np.where(d > 0, PHASE_LOADING, PHASE_FREE)
        click_mm = self.click_mm[self.curve_idx[b]]
        if not self.clicked[b] and d[-1] >= click_mm:
            self.clicked[b] = True
            self.click_step[b] = self.t
            self.clicks[b] += 1
            self.tick_count[b, int(np.argmax(d >= click_mm)):] += 1
            slot = int(round(self.x[b]))
            self.lit[b, slot] = True
            if self.count[b] < 3 and slot == self.layout[b, self.count[b]]:
                self.count[b] += 1
            else:  # phantom press: wrong button, or a button already pressed
                self.failed[b] = self.phantom[b] = True
        return force

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action chunk per episode; returns (measured force (B, n) [N], visual, proprio)."""
        cfg = self.cfg
        n = cfg.ticks_per_step
        force = np.zeros((self.B, n))
        k = np.arange(1, n + 1)
        self.tick_count = np.repeat(self.clicks[:, None], n, 1)
        self.tick_phase = np.where(self.z > 0, PHASE_HOLD, PHASE_FREE)[:, None].repeat(n, 1)
        for b in range(self.B):
            if self.done[b]:
                self.tick_phase[b] = PHASE_FREE
                continue
            a = int(actions[b])
            if a in (GOTO0, GOTO1, GOTO2):
                if self.z[b] > 0:  # dragging the fingertip across the panel
                    self._end_attempt(b, False)
                    self.failed[b] = self.done[b] = self.dragged[b] = True
                    continue
                reach = cfg.move_slots_per_tick * n
                dx = np.clip(a - self.x[b], -reach, reach)
                self.x[b] = float(a) if abs(a - self.x[b]) <= reach else self.x[b] + dx
            elif a == PRESS:
                force[b] = self._press(b, k, n)
            elif a == RETRACT:
                if self.z[b] > 0 and self.over_slot()[b]:
                    d = np.maximum(self.z[b] - cfg.retract_mm_per_tick * k, 0.0) - self.gap[b]
                    force[b] = self._force(b, d, release=True)
                    self.tick_phase[b] = np.where(d > 0, PHASE_UNLOADING, PHASE_FREE)
                else:
                    self.tick_phase[b] = PHASE_FREE
                self._end_attempt(b, True)
                self.z[b] = 0.0
            elif a == DONE:
                self._end_attempt(b, False)
                self.done[b] = self.said_done[b] = True
                self.success[b] = (self.count[b] == 3) and not self.failed[b]
        t0 = self.t * n
        meas = self.gain[:, None] * force + self.noise[:, t0:t0 + n]
        self.t += 1
        if self.t >= cfg.max_steps:
            for b in np.flatnonzero(~self.done):
                self._end_attempt(b, False)
            self.done[:] = True
        vis, prop = self.observe()
        return meas.astype(np.float32), vis, prop

    # -- oracle and metrics ---------------------------------------------------------------------
    def expert_action(self) -> np.ndarray:
        """Scripted expert with access to the true state (used only to record demonstrations)."""
        out = np.full(self.B, DONE)
        for b in range(self.B):
            if self.z[b] > 0:
                out[b] = RETRACT if self.clicked[b] else PRESS
            elif self.count[b] >= 3:
                out[b] = DONE
            else:
                target = self.layout[b, self.count[b]]
                out[b] = PRESS if abs(self.x[b] - target) < 1e-6 else GOTO0 + target
        return out

    def outcomes(self) -> dict[str, float]:
        """Fractions of episodes by how they ended (diagnostics next to the two metrics)."""
        return {
            "success": float(np.mean(self.success & ~self.failed)),
            "phantom_press": float(np.mean(self.phantom)),
            "drag": float(np.mean(self.dragged)),
            "done_too_early": float(np.mean(self.said_done & ~self.failed & (self.count < 3))),
            "timeout": float(np.mean(~self.said_done & ~self.failed)),
            "episodes_with_overshoot": float(np.mean(self.n_overshoot > 0)),
            "episodes_with_overshoot_or_missed_halt": float(np.mean(self.clean < np.minimum(self.attempts, 3))),
        }

    def metrics(self) -> tuple[np.ndarray, np.ndarray]:
        """(global success (B,) bool, atomic success (B,) float in [0, 1])."""
        glob = self.success & ~self.failed
        atomic = self.clean / np.maximum(3, self.attempts)
        return glob, atomic
