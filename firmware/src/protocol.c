/* The rig's serial protocol, version 2: CRC, frame encoder, decoder. */
#include "protocol.h"

#include <string.h>

/* Little-endian helpers (the wire order, whatever the CPU's). */
static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    put_u16(p, (uint16_t)v);
    put_u16(p + 2, (uint16_t)(v >> 16));
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p)
{
    return get_u16(p) | ((uint32_t)get_u16(p + 2) << 16);
}

#if defined(__GNUC__)
#define ALWAYS_INLINE __attribute__((always_inline))
#else
#define ALWAYS_INLINE
#endif

static inline ALWAYS_INLINE uint16_t crc_step(uint16_t crc, uint8_t byte)
{
    /* Byte-wise form of the 0x1021 division, no table and no bit loop:
     *   x = (crc >> 8) ^ byte; x ^= x >> 4;
     *   crc = (crc << 8) ^ (x << 12) ^ (x << 5) ^ x
     * written with 8-bit halves, so the AVR needs no multi-bit 16-bit shifts
     * (~25 cycles a byte instead of ~100). */
    uint8_t x = (uint8_t)((crc >> 8) ^ byte);
    uint8_t hi, lo;
    x ^= (uint8_t)(x >> 4);
    hi = (uint8_t)((uint8_t)crc ^ (uint8_t)(x << 4) ^ (uint8_t)(x >> 3));
    lo = (uint8_t)((uint8_t)(x << 5) ^ x);
    return (uint16_t)(((uint16_t)hi << 8) | lo);
}

uint16_t proto_crc16_update(uint16_t crc, uint8_t byte)
{
    return crc_step(crc, byte);
}

uint16_t proto_crc16(const uint8_t *data, uint8_t len)
{
    uint16_t crc = 0xFFFFu;
    while (len--)
        crc = crc_step(crc, *data++);
    return crc;
}

uint8_t proto_encode_ver(uint8_t *out, uint8_t ver, uint8_t type,
                         const uint8_t *payload, uint8_t len)
{
    uint16_t crc;
    if (len > PROTO_MAX_PAYLOAD)
        return 0;
    out[0] = PROTO_SYNC0;
    out[1] = PROTO_SYNC1;
    out[2] = ver;
    out[3] = type;
    out[4] = len;
    if (len)
        memcpy(out + PROTO_HEADER_LEN, payload, len);
    /* The CRC covers VER, TYPE, LEN, PAYLOAD: everything after the sync. */
    crc = proto_crc16(out + 2, (uint8_t)(3u + len));
    put_u16(out + PROTO_HEADER_LEN + len, crc);
    return (uint8_t)(PROTO_HEADER_LEN + len + 2u);
}

uint8_t proto_encode(uint8_t *out, uint8_t type, const uint8_t *payload,
                     uint8_t len)
{
    return proto_encode_ver(out, PROTO_VERSION, type, payload, len);
}

uint8_t proto_encode_set_voltage(uint8_t *out, uint16_t seq, int16_t mv)
{
    uint8_t p[PROTO_LEN_SET_VOLTAGE];
    put_u16(p, seq);
    put_u16(p + 2, (uint16_t)mv);
    return proto_encode(out, PROTO_SET_VOLTAGE, p, sizeof p);
}

uint8_t proto_encode_heartbeat(uint8_t *out, uint16_t seq)
{
    uint8_t p[PROTO_LEN_HEARTBEAT];
    put_u16(p, seq);
    return proto_encode(out, PROTO_HEARTBEAT, p, sizeof p);
}

uint8_t proto_encode_get_info(uint8_t *out)
{
    return proto_encode(out, PROTO_GET_INFO, 0, 0);
}

uint8_t proto_encode_clear_faults(uint8_t *out, uint16_t seq, uint8_t flags)
{
    uint8_t p[PROTO_LEN_CLEAR_FAULTS];
    put_u16(p, seq);
    p[2] = flags;
    return proto_encode(out, PROTO_CLEAR_FAULTS, p, sizeof p);
}

/* The calibration's 20 bytes as SET_CALIBRATION and the EEPROM block carry
 * them (board_id, dac_fs_mv, dac_offset_mv, current_na_per_count,
 * laser_min_um, laser_span_um). */
