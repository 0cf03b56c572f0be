/* TacMamba integer step in C99 (GCC inline assembly only in the optimized Arm builds): integer_step/QUANTIZATION.md
 * (spec_version 2) section 5.
 *
 * One tick: streaming RevIN (5.1) -> embedding (5.2) -> n_layers x Mamba block (5.3, Eq. 2 of the
 * paper: h_t = exp(Delta_t A) h_{t-1} + Delta_t B_t x_t) -> final RMSNorm (5.4). The sizes, weights,
 * multipliers and tables come from fw_model_data.h, which firmware_sim.c_codegen generates from the
 * firmware image. Integer arithmetic only: no float, no libm, no malloc; all buffers are static.
 * The numpy specification is integer_step/reference.py; tests require bit-exact agreement.
 * TM_STEP_MARK(TM_STEP_x) opens each numbered tick step (integer_step/tick_steps.py): the same numbers as
 * the numpy kernels and the ONNX graphs. In a build generated with step markers (Arm only) a marker is a
 * zero-size label recorded in a non-allocated section (fw_model_data.h); otherwise it compiles to nothing.
 *
 * C99 notes. Signed overflow is undefined: every product below is kept inside the bounds the spec
 * states (int64 where the bound exceeds 2^31). Left-shifting a negative value is undefined, so SHL
 * multiplies by a power of two (the compiler emits a shift). Right-shifting a negative value is
 * implementation-defined; GCC (host and arm-none-eabi) defines it as arithmetic, which the spec's
 * flooring `>>` needs (GCC manual, "Integers implementation").
 */
#include <stdint.h>

/* TM_KERNEL_REFERENCE=1 (a -D flag) builds the plain C reference kernel: no DSP instructions, no inline assembly,
 * the scan as the spec writes it. The default builds the optimized kernel: on Armv7E-M cores (Cortex-M4/M7,
 * __ARM_FEATURE_DSP) SMLAD/SXTB16 dot products and SMMULR/SMMLAR/SMULL/SMLAL/SSAT in the scan; on ARMv6-M (Cortex-M0+)
 * the same restructured scan with inline 16 x 16 MULS sequences instead of libgcc's 64-bit multiply; on the host
 * plain C. The shortcuts are exact identities (nested floors, products regrouped) or hold under bounds that codegen
 * proves from the image (the TM_* flags of fw_model_data.h; an image outside a bound takes the general path).
 * Both kernels compute the same integers (TFLite Micro style: reference and optimized kernels behind one interface;
 * tests/firmware_sim compare them with each other and with numpy on the host and the emulated M4 and M0+). */
#ifndef TM_KERNEL_REFERENCE
#define TM_KERNEL_REFERENCE 0
#endif
#if defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP && !TM_KERNEL_REFERENCE
#define TM_DSP 1
#else
#define TM_DSP 0
#endif

#include "fw_kernel.h"
#include "fw_model_data.h"
#if TM_KERNEL_REFERENCE
/* The reference kernel takes none of codegen's proven shortcuts: every requantisation through the general
 * rshift_round, 64-bit accumulators where the spec writes int64. */
#undef TM_SIG_P_32
#undef TM_Y_S_HI
#undef TM_DXR_S_1_31
#undef TM_CONV_ACC_32
#undef TM_IN_S_HI
#undef TM_XP_S_HI
#undef TM_OUT_S_HI
#undef TM_SILU_O_HI
#undef TM_GATE_S_HI
#undef TM_D_S_HI
#undef TM_SIG_S_1_31
#undef TM_SP_32
#undef TM_DT_BM_OK
#define TM_SIG_P_32 0
#define TM_Y_S_HI 0
#define TM_DXR_S_1_31 0
#define TM_CONV_ACC_32 0
#define TM_IN_S_HI 0
#define TM_XP_S_HI 0
#define TM_OUT_S_HI 0
#define TM_SILU_O_HI 0
#define TM_GATE_S_HI 0
#define TM_D_S_HI 0
#define TM_SIG_S_1_31 0
#define TM_SP_32 0
#define TM_DT_BM_OK 0
#endif
#if defined(__ARM_FEATURE_SAT) || defined(__ARM_FEATURE_SIMD32)
#include <arm_acle.h>   /* __ssat, __sxtb16, __smlad intrinsics (Arm C Language Extensions) */
#endif

typedef int64_t i64;
typedef int32_t i32;
typedef uint64_t u64;
typedef uint32_t u32;

#define SHL(v, k) ((i64)(v) * ((i64)1 << (k)))

int16_t fw_out[FW_N_OUT];
int32_t fw_in[FW_N_IN];

/* --- RAM state: RevIN moments (m Q32, q Q30, w Q30, K Q12), conv window, SSM state --- */
static i64 revin_state[TM_C][4];
static int16_t conv_state[TM_C][TM_L][TM_E][TM_KM1];
#if TM_STATE_BITS == 32
typedef int32_t tm_state_t;   /* spec 5.5: state 2^16 finer than its int16 scale */
#else
typedef int16_t tm_state_t;
#endif
static tm_state_t ssm_state[TM_C][TM_L][TM_E][TM_N];

/* --- per-tick scratch (static, not stack: the stack high-water mark stays small) --- */
static int16_t s_h[TM_D], s_u[TM_D], s_xz[2 * TM_E], s_xs[TM_E], s_dbc[TM_R + 2 * TM_N], s_yg[TM_E];
/* per state index n: (Bc_n, Cy_n) = (B / nu in Q(30 - q), C nu / max(nu)), spec 5.3 steps 7-8; interleaved so the
 * scan reads both with one LDRD */
static i32 s_bccy[2 * TM_N] __attribute__((aligned(8)));

/* ------------------------------------------------------------------ primitives (spec section 1) */
/* rshift_round(v, s) = (v + 2^(s-1)) >> s, computed as floor((floor(v / 2^(s-1)) + 1) / 2), which is the
 * same integer (write v = q 2^(s-1) + r with 0 <= r < 2^(s-1)). For s > 32 the inner shift only needs the
 * high word, so requantisation shifts (mostly 33..45) cost a few 32-bit instructions instead of a
 * variable 64-bit shift; floor((q + 1) / 2) = (q >> 1) + (q & 1) avoids overflow at q = INT32_MAX. */
static inline i64 rshift_round(i64 v, int s) {
    /* A shift known at compile time: add-then-shift is two adds and a constant shift. */
    if (__builtin_constant_p(s)) return s == 0 ? v : (v + ((i64)1 << (s - 1))) >> s;
    if (s > 32) {
        const i32 q = (i32)(v >> 32) >> (s - 33);
        return (i64)((q >> 1) + (q & 1));
    }
    if (s <= 1) {
        if (s == 0) return v;
        return (v >> 1) + (v & 1);
    }
    /* 2 <= s <= 32: the shift by sh = s - 1 in [1, 31] from the two 32-bit halves (no branch on sh >= 32). */
    const int sh = s - 1;
    const u32 lo = (u32)v, hi = (u32)((u64)v >> 32);
    const u32 qlo = (lo >> sh) | (hi << (32 - sh));
    const i32 qhi = (i32)hi >> sh;
    const i64 q = (i64)(((u64)(u32)qhi << 32) | qlo);
    return (q >> 1) + (q & 1);
}

static inline i64 mulshift(i64 a, i32 m, int s) { return rshift_round(a * (i64)m, s); }

/* 32 x 32 -> 64 signed product. On Arm cores a single SMULL (inline asm: GCC otherwise sometimes widens
 * an operand it has already sign-extended and emits a three-instruction 64 x 64 multiply). */
