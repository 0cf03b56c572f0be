"""What a valid firmware image of a given header config holds: every section's dtype, shape and value range.

`validate_image` is the one consistency check of the format (used by `image_format.decode_image` and
`encode_image`, so by every reader and writer; images are `image_format.FirmwareImage`, which imports this
module, not the reverse): the config words within the spec's and the kernel's limits,
exactly the sections of QUANTIZATION.md section 6 with the dtypes and shapes the config implies, multipliers
and shifts in the ranges the primitives need, the stored tables equal to the spec's tables, and a readable
`meta.json` with the activation scales. An image that passes can be run by every kernel without an index or
shape error. Also here: the image's memory sizes and its metadata (scales for the host).
"""

from __future__ import annotations

import json
import math

import numpy as np

from .errors import ImageFormatError
from .limits import SIZE_LIMITS
from .lut import exp2_table, log1px_table, sigmoid_table

SPEC_VERSION = 2       # 2: factored state scale rho_e nu_n (QUANTIZATION.md 5.3 steps 7-8)
FIXED_CONFIG = {"act_bits": 16, "weight_bits": 8, "input_frac_bits": 12, "z_frac_bits": 16, "delta_frac_bits": 26,
                "spec_version": SPEC_VERSION}
STATE_BITS = (16, 32)
# per-layer activation scales in act.scales (besides "resid" and "feat")
LAYER_SCALES = ("u", "x", "z", "xc", "xs", "dr", "B", "C", "dtp", "y", "g", "yg")

I8, U8, I16, U16, I32, I64, F32 = (np.dtype(t) for t in ("<i1", "u1", "<i2", "<u2", "<i4", "<i8", "<f4"))


def expected_sections(config: dict) -> dict[str, tuple[np.dtype, tuple]]:
    """{section name: (dtype, shape)} of a valid image with this header config, in the writer's order
    (meta.json's length is free: shape None)."""
    D, E, N, K, R, C, nl = (int(config[k]) for k in ("d_model", "d_inner", "d_state", "d_conv", "dt_rank",
                                                     "n_channels", "n_layers"))
    out = {"revin.params": (I64, (5,)), "embed.w": (I8, (C, D)), "embed.b": (I64, (C, D)),
           "embed.m": (I32, (C, D)), "embed.s": (I32, (C, D)), "embed.wscale": (F32, (C, D))}
    for li in range(nl):
        L = f"L{li}."
        out.update({
            L + "norm.g": (I32, (D,)), L + "norm.eps": (I64, (1,)),
            L + "in_proj.w": (I8, (2 * E, D)), L + "in_proj.m": (I32, (2 * E,)), L + "in_proj.s": (I32, (2 * E,)),
            L + "in_proj.wscale": (F32, (2 * E,)),
            L + "conv.w": (I8, (E, K)), L + "conv.b": (I64, (E,)), L + "conv.m": (I32, (E,)),
            L + "conv.s": (I32, (E,)), L + "conv.wscale": (F32, (E,)),
            L + "silu_x.p": (I32, (2,)), L + "silu_x.o": (I32, (2,)),
            L + "x_proj.w": (I8, (R + 2 * N, E)), L + "x_proj.m": (I32, (R + 2 * N,)),
            L + "x_proj.s": (I32, (R + 2 * N,)), L + "x_proj.wscale": (F32, (R + 2 * N,)),
            L + "dt_proj.w": (I8, (E, R)), L + "dt_proj.b": (I64, (E,)), L + "dt_proj.m": (I32, (E,)),
            L + "dt_proj.s": (I32, (E,)), L + "dt_proj.wscale": (F32, (E,)),
            L + "softplus": (I32, (4,)), L + "A.q": (I32, (E, N)), L + "A.shift": (I32, (1,)),
            L + "bc.m": (I32, (N,)), L + "bc.s": (I32, (N,)),
            L + "dxr.m": (I32, (E,)), L + "dxr.s": (I32, (E,)),
            L + "cy.m": (I32, (N,)), L + "cy.s": (I32, (N,)),
            L + "y.m": (I32, (E,)), L + "y.s": (I32, (E,)),
            L + "D.w": (I8, (E,)), L + "D.m": (I32, (E,)), L + "D.s": (I32, (E,)), L + "D.wscale": (F32, (E,)),
            L + "silu_z.p": (I32, (2,)), L + "silu_z.o": (I32, (2,)), L + "gate": (I32, (2,)),
            L + "out_proj.w": (I8, (D, E)), L + "out_proj.m": (I32, (D,)), L + "out_proj.s": (I32, (D,)),
            L + "out_proj.wscale": (F32, (D,)),
            L + "dx.scale": (F32, (E,)), L + "ssm.scale": (F32, (E, N)),
            L + "ssm.rho": (F32, (E,)), L + "ssm.nu": (F32, (N,)),
        })
    out.update({"norm_f.g": (I32, (D,)), "norm_f.eps": (I64, (1,)), "lut.sigmoid": (U16, (513,)),
                "lut.exp2": (I32, (257,)), "lut.log1px": (I32, (257,)),
                "act.scales": (F32, (2 + len(LAYER_SCALES) * nl,)), "meta.json": (U8, None)})
    return out