static void put_cal(uint8_t *p, const proto_cal_t *c)
{
    put_u32(p + 0, c->board_id);
    put_u16(p + 4, c->dac_fs_mv);
    put_u16(p + 6, (uint16_t)c->dac_offset_mv);
    put_u32(p + 8, c->current_na_per_count);
    put_u32(p + 12, (uint32_t)c->laser_min_um);
    put_u32(p + 16, c->laser_span_um);
}

static void get_cal(const uint8_t *p, proto_cal_t *c)
{
    c->board_id = get_u32(p + 0);
    c->dac_fs_mv = get_u16(p + 4);
    c->dac_offset_mv = (int16_t)get_u16(p + 6);
    c->current_na_per_count = get_u32(p + 8);
    c->laser_min_um = (int32_t)get_u32(p + 12);
    c->laser_span_um = get_u32(p + 16);
}

uint8_t proto_encode_set_calibration(uint8_t *out, uint16_t seq,
                                     const proto_cal_t *cal)
{
    uint8_t p[PROTO_LEN_SET_CALIBRATION];
    put_u16(p, seq);
    put_cal(p + 2, cal);
    return proto_encode(out, PROTO_SET_CALIBRATION, p, sizeof p);
}

uint8_t proto_encode_telemetry(uint8_t *out, const proto_telemetry_t *t)
{
    uint8_t p[PROTO_LEN_TELEMETRY];
    put_u16(p + 0, t->seq);
    put_u32(p + 2, t->t_us);
    put_u16(p + 6, t->ack);
    put_u16(p + 8, (uint16_t)t->commanded_mv);
    put_u16(p + 10, (uint16_t)t->applied_mv);
    put_u16(p + 12, (uint16_t)t->measured_mv);
    put_u32(p + 14, (uint32_t)t->current_ua);
    put_u16(p + 18, t->laser_adc);
    put_u16(p + 20, t->dac_code);
    put_u16(p + 22, t->faults);
    p[24] = t->rx_errors;
    return proto_encode(out, PROTO_TELEMETRY, p, sizeof p);
}

uint8_t proto_encode_info(uint8_t *out, const proto_info_t *info)
{
    uint8_t p[PROTO_LEN_INFO];
    p[0] = info->fw_major;
    p[1] = info->fw_minor;
    put_u32(p + 2, info->board_id);
    p[6] = info->reset_cause;
    p[7] = info->cal_state;
    put_u16(p + 8, info->rating_mv);
    put_u16(p + 10, info->hard_limit_mv);
    put_u16(p + 12, info->watchdog_ms);
    p[14] = info->hw_watchdog_ms;
    put_u16(p + 15, info->telemetry_hz);
    p[17] = info->dac_bits;
    p[18] = info->adc_bits;
    put_u16(p + 19, info->laser_full_scale);
    put_u16(p + 21, info->overcurrent_ma);
    put_u16(p + 23, info->avcc_mv);
    return proto_encode(out, PROTO_INFO, p, sizeof p);
}

uint8_t proto_encode_calibration(uint8_t *out, const proto_calibration_t *c)
{
    uint8_t p[PROTO_LEN_CALIBRATION];
    p[0] = c->cal_state;
    put_u16(p + 1, c->dac_fs_mv);
    put_u16(p + 3, (uint16_t)c->dac_offset_mv);
    put_u32(p + 5, c->current_na_per_count);
    put_u32(p + 9, (uint32_t)c->laser_min_um);
    put_u32(p + 13, c->laser_span_um);
    put_u16(p + 17, c->current_zero_counts);
    put_u16(p + 19, c->readback_zero_counts);
    return proto_encode(out, PROTO_CALIBRATION, p, sizeof p);
}

uint8_t proto_encode_error(uint8_t *out, uint8_t code, uint8_t detail)
{
    uint8_t p[PROTO_LEN_ERROR];
    p[0] = code;
    p[1] = detail;
    return proto_encode(out, PROTO_ERROR, p, sizeof p);
}

/* Version 2's payload length for a type, 0xFF for a type it does not have. */
static uint8_t v2_len(uint8_t type)
{
    switch (type) {
    case PROTO_SET_VOLTAGE: return PROTO_LEN_SET_VOLTAGE;
    case PROTO_HEARTBEAT: return PROTO_LEN_HEARTBEAT;
    case PROTO_GET_INFO: return PROTO_LEN_GET_INFO;
    case PROTO_CLEAR_FAULTS: return PROTO_LEN_CLEAR_FAULTS;
    case PROTO_SET_CALIBRATION: return PROTO_LEN_SET_CALIBRATION;
    case PROTO_TELEMETRY: return PROTO_LEN_TELEMETRY;
    case PROTO_INFO: return PROTO_LEN_INFO;
    case PROTO_CALIBRATION: return PROTO_LEN_CALIBRATION;
    case PROTO_ERROR: return PROTO_LEN_ERROR;
    default: return 0xFFu;
    }
}