static inline i64 smull(i32 a, i32 b) {
#if (defined(__ARM_ARCH_7EM__) || defined(__ARM_ARCH_7M__)) && !TM_KERNEL_REFERENCE
    u32 lo, hi;
    __asm__("smull %0, %1, %2, %3" : "=&r"(lo), "=&r"(hi) : "r"(a), "r"(b));
    return (i64)(((u64)hi << 32) | lo);
#elif defined(__ARM_ARCH_6M__) && !TM_KERNEL_REFERENCE
    /* ARMv6-M has only MULS (32 x 32 -> low 32 bits): four 16 x 16 products inline instead of libgcc's 64 x 64
     * __aeabi_lmul (a call, register saves, products of the sign-extended high words). With a = ah 2^16 + al and
     * b = bh 2^16 + bl (al, bl in [0, 2^16)): |ah bl|, |al bh| < 2^31 and al bl < 2^32, so no product overflows.
     * GCC's Thumb-1 code for the same C is three times longer (64-bit adds through the stack), hence assembly:
     * 4 MULS and 13 data-processing instructions; the cross products' halves are added with carry. */
    u32 lo, hi, al, bl, t;
    __asm__(".syntax unified\n\t"       /* GCC passes Thumb-1 inline assembly in divided syntax */
            "uxth %[al], %[a]\n\t"
            "uxth %[bl], %[b]\n\t"
            "asrs %[a], %[a], #16\n\t"
            "asrs %[b], %[b], #16\n\t"
            "movs %[lo], %[al]\n\t"
            "muls %[lo], %[bl]\n\t"      /* al bl */
            "muls %[al], %[b]\n\t"       /* al bh */
            "muls %[bl], %[a]\n\t"       /* ah bl */
            "movs %[hi], %[a]\n\t"
            "muls %[hi], %[b]\n\t"       /* ah bh */
            "lsls %[t], %[al], #16\n\t"
            "asrs %[al], %[al], #16\n\t"
            "adds %[lo], %[lo], %[t]\n\t"
            "adcs %[hi], %[al]\n\t"
            "lsls %[t], %[bl], #16\n\t"
            "asrs %[bl], %[bl], #16\n\t"
            "adds %[lo], %[lo], %[t]\n\t"
            "adcs %[hi], %[bl]\n\t"
            ".syntax divided"
            : [lo] "=&l"(lo), [hi] "=&l"(hi), [al] "=&l"(al), [bl] "=&l"(bl), [t] "=&l"(t), [a] "+l"(a), [b] "+l"(b)
            :
            : "cc");
    return (i64)(((u64)hi << 32) | lo);
#else
    return (i64)a * (i64)b;
#endif
}

/* acc + a * b with a 32 x 32 -> 64 product: one SMLAL on ARMv7-M (the product is accumulated into the
 * 64-bit register pair, so adding a rounding half or a second term costs no separate 64-bit add). */
static inline i64 smlal(i64 acc, i32 a, i32 b) {
#if (defined(__ARM_ARCH_7EM__) || defined(__ARM_ARCH_7M__)) && !TM_KERNEL_REFERENCE
    u32 lo = (u32)acc, hi = (u32)((u64)acc >> 32);
    __asm__("smlal %0, %1, %2, %3" : "+r"(lo), "+r"(hi) : "r"(a), "r"(b));
    return (i64)(((u64)hi << 32) | lo);
#else
    return acc + smull(a, b);
#endif
}

/* rshift_round(v, s) when the result is known to satisfy |result| < 2^30 (codegen checks the bound from
 * the image): then v >> (s - 1) fits 32 bits and only the low word of the 64-bit shift is
 * needed, (lo >> sh) | (hi << (32 - sh)) for 1 <= sh <= 31, or the high word for s > 32. */
static inline i32 mulshift_small(i64 v, int s) {
    i32 q;
    if (s > 32) {
        q = (i32)(v >> 32) >> (s - 33);
    } else if (s >= 2) {
        const int sh = s - 1;
        q = (i32)(((u32)v >> sh) | ((u32)((u64)v >> 32) << (32 - sh)));
    } else {
        return (i32)(s == 0 ? v : (v >> 1) + (v & 1));
    }
    return (q >> 1) + (q & 1);
}

/* rshift_round(a m, s) for 1 <= s <= 31 when the result is known to fit int32 (codegen bounds |a| 2^15.. m / 2^s):
 * the half is the SMLAL accumulator and only the low word of the shifted value is formed. */
static inline i32 mulshift_mid(i32 a, i32 m, int s) {
    const u64 t = (u64)smlal((i64)(1u << (s - 1)), a, m);
    return (i32)(((u32)t >> s) | ((u32)(t >> 32) << (32 - s)));
}

/* 32 x 32 -> 64 product (one SMULL on ARMv7-M) when the operand is known to fit 32 bits. */
static inline i64 mulshift32(i32 a, i32 m, int s) { return rshift_round(smull(a, m), s); }

/* sat16(rshift_round(v, s)) for 1 <= s <= 62 without a 64-bit compare: the shifted value's two words, and a
 * saturation when the high word is not the low word's sign extension. */
static inline int16_t sat16_rshift_round(i64 v, int s) {
    const u32 lo = (u32)v, hi = (u32)((u64)v >> 32);
    i32 r;
    if (s > 32) {
        const i32 q = (i32)hi >> (s - 33);
        r = (q >> 1) + (q & 1);
    } else {
        const int sh = s - 1;          /* 0..31: q = v >> sh in two words */
        const u32 qlo = sh == 0 ? lo : (lo >> sh) | (hi << (32 - sh));
        const i32 qhi = (i32)hi >> sh;
        if (qhi != ((i32)qlo >> 31)) return (int16_t)(qhi < 0 ? -32768 : 32767);
        r = ((i32)qlo >> 1) + (i32)(qlo & 1u);
    }
#if defined(__ARM_FEATURE_SAT) && __ARM_FEATURE_SAT && !TM_KERNEL_REFERENCE
    return (int16_t)__ssat(r, 16);
#else
    return (int16_t)(r > 32767 ? 32767 : (r < -32768 ? -32768 : r));
#endif
}

/* rshift_round(a m, s) for 33 <= s <= 62 (codegen's TM_*_S_HI flags say where every shift of a section lies there):
 * floor(v / 2^(s-1)) is the high word shifted by s - 33, then one rounding step; |result| <= 2^30. */
static inline i32 mulshift_hi(i32 a, i32 m, int s) {
    const i32 q = (i32)((u64)smull(a, m) >> 32) >> (s - 33);
    return (q >> 1) + (q & 1);
}

static inline int16_t sat16_32(i32 v) {
#if defined(__ARM_FEATURE_SAT) && __ARM_FEATURE_SAT && !TM_KERNEL_REFERENCE
    return (int16_t)__ssat(v, 16);
#else
    return (int16_t)(v > 32767 ? 32767 : (v < -32768 ? -32768 : v));
#endif
}

static inline int16_t sat16(i64 v) {
    if ((u64)(v + 32768) < 65536u) return (int16_t)v;   /* the common, in-range case: one compare */
    return (int16_t)(v < 0 ? -32768 : 32767);
}

/* mulshift(a, m, s) = rshift_round(a * m, s) for 1 <= s <= 31 (TM_DXR_S_1_31): the half 2^(s-1) fits 32 bits and
 * is the accumulator of one SMLAL, and the two-word shift needs no s >= 32 case. */
