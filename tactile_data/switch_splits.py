"""Leave-switches-out split of the measured switch curves: test switches are never seen in training.

The split is drawn once by a fixed seed, per kind, so both the training and the test side hold tactile
switches (whose press clicks) and linear switches (whose press does not). The README's ``unusual`` tactile
curves (a preload dip, a spike artefact: not snap-through clicks) have no defined count label and are left
out of both sides; the ``unusual`` linear curves are ordinary linear presses and are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TactileDataError
from .switch_curves import SwitchCurve, load_switch_curves

SPLIT_SEED = 2121
TEST_FRACTION = 0.25


@dataclass(frozen=True)
class SwitchSplit:
    """Train and test curves of each kind, disjoint by slug. Lists keep the data set's order."""

    train_tactile: tuple[SwitchCurve, ...]
    train_linear: tuple[SwitchCurve, ...]
    test_tactile: tuple[SwitchCurve, ...]
    test_linear: tuple[SwitchCurve, ...]

    @property
    def train(self) -> list[SwitchCurve]:
        return [*self.train_tactile, *self.train_linear]

    @property
    def test(self) -> list[SwitchCurve]:
        return [*self.test_tactile, *self.test_linear]

    def slugs(self) -> dict[str, list[str]]:
        """The split as slugs, for reports: {"train_tactile": [...], ...}."""
        return {k: [c.slug for c in getattr(self, k)]
                for k in ("train_tactile", "train_linear", "test_tactile", "test_linear")}


def counts_as_click(curve: SwitchCurve) -> bool:
    """True for a curve whose full press is a counted click (tactile and not the README's 'unusual' group)."""
    return curve.is_tactile and curve.group != "unusual"


def labelled_curves(curves: list[SwitchCurve] | None = None) -> tuple[list[SwitchCurve], list[SwitchCurve]]:
    """(tactile, linear) curves with a defined count label, in the data set's order."""
    curves = load_switch_curves() if curves is None else list(curves)
    tactile = [c for c in curves if counts_as_click(c)]
    linear = [c for c in curves if not c.is_tactile]
    return tactile, linear


def leave_switches_out(seed: int = SPLIT_SEED, test_fraction: float = TEST_FRACTION,
                       curves: list[SwitchCurve] | None = None) -> SwitchSplit:
    """Split each kind by `seed`: round(test_fraction * n) curves (at least one) go to the test side."""
    if not 0.0 < test_fraction < 1.0:
        raise TactileDataError(f"leave_switches_out: test_fraction={test_fraction!r} must be in (0, 1)")
    rng = np.random.default_rng(seed)
    sides = {}
    for kind, group in zip(("tactile", "linear"), labelled_curves(curves)):
        if len(group) < 2:
            raise TactileDataError(f"leave_switches_out: {len(group)} {kind} curve(s); need >= 2 to split")
        n_test = min(len(group) - 1, max(1, int(round(test_fraction * len(group)))))
        test_idx = set(rng.choice(len(group), n_test, replace=False).tolist())
        sides[f"test_{kind}"] = tuple(c for i, c in enumerate(group) if i in test_idx)
        sides[f"train_{kind}"] = tuple(c for i, c in enumerate(group) if i not in test_idx)
    return SwitchSplit(**sides)