/* Version 1's types and lengths (0x01-0x04, 0x81, 0x82, 0x8F: 4, 2, 0, 2,
 * 20, 12, 2), so that a version-1 peer's frames are found and answered
 * ERROR(VERSION, 1). 0xFF: not a version-1 type. */
static uint8_t v1_len(uint8_t type)
{
    switch (type) {
    case 0x01: return 4;
    case 0x02: return 2;
    case 0x03: return 0;
    case 0x04: return 2;
    case 0x81: return 20;
    case 0x82: return 12;
    case 0x8F: return 2;
    default: return 0xFFu;
    }
}

uint8_t proto_header_is_candidate(uint8_t ver, uint8_t type, uint8_t len)
{
    uint8_t want;
    if (len > PROTO_MAX_PAYLOAD)
        return 0;
    if (ver == PROTO_VERSION) {
        want = v2_len(type);
        return want == 0xFFu || want == len;
    }
    if (ver == 1) {
        want = v1_len(type);
        return want != 0xFFu && want == len;
    }
    return ver >= 3 && ver <= 15;
}

uint8_t proto_parse_cmd(const proto_frame_t *f, proto_cmd_t *cmd,
                        uint8_t *detail)
{
    uint8_t want;
    /* A frame of another version is not interpreted at all. */
    if (f->ver != PROTO_VERSION) {
        *detail = f->ver;
        return PROTO_ERR_VERSION;
    }
    switch (f->type) {
    case PROTO_SET_VOLTAGE:
    case PROTO_HEARTBEAT:
    case PROTO_GET_INFO:
    case PROTO_CLEAR_FAULTS:
    case PROTO_SET_CALIBRATION:
        want = v2_len(f->type);
        break;
    default: /* including the drive's own messages */
        *detail = f->type;
        return PROTO_ERR_UNKNOWN_TYPE;
    }
    /* The decoder never yields a known type with another length (the
     * header check rejects it); a frame built by other means might. */
    if (f->len != want) {
        *detail = f->type;
        return PROTO_ERR_BAD_LENGTH;
    }
    cmd->type = f->type;
    cmd->seq = f->len >= 2 ? get_u16(f->payload) : 0;
    cmd->mv = f->type == PROTO_SET_VOLTAGE ? (int16_t)get_u16(f->payload + 2)
                                            : 0;
    cmd->flags = f->type == PROTO_CLEAR_FAULTS ? f->payload[2] : 0;
    if (f->type == PROTO_SET_CALIBRATION)
        get_cal(f->payload + 2, &cmd->cal);
    return 0;
}

uint8_t proto_parse_telemetry(const proto_frame_t *f, proto_telemetry_t *t)
{
    const uint8_t *p = f->payload;
    if (f->ver != PROTO_VERSION || f->type != PROTO_TELEMETRY ||
        f->len != PROTO_LEN_TELEMETRY)
        return 1;
    t->seq = get_u16(p + 0);
    t->t_us = get_u32(p + 2);
    t->ack = get_u16(p + 6);
    t->commanded_mv = (int16_t)get_u16(p + 8);
    t->applied_mv = (int16_t)get_u16(p + 10);
    t->measured_mv = (int16_t)get_u16(p + 12);
    t->current_ua = (int32_t)get_u32(p + 14);
    t->laser_adc = get_u16(p + 18);
    t->dac_code = get_u16(p + 20);
    t->faults = get_u16(p + 22);
    t->rx_errors = p[24];
    return 0;
}

