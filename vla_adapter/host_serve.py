"""The host command for a real fingertip: serial link -> mailbox -> projector -> openpi client at the policy
rate, printing link health (``python -m vla_adapter serve --port /dev/serial/by-id/... --policy-host H
--policy-port P``).

The state length D is taken from the device's first frame. The projector is a saved ``TactileProjector``
state dict (``--projector``; its shapes give D, the token width and count) or a seeded random one, said so. The
request carries the DROID-style observation with blank images (``openpi_observations``): this command checks
the device, the link and the token path end to end; a robot sends its own observation through
``TactilePolicyClient`` in Python. Latencies are excess latencies over the fastest frame (``clock_offset``):
the device clock is not the host's.
"""

from __future__ import annotations

import pickle
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vla_adapter.errors import VlaAdapterError
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_observations import droid_observation
from vla_adapter.projector import ProjectorConfig, TactileProjector
from vla_adapter.serial_link import LinkConfig, SerialLink
from vla_adapter.tactile_policy import TactilePolicyClient

MAX_STEPS = 10_000_000


@dataclass(frozen=True)
class ServeConfig:
    """port: serial device path. baudrate [bit/s] (USB CDC ignores it). policy_host / policy_port: the openpi
    server. policy_hz: policy queries per second [Hz]. steps: queries before stopping (0: until Ctrl-C).
    embed_width: token width W of a random projector [-]. projector: saved TactileProjector state dict.
    api_key: sent to the server. require_tactile: refuse a server that does not declare the tactile token.
    connect_timeout_s: how long to wait for the port and the first frame [s]. staleness_limit_s: mailbox limit [s].
    prompt: the language instruction sent."""

    port: str
    policy_host: str
    policy_port: int
    baudrate: int = 921_600
    policy_hz: float = 1.0
    steps: int = 0
    embed_width: int = 2048
    projector: str | None = None
    api_key: str | None = None
    require_tactile: bool = True
    connect_timeout_s: float = 10.0
    staleness_limit_s: float = 0.05
    prompt: str = "press the buttons: blue, pink, purple"
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.01 <= self.policy_hz <= 100:
            raise VlaAdapterError(f"policy_hz must be in [0.01, 100] Hz, got {self.policy_hz}")
        if not 0 <= self.steps <= MAX_STEPS:
            raise VlaAdapterError(f"steps must be in 0..{MAX_STEPS} (0: until Ctrl-C), got {self.steps}")
        if not 0.1 <= self.connect_timeout_s <= 600:
            raise VlaAdapterError(f"connect_timeout_s must be in [0.1, 600] s, got {self.connect_timeout_s}")


