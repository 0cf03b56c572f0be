/* Host entry of the native step (firmware_sim.native_step): the generated integer step, compiled with the system
 * cc, with the kernel's RAM state loaded from a caller buffer before each tick and stored to a caller buffer after
 * it. The caller (Python) owns the state; the statics of tacmamba_step.c are only the tick's working copy, so one
 * library serves any number of streams.
 *
 * State block of `rows` = batch * TM_C rows (row = b * TM_C + c), each part starting at a multiple of 8 bytes:
 *   revin (rows, 4) int64 | conv (TM_L, rows, TM_E, TM_K - 1) int16 | ssm (TM_L, rows, TM_E, TM_N) tm_state_t */
#include <string.h>

#include "tacmamba_step.c"

#define TM_ALIGN8(n) (((n) + 7u) & ~(size_t)7u)
#define TM_X_MIN (-(INT64_C(1) << 20))       /* Q12 input range: 21 bits (integer_step.kernel.INPUT_BITS) */
#define TM_X_MAX ((INT64_C(1) << 20) - 1)

/* x (batch, TM_C) int64 Q12 N -> feat (batch, FW_N_OUT) int16. state_in and state_out may be the same block.
 * Returns 0, or 1 + the index of the first input sample outside the 21-bit range (nothing is computed then). */
int64_t tm_host_step(int32_t batch, const int64_t *x, const uint8_t *state_in, uint8_t *state_out, int16_t *feat) {
    const size_t rows = (size_t)batch * TM_C;
    const size_t conv_row = (size_t)TM_E * (TM_K - 1), ssm_row = (size_t)TM_E * TM_N;
    const size_t off_conv = TM_ALIGN8(rows * 4 * sizeof(int64_t));
    const size_t off_ssm = off_conv + TM_ALIGN8((size_t)TM_L * rows * conv_row * sizeof(int16_t));
    for (size_t i = 0; i < rows; i++)
        if (x[i] < TM_X_MIN || x[i] > TM_X_MAX) return 1 + (int64_t)i;
    for (int32_t b = 0; b < batch; b++) {
        for (int c = 0; c < TM_C; c++) {
            const size_t row = (size_t)b * TM_C + (size_t)c;
            memcpy(revin_state[c], state_in + row * sizeof revin_state[c], sizeof revin_state[c]);
            for (int l = 0; l < TM_L; l++) {
                const size_t cr = (size_t)l * rows + row;
                if (conv_row)
                    memcpy(conv_state[c][l], state_in + off_conv + cr * conv_row * sizeof(int16_t),
                           conv_row * sizeof(int16_t));
                memcpy(ssm_state[c][l], state_in + off_ssm + cr * ssm_row * sizeof(tm_state_t),
                       ssm_row * sizeof(tm_state_t));
            }
            fw_in[c] = (int32_t)x[row];
        }
        fw_tick();
        for (int c = 0; c < TM_C; c++) {
            const size_t row = (size_t)b * TM_C + (size_t)c;
            memcpy(state_out + row * sizeof revin_state[c], revin_state[c], sizeof revin_state[c]);
            for (int l = 0; l < TM_L; l++) {
                const size_t cr = (size_t)l * rows + row;
                if (conv_row)
                    memcpy(state_out + off_conv + cr * conv_row * sizeof(int16_t), conv_state[c][l],
                           conv_row * sizeof(int16_t));
                memcpy(state_out + off_ssm + cr * ssm_row * sizeof(tm_state_t), ssm_state[c][l],
                       ssm_row * sizeof(tm_state_t));
            }
        }
        memcpy(feat + (size_t)b * FW_N_OUT, fw_out, sizeof fw_out);
    }
    return 0;
}
