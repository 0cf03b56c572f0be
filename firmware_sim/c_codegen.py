"""Generate the C99 firmware sources of one image: sizes, weights and tables as `static const` data.

Output (in `out_dir`): `fw_kernel.h` (the entry points the runtime and harness use), `fw_model_data.h`
(#defines for the sizes and for the numbered tick steps of integer_step.tick_steps (`TM_STEP_*`, with the
`TM_STEP_MARK(step)` hook the step source calls at the start of each step: empty unless a build defines
it), every integer section of the image as a const array (on Arm each in its own `.tm_weights.<name>`
section, which the linker script places in SRAM or flash: firmware_sim.weight_placement), the per-layer pointer
table) and a copy of `tacmamba_step.c`, the step itself (spec section 5, sizes taken from the generated defines so
loops have constant trip counts). Only integer sections are emitted: the float `*.scale` sections stay on the host, so
no float can reach the tick path. The image is validated first (integer_step.image_layout.validate_image).

Besides the image's sections it emits tables derived from them for the optimized kernel (the same integers,
rearranged or combined exactly): each row's largest A.q, the (X[j], X[j+1] - X[j]) slopes of lut.exp2 and
dt_proj.b x dt_proj.m; and TM_* flags for every bound the optimized code relies on (requantisation shifts in
33..62, 32-bit accumulators, ...), each checked here on the image so that an image outside it builds the general path.

Accumulator widths are chosen from the sizes: an int8 x int16 dot product over n terms is bounded by
n * 127 * 32768, which fits int32 for n <= 515; then the requantisation is one 32 x 32 -> 64 multiply.
Larger sizes fall back to int64 accumulators. Both give the same integers (no overflow either way).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from integer_step.image_format import FirmwareImage
from integer_step.image_layout import flash_weight_bytes, ram_state_bytes, validate_image, weight_sections
from integer_step.tick_steps import TickStep
from tacbase.atomic_output import atomic_write_text

from .errors import FirmwareSimError

RUNTIME_DIR = Path(__file__).resolve().parent / "c_runtime"
STEP_SOURCE = RUNTIME_DIR / "tacmamba_step.c"
INT32_DOT_MAX_TERMS = (2**31 - 1) // (127 * 32768)     # 515
STEP_MARK_SECTION = ".tm_step_marks"   # (address, TickStep) word pairs of the Arm build's step markers
WEIGHTS_SECTION_PREFIX = ".tm_weights."   # one input section per table: the linker script places them all
WEIGHTS_MACRO = "TM_WEIGHTS"
# Every weight and derived table goes into its own `.tm_weights.<name>` section on Arm builds, so the linker
# script (c_runtime/cortex_m.ld, the board's .ld) can place the tables in SRAM (copied from flash at reset) or
# leave them in flash, per build, without touching the C; --gc-sections still drops the tables a kernel never uses.
WEIGHTS_MACRO_DEF = [
    "#if defined(__arm__)",
    f'#define {WEIGHTS_MACRO}(name) __attribute__((section("{WEIGHTS_SECTION_PREFIX}" #name)))',
    "#else",
    f"#define {WEIGHTS_MACRO}(name)",
    "#endif", ""]

_CTYPE = {"int8": "int8_t", "uint8": "uint8_t", "int16": "int16_t", "uint16": "uint16_t", "int32": "int32_t",
          "uint32": "uint32_t", "int64": "int64_t"}

LAYER_STRUCT = """typedef struct {
    const int32_t *norm_g; int64_t norm_eps;
    const int8_t *in_w; const int32_t *in_m; const int32_t *in_s;
    const int8_t *conv_w; const int64_t *conv_b; const int32_t *conv_m; const int32_t *conv_s;
    const int32_t *silu_x_p; const int32_t *silu_x_o;
    const int8_t *xp_w; const int32_t *xp_m; const int32_t *xp_s;
    const int8_t *dt_w; const int64_t *dt_b; const int32_t *dt_m; const int32_t *dt_s;
    const int32_t *softplus;
    const int32_t *A_q; int32_t A_shift;
    const int32_t *bc_m; const int32_t *bc_s; const int32_t *dxr_m; const int32_t *dxr_s;
    const int32_t *cy_m; const int32_t *cy_s; const int32_t *y_m; const int32_t *y_s;
    const int8_t *D_w; const int32_t *D_m; const int32_t *D_s;
    const int32_t *silu_z_p; const int32_t *silu_z_o; const int32_t *gate;
    const int8_t *out_w; const int32_t *out_m; const int32_t *out_s;
    const int32_t *aq_max;                                   /* derived for the optimized scan: max_n A.q */
    const int64_t *dt_bm;                                    /* derived: dt_proj.b * dt_proj.m (exact) */
} tm_layer_t;
"""

# struct field -> section suffix (after "L{l}.")
LAYER_FIELDS = [
    ("norm_g", "norm.g"), ("norm_eps", "norm.eps"), ("in_w", "in_proj.w"), ("in_m", "in_proj.m"),
    ("in_s", "in_proj.s"), ("conv_w", "conv.w"), ("conv_b", "conv.b"), ("conv_m", "conv.m"), ("conv_s", "conv.s"),
    ("silu_x_p", "silu_x.p"), ("silu_x_o", "silu_x.o"), ("xp_w", "x_proj.w"), ("xp_m", "x_proj.m"),
    ("xp_s", "x_proj.s"), ("dt_w", "dt_proj.w"), ("dt_b", "dt_proj.b"), ("dt_m", "dt_proj.m"),
    ("dt_s", "dt_proj.s"), ("softplus", "softplus"), ("A_q", "A.q"), ("A_shift", "A.shift"), ("bc_m", "bc.m"),
    ("bc_s", "bc.s"), ("dxr_m", "dxr.m"), ("dxr_s", "dxr.s"), ("cy_m", "cy.m"), ("cy_s", "cy.s"), ("y_m", "y.m"),
    ("y_s", "y.s"),
    ("D_w", "D.w"), ("D_m", "D.m"), ("D_s", "D.s"), ("silu_z_p", "silu_z.p"), ("silu_z_o", "silu_z.o"),
    ("gate", "gate"), ("out_w", "out_proj.w"), ("out_m", "out_proj.m"), ("out_s", "out_proj.s"),
]
SCALAR_FIELDS = {"norm_eps", "A_shift"}


@dataclass(frozen=True)
class GeneratedSources:
    out_dir: Path
    sources: list[Path]        # .c files to compile (the runtime adds its own for bare metal)
    n_in: int
    n_out: int
    flash_weight_bytes: int
    ram_state_bytes: int


def c_ident(section: str) -> str:
    """C name of an image section: "L0.in_proj.w" -> "TM_L0_IN_PROJ_W"."""
    return "TM_" + section.replace(".", "_").upper()


def _literal(v: int, ctype: str) -> str:
    if ctype == "int64_t":
        return f"INT64_C({v})"
    if ctype == "int32_t" and v == -(2**31):
        return "(-2147483647 - 1)"
    if ctype in ("uint32_t",):
        return f"{v}u"
    return str(v)


def _array(name: str, arr: np.ndarray) -> str:
    ctype = _CTYPE.get(arr.dtype.name)
    if ctype is None:
        raise FirmwareSimError(f"section {name}: dtype {arr.dtype} has no integer C type")
    flat = arr.reshape(-1)
    vals = [_literal(int(v), ctype) for v in flat]
    rows = ",\n".join("    " + ", ".join(vals[i:i + 16]) for i in range(0, len(vals), 16))
    # 4-byte alignment lets the SIMD dot product load four int8 weights with one LDR.
    decl = (f"static const {ctype} {c_ident(name)}[{max(flat.size, 1)}] {WEIGHTS_MACRO}({c_ident(name)}) "
            "__attribute__((aligned(4), unused))")
    return f"/* {name}: {list(arr.shape)} */\n{decl} = {{\n{rows}\n}};\n"


def generate(image: FirmwareImage, out_dir: Path, step_marks: bool = False) -> GeneratedSources:
    """Write fw_kernel.h, fw_model_data.h and tacmamba_step.c for `image` into `out_dir` (created).

    step_marks: an Arm build records the address of every TM_STEP_MARK in the section STEP_MARK_SECTION, for
    the emulator's per-step breakdown (firmware_sim.step_breakdown)."""
    validate_image(image, "firmware image")
    c = image.config
    D, E, N, K, R, C, L = (c[k] for k in ("d_model", "d_inner", "d_state", "d_conv", "dt_rank", "n_channels",
                                          "n_layers"))
    secs = weight_sections(image)
    needed = ["revin.params", "embed.w", "embed.b", "embed.m", "embed.s", "norm_f.g", "norm_f.eps",
              "lut.sigmoid", "lut.exp2", "lut.log1px"]
    needed += [f"L{li}.{suffix}" for li in range(L) for _, suffix in LAYER_FIELDS]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    # SiLU table position p = mulshift(v, Mp, sp), |v| <= 2^15: below 2^30 for every SiLU -> 32-bit path.
    sig_p_32 = all(32768.0 * float(secs[f"L{li}.{n}"][0]) * 2.0 ** -float(secs[f"L{li}.{n}"][1]) < 2.0 ** 30 - 1
                   for li in range(L) for n in ("silu_x.p", "silu_z.p"))
    exp2 = np.asarray(secs["lut.exp2"], np.int64)
    exp2_diff = exp2[1:] - exp2[:-1]
    # The optimized scan (tacmamba_step.c, scan_row) needs the 2^-f table's slopes below 2^22 in magnitude (so
    # slope << 9 fits int32 for SMMLAR) and, for the int16 state, |dxr Bc| + |dA h| + 2^30 < 2^60 so that the
    # state's rounding shift reads t >> 29 from one word: |dxr| <= 2^31, |dA h| <= 2^45 and |Bc| at most the
    # image's largest |rshift_round(2^15 bc.m, bc.s)| + 1. Any image outside those bounds runs the plain scan:
    # the same integers.
    bc_max = max(((32768 * int(m) + (1 << (int(s) - 1))) >> int(s)) + 1
                 for li in range(L) for m, s in zip(np.asarray(secs[f"L{li}.bc.m"]).reshape(-1),
                                                    np.asarray(secs[f"L{li}.bc.s"]).reshape(-1)))
    scan_in_60 = 2 ** 31 * min(bc_max, 2 ** 31) + 2 ** 45 + 2 ** 30 < 2 ** 60
    scan_opt = bool(np.abs(exp2_diff).max() < 2 ** 22 and (int(c["state_bits"]) == 32 or scan_in_60))
    dt_bm_ok = R * 127 * 32768 < 2 ** 31     # and every dt_proj.b * dt_proj.m below 2^62 (checked where emitted)
    conv_acc_32 = all(float(np.abs(np.asarray(secs[f"L{li}.conv.b"], np.float64)).max()) + K * 127 * 32768 < 2 ** 31
                      for li in range(L))
    acc_d_32 = D <= INT32_DOT_MAX_TERMS

    def shifts_hi(*names: str, index: int | None = None) -> bool:
        """Every shift of these sections (or their element `index`) in 33..62: requantisation from the high word."""
        vals = []
        for li in range(L):
            for n in names:
                a = np.asarray(secs[f"L{li}.{n}"]).reshape(-1)
                vals.append(a if index is None else a[index:index + 1])
        v = np.concatenate(vals)
        return bool(v.min() >= 33 and v.max() <= 62)

    def mid_ok(m, sh) -> bool:      # shift in 1..31 and the product of an int16 with M / 2^s below 2^31
        return 1 <= int(sh) <= 31 and 32768.0 * float(m) * 2.0 ** -float(sh) < 2.0 ** 31 - 1

    sig_s_1_31 = all(1 <= int(secs[f"L{li}.{n}"][1]) <= 31 for li in range(L) for n in ("silu_x.p", "silu_z.p"))
    sp_32 = all(mid_ok(secs[f"L{li}.softplus"][0], secs[f"L{li}.softplus"][1])
                and mid_ok(secs[f"L{li}.softplus"][2], secs[f"L{li}.softplus"][3]) for li in range(L))
    req_hi = {"TM_IN_S_HI": shifts_hi("in_proj.s") and D <= INT32_DOT_MAX_TERMS,
              "TM_XP_S_HI": shifts_hi("x_proj.s") and E <= INT32_DOT_MAX_TERMS,
              "TM_OUT_S_HI": shifts_hi("out_proj.s") and E <= INT32_DOT_MAX_TERMS,
              "TM_SILU_O_HI": shifts_hi("silu_x.o", "silu_z.o", index=1),
              "TM_GATE_S_HI": shifts_hi("gate", index=1), "TM_D_S_HI": shifts_hi("D.s"),
              # y = mulshift(sum_n h Cy, y.m, y.s) with |sum| < N 2^30 and y.m < 2^15: the product is below 2^53
              "TM_Y_S_HI": shifts_hi("y.s") and N <= 256}
    # dxr = sat32(rshift_round(delta xs dxr.m, dxr.s)): every shift in 1..31 -> the half is a 32-bit SMLAL accumulator
    dxr_s_1_31 = all(1 <= int(v) <= 31 for li in range(L) for v in np.asarray(secs[f"L{li}.dxr.s"]).reshape(-1))
    acc_e_32 = E <= INT32_DOT_MAX_TERMS
    n_out = C * D
    kernel_h = "\n".join([
        "/* Generated by firmware_sim.c_codegen; do not edit. Entry points of the TacMamba tick. */",
        "#ifndef FW_KERNEL_H", "#define FW_KERNEL_H", "#include <stdint.h>",
        f"#define FW_N_IN {C}", f"#define FW_N_OUT {n_out}", f"#define FW_STATE_BYTES {ram_state_bytes(image)}",
        "extern int16_t fw_out[FW_N_OUT];", "extern int32_t fw_in[FW_N_IN];",
        "void fw_init(void);", "int32_t fw_tick(void);", "#endif", ""])
    parts = [
        "/* Generated by firmware_sim.c_codegen from a TacMamba firmware image; do not edit.",
        f" * Sizes: d_model={D} d_inner={E} d_state={N} d_conv={K} dt_rank={R} n_channels={C} n_layers={L}.",
        f" * Integer sections only ({flash_weight_bytes(image)} bytes of flash). */",
        "#ifndef FW_MODEL_DATA_H", "#define FW_MODEL_DATA_H", "#include <stdint.h>", "",
        f"#define TM_D {D}", f"#define TM_E {E}", f"#define TM_N {N}", f"#define TM_K {K}",
        f"#define TM_KM1 {max(K - 1, 1)}", f"#define TM_R {R}", f"#define TM_C {C}", f"#define TM_L {L}",
        f"#define TM_REVIN_MODE {int(c['revin_mode'])}", f"#define TM_STATE_BITS {int(c['state_bits'])}",
        f"#define TM_SIG_P_32 {int(sig_p_32)}",
        f"#define TM_SCAN_OPT_OK {int(scan_opt)}",
        f"#define TM_CONV_ACC_32 {int(conv_acc_32)}",
        *[f"#define {k} {int(v)}" for k, v in req_hi.items()],
        f"#define TM_SIG_S_1_31 {int(sig_s_1_31)}", f"#define TM_SP_32 {int(sp_32)}",
        f"#define TM_DXR_S_1_31 {int(dxr_s_1_31)}",
        f"typedef {'int32_t' if acc_d_32 else 'int64_t'} tm_acc_d;   /* dot products over d_model terms */",
        f"typedef {'int32_t' if acc_e_32 else 'int64_t'} tm_acc_e;   /* dot products over d_inner terms */",
        f"#define TM_ACC_D_32 {int(acc_d_32)}", f"#define TM_ACC_E_32 {int(acc_e_32)}",
        f"#define TM_MULSHIFT_ACC_D {'mulshift32' if acc_d_32 else 'mulshift'}",
        f"#define TM_MULSHIFT_ACC_E {'mulshift32' if acc_e_32 else 'mulshift'}", "",
        "/* numbered tick steps (integer_step.tick_steps.TickStep) */",
        *[f"#define TM_STEP_{s.name} {int(s)}   /* spec {s.spec} */" for s in TickStep],
        "/* Step markers (generate(step_marks=True), Arm only): a zero-size label whose address and step number",
        " * go into the non-allocated section " + STEP_MARK_SECTION + ", never into the flash image. It adds no",
        " * instruction, but GCC schedules no instruction across a volatile asm, so a marked build may run a few",
        " * more instructions than an unmarked one (firmware_sim.step_breakdown). The assembler macro keeps the asm",
        " * statement one line: GCC sizes an asm by its lines, and a longer one changed the scan loop's layout. */",
        f"#define TM_STEP_MARKS {int(step_marks)}",
        "#if !defined(TM_STEP_MARK) && TM_STEP_MARKS && defined(__arm__)",
        '__asm__(".macro tm_step_mark step\\n1:\\n.pushsection ' + STEP_MARK_SECTION
        + ',\\"\\",%progbits\\n.word 1b, \\\\step\\n.popsection\\n.endm");',
        '#define TM_STEP_MARK(step) __asm__ volatile("tm_step_mark %c0" :: "i"(step))',
        "#endif",
        "#ifndef TM_STEP_MARK",
        "#define TM_STEP_MARK(step) ((void)0)",
        "#endif", "",
        *WEIGHTS_MACRO_DEF,
        LAYER_STRUCT,
    ]
    for name in needed:
        parts.append(_array(name, secs[name]))
    parts.append(_exp2_diff_array(exp2))
    for li in range(L):
        parts.append(_scan_tables(li, secs, E, N))
        bm = [int(b) * int(m) for b, m in zip(np.asarray(secs[f"L{li}.dt_proj.b"]).reshape(-1),
                                               np.asarray(secs[f"L{li}.dt_proj.m"]).reshape(-1))]
        if not all(abs(v) < 2 ** 62 for v in bm):
            dt_bm_ok = False
        parts.append(_array(f"L{li}.dt_bm", np.array([v if abs(v) < 2 ** 62 else 0 for v in bm], np.int64)))
    parts.append(f"#define TM_NORM_F_EPS INT64_C({int(secs['norm_f.eps'].reshape(-1)[0])})")
    layer_inits = []
    for li in range(L):
        vals = []
        for fld, suffix in LAYER_FIELDS:
            sec = f"L{li}.{suffix}"
            if fld in SCALAR_FIELDS:
                v = int(secs[sec].reshape(-1)[0])
                vals.append(f"INT64_C({v})" if fld == "norm_eps" else str(v))
            else:
                vals.append(c_ident(sec))
        vals += [f"TM_L{li}_AQ_MAX", f"TM_L{li}_DT_BM"]
        layer_inits.append("    {" + ", ".join(vals) + "}")
    parts.append(f"static const tm_layer_t TM_LAYERS[TM_L] {WEIGHTS_MACRO}(TM_LAYERS) = {{\n"
                 + ",\n".join(layer_inits) + "\n};")
    # One call per layer with its Delta*A shift (26 + sA - 24, spec 5.3 step 7) as a literal.
    calls = []
    for li in range(L):
        t_shift = 26 + int(secs[f"L{li}.A.shift"].reshape(-1)[0]) - 24
        if not 0 <= t_shift <= 62:
            raise FirmwareSimError(f"L{li}.A.shift gives a Delta*A shift of {t_shift}, outside [0, 62]")
        calls.append(f"layer_step(&TM_LAYERS[{li}], (h), (conv)[{li}], (ssm)[{li}], {t_shift});")
    parts.append("#define TM_RUN_LAYERS(h, conv, ssm) do { " + " ".join(calls) + " } while (0)")
    parts.append(f"#define TM_DT_BM_OK {int(dt_bm_ok)}")
    parts += ["", "#endif", ""]
    _write(out_dir / "fw_kernel.h", kernel_h)
    _write(out_dir / "fw_model_data.h", "\n".join(parts))
    step_c = out_dir / "tacmamba_step.c"
    shutil.copyfile(STEP_SOURCE, step_c)
    return GeneratedSources(out_dir=out_dir, sources=[step_c], n_in=C, n_out=n_out,
                            flash_weight_bytes=flash_weight_bytes(image), ram_state_bytes=ram_state_bytes(image))


