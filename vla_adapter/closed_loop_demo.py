"""Close the loop: device (encoder step at 100 Hz) -> pty -> pyserial host reader -> mailbox ->
projector -> openpi-client websocket -> policy stand-in on 127.0.0.1, at ~1 Hz, printing the latency
from force sample to available token.

The device (``DemoConfig.device``) is ``standin``: ``device_standin.EncoderStepSource`` (the encoder stepped here
on one sequential-button-pressing episode from ``tactile_data.task_generators``, float16 payload); ``wire``:
``device_standin.WireReplaySource`` (the frames a ``firmware_sim run`` recorded, replayed bit-exact); or ``qemu``:
``board_device.QemuBoardDevice``, the firmware image built for the STM32F405 and booted in QEMU, fed the same
episode's force over its UART (each policy read is then checked bit for bit against the numpy integer kernel).

A measurement that does not exist on a policy step (no state yet, so no state age; no encoder stepped here,
so no step time) is ``None`` (JSON null), never NaN.
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from tacbase.atomic_output import atomic_write_json, check_writable_dir, refuse_output_onto_inputs
from tacwire.pty_device import PtyDevice
from vla_adapter.demo_config import DemoConfig
from vla_adapter.device_standin import DeviceLoop, EncoderStepSource, WireReplaySource
from vla_adapter.errors import VlaAdapterError
from vla_adapter.frozen_encoder import load_frozen_encoder
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_observations import droid_observation
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy
from vla_adapter.projector import ProjectorConfig, TactileProjector
from vla_adapter.serial_link import LinkConfig, SerialLink
from vla_adapter.slow_consumer import ConsumerTick, fast_path_report, run_consumer, ticks_as_dicts
from vla_adapter.tactile_policy import TactilePolicyClient

SUMMARY_NAME = "closed_loop.json"
PROMPT = "press the buttons: blue, pink, purple"


def _button_force(seed: int, length_ticks: int) -> np.ndarray:
    """(length_ticks,) float force [N] of one generated sequential-button-pressing episode."""
    from tactile_data.task_generators import GeneratorConfig, generate_episode

    ep = generate_episode(GeneratorConfig(task="button", length_ticks=length_ticks), np.random.default_rng(seed))
    return ep.force_N


class PtyStandInDevice:
    """A frame source behind a fresh pty at `port_path`, stepped by a 100 Hz DeviceLoop: the demo's device
    interface (``port``, ``start``, ``stop``, ``request_replug``, ``close``, ``summary``) for the Python stand-in
    and the wire replay."""

    def __init__(self, kind: str, source, rate_hz: float, port_path: Path) -> None:
        self.kind = kind
        self.source = source
        self.pty = PtyDevice(link_path=port_path)
        self.loop = DeviceLoop(self.pty, source, rate_hz)
        self.port = str(port_path)
        self.port_desc = f"{port_path} -> {self.pty.slave_path}"

    def start(self) -> None:
        self.loop.start()

    def stop(self) -> None:
        self.loop.stop()

    def request_replug(self, off_s: float) -> None:
        self.loop.request_replug(off_s=off_s)

    def check(self) -> None:
        """Nothing can fail behind a stand-in's back: its loop runs in this process."""

    def read_counters(self) -> None:
        return None

    def close(self) -> None:
        self.pty.close()

    def summary(self, reads: list) -> dict:
        step_ms = np.array(getattr(self.source, "step_s", []), float) * 1e3
        return {"kind": self.kind, "frames_sent": self.loop.seq, "overruns": self.loop.overruns,
                "replugs": self.loop.replugs,
                # a replayed recording steps no encoder here: no step time to report
                "encoder_step_ms_p50": float(np.median(step_ms)) if step_ms.size else None,
                "encoder_step_ms_max": float(step_ms.max()) if step_ms.size else None,
                **asdict(self.pty.counters)}


def device_source(cfg: DemoConfig):
    """(frame source, state length D, one-line description) for the stand-in device loop (device standin/wire)."""
    if cfg.wire_file:
        path = Path(cfg.wire_file)
        try:
            wire = path.read_bytes()
        except OSError as err:
            raise VlaAdapterError(f"--wire {path}: cannot read it ({err.strerror})") from None
        source = WireReplaySource(wire, str(path))
        f0 = source.frames[0]
        desc = (f"firmware_sim recording {path}: {len(source.frames)} frames, {f0.dtype.name} payload"
                f"{f' frac_bits={f0.frac_bits}' if f0.dtype.name == 'INT16' else ''}, replayed bit-exact")
        return source, source.feature_dim, desc
    encoder, desc = load_frozen_encoder(cfg.checkpoint, cfg.seed)
    source = EncoderStepSource(encoder, _button_force(cfg.seed, _force_ticks(cfg)))
    return source, encoder.feature_dim, f"{desc}, stepped by the {source.step_name}"


def _force_ticks(cfg: DemoConfig) -> int:
    return max(500, (cfg.n_policy_steps + 2) * cfg.ticks_per_policy_step)


