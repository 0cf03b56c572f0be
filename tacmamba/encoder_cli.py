"""``python -m tacmamba info`` and ``demo``: the untrained encoder's sizes and costs, and its O(1) step streaming."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from tacbase.cli_runner import add_quiet, bounded_float, bounded_int

from .config import EncoderConfig

MAX_DEMO_SECONDS = 3600.0   # one hour of 100 Hz ticks streamed through eager torch: about a minute


def add_parser(subparsers) -> None:
    pi = subparsers.add_parser("info", help="config, parameters, MACs per tick, state bytes, memory horizon")
    pi.add_argument("--config", help="EncoderConfig JSON file (default: built-in defaults)")
    pi.add_argument("--seed", type=bounded_int(0, 2**32 - 1, "--seed"), default=0)
    pi.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_quiet(pi)
    pi.set_defaults(func=cmd_info)
    pd = subparsers.add_parser("demo", help="stream a built-in force trace through the default encoder's step")
    pd.add_argument("--seconds", type=bounded_float(0.2, MAX_DEMO_SECONDS, "--seconds"), default=10.0,
                    help=f"length of the trace in seconds at 100 Hz (0.2 .. {MAX_DEMO_SECONDS:g})")
    pd.add_argument("--seed", type=bounded_int(0, 2**32 - 1, "--seed"), default=0)
    pd.add_argument("--out", help="directory for the demo's checkpoint (optional: without it nothing is written)")
    add_quiet(pd)
    pd.set_defaults(func=cmd_demo)


def encoder_info(encoder) -> dict:
    """Sizes and per-tick costs of `encoder`: parameters, MACs, state bytes, feature dim, slowest time constant
    (ticks and seconds)."""
    from .model_cost import step_cost

    cfg = encoder.config
    cost = step_cost(cfg)
    tau = encoder.slowest_time_constant_ticks()
    return {
        "config": cfg.to_dict(),
        "parameters": sum(p.numel() for p in encoder.parameters()),
        "macs_per_tick": cost.macs,
        "transcendentals_per_tick": cost.transcendentals,
        "state_elements": cost.state_elements,
        "state_bytes_fp32": cost.state_bytes_fp32,
        "state_bytes_int16": cost.state_bytes_int16,
        "feature_dim": cfg.feature_dim,
        "slowest_time_constant_ticks": tau,
        "slowest_time_constant_s": tau / cfg.sample_rate_hz,
    }


def cmd_info(args) -> int:
    import torch

    from .encoder import TacMambaEncoder

    cfg = EncoderConfig.load(args.config) if args.config else EncoderConfig()
    torch.manual_seed(args.seed)
    info = encoder_info(TacMambaEncoder(cfg))
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print("EncoderConfig:")
    for k, v in info["config"].items():
        print(f"  {k:22s} {v}")
    print(f"parameters             {info['parameters']}")
    print(f"MACs per tick          {info['macs_per_tick']}")
    print(f"state bytes            {info['state_bytes_fp32']} (fp32), {info['state_bytes_int16']} (int16)")
    print(f"feature dim            {info['feature_dim']}")
    print(f"slowest decay mode     {info['slowest_time_constant_ticks']:.0f} ticks "
          f"= {info['slowest_time_constant_s']:.1f} s (at the zero-input Delta)")
    return 0


def demo_force_trace(seconds: float, rate_hz: float, seed: int = 0):
    """A built-in 1-D force trace, (round(seconds * rate_hz),) float32 [N]: idle with noise, then two presses."""
    import torch

    g = torch.Generator().manual_seed(seed)
    n = int(round(seconds * rate_hz))
    t = torch.arange(n) / rate_hz
    force = 0.02 * torch.randn(n, generator=g)
    for t0 in (0.3 * seconds, 0.65 * seconds):
        force += 2.0 * torch.exp(-0.5 * ((t - t0) / 0.15) ** 2)
    return force


def _stream(step, force, init_state):
    """Feed `force` (ticks,) tick by tick through `step`; returns the features (ticks, feature_dim) and the
    per-tick wall times [s]."""
    import torch

    state = init_state
    feats, times = [], []
    with torch.no_grad():
        for f in force:
            t0 = time.perf_counter()
            feat, state = step(f.view(1, 1), state)
            times.append(time.perf_counter() - t0)
            feats.append(feat)
    return torch.cat(feats), times


def cmd_demo(args) -> int:
    import torch

    from .encoder import TacMambaEncoder
    from .packed_step import PackedStep

    cfg = EncoderConfig()
    torch.manual_seed(args.seed)
    encoder = TacMambaEncoder(cfg).eval()
    force = demo_force_trace(args.seconds, cfg.sample_rate_hz, args.seed)
    # Both float steps stream the same trace: the reference `encoder.step` (Eq. 2 as written) and the packed
    # step (the same arithmetic with fused ops), which is the fastest float step of this stage; the demo reports
    # the packed one and checks it against the reference tick by tick. The integer C step of the firmware runs
    # on the host too (firmware_sim.native_step.NativeStep), but it belongs to the export stage, downstream.
    ref_feats, ref_times = _stream(encoder.step, force, encoder.init_state(1))
    packed_feats, times = _stream(PackedStep(encoder), force, encoder.init_state(1))
    max_diff = float((packed_feats - ref_feats).abs().max())
    feat = packed_feats[-1:]
    info = encoder_info(encoder)
    warm = min(10, len(times) // 2)          # the first calls warm up torch's kernels
    times_us = torch.tensor(times[warm:]) * 1e6
    ref_us = torch.tensor(ref_times[warm:]) * 1e6
    print(f"[encoder] {len(force)} ticks ({args.seconds:g} s at {cfg.sample_rate_hz:.0f} Hz) through the packed step; "
          f"feature dim {feat.shape[-1]}, state {info['state_bytes_fp32']} B fp32 / "
          f"{info['state_bytes_int16']} B int16; "
          f"per-tick latency median {times_us.median():.0f} us, p99 {times_us.quantile(0.99):.0f} us "
          f"({torch.get_num_threads()} threads; reference step() median {ref_us.median():.0f} us; "
          f"max |packed - reference| feature {max_diff:.1e})")
    if max_diff > 1e-4:
        print(f"check failed: the packed step departs from the reference step by {max_diff:.3g} (expected <= 1e-4)",
              file=sys.stderr)
        return 1
    if args.out:
        from .checkpoint import save_checkpoint
        path = Path(args.out) / "encoder_init.ckpt"
        save_checkpoint(path, encoder, extra={"note": "freshly initialised demo encoder"})
        print(f"[encoder] wrote {path}")
    return 0
