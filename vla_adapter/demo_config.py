"""The closed-loop demo's configuration (torch-free, so the command line can validate it without loading torch)."""

from __future__ import annotations

from dataclasses import dataclass

from vla_adapter.errors import VlaAdapterError

DEVICES = ("standin", "wire", "qemu")
MAX_POLICY_STEPS = 10_000  # a demo of ~3 h at 1 Hz; the consumer log and the link's timing log grow with it


@dataclass(frozen=True)
class DemoConfig:
    """n_policy_steps: policy (consumer) queries, one per consumer_period_s [s] (~1 Hz).
    device_rate_hz: encoder tick rate [Hz]. embed_width: token width (2048 = Gemma-2B).
    replug_before_step: unplug the device 0.1 s before this policy step for replug_off_s [s] (-1 = never).
    policy_compute_ms: numpy work the policy stand-in does per call, a stand-in for a VLA forward pass [ms].
    device: "standin" (the encoder stepped here), "wire" (replay `wire_file`, the frames a ``firmware_sim run``
    recorded, DIR/states.tacwire) or "qemu" (the firmware of `image_file`, a .fwimg, on the emulated STM32F405);
    None picks "wire" when `wire_file` is given, else "standin".
    checkpoint: trained encoder file of the stand-in (None = seeded random encoder, said so in the output).
    staleness_limit_s: mailbox limit [s]. settle_s: how long the 100 Hz stream runs before the first policy
    step [s]."""

    n_policy_steps: int = 5
    consumer_period_s: float = 1.0
    device_rate_hz: float = 100.0
    embed_width: int = 2048
    replug_before_step: int = 3
    replug_off_s: float = 0.3
    checkpoint: str | None = None
    wire_file: str | None = None
    device: str | None = None
    image_file: str | None = None
    policy_compute_ms: float = 100.0
    staleness_limit_s: float = 0.05
    settle_s: float = 0.3
    seed: int = 0

    def __post_init__(self) -> None:
        if self.device is None:  # resolved once, so closed_loop.json names the device that ran
            object.__setattr__(self, "device", "wire" if self.wire_file else "standin")
        if self.device not in DEVICES:
            raise VlaAdapterError(f"device must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if (self.device == "wire") != bool(self.wire_file):
            raise VlaAdapterError("the wire device replays --wire FILE: give both or neither"
                                  f" (device {self.device!r}, wire_file {self.wire_file!r})")
        if (self.device == "qemu") != bool(self.image_file):
            raise VlaAdapterError("the qemu device runs the firmware of --image X.fwimg: give both or neither"
                                  f" (device {self.device!r}, image_file {self.image_file!r})")
        if self.device == "qemu" and self.checkpoint:
            raise VlaAdapterError("--checkpoint is the stand-in device's encoder; the qemu device runs the encoder "
                                  "of --image (export the checkpoint with python -m encoder_export)")
        if not (isinstance(self.n_policy_steps, int) and 1 <= self.n_policy_steps <= MAX_POLICY_STEPS):
            raise VlaAdapterError(f"n_policy_steps must be an integer in 1..{MAX_POLICY_STEPS}, "
                                  f"got {self.n_policy_steps!r}")
        if not 0.05 <= self.consumer_period_s <= 10:
            raise VlaAdapterError(f"consumer_period_s must be in [0.05, 10] s, got {self.consumer_period_s}")
        if not 1 <= self.device_rate_hz <= 10_000:
            raise VlaAdapterError(f"device_rate_hz must be in [1, 10000] Hz, got {self.device_rate_hz}")
        if not 0 < self.replug_off_s < self.consumer_period_s:
            raise VlaAdapterError(f"replug_off_s must be in (0, consumer_period_s), got {self.replug_off_s}")
        if not 0 <= self.policy_compute_ms <= 10_000:
            raise VlaAdapterError(f"policy_compute_ms must be in [0, 10000] ms, got {self.policy_compute_ms}")
        if not 0 <= self.settle_s <= 10:
            raise VlaAdapterError(f"settle_s must be in [0, 10] s, got {self.settle_s}")

    @property
    def ticks_per_policy_step(self) -> int:
        """Device ticks in one consumer period (100 at 1 Hz over a 100 Hz device)."""
        return int(round(self.consumer_period_s * self.device_rate_hz))