static inline i64 mulshift_1_31(i32 a, i32 m, int s) {
    const u64 t = (u64)smlal((i64)(1u << (s - 1)), a, m);
    const u32 lo = (u32)t, hi = (u32)(t >> 32);
    return (i64)(((u64)(u32)((i32)hi >> s) << 32) | ((lo >> s) | (hi << (32 - s))));
}

/* mulshift(a, m, s) for |a| < 2^38, 0 <= m < 2^15 and 33 <= s <= 62 (TM_Y_S_HI): |a m| < 2^53, so floor(a m / 2^(s-1))
 * is the product's high word shifted by s - 33; its high word is hi(a) m + the carry of lo(a) m (UMULL + MLA). */
static inline i64 y_requant_hi(i64 a, i32 m, int s) {
    const u32 lo = (u32)(u64)a;
    const i32 hi = (i32)(u32)((u64)a >> 32);
    const i32 phi = (i32)(u32)(((u64)lo * (u32)m) >> 32) + hi * m;
    const i32 q = phi >> (s - 33);
    return (q >> 1) + (q & 1);
}

/* sat(v, 32): the high word is the low word's sign extension, else saturate. */
static inline i32 sat32(i64 v) {
    const i32 lo = (i32)(u32)(u64)v, hi = (i32)(u32)((u64)v >> 32);
    return hi == (lo >> 31) ? lo : (hi < 0 ? (-2147483647 - 1) : 2147483647);
}

/* Store the new SSM state element h = sat(rshift_round(dA h + in, 30)) for in = dxr Bc and return it on the
 * int16 grid that y reads (spec 5.3 step 7; 5.5). |dA h + in| + 2^29 < 2^63 (the spec's bound), so the 64-bit
 * sum never overflows. */
static inline int16_t state_store(i32 dA, tm_state_t *slot, i64 in) {
    const i64 h = rshift_round(smlal(in, dA, *slot), 30);
#if TM_STATE_BITS == 32
    const i32 h32 = sat32(h);
    *slot = h32;
    return sat16(rshift_round((i64)h32, 16));
#else
    const int16_t h16 = sat16(h);
    *slot = h16;
    return h16;
#endif
}

static inline i64 sat_bits(i64 v, int bits) {
    const i64 hi = ((i64)1 << (bits - 1)) - 1, lo = -((i64)1 << (bits - 1));
    return v > hi ? hi : (v < lo ? lo : v);
}

/* a / b rounded half away from zero, b > 0. A 32-bit division (UDIV, 2-12 cycles on M4) whenever the
 * rounded numerator fits: the same quotient as the 64-bit path, which costs a libgcc call. */
static i64 div_round(i64 a, u64 b) {
    const u64 n = a < 0 ? (u64)0 - (u64)a : (u64)a;
    const u64 t = n + (b >> 1);
    const u64 q = (t <= 0xFFFFFFFFu && b <= 0xFFFFFFFFu) ? (u64)((u32)t / (u32)b) : t / b;
    return a < 0 ? -(i64)q : (i64)q;
}

#if TM_REVIN_MODE != 0
/* div_round(a * 2^k, b) without forming a * 2^k (b <= 2^30, k <= 32). Only streaming RevIN divides so. */
static i64 div_round_shl(i64 a, int k, u64 b) {
    const u64 n = a < 0 ? (u64)0 - (u64)a : (u64)a;
    const u64 q = n / b, r = n % b;
    const u64 res = (q << k) + ((r << k) + (b >> 1)) / b;
    return a < 0 ? -(i64)res : (i64)res;
}
#endif

/* floor(sqrt(n)), 0 <= n < 2^62, digit by digit. */
static u32 isqrt64(u64 n) {
    u64 res = 0, bit = (u64)1 << 60;
    while (bit > n) bit >>= 2;
    while (bit != 0) {
        if (n >= res + bit) {
            n -= res + bit;
            res = (res >> 1) + bit;
        } else {
            res >>= 1;
        }
        bit >>= 2;
    }
    return (u32)res;
}

/* ------------------------------------------------------------------ tables (spec section 3) */
static inline i64 interp_u16(const uint16_t *t, i64 j, i64 w) {
    const i64 a = t[j];
    return a + rshift_round(((i64)t[j + 1] - a) * w, 16);
}

/* Only for lut.log1px, whose entries lie in [2^29, 2^30]: the slope fits int32 and the product is 32 x 32 -> 64. */
static inline i64 interp_i32(const int32_t *t, i64 j, i64 w) {
    const i32 a = t[j];
    return a + rshift_round(smull(t[j + 1] - a, (i32)w), 16);
}

static i64 sigmoid_q15(i32 v, i32 mp, i32 sp) {
#if TM_SIG_P_32
    /* Codegen checked 2^15 mp / 2^sp < 2^30 for every SiLU of the image: the table position p fits 32
     * bits (mulshift_small), and so does the interpolation, since a 1/16 step of the Q15 sigmoid table
     * differs by at most 2^9 and w < 2^16. The same integers as the 64-bit path below. */
#if TM_SIG_S_1_31
    const i32 p = mulshift_mid(v, mp, sp);
#else
    const i32 p = mulshift_small(smull(v, mp), sp);
#endif
    const i32 i = (p >> 16) + 256;
    if (i < 0) return 0;
    if (i >= 512) return 32768;
    const i32 a = TM_LUT_SIGMOID[i];
    return a + ((((i32)TM_LUT_SIGMOID[i + 1] - a) * (p & 0xFFFF) + 32768) >> 16);
#else
    const i64 p = mulshift32(v, mp, sp);
    const i64 i = (p >> 16) + 256;
    if (i < 0) return 0;
    if (i >= 512) return 32768;
    return interp_u16(TM_LUT_SIGMOID, i, p & 0xFFFF);
#endif
}

static int16_t silu(i32 v, const i32 *p, const i32 *o) {
    /* |v| <= 2^15 and sigmoid <= 2^15: the product fits int32, so one 32x32 -> 64 multiply. */
#if TM_SILU_O_HI
    return sat16_32(mulshift_hi(v * (i32)sigmoid_q15(v, p[0], p[1]), o[0], o[1]));
#else
    return sat16(mulshift32(v * (i32)sigmoid_q15(v, p[0], p[1]), o[0], o[1]));
#endif
}

/* 2^-t in Q30 for t >= 0 in Q24. k >= 31 gives 0; below that t < 31 * 2^24 < 2^29, so the index
 * arithmetic and the final rounding shift run in 32 bits (m + 2^(k-1) <= 2^30 + 2^29 < 2^31). */
static inline i32 exp2neg_q30(i64 t) {
    if (t >= ((i64)31 << 24)) return 0;
    const u32 tt = (u32)t, k = tt >> 24, j = (tt >> 16) & 0xFFu, w = tt & 0xFFFFu;
    const i32 a = TM_LUT_EXP2[j];
    const i32 m = a + (i32)rshift_round(smull(TM_LUT_EXP2[j + 1] - a, (i32)w), 16);
    return k == 0 ? m : (m + (1 << (k - 1))) >> k;
}

/* Exact shortcuts of the spec's primitives (see the optimized scan's notes below). */
#if TM_DSP
static inline i32 smmulr(i32 a, i32 b) {          /* rshift_round(a b, 32) */
    i32 r;
    __asm__("smmulr %0, %1, %2" : "=r"(r) : "r"(a), "r"(b));
    return r;
}
static inline i32 smmlar(i32 acc, i32 a, i32 b) { /* acc + rshift_round(a b, 32) */
    i32 r;
    __asm__("smmlar %0, %1, %2, %3" : "=r"(r) : "r"(a), "r"(b), "r"(acc));
    return r;
}
#else
static inline i32 smmulr(i32 a, i32 b) { return (i32)((smull(a, b) + ((i64)1 << 31)) >> 32); }
#endif

