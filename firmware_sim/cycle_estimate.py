"""The budget's fallback when the Arm toolchain is missing: kernel cycles per tick estimated from the model size,
with coefficients fitted on emulator measurements of this kernel (never the MLPerf Tiny cycles/MAC of other
kernels, which are ~8x faster than this tick).

    cycles = a * MACs + b * state elements + c * (n_layers * d_model) + d        (per profile, per bound)

State elements (n_layers * n_channels * d_inner * d_state) carry the selective scan's per-element work (decay
table, requantisations), which is most of the tick and which the MAC count does not weigh. Measured by
`python benchmarks/cycle_estimate_calibration.py` (reports/cycle_estimate_calibration.json) on the emulated
Cortex-M4/M7/M0+ builds; each bound's fit is widened by its largest relative residual on the calibration
sizes, so the band holds every measured size. Every figure from here is an estimate and is labelled so.

Weight placement: the estimate follows the builds' rule (weight_placement.choose_placement, on the profile's
SRAM with the table and runtime-RAM sizes estimated from the image): weights placed in SRAM pay no flash wait
states, weights left in flash pay flash_ws_per_weight_byte per image weight byte, as in mcu_profiles.cycles_for.
The coefficients are fitted on wait-state-free kernel cycles (cycles_for with flash_weight_bytes=0), so the
placement's wait states are the only flash term.
"""

from __future__ import annotations

from .errors import FirmwareSimError
from .mcu_profiles import get_profile
from .weight_placement import Placement, choose_placement, estimate_runtime_ram_bytes, estimate_table_bytes

SOURCE = "estimate"
# profile -> bound -> [a per MAC, b per state element, c per (layer x d_model), d]; see the module docstring.
# Measured 52.5 s, 6 ticks per size, sizes in reports/cycle_estimate_calibration.json (optimized
# kernel, spec_version 2), on kernel cycles without flash wait states; with its placement the estimate is within
# 13.3 % of every emulated row of reports/firmware_budget.json (budget_sweep_check).
COEFFICIENTS: dict[str, dict[str, list[float]]] = {
    "cortex-m4f-168": {
        "nominal": [4.05866, 15.8413, 566.443, 6652.75],
        "low": [3.05999, 17.2602, 441.025, 5385.45],
        "high": [4.82881, 19.4065, 670.032, 7580.85],
    },
    "cortex-m7-480": {
        "nominal": [2.26799, 8.37017, 283.232, 3703.63],
        "low": [1.27243, 6.70429, 160.649, 2283.24],
        "high": [4.36472, 13.6541, 479.675, 7050.74],
    },
    "esp32-s3-240": {
        "nominal": [4.87039, 19.0096, 679.732, 7983.31],
        "low": [2.4786, 13.9807, 357.231, 4362.21],
        "high": [14.4864, 58.2195, 2010.1, 22742.5],
    },
    "cortex-m0plus-64": {
        "nominal": [8.42839, 154.785, 2585.64, 11549.6],
        "low": [8.42839, 154.785, 2585.64, 11549.6],
        "high": [8.45787, 163.909, 2924.45, 11097.7],
    },
}
# each bound's largest relative residual on the calibration sizes, rounded up to 1e-4
MAX_RELATIVE_RESIDUAL: dict[str, dict[str, float]] = {
    "cortex-m4f-168": {"nominal": 0.0791, "low": 0.0782, "high": 0.0729},
    "cortex-m7-480": {"nominal": 0.078, "low": 0.0798, "high": 0.0813},
    "esp32-s3-240": {"nominal": 0.0791, "low": 0.0782, "high": 0.0729},
    "cortex-m0plus-64": {"nominal": 0.0162, "low": 0.0162, "high": 0.0085},
}


def features(config: dict) -> dict[str, int]:
    """The estimate's regressors from an image header config (firmware image CONFIG_FIELDS words)."""
    from tacmamba.config import EncoderConfig  # (imports torch: only when an estimate is needed)
    from tacmamba.model_cost import step_cost

    cfg = EncoderConfig(d_model=int(config["d_model"]), n_layers=int(config["n_layers"]),
                        d_state=int(config["d_state"]), d_conv=int(config["d_conv"]),
                        n_channels=int(config["n_channels"]), expand=int(config["d_inner"]) // int(config["d_model"]),
                        dt_rank=int(config["dt_rank"]))
    macs = step_cost(cfg).macs
    state = int(config["n_layers"]) * int(config["n_channels"]) * int(config["d_inner"]) * int(config["d_state"])
    return {"macs": int(macs), "state_elements": state, "layer_d_model": int(config["n_layers"]) *
            int(config["d_model"])}


def estimate_placement(profile_name: str, config: dict, image_weight_bytes: int, ram_state_bytes: int,
                       weights: str = "auto") -> Placement:
    """The weight placement a build of this image would get on `profile_name` (weight_placement's rule on the
    estimated table and runtime-RAM sizes; Placement.estimate True)."""
    memory = get_profile(profile_name).memory
    tables = estimate_table_bytes(config, image_weight_bytes)
    runtime = estimate_runtime_ram_bytes(ram_state_bytes, int(config["n_channels"]),
                                         int(config["n_channels"]) * int(config["d_model"]))
    return choose_placement(memory, tables, runtime, requested=weights, estimate=True)


def estimate_kernel_cycles(profile_name: str, config: dict, image_weight_bytes: int, ram_state_bytes: int,
                           weights: str = "auto", coefficients: dict | None = None,
                           max_relative_residual: dict | None = None) -> dict[str, float]:
    """Kernel cycles per tick {"nominal", "low", "high"} of an image with header `config` (its integer weights
    `image_weight_bytes` and state `ram_state_bytes`, bytes) on `profile_name`, with the weights where
    estimate_placement puts them (or `weights` "sram" / "flash"); low/high are the fitted bounds widened by their
    largest calibration residual. `coefficients` / `max_relative_residual` ({bound: ...} of this profile, fitted on
    wait-state-free cycles like the module's) replace the module's, to check a fresh calibration before it is
    copied here."""
    if profile_name not in COEFFICIENTS and coefficients is None:
        raise FirmwareSimError(f"no calibrated cycle estimate for profile {profile_name!r}; known: "
                               f"{sorted(COEFFICIENTS)} (run benchmarks/cycle_estimate_calibration.py)")
    fresh = coefficients is not None
    coeffs = coefficients if fresh else COEFFICIENTS[profile_name]
    resid = max_relative_residual if fresh else MAX_RELATIVE_RESIDUAL[profile_name]
    profile = get_profile(profile_name)
    placement = estimate_placement(profile_name, config, image_weight_bytes, ram_state_bytes, weights)
    in_flash = image_weight_bytes if placement.weights_in == "flash" else 0
    x = [*features(config).values(), 1.0]
    out = {}
    for b in ("nominal", "low", "high"):
        c = sum(w * v for w, v in zip(coeffs[b], x))
        r = resid[b]
        c = c * (1.0 - r) if b == "low" else c * (1.0 + r) if b == "high" else c
        # wait states are scaled like the instruction-mix cycles (mcu_profiles.cycles_for)
        scale = profile.core_scale.at(b) * profile.isa_factor.at(b)
        out[b] = c + in_flash * profile.flash_ws_per_weight_byte.at(b) * scale
    if not all(v > 0 for v in out.values()):
        raise FirmwareSimError(f"cycle estimate for {profile_name} is not positive for config {config}")
    return out
