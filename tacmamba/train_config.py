"""The training recipe: one frozen, validated dataclass of sizes and budgets, and the model it builds.

Windows and episode lengths are in ticks of the 100 Hz stream; learning rates are Adam's. Every size a
user controls is checked against a documented limit here, before any episode is generated or any model
is built, so ``train --window 1000000000`` is a one-line error instead of a 16 GB allocation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from tactile_data.task_generators import BUTTON_PRESSES, TASKS

from .config import REVIN_MODES, ConfigError, EncoderConfig

# the keys of tacmamba.baselines.BASELINES, named here so that a recipe is validated without importing torch
BASELINE_NAMES = ("cnn1d", "lstm", "bilstm", "transformer", "transformer_kv")
MODELS = ("tacmamba", *BASELINE_NAMES)
NON_CAUSAL = ("bilstm",)
AUGMENTATIONS = ("training", "classic")

MAX_WINDOW_TICKS = 100_000       # one training or evaluation window: 1000 s at 100 Hz
MAX_EPISODES = 10_000            # episodes generated for one pool
# all ticks of one pool held in memory (force float32 + three int64 label rows = 28 B/tick): 560 MB
MAX_POOL_TICKS = 20_000_000
MAX_STEPS = 10_000_000


def _fail(name: str, value, expected: str) -> ConfigError:
    return ConfigError(f"TrainConfig.{name} = {value!r} is invalid: expected {expected}")


@dataclass(frozen=True)
class TrainConfig:
    """Sizes and budgets of one training run (Stage 1 + readout). Windows in 100 Hz ticks; lr for Adam."""

    task: str = "button"
    model: str = "tacmamba"
    d_model: int = 16
    n_layers: int = 2
    d_state: int = 8
    revin: str = "none"                  # RevIN mode of every model's front end (EncoderConfig.revin)
    # TacMamba's smallest initial Delta (EncoderConfig.dt_min). 1e-5 held counts longer under the first,
    # short budget, but with the full recipe the encoder's own 1e-4 scored as well (96.8% vs 96.1% on the
    # validation episodes, benchmarks/readout_recipe_study.py), so the default is kept.
    dt_min: float = 1e-4
    # TacMamba's Delta rank (EncoderConfig.dt_rank). The auto rank ceil(16 / 16) = 1 drives all 32
    # channels' Delta (the write gate) from one scalar; rank 4 costs 384 parameters and scored 83.1%
    # against 82.0% in one paired run of the old budget (within seed noise, kept as the cheaper bet).
    dt_rank: int = 4
    baseline_kwargs: tuple = ()          # ((name, value), ...) passed to the baseline constructor
    window_ticks: int = 5000             # long training windows: the evaluation's length and event density
    train_attempts_per_5000: tuple[int, int] = (2, 6)
    n_train_episodes: int = 64
    # curriculum: Stage 1 and the first `short_steps` readout steps use short, dense windows (fast steps
    # that teach event detection: 3-6 presses per 1000-tick window, so counts up to ~7 appear), the
    # rest the long windows (long idle gaps teach retention). Most of the budget goes to the short
    # windows: a 1000-tick step costs ~1/4 of a 5000-tick one and holds about as many presses.
    short_window_ticks: int = 1000
    short_attempts_per_5000: tuple[int, int] = (15, 30)
    n_short_episodes: int = 512
    short_steps: int = 1500
    batch_size: int = 4
    long_batch_size: int = 2             # batch of the long-window readout steps (0 = batch_size)
    stage1_steps: int = 20
    stage2_steps: int = 1800             # readout steps in all (short_steps of them on short windows)
    lr: float = 1e-2                     # 5e-3 left one of two seeds counting overshoots / failed presses
    lr_final_frac: float = 0.1           # cosine decay of the readout-stage learning rate to lr * this
    pairs_per_class: int = 16
    noncausal_pairs_per_class: int = 2
    noncausal_queries: int = 8
    n_count: int = 8
    phase_loss_weight: float = 0.3
    # auxiliary per-tick click-event loss (readout.ClickEventHead, training only): weight and the ticks after a
    # count rise that are positives; 0 = off. In one paired run of 1000 readout steps (d_model 16, bench-generalization
    # splits) it raised out_of_range_slow from 22.0% to 40.8% and leave_switches_out from 79.5% to 85.4% per-tick,
    # and lowered independent_held_out_switches from 63.3% to 51.9% (one seed: within the noise of 8 test episodes)
    click_loss_weight: float = 1.0
    click_window_ticks: int = 5
    # readout tick weights: (1 - u) * Phase-Uniform (Eq. 4) + u * uniform (readout_tick_weights)
    uniform_tick_weight: float = 0.5
    finetune_encoder: bool = True
    use_augmentation: bool = True
    # which augmentation: "training" = tactile_data.augmentation.TRAINING_AUGMENT (time stretch, amplitude,
    # noise, fingertip low-pass, bounded below the generalization benchmark's out-of-range splits), "classic"
    # = the plain AugmentConfig() (amplitude 0.7-1.4, +-20% warp, noise, drift)
    augmentation: str = "training"
    # the button press process of the generated episodes (tactile_data.task_generators.BUTTON_PRESSES)
    button_presses: str = "diverse"
    # share of the diverse process's training switches drawn as warped copies of the measured curves (new
    # travels, bump positions and drop depths: tactile_data.switch_curve_warp); 0 = the measured curves only.
    # Off: with 0.75, at 1800 or 3600 readout steps, 3 seeds, it did not raise leave-switches-out accuracy beyond
    # the run-to-run spread (reports/generalization_ablation_default, rows switch_warp*)
    switch_warp_fraction: float = 0.0
    seed: int = 0
    eval_episodes: int = 16
    eval_ticks: int = 5000
    eval_queries_per_episode: int = 100
    ckpt_every: int = 50

    def __post_init__(self):
        if self.task not in TASKS:
            raise _fail("task", self.task, f"one of {TASKS}")
        if self.model not in MODELS:
            raise _fail("model", self.model, f"one of {MODELS}")
        if self.revin not in REVIN_MODES:
            raise _fail("revin", self.revin, f"one of {REVIN_MODES}")
        if self.augmentation not in AUGMENTATIONS:
            raise _fail("augmentation", self.augmentation, f"one of {AUGMENTATIONS}")
        if self.button_presses not in BUTTON_PRESSES:
            raise _fail("button_presses", self.button_presses, f"one of {BUTTON_PRESSES}")
        if not (isinstance(self.switch_warp_fraction, (int, float)) and 0.0 <= self.switch_warp_fraction <= 1.0):
            raise _fail("switch_warp_fraction", self.switch_warp_fraction, "a fraction in [0, 1]")
        self._check_counts()
        self._check_sizes()
        self._check_rates()
        if self.model == "tacmamba":
            self.encoder_config()   # EncoderConfig's own bounds, before anything is built

    def _check_counts(self) -> None:
        for n in ("d_model", "n_layers", "d_state", "batch_size", "pairs_per_class", "noncausal_pairs_per_class",
                  "noncausal_queries", "eval_episodes", "eval_queries_per_episode", "ckpt_every", "n_train_episodes",
                  "n_short_episodes", "seed", "long_batch_size", "stage1_steps", "stage2_steps", "short_steps",
                  "window_ticks", "short_window_ticks", "eval_ticks", "n_count", "dt_rank", "click_window_ticks"):
            v = getattr(self, n)
            if not isinstance(v, int) or isinstance(v, bool):
                raise _fail(n, v, "an integer")
        for n in ("d_model", "n_layers", "d_state", "batch_size", "pairs_per_class", "noncausal_pairs_per_class",
                  "noncausal_queries", "eval_episodes", "eval_queries_per_episode", "ckpt_every", "n_train_episodes",
                  "n_short_episodes"):
            if getattr(self, n) < 1:
                raise _fail(n, getattr(self, n), "an integer >= 1")
        for n in ("seed", "long_batch_size", "stage1_steps", "stage2_steps", "short_steps", "dt_rank"):
            if getattr(self, n) < 0:
                raise _fail(n, getattr(self, n), "an integer >= 0")
        for n in ("stage1_steps", "stage2_steps", "short_steps"):
            if getattr(self, n) > MAX_STEPS:
                raise _fail(n, getattr(self, n), f"<= {MAX_STEPS} (MAX_STEPS)")
        if not 2 <= self.n_count <= 64:
            raise _fail("n_count", self.n_count, "an integer in [2, 64]")

    def _check_sizes(self) -> None:
        for n in ("window_ticks", "short_window_ticks", "eval_ticks"):
            if not 500 <= getattr(self, n) <= MAX_WINDOW_TICKS:
                raise _fail(n, getattr(self, n), f"ticks in [500, {MAX_WINDOW_TICKS}] (MAX_WINDOW_TICKS)")
        for n in ("n_train_episodes", "n_short_episodes", "eval_episodes"):
            if getattr(self, n) > MAX_EPISODES:
                raise _fail(n, getattr(self, n), f"<= {MAX_EPISODES} episodes (MAX_EPISODES)")
        for n_eps, n_ticks in (("n_train_episodes", "window_ticks"), ("n_short_episodes", "short_window_ticks"),
                               ("eval_episodes", "eval_ticks")):
            total = getattr(self, n_eps) * getattr(self, n_ticks)
            if total > MAX_POOL_TICKS:
                raise _fail(n_eps, getattr(self, n_eps),
                            f"{n_eps} x {n_ticks} = {total} ticks <= {MAX_POOL_TICKS} (MAX_POOL_TICKS, "
                            "the episodes held in memory at once)")
        # sampling windows without replacement: a batch cannot be larger than the pool it is drawn from
        if self.batch_size > self.n_short_episodes:
            raise _fail("batch_size", self.batch_size,
                        f"<= n_short_episodes = {self.n_short_episodes} (each batch draws distinct short windows)")
        long_steps = self.stage2_steps - min(self.short_steps, self.stage2_steps)
        if long_steps and self.long_batch > self.n_train_episodes:
            raise _fail("n_train_episodes", self.n_train_episodes,
                        f">= the long-window batch ({self.long_batch}): each of the {long_steps} long readout "
                        "steps draws distinct long windows")
        if self.eval_queries_per_episode > self.eval_ticks:
            raise _fail("eval_queries_per_episode", self.eval_queries_per_episode,
                        f"<= eval_ticks = {self.eval_ticks} (distinct query ticks per episode)")
        for n in ("train_attempts_per_5000", "short_attempts_per_5000"):
            v = getattr(self, n)
            if (len(v) != 2 or not all(isinstance(a, int) and not isinstance(a, bool) for a in v)
                    or not 0 <= v[0] <= v[1] <= 1000):
                raise _fail(n, v, "(lo, hi) integers with 0 <= lo <= hi <= 1000")

    def _check_rates(self) -> None:
        if not 0 <= self.uniform_tick_weight <= 1:
            raise _fail("uniform_tick_weight", self.uniform_tick_weight, "a number in [0, 1]")
        if not 0 < self.dt_min < 0.1:
            raise _fail("dt_min", self.dt_min, "a number in (0, 0.1)")
        if not 0 < self.lr_final_frac <= 1:
            raise _fail("lr_final_frac", self.lr_final_frac, "a number in (0, 1]")
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and 0 < self.lr <= 10):
            raise _fail("lr", self.lr, "a finite number in (0, 10]")
        for n in ("phase_loss_weight", "click_loss_weight"):
            if not (math.isfinite(getattr(self, n)) and getattr(self, n) >= 0):
                raise _fail(n, getattr(self, n), "a finite number >= 0")
        if not 1 <= self.click_window_ticks <= 100:
            raise _fail("click_window_ticks", self.click_window_ticks, "an integer in [1, 100]")

    def augment_config(self):
        """The :class:`~tactile_data.augmentation.AugmentConfig` applied to training windows, or None."""
        from tactile_data.augmentation import TRAINING_AUGMENT, AugmentConfig
        if not self.use_augmentation:
            return None
        return TRAINING_AUGMENT if self.augmentation == "training" else AugmentConfig()

    @property
    def long_batch(self) -> int:
        """Batch size of the long-window readout steps."""
        return self.long_batch_size if self.long_batch_size >= 1 else self.batch_size

    def encoder_config(self) -> EncoderConfig:
        """The :class:`EncoderConfig` of the TacMamba this recipe trains (validated, nothing built)."""
        return EncoderConfig(d_model=self.d_model, n_layers=self.n_layers, d_state=self.d_state, revin=self.revin,
                             dt_min=self.dt_min, dt_rank=self.dt_rank)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["baseline_kwargs"] = [list(kv) for kv in self.baseline_kwargs]
        d["train_attempts_per_5000"] = list(self.train_attempts_per_5000)
        d["short_attempts_per_5000"] = list(self.short_attempts_per_5000)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown fields are a :class:`ConfigError` naming them."""
        if not isinstance(d, dict):
            raise ConfigError(f"TrainConfig: expected a mapping of fields, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"TrainConfig: unknown field(s) {unknown}")
        d = dict(d)
        try:
            d["baseline_kwargs"] = tuple(tuple(kv) for kv in d.get("baseline_kwargs", ()))
            for k in ("train_attempts_per_5000", "short_attempts_per_5000"):
                if k in d:
                    d[k] = tuple(d[k])
        except TypeError as exc:
            raise ConfigError(f"TrainConfig: malformed sequence field ({exc})") from None
        return cls(**d)


def with_overrides(cfg: TrainConfig, **kw) -> TrainConfig:
    """`cfg` with every keyword that is not None replaced (the CLI's optional flags)."""
    return replace(cfg, **{k: v for k, v in kw.items() if v is not None})


def build_model(cfg: TrainConfig):
    """The untrained model `cfg` names: a TacMamba encoder or a baseline with the same front end.

    Every model maps force (B, L, C) [N] to per-tick features (B, L, feature_dim).
    """
    from .baselines import build_baseline
    from .encoder import TacMambaEncoder

    if cfg.model == "tacmamba":
        return TacMambaEncoder(cfg.encoder_config())
    model = build_baseline(cfg.model, **dict(cfg.baseline_kwargs))
    if cfg.revin != "streaming":
        # the baselines are built with streaming RevIN: swap in the shared front end with this RevIN mode
        from .baselines.front_end import ChannelFrontEnd
        front = model.front
        model.front = ChannelFrontEnd(front.n_channels, front.embed.out_features, EncoderConfig(revin=cfg.revin))
    return model


def n_params(m) -> int:
    """Number of trainable scalars of a torch module."""
    return sum(p.numel() for p in m.parameters())