/* 2^-t in Q30 for 0 <= t < 31 2^24 (Q24): exp2neg_q30 of the spec without its t >= 31 2^24 test. */
static inline i32 exp2_q30_small(u32 t) {
    const u32 j = (t >> 16) & 0xFFu, k = t >> 24;
#if TM_DSP
    const i64 xd = TM_EXP2_XD[j];                   /* words X[j], 2^9 (X[j+1] - X[j]): one LDRD */
    const i32 m = smmlar((i32)(u32)(u64)xd, (i32)(u32)((u64)xd >> 32), (i32)((t & 0xFFFFu) << 7));
#else
    const i32 d = TM_EXP2_DIFF[j];
    const i32 m = TM_LUT_EXP2[j] + ((d * (i32)((t >> 8) & 0xFFu) + ((d * (i32)(t & 0xFFu) + 0x8000) >> 8)) >> 8);
#endif
#if TM_DSP
    return (m + ((1 << k) >> 1)) >> k;              /* branch-free: shorter on the M4 */
#else
    return k == 0 ? m : (m + (1 << (k - 1))) >> k;  /* the slow modes have k = 0: shorter on ARMv6-M */
#endif
}

/* softplus in Q26; the spec bounds the result to [0, 32) real, i.e. below 2^31. */
static i32 softplus_q26(i32 v, const i32 *prm) {
    const i64 a = v < 0 ? -(i64)v : (i64)v;
#if TM_SP_32
    /* codegen: both shifts in 1..31 and 2^15 M / 2^s < 2^31 for both multipliers, so t and pos fit int32 */
    const i32 t = mulshift_mid((i32)a, prm[0], prm[1]);                 /* >= 0 */
    const i64 e = t >= ((i32)31 << 24) ? 0 : exp2_q30_small((u32)t);
    const i64 j = e >> 22, w = (e >> 6) & 0xFFFF;
    const i64 lv = j >= 256 ? (i64)TM_LUT_LOG1PX[256] : interp_i32(TM_LUT_LOG1PX, j, w);
    const i64 lp = rshift_round(smull((i32)e, (i32)lv), 34);     /* e, lv <= 2^30 */
    return (i32)lp + (v > 0 ? mulshift_mid(v, prm[2], prm[3]) : 0);
#else
    const i64 e = exp2neg_q30(mulshift32((i32)a, prm[0], prm[1]));
    const i64 j = e >> 22, w = (e >> 6) & 0xFFFF;
    const i64 lv = j >= 256 ? (i64)TM_LUT_LOG1PX[256] : interp_i32(TM_LUT_LOG1PX, j, w);
    const i64 lp = rshift_round(smull((i32)e, (i32)lv), 34);     /* e, lv <= 2^30 */
    return (i32)(lp + (v > 0 ? mulshift32(v, prm[2], prm[3]) : 0));
#endif
}

/* ------------------------------------------------------------------ int8 x int16 dot products
 * Plain loop (reference, all cores) and, on cores with the DSP extension (Cortex-M4/M7), the
 * CMSIS-NN-style form: SXTB16 unpacks four int8 weights into two pairs of int16 lanes and SMLAD does two
 * MACs per instruction against inputs pre-permuted once per vector. Both sum the same products in int32
 * (used only where the sum is bounded below 2^31), so they return the same integer. */
static inline i32 dot_plain(const int8_t *w, const int16_t *x, int n) {
    i32 acc = 0;
#if !TM_KERNEL_REFERENCE
#pragma GCC unroll 8
#endif
    for (int i = 0; i < n; i++) acc += (i32)w[i] * (i32)x[i];
    return acc;
}

#if defined(__ARM_FEATURE_SIMD32) && __ARM_FEATURE_SIMD32 && !TM_KERNEL_REFERENCE
#define TM_HAVE_SIMD 1
static uint32_t s_perm[TM_E + TM_D];   /* pre-permuted input pairs for the SIMD dot products */
/* xp[2g] = (x[4g], x[4g+2]), xp[2g+1] = (x[4g+1], x[4g+3]) as (low, high) int16 lanes. */
static inline void permute_pairs(const int16_t *x, u32 *xp, int n) {
    for (int g = 0; 4 * g + 3 < n; g++) {
        xp[2 * g] = (u32)(uint16_t)x[4 * g] | ((u32)(uint16_t)x[4 * g + 2] << 16);
        xp[2 * g + 1] = (u32)(uint16_t)x[4 * g + 1] | ((u32)(uint16_t)x[4 * g + 3] << 16);
    }
}

/* SXTB16 with its built-in ROR #8 operand: bytes 1 and 3 sign-extended into the two int16 lanes in one
 * instruction (ACLE has no intrinsic for the rotated form; GCC otherwise emits a separate ROR). */
static inline u32 sxtb16_ror8(u32 v) {
    u32 r;
    __asm__("sxtb16 %0, %1, ror #8" : "=r"(r) : "r"(v));
    return r;
}

static inline i32 dot_simd(const int8_t *w, const u32 *xp, const int16_t *x, int n) {
    i32 acc = 0;
    const int n4 = n & ~3;
    for (int i = 0; i < n4; i += 4) {
        u32 wv;
        __builtin_memcpy(&wv, w + i, 4);
        const u32 w02 = __sxtb16(wv), w13 = sxtb16_ror8(wv);
        acc = __smlad(w02, xp[i / 2], acc);
        acc = __smlad(w13, xp[i / 2 + 1], acc);
    }
    for (int i = n4; i < n; i++) acc += (i32)w[i] * (i32)x[i];
    return acc;
}

/* Two weight rows against one permuted input: the input pairs are loaded once for both (CMSIS-NN's two-row
 * kernel). The same sums as dot_simd row by row. */
static inline void dot_simd2(const int8_t *w0, const int8_t *w1, const u32 *xp, const int16_t *x, int n, i32 *a0,
                             i32 *a1) {
    i32 acc0 = 0, acc1 = 0;
    const int n4 = n & ~3;
    for (int i = 0; i < n4; i += 4) {
        u32 v0, v1;
        __builtin_memcpy(&v0, w0 + i, 4);
        __builtin_memcpy(&v1, w1 + i, 4);
        const u32 x02 = xp[i / 2], x13 = xp[i / 2 + 1];
        acc0 = __smlad(__sxtb16(v0), x02, acc0);
        acc1 = __smlad(__sxtb16(v1), x02, acc1);
        acc0 = __smlad(sxtb16_ror8(v0), x13, acc0);
        acc1 = __smlad(sxtb16_ror8(v1), x13, acc1);
    }
    for (int i = n4; i < n; i++) {
        acc0 += (i32)w0[i] * (i32)x[i];
        acc1 += (i32)w1[i] * (i32)x[i];
    }
    *a0 = acc0;
    *a1 = acc1;
}
#else
#define TM_HAVE_SIMD 0
#endif

/* ------------------------------------------------------------------ RMSNorm (spec section 4) */
/* sat16(div_round(a, b)) for 1 <= b < 2^24 with 32-bit divisions only: a quotient >= 2^15 saturates, so after that
 * test n = |a| + b/2 < 2^15 b < 2^39, and long division in base 2^8 (n >> 16, then two 8-bit digits) keeps every
 * partial dividend below 256 b < 2^32. The same integer as the 64-bit division, without a libgcc call. */
