/* The fingertip firmware: a 100 Hz SysTick, one TacMamba step per tick, a tacwire state frame per step.
 *
 * Input source (chosen at build time): FW_INPUT_ADC reads ADC1 channel 0 in each tick; FW_INPUT_REPLAY takes the
 * samples the host sends as tacwire raw-sample frames (ADC counts) over USART1, queued in arrival order, one per
 * tick (a tick that finds none waiting is counted and runs nothing). Either way the sample goes through the same
 * integer ADC scaling as firmware_sim.adc_model (Q12 newtons) into the generated kernel, and the kernel's feature
 * is requantised onto tacwire's 2^-frac_bits grid before framing, as firmware_sim's loop does.
 *
 * Overrun policy (FW_OVERRUN_HOLD, else skip): when a step outlasts the 10 ms tick, the edges it missed are
 * counted as overruns; skip discards them (skipped_ticks), hold re-sends the previous state in each missed slot
 * (held_frames, new seq). Host commands (tacwire command frames) are handled between ticks and answered with a
 * counters frame. */
#include <stdint.h>

#include "board.h"
#include "board_config.h"
#include "fw_kernel.h"
#include "stm32f405_regs.h"
#include "tacwire.h"

static volatile uint32_t tick_edges;
static uint32_t counters[FW_N_COUNTERS];
static uint16_t generation;
static uint8_t stream = TW_STREAM_STATES;
static uint32_t state_seq, raw_seq, last_rx_seq;
static int have_rx_seq;
static int16_t wire_out[FW_N_OUT];
static uint64_t last_time_us;
/* one encoded frame at a time: the largest of a state, a raw-sample and a counters frame */
static uint8_t frame_buf[TW_COBS_MAX(20u + 2u * FW_N_OUT + 4u) + TW_COBS_MAX(20u + 4u * TW_MAX_COUNTERS + 4u)];

#ifdef FW_INPUT_REPLAY
typedef struct {
    uint32_t seq;
    uint64_t time_us;
    int32_t code[FW_N_IN];
} sample_t;

/* power of two; 256 samples = 2.56 s of slack for a host that streams open-loop at 100 Hz (the closed-loop demo)
 * while the emulated board runs late on a loaded machine: a full queue drops samples (counted). */
#define SAMPLE_QUEUE 256u
static sample_t queue[SAMPLE_QUEUE];
static uint32_t q_head, q_tail;
#endif

void tick_isr(void) { tick_edges++; }

static void send(size_t n, uint32_t counter_on_success) {
    if (n && uart_write(frame_buf, n)) counters[counter_on_success]++;
    else counters[CNT_TX_FRAMES_DROPPED]++;
}

static void send_state(uint64_t time_us) {
    if (stream & TW_STREAM_STATES) {
        send(tw_encode_state(frame_buf, sizeof(frame_buf), state_seq++, time_us, generation, wire_out, FW_N_OUT,
                             FW_WIRE_FRAC_BITS),
             CNT_STATE_FRAMES_SENT);
    }
}

static void send_counters(uint32_t seq) {
    counters[CNT_RX_OVERFLOW_BYTES] += uart_take_rx_overflow();
    counters[CNT_COMMANDS]++;
    counters[CNT_STACK_USED_BYTES] = stack_used_bytes();
    size_t n = tw_encode_counters(frame_buf, sizeof(frame_buf), seq, last_time_us, generation, stream, counters,
                                  FW_N_COUNTERS);
    if (!n || !uart_write(frame_buf, n)) counters[CNT_TX_FRAMES_DROPPED]++;
}

static int16_t sat16(int64_t v) { return (int16_t)(v > 32767 ? 32767 : v < -32768 ? -32768 : v); }

static void step(const int32_t *code, uint64_t time_us, uint32_t sample_seq) {
    for (uint32_t c = 0; c < FW_N_IN; c++) {
        /* firmware_sim.adc_model.ADCConfig.to_q12: x = min_q12 + ((code * lsb_q24 + 2^11) >> 12) */
        fw_in[c] = FW_ADC_MIN_Q12 + (int32_t)(((int64_t)code[c] * FW_ADC_LSB_Q24 + (1 << 11)) >> 12);
    }
    fw_tick();
    for (uint32_t i = 0; i < FW_N_OUT; i++) {
        wire_out[i] = sat16(((int64_t)fw_out[i] * FW_WIRE_M + (1LL << (FW_WIRE_S - 1))) >> FW_WIRE_S);
    }
    last_time_us = time_us;
    send_state(time_us);
    if (stream & TW_STREAM_RAW) {
        send(tw_encode_samples_i32(frame_buf, sizeof(frame_buf), raw_seq++, time_us, 0u, code, 1u, FW_N_IN),
             CNT_RAW_FRAMES_SENT);
    }
    (void)sample_seq;
}