def open_device(cfg: DemoConfig, work_dir: Path):
    """(opened device, state length D, one-line description) for ``cfg.device``."""
    if cfg.device == "qemu":
        from vla_adapter.board_device import QemuBoardDevice

        dev = QemuBoardDevice(cfg.image_file, _button_force(cfg.seed, _force_ticks(cfg)), work_dir,
                              cfg.device_rate_hz).open()
        return dev, dev.feature_dim, dev.description
    source, feature_dim, desc = device_source(cfg)
    return PtyStandInDevice(cfg.device, source, cfg.device_rate_hz, work_dir / "ttyACM0"), feature_dim, desc


def warm_projector(feature_dim: int, cfg: DemoConfig) -> TactileProjector:
    """The seeded projector (D -> (1, embed_width)), run once before the link starts: the first projection in a
    process costs ~70 ms (torch lazy init, partly under the GIL) and measurably stalled the reader thread."""
    torch.manual_seed(cfg.seed + 1)
    projector = TactileProjector(ProjectorConfig(state_dim=feature_dim, embed_width=cfg.embed_width,
                                                 hidden_dim=256)).eval()
    with torch.no_grad():
        projector(torch.zeros(1, feature_dim))
    return projector


def _ms_since(t_ms: float, ref_ms: float | None) -> float | None:
    return None if ref_ms is None else t_ms - ref_ms


def policy_step(client: TactilePolicyClient, obs: dict) -> dict:
    """One policy query: the ConsumerTick fields it measures, in ms (None where the read had no state)."""
    t0 = time.perf_counter()
    client.infer(obs)
    tac = client.last_tactile
    total_ms = (time.perf_counter() - t0) * 1e3
    r = tac.read
    dev_ms = r.device_time_us * 1e-3 if (r.device_time_us is not None and r.state is not None) else None
    return dict(
        valid=r.valid, reason=r.reason, seq=int(r.seq) if r.seq is not None else -1,
        state_age_ms=r.age_s * 1e3 if r.age_s is not None else None,
        project_ms=tac.project_s * 1e3, infer_ms=total_ms - tac.project_s * 1e3,
        sample_to_token_ms=_ms_since(tac.token_ready_time_s * 1e3, dev_ms) if r.valid else None,
        sample_to_mailbox_ms=_ms_since(r.host_rx_time_s * 1e3, dev_ms) if dev_ms is not None else None,
    )


def _fmt(v: float | None, spec: str) -> str:
    return "n/a".rjust(len(format(0.0, spec))) if v is None else format(v, spec)


def _tick_line(t: ConsumerTick) -> str:
    return (f"policy step {t.tick}: valid={t.valid!s:5} ({t.reason:5}) seq={t.seq:6d} "
            f"sample->mailbox {_fmt(t.sample_to_mailbox_ms, '6.2f')} ms  "
            f"state age {_fmt(t.state_age_ms, '6.2f')} ms  project {t.project_ms:5.2f} ms  "
            f"=> sample->token {_fmt(t.sample_to_token_ms, '6.2f')} ms  (policy round trip {t.infer_ms:5.2f} ms)")