def _requant_pairs(config: dict) -> list[tuple[str, str]]:
    """(multiplier section, shift section) of every requantisation, including the [M, s] pair sections."""
    pairs = [("embed.m", "embed.s")]
    for li in range(int(config["n_layers"])):
        L = f"L{li}."
        pairs += [(L + a, L + b) for a, b in (("in_proj.m", "in_proj.s"), ("conv.m", "conv.s"), ("x_proj.m",
                  "x_proj.s"), ("dt_proj.m", "dt_proj.s"), ("bc.m", "bc.s"), ("dxr.m", "dxr.s"), ("cy.m", "cy.s"),
                  ("y.m", "y.s"), ("D.m", "D.s"), ("out_proj.m", "out_proj.s"))]
    return pairs


def _pair_sections(config: dict) -> list[str]:
    return [f"L{li}.{n}" for li in range(int(config["n_layers"]))
            for n in ("silu_x.p", "silu_x.o", "silu_z.p", "silu_z.o", "gate")]


def _check_config(config: dict, source: str) -> None:
    for k in (*SIZE_LIMITS, *FIXED_CONFIG, "state_bits", "revin_mode"):
        if k not in config:
            raise ImageFormatError(f"{source}: header config lacks {k!r}")
    for k, (lo, hi) in SIZE_LIMITS.items():
        v = int(config[k])
        if not lo <= v <= hi:
            raise ImageFormatError(f"{source}: header config {k} = {v}, expected {lo} <= {k} <= {hi} "
                                   "(integer_step.limits)")
    for k, want in FIXED_CONFIG.items():
        if int(config[k]) != want:
            raise ImageFormatError(f"{source}: header config {k} = {config[k]}, this reader implements {k} = {want}")
    if int(config["state_bits"]) not in STATE_BITS:
        raise ImageFormatError(f"{source}: header config state_bits = {config['state_bits']}, expected one of "
                               f"{STATE_BITS}")
    if int(config["revin_mode"]) not in (0, 1):
        raise ImageFormatError(f"{source}: header config revin_mode = {config['revin_mode']}, expected 0 (none) "
                               "or 1 (streaming)")


def _check_range(image, name: str, lo: int, hi: int, source: str, what: str) -> None:
    a = np.asarray(image.sections[name], np.int64)
    bad = (a < lo) | (a > hi)
    if bad.any():
        idx = np.unravel_index(int(np.flatnonzero(bad)[0]), a.shape) if a.ndim else ()
        raise ImageFormatError(f"{source}: section {name!r}{list(idx)} = {int(a[idx])}: {what} must lie in "
                               f"[{lo}, {hi}]")


