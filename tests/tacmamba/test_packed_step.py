"""The optimized packed step against the reference step (TFLite-Micro style: same state, same outputs)."""

import torch

from tacmamba import EncoderConfig, TacMambaEncoder
from tacmamba.packed_step import PackedStep


def test_packed_step_matches_reference_step_tick_by_tick():
    torch.manual_seed(0)
    encoder = TacMambaEncoder(EncoderConfig(n_channels=2, n_layers=3)).eval()
    packed = PackedStep(encoder)
    x = 0.3 + 0.5 * torch.rand(3, 600, 2)
    s_ref = s_fast = encoder.init_state(3)
    with torch.no_grad():
        for t in range(600):
            f_ref, s_ref = encoder.step(x[:, t], s_ref)
            f_fast, s_fast = packed(x[:, t], s_fast)
            assert torch.allclose(f_fast, f_ref, atol=2e-5), t
    for a, b in zip(s_fast.tensors(), s_ref.tensors()):
        assert torch.allclose(a, b, atol=2e-5)


def test_packed_step_snapshots_weights():
    encoder = TacMambaEncoder(EncoderConfig())
    packed = PackedStep(encoder)
    state = encoder.init_state(1)
    before, _ = packed(torch.ones(1, 1), state)
    with torch.no_grad():
        encoder.layers[0].mixer.out_proj.weight.mul_(0)
    after, _ = packed(torch.ones(1, 1), state)
    assert torch.equal(before, after), "packed weights are a snapshot, rebuilt after training"


def test_demo_streams_the_packed_step_and_checks_it_against_the_reference(capsys, tmp_path):
    from tacmamba.cli import main

    assert main(["demo", "--seconds", "1", "--out", str(tmp_path)]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert "100 ticks" in line and "through the packed step" in line
    diff = float(line.split("max |packed - reference| feature ")[1].rstrip(")"))
    assert diff <= 1e-4
    assert (tmp_path / "encoder_init.ckpt").is_file()
