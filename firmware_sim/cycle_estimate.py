"""The budget's fallback when the Arm toolchain is missing: kernel cycles per tick estimated from the model size,
with coefficients fitted on emulator measurements of this kernel (never the MLPerf Tiny cycles/MAC of other
kernels, which are ~8x faster than this tick).

    cycles = a * MACs + b * state elements + c * (n_layers * d_model) + d        (per profile, per bound)

State elements (n_layers * n_channels * d_inner * d_state) carry the selective scan's per-element work (decay
table, requantisations), which is most of the tick and which the MAC count does not weigh. Measured by
`python benchmarks/cycle_estimate_calibration.py` (reports/cycle_estimate_calibration.json) on the emulated
Cortex-M4/M7/M0+ builds; each bound's fit is widened by its largest relative residual on the calibration
sizes, so the band holds every measured size. Every figure from here is an estimate and is labelled so.
"""

from __future__ import annotations

from .errors import FirmwareSimError

SOURCE = "estimate"
# profile -> bound -> [a per MAC, b per state element, c per (layer x d_model), d]; see the module docstring.
# Measured 179.9 s, 6 ticks per size, sizes in reports/cycle_estimate_calibration.json.
COEFFICIENTS: dict[str, dict[str, list[float]]] = {
    "cortex-m4f-168": {
        "nominal": [4.64182, 91.2044, 452.246, 9334.93],
        "low": [3.12744, 71.6383, 258.232, 7020.1],
        "high": [6.39448, 118.242, 584.264, 14147.4],
    },
    "cortex-m7-480": {
        "nominal": [2.28918, 46.0148, 251.53, 4326.8],
        "low": [1.23621, 27.9887, 131.83, 2788.23],
        "high": [4.50146, 81.67, 323.195, 9098.22],
    },
    "esp32-s3-240": {
        "nominal": [5.19064, 102.918, 492.519, 9853.13],
        "low": [2.53322, 58.027, 209.168, 5686.28],
        "high": [16.9062, 315.56, 1451.74, 34349.7],
    },
    "cortex-m0plus-64": {
        "nominal": [12.838, 520.528, 5662.8, -9064.7],
        "low": [11.8259, 503.12, 5529, -12661.4],
        "high": [15.1345, 553.165, 6232.72, -9698.34],
    },
}
MAX_RELATIVE_RESIDUAL: dict[str, dict[str, float]] = {
    "cortex-m4f-168": {"nominal": 0.0536, "low": 0.0667, "high": 0.0508},
    "cortex-m7-480": {"nominal": 0.0472, "low": 0.0576, "high": 0.0600},
    "esp32-s3-240": {"nominal": 0.0576, "low": 0.0667, "high": 0.0579},
    "cortex-m0plus-64": {"nominal": 0.0424, "low": 0.0453, "high": 0.0413},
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


def estimate_kernel_cycles(profile_name: str, config: dict) -> dict[str, float]:
    """Kernel cycles per tick {"nominal", "low", "high"} of an image with header `config` on `profile_name`;
    low/high are the fitted bounds widened by their largest calibration residual."""
    if profile_name not in COEFFICIENTS:
        raise FirmwareSimError(f"no calibrated cycle estimate for profile {profile_name!r}; known: "
                               f"{sorted(COEFFICIENTS)} (run benchmarks/cycle_estimate_calibration.py)")
    x = [*features(config).values(), 1.0]
    out = {}
    for b in ("nominal", "low", "high"):
        c = sum(w * v for w, v in zip(COEFFICIENTS[profile_name][b], x))
        r = MAX_RELATIVE_RESIDUAL[profile_name][b]
        out[b] = c * (1.0 - r) if b == "low" else c * (1.0 + r) if b == "high" else c
    if not all(v > 0 for v in out.values()):
        raise FirmwareSimError(f"cycle estimate for {profile_name} is not positive for config {config}")
    return out
