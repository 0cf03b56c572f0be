"""Encoder core: scan vs step, state shapes, RevIN, memory horizon, mambapy compatibility."""

import math

import pytest
import torch

from tacmamba import EncoderConfig, EncoderState, TacMambaEncoder
from tacmamba.mamba_block import MambaMixer
from tacmamba.revin import RevIN
from tacmamba.selective_scan import linear_scan, linear_scan_reference


def force_like(batch: int, length: int, seed: int = 0) -> torch.Tensor:
    """Offset + noise + a few smooth presses: a stand-in 1-D force stream [N], (batch, length, 1)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(length, dtype=torch.float32)
    x = 0.3 + 0.02 * torch.randn(batch, length, generator=g)
    for _ in range(4):
        t0 = torch.randint(0, length, (batch, 1), generator=g)
        x = x + 2.0 * torch.exp(-0.5 * ((t - t0) / 20.0) ** 2)
    return x.unsqueeze(-1)


def rollout(encoder, x):
    state = encoder.init_state(x.shape[0])
    outs = []
    for t in range(x.shape[1]):
        f, state = encoder.step(x[:, t], state)
        outs.append(f)
    return torch.stack(outs, dim=1), state


def test_linear_scan_matches_sequential_reference_and_its_gradients():
    torch.manual_seed(0)
    a = torch.rand(2, 301, 3, 4).requires_grad_()
    b = torch.randn(2, 301, 3, 4).requires_grad_()
    h0 = torch.randn(2, 3, 4).requires_grad_()
    h = linear_scan(a, b, h0, chunk=16)
    h_ref = linear_scan_reference(a, b, h0)
    assert torch.allclose(h, h_ref, atol=1e-5)
    g = torch.randn_like(h)
    grads = torch.autograd.grad((h * g).sum(), (a, b, h0))
    grads_ref = torch.autograd.grad((h_ref * g).sum(), (a, b, h0))
    for got, want in zip(grads, grads_ref):
        assert torch.allclose(got, want, atol=1e-4)


def test_step_rollout_matches_parallel_forward_over_5000_ticks():
    torch.manual_seed(0)
    encoder = TacMambaEncoder(EncoderConfig()).eval()
    x = force_like(2, 5000)
    with torch.no_grad():
        y_scan, state_scan = encoder(x, return_state=True)
        y_step, state_step = rollout(encoder, x)
    rel = (y_step - y_scan).norm() / y_scan.norm()
    assert rel <= 1e-5, f"step vs scan relative error {rel:.2e}"
    for a, b in zip(state_step.tensors(), state_scan.tensors()):
        assert torch.allclose(a.float(), b.float(), rtol=1e-4, atol=1e-5)


def test_forward_continues_from_a_state_like_one_long_forward():
    torch.manual_seed(1)
    encoder = TacMambaEncoder(EncoderConfig(n_channels=2)).eval()
    x = torch.cat([force_like(1, 700, 1), force_like(1, 700, 2)], dim=-1)
    with torch.no_grad():
        whole = encoder(x)
        first, state = encoder(x[:, :300], return_state=True)
        second = encoder(x[:, 300:], state=state)
    assert torch.allclose(torch.cat([first, second], dim=1), whole, atol=1e-5)


def test_state_is_plain_tensors_with_documented_shapes():
    cfg = EncoderConfig(d_model=8, n_layers=3, d_state=4, n_channels=2)
    encoder = TacMambaEncoder(cfg)
    state = encoder.init_state(5)
    assert state.revin.shape == (5, 2, 4)
    assert len(state.conv) == len(state.ssm) == 3
    for conv, ssm in zip(state.conv, state.ssm):
        assert conv.shape == (10, cfg.d_inner, cfg.d_conv - 1)
        assert ssm.shape == (10, cfg.d_inner, cfg.d_state)
    assert not list(encoder.buffers()), "the step state must never hide in module buffers"
    feat, new_state = encoder.step(torch.zeros(5, 2), state)
    assert feat.shape == (5, cfg.feature_dim) == (5, 16)
    assert [t.shape for t in new_state.tensors()] == [t.shape for t in state.tensors()]
    assert len(EncoderState.names(3)) == len(state.tensors())
    flat = EncoderState.from_tensors(new_state.tensors())
    assert all(a is b for a, b in zip(flat.tensors(), new_state.tensors()))


def test_forward_is_causal():
    torch.manual_seed(2)
    encoder = TacMambaEncoder(EncoderConfig()).eval()
    x = force_like(1, 400)
    x2 = x.clone()
    x2[:, 250:] += 5.0
    with torch.no_grad():
        y, y2 = encoder(x), encoder(x2)
    assert torch.equal(y[:, :250], y2[:, :250])
    assert not torch.allclose(y[:, 250:], y2[:, 250:])


def test_memory_horizon_holds_an_event_5000_ticks_back():
    """Two idle streams differing only by a press at tick 0 still have distinguishable SSM states 5000 ticks later."""
    torch.manual_seed(3)
    cfg = EncoderConfig()
    encoder = TacMambaEncoder(cfg).eval()
    tau = encoder.slowest_time_constant_ticks()
    assert tau >= 5000, f"slowest mode {tau:.0f} ticks"
    assert tau >= 1.0 / (cfg.dt_min * (cfg.dt_max / cfg.dt_min) ** (1 / cfg.d_inner)) - 1
    idle = 0.3 + 0.01 * torch.randn(1, 5100, 1)
    pressed = idle.clone()
    pressed[:, 20:80, 0] += 3.0
    with torch.no_grad():
        _, s_idle = encoder(idle, return_state=True)
        _, s_press = encoder(pressed, return_state=True)
        _, s_idle_early = encoder(idle[:, :100], return_state=True)
        _, s_press_early = encoder(pressed[:, :100], return_state=True)
    diff_late = (s_idle.ssm[0] - s_press.ssm[0]).norm()
    diff_early = (s_idle_early.ssm[0] - s_press_early.ssm[0]).norm()
    # Slowest modes decay as exp(-5000/tau) ~ 0.6; the summed state keeps a clearly non-zero trace.
    assert diff_late / diff_early > 0.05


def test_revin_is_invertible():
    torch.manual_seed(4)
    for mode in ("streaming", "window"):
        revin = RevIN(2, mode, beta=math.exp(-1 / 300), sigma_floor=0.01)
        with torch.no_grad():
            revin.affine_weight.copy_(torch.tensor([1.7, 0.6]))
            revin.affine_bias.copy_(torch.tensor([-0.3, 0.2]))
        x = force_like(3, 500).repeat(1, 1, 2) * torch.tensor([1.0, 3.0])
        xn, stats, _ = revin.normalize(x)
        assert torch.allclose(revin.denormalize(xn, stats), x, atol=1e-4)


def test_streaming_revin_tracks_window_revin_on_stationary_input():
    torch.manual_seed(5)
    x = 2.0 + 0.5 * torch.randn(2, 20000, 1)
    beta = math.exp(-1 / 3000)
    stream = RevIN(1, "streaming", beta, sigma_floor=1e-3)
    window = RevIN(1, "window", beta, sigma_floor=1e-3)
    with torch.no_grad():
        xs, (mu_s, sig_s), _ = stream.normalize(x)
        xw, (mu_w, sig_w), _ = window.normalize(x)
    late = slice(10000, None)   # after > 3 time constants of warm-up
    assert (mu_s[:, late] - mu_w[:, late]).abs().max() < 0.05
    assert ((sig_s[:, late] / sig_w[:, late]) - 1).abs().max() < 0.06
    assert (xs[:, late] - xw[:, late]).abs().mean() < 0.05


def test_streaming_revin_step_equals_parallel_form_and_starts_exact():
    revin = RevIN(1, "streaming", math.exp(-1 / 3000), sigma_floor=0.05)
    x = force_like(2, 1000)
    with torch.no_grad():
        xn, (mu, _), last = revin.normalize(x)
        state = revin.init_state(2, 1)
        outs = []
        for t in range(1000):
            o, state = revin.step(x[:, t], state)
            outs.append(o)
    assert torch.allclose(torch.stack(outs, 1), xn, atol=1e-5)
    assert torch.allclose(state, last)
    assert torch.allclose(mu[:, 0], x[:, 0])      # bias-corrected: the first tick's mean is the sample


def test_window_revin_encoder_refuses_to_step():
    encoder = TacMambaEncoder(EncoderConfig(revin="window"))
    with pytest.raises(ValueError, match="streaming"):
        encoder.step(torch.zeros(1, 1), encoder.init_state(1))


def test_bad_input_shapes_are_named():
    encoder = TacMambaEncoder(EncoderConfig(n_channels=2))
    with pytest.raises(ValueError, match="n_channels=2"):
        encoder(torch.zeros(1, 10, 1))
    with pytest.raises(ValueError, match=r"\(batch, n_channels\)"):
        encoder.step(torch.zeros(1, 10, 2), encoder.init_state(1))


def test_mambapy_state_dict_loads_into_our_mixer_and_gives_the_same_outputs():
    mambapy = pytest.importorskip("mambapy.mamba")
    torch.manual_seed(6)
    theirs = mambapy.MambaBlock(mambapy.MambaConfig(d_model=16, n_layers=1, d_state=16, expand_factor=2, d_conv=4))
    ours = MambaMixer(EncoderConfig(d_model=16, d_state=16, expand=2, d_conv=4))
    assert {k: v.shape for k, v in theirs.state_dict().items()} == {k: v.shape for k, v in ours.state_dict().items()}
    ours.load_state_dict(theirs.state_dict(), strict=True)
    u = torch.randn(2, 300, 16)
    with torch.no_grad():
        y_theirs = theirs(u)
        y_ours, _ = ours(u)
        assert torch.allclose(y_ours, y_theirs, atol=1e-5)
        # and the recurrent forms agree too (mambapy's cache is (h, conv inputs))
        cache = (None, torch.zeros(2, 32, 3))
        state = ours.init_state(2)
        for t in range(20):
            yt_theirs, cache = theirs.step(u[:, t], cache)
            yt_ours, state = ours.step(u[:, t], state)
            assert torch.allclose(yt_ours, yt_theirs, atol=1e-5)
