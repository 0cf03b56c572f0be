/* TacWire frame codec for the firmware: the byte layouts of tacwire/frame.py (wire revision 2) in C99.
 *
 * No heap, no libc beyond <stdint.h>/<stddef.h>; every buffer is the caller's. Encoders write COBS(body) || 0x00
 * and return the wire length (0 if `cap` is too small). The receiver takes one byte at a time (from a UART RX
 * interrupt's ring buffer) and hands back whole, CRC-checked frames. */
#ifndef TACWIRE_H
#define TACWIRE_H

#include <stddef.h>
#include <stdint.h>

#define TW_TYPE_STATE 1u
#define TW_TYPE_RAW_SAMPLES 2u
#define TW_TYPE_COMMAND 3u
#define TW_TYPE_COUNTERS 4u

#define TW_UNIT_ADC_COUNTS 1u
#define TW_UNIT_NEWTONS 2u

#define TW_CMD_RESET_ENCODER 1u
#define TW_CMD_SET_STREAM 2u
#define TW_CMD_REPORT_COUNTERS 3u

#define TW_STREAM_STATES 1u
#define TW_STREAM_RAW 2u
#define TW_STREAM_BOTH 3u

#define TW_MAX_SAMPLE_CHANNELS 16u
#define TW_MAX_COUNTERS 32u

/* Largest state vector and raw-sample frame this firmware sends (bounds the encoders' stack buffers). */
#ifndef TW_MAX_STATE_ELEMENTS
#define TW_MAX_STATE_ELEMENTS 256u
#endif
#ifndef TW_TX_MAX_VALUES
#define TW_TX_MAX_VALUES 32u
#endif

/* Largest body this firmware receives: a raw-sample frame of TW_RX_MAX_VALUES values. */
#ifndef TW_RX_MAX_VALUES
#define TW_RX_MAX_VALUES 16u
#endif
#define TW_RX_MAX_BODY (24u + 4u * TW_RX_MAX_VALUES + 4u)
/* COBS adds one code byte per started 254 data bytes, plus one. */
#define TW_COBS_MAX(n) ((n) + (n) / 254u + 2u)

uint32_t tw_crc32(const uint8_t *data, size_t n);
size_t tw_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);

size_t tw_encode_state(uint8_t *out, size_t cap, uint32_t seq, uint64_t device_time_us, uint16_t generation,
                       const int16_t *payload, uint16_t n, uint8_t frac_bits);
size_t tw_encode_samples_i32(uint8_t *out, size_t cap, uint32_t seq, uint64_t device_time_us,
                             uint32_t sample_period_us, const int32_t *samples, uint16_t n_samples,
                             uint8_t n_channels);
size_t tw_encode_counters(uint8_t *out, size_t cap, uint32_t seq, uint64_t device_time_us, uint16_t generation,
                          uint8_t stream, const uint32_t *counters, uint8_t n);

/* A frame the receiver accepted. Raw samples: `samples` holds n_samples * n_channels int32 ADC counts (frames in
 * newtons are refused: the firmware's kernel input is the ADC code). */
typedef struct {
    uint8_t type;
    uint32_t seq;
    uint64_t device_time_us;
    uint8_t command;
    uint16_t argument;
    uint16_t n_samples;
    uint8_t n_channels;
    int32_t samples[TW_RX_MAX_VALUES];
} tw_frame_t;

typedef struct {
    uint8_t buf[TW_COBS_MAX(TW_RX_MAX_BODY)];
    size_t len;
    uint8_t overflow;          /* the current chunk outgrew buf: dropped at the next delimiter */
    uint32_t frames_ok;
    uint32_t crc_errors;
    uint32_t bad_frames;       /* COBS, length, unit or field errors */
} tw_rx_t;

void tw_rx_init(tw_rx_t *rx);
/* Feed one received byte; returns 1 when it completed a valid frame (written to *out), else 0. */
int tw_rx_byte(tw_rx_t *rx, uint8_t byte, tw_frame_t *out);

#endif