def load_projector(path: str | None, state_dim: int, embed_width: int, seed: int) -> tuple[TactileProjector, str]:
    """(projector in eval mode, description). A saved state dict must project h of length `state_dim`."""
    if path is None:
        torch.manual_seed(seed)
        proj = TactileProjector(ProjectorConfig(state_dim=state_dim, embed_width=embed_width, hidden_dim=256))
        return proj.eval(), f"seeded random projector {state_dim} -> 1 x {embed_width} (no --projector)"
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise VlaAdapterError(f"--projector {path}: no such file") from None
    except (OSError, RuntimeError, ValueError, EOFError, pickle.UnpicklingError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise VlaAdapterError(f"--projector {path}: not a readable torch state dict ({first})") from None
    need = ("norm.weight", "fc1.weight", "fc2.weight")
    if not isinstance(sd, dict) or any(k not in sd for k in need):
        raise VlaAdapterError(f"--projector {path}: expected a TactileProjector state dict with {list(need)}")
    d, hidden = int(sd["norm.weight"].shape[0]), int(sd["fc1.weight"].shape[0])
    if d != state_dim:
        raise VlaAdapterError(f"--projector {path}: projects states of length {d}, the device sends {state_dim}")
    out = int(sd["fc2.weight"].shape[0])
    n_tokens = 1 if out % embed_width else out // embed_width
    cfg = ProjectorConfig(state_dim=d, embed_width=out // n_tokens, n_tokens=n_tokens, hidden_dim=hidden)
    proj = TactileProjector(cfg)
    try:
        proj.load_state_dict(sd)
    except RuntimeError as exc:
        raise VlaAdapterError(f"--projector {path}: {str(exc).splitlines()[0]}") from None
    return proj.eval(), f"projector {path} ({d} -> {n_tokens} x {cfg.embed_width})"


def _first_state(link: SerialLink, mailbox: StateMailbox, cfg: ServeConfig) -> np.ndarray:
    if not link.wait_connected(cfg.connect_timeout_s):
        raise VlaAdapterError(f"serial port {cfg.port}: not connected after {cfg.connect_timeout_s:g} s "
                              f"({link.last_error or 'no error reported'})")
    deadline = time.monotonic() + cfg.connect_timeout_s
    while time.monotonic() < deadline:
        r = mailbox.read()
        if r.valid:
            return np.asarray(r.state)
        time.sleep(0.01)
    raise VlaAdapterError(f"serial port {cfg.port}: connected, but no valid state frame within "
                          f"{cfg.connect_timeout_s:g} s (counters {link.counters()})")


def _health_line(step: int, link: SerialLink, client: TactilePolicyClient, round_trip_ms: float) -> str:
    r = client.last_tactile.read
    c = link.counters()
    clock = link.clock_offset()
    lat = None
    if clock is not None and r.device_time_us is not None and r.host_rx_time_s is not None:
        lat = (r.host_rx_time_s - clock.device_to_host_s(r.device_time_us)) * 1e3
    age = f"{r.age_s * 1e3:6.1f} ms" if r.age_s is not None else "   n/a"
    drift = f"{clock.drift_ppm:+.1f} ppm" if clock is not None and clock.drift_ppm is not None else "n/a"
    return (f"step {step}: state {'ok ' if r.valid else r.reason:5} seq {r.seq if r.seq is not None else -1:8d} "
            f"age {age} | link crc {c['crc_errors']} gaps {c['seq_gaps']} missing {c['frames_missing']} "
            f"reconnects {c['reconnects']} disconnects {c['disconnects']} | "
            f"clock offset {clock.offset_s if clock else float('nan'):+.6f} s, "
            f"drift {drift}, excess latency {'n/a' if lat is None else f'{lat:.2f} ms'} | "
            f"policy {round_trip_ms:.1f} ms")


def run_serve(cfg: ServeConfig, say: Callable[[str], None] = print) -> dict:
    """Run until `cfg.steps` queries (or Ctrl-C); returns counts (steps_without_state: queries sent with the
    tactile mask False; metadata_warnings: the server did not declare this token) and the last clock estimate."""
    mailbox = StateMailbox(MailboxConfig(staleness_limit_s=cfg.staleness_limit_s))
    link = SerialLink(LinkConfig(port=cfg.port, baudrate=cfg.baudrate), mailbox).start()
    client = None
    done = invalid = 0
    try:
        state = _first_state(link, mailbox, cfg)
        projector, proj_desc = load_projector(cfg.projector, state.size, cfg.embed_width, cfg.seed)
        say(f"device on {cfg.port}: state length {state.size}; {proj_desc}")
        client = TactilePolicyClient(cfg.policy_host, cfg.policy_port, mailbox, projector, state.size,
                                     api_key=cfg.api_key, require_tactile=cfg.require_tactile)
        say(f"policy server {client.uri}: metadata {sorted(client.get_server_metadata())}")
        obs = droid_observation(cfg.prompt)
        period = 1.0 / cfg.policy_hz
        wait = threading.Event()  # never set: an interruptible sleep until the next step
        next_t = time.monotonic()
        while cfg.steps == 0 or done < cfg.steps:
            t0 = time.perf_counter()
            client.infer(obs)
            invalid += not client.last_tactile.read.valid
            say(_health_line(done, link, client, (time.perf_counter() - t0) * 1e3))
            done += 1
            next_t += period
            wait.wait(max(0.0, next_t - time.monotonic()))
    finally:
        if client is not None:
            client.close()
        link.stop()
    clock = link.clock_offset()
    return {"steps": done, "link_counters": link.counters(), "steps_without_state": invalid,
            "metadata_warnings": len(client.metadata_warnings) if client is not None else 0,
            "clock_offset_s": clock.offset_s if clock else None, "drift_ppm": clock.drift_ppm if clock else None}


def save_projector(projector: TactileProjector, path: str | Path) -> None:
    """Write `projector`'s state dict where ``--projector`` reads it."""
    from tacbase.atomic_output import atomic_write_with

    atomic_write_with(path, lambda fh: torch.save(projector.state_dict(), fh))
