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

Atomic success: a pick attempt (a grasp at the plate) counts if that fry is released into the box.
``atomic_success = fries delivered / max(3, attempts)``. Global success: ``done`` with exactly three
fries in the box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_tasks.errors import SimTaskError
from tactile_data.sensor_model import SensorConfig, apply_sensor

ACTIONS = ("goto_plate", "goto_box", "grasp", "release", "done")
GOTO_PLATE, GOTO_BOX, GRASP, RELEASE, DONE = range(5)
VISUAL_DIM = 3    # arm position (0 plate .. 1 box), gripper-closed flag, at-box flag
PROPRIO_DIM = 1   # gripper command (closed = 1)


@dataclass(frozen=True)
class FriesTaskConfig:
    """ticks_per_step: force ticks per policy step. max_steps: time limit. move_per_step: arm
    speed [track fraction/step]. miss_prob: range of the per-trial grasp-miss probability.
    drop_prob_per_step: probability that a held fry slips out per transport step. target_count:
    fries that must end in the box. visual_noise: std of the camera-feature noise."""

    ticks_per_step: int = 10
    max_steps: int = 70
    move_per_step: float = 0.25
    miss_prob: tuple[float, float] = (0.1, 0.3)
    drop_prob_per_step: float = 0.04
    target_count: int = 3
    visual_noise: float = 0.03

    def __post_init__(self) -> None:
        if not 2 <= self.ticks_per_step <= 100:
            raise SimTaskError(f"ticks_per_step must be in 2..100, got {self.ticks_per_step}")
        if not 20 <= self.max_steps <= 1000:
            raise SimTaskError(f"max_steps must be in 20..1000, got {self.max_steps}")
        lo, hi = self.miss_prob
        if not 0 <= lo <= hi < 1:
            raise SimTaskError(f"miss_prob must satisfy 0 <= lo <= hi < 1, got {self.miss_prob}")
        if not 0 <= self.drop_prob_per_step < 1:
            raise SimTaskError(f"drop_prob_per_step must be in [0, 1), got {self.drop_prob_per_step}")


class FriesTask:
    """B episodes in lock-step. ``reset(init_seeds, trial_seeds)`` then ``step(actions)`` until
    ``done.all()``. Per step: measured force (B, ticks_per_step) [N], visual (B, 3), proprio (B, 1)."""

    name = "fries"
    actions = ACTIONS
    n_actions = len(ACTIONS)
    visual_dim = VISUAL_DIM
    proprio_dim = PROPRIO_DIM

    def __init__(self, config: FriesTaskConfig | None = None) -> None:
        self.cfg = config or FriesTaskConfig()

    def reset(self, init_seeds: np.ndarray, trial_seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """init_seeds (B,) fix the initial arm position; trial_seeds (B,) the rest (miss probability, sensor
        gain and noise). Returns the first observation: visual (B, 3) float32, proprio (B, 1) float32."""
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
        return self.observe()

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera feature (B, 3) float32 with noise, proprio (B, 1) float32 (gripper closed = 1)."""
        vis = np.stack([self.pos, self.closed.astype(float), (self.pos >= 1.0).astype(float)], 1).astype(np.float32)
        vis += self.cfg.visual_noise * self.vis_rng.standard_normal(vis.shape).astype(np.float32)
        prop = self.closed.astype(np.float32)[:, None]
        return vis, prop

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action id (B,) per episode; returns (measured force (B, ticks_per_step) [N], visual, proprio)."""
        cfg = self.cfg
        n = cfg.ticks_per_step
        tk = np.arange(n) / 100.0   # seconds into the step
        force = np.zeros((self.B, n))
        for b in range(self.B):
            if self.done[b]:
                continue
            a = int(actions[b])
            r = self.rng[b]
            if a in (GOTO_PLATE, GOTO_BOX):
                goal = 0.0 if a == GOTO_PLATE else 1.0
                d = np.clip(goal - self.pos[b], -cfg.move_per_step, cfg.move_per_step)
                moving = abs(d) > 0
                self.pos[b] += d
                if self.holding[b]:
                    f = self.hold_force[b] * (1.0 - 0.02 * tk / tk[-1])         # creep
                    if moving:
                        f = f + 0.03 * np.sin(2 * np.pi * r.uniform(8, 15) * tk + r.uniform(0, 6.3))
                        if not self.moved_holding[b]:                          # lift transient
                            f = f + 0.15 * self.hold_force[b] * np.exp(-tk / 0.03)
                            self.moved_holding[b] = True
                    if moving and r.random() < cfg.drop_prob_per_step:         # slip: abrupt loss
                        k = int(r.integers(2, n - 2))
                        f[k:] = f[k] * np.exp(-np.arange(n - k) / 0.8)
                        self.holding[b] = False
                    self.hold_force[b] = f[-1] if self.holding[b] else 0.0
                    force[b] = np.maximum(f, 0.0)
            elif a == GRASP:
                if not self.closed[b]:
                    self.closed[b] = True
                    if self.pos[b] <= 0.0:
                        self.attempts[b] += 1
                        if r.random() >= self.miss[b]:
                            f_hold = r.uniform(0.3, 0.8)
                            n_ramp = int(r.integers(4, 8))
                            ramp = f_hold * np.minimum(np.arange(1, n + 1) / n_ramp, 1.0) ** 1.5
                            force[b] = ramp
                            self.holding[b] = True
                            self.hold_force[b] = f_hold
                            self.moved_holding[b] = False
                elif self.holding[b]:
                    force[b] = self.hold_force[b]
            elif a == RELEASE:
                if self.holding[b]:
                    n_rel = int(r.integers(3, 6))
                    force[b] = self.hold_force[b] * np.maximum(1.0 - np.arange(1, n + 1) / n_rel, 0.0)
                    if self.pos[b] >= 1.0:
                        self.in_box[b] += 1
                        self.delivered[b] += 1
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
