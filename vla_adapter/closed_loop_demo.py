"""Close the loop: device (encoder step at 100 Hz) -> pty -> pyserial host reader -> mailbox ->
projector -> openpi-client websocket -> policy stand-in on 127.0.0.1, at ~1 Hz, printing the latency
from force sample to available token.

Until ``firmware_sim`` exists the device is ``device_standin.EncoderStepSource`` (float16 payload);
the force trace is one sequential-button-pressing episode from ``tactile_data.task_generators``.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from tacwire.pty_device import PtyDevice
from vla_adapter.device_standin import DeviceLoop, EncoderStepSource, WireReplaySource
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_adapter import TactileOpenpiClient
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy
from vla_adapter.projector import ProjectorConfig, TactileProjector
from vla_adapter.serial_link import LinkConfig, SerialLink
from vla_adapter.slow_consumer import ConsumerTick, fast_path_report, run_consumer, ticks_as_dicts


@dataclass(frozen=True)
class DemoConfig:
    """n_ticks: consumer queries. consumer_period_s: ~1 Hz policy period [s]. device_rate_hz: encoder
    tick rate [Hz]. embed_width: token width (2048 = Gemma-2B). replug_before_tick: unplug the device
    0.1 s before this consumer tick for replug_off_s (-1 = never). policy_compute_ms: numpy work the
    policy stand-in does per call, a stand-in for a VLA forward pass [ms]. wire_file: replay the frames a
    ``firmware_sim run`` recorded (DIR/states.tacwire) instead of stepping the encoder here. checkpoint: trained
    encoder file
    (None = randomly initialised encoder, said so in the output). staleness_limit_s: mailbox limit."""

    n_ticks: int = 5
    consumer_period_s: float = 1.0
    device_rate_hz: float = 100.0
    embed_width: int = 2048
    replug_before_tick: int = 3
    replug_off_s: float = 0.3
    checkpoint: str | None = None
    wire_file: str | None = None
    policy_compute_ms: float = 100.0
    staleness_limit_s: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_ticks < 1:
            raise ValueError(f"n_ticks must be >= 1, got {self.n_ticks}")
        if not 0.05 <= self.consumer_period_s <= 10:
            raise ValueError(f"consumer_period_s must be in [0.05, 10] s, got {self.consumer_period_s}")
        if not 0 < self.replug_off_s < self.consumer_period_s:
            raise ValueError(f"replug_off_s must be in (0, consumer_period_s), got {self.replug_off_s}")


def _encoder(cfg: DemoConfig):
    if cfg.checkpoint:
        from tacmamba.checkpoint import load_checkpoint

        enc, _extra = load_checkpoint(cfg.checkpoint)
        return enc, f"checkpoint {cfg.checkpoint}"
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(cfg.seed)
    return TacMambaEncoder(EncoderConfig()), "randomly initialised (no --checkpoint given)"


def _button_force(seed: int, length_ticks: int) -> np.ndarray:
    from tactile_data.task_generators import GeneratorConfig, generate_episode

    ep = generate_episode(GeneratorConfig(task="button", length_ticks=length_ticks), np.random.default_rng(seed))
    return ep.force_N


def run_demo(cfg: DemoConfig, out_dir: str | os.PathLike | None = None, verbose: bool = True) -> dict:
    """Run the loop; returns the summary dict (also written to ``out_dir/closed_loop.json``)."""
    say = print if verbose else (lambda *a, **k: None)
    torch.set_num_threads(1)  # two cores shared with the device loop and the link thread
    if cfg.wire_file:
        path = Path(cfg.wire_file)
        try:
            wire = path.read_bytes()
        except OSError as err:
            raise ValueError(f"cannot read --wire file {path}: {err.strerror}") from err
        source = WireReplaySource(wire, str(path))
        feature_dim = source.feature_dim
        f0 = source.frames[0]
        enc_desc = (f"firmware_sim recording {path}: {len(source.frames)} frames, {f0.dtype.name} payload"
                    f"{f' frac_bits={f0.frac_bits}' if f0.dtype.name == 'INT16' else ''}, replayed bit-exact")
    else:
        encoder, enc_desc = _encoder(cfg)
        feature_dim = encoder.feature_dim
        n_force = max(500, int((cfg.n_ticks + 2) * cfg.consumer_period_s * cfg.device_rate_hz))
        source = EncoderStepSource(encoder, _button_force(cfg.seed, n_force))
    torch.manual_seed(cfg.seed + 1)
    projector = TactileProjector(ProjectorConfig(state_dim=feature_dim, embed_width=cfg.embed_width,
                                                 hidden_dim=256)).eval()
    # Warm-up before the link starts: the first projection in a process costs ~70 ms (torch lazy
    # init, partly under the GIL) and measurably stalled the reader thread in a cold run.
    with torch.no_grad():
        projector(torch.zeros(1, feature_dim))
    mailbox = StateMailbox(MailboxConfig(staleness_limit_s=cfg.staleness_limit_s))
    obs = {
        "observation/exterior_image_1_left": np.zeros((224, 224, 3), np.uint8),
        "observation/joint_position": np.zeros(7, np.float32),
        "observation/gripper_position": np.zeros(1, np.float32),
        "prompt": "press the buttons: blue, pink, purple",
    }
    with tempfile.TemporaryDirectory(prefix="tacwire-demo-") as tmp:
        port_path = Path(tmp) / "ttyACM0"
        device = PtyDevice(link_path=port_path)
        loop = DeviceLoop(device, source, cfg.device_rate_hz)
        link = SerialLink(LinkConfig(port=str(port_path)), mailbox)
        server = PolicyServerStandIn(TactileEchoPolicy(compute_ms=cfg.policy_compute_ms))
        client = None
        try:
            link.start()
            if not link.wait_connected(3.0):
                raise RuntimeError(f"host could not open {port_path}: {link.last_error}")
            loop.start()
            server.start()
            client = TactileOpenpiClient("127.0.0.1", server.port, mailbox, projector, feature_dim)
            say(f"device: {cfg.device_rate_hz:g} Hz, {enc_desc}; feature_dim={feature_dim}")
            say(f"link:   {port_path} -> {device.slave_path} (pyserial), policy stand-in at {server.uri}")
            time.sleep(0.3)  # let the 100 Hz stream fill the mailbox

            def step() -> dict:
                t0 = time.perf_counter()
                act, tac = client.infer(obs)
                total_ms = (time.perf_counter() - t0) * 1e3
                r = tac.read
                have = r.device_time_us is not None and r.state is not None
                dev_ms = r.device_time_us * 1e-3 if have else float("nan")
                return dict(
                    valid=r.valid, reason=r.reason, seq=int(r.seq) if r.seq is not None else -1,
                    state_age_ms=r.age_s * 1e3 if r.age_s is not None else float("nan"),
                    project_ms=tac.project_s * 1e3, infer_ms=total_ms - tac.project_s * 1e3,
                    sample_to_token_ms=tac.token_ready_time_s * 1e3 - dev_ms if r.valid else float("nan"),
                    sample_to_mailbox_ms=r.host_rx_time_s * 1e3 - dev_ms if have else float("nan"),
                )

            def on_tick(t: ConsumerTick) -> None:
                say(f"tick {t.tick}: valid={t.valid!s:5} ({t.reason:5}) seq={t.seq:6d} "
                    f"sample->mailbox {t.sample_to_mailbox_ms:6.2f} ms  state age {t.state_age_ms:6.2f} ms  "
                    f"project {t.project_ms:5.2f} ms  => sample->token {t.sample_to_token_ms:6.2f} ms  "
                    f"(policy round trip {t.infer_ms:5.2f} ms)")
                if t.tick + 1 == cfg.replug_before_tick:
                    delay = max(0.0, t.t_start_s + cfg.consumer_period_s - 0.1 - time.monotonic())
                    threading.Timer(delay, loop.request_replug, kwargs={"off_s": cfg.replug_off_s}).start()

            ticks = run_consumer(step, cfg.consumer_period_s, cfg.n_ticks, on_tick)
        finally:
            if client is not None:
                client.close()
            server.stop()
            loop.stop()
            link.stop()
            device.close()
    valid = [t for t in ticks if t.valid]
    step_ms = np.array(getattr(source, "step_s", [np.nan])) * 1e3
    summary = {
        "config": asdict(cfg),
        "encoder": enc_desc,
        "feature_dim": feature_dim,
        "token_shape": [1, cfg.embed_width],
        "consumer_ticks": ticks_as_dicts(ticks),
        "sample_to_token_ms": {
            "valid_ticks": len(valid),
            "p50": float(np.median([t.sample_to_token_ms for t in valid])) if valid else None,
            "max": float(max(t.sample_to_token_ms for t in valid)) if valid else None,
        },
        "link_sample_to_mailbox": link.latency_stats_ms(),
        "fast_path": fast_path_report(list(link.timing), ticks, 1.0 / cfg.device_rate_hz),
        "link_counters": link.counters(),
        "device": {"frames_sent": loop.seq, "overruns": loop.overruns, "replugs": loop.replugs,
                   "encoder_step_ms_p50": float(np.median(step_ms)), "encoder_step_ms_max": float(step_ms.max()),
                   **asdict(device.counters)},
    }
    fp = summary["fast_path"]
    dev = summary["device"]
    step_p50 = dev["encoder_step_ms_p50"]
    say(f"device: {dev['frames_sent']} frames since last boot, {dev['overruns']} overrun ticks"
        + (f", encoder step p50 {step_p50:.2f} ms" if np.isfinite(step_p50) else ""))
    say(f"link: {fp.get('frames')} frames at {fp.get('rx_rate_hz', 0):.1f} Hz; sample->mailbox p50 "
        f"{summary['link_sample_to_mailbox'].get('sample_to_mailbox_ms_p50', float('nan')):.2f} ms, p99 "
        f"{summary['link_sample_to_mailbox'].get('sample_to_mailbox_ms_p99', float('nan')):.2f} ms")
    say(f"fast path: frame gap p50 {fp.get('gap_ms_p50', float('nan')):.1f} ms, max "
        f"{fp.get('gap_ms_max', float('nan')):.1f} ms overall, max "
        f"{fp.get('gap_ms_max_while_consumer_busy') or float('nan'):.1f} ms while the 1 Hz consumer was busy "
        f"({fp.get('frames_received_while_consumer_busy')} frames received in "
        f"{fp.get('consumer_busy_ms_total', 0):.1f} ms busy); max mailbox publish "
        f"{fp.get('publish_ms_max', float('nan')):.3f} ms; reconnect gaps {fp.get('reconnect_gaps_ms')} ms")
    c = summary["link_counters"]
    say(f"counters: crc_errors={c['crc_errors']} seq_gaps={c['seq_gaps']} resyncs={c['resyncs']} "
        f"reconnects={c['reconnects']} generation_changes={c['generation_changes']}")
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        tmp_path = out / ".closed_loop.json.tmp"
        tmp_path.write_text(json.dumps(summary, indent=2, default=float) + "\n")
        os.replace(tmp_path, out / "closed_loop.json")
        say(f"wrote {out / 'closed_loop.json'}")
    return summary
