"""The Stage-2 bench's configuration: demonstrations, behaviour-cloning budget, evaluation protocol."""

from __future__ import annotations

from dataclasses import dataclass

from sim_tasks import MAX_DEMOS, TASKS
from stage2.errors import Stage2Error

VARIANTS = ("vision_only", "tactile_uniform", "tactile_phase_uniform")
MAX_TRAIN_STEPS = 1_000_000   # behaviour-cloning steps of the last checkpoint
MAX_EVAL_EPISODES = 10_000    # n_positions x n_trials; a rollout batch holds every episode's force noise


@dataclass(frozen=True)
class BenchConfig:
    """task: one of ``sim_tasks.TASKS``. n_demos: expert episodes for training. train_steps: checkpoints
    evaluated, strictly ascending [behaviour-cloning steps]. batch_size, lr: behaviour cloning. width: stand-in
    VLA / z_tac width (the real pi0 uses 2048). n_positions x n_trials: evaluation episodes (paper: 10 x 5 = 50).
    seed: everything is seeded. checkpoint: trained encoder (None: seeded random). max_steps: task time limit
    override [policy steps] (None: the task's default)."""

    task: str = "button"
    n_demos: int = 200
    train_steps: tuple[int, ...] = (250, 500, 1000, 2000, 4000)
    batch_size: int = 64
    lr: float = 1e-3
    width: int = 64
    n_positions: int = 10
    n_trials: int = 5
    seed: int = 0
    checkpoint: str | None = None
    max_steps: int | None = None

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise Stage2Error(f"task must be one of {TASKS}, got {self.task!r}")
        if not 10 <= self.n_demos <= MAX_DEMOS:
            raise Stage2Error(f"n_demos must be in 10..{MAX_DEMOS}, got {self.n_demos}")
        steps = tuple(self.train_steps)
        if (not steps or any(s <= 0 for s in steps) or list(steps) != sorted(set(steps))
                or steps[-1] > MAX_TRAIN_STEPS):
            raise Stage2Error(f"train_steps must be positive, strictly ascending and at most {MAX_TRAIN_STEPS}, "
                              f"got {steps}")
        if not 1 <= self.batch_size <= 65_536 or not 0 < self.lr < 1:
            raise Stage2Error(f"batch_size must be in 1..65536 and lr in (0, 1), got {self.batch_size}, {self.lr}")
        if not 4 <= self.width <= 2048 or self.width % 4:
            raise Stage2Error(f"width must be a multiple of 4 (attention heads) in 4..2048, got {self.width}")
        if self.n_positions < 1 or self.n_trials < 1 or self.episodes > MAX_EVAL_EPISODES:
            raise Stage2Error(f"n_positions and n_trials must be >= 1 with n_positions x n_trials <= "
                              f"{MAX_EVAL_EPISODES}, got {self.n_positions} x {self.n_trials}")

    @property
    def episodes(self) -> int:
        """Evaluation episodes per point."""
        return self.n_positions * self.n_trials

    def command(self) -> str:
        """The command line that reruns this configuration (stored in the report)."""
        d = BenchConfig()
        extra = [f"--{flag} {v}" for flag, v, default in (
            ("positions", self.n_positions, d.n_positions), ("trials", self.n_trials, d.n_trials),
            ("width", self.width, d.width), ("max-steps", self.max_steps, d.max_steps),
            ("seed", self.seed, d.seed)) if v != default]
        return (f"python -m stage2 bench --task {self.task} --steps {','.join(map(str, self.train_steps))} "
                f"--demos {self.n_demos}" + (f" --checkpoint {self.checkpoint}" if self.checkpoint else "")
                + "".join(f" {e}" for e in extra))
