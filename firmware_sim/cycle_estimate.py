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
The coefficients were fitted on cycles that charged the wait states of every image weight byte (all builds read
their weights from flash then), so while FIT_INCLUDES_FLASH_WS is True the estimate first takes that term out;
a re-fit on wait-state-free kernel cycles (cycles_for with flash_weight_bytes=0) sets it False.
"""

from __future__ import annotations

from .errors import FirmwareSimError
from .mcu_profiles import get_profile
from .weight_placement import Placement, choose_placement, estimate_runtime_ram_bytes, estimate_table_bytes

SOURCE = "estimate"
# profile -> bound -> [a per MAC, b per state element, c per (layer x d_model), d]; see the module docstring.
# Measured 33.2 s, 6 ticks per size, sizes in reports/cycle_estimate_calibration.json (optimized kernel);
# the fit's nominal estimate is within 10.2 % of every measured row of reports/firmware_budget.json
# (budget_sweep_check).
COEFFICIENTS: dict[str, dict[str, list[float]]] = {
    "cortex-m4f-168": {
        "nominal": [4.62087, 50.1392, 572.206, 7379.77],
        "low": [3.26217, 36.0643, 421.723, 5156.83],
        "high": [6.38769, 74.1169, 787.8, 11684.3],
    },
    "cortex-m7-480": {
        "nominal": [2.27638, 24.8461, 291.499, 3411.74],
        "low": [1.30131, 14.6444, 166.879, 2100.2],
        "high": [4.53129, 44.6796, 473.286, 6947.07],
    },
    "esp32-s3-240": {
        "nominal": [5.1655, 53.6393, 636.471, 7506.95],
        "low": [2.64235, 29.2121, 341.595, 4177.03],
        "high": [16.8858, 183.185, 2062.34, 26960.2],
    },
    "cortex-m0plus-64": {
        "nominal": [11.8199, 240.231, 2127.44, 17880],
        "low": [10.8077, 222.824, 1993.64, 14283.2],
        "high": [12.0271, 247.772, 2398.1, 18263.4],
    },
}
FIT_INCLUDES_FLASH_WS = True     # see the module docstring
# The flash wait states per weight byte (mcu_profiles, {nominal, low, high}) in force when COEFFICIENTS were
# fitted, which the fitted cycles therefore contain for every image weight byte.
FIT_FLASH_WS_PER_WEIGHT_BYTE: dict[str, dict[str, float]] = {
    "cortex-m4f-168": {"nominal": 5 / 16, "low": 0.0, "high": 5 / 4},
    "cortex-m7-480": {"nominal": 0.0, "low": 0.0, "high": 0.1},
    "esp32-s3-240": {"nominal": 0.0, "low": 0.0, "high": 0.5},
    "cortex-m0plus-64": {"nominal": 2.0, "low": 1.0, "high": 2.0},
}
MAX_RELATIVE_RESIDUAL: dict[str, dict[str, float]] = {
    "cortex-m4f-168": {"nominal": 0.0435, "low": 0.0471, "high": 0.0361},
    "cortex-m7-480": {"nominal": 0.0515, "low": 0.0476, "high": 0.0540},
    "esp32-s3-240": {"nominal": 0.0478, "low": 0.0471, "high": 0.0421},
    "cortex-m0plus-64": {"nominal": 0.0209, "low": 0.0223, "high": 0.0179},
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
                           weights: str = "auto") -> dict[str, float]:
    """Kernel cycles per tick {"nominal", "low", "high"} of an image with header `config` (its integer weights
    `image_weight_bytes` and state `ram_state_bytes`, bytes) on `profile_name`, with the weights where
    estimate_placement puts them (or `weights` "sram" / "flash"); low/high are the fitted bounds widened by their
    largest calibration residual."""
    if profile_name not in COEFFICIENTS:
        raise FirmwareSimError(f"no calibrated cycle estimate for profile {profile_name!r}; known: "
                               f"{sorted(COEFFICIENTS)} (run benchmarks/cycle_estimate_calibration.py)")
    profile = get_profile(profile_name)
    placement = estimate_placement(profile_name, config, image_weight_bytes, ram_state_bytes, weights)
    in_flash = image_weight_bytes if placement.weights_in == "flash" else 0
    x = [*features(config).values(), 1.0]
    out = {}
    for b in ("nominal", "low", "high"):
        c = sum(w * v for w, v in zip(COEFFICIENTS[profile_name][b], x))
        r = MAX_RELATIVE_RESIDUAL[profile_name][b]
        c = c * (1.0 - r) if b == "low" else c * (1.0 + r) if b == "high" else c
        # wait states are scaled like the instruction-mix cycles (mcu_profiles.cycles_for)
        scale = profile.core_scale.at(b) * profile.isa_factor.at(b)
        if FIT_INCLUDES_FLASH_WS:
            c -= image_weight_bytes * FIT_FLASH_WS_PER_WEIGHT_BYTE[profile_name][b] * scale
        out[b] = c + in_flash * profile.flash_ws_per_weight_byte.at(b) * scale
    if not all(v > 0 for v in out.values()):
        raise FirmwareSimError(f"cycle estimate for {profile_name} is not positive for config {config}")
    return out