static void reset_encoder(void) {
    fw_init();
    generation++;
    state_seq = 0u;
}

#ifdef FW_INPUT_REPLAY
/* A reset takes effect in stream order: after the samples that arrived before it and still wait in the queue,
 * so the host can say exactly which sample the fresh state starts at. A second reset while one is pending moves
 * it to the newer position (one generation bump): the host sends one reset per replug. */
static int reset_pending;
static uint32_t reset_at; /* queue index whose sample is the first one after the reset */
#endif

static void handle_frame(const tw_frame_t *f) {
    if (f->type == TW_TYPE_COMMAND) {
        if (f->command == TW_CMD_RESET_ENCODER) {
#ifdef FW_INPUT_REPLAY
            if (q_tail == q_head) {
                reset_encoder();
            } else {
                reset_pending = 1;
                reset_at = q_head;
            }
#else
            reset_encoder();
#endif
        } else if (f->command == TW_CMD_SET_STREAM) {
            stream = (uint8_t)f->argument;
        }
        send_counters(f->seq);
        return;
    }
    /* raw samples: the replay input (ignored by an ADC build, which counts them as received only) */
    if (f->n_channels != FW_N_IN) {
        counters[CNT_RX_BAD_FRAMES]++;
        return;
    }
    for (uint32_t s = 0; s < f->n_samples; s++) {
        uint32_t seq = f->seq + s;
        if (have_rx_seq && seq != last_rx_seq + 1u) counters[CNT_SAMPLES_MISSING] += seq - last_rx_seq - 1u;
        have_rx_seq = 1;
        last_rx_seq = seq;
#ifdef FW_INPUT_REPLAY
        uint32_t next = (q_head + 1u) & (SAMPLE_QUEUE - 1u);
        if (next == q_tail) {
            counters[CNT_SAMPLES_DROPPED]++;
            continue;
        }
        queue[q_head].seq = seq;
        queue[q_head].time_us = f->device_time_us;
        for (uint32_t c = 0; c < FW_N_IN; c++) queue[q_head].code[c] = f->samples[s * FW_N_IN + c];
        q_head = next;
#endif
    }
}

static tw_rx_t rx;

static void poll_rx(void) {
    uint8_t b;
    tw_frame_t f;
    while (uart_read(&b)) {
        if (tw_rx_byte(&rx, b, &f)) handle_frame(&f);
    }
    counters[CNT_RX_FRAMES_OK] = rx.frames_ok;
    counters[CNT_RX_CRC_ERRORS] = rx.crc_errors;
    counters[CNT_RX_BAD_FRAMES] = rx.bad_frames;
}

static void run_tick(uint32_t edge) {
#ifdef FW_INPUT_REPLAY
    (void)edge;
    if (q_tail == q_head) {
        counters[CNT_TICKS_WITHOUT_SAMPLE]++;
        return;
    }
    if (reset_pending && q_tail == reset_at) {
        reset_pending = 0;
        reset_encoder();
    }
    sample_t *s = &queue[q_tail];
    step(s->code, s->time_us, s->seq);
    q_tail = (q_tail + 1u) & (SAMPLE_QUEUE - 1u);
#else
    int32_t code[FW_N_IN];
    for (uint32_t c = 0; c < FW_N_IN; c++) code[c] = adc_read(); /* one ADC channel: every input reads it */
    step(code, (uint64_t)edge * (1000000u / FW_TICK_HZ), edge);
#endif
}

int main(void) {
    clock_init();
    uart_init(FW_APB2_HZ, FW_BAUD);
#ifndef FW_INPUT_REPLAY
    adc_init();
#endif
    tw_rx_init(&rx);
    fw_init();
    systick_init(FW_SYSCLK_HZ, FW_TICK_HZ);
    uint32_t handled = 0u;
    for (;;) {
        poll_rx();
        uart_poll_tx();
        uint32_t edges = tick_edges;
        if (edges == handled) {
            if (!uart_tx_pending()) wait_for_interrupt(); /* a SysTick edge or a received byte wakes us */
            continue;
        }
        uint32_t missed = edges - handled - 1u;
        if (missed) {
            counters[CNT_OVERRUNS] += missed;
#ifdef FW_OVERRUN_HOLD
            for (uint32_t i = 0; i < missed; i++) {
                send_state(last_time_us);
                counters[CNT_HELD_FRAMES]++;
            }
#else
            counters[CNT_SKIPPED_TICKS] += missed;
#endif
        }
        handled = edges;
        counters[CNT_TICKS] = edges;
        run_tick(edges);
    }
}
