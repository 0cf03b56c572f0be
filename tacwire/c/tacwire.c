/* TacWire frame codec (see tacwire.h and the layouts in tacwire/frame.py). */
#include "tacwire.h"

/* CRC-32 (IEEE 802.3, reflected 0xEDB88320, init and final XOR 0xFFFFFFFF), one nibble at a time: a 64-byte
 * table instead of 1 KB of flash, ~2x the per-byte cost of a byte table, negligible at 60 bytes per tick. */
static const uint32_t crc_nibble[16] = {
    0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
    0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu,
};

uint32_t tw_crc32(const uint8_t *data, size_t n) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= data[i];
        crc = (crc >> 4) ^ crc_nibble[crc & 15u];
        crc = (crc >> 4) ^ crc_nibble[crc & 15u];
    }
    return crc ^ 0xFFFFFFFFu;
}

size_t tw_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap) {
    if (cap < TW_COBS_MAX(n)) return 0;
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFF) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    out[o++] = 0;
    return o;
}

static size_t put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); return 2; }
static size_t put_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
    return 4;
}
static size_t put_u64(uint8_t *p, uint64_t v) {
    for (int i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i));
    return 8;
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static uint64_t get_u64(const uint8_t *p) { return (uint64_t)get_u32(p) | ((uint64_t)get_u32(p + 4) << 32); }

static size_t finish(uint8_t *out, size_t cap, uint8_t *body, size_t n) {
    n += put_u32(body + n, tw_crc32(body, n));
    return tw_cobs_encode(body, n, out, cap);
}

size_t tw_encode_state(uint8_t *out, size_t cap, uint32_t seq, uint64_t device_time_us, uint16_t generation,
                       const int16_t *payload, uint16_t n, uint8_t frac_bits) {
    uint8_t body[20u + 2u * TW_MAX_STATE_ELEMENTS + 4u];
    if (n == 0 || n > TW_MAX_STATE_ELEMENTS) return 0;
    size_t k = 0;
    body[k++] = TW_TYPE_STATE;
    body[k++] = 1u; /* int16 payload */
    body[k++] = frac_bits;
    body[k++] = 0u;
    k += put_u32(body + k, seq);
    k += put_u64(body + k, device_time_us);
    k += put_u16(body + k, generation);
    k += put_u16(body + k, n);
    for (uint16_t i = 0; i < n; i++) k += put_u16(body + k, (uint16_t)payload[i]);
    return finish(out, cap, body, k);
}

size_t tw_encode_samples_i32(uint8_t *out, size_t cap, uint32_t seq, uint64_t device_time_us,
                             uint32_t sample_period_us, const int32_t *samples, uint16_t n_samples,
                             uint8_t n_channels) {
    uint8_t body[24u + 4u * TW_TX_MAX_VALUES + 4u];
    size_t n = (size_t)n_samples * n_channels;
    if (n == 0 || n > TW_TX_MAX_VALUES || n_channels > TW_MAX_SAMPLE_CHANNELS) return 0;
    size_t k = 0;
    body[k++] = TW_TYPE_RAW_SAMPLES;
    body[k++] = TW_UNIT_ADC_COUNTS;
    body[k++] = n_channels;
    body[k++] = 0u;
    k += put_u32(body + k, seq);
    k += put_u64(body + k, device_time_us);
    k += put_u32(body + k, sample_period_us);
    k += put_u16(body + k, n_samples);
    k += put_u16(body + k, 0u);
    for (size_t i = 0; i < n; i++) k += put_u32(body + k, (uint32_t)samples[i]);
    return finish(out, cap, body, k);
}

size_t tw_encode_counters(uint8_t *out, size_t cap, uint32_t seq, uint64_t device_time_us, uint16_t generation,
                          uint8_t stream, const uint32_t *counters, uint8_t n) {
    uint8_t body[20u + 4u * TW_MAX_COUNTERS + 4u];
    if (n == 0 || n > TW_MAX_COUNTERS) return 0;
    size_t k = 0;
    body[k++] = TW_TYPE_COUNTERS;
    body[k++] = n;
    body[k++] = stream;
    body[k++] = 0u;
    k += put_u32(body + k, seq);
    k += put_u64(body + k, device_time_us);
    k += put_u16(body + k, generation);
    k += put_u16(body + k, 0u);
    for (uint8_t i = 0; i < n; i++) k += put_u32(body + k, counters[i]);
    return finish(out, cap, body, k);
}

void tw_rx_init(tw_rx_t *rx) {
    rx->len = 0;
    rx->overflow = 0;
    rx->frames_ok = rx->crc_errors = rx->bad_frames = 0;
}

/* In-place COBS decode of buf[0:n]; returns the body length or -1. */
static long cobs_decode_inplace(uint8_t *buf, size_t n) {
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = buf[i];
        if (code == 0 || i + code > n) return -1;
        for (uint8_t j = 1; j < code; j++) buf[o++] = buf[i + j];
        i += code;
        if (code < 0xFF && i < n) buf[o++] = 0;
    }
    return (long)o;
}

static int parse(const uint8_t *b, size_t n, tw_frame_t *f) {
    if (n < 12) return -1;
    if (tw_crc32(b, n - 4) != get_u32(b + n - 4)) return -2;
    f->type = b[0];
    if (b[0] == TW_TYPE_COMMAND) {
        if (n != 12) return -1;
        f->command = b[1];
        f->argument = get_u16(b + 2);
        f->seq = get_u32(b + 4);
        if (f->command < TW_CMD_RESET_ENCODER || f->command > TW_CMD_REPORT_COUNTERS) return -1;
        if (f->command == TW_CMD_SET_STREAM ? (f->argument < 1 || f->argument > 3) : f->argument != 0) return -1;
        return 0;
    }
    if (b[0] == TW_TYPE_RAW_SAMPLES) {
        if (n < 28 || b[1] != TW_UNIT_ADC_COUNTS || b[3] != 0 || get_u16(b + 22) != 0) return -1;
        f->n_channels = b[2];
        f->seq = get_u32(b + 4);
        f->device_time_us = get_u64(b + 8);
        f->n_samples = get_u16(b + 20);
        size_t values = (size_t)f->n_samples * f->n_channels;
        if (values == 0 || values > TW_RX_MAX_VALUES || n != 28 + 4 * values) return -1;
        for (size_t i = 0; i < values; i++) f->samples[i] = (int32_t)get_u32(b + 24 + 4 * i);
        return 0;
    }
    return -1; /* state and counters frames travel device -> host only */
}

int tw_rx_byte(tw_rx_t *rx, uint8_t byte, tw_frame_t *out) {
    if (byte != 0) {
        if (rx->len < sizeof(rx->buf)) rx->buf[rx->len++] = byte;
        else rx->overflow = 1;
        return 0;
    }
    size_t n = rx->len;
    uint8_t over = rx->overflow;
    rx->len = 0;
    rx->overflow = 0;
    if (n == 0) return 0; /* idle delimiter */
    if (over) { rx->bad_frames++; return 0; }
    long m = cobs_decode_inplace(rx->buf, n);
    if (m < 0) { rx->bad_frames++; return 0; }
    int r = parse(rx->buf, (size_t)m, out);
    if (r == -2) { rx->crc_errors++; return 0; }
    if (r < 0) { rx->bad_frames++; return 0; }
    rx->frames_ok++;
    return 1;
}