def _wait_for_state(mailbox: StateMailbox, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if mailbox.read().valid:
            return True
        time.sleep(0.005)
    return False


@dataclass
class _Run:
    """What the closed loop leaves behind for the summary: the policy steps, the mailbox read each made."""

    ticks: list[ConsumerTick]
    reads: list
    link: SerialLink
    device: object


def run_loop(cfg: DemoConfig, device, feature_dim: int, projector: TactileProjector,
             say: Callable[[str], None]) -> _Run:
    """Start link, device, policy server and client on the opened `device`; run the policy steps; stop all
    (the device is stopped, not closed: its counters can still be read)."""
    mailbox = StateMailbox(MailboxConfig(staleness_limit_s=cfg.staleness_limit_s))
    obs = droid_observation(PROMPT)
    link = SerialLink(LinkConfig(port=device.port), mailbox)
    server = PolicyServerStandIn(TactileEchoPolicy(compute_ms=cfg.policy_compute_ms, state_dim=feature_dim,
                                                   token_width=cfg.embed_width))
    client = None
    reads: list = []
    try:
        link.start()
        if not link.wait_connected(3.0):
            raise VlaAdapterError(f"host could not open {device.port}: {link.last_error}")
        device.start()
        server.start()
        client = TactilePolicyClient("127.0.0.1", server.port, mailbox, projector, feature_dim)
        say(f"link:   {device.port_desc} (pyserial), policy stand-in at {server.uri}")
        if not _wait_for_state(mailbox, 3.0):
            raise VlaAdapterError(f"no state frame reached the mailbox within 3 s: {link.counters()}")
        time.sleep(cfg.settle_s)

        def on_tick(t: ConsumerTick) -> None:
            say(_tick_line(t))
            if t.tick + 1 == cfg.replug_before_step:
                delay = max(0.0, t.t_start_s + cfg.consumer_period_s - 0.1 - time.monotonic())
                threading.Timer(delay, device.request_replug, kwargs={"off_s": cfg.replug_off_s}).start()

        def step() -> dict:
            out = policy_step(client, obs)
            reads.append(client.last_tactile.read)
            return out

        ticks = run_consumer(step, cfg.consumer_period_s, cfg.n_policy_steps, on_tick)
        drain = getattr(device, "drain", None)   # a device that queues samples finishes them before the summary
        if drain is not None:
            drain(mailbox)
    finally:
        if client is not None:
            client.close()
        server.stop()
        device.stop()
        link.stop()
    return _Run(ticks, reads, link, device)


def summarize(cfg: DemoConfig, run: _Run, feature_dim: int, enc_desc: str) -> dict:
    """The closed_loop.json dict: config, per-policy-step log, latency statistics [ms], counters."""
    valid = [t.sample_to_token_ms for t in run.ticks if t.valid and t.sample_to_token_ms is not None]
    return {
        # "n_ticks" and "replug_before_tick" are the keys earlier readers of this file know (policy steps)
        "config": {**asdict(cfg), "n_ticks": cfg.n_policy_steps, "replug_before_tick": cfg.replug_before_step},
        "encoder": enc_desc,
        "feature_dim": feature_dim,
        "token_shape": [1, cfg.embed_width],
        "consumer_ticks": ticks_as_dicts(run.ticks),
        "sample_to_token_ms": {
            "valid_ticks": len(valid),
            "p50": float(np.median(valid)) if valid else None,
            "max": float(max(valid)) if valid else None,
        },
        "link_sample_to_mailbox": run.link.latency_stats_ms(),
        "fast_path": fast_path_report(list(run.link.timing), run.ticks, 1.0 / cfg.device_rate_hz),
        "link_counters": run.link.counters(),
        "device": run.device.summary(run.reads),
    }


def print_summary(summary: dict, say: Callable[[str], None]) -> None:
    fp = summary["fast_path"]
    dev = summary["device"]
    lat = summary["link_sample_to_mailbox"]
    if dev["kind"] == "qemu":
        bc = dev["board_counters"] or {}
        say(f"device: qemu board fed {dev['samples_sent']} samples, sent {dev['frames_sent']} state frames "
            f"(dropped samples {bc.get('samples_dropped')}, ticks without a sample "
            f"{bc.get('ticks_without_sample')}); {dev['policy_reads_bit_exact']} of {dev['policy_reads_checked']} "
            "policy reads bit-exact with the numpy integer kernel")
    else:
        say(f"device: {dev['frames_sent']} frames since last boot, {dev['overruns']} overrun ticks"
            + (f", encoder step p50 {dev['encoder_step_ms_p50']:.2f} ms" if dev["encoder_step_ms_p50"] is not None
               else ""))
    say(f"link: {fp.get('frames')} frames at {fp.get('rx_rate_hz', 0):.1f} Hz; sample->mailbox p50 "
        f"{_fmt(lat.get('sample_to_mailbox_ms_p50'), '.2f')} ms, "
        f"p99 {_fmt(lat.get('sample_to_mailbox_ms_p99'), '.2f')} ms")
    say(f"fast path: frame gap p50 {_fmt(fp.get('gap_ms_p50'), '.1f')} ms, max {_fmt(fp.get('gap_ms_max'), '.1f')} ms "
        f"overall, max {_fmt(fp.get('gap_ms_max_while_consumer_busy'), '.1f')} ms while the 1 Hz consumer was busy "
        f"({fp.get('frames_received_while_consumer_busy')} frames received in "
        f"{fp.get('consumer_busy_ms_total', 0):.1f} ms busy); max mailbox publish "
        f"{_fmt(fp.get('publish_ms_max'), '.3f')} ms; reconnect gaps {fp.get('reconnect_gaps_ms')} ms")
    c = summary["link_counters"]
    say(f"counters: crc_errors={c['crc_errors']} seq_gaps={c['seq_gaps']} resyncs={c['resyncs']} "
        f"reconnects={c['reconnects']} generation_changes={c['generation_changes']}")


def run_demo(cfg: DemoConfig, out_dir=None, verbose: bool = True) -> dict:
    """Run the loop; returns the summary dict (also written to ``out_dir/closed_loop.json`` when given)."""
    say = print if verbose else (lambda *a, **k: None)
    if out_dir is not None:
        refuse_output_onto_inputs([Path(out_dir) / SUMMARY_NAME], [cfg.wire_file, cfg.checkpoint, cfg.image_file])
        check_writable_dir(out_dir)
    torch.set_num_threads(1)  # two cores shared with the device loop and the link thread
    with tempfile.TemporaryDirectory(prefix="tacwire-demo-") as tmp:
        device, feature_dim, enc_desc = open_device(cfg, Path(tmp))
        try:
            projector = warm_projector(feature_dim, cfg)
            say(f"device: {cfg.device_rate_hz:g} Hz, {enc_desc}; feature_dim={feature_dim}")
            run = run_loop(cfg, device, feature_dim, projector, say)
            device.check()
            device.read_counters()
            summary = summarize(cfg, run, feature_dim, enc_desc)
        finally:
            device.close()
    print_summary(summary, say)
    if out_dir is not None:
        path = Path(out_dir) / SUMMARY_NAME
        atomic_write_json(path, summary)
        say(f"wrote {path}")
    return summary