def validate_image(image, source: str = "<image>") -> None:
    """Raise ImageFormatError unless `image` is a consistent image of its own header config (module docstring)."""
    c = image.config
    _check_config(c, source)
    want = expected_sections(c)
    have = image.sections
    missing = [n for n in want if n not in have]
    if missing:
        raise ImageFormatError(f"{source}: lacks section(s) {missing[:6]}{' ...' if len(missing) > 6 else ''} that "
                               f"an image with d_model={c['d_model']}, n_layers={c['n_layers']} holds")
    extra = [n for n in have if n not in want]
    if extra:
        raise ImageFormatError(f"{source}: unexpected section(s) {extra[:6]} (not part of spec_version "
                               f"{SPEC_VERSION})")
    for name, (dt, shape) in want.items():
        arr = np.asarray(have[name])
        if np.dtype(arr.dtype.str.replace("=", "<").replace("|", "<")) != dt:
            raise ImageFormatError(f"{source}: section {name!r} has dtype {arr.dtype}, expected {dt}")
        if shape is not None and tuple(arr.shape) != shape:
            raise ImageFormatError(f"{source}: section {name!r} has shape {list(arr.shape)}, the header config "
                                   f"(d_model={c['d_model']}, d_inner={c['d_inner']}, d_state={c['d_state']}, "
                                   f"d_conv={c['d_conv']}, dt_rank={c['dt_rank']}, n_channels={c['n_channels']}) "
                                   f"implies {list(shape)}")
    for m, s in _requant_pairs(c):
        _check_range(image, m, 0, 2**31 - 1, source, "a requantisation multiplier")
        _check_range(image, s, 1, 62, source, "a requantisation shift")
    for name in _pair_sections(c):
        _check_range(image, name, 0, 2**31 - 1, source, "[multiplier, shift]")
        s = int(np.asarray(have[name])[1])
        if not 1 <= s <= 62:
            raise ImageFormatError(f"{source}: section {name!r}[1] = {s}: a requantisation shift must lie in [1, 62]")
    for li in range(int(c["n_layers"])):
        L = f"L{li}."
        sp = np.asarray(have[L + "softplus"], np.int64)
        if (sp[[0, 2]] < 0).any() or not (1 <= sp[1] <= 62 and 1 <= sp[3] <= 62):
            raise ImageFormatError(f"{source}: section {L}softplus = {sp.tolist()}, expected [Mt >= 0, 1 <= st <= 62, "
                                   "Mv >= 0, 1 <= sv <= 62]")
        _check_range(image, L + "A.shift", 2, 36, source, "A.shift sA (Delta*A shift 26 + sA - 24 in [4, 38])")
        _check_range(image, L + "A.q", 0, 2**31 - 1, source, "A.q = |A| / ln 2 in Q(sA)")
        _check_range(image, L + "norm.eps", 1, 2**62, source, "an RMSNorm eps")
    _check_range(image, "norm_f.eps", 1, 2**62, source, "an RMSNorm eps")
    if int(c["revin_mode"]) == 1:
        alpha, sa, floor, eps, _ = (int(v) for v in np.asarray(have["revin.params"]))
        if not ((1 << 15) <= alpha < (1 << 16) and 1 <= sa <= 62 and floor >= 1 and eps >= 0):
            raise ImageFormatError(f"{source}: section 'revin.params' = {[alpha, sa, floor, eps]}, expected "
                                   "alpha in [2^15, 2^16), 1 <= sa <= 62, sigma_floor >= 1, eps >= 0")
    elif np.asarray(have["revin.params"]).any():
        raise ImageFormatError(f"{source}: header config revin_mode = 0 (none) but section 'revin.params' holds "
                               "streaming RevIN constants (expected zeros)")
    for name, table in (("lut.sigmoid", sigmoid_table()), ("lut.exp2", exp2_table()), ("lut.log1px", log1px_table())):
        if not np.array_equal(np.asarray(have[name]), table):
            raise ImageFormatError(f"{source}: section {name!r} differs from the spec's table (QUANTIZATION.md 3)")
    meta = _parse_meta(have["meta.json"], source)
    names = meta.get("act_scale_names")
    scales = meta.get("act_scales")
    wanted_names = sorted(["resid", "feat"] + [f"L{li}.{n}" for li in range(int(c["n_layers"])) for n in LAYER_SCALES])
    if names != wanted_names or not isinstance(scales, dict) or sorted(scales) != wanted_names:
        raise ImageFormatError(f"{source}: meta.json act_scale_names/act_scales do not list the {len(wanted_names)} "
                               f"activation scales of an image with n_layers={c['n_layers']}")
    bad = [k for k, v in scales.items() if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0)]
    if bad:
        raise ImageFormatError(f"{source}: meta.json act_scales {bad[:4]} must be finite numbers > 0")
    _check_meta_agrees(c, meta, source)