uint8_t proto_parse_info(const proto_frame_t *f, proto_info_t *info)
{
    const uint8_t *p = f->payload;
    if (f->ver != PROTO_VERSION || f->type != PROTO_INFO ||
        f->len != PROTO_LEN_INFO)
        return 1;
    info->fw_major = p[0];
    info->fw_minor = p[1];
    info->board_id = get_u32(p + 2);
    info->reset_cause = p[6];
    info->cal_state = p[7];
    info->rating_mv = get_u16(p + 8);
    info->hard_limit_mv = get_u16(p + 10);
    info->watchdog_ms = get_u16(p + 12);
    info->hw_watchdog_ms = p[14];
    info->telemetry_hz = get_u16(p + 15);
    info->dac_bits = p[17];
    info->adc_bits = p[18];
    info->laser_full_scale = get_u16(p + 19);
    info->overcurrent_ma = get_u16(p + 21);
    info->avcc_mv = get_u16(p + 23);
    return 0;
}

uint8_t proto_parse_calibration(const proto_frame_t *f,
                                proto_calibration_t *c)
{
    const uint8_t *p = f->payload;
    if (f->ver != PROTO_VERSION || f->type != PROTO_CALIBRATION ||
        f->len != PROTO_LEN_CALIBRATION)
        return 1;
    c->cal_state = p[0];
    c->dac_fs_mv = get_u16(p + 1);
    c->dac_offset_mv = (int16_t)get_u16(p + 3);
    c->current_na_per_count = get_u32(p + 5);
    c->laser_min_um = (int32_t)get_u32(p + 9);
    c->laser_span_um = get_u32(p + 13);
    c->current_zero_counts = get_u16(p + 17);
    c->readback_zero_counts = get_u16(p + 19);
    return 0;
}

void proto_decoder_init(proto_decoder_t *d)
{
    memset(d, 0, sizeof *d);
}

static void sat_inc(uint16_t *c)
{
    if (*c != 0xFFFFu)
        (*c)++;
}

/*
 * One pass over the buffer from its start: s is the next candidate start.
 * Dropping a byte is s++; what is left is moved down once at the end, so a
 * pass costs one copy of the buffer however many bytes it drops. Stops at
 * an incomplete candidate (or sync prefix), unless idle: then that first
 * byte is dropped too and the pass goes on, until the buffer is empty.
 */
static void scan(proto_decoder_t *d, proto_frame_cb cb, void *ctx,
                 uint8_t idle)
{
    uint8_t s = 0;
    while (s < d->n) {
        const uint8_t *p = d->buf + s;
        uint8_t avail = (uint8_t)(d->n - s);
        uint8_t len, total;
        if (p[0] != PROTO_SYNC0)
            goto drop;
        if (avail < 2)
            goto incomplete;
        if (p[1] != PROTO_SYNC1)
            goto drop;
        if (avail < PROTO_HEADER_LEN)
            goto incomplete;
        len = p[4];
        if (!proto_header_is_candidate(p[2], p[3], len))
            goto reject;
        total = (uint8_t)(PROTO_HEADER_LEN + len + 2u);
        if (avail < total)
            goto incomplete;
        {
            uint16_t want = proto_crc16(p + 2, (uint8_t)(3u + len));
            uint16_t got = get_u16(p + PROTO_HEADER_LEN + len);
            if (want != got)
                goto reject;
        }
        {
            proto_frame_t f;
            f.ver = p[2];
            f.type = p[3];
            f.len = len;
            memcpy(f.payload, p + PROTO_HEADER_LEN, len);
            s = (uint8_t)(s + total);
            if (cb)
                cb(&f, ctx);
        }
        continue;
    incomplete:
        if (!idle)
            break;
        /* At idle an incomplete candidate is a false one (its header was
         * complete: a bad frame), a lone sync prefix is garbage. */
        if (avail >= PROTO_HEADER_LEN)
            sat_inc(&d->bad_frames);
        goto drop;
    reject:
        sat_inc(&d->bad_frames);
    drop:
        sat_inc(&d->garbage);
        s++;
    }
    if (s) {
        d->n = (uint8_t)(d->n - s);
        memmove(d->buf, d->buf + s, d->n);
    }
}

void proto_decoder_push(proto_decoder_t *d, uint8_t byte, proto_frame_cb cb,
                        void *ctx)
{
    /* n < PROTO_MAX_FRAME always holds between calls: a pass only stops
     * while the buffer is a strict prefix of a frame (at most 38 bytes), so
     * this store cannot overflow. */
    d->buf[d->n++] = byte;
    scan(d, cb, ctx, 0);
}

void proto_decoder_idle(proto_decoder_t *d, proto_frame_cb cb, void *ctx)
{
    scan(d, cb, ctx, 1);
}