static inline int16_t div_round_sat16(i64 a, u32 b) {
    const u64 n = (a < 0 ? (u64)0 - (u64)a : (u64)a) + (b >> 1);
    if (n >= (u64)b << 15) return (int16_t)(a < 0 ? -32768 : 32767);
    const u32 nt = (u32)(n >> 16);
    const u32 q0 = nt / b;
    u32 x = ((nt - q0 * b) << 8) | (u32)((n >> 8) & 0xFFu);
    const u32 q1 = x / b;
    x = ((x - q1 * b) << 8) | (u32)(n & 0xFFu);
    const i32 q = (i32)((q0 << 16) | (q1 << 8) | (x / b));
    return (int16_t)(a < 0 ? -q : q);
}

static void rmsnorm(const int16_t *h, const i32 *g, i64 eps, int16_t *out) {
    i64 ss = 0;
    for (int i = 0; i < TM_D; i++) ss += (i32)h[i] * (i32)h[i];
    const i64 v = (i64)(((u64)SHL(ss, 16) + (TM_D >> 1)) / TM_D) + eps;     /* ss >= 0 */
    const u32 r = isqrt64((u64)v);
    if (!TM_KERNEL_REFERENCE && r < (1u << 24)) {
        for (int i = 0; i < TM_D; i++) out[i] = div_round_sat16(smull(h[i], g[i]), r);
    } else {
        for (int i = 0; i < TM_D; i++) out[i] = sat16(div_round((i64)h[i] * (i64)g[i], r));
    }
}

/* ------------------------------------------------------------------ streaming RevIN (5.1) */
static i64 revin_step(i64 *st, i64 x) {
#if TM_REVIN_MODE == 0
    (void)st;
    return SHL(x, 4);
#else
    const i64 alpha = TM_REVIN_PARAMS[0], floor_q20 = TM_REVIN_PARAMS[2], eps = TM_REVIN_PARAMS[3];
    const int sa = (int)TM_REVIN_PARAMS[1];
    i64 m = st[0], q = st[1], w = st[2], k = st[3];
    if (w == 0) k = x;
    const i64 d = sat_bits(x - k, 21);
    m += rshift_round(alpha * (SHL(d, 20) - m), sa);
    q += rshift_round(alpha * (SHL(d * d, 6) - q), sa);
    w += rshift_round(alpha * (SHL(1, 30) - w), sa);
    const i64 mu = div_round_shl(m, 18, (u64)w);
    const i64 e2 = div_round_shl(q, 24, (u64)w);
    i64 var = e2 - rshift_round(mu * mu, 16);
    var = (var > 0 ? var : 0) + eps;
    i64 sig = (i64)isqrt64((u64)SHL(var, 16));
    if (sig < floor_q20) sig = floor_q20;
    st[0] = m;
    st[1] = q;
    st[2] = w;
    st[3] = k;
    return sat_bits(div_round(SHL(SHL(d, 8) - mu, 16), (u64)sig), 32);
#endif
}

/* Dot product over d_inner terms (x_proj, out_proj); s_perm must hold the permuted input when SIMD. */
static inline tm_acc_e dot_e(const int8_t *w, const int16_t *x) {
#if TM_HAVE_SIMD && TM_ACC_E_32
    return dot_simd(w, s_perm, x, TM_E);
#elif TM_ACC_E_32
    return dot_plain(w, x, TM_E);
#else
    tm_acc_e acc = 0;
    for (int e = 0; e < TM_E; e++) acc += (i64)w[e] * (i64)x[e];
    return acc;
#endif
}

/* ------------------------------------------------------------------ optimized selective scan (5.3 steps 7-8)
 * The same integers as the spec's formulas, with the per-element work cut to three multiplies (the factored state
 * scale moved every requantisation out of the element loop: Bc, Cy once per state index, dxr and y once per row):
 *  - t = rshift_round(delta Aq, ts) = rshift_round((delta << (32 - ts)) Aq, 32): one SMMULR when the row's
 *    delta < 2^(ts-1) (so delta << (32 - ts) fits int32) and ts <= 32; and when t < 31 2^24 for the row's largest
 *    Aq (t grows with Aq, delta >= 0), no element of the row decays to 0, so the per-element test goes too.
 *    Rows outside that (large Delta) take the general row loop below.
 *  - 2^-t: X[j] + rshift_round(dX[j] w, 16) = X[j] + rshift_round((dX[j] 2^9)(w 2^7), 32), one SMMLAR
 *    (|dX| < 2^22, checked by codegen); elsewhere the split w = wh 2^8 + wl keeps both products below 2^30:
 *    rshift_round(dX w, 16) = (dX wh + ((dX wl + 2^15) >> 8)) >> 8 (nested floors). Then rshift_round(m, k).
 *  - int16 state: t = dxr Bc + dA h by one SMULL and one SMLAL; codegen proves |t| < 2^60 - 2^30 from the image's
 *    largest |Bc| (TM_SCAN_OPT_OK), so t >> 29 fits one word and rshift_round(t, 30) = ((t >> 29) + 1) >> 1
 *    (nested floors), whose last shift is the operand shift of the saturating SSAT.
 *  - int32 state (5.5): t = dxr Bc + 2^29 + dA h, |t| < 2^63; t >> 30 fits int32 iff bits 63..61 of t agree, else
 *    it saturates. y reads h16 = rshift_round(h32, 16) = ((h32 >> 15) + 1) >> 1.
 *  - y: sum_n h Cy, one SMLAL per element into the row's 64-bit sum (|h Cy| <= 2^30). */
#define TM_SCAN_OPT (TM_SCAN_OPT_OK && !TM_KERNEL_REFERENCE)
#if TM_SCAN_OPT
/* acc + dA h for the decay dA in [0, 2^30] and the int16 state h. ARMv6-M: dA = aH 2^15 + aL (aL < 2^15) gives two
 * 16 x 16 products, |h aH| <= 2^30 and |h aL| < 2^30, added at their offsets with carry (12 instructions, no
 * general 32 x 32 -> 64 product). Elsewhere one SMLAL or the 64-bit multiply-add. */
static inline i64 smlal_decay(i64 acc, i32 dA, i32 h) {
#if defined(__ARM_ARCH_6M__)
    u32 lo = (u32)acc, hi = (u32)((u64)acc >> 32), ah, al, t;
    __asm__(".syntax unified\n\t"
            "lsrs %[ah], %[dA], #15\n\t"
            "lsls %[al], %[dA], #17\n\t"
            "lsrs %[al], %[al], #17\n\t"
            "muls %[ah], %[h]\n\t"
            "muls %[al], %[h]\n\t"
            "lsls %[t], %[ah], #15\n\t"
            "asrs %[ah], %[ah], #17\n\t"
            "adds %[lo], %[lo], %[t]\n\t"
            "adcs %[hi], %[ah]\n\t"
            "asrs %[t], %[al], #31\n\t"
            "adds %[lo], %[lo], %[al]\n\t"
            "adcs %[hi], %[t]\n\t"
            ".syntax divided"
            : [lo] "+l"(lo), [hi] "+l"(hi), [ah] "=&l"(ah), [al] "=&l"(al), [t] "=&l"(t)
            : [dA] "l"(dA), [h] "l"(h)
            : "cc");
    return (i64)(((u64)hi << 32) | lo);
#else
    return smlal(acc, dA, h);
#endif
}

