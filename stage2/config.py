"""The Stage-2 bench's configuration: demonstrations, encoder, behaviour-cloning budget, evaluation protocol."""

from __future__ import annotations

from dataclasses import dataclass

from sim_tasks import MAX_DEMOS, TASKS
from sim_tasks.registry import POLICY_HZ
from stage2.errors import Stage2Error

# rows of the report: the scripted expert (true state, no learning), a policy trained on the ground-truth
# count / phase instead of h_t (the ceiling of policy + task), then the paper's three variants
VARIANTS = ("expert", "true_state", "vision_only", "tactile_uniform", "tactile_phase_uniform")
TRAINED_VARIANTS = VARIANTS[1:]
PHASE_SOURCES = ("subtask", "events", "force")
ENCODER_SOURCES = ("sim", "random")
MAX_TRAIN_STEPS = 1_000_000   # behaviour-cloning steps of the last checkpoint
HELDOUT_DEMOS = 32            # held-out demonstrations the sim encoder is scored on
MAX_EVAL_EPISODES = 10_000    # n_positions x n_trials; a rollout batch holds every episode's force noise


@dataclass(frozen=True)
class BenchConfig:
    """task: one of ``sim_tasks.TASKS``. n_demos: expert episodes for training. train_steps: checkpoints
    evaluated, strictly ascending [behaviour-cloning steps] of one cosine learning-rate run to the last of them
    (lr -> lr * lr_final_frac). batch_size, lr: behaviour cloning. width: stand-in VLA / z_tac width (the real
    pi0 uses 2048). n_positions x n_trials: evaluation episodes per training seed; n_seeds: training seeds per
    point (seed, seed + 1, ...). policy_hz: decisions per second (1: one 100-tick action chunk per decision, the
    paper's System 2; 10). phases: what Phase-Uniform Sampling draws phases from ("subtask": the simulator's
    ground-truth sub-tasks; "events": contact + action events; "force": the Stage-1 force-only segmentation).
    encoder: without a checkpoint, "sim" trains Stage 1 + readout on the task simulator's own force streams
    (``encoder_demos`` demonstrations, ``encoder_stage1_steps`` + ``encoder_readout_steps`` steps), "random" keeps
    a seeded random initialisation. checkpoint: a trained encoder file (then nothing is trained). max_steps: task
    time limit override [decisions] (None: the task's default at the policy rate)."""

    task: str = "button"
    n_demos: int = 200
    train_steps: tuple[int, ...] = (250, 500, 1000, 2000)
    batch_size: int = 64
    lr: float = 1e-3
    lr_final_frac: float = 0.05
    width: int = 64
    n_positions: int = 50
    n_trials: int = 2
    n_seeds: int = 3
    seed: int = 0
    policy_hz: int = 1
    phases: str = "subtask"
    encoder: str = "sim"
    # the count head on 32 held-out button demonstrations (no augmentation): 94.9 % tick accuracy with 96
    # demonstrations x 1600 readout steps, 97.9 % with 256 x 2400; the misses sit on a few switch curves
    encoder_demos: int = 256
    encoder_stage1_steps: int = 20
    encoder_readout_steps: int = 3200
    checkpoint: str | None = None
    max_steps: int | None = None

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise Stage2Error(f"task must be one of {TASKS}, got {self.task!r}")
        if not 10 <= self.n_demos <= MAX_DEMOS or not 8 <= self.encoder_demos <= MAX_DEMOS:
            raise Stage2Error(f"n_demos must be in 10..{MAX_DEMOS} and encoder_demos in 8..{MAX_DEMOS}, got "
                              f"{self.n_demos}, {self.encoder_demos}")
        steps = tuple(self.train_steps)
        if (not steps or any(s <= 0 for s in steps) or list(steps) != sorted(set(steps))
                or steps[-1] > MAX_TRAIN_STEPS):
            raise Stage2Error(f"train_steps must be positive, strictly ascending and at most {MAX_TRAIN_STEPS}, "
                              f"got {steps}")
        if not 1 <= self.batch_size <= 65_536 or not 0 < self.lr < 1 or not 0 < self.lr_final_frac <= 1:
            raise Stage2Error(f"batch_size must be in 1..65536, lr in (0, 1), lr_final_frac in (0, 1], got "
                              f"{self.batch_size}, {self.lr}, {self.lr_final_frac}")
        if not 4 <= self.width <= 2048 or self.width % 4:
            raise Stage2Error(f"width must be a multiple of 4 (attention heads) in 4..2048, got {self.width}")
        if self.n_positions < 1 or self.n_trials < 1 or self.episodes > MAX_EVAL_EPISODES:
            raise Stage2Error(f"n_positions and n_trials must be >= 1 with n_positions x n_trials <= "
                              f"{MAX_EVAL_EPISODES}, got {self.n_positions} x {self.n_trials}")
        if not 1 <= self.n_seeds <= 20:
            raise Stage2Error(f"n_seeds must be in 1..20, got {self.n_seeds}")
        if self.policy_hz not in POLICY_HZ:
            raise Stage2Error(f"policy_hz must be one of {POLICY_HZ}, got {self.policy_hz}")
        if self.phases not in PHASE_SOURCES or self.encoder not in ENCODER_SOURCES:
            raise Stage2Error(f"phases must be one of {PHASE_SOURCES} and encoder one of {ENCODER_SOURCES}, got "
                              f"{self.phases!r}, {self.encoder!r}")
        if not 0 <= self.encoder_stage1_steps <= 100_000 or not 0 <= self.encoder_readout_steps <= 100_000:
            raise Stage2Error(f"encoder steps must be in 0..100000, got {self.encoder_stage1_steps}, "
                              f"{self.encoder_readout_steps}")

    @property
    def episodes(self) -> int:
        """Evaluation episodes per training seed and point."""
        return self.n_positions * self.n_trials

    def command(self) -> str:
        """The command line that reruns this configuration (stored in the report)."""
        d = BenchConfig()
        extra = [f"--{flag} {v}" for flag, v, default in (
            ("positions", self.n_positions, d.n_positions), ("trials", self.n_trials, d.n_trials),
            ("seeds", self.n_seeds, d.n_seeds), ("policy-hz", self.policy_hz, d.policy_hz),
            ("phases", self.phases, d.phases), ("encoder", self.encoder, d.encoder),
            ("encoder-demos", self.encoder_demos, d.encoder_demos),
            ("encoder-stage1-steps", self.encoder_stage1_steps, d.encoder_stage1_steps),
            ("encoder-readout-steps", self.encoder_readout_steps, d.encoder_readout_steps),
            ("width", self.width, d.width), ("max-steps", self.max_steps, d.max_steps),
            ("seed", self.seed, d.seed)) if v != default]
        return (f"python -m stage2 bench --task {self.task} --steps {','.join(map(str, self.train_steps))} "
                f"--demos {self.n_demos}" + (f" --checkpoint {self.checkpoint}" if self.checkpoint else "")
                + "".join(f" {e}" for e in extra))
