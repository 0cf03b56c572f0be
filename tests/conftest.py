"""Shared fixtures and markers of the test suite (tests live in one folder per package).

Markers:
- ``slow``: full-size runs, deselected by default in ``make test`` only if ``-m "not slow"`` is passed;
- ``needs_arm``: needs arm-none-eabi-gcc and unicorn (the emulated Cortex-M); skips with the packages to install;
- ``needs_qemu``: needs qemu-system-arm (the emulated STM32F405 board); skips naming the package.

Fixtures built once per session (torch and the quantizer are imported only by the tests that ask for them):
``tiny_encoder`` (a small fresh encoder), ``default_encoder`` (the default config, seed 0), ``default_image``
(its quantized firmware image) and ``tiny_image``.
"""

from __future__ import annotations

import os
import shutil

import pytest

# One intra-op thread per test process: on a shared 2-core machine a second torch thread made step loops
# ~30x slower (thread oversubscription), and the tests measure behaviour, not speed. Set before torch loads.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session", autouse=True)
def native_step_cache(tmp_path_factory):
    """The native host step's build cache in the session's temporary folder, not the user's ~/.cache."""
    old = os.environ.get("TACMAMBA_NATIVE_CACHE")
    os.environ["TACMAMBA_NATIVE_CACHE"] = str(tmp_path_factory.mktemp("native_step_cache"))
    yield
    if old is None:
        os.environ.pop("TACMAMBA_NATIVE_CACHE", None)
    else:
        os.environ["TACMAMBA_NATIVE_CACHE"] = old


ARM_PACKAGES = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi; pip install unicorn"


def _have_arm() -> bool:
    from firmware_sim.arm_emulator import have_unicorn
    from firmware_sim.cross_build import have_arm_gcc

    return have_arm_gcc() and have_unicorn()


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a full-size run (minutes)")
    config.addinivalue_line("markers", "needs_arm: needs arm-none-eabi-gcc and unicorn (emulated Cortex-M)")
    config.addinivalue_line("markers", "needs_qemu: needs qemu-system-arm (emulated STM32F405 board)")


def pytest_collection_modifyitems(config, items):
    have_arm = None
    have_qemu = shutil.which("qemu-system-arm") is not None
    for item in items:
        if "needs_arm" in item.keywords:
            if have_arm is None:
                have_arm = _have_arm()
            if not have_arm:
                item.add_marker(pytest.mark.skip(reason=f"emulated Cortex-M test skipped: install with {ARM_PACKAGES}"))
        if "needs_qemu" in item.keywords and not have_qemu:
            item.add_marker(pytest.mark.skip(reason="QEMU board test skipped: apt-get install qemu-system-arm"))


@pytest.fixture(scope="session")
def tiny_encoder():
    """A fresh small encoder (d_model 8, 1 layer, d_state 4), eval mode, seed 0."""
    import torch

    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(0)
    return TacMambaEncoder(EncoderConfig(d_model=8, n_layers=1, d_state=4)).eval()


@pytest.fixture(scope="session")
def default_encoder():
    """The default encoder config (d_model 16, 2 layers, d_state 16), fresh weights, seed 0, eval mode."""
    import torch

    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(0)
    return TacMambaEncoder(EncoderConfig()).eval()


def _quantize(encoder, ticks: int = 800, ssm_state_bits: int = 16):
    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder

    cal = tactile_streams(2, ticks, encoder.config.n_channels, seed=0)
    return quantize_encoder(encoder, calibration_ranges(encoder, cal), ssm_state_bits=ssm_state_bits)


@pytest.fixture(scope="session")
def default_image(default_encoder):
    """The quantized firmware image of `default_encoder` (int16 SSM state), calibrated on 2 x 800 ticks."""
    return _quantize(default_encoder)


@pytest.fixture(scope="session")
def tiny_image(tiny_encoder):
    """The quantized firmware image of `tiny_encoder` (int16 SSM state)."""
    return _quantize(tiny_encoder, ticks=600)
