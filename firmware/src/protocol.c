/* The rig's serial protocol, version 1: CRC, frame encoder, decoder. */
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

uint16_t proto_crc16_update(uint16_t crc, uint8_t byte)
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

uint16_t proto_crc16(const uint8_t *data, uint8_t len)
{
    uint16_t crc = 0xFFFFu;
    while (len--)
        crc = proto_crc16_update(crc, *data++);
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

uint8_t proto_encode_clear_faults(uint8_t *out, uint16_t seq)
{
    uint8_t p[PROTO_LEN_CLEAR_FAULTS];
    put_u16(p, seq);
    return proto_encode(out, PROTO_CLEAR_FAULTS, p, sizeof p);
}

uint8_t proto_encode_telemetry(uint8_t *out, const proto_telemetry_t *t)
{
    uint8_t p[PROTO_LEN_TELEMETRY];
    put_u16(p + 0, t->seq);
    put_u32(p + 2, t->t_us);
    put_u16(p + 6, t->ack);
    put_u16(p + 8, (uint16_t)t->commanded_mv);
    put_u16(p + 10, (uint16_t)t->applied_mv);
    put_u32(p + 12, (uint32_t)t->current_ua);
    put_u16(p + 16, t->laser_adc);
    p[18] = t->faults;
    p[19] = t->rx_errors;
    return proto_encode(out, PROTO_TELEMETRY, p, sizeof p);
}

uint8_t proto_encode_info(uint8_t *out, const proto_info_t *info)
{
    uint8_t p[PROTO_LEN_INFO];
    p[0] = info->fw_major;
    p[1] = info->fw_minor;
    put_u16(p + 2, info->hard_limit_mv);
    put_u16(p + 4, info->watchdog_ms);
    put_u16(p + 6, info->telemetry_hz);
    p[8] = info->dac_bits;
    p[9] = info->adc_bits;
    put_u16(p + 10, info->laser_full_scale);
    return proto_encode(out, PROTO_INFO, p, sizeof p);
}

uint8_t proto_encode_error(uint8_t *out, uint8_t code, uint8_t detail)
{
    uint8_t p[PROTO_LEN_ERROR];
    p[0] = code;
    p[1] = detail;
    return proto_encode(out, PROTO_ERROR, p, sizeof p);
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
    case PROTO_SET_VOLTAGE: want = PROTO_LEN_SET_VOLTAGE; break;
    case PROTO_HEARTBEAT: want = PROTO_LEN_HEARTBEAT; break;
    case PROTO_GET_INFO: want = PROTO_LEN_GET_INFO; break;
    case PROTO_CLEAR_FAULTS: want = PROTO_LEN_CLEAR_FAULTS; break;
    default:
        *detail = f->type;
        return PROTO_ERR_UNKNOWN_TYPE;
    }
    if (f->len != want) {
        *detail = f->type;
        return PROTO_ERR_BAD_LENGTH;
    }
    cmd->type = f->type;
    cmd->seq = f->len >= 2 ? get_u16(f->payload) : 0;
    cmd->mv = f->type == PROTO_SET_VOLTAGE ? (int16_t)get_u16(f->payload + 2)
                                            : 0;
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
    t->current_ua = (int32_t)get_u32(p + 12);
    t->laser_adc = get_u16(p + 16);
    t->faults = p[18];
    t->rx_errors = p[19];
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
    info->hard_limit_mv = get_u16(p + 2);
    info->watchdog_ms = get_u16(p + 4);
    info->telemetry_hz = get_u16(p + 6);
    info->dac_bits = p[8];
    info->adc_bits = p[9];
    info->laser_full_scale = get_u16(p + 10);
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

/* Drops buf[0] and shifts the rest down: the next candidate start. */
static void drop_first(proto_decoder_t *d)
{
    d->n--;
    memmove(d->buf, d->buf + 1, d->n);
    sat_inc(&d->garbage);
}

void proto_decoder_push(proto_decoder_t *d, uint8_t byte, proto_frame_cb cb,
                        void *ctx)
{
    /* n < PROTO_MAX_FRAME always holds between calls: the loop below only
     * returns while the buffer is a strict prefix of a frame (at most 38
     * bytes), so this store cannot overflow. */
    d->buf[d->n++] = byte;

    /* Rescan the buffer until it is a (possibly incomplete) frame prefix. */
    while (d->n) {
        uint8_t len, total;
        if (d->buf[0] != PROTO_SYNC0) {
            drop_first(d);
            continue;
        }
        if (d->n < 2)
            return;
        if (d->buf[1] != PROTO_SYNC1) {
            drop_first(d);
            continue;
        }
        if (d->n < PROTO_HEADER_LEN)
            return;
        len = d->buf[4];
        if (len > PROTO_MAX_PAYLOAD) {
            sat_inc(&d->bad_frames);
            drop_first(d);
            continue;
        }
        total = (uint8_t)(PROTO_HEADER_LEN + len + 2u);
        if (d->n < total)
            return;
        {
            uint16_t want = proto_crc16(d->buf + 2, (uint8_t)(3u + len));
            uint16_t got = get_u16(d->buf + PROTO_HEADER_LEN + len);
            if (want != got) {
                sat_inc(&d->bad_frames);
                drop_first(d);
                continue;
            }
        }
        {
            proto_frame_t f;
            f.ver = d->buf[2];
            f.type = d->buf[3];
            f.len = len;
            memcpy(f.payload, d->buf + PROTO_HEADER_LEN, len);
            /* Consume the frame, keep what follows it (only possible after
             * a rescan: a rejected candidate can hold a whole real frame
             * and the start of the next one). */
            d->n = (uint8_t)(d->n - total);
            memmove(d->buf, d->buf + total, d->n);
            if (cb)
                cb(&f, ctx);
        }
    }
}
