"""Simulated Deformable Clothes Folding (paper Sec. IV-C, Task 3), batched over episodes.

The workflow of the paper: four folds (top, bottom, right, left), then the garment goes into a basket. Each fold
is an approach, a pinch and the fold: the fingertip, lowered onto the table, slides toward the garment's edge
(``slide`` chunks); the edge is felt as a step in the normal force (the fabric's thickness) with a short
transient as the fingertip rides onto it; the fingers must close (``pinch``) right after the edge was felt.

* Pinching before the edge: the fingers close on the table, "failed to grasp" (an atomic failure; the gripper
  must open and the approach continue).
* Pinching after sliding on past the edge (more than ``grasp_window`` beyond it): the fingers gather a bunch of
  fabric and squeeze it with too much force, "crumpled" (an atomic failure; the fold still happens).
* Vision (the paper's "ambiguous visual wrinkles"): the camera sees the garment's folded sides (the fold count is
  visible) and the distance to the edge only through wrinkle noise of std ``edge_noise``: a weak cue, so a
  vision-only policy can fold but pinches at the wrong place often. Whether the edge was crossed inside the
  last chunk is only in the force.

Decisions are action chunks of ``ticks_per_step`` ticks (100 = the paper's 1 Hz System 2): a slide chunk moves
``slide_per_tick`` per tick for the whole decision, so at 1 Hz the edge is crossed somewhere inside a chunk and
the next decision must pinch from the tactile history (``grasp_window`` covers one 1 Hz chunk past the edge).

Global success: four folds, then ``place`` and ``done``. Atomic success: clean pinches / max(4, pinches), a clean
pinch closing within ``grasp_window`` past the edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_tasks.decision_timing import check_decision_timing
from sim_tasks.errors import SimTaskError
from sim_tasks.true_state import progress_state
from tactile_data.click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING
from tactile_data.sensor_model import SensorConfig, apply_sensor

ACTIONS = ("slide", "pinch", "fold", "open", "place", "done")
SLIDE, PINCH, FOLD, OPEN, PLACE, DONE = range(6)
N_FOLDS = 4
VISUAL_DIM = 8    # folds done one-hot (0..4), seen distance to the edge (wrinkle noise), gripper closed, placed
PROPRIO_DIM = 2   # gripper command (closed = 1), fingertip slide position / 4
STATE_DIM = 7     # true state: folds done one-hot (0..4), edge crossed on this approach, holding fabric
N_SUBTASKS = 10   # ground-truth sub-tasks: approach (2k) and pinch + fold (2k+1) of fold k, place (8), done (9)


@dataclass(frozen=True)
class ClothTaskConfig:
    """ticks_per_step: force ticks per decision. max_steps: time limit [decisions]. slide_per_tick: fingertip
    speed [edge-distance units / tick]. edge_distance: range of the random distance from the approach start to the
    edge [units]. grasp_window: how far past the edge a pinch still grasps cleanly [units]. edge_noise: std of the
    camera's edge-distance estimate [units]. visual_noise: std of the other camera features."""

    ticks_per_step: int = 10
    max_steps: int = 300
    slide_per_tick: float = 0.005
    edge_distance: tuple[float, float] = (1.0, 3.0)
    grasp_window: float = 0.6
    edge_noise: float = 0.5
    visual_noise: float = 0.03

    def __post_init__(self) -> None:
        check_decision_timing(self.ticks_per_step, self.max_steps)
        lo, hi = self.edge_distance
        if not 0.1 <= lo <= hi <= 10:
            raise SimTaskError(f"edge_distance must satisfy 0.1 <= lo <= hi <= 10, got {self.edge_distance}")
        if not 0 < self.slide_per_tick * self.ticks_per_step <= self.grasp_window:
            # one chunk past the edge must still leave a clean pinch possible
            raise SimTaskError(f"slide_per_tick x ticks_per_step = {self.slide_per_tick * self.ticks_per_step} must "
                               f"be in (0, grasp_window = {self.grasp_window}]")
        if not (0 <= self.edge_noise <= 5 and 0 <= self.visual_noise <= 1):
            raise SimTaskError(f"edge_noise in [0, 5] and visual_noise in [0, 1] expected, got {self.edge_noise}, "
                               f"{self.visual_noise}")


