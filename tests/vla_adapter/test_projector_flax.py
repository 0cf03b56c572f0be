"""The projector's flax nnx layout: the numpy form of the nnx module gives torch's tokens, and the NPZ round trip
gives back torch's weights bit for bit."""

import numpy as np
import pytest
import torch
from scipy.special import erf

from vla_adapter.errors import VlaAdapterError
from vla_adapter.projector import ProjectorConfig, TactileProjector
from vla_adapter.projector_flax import flax_forward, from_flax_params, load_flax_npz, save_flax_npz, to_flax_params


def _projector(seed=0, n_tokens=2):
    torch.manual_seed(seed)
    proj = TactileProjector(ProjectorConfig(state_dim=24, embed_width=64, n_tokens=n_tokens, hidden_dim=48))
    with torch.no_grad():  # non-trivial LayerNorm parameters, so a dropped scale or bias shows
        proj.norm.weight.uniform_(0.5, 1.5)
        proj.norm.bias.uniform_(-0.3, 0.3)
    return proj.eval()


def test_flax_layout_computes_torchs_tokens():
    proj = _projector()
    h = torch.randn(5, 24) * 3.0
    with torch.no_grad():
        z, _ = proj(h)
    params = to_flax_params(proj)
    assert params["fc1/kernel"].shape == (24, 48) and params["fc2/kernel"].shape == (48, 128)
    np.testing.assert_allclose(flax_forward(params, h.numpy(), n_tokens=2), z.numpy(), atol=2e-6, rtol=1e-5)


def test_the_check_sees_the_gelu_and_the_kernel_layout():
    proj = _projector()
    h = torch.randn(5, 24) * 3.0
    with torch.no_grad():
        z = proj(h)[0].numpy()
    params = to_flax_params(proj)
    x = h.numpy()
    ln = (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + 1e-5) * params["norm/scale"] \
        + params["norm/bias"]
    a = ln @ params["fc1/kernel"] + params["fc1/bias"]
    # flax's default GELU is the tanh approximation: off torch's exact (erf) one by more than float32 rounding
    tanh_gelu = 0.5 * a * (1 + np.tanh(np.sqrt(2 / np.pi) * (a + 0.044715 * a ** 3)))
    z_tanh = (tanh_gelu @ params["fc2/kernel"] + params["fc2/bias"]).reshape(z.shape)
    assert np.abs(z_tanh - z).max() > 1e-4
    exact = 0.5 * a * (1 + erf(a / np.sqrt(2)))
    np.testing.assert_allclose((exact @ params["fc2/kernel"] + params["fc2/bias"]).reshape(z.shape), z,
                               atol=2e-6, rtol=1e-5)
    with pytest.raises(ValueError):  # torch's (out, in) weight used as a flax kernel does not chain
        ln @ proj.fc1.weight.detach().numpy()


def test_npz_round_trip_is_bit_exact(tmp_path):
    proj = _projector(seed=3)
    back = load_flax_npz(save_flax_npz(proj, tmp_path / "projector_flax.npz"))
    assert back.config == proj.config
    for k, v in proj.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k


def test_bad_params_are_named(tmp_path):
    params = to_flax_params(_projector())
    with pytest.raises(VlaAdapterError, match=r"missing \['fc2/bias'\]"):
        from_flax_params({k: v for k, v in params.items() if k != "fc2/bias"}, 64)
    with pytest.raises(VlaAdapterError, match="not a multiple of embed_width 60"):
        from_flax_params(params, 60)
    bad = dict(params, **{"fc2/kernel": params["fc2/kernel"][:40]})
    with pytest.raises(VlaAdapterError, match="do not chain"):
        from_flax_params(bad, 64)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(VlaAdapterError, match="junk.npz: not a readable NPZ"):
        load_flax_npz(tmp_path / "junk.npz")