/* One state element: the new state h (stored), returned on the int16 grid y reads. */
static inline __attribute__((always_inline)) i32 scan_el(i32 dA, i32 dxr, i32 bc, tm_state_t *slot) {
#if TM_STATE_BITS == 32
    const u64 t = (u64)smlal(smull(dxr, bc) + ((i64)1 << 29), dA, *slot);
    const i32 thi = (i32)(u32)(t >> 32);
    const i32 r = (i32)(((u32)t >> 30) | ((u32)thi << 2));
    const i32 h32 = (thi >> 29) == (r >> 31) ? r : (thi < 0 ? (-2147483647 - 1) : 2147483647);
    *slot = h32;
    const i32 q16 = h32 >> 15;
    return sat16_32((q16 >> 1) + (q16 & 1));
#else
    const u64 t = (u64)smlal_decay(smull(dxr, bc), dA, *slot);
    const i32 r29 = (i32)(((u32)t >> 29) | ((u32)(t >> 32) << 3));          /* t >> 29 */
#if TM_DSP
    i32 h;
    __asm__("ssat %0, #16, %1, asr #1" : "=r"(h) : "r"(r29 + 1));
#else
    const i32 r = (r29 + 1) >> 1;
    const i32 h = r > 32767 ? 32767 : (r < -32768 ? -32768 : r);
#endif
    *slot = (int16_t)h;
    return h;
#endif
}

#if TM_DSP && TM_STATE_BITS == 16
/* The int16-state element of scan_el on Armv7E-M as one asm block (GCC spilled the row's 64-bit y sum when the same
 * instructions came from C): h = SSAT16(((dxr bc + dA h) >> 29) + 1) >> 1), stored, and y += h cy. */
static inline __attribute__((always_inline)) void scan_el_dsp(i32 dA, i32 dxr, i32 bc, i32 cy, int16_t *slot,
                                                              u32 *ylo, u32 *yhi) {
    u32 lo, hi;
    i32 h = *slot;
    __asm__("smull %[lo], %[hi], %[dxr], %[bc]\n\t"
            "smlal %[lo], %[hi], %[dA], %[h]\n\t"
            "lsrs %[lo], %[lo], #29\n\t"
            "orr %[lo], %[lo], %[hi], lsl #3\n\t"
            "adds %[lo], %[lo], #1\n\t"
            "ssat %[h], #16, %[lo], asr #1\n\t"
            "smlal %[ylo], %[yhi], %[h], %[cy]"
            : [lo] "=&r"(lo), [hi] "=&r"(hi), [h] "+r"(h), [ylo] "+r"(*ylo), [yhi] "+r"(*yhi)
            : [dxr] "r"(dxr), [bc] "r"(bc), [dA] "r"(dA), [cy] "r"(cy)
            : "cc");
    *slot = (int16_t)h;
}
#endif

#if TM_DSP && TM_STATE_BITS == 16 && TM_N <= 128
#define TM_SCAN_ROW_ASM 1
/* The fast-path row of the int16 state on Armv7E-M in one assembly block, fully unrolled over the N elements (GCC
 * spilled the row's 64-bit y sum and pointers when the same instructions came from C): per element the decay
 * dA = rshift_round(X[j] + rshift_round(dX[j] w, 16), k) of t = SMMULR(ds, Aq) (exp2_q30_small), then
 * h = SSAT16((((dxr Bc + dA h) >> 29) + 1) >> 1) (scan_el), stored, and y += h Cy: 24 instructions, 13 registers.
 * N <= 128 keeps every offset inside the LDRD immediate range. */
static inline __attribute__((always_inline)) i64 scan_row_asm(const int32_t *aq, i32 ds, i32 dxr, int16_t *hr) {
    u32 ylo = 0, yhi = 0, t0, t1, t2, t3, t4;
    __asm__ volatile(
        ".set tm_n, 0\n\t"
        ".rept %c[N]\n\t"
        "ldr %[t0], [%[aq], #(4 * tm_n)]\n\t"
        "smmulr %[t0], %[ds], %[t0]\n\t"                /* t = delta |A| / ln 2, Q24 */
        "ubfx %[t1], %[t0], #16, #8\n\t"                /* j */
        "add %[t1], %[xd], %[t1], lsl #3\n\t"
        "ldrd %[t2], %[t3], [%[t1]]\n\t"                /* X[j], 2^9 dX[j] */
        "lsr %[t1], %[t0], #24\n\t"                     /* k */
        "lsl %[t0], %[t0], #16\n\t"
        "lsr %[t0], %[t0], #9\n\t"                      /* w << 7 */
        "smmlar %[t2], %[t3], %[t0], %[t2]\n\t"         /* m */
        "mov %[t0], #1\n\t"
        "lsl %[t0], %[t0], %[t1]\n\t"
        "add %[t2], %[t2], %[t0], asr #1\n\t"
        "asr %[t2], %[t2], %[t1]\n\t"                   /* dA = rshift_round(m, k) */
        "ldrsh %[t0], [%[hr], #(2 * tm_n)]\n\t"         /* h */
        "ldrd %[t1], %[t3], [%[bccy], #(8 * tm_n)]\n\t" /* Bc, Cy */
        "smull %[t4], %[t1], %[dxr], %[t1]\n\t"
        "smlal %[t4], %[t1], %[t2], %[t0]\n\t"          /* dxr Bc + dA h */
        "lsrs %[t4], %[t4], #29\n\t"
        "orr %[t4], %[t4], %[t1], lsl #3\n\t"
        "adds %[t4], %[t4], #1\n\t"
        "ssat %[t0], #16, %[t4], asr #1\n\t"
        "strh %[t0], [%[hr], #(2 * tm_n)]\n\t"
        "smlal %[ylo], %[yhi], %[t0], %[t3]\n\t"
        ".set tm_n, tm_n + 1\n\t"
        ".endr"
        : [ylo] "+r"(ylo), [yhi] "+r"(yhi), [t0] "=&r"(t0), [t1] "=&r"(t1), [t2] "=&r"(t2), [t3] "=&r"(t3),
          [t4] "=&r"(t4)
        : [aq] "r"(aq), [hr] "r"(hr), [bccy] "r"(s_bccy), [xd] "r"(TM_EXP2_XD), [ds] "r"(ds), [dxr] "r"(dxr),
          [N] "i"(TM_N)
        : "cc", "memory");
    return (i64)(((u64)yhi << 32) | ylo);
}
#else
#define TM_SCAN_ROW_ASM 0
#endif

/* acc + h c for |h|, |c| <= 2^15: one SMLAL on ARMv7-M; elsewhere the product fits int32 (one MULS). */
static inline i64 ymac(i64 acc, i32 h, i32 c) {
#if (defined(__ARM_ARCH_7EM__) || defined(__ARM_ARCH_7M__))
    return smlal(acc, h, c);
#else
    return acc + (i64)(h * c);
#endif
}

/* The general row (large Delta): t in 64 bits and the spec's t >= 31 2^24 test per element. Rare, not unrolled. */
static __attribute__((noinline)) i64 scan_row_general(const int32_t *aq, i32 delta, int t_shift, i32 dxr,
                                                      tm_state_t *hr) {
    i64 yacc = 0;
    for (int n = 0; n < TM_N; n++) {
        const i64 t = rshift_round(smull(delta, aq[n]), t_shift);
        const i32 dA = t >= ((i64)31 << 24) ? 0 : exp2_q30_small((u32)t);
        yacc = ymac(yacc, scan_el(dA, dxr, s_bccy[2 * n], &hr[n]), s_bccy[2 * n + 1]);
    }
    return yacc;
}

