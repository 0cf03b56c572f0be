"""Simulated Blind French Fry Packing (paper Sec. IV-C, Task 2), batched over episodes.

The gripper shuttles between a plate (position 0) and an opaque box (position 1) and must put exactly
three fries in the box, then stop. The camera sees the arm position and whether the gripper is
closed, but not the inside of the box, not whether a fry is between the fingers and not how many are
already in the box: progress lives only in the tactile history. Grasps miss (grasping air) with a
per-trial probability, and a held fry can slip out during transport; both are felt (no force after
closing, an abrupt drop to zero) and invisible.

Force model: grasp onset as a Hertz-like ramp F ~ t^1.5 to a per-fry holding force, creep and arm
vibration while transporting, a lift transient on the first move, a ramped release; noise from the
data stage's sensor model (``tactile_data.sensor_model.apply_sensor``).

Decisions are action chunks: the chosen primitive runs for the decision's ``ticks_per_step`` ticks without
new policy input (100 = the paper's 1 Hz System 2, 10 = a 10 Hz policy); a goto chunk moves at
``move_per_tick`` and halts at its goal, so a slip can happen anywhere inside a transport chunk and the next
decision must know it from the tactile history alone. A weak vision cue (``box_cue``): the box sags a little
with every fry inside, seen through camera noise ``box_noise`` per decision, so vision-only is not at 0 % by
construction but cannot count reliably from one frame.

Atomic success: a pick attempt (a grasp at the plate) counts if that fry is released into the box.
``atomic_success = fries delivered / max(3, attempts)``. Global success: ``done`` with exactly three
fries in the box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_tasks.decision_timing import check_decision_timing
from sim_tasks.errors import SimTaskError
from sim_tasks.true_state import progress_state
from tactile_data.click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING
from tactile_data.sensor_model import SensorConfig, apply_sensor

ACTIONS = ("goto_plate", "goto_box", "grasp", "release", "done")
GOTO_PLATE, GOTO_BOX, GRASP, RELEASE, DONE = range(5)
VISUAL_DIM = 4    # arm position (0 plate .. 1 box), gripper-closed flag, at-box flag, box sag (weak count cue)
PROPRIO_DIM = 1   # gripper command (closed = 1)
STATE_DIM = 5     # true state: fries in the box one-hot (0..3+), holding a fry
N_SUBTASKS = 10   # ground-truth sub-tasks: pick (3k), transport (3k+1), release (3k+2) of fry k, done (9)


@dataclass(frozen=True)
class FriesTaskConfig:
    """ticks_per_step: force ticks per policy decision. max_steps: time limit [decisions]. move_per_tick: arm
    speed [track fraction/tick]. miss_prob: range of the per-trial grasp-miss probability.
    drop_prob_per_move: probability that a held fry slips out during one plate-to-box transport. target_count:
    fries that must end in the box. visual_noise: std of the camera-feature noise. box_cue: box sag per fry
    inside (camera units); box_noise: std of the camera noise on it."""

    ticks_per_step: int = 10
    max_steps: int = 70
    move_per_tick: float = 0.025
    miss_prob: tuple[float, float] = (0.1, 0.3)
    drop_prob_per_move: float = 0.15
    target_count: int = 3
    visual_noise: float = 0.03
    box_cue: float = 0.1
    box_noise: float = 0.1

    def __post_init__(self) -> None:
        check_decision_timing(self.ticks_per_step, self.max_steps)
        lo, hi = self.miss_prob
        if not 0 <= lo <= hi < 1:
            raise SimTaskError(f"miss_prob must satisfy 0 <= lo <= hi < 1, got {self.miss_prob}")
        if not 0 <= self.drop_prob_per_move < 1:
            raise SimTaskError(f"drop_prob_per_move must be in [0, 1), got {self.drop_prob_per_move}")
        if not 0 < self.move_per_tick <= 0.5:
            raise SimTaskError(f"move_per_tick must be in (0, 0.5], got {self.move_per_tick}")


class FriesTask:
    """B episodes in lock-step. ``reset(init_seeds, trial_seeds)`` then ``step(actions)`` until
    ``done.all()``. Per decision: measured force (B, ticks_per_step) [N], visual (B, 4), proprio (B, 1).
    After each step, ``tick_count`` / ``tick_phase`` (B, ticks_per_step) int64 hold the fries delivered so far
    and the contact phase (``tactile_data.click_model`` ids) of each tick (the encoder's training labels)."""

    name = "fries"
    actions = ACTIONS
    n_actions = len(ACTIONS)
    visual_dim = VISUAL_DIM
    proprio_dim = PROPRIO_DIM
    state_dim = STATE_DIM
    n_subtasks = N_SUBTASKS

    def __init__(self, config: FriesTaskConfig | None = None) -> None:
        self.cfg = config or FriesTaskConfig()

    def reset(self, init_seeds: np.ndarray, trial_seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """init_seeds (B,) fix the initial arm position; trial_seeds (B,) the rest (miss probability, sensor
        gain and noise). Returns the first observation: visual (B, 4) float32, proprio (B, 1) float32."""
        cfg = self.cfg
        B = len(init_seeds)
        self.B = B
        n_ticks = cfg.max_steps * cfg.ticks_per_step
        self.pos = np.zeros(B)
        self.miss = np.zeros(B)
        self.gain = np.zeros(B)
        self.noise = np.zeros((B, n_ticks), np.float32)
        self.rng = []
        sensor = SensorConfig(dropout_rate_per_tick=0.0)
        for b in range(B):
            r0 = np.random.default_rng(int(init_seeds[b]))
            self.pos[b] = r0.uniform(0.0, 1.0)
            r1 = np.random.default_rng(int(trial_seeds[b]) + 9_999_999)
            self.miss[b] = r1.uniform(*cfg.miss_prob)
            self.gain[b] = 1.0 + sensor.gain_rel_std * r1.standard_normal()
            self.noise[b] = apply_sensor(np.zeros(n_ticks), sensor, r1)[0]
            self.rng.append(r1)
        self.vis_rng = np.random.default_rng(int(trial_seeds[0]) + 54321)
        self.closed = np.zeros(B, bool)
        self.holding = np.zeros(B, bool)
        self.hold_force = np.zeros(B)     # current grip force on the held fry [N]
        self.moved_holding = np.zeros(B, bool)
        self.in_box = np.zeros(B, np.int64)
        self.attempts = np.zeros(B, np.int64)
        self.delivered = np.zeros(B, np.int64)
        self.success = np.zeros(B, bool)
        self.done = np.zeros(B, bool)
        self.done_called = np.zeros(B, bool)
        self.t = 0
        self.tick_count = np.zeros((B, cfg.ticks_per_step), np.int64)
        self.tick_phase = np.zeros((B, cfg.ticks_per_step), np.int64)
        return self.observe()

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera feature (B, 4) float32 with noise, proprio (B, 1) float32 (gripper closed = 1)."""
        cfg = self.cfg
        vis = np.stack([self.pos, self.closed.astype(float), (self.pos >= 1.0).astype(float),
                        np.zeros(self.B)], 1).astype(np.float32)
        vis[:, :3] += cfg.visual_noise * self.vis_rng.standard_normal((self.B, 3)).astype(np.float32)
        vis[:, 3] = cfg.box_cue * self.in_box + cfg.box_noise * self.vis_rng.standard_normal(self.B)
        prop = self.closed.astype(np.float32)[:, None]
        return vis, prop

    def true_state(self) -> np.ndarray:
        """(B, 5) float32 ground truth the tactile history stands for: fries in the box one-hot, holding flag."""
        return progress_state(self.in_box, STATE_DIM - 1, self.holding)

    def subtask(self) -> np.ndarray:
        """(B,) int64 ground-truth sub-task of the coming decision: pick (3k: to the plate, grasp, re-grasp after a
        miss), transport (3k+1: holding, to the box), release (3k+2: holding at the box) of fry k = fries in the
        box, done (9)."""
        k = np.minimum(self.in_box, 3)
        out = np.where(self.holding, np.where(self.pos >= 1.0, 3 * k + 2, 3 * k + 1), 3 * k)
        return np.where(k >= self.cfg.target_count, 9, out).astype(np.int64)

    def _move(self, b: int, goal: float, n: int, tk: np.ndarray, r: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        reach = cfg.move_per_tick * n
        dist = abs(goal - self.pos[b])
        n_move = min(n, int(np.ceil(dist / cfg.move_per_tick - 1e-9)))
        self.pos[b] = goal if dist <= reach else self.pos[b] + np.sign(goal - self.pos[b]) * reach
        if not self.holding[b]:
            return np.zeros(n)
        f = self.hold_force[b] * (1.0 - 0.02 * np.arange(n) / n)           # creep
        if n_move:
            moving = np.arange(n) < n_move
            f = f + moving * 0.03 * np.sin(2 * np.pi * r.uniform(8, 15) * tk + r.uniform(0, 6.3))
            if not self.moved_holding[b]:                                     # lift transient
                f = f + 0.15 * self.hold_force[b] * np.exp(-tk / 0.03)
                self.moved_holding[b] = True
            # slip: an abrupt loss somewhere in the transport (hazard per moving tick)
            p_tick = 1.0 - (1.0 - cfg.drop_prob_per_move) ** (cfg.move_per_tick / 1.0)
            slips = np.flatnonzero(r.random(n_move) < p_tick)
            if slips.size:
                k = max(1, int(slips[0]))
                f[k:] = f[k] * np.exp(-np.arange(n - k) / 0.8)
                self.holding[b] = False
                self.tick_phase[b, k:] = PHASE_UNLOADING
        self.hold_force[b] = f[-1] if self.holding[b] else 0.0
        return np.maximum(f, 0.0)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action chunk (B,) per episode; returns (measured force (B, ticks_per_step) [N], visual,
        proprio)."""
        cfg = self.cfg
        n = cfg.ticks_per_step
        tk = np.arange(n) / 100.0   # seconds into the decision
        force = np.zeros((self.B, n))
        self.tick_count = np.repeat(self.delivered[:, None], n, 1)
        self.tick_phase = np.where(self.holding, PHASE_HOLD, PHASE_FREE)[:, None].repeat(n, 1)
        for b in range(self.B):
            if self.done[b]:
                continue
            a = int(actions[b])
            r = self.rng[b]
            if a in (GOTO_PLATE, GOTO_BOX):
                force[b] = self._move(b, 0.0 if a == GOTO_PLATE else 1.0, n, tk, r)
            elif a == GRASP:
                if not self.closed[b]:
                    self.closed[b] = True
                    if self.pos[b] <= 0.0:
                        self.attempts[b] += 1
                        if r.random() >= self.miss[b]:
                            f_hold = r.uniform(0.3, 0.8)
                            n_ramp = int(r.integers(4, 8))
                            force[b] = f_hold * np.minimum(np.arange(1, n + 1) / n_ramp, 1.0) ** 1.5
                            self.tick_phase[b] = np.where(np.arange(1, n + 1) < n_ramp, PHASE_LOADING, PHASE_HOLD)
                            self.holding[b] = True
                            self.hold_force[b] = f_hold
                            self.moved_holding[b] = False
                elif self.holding[b]:
                    force[b] = self.hold_force[b]
            elif a == RELEASE:
                if self.holding[b]:
                    n_rel = int(r.integers(3, 6))
                    force[b] = self.hold_force[b] * np.maximum(1.0 - np.arange(1, n + 1) / n_rel, 0.0)
                    self.tick_phase[b] = np.where(np.arange(1, n + 1) < n_rel, PHASE_UNLOADING, PHASE_FREE)
                    if self.pos[b] >= 1.0:
                        self.in_box[b] += 1
                        self.delivered[b] += 1
                        self.tick_count[b, n_rel - 1:] += 1
                self.closed[b] = self.holding[b] = False
                self.hold_force[b] = 0.0
            elif a == DONE:
                self.done[b] = self.done_called[b] = True
                self.success[b] = self.in_box[b] == cfg.target_count
        t0 = self.t * n
        meas = self.gain[:, None] * force + self.noise[:, t0:t0 + n]
        self.t += 1
        if self.t >= cfg.max_steps:
            self.done[:] = True
        vis, prop = self.observe()
        return meas.astype(np.float32), vis, prop
    def expert_action(self) -> np.ndarray:
        """Scripted expert with access to the true state (B,) int action ids (used to record demonstrations)."""
        out = np.full(self.B, DONE)
        for b in range(self.B):
            if self.holding[b]:
                out[b] = RELEASE if self.pos[b] >= 1.0 else GOTO_BOX
            elif self.closed[b]:
                out[b] = RELEASE          # missed or dropped: open and try again
            elif self.in_box[b] >= self.cfg.target_count:
                out[b] = DONE
            elif self.pos[b] > 0.0:
                out[b] = GOTO_PLATE
            else:
                out[b] = GRASP
        return out

    def outcomes(self) -> dict[str, float]:
        """Fractions of episodes by how they ended (diagnostics next to the two metrics)."""
        return {
            "success": float(np.mean(self.success)),
            "done_too_early": float(np.mean(self.done_called & (self.in_box < self.cfg.target_count))),
            "too_many_fries": float(np.mean(self.in_box > self.cfg.target_count)),
            "timeout": float(np.mean(~self.done_called)),
        }

    def metrics(self) -> tuple[np.ndarray, np.ndarray]:
        """(global success (B,) bool, atomic success (B,) float in [0, 1])."""
        glob = self.success.copy()
        atomic = np.minimum(self.delivered, self.cfg.target_count) / np.maximum(self.cfg.target_count, self.attempts)
        return glob, atomic
