"""Encoder configuration: one frozen, validated dataclass shared by training, export and firmware.

Every size is a count (no units); times are in seconds or ticks as the field name says. The
defaults are the fingertip encoder used by the demo: one force channel at 100 Hz, a small
two-layer Mamba whose step fits a Cortex-M4F budget.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields

from tacbase.errors import ToolkitError

REVIN_MODES = ("streaming", "window", "none")
# Upper bounds, checked before anything is built: far above a fingertip encoder (the default has ~10 k
# parameters), low enough that a typo or a hostile config file is a one-line error, not a hang.
MAX_SIZES = {"d_model": 4096, "n_layers": 64, "d_state": 256, "d_conv": 16, "expand": 16, "n_channels": 64,
             "scan_chunk": 65536}
MAX_PARAMETERS = 50_000_000


class ConfigError(ToolkitError, ValueError):
    """A configuration value is out of range; the message names the field, the value and the range."""


def _check(cond: bool, name: str, value, allowed: str) -> None:
    if not cond:
        raise ConfigError(f"EncoderConfig.{name} = {value!r} is invalid: expected {allowed}")


@dataclass(frozen=True)
class EncoderConfig:
    """Sizes of the TacMamba encoder (notation of Gu & Dao 2023: D = d_model, E = expand, N = d_state).

    d_model: width of the residual stream per input channel.
    n_layers: stacked pre-norm Mamba blocks.
    d_state: N, SSM state size per inner channel.
    d_conv: kernel of the depthwise causal conv (reference value 4).
    expand: E, d_inner = E * d_model.
    dt_rank: rank of the Delta projection; 0 means the reference's "auto" = ceil(d_model / 16).
    n_channels: force channels; each runs through the shared backbone (channel independence).
    revin: "streaming" (causal EMA statistics, used in training and deployment), "window"
        (Kim et al. 2022 per-window statistics, non-causal, for offline comparison) or "none" (no
        statistics, only the learnable per-channel affine; what the trained checkpoints use, see
        tacmamba/train_config.py).
    revin_tau_s: time constant of the streaming statistics, seconds.
    revin_sigma_floor_N: floor on the normalising standard deviation, newtons, so an idle, noise-only
        signal is not blown up to unit variance.
    sample_rate_hz: tick rate of the sensor stream.
    dt_min, dt_max: range of the log-uniform initial Delta (seconds of the continuous-time model in
        ticks, i.e. dimensionless per tick). dt_min sets the memory horizon: the slowest mode of
        Eq. (2) decays as exp(-dt_min * |A_min| * t) with |A_min| = 1 at init, so its time
        constant is 1 / dt_min ticks. The reference's 1e-3 gives ~1000 ticks (10 s); our default
        1e-4 gives ~10000 ticks (100 s), twice the 5000-tick (50 s) history the paper keeps.
    dt_init_floor: lower clamp of the initial Delta, as in the reference.
    rms_norm_eps: epsilon of RMSNorm.
    scan_chunk: chunk length T of the chunked parallel scan (speed only: a loop of T positions runs over
        all L / T chunks at once, then log2(L / T) doubling levels combine the chunks).
    """

    d_model: int = 16
    n_layers: int = 2
    d_state: int = 16
    d_conv: int = 4
    expand: int = 2
    dt_rank: int = 0
    n_channels: int = 1
    revin: str = "streaming"
    revin_tau_s: float = 30.0
    revin_sigma_floor_N: float = 0.05
    sample_rate_hz: float = 100.0
    dt_min: float = 1e-4
    dt_max: float = 1e-1
    dt_init_floor: float = 1e-5
    rms_norm_eps: float = 1e-5
    scan_chunk: int = 64

    def __post_init__(self) -> None:
        for name in ("d_model", "n_layers", "d_state", "d_conv", "expand", "n_channels", "scan_chunk"):
            v = getattr(self, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, name, v, "an integer >= 1")
        for name, hi in MAX_SIZES.items():
            _check(getattr(self, name) <= hi, name, getattr(self, name), f"an integer in [1, {hi}]")
        _check(isinstance(self.dt_rank, int) and not isinstance(self.dt_rank, bool)
               and 0 <= self.dt_rank <= MAX_SIZES["d_model"], "dt_rank", self.dt_rank,
               f"an integer in [0, {MAX_SIZES['d_model']}] (0 = auto, ceil(d_model / 16))")
        _check(self.parameter_estimate <= MAX_PARAMETERS, "d_model", self.d_model,
               f"a model of at most {MAX_PARAMETERS} parameters (MAX_PARAMETERS); these sizes give "
               f"~{self.parameter_estimate}")
        _check(self.revin in REVIN_MODES, "revin", self.revin, f"one of {REVIN_MODES}")
        for name in ("revin_tau_s", "revin_sigma_floor_N", "sample_rate_hz", "dt_min", "dt_max",
                     "dt_init_floor", "rms_norm_eps"):
            v = getattr(self, name)
            _check(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, name, v, "a finite number > 0")
        _check(self.dt_min < self.dt_max, "dt_min", self.dt_min, f"< dt_max = {self.dt_max}")

    @property
    def parameter_estimate(self) -> int:
        """Parameters of the encoder these sizes build (the count of model_cost.step_cost, from the config)."""
        D, E, N, K = self.d_model, self.d_inner, self.d_state, self.d_conv
        R = self.dt_rank_resolved
        per_layer = D * 2 * E + E * K + E + E * (R + 2 * N) + R * E + E + E * N + E + E * D + D
        return self.n_channels * 2 + 3 * D + self.n_layers * per_layer

    # Derived sizes, named as in the reference implementation.
    @property
    def d_inner(self) -> int:
        return self.expand * self.d_model

    @property
    def dt_rank_resolved(self) -> int:
        return self.dt_rank if self.dt_rank > 0 else math.ceil(self.d_model / 16)

    @property
    def feature_dim(self) -> int:
        """Length of the per-tick feature vector: channels are concatenated after the backbone."""
        return self.n_channels * self.d_model

    @property
    def revin_beta(self) -> float:
        """Per-tick EMA factor of the streaming RevIN statistics: beta = exp(-1 / (tau * fs))."""
        return math.exp(-1.0 / (self.revin_tau_s * self.sample_rate_hz))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> EncoderConfig:
        if not isinstance(data, dict):
            raise ConfigError(f"EncoderConfig: expected a mapping of fields, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"EncoderConfig: unknown field(s) {unknown}; known fields are {sorted(known)}")
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, source: str = "<string>") -> EncoderConfig:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{source}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from exc
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a JSON object of EncoderConfig fields, got {type(data).__name__}")
        return cls.from_dict(data)

    @classmethod
    def load(cls, path) -> EncoderConfig:
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except OSError as exc:
            raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from exc
        return cls.from_json(text, source=str(path))