def _exp2_diff_array(exp2: np.ndarray) -> str:
    """Tables derived from lut.exp2 X (257 entries, the image's table, not recomputed). DSP cores: TM_EXP2_XD, int64
    [256] whose low word is X[j] and high word 2^9 (X[j+1] - X[j]) (little-endian pairs), so one LDRD reads both
    operands of the SMMLAR (w << 7); elsewhere TM_EXP2_DIFF, the raw slopes X[j+1] - X[j] for the 32-bit split
    interpolation."""
    def body(v, fmt=str):
        vals = [fmt(int(x)) for x in v]
        return ",\n".join("    " + ", ".join(vals[i:i + 8]) for i in range(0, len(vals), 8))
    x = np.asarray(exp2, np.int64)
    diff = x[1:] - x[:-1]
    pairs = [int(d) * 512 * 2 ** 32 + int(v) for v, d in zip(x[:-1], diff)]     # X[j] >= 0, so no borrow
    return ("/* lut.exp2 as (X[j], 2^9 (X[j+1] - X[j])) word pairs on DSP cores; the raw slopes X[j+1] - X[j] "
            "elsewhere */\n"
            "#if defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP \\\n"
            "    && !(defined(TM_KERNEL_REFERENCE) && TM_KERNEL_REFERENCE)\n"
            f"static const int64_t TM_EXP2_XD[256] {WEIGHTS_MACRO}(TM_EXP2_XD) __attribute__((aligned(8), unused)) = "
            f"{{\n{body(pairs, lambda v: f'INT64_C({v})')}\n}};\n#else\n"
            f"static const int32_t TM_EXP2_DIFF[256] {WEIGHTS_MACRO}(TM_EXP2_DIFF) "
            "__attribute__((aligned(4), unused)) = "
            f"{{\n{body(diff)}\n}};\n#endif\n")


def _scan_tables(li: int, secs: dict, E: int, N: int) -> str:
    """TM_L{li}_AQ_MAX (int32 [E], max_n A.q[e, n]): the optimized scan's per-row test that no decay underflows."""
    aq = np.asarray(secs[f"L{li}.A.q"], np.int64).reshape(E, N)
    mx = ", ".join(str(int(v)) for v in aq.max(axis=1))
    return (f"static const int32_t TM_L{li}_AQ_MAX[{E}] {WEIGHTS_MACRO}(TM_L{li}_AQ_MAX) "
            f"__attribute__((aligned(4), unused)) = {{{mx}}};\n")


def _write(path: Path, text: str) -> None:
    atomic_write_text(path, text)