/* sum_n h Cy of row e after updating its N state elements (spec 5.3 steps 7-8 before the y requantisation). */
static inline __attribute__((always_inline)) i64 scan_row(const int32_t *aq, i32 aq_max, i32 delta,
                                                          const int t_shift, i32 dxr, tm_state_t *hr) {
#if defined(TM_SCAN_FORCE_GENERAL) && TM_SCAN_FORCE_GENERAL
    (void)aq_max;   /* test builds: every row through the general loop */
#else
    if (t_shift >= 1 && t_shift <= 32 && delta < ((i32)1 << (t_shift - 1))) {
        const i32 ds = delta * ((i32)1 << (32 - t_shift));
        if (smmulr(ds, aq_max) < ((i32)31 << 24)) {
#if TM_SCAN_ROW_ASM
            return scan_row_asm(aq, ds, dxr, hr);
#endif
            i64 yacc = 0;
#if TM_DSP
            /* two passes on Armv7E-M: the row's decays first, then the state and y updates (fewer live registers
             * per loop, no spills); on ARMv6-M the one-pass loop is shorter */
            i32 dA[TM_N];
#pragma GCC unroll 4
            for (int n = 0; n < TM_N; n++) dA[n] = exp2_q30_small((u32)smmulr(ds, aq[n]));
#if TM_STATE_BITS == 16
            u32 ylo = 0, yhi = 0;
#pragma GCC unroll 4
            for (int n = 0; n < TM_N; n++) scan_el_dsp(dA[n], dxr, s_bccy[2 * n], s_bccy[2 * n + 1], &hr[n], &ylo, &yhi);
            yacc = (i64)(((u64)yhi << 32) | ylo);
#else
#pragma GCC unroll 4
            for (int n = 0; n < TM_N; n++)
                yacc = ymac(yacc, scan_el(dA[n], dxr, s_bccy[2 * n], &hr[n]), s_bccy[2 * n + 1]);
#endif
#else
#pragma GCC unroll 2
            for (int n = 0; n < TM_N; n++)
                yacc = ymac(yacc, scan_el(exp2_q30_small((u32)smmulr(ds, aq[n])), dxr, s_bccy[2 * n], &hr[n]),
                            s_bccy[2 * n + 1]);
#endif
            return yacc;
        }
    }
#endif
    return scan_row_general(aq, delta, t_shift, dxr, hr);
}
#endif

/* ------------------------------------------------------------------ one Mamba block (5.3) */
/* Always inlined into one copy per layer (TM_RUN_LAYERS in fw_model_data.h passes the layer's Delta*A
 * shift as a literal), so the hottest shift, once per (e, n), is a constant shift. */