def _check_meta_agrees(c: dict, meta: dict, source: str) -> None:
    """The encoder config and state width recorded in meta.json must be the header's (an edited header word
    that keeps every section shape, e.g. revin_mode or state_bits, is caught here)."""
    enc = meta.get("encoder_config")
    if not isinstance(enc, dict):
        raise ImageFormatError(f"{source}: meta.json has no encoder_config object")
    words = {"d_model": enc.get("d_model"), "n_layers": enc.get("n_layers"), "d_state": enc.get("d_state"),
             "d_conv": enc.get("d_conv"), "n_channels": enc.get("n_channels"),
             "revin_mode": {"streaming": 1, "none": 0}.get(enc.get("revin")),
             "state_bits": meta.get("ssm_state_bits"), "spec_version": meta.get("spec_version")}
    for k, v in words.items():
        if v != int(c[k]):
            raise ImageFormatError(f"{source}: header config {k} = {c[k]} but meta.json records {v!r}")


def _parse_meta(raw, source: str) -> dict:
    try:
        meta = json.loads(bytes(np.asarray(raw, np.uint8).tobytes()).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ImageFormatError(f"{source}: section 'meta.json' is not UTF-8 JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ImageFormatError(f"{source}: section 'meta.json' holds a {type(meta).__name__}, expected an object")
    return meta


def image_meta(image) -> dict:
    """The image's `meta.json`: encoder config, act_scale_names / act_scales, headrooms, calibration summary."""
    return _parse_meta(image["meta.json"], "firmware image")


def act_scale(image, name: str) -> float:
    """Real value of one LSB of activation `name` (e.g. "feat", "resid", "L0.u"): real = int * scale."""
    scales = image_meta(image).get("act_scales", {})
    if name not in scales:
        raise ImageFormatError(f"firmware image meta.json has no activation scale {name!r}")
    return float(scales[name])


def weight_sections(image) -> dict[str, np.ndarray]:
    """The integer sections the tick reads (weights, biases, multipliers, LUTs): what goes to flash."""
    return {k: np.asarray(v) for k, v in image.sections.items()
            if np.asarray(v).dtype.kind in "iu" and k != "meta.json"}


def flash_weight_bytes(image) -> int:
    """Bytes of flash for the integer sections (weight_sections)."""
    return int(sum(v.nbytes for v in weight_sections(image).values()))


def ram_state_bytes(image) -> int:
    """Bytes of RAM for the recurrent state: per channel the 4 int64 RevIN words (32 bytes), and per layer the
    int16 conv state (E, K-1) and the int16 (int32 for state_bits 32) SSM state (E, N)."""
    c = image.config
    state_bytes = 4 if c.get("state_bits") == 32 else 2
    per_ch = 8 * 4 + c["n_layers"] * c["d_inner"] * (2 * (c["d_conv"] - 1) + state_bytes * c["d_state"])
    return int(c["n_channels"] * per_ch)