class ClothTask:
    """B episodes in lock-step. ``reset(init_seeds, trial_seeds)`` then ``step(actions)`` until ``done.all()``.
    Per decision: measured force (B, ticks_per_step) [N], visual (B, 8), proprio (B, 2); ``tick_count`` /
    ``tick_phase`` (B, ticks_per_step) int64: edges felt so far and the contact phase of each tick."""

    name = "cloth"
    actions = ACTIONS
    n_actions = len(ACTIONS)
    visual_dim = VISUAL_DIM
    proprio_dim = PROPRIO_DIM
    state_dim = STATE_DIM
    n_subtasks = N_SUBTASKS

    def __init__(self, config: ClothTaskConfig | None = None) -> None:
        self.cfg = config or ClothTaskConfig()

    def reset(self, init_seeds: np.ndarray, trial_seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """init_seeds (B,) fix the garment (the four edge distances); trial_seeds (B,) the rest (contact forces,
        sensor gain and noise). Returns the first observation."""
        cfg = self.cfg
        B = len(init_seeds)
        self.B = B
        n_ticks = cfg.max_steps * cfg.ticks_per_step
        self.edges = np.zeros((B, N_FOLDS))
        self.f_table = np.zeros(B)
        self.f_fabric = np.zeros(B)
        self.gain = np.zeros(B)
        self.noise = np.zeros((B, n_ticks), np.float32)
        self.rng = []
        sensor = SensorConfig(dropout_rate_per_tick=0.0)
        for b in range(B):
            r0 = np.random.default_rng(int(init_seeds[b]) + 31_337)
            self.edges[b] = r0.uniform(*cfg.edge_distance, N_FOLDS)
            r1 = np.random.default_rng(int(trial_seeds[b]) + 4_242_424)
            self.f_table[b] = r1.uniform(0.15, 0.3)       # normal force sliding on the table [N]
            self.f_fabric[b] = r1.uniform(0.05, 0.12)     # extra force on the fabric's thickness [N]
            self.gain[b] = 1.0 + sensor.gain_rel_std * r1.standard_normal()
            self.noise[b] = apply_sensor(np.zeros(n_ticks), sensor, r1)[0]
            self.rng.append(r1)
        self.vis_rng = np.random.default_rng(int(trial_seeds[0]) + 777)
        self.s = np.zeros(B)                  # fingertip slide position on this approach [units]
        self.down = np.zeros(B, bool)         # fingertip on the table / fabric
        self.folds = np.zeros(B, np.int64)
        self.closed = np.zeros(B, bool)
        self.holding = np.zeros(B, bool)
        self.hold_force = np.zeros(B)
        self.crumpled_now = np.zeros(B, bool)
        self.pinches = np.zeros(B, np.int64)
        self.clean = np.zeros(B, np.int64)
        self.n_failed_grasp = np.zeros(B, np.int64)
        self.n_crumpled = np.zeros(B, np.int64)
        self.edges_felt = np.zeros(B, np.int64)
        self.placed = np.zeros(B, bool)
        self.misplaced = np.zeros(B, bool)
        self.success = np.zeros(B, bool)
        self.done = np.zeros(B, bool)
        self.done_called = np.zeros(B, bool)
        self.t = 0
        self.tick_count = np.zeros((B, cfg.ticks_per_step), np.int64)
        self.tick_phase = np.zeros((B, cfg.ticks_per_step), np.int64)
        return self.observe()

    def _edge(self) -> np.ndarray:
        return self.edges[np.arange(self.B), np.minimum(self.folds, N_FOLDS - 1)]

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera feature (B, 8) float32, proprio (B, 2) float32."""
        cfg, B = self.cfg, self.B
        vis = np.zeros((B, VISUAL_DIM), np.float32)
        vis[np.arange(B), np.minimum(self.folds, N_FOLDS)] = 1.0
        vis[:, 6] = self.closed
        vis[:, 7] = self.placed
        vis += cfg.visual_noise * self.vis_rng.standard_normal(vis.shape).astype(np.float32)
        vis[:, 5] = (self._edge() - self.s + cfg.edge_noise * self.vis_rng.standard_normal(B)) / 2.0
        prop = np.stack([self.closed.astype(float), self.s / 4.0], 1).astype(np.float32)
        return vis, prop

    def true_state(self) -> np.ndarray:
        """(B, 7) float32: folds done one-hot, edge crossed on this approach, holding fabric."""
        return progress_state(self.folds, N_FOLDS + 1, self.s >= self._edge(), self.holding)

    def subtask(self) -> np.ndarray:
        """(B,) int64 ground-truth sub-task of the coming decision: approach of fold k (2k), pinch and fold of
        fold k (2k+1, once the edge is crossed or the fabric held), place (8), done (9)."""
        k = np.minimum(self.folds, N_FOLDS)
        out = np.where(self.holding | (self.s >= self._edge()), 2 * k + 1, 2 * k)
        return np.where(k >= N_FOLDS, np.where(self.placed, 9, 8), out).astype(np.int64)

    def _slide(self, b: int, n: int, r: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        if self.closed[b]:
            return np.full(n, self.hold_force[b])  # sliding with closed fingers: nothing new is felt
        s = self.s[b] + cfg.slide_per_tick * np.arange(1, n + 1)
        e = self.edges[b, min(self.folds[b], N_FOLDS - 1)]
        on = s >= e
        f = self.f_table[b] + self.f_fabric[b] * on + 0.01 * np.sin(2 * np.pi * 17 * np.arange(n) / 100.0) * on
        crossed = np.flatnonzero(on & (s - cfg.slide_per_tick < e))
        if crossed.size:                                     # riding onto the edge: a short transient
            k = int(crossed[0])
            f[k:] += 2.0 * self.f_fabric[b] * np.exp(-np.arange(n - k) / 3.0)
            self.edges_felt[b] += 1
            self.tick_count[b, k:] += 1
        if not self.down[b]:                                 # lowering onto the table
            f *= np.minimum(np.arange(1, n + 1) / 5.0, 1.0)
            self.down[b] = True
        self.s[b] = s[-1]
        self.tick_phase[b] = PHASE_HOLD
        return f

    def _pinch(self, b: int, n: int, r: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        if self.closed[b]:
            return np.full(n, self.hold_force[b])
        self.closed[b] = True
        self.pinches[b] += 1
        past = self.s[b] - self.edges[b, min(self.folds[b], N_FOLDS - 1)]
        ramp = np.minimum(np.arange(1, n + 1) / int(r.integers(4, 8)), 1.0)
        base = self.f_table[b] if self.down[b] else 0.0
        if past < 0 or self.folds[b] >= N_FOLDS:             # closing on the table: nothing between the fingers
            self.n_failed_grasp[b] += 1
            self.tick_phase[b] = PHASE_UNLOADING
            self.hold_force[b] = 0.0
            return base * (1.0 - ramp)
        self.holding[b] = True
        self.crumpled_now[b] = past > cfg.grasp_window
        if self.crumpled_now[b]:                             # a bunch of fabric squeezed hard
            self.n_crumpled[b] += 1
            self.hold_force[b] = r.uniform(0.7, 1.0)
        else:
            self.clean[b] += 1
            self.hold_force[b] = r.uniform(0.25, 0.4)
        self.tick_phase[b] = PHASE_LOADING
        return base + (self.hold_force[b] - base) * ramp ** 1.5

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply one action chunk (B,) per episode; returns (measured force (B, ticks_per_step) [N], visual,
        proprio)."""
        cfg = self.cfg
        n = cfg.ticks_per_step
        force = np.zeros((self.B, n))
        self.tick_count = np.repeat(self.edges_felt[:, None], n, 1)
        self.tick_phase = np.where(self.down | self.holding, PHASE_HOLD, PHASE_FREE)[:, None].repeat(n, 1)
        for b in range(self.B):
            if self.done[b]:
                continue
            a = int(actions[b])
            r = self.rng[b]
            if a == SLIDE:
                force[b] = self._slide(b, n, r)
            elif a == PINCH:
                force[b] = self._pinch(b, n, r)
            elif a in (FOLD, OPEN):
                # fold: lift, carry the held edge over and let go; open: let go where it is. Either way the
                # fingertip leaves the surface and the next approach starts from its beginning
                if self.holding[b]:
                    n_rel = int(r.integers(20, 40)) if a == FOLD else int(r.integers(3, 6))
                    force[b] = self.hold_force[b] * np.maximum(1.0 - np.arange(1, n + 1) / max(n_rel, 1), 0.0)
                    self.tick_phase[b] = np.where(np.arange(1, n + 1) < n_rel, PHASE_UNLOADING, PHASE_FREE)
                    if a == FOLD:
                        self.folds[b] += 1
                else:
                    self.tick_phase[b] = PHASE_FREE
                if a == FOLD or self.holding[b]:
                    self.s[b] = 0.0
                self.closed[b] = self.holding[b] = self.down[b] = False
                self.hold_force[b] = 0.0
            elif a == PLACE:
                if self.folds[b] >= N_FOLDS:
                    self.placed[b] = True
                else:
                    self.misplaced[b] = True
            elif a == DONE:
                self.done[b] = self.done_called[b] = True
                self.success[b] = self.placed[b] and not self.misplaced[b]
        t0 = self.t * n
        meas = self.gain[:, None] * force + self.noise[:, t0:t0 + n]
        self.t += 1
        if self.t >= cfg.max_steps:
            self.done[:] = True
        vis, prop = self.observe()
        return meas.astype(np.float32), vis, prop

    def expert_action(self) -> np.ndarray:
        """Scripted expert with access to the true state (B,) int action ids."""
        out = np.full(self.B, DONE)
        crossed = self.s >= self._edge()
        for b in range(self.B):
            if self.holding[b]:
                out[b] = FOLD
            elif self.closed[b]:
                out[b] = OPEN
            elif self.folds[b] >= N_FOLDS:
                out[b] = DONE if self.placed[b] else PLACE
            else:
                out[b] = PINCH if crossed[b] else SLIDE
        return out

    def outcomes(self) -> dict[str, float]:
        """Fractions of episodes by how they ended, and of pinches by their atomic failure."""
        n_pinch = max(1, int(self.pinches.sum()))
        return {
            "success": float(np.mean(self.success)),
            "placed_unfolded": float(np.mean(self.misplaced)),
            "timeout": float(np.mean(~self.done_called)),
            "pinches_failed_to_grasp": float(self.n_failed_grasp.sum() / n_pinch),
            "pinches_crumpled": float(self.n_crumpled.sum() / n_pinch),
        }

    def metrics(self) -> tuple[np.ndarray, np.ndarray]:
        """(global success (B,) bool, atomic success (B,) float in [0, 1])."""
        return self.success.copy(), self.clean / np.maximum(N_FOLDS, self.pinches)