static inline __attribute__((always_inline)) void layer_step(const tm_layer_t *P, int16_t *h,
                                                             int16_t (*conv)[TM_KM1], tm_state_t (*ssm)[TM_N],
                                                             const int t_shift) {
    /* 1. pre-norm */
    TM_STEP_MARK(TM_STEP_NORM);
    rmsnorm(h, P->norm_g, P->norm_eps, s_u);
    /* 2. in_proj -> x (first E rows), z (last E rows) */
    TM_STEP_MARK(TM_STEP_IN_PROJ);
#if TM_HAVE_SIMD && TM_ACC_D_32
    permute_pairs(s_u, s_perm, TM_D);
#endif
#if TM_HAVE_SIMD && TM_ACC_D_32 && TM_IN_S_HI
    for (int o = 0; o < 2 * TM_E; o += 2) {      /* 2 E rows: always even */
        i32 a0, a1;
        dot_simd2(P->in_w + o * TM_D, P->in_w + (o + 1) * TM_D, s_perm, s_u, TM_D, &a0, &a1);
        s_xz[o] = sat16_32(mulshift_hi(a0, P->in_m[o], P->in_s[o]));
        s_xz[o + 1] = sat16_32(mulshift_hi(a1, P->in_m[o + 1], P->in_s[o + 1]));
    }
#else
    for (int o = 0; o < 2 * TM_E; o++) {
        const int8_t *wr = P->in_w + o * TM_D;
#if TM_HAVE_SIMD && TM_ACC_D_32
        const tm_acc_d acc = dot_simd(wr, s_perm, s_u, TM_D);
#elif TM_ACC_D_32
        const tm_acc_d acc = dot_plain(wr, s_u, TM_D);
#else
        tm_acc_d acc = 0;
        for (int i = 0; i < TM_D; i++) acc += (i32)wr[i] * (i32)s_u[i];
#endif
#if TM_IN_S_HI
        s_xz[o] = sat16_32(mulshift_hi(acc, P->in_m[o], P->in_s[o]));
#else
        s_xz[o] = sat16(TM_MULSHIFT_ACC_D(acc, P->in_m[o], P->in_s[o]));
#endif
    }
#endif
    /* 3. causal depthwise conv over [state, x], 4. SiLU */
    TM_STEP_MARK(TM_STEP_CONV);
    for (int e = 0; e < TM_E; e++) {
        const int8_t *wr = P->conv_w + e * TM_K;
#if TM_CONV_ACC_32
        i32 acc = (i32)P->conv_b[e];
#else
        i64 acc = P->conv_b[e];
#endif
        for (int k = 0; k < TM_K - 1; k++) acc += (i32)wr[k] * (i32)conv[e][k];
        acc += (i32)wr[TM_K - 1] * (i32)s_xz[e];
        for (int k = 0; k + 1 < TM_K - 1; k++) conv[e][k] = conv[e][k + 1];
#if TM_K > 1
        conv[e][TM_K - 2] = s_xz[e];
#endif
#if TM_CONV_ACC_32
        /* codegen checked |conv.b| + K 127 2^15 < 2^31: the sum fits int32, one 32 x 32 -> 64 product */
        s_xs[e] = silu(sat16_rshift_round(smull(acc, P->conv_m[e]), P->conv_s[e]), P->silu_x_p, P->silu_x_o);
#else
        s_xs[e] = silu(sat16(mulshift(acc, P->conv_m[e], P->conv_s[e])), P->silu_x_p, P->silu_x_o);
#endif
    }
    /* 5. x_proj -> (dr, B, C) */
    TM_STEP_MARK(TM_STEP_X_PROJ_DELTA);
#if TM_HAVE_SIMD && TM_ACC_E_32
    permute_pairs(s_xs, s_perm, TM_E);
#endif
    for (int j = 0; j < TM_R + 2 * TM_N; j++) {
        const int8_t *wr = P->xp_w + j * TM_E;
        const tm_acc_e acc = dot_e(wr, s_xs);
#if TM_XP_S_HI
        s_dbc[j] = sat16_32(mulshift_hi(acc, P->xp_m[j], P->xp_s[j]));
#else
        s_dbc[j] = sat16(TM_MULSHIFT_ACC_E(acc, P->xp_m[j], P->xp_s[j]));
#endif
    }
    const int16_t *dr = s_dbc, *B = s_dbc + TM_R, *Cv = s_dbc + TM_R + TM_N;
    /* 7-8. the state-index factors of the scan, once per tick: Bc = B / nu, Cy = C nu / max(nu) */
    TM_STEP_MARK(TM_STEP_SCAN);
    for (int n = 0; n < TM_N; n++) {
#if TM_KERNEL_REFERENCE
        s_bccy[2 * n] = sat32(mulshift(B[n], P->bc_m[n], P->bc_s[n]));
        s_bccy[2 * n + 1] = sat16(mulshift(Cv[n], P->cy_m[n], P->cy_s[n]));
#else
        s_bccy[2 * n] = sat32(mulshift32(B[n], P->bc_m[n], P->bc_s[n]));
        s_bccy[2 * n + 1] = sat16(mulshift32(Cv[n], P->cy_m[n], P->cy_s[n]));
#endif
    }
    /* Steps X_PROJ_DELTA (its dt_proj half), SCAN and GATE are fused per inner channel e, so their markers
     * open once per e. */
    for (int e = 0; e < TM_E; e++) {
        /* 6. dt_proj + softplus -> Delta (Q26) */
        TM_STEP_MARK(TM_STEP_X_PROJ_DELTA);
        const int8_t *wr = P->dt_w + e * TM_R;
#if TM_DT_BM_OK
        /* (b + sum_r W dr) m = b m + (sum_r W dr) m: b m is the image-derived constant dt_bm (exact int64), the dot
         * product fits int32 (codegen: R 127 2^15 < 2^31), so one 32 x 32 -> 64 multiply-add instead of 64 x 32. */
        i32 dacc = 0;
        for (int r = 0; r < TM_R; r++) dacc += (i32)wr[r] * (i32)dr[r];
        const i32 delta = softplus_q26(sat16_rshift_round(smlal(P->dt_bm[e], dacc, P->dt_m[e]), P->dt_s[e]),
                                       P->softplus);
#else
        i64 acc = P->dt_b[e];
        for (int r = 0; r < TM_R; r++) acc += (i32)wr[r] * (i32)dr[r];
        const i32 delta = softplus_q26(sat16(mulshift(acc, P->dt_m[e], P->dt_s[e])), P->softplus);
#endif
        /* 7. selective SSM row e, Eq. (2): h = exp(Delta A) h + (Delta x / rho) (B / nu) */
        TM_STEP_MARK(TM_STEP_SCAN);
        const i32 xs = s_xs[e];
#if TM_KERNEL_REFERENCE
        const i32 dxr = sat32(mulshift((i64)delta * xs, P->dxr_m[e], P->dxr_s[e]));
#else
        /* (delta xs) dxr.m = delta (xs dxr.m): the same product, and |xs dxr.m| < 2^15 2^15 fits int32 (M15). */
#if TM_DXR_S_1_31
        const i32 dxr = sat32(mulshift_1_31(delta, xs * P->dxr_m[e], P->dxr_s[e]));
#else
        const i32 dxr = sat32(rshift_round(smull(delta, xs * P->dxr_m[e]), P->dxr_s[e]));
#endif
#endif
#if TM_SCAN_OPT
        const i64 ysum = scan_row(P->A_q + e * TM_N, P->aq_max[e], delta, t_shift, dxr, ssm[e]);
#else
        const int32_t *aq = P->A_q + e * TM_N;
        tm_state_t *hr = ssm[e];
        i64 ysum = 0;
        for (int n = 0; n < TM_N; n++) {
#if TM_KERNEL_REFERENCE
            const i32 dA = exp2neg_q30(rshift_round((i64)delta * aq[n], t_shift));
            const int16_t hn = state_store(dA, &hr[n], (i64)dxr * s_bccy[2 * n]);
            ysum += (i64)hn * s_bccy[2 * n + 1];
#else
            const i32 dA = exp2neg_q30(rshift_round(smull(delta, aq[n]), t_shift));
            const int16_t hn = state_store(dA, &hr[n], smull(dxr, s_bccy[2 * n]));
            ysum += (i32)hn * s_bccy[2 * n + 1];              /* |h Cy| <= 2^30 */
#endif
        }
#endif
        /* 8. y = C h + D x (one requantisation of the row's sum: |ysum| < N 2^30, M15), 9. gate with SiLU(z) */
#if TM_Y_S_HI
        /* |ysum y.m| < 2^53 and y.s >= 33: the high word of the product, then one rounding step (|yc| < 2^20) */
        const i64 yc = y_requant_hi(ysum, P->y_m[e], P->y_s[e]);
#else
        const i64 yc = mulshift(ysum, P->y_m[e], P->y_s[e]);
#endif
#if TM_D_S_HI
        const int16_t y = sat16(yc + mulshift_hi(xs * (i32)P->D_w[e], P->D_m[e], P->D_s[e]));
#else
        const int16_t y = sat16(yc + mulshift32(xs * (i32)P->D_w[e], P->D_m[e], P->D_s[e]));
#endif
        TM_STEP_MARK(TM_STEP_GATE);
        const int16_t g = silu(s_xz[TM_E + e], P->silu_z_p, P->silu_z_o);
#if TM_GATE_S_HI
        s_yg[e] = sat16_32(mulshift_hi((i32)y * (i32)g, P->gate[0], P->gate[1]));
#else
        s_yg[e] = sat16(mulshift32((i32)y * (i32)g, P->gate[0], P->gate[1]));
#endif
    }
    /* 10. out_proj + residual */
    TM_STEP_MARK(TM_STEP_OUT_PROJ);
#if TM_HAVE_SIMD && TM_ACC_E_32
    permute_pairs(s_yg, s_perm, TM_E);
#endif
    int d0 = 0;
#if TM_HAVE_SIMD && TM_ACC_E_32 && TM_OUT_S_HI
    for (; d0 + 1 < TM_D; d0 += 2) {
        i32 a0, a1;
        dot_simd2(P->out_w + d0 * TM_E, P->out_w + (d0 + 1) * TM_E, s_perm, s_yg, TM_E, &a0, &a1);
        h[d0] = sat16_32((i32)h[d0] + mulshift_hi(a0, P->out_m[d0], P->out_s[d0]));
        h[d0 + 1] = sat16_32((i32)h[d0 + 1] + mulshift_hi(a1, P->out_m[d0 + 1], P->out_s[d0 + 1]));
    }
#endif
    for (int d = d0; d < TM_D; d++) {
        const tm_acc_e acc = dot_e(P->out_w + d * TM_E, s_yg);
#if TM_OUT_S_HI
        h[d] = sat16_32((i32)h[d] + mulshift_hi(acc, P->out_m[d], P->out_s[d]));
#else
        h[d] = sat16((i64)h[d] + TM_MULSHIFT_ACC_E(acc, P->out_m[d], P->out_s[d]));
#endif
    }
}

/* ------------------------------------------------------------------ entry points */
void fw_init(void) {
    for (int c = 0; c < TM_C; c++) {
        for (int i = 0; i < 4; i++) revin_state[c][i] = 0;
        for (int l = 0; l < TM_L; l++)
            for (int e = 0; e < TM_E; e++) {
                for (int k = 0; k < TM_KM1; k++) conv_state[c][l][e][k] = 0;
                for (int n = 0; n < TM_N; n++) ssm_state[c][l][e][n] = 0;
            }
    }
}

/* One tick on fw_in[c] (force of channel c, int32 Q12 newtons) -> fw_out (int16 feature). */
int32_t fw_tick(void) {
    for (int c = 0; c < TM_C; c++) {
        TM_STEP_MARK(TM_STEP_REVIN);
        const i64 zr = revin_step(revin_state[c], fw_in[c]);
        for (int i = 0; i < TM_D; i++)
            s_h[i] = sat16(mulshift(zr * TM_EMBED_W[c * TM_D + i] + TM_EMBED_B[c * TM_D + i],
                                    TM_EMBED_M[c * TM_D + i], TM_EMBED_S[c * TM_D + i]));
        TM_RUN_LAYERS(s_h, conv_state[c], ssm_state[c]);
        TM_STEP_MARK(TM_STEP_NORM);
        rmsnorm(s_h, TM_NORM_F_G, TM_NORM_F_EPS, fw_out + c * TM_D);
    }
    return 0;
}
