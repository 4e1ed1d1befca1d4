/*
 * Host-side test of firmware/src/protocol.c against docs/rig-protocol.md
 * (version 2): the spec's byte vectors, the CRC check value, the header
 * check before waiting, the decoder's resync and idle rules, and round trips
 * of every message type. Exits non-zero on any failure.
 */
#include <stdio.h>
#include <string.h>

#include "protocol.h"

/*
 * The same file also builds for the ATmega328P (make test-avr) and runs
 * under simavr: output goes to UART0, and a failure is reported by its line
 * number only (the checks' texts would not fit in the 32 KB of flash; the
 * host build prints them).
 */
#ifdef __AVR__
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
static int uart_putchar(char c, FILE *f)
{
    (void)f;
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = (uint8_t)c;
    return 0;
}
static FILE uart_out = FDEV_SETUP_STREAM(uart_putchar, NULL, _FDEV_SETUP_WRITE);
#define REPORT(line, text) printf_P(PSTR("vectors.c:%d: FAILED\n"), line)
#define SAY(...) printf(__VA_ARGS__)
#else
#define REPORT(line, text) \
    fprintf(stderr, "%s:%d: FAILED: %s\n", __FILE__, line, text)
#define SAY(...) printf(__VA_ARGS__)
#endif

static int failures, checks;

#define CHECK(cond)                                                        \
    do {                                                                   \
        checks++;                                                          \
        if (!(cond)) {                                                     \
            failures++;                                                    \
            REPORT(__LINE__, #cond);                                       \
        }                                                                  \
    } while (0)

/* Collects what the decoder yields. */
#define MAX_FRAMES 16
static proto_frame_t got[MAX_FRAMES];
static int ngot;

static void collect(const proto_frame_t *f, void *ctx)
{
    (void)ctx;
    if (ngot < MAX_FRAMES)
        got[ngot] = *f;
    ngot++;
}

static void feed(proto_decoder_t *d, const uint8_t *p, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++)
        proto_decoder_push(d, p[i], collect, 0);
}

static void idle(proto_decoder_t *d)
{
    proto_decoder_idle(d, collect, 0);
}

static void reset(proto_decoder_t *d)
{
    proto_decoder_init(d);
    ngot = 0;
}

/* The textbook bit-at-a-time CRC-16/CCITT-FALSE, to check the fast one. */
static uint16_t crc_bitwise(const uint8_t *p, unsigned n)
{
    uint16_t crc = 0xFFFF;
    unsigned i, b;
    for (i = 0; i < n; i++) {
        crc ^= (uint16_t)(p[i] << 8);
        for (b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021)
                                 : (uint16_t)(crc << 1);
    }
    return crc;
}

static void test_crc(void)
{
    const uint8_t ascii[] = "123456789";
    uint8_t buf[40];
    unsigned i, bad = 0;
    uint32_t seed = 7;
    CHECK(proto_crc16(ascii, 9) == 0x29B1);
    CHECK(proto_crc16(ascii, 0) == 0xFFFF);
    for (i = 0; i < 256; i++) {
        buf[0] = (uint8_t)i;
        bad += proto_crc16(buf, 1) != crc_bitwise(buf, 1);
    }
    for (i = 0; i < 200; i++) {
        unsigned j, n = i % sizeof buf;
        for (j = 0; j < n; j++)
            buf[j] = (uint8_t)((seed = seed * 1103515245u + 12345u) >> 16);
        bad += proto_crc16(buf, (uint8_t)n) != crc_bitwise(buf, n);
    }
    CHECK(bad == 0);
}

/* The spec's vectors (docs/rig-protocol.md, "Test vectors"). */
static const uint8_t vec_set_voltage[] = {0xA5, 0x5A, 0x02, 0x01, 0x04, 0x01,
                                          0x00, 0xDC, 0x05, 0xD0, 0x2B};
static const uint8_t vec_heartbeat[] = {0xA5, 0x5A, 0x02, 0x02, 0x02,
                                        0x34, 0x12, 0xA5, 0x2D};
static const uint8_t vec_get_info[] = {0xA5, 0x5A, 0x02, 0x03,
                                       0x00, 0xAF, 0xF7};
static const uint8_t vec_clear_faults[] = {0xA5, 0x5A, 0x02, 0x04, 0x03,
                                           0x07, 0x00, 0x01, 0x3B, 0x02};
static const uint8_t vec_v1_heartbeat[] = {0xA5, 0x5A, 0x01, 0x02, 0x02,
                                           0x34, 0x12, 0x77, 0xC3};

static void test_vectors(void)
{
    uint8_t out[PROTO_MAX_FRAME];
    uint8_t n;

    n = proto_encode_set_voltage(out, 1, 1500);
    CHECK(n == sizeof vec_set_voltage && !memcmp(out, vec_set_voltage, n));
    n = proto_encode_heartbeat(out, 0x1234);
    CHECK(n == sizeof vec_heartbeat && !memcmp(out, vec_heartbeat, n));
    n = proto_encode_get_info(out);
    CHECK(n == sizeof vec_get_info && !memcmp(out, vec_get_info, n));
    n = proto_encode_clear_faults(out, 7, PROTO_CLEAR_ACCEPT_DEFAULTS);
    CHECK(n == sizeof vec_clear_faults && !memcmp(out, vec_clear_faults, n));
    {
        static const uint8_t seq[2] = {0x34, 0x12};
        n = proto_encode_ver(out, 1, PROTO_HEARTBEAT, seq, 2);
        CHECK(n == sizeof vec_v1_heartbeat &&
              !memcmp(out, vec_v1_heartbeat, n));
    }

    /* And they decode back to the same commands, at once (no idle). */
    {
        proto_decoder_t d;
        proto_cmd_t c;
        uint8_t detail = 0;
        reset(&d);
        feed(&d, vec_set_voltage, sizeof vec_set_voltage);
        feed(&d, vec_heartbeat, sizeof vec_heartbeat);
        feed(&d, vec_get_info, sizeof vec_get_info);
        feed(&d, vec_clear_faults, sizeof vec_clear_faults);
        feed(&d, vec_v1_heartbeat, sizeof vec_v1_heartbeat);
        CHECK(ngot == 5);
        CHECK(d.n == 0 && d.garbage == 0 && d.bad_frames == 0);
        CHECK(proto_parse_cmd(&got[0], &c, &detail) == 0);
        CHECK(c.type == PROTO_SET_VOLTAGE && c.seq == 1 && c.mv == 1500);
        CHECK(proto_parse_cmd(&got[1], &c, &detail) == 0);
        CHECK(c.type == PROTO_HEARTBEAT && c.seq == 0x1234);
        CHECK(proto_parse_cmd(&got[2], &c, &detail) == 0);
        CHECK(c.type == PROTO_GET_INFO);
        CHECK(proto_parse_cmd(&got[3], &c, &detail) == 0);
        CHECK(c.type == PROTO_CLEAR_FAULTS && c.seq == 7 &&
              c.flags == PROTO_CLEAR_ACCEPT_DEFAULTS);
        /* A version-1 frame is a frame (the CRC holds), not interpreted. */
        CHECK(got[4].ver == 1 && got[4].type == PROTO_HEARTBEAT &&
              got[4].len == 2);
        CHECK(proto_parse_cmd(&got[4], &c, &detail) == PROTO_ERR_VERSION);
        CHECK(detail == 1);
    }
}

/* The spec's table of which headers are frame starts. */
static void test_header_check(void)
{
    proto_decoder_t d;
    uint8_t fr[PROTO_MAX_FRAME], n;

    /* version 2, known types: exactly their lengths */
    CHECK(proto_header_is_candidate(2, PROTO_SET_VOLTAGE, 4));
    CHECK(!proto_header_is_candidate(2, PROTO_SET_VOLTAGE, 8));
    CHECK(!proto_header_is_candidate(2, PROTO_SET_VOLTAGE, 2));
    CHECK(proto_header_is_candidate(2, PROTO_HEARTBEAT, 2));
    CHECK(proto_header_is_candidate(2, PROTO_GET_INFO, 0));
    CHECK(!proto_header_is_candidate(2, PROTO_GET_INFO, 1));
    CHECK(proto_header_is_candidate(2, PROTO_CLEAR_FAULTS, 3));
    CHECK(!proto_header_is_candidate(2, PROTO_CLEAR_FAULTS, 2));
    CHECK(proto_header_is_candidate(2, PROTO_SET_CALIBRATION, 22));
    CHECK(proto_header_is_candidate(2, PROTO_TELEMETRY, 25));
    CHECK(!proto_header_is_candidate(2, PROTO_TELEMETRY, 20));
    CHECK(proto_header_is_candidate(2, PROTO_INFO, 25));
    CHECK(proto_header_is_candidate(2, PROTO_CALIBRATION, 21));
    CHECK(proto_header_is_candidate(2, PROTO_ERROR, 2));
    CHECK(!proto_header_is_candidate(2, PROTO_ERROR, 3));
    /* version 2, other types: any length up to 32 */
    CHECK(proto_header_is_candidate(2, 0x55, 0));
    CHECK(proto_header_is_candidate(2, 0x55, 32));
    CHECK(!proto_header_is_candidate(2, 0x55, 33));
    CHECK(!proto_header_is_candidate(2, 0x55, 255));
    /* version 1: its own types with their version-1 lengths only */
    CHECK(proto_header_is_candidate(1, 0x01, 4));
    CHECK(proto_header_is_candidate(1, 0x02, 2));
    CHECK(proto_header_is_candidate(1, 0x03, 0));
    CHECK(proto_header_is_candidate(1, 0x04, 2));
    CHECK(!proto_header_is_candidate(1, 0x04, 3));
    CHECK(proto_header_is_candidate(1, 0x81, 20));
    CHECK(!proto_header_is_candidate(1, 0x81, 25));
    CHECK(proto_header_is_candidate(1, 0x82, 12));
    CHECK(proto_header_is_candidate(1, 0x8F, 2));
    CHECK(!proto_header_is_candidate(1, 0x05, 22));
    CHECK(!proto_header_is_candidate(1, 0x83, 21));
    CHECK(!proto_header_is_candidate(1, 0x55, 0));
    /* versions 3..15: any type, LEN <= 32 */
    CHECK(proto_header_is_candidate(3, 0x01, 32));
    CHECK(proto_header_is_candidate(15, 0x77, 0));
    CHECK(!proto_header_is_candidate(15, 0x77, 33));
    /* version 0 and above 15: never */
    CHECK(!proto_header_is_candidate(0, 0x00, 8));
    CHECK(!proto_header_is_candidate(0, 0x02, 2));
    CHECK(!proto_header_is_candidate(16, 0x02, 2));
    CHECK(!proto_header_is_candidate(0xA5, 0x02, 2));

    /* A false header A5 5A 00 00 08 and then a real HEARTBEAT: VER 0 is no
     * frame start, so the heartbeat comes out at once, without an idle. */
    {
        static const uint8_t false_hdr[] = {0xA5, 0x5A, 0x00, 0x00, 0x08};
        reset(&d);
        feed(&d, false_hdr, sizeof false_hdr);
        CHECK(d.n == 0 && d.bad_frames == 1);
        n = proto_encode_heartbeat(fr, 0x4242);
        feed(&d, fr, n);
        CHECK(ngot == 1 && got[0].type == PROTO_HEARTBEAT &&
              got[0].payload[0] == 0x42);
        CHECK(d.n == 0);
    }
    /* The same with the false header's bytes and the frame in one stream
     * whose false LEN (8) would have swallowed the heartbeat's start. */
    {
        static const uint8_t false_hdr[] = {0xA5, 0x5A, 0x00, 0x00, 0x08};
        reset(&d);
        n = proto_encode_heartbeat(fr, 0x0101);
        feed(&d, false_hdr, sizeof false_hdr);
        feed(&d, fr, n);
        feed(&d, fr, n);
        CHECK(ngot == 2 && d.n == 0);
    }
    /* A version-2 SET_VOLTAGE header with LEN 8 is not a candidate. */
    {
        static const uint8_t bad_len[] = {0xA5, 0x5A, 0x02, 0x01, 0x08};
        reset(&d);
        feed(&d, bad_len, sizeof bad_len);
        CHECK(d.n == 0 && d.bad_frames == 1 && d.garbage == 5);
        n = proto_encode_set_voltage(fr, 9, -700);
        feed(&d, fr, n);
        CHECK(ngot == 1 && got[0].type == PROTO_SET_VOLTAGE);
    }
    /* LEN above 32 is no frame start either. */
    {
        static const uint8_t big[] = {0xA5, 0x5A, 0x02, 0x55, 33};
        reset(&d);
        feed(&d, big, sizeof big);
        CHECK(d.n == 0 && d.bad_frames == 1);
    }
    /* A version-1 frame is a candidate and parses as version 1. */
    {
        proto_cmd_t c;
        uint8_t detail = 0;
        reset(&d);
        feed(&d, vec_v1_heartbeat, 5);
        CHECK(d.n == 5); /* held: a candidate, waiting for its payload */
        feed(&d, vec_v1_heartbeat + 5, sizeof vec_v1_heartbeat - 5);
        CHECK(ngot == 1 && got[0].ver == 1 && d.bad_frames == 0);
        CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_VERSION &&
              detail == 1);
    }
    /* A version-3 frame: a candidate, answered VERSION 3. */
    {
        proto_cmd_t c;
        uint8_t detail = 0;
        static const uint8_t pl[7] = {1, 2, 3, 4, 5, 6, 7};
        reset(&d);
        n = proto_encode_ver(fr, 3, 0x42, pl, sizeof pl);
        feed(&d, fr, n);
        CHECK(ngot == 1 && got[0].ver == 3);
        CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_VERSION &&
              detail == 3);
    }
}

/* The idle rule: what a false candidate holds is released at idle. */
static void test_idle(void)
{
    proto_decoder_t d;
    uint8_t fr[PROTO_MAX_FRAME], fr2[PROTO_MAX_FRAME], n, n2;

    /* A false v2 header A5 5A 02 81 19 (TELEMETRY, its right length 25) and
     * a real HEARTBEAT: held (the false candidate wants 32 bytes, 14 came),
     * then released by idle. */
    {
        static const uint8_t false_hdr[] = {0xA5, 0x5A, 0x02, 0x81, 0x19};
        reset(&d);
        feed(&d, false_hdr, sizeof false_hdr);
        n = proto_encode_heartbeat(fr, 0xBEEF);
        feed(&d, fr, n);
        CHECK(ngot == 0 && d.n == sizeof false_hdr + n);
        idle(&d);
        CHECK(ngot == 1 && got[0].type == PROTO_HEARTBEAT &&
              got[0].payload[0] == 0xEF && got[0].payload[1] == 0xBE);
        CHECK(d.n == 0 && d.bad_frames == 1);
        /* Idle with nothing held does nothing. */
        idle(&d);
        CHECK(ngot == 1 && d.n == 0);
    }
    /* Several frames held behind one false header, and the start of a frame
     * cut short: idle yields the complete ones, drops the rest. */
    {
        static const uint8_t false_hdr[] = {0xA5, 0x5A, 0x02, 0x40, 32};
        reset(&d);
        feed(&d, false_hdr, sizeof false_hdr);
        n = proto_encode_get_info(fr);
        feed(&d, fr, n);
        n2 = proto_encode_set_voltage(fr2, 77, 1234);
        feed(&d, fr2, n2);
        n = proto_encode_clear_faults(fr, 78, 0);
        feed(&d, fr, 6); /* cut: 5 + 7 + 11 + 6 = 29 < 39 */
        CHECK(ngot == 0 && d.n == 29);
        idle(&d);
        CHECK(ngot == 2 && got[0].type == PROTO_GET_INFO &&
              got[1].type == PROTO_SET_VOLTAGE);
        CHECK(d.n == 0 && d.bad_frames == 2); /* the false one, the cut one */
        /* The decoder is clean afterwards. */
        n = proto_encode_heartbeat(fr, 5);
        feed(&d, fr, n);
        CHECK(ngot == 3 && got[2].type == PROTO_HEARTBEAT);
    }
    /* A lone sync byte or sync pair at idle is garbage, not a bad frame. */
    {
        static const uint8_t pre[] = {0xA5, 0x5A, 0x02};
        reset(&d);
        feed(&d, pre, sizeof pre);
        CHECK(d.n == 3);
        idle(&d);
        CHECK(d.n == 0 && d.bad_frames == 0 && d.garbage == 3);
    }
    /* Random garbage, false headers included, before each frame, with an
     * idle after each: every frame is found. */
    {
        uint32_t seed = 99;
        unsigned i, j, frames = 0;
        int held = 0;
        reset(&d);
        for (i = 0; i < 120; i++) {
            unsigned k = (unsigned)((seed = seed * 1103515245u + 12345u) >> 16);
            uint8_t g[12];
            for (j = 0; j < sizeof g; j++)
                g[j] = (uint8_t)((seed = seed * 1103515245u + 12345u) >> 16);
            if (k % 3 == 0) { /* a false v2 header of a known type */
                g[0] = 0xA5;
                g[1] = 0x5A;
                g[2] = 2;
                g[3] = PROTO_TELEMETRY;
                g[4] = PROTO_LEN_TELEMETRY;
            } else if (k % 3 == 1) { /* a false later version */
                g[0] = 0xA5;
                g[1] = 0x5A;
                g[2] = (uint8_t)(3 + k % 13);
                g[4] = (uint8_t)(k % 33);
            }
            feed(&d, g, 5 + k % 8);
            n = proto_encode_set_voltage(fr, (uint16_t)i, (int16_t)(i * 7));
            feed(&d, fr, n);
            frames++;
            if (ngot != (int)frames)
                held++;
            idle(&d);
        }
        CHECK(ngot == (int)frames);
        CHECK(held > 0); /* some were held, and released by idle */
        CHECK(d.n == 0);
    }
}

static void test_resync(void)
{
    proto_decoder_t d;
    uint8_t fr[PROTO_MAX_FRAME], fr2[PROTO_MAX_FRAME], buf[128];
    uint8_t n, n2;
    size_t k;

    /* Garbage (including lone sync bytes) before a frame. */
    {
        static const uint8_t junk[] = {0x00, 0xA5, 0x13, 0x5A, 0xA5,
                                       0xA5, 0xFF, 0x5A, 0x01};
        reset(&d);
        n = proto_encode_heartbeat(fr, 7);
        feed(&d, junk, sizeof junk);
        feed(&d, fr, n);
        CHECK(ngot == 1 && got[0].type == PROTO_HEARTBEAT);
        CHECK(d.garbage == sizeof junk);
        CHECK(d.bad_frames == 0);
    }

    /* A corrupted CRC: the frame is dropped, the next one is found. */
    {
        reset(&d);
        n = proto_encode_set_voltage(fr, 3, -1200);
        fr[n - 1] ^= 0x01;
        feed(&d, fr, n);
        CHECK(ngot == 0 && d.bad_frames == 1);
        n = proto_encode_set_voltage(fr, 4, 250);
        feed(&d, fr, n);
        CHECK(ngot == 1 && got[0].type == PROTO_SET_VOLTAGE);
    }

    /* A real frame that starts inside a rejected candidate is still found:
     * a false header (an unknown v2 type, 20 bytes) swallows a whole
     * GET_INFO and the start of a HEARTBEAT; its CRC fails once its bytes
     * are in, and the rescan finds all three real frames. */
    {
        static const uint8_t false_hdr[] = {0xA5, 0x5A, 0x02, 0x40, 20};
        reset(&d);
        k = 0;
        memcpy(buf + k, false_hdr, sizeof false_hdr);
        k += sizeof false_hdr;
        n = proto_encode_get_info(fr);
        memcpy(buf + k, fr, n);
        k += n;
        n2 = proto_encode_heartbeat(fr2, 0xBEEF);
        memcpy(buf + k, fr2, n2);
        k += n2;
        /* 5 + 7 + 9 = 21 < 27 bytes the false header wants: pad with the
         * first bytes of another frame so the false CRC is reached inside. */
        n = proto_encode_clear_faults(fr, 9, 0);
        memcpy(buf + k, fr, n);
        k += n;
        feed(&d, buf, k);
        CHECK(ngot == 3);
        CHECK(ngot >= 3 && got[0].type == PROTO_GET_INFO);
        CHECK(ngot >= 3 && got[1].type == PROTO_HEARTBEAT);
        CHECK(ngot >= 3 && got[2].type == PROTO_CLEAR_FAULTS);
        CHECK(d.bad_frames == 1);
    }

    /* A truncated frame followed by good ones: the good ones survive. */
    {
        reset(&d);
        n = proto_encode_set_voltage(fr, 5, 100);
        feed(&d, fr, 7); /* cut after 7 bytes */
        n2 = proto_encode_heartbeat(fr2, 6);
        feed(&d, fr2, n2);
        feed(&d, fr2, n2);
        feed(&d, fr2, n2);
        CHECK(ngot >= 1);
        CHECK(ngot >= 1 && got[ngot - 1].type == PROTO_HEARTBEAT);
    }

    /* Random-ish garbage in between many frames: every frame is found. */
    {
        uint32_t seed = 12345;
        unsigned i, frames = 0;
        reset(&d);
        for (i = 0; i < 200; i++) {
            uint8_t g = (uint8_t)((seed = seed * 1103515245u + 12345u) >> 16);
            /* a garbage byte that is never A5, so no false header is made */
            if (g == PROTO_SYNC0)
                g = 0;
            feed(&d, &g, 1);
            if (i % 10 == 0) {
                n = proto_encode_heartbeat(fr, (uint16_t)i);
                feed(&d, fr, n);
                frames++;
            }
        }
        CHECK(ngot == (int)frames);
        CHECK(d.bad_frames == 0);
    }
}

static void test_cmd_errors(void)
{
    proto_decoder_t d;
    proto_cmd_t c;
    proto_frame_t f;
    uint8_t fr[PROTO_MAX_FRAME], n, detail = 0;
    static const uint8_t four[4] = {1, 0, 2, 0};

    /* VER = 1 with a good CRC: delivered, answered ERROR(VERSION, 1). */
    reset(&d);
    n = proto_encode_ver(fr, 1, PROTO_SET_VOLTAGE, four, 4);
    feed(&d, fr, n);
    CHECK(ngot == 1 && d.bad_frames == 0);
    CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_VERSION);
    CHECK(detail == 1);

    /* Unknown type. */
    reset(&d);
    n = proto_encode(fr, 0x55, 0, 0);
    feed(&d, fr, n);
    CHECK(ngot == 1);
    CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_UNKNOWN_TYPE);
    CHECK(detail == 0x55);

    /* A device message sent to the device is an unknown command too. */
    reset(&d);
    n = proto_encode_error(fr, 1, 1);
    feed(&d, fr, n);
    CHECK(ngot == 1);
    CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_UNKNOWN_TYPE);
    CHECK(detail == PROTO_ERROR);

    /* A known type with a wrong length never leaves the decoder... */
    reset(&d);
    n = proto_encode(fr, PROTO_SET_VOLTAGE, four, 2);
    feed(&d, fr, n);
    CHECK(ngot == 0 && d.bad_frames == 1);
    /* ...and a frame built by other means is BAD_LENGTH. */
    f.ver = PROTO_VERSION;
    f.type = PROTO_CLEAR_FAULTS;
    f.len = 2;
    CHECK(proto_parse_cmd(&f, &c, &detail) == PROTO_ERR_BAD_LENGTH &&
          detail == PROTO_CLEAR_FAULTS);

    /* The encoder refuses an over-long payload. */
    {
        uint8_t big[33] = {0};
        CHECK(proto_encode(fr, PROTO_INFO, big, 33) == 0);
    }
}

/* Decodes exactly one frame from bytes. */
static int decode_one(const uint8_t *p, uint8_t n)
{
    proto_decoder_t d;
    reset(&d);
    feed(&d, p, n);
    return ngot == 1 && d.n == 0;
}

static void test_round_trips(void)
{
    uint8_t fr[PROTO_MAX_FRAME], n, detail;
    proto_cmd_t c;

    n = proto_encode_set_voltage(fr, 0xFFFF, -32768);
    CHECK(decode_one(fr, n) && proto_parse_cmd(&got[0], &c, &detail) == 0);
    CHECK(c.type == PROTO_SET_VOLTAGE && c.seq == 0xFFFF && c.mv == -32768);

    n = proto_encode_heartbeat(fr, 0);
    CHECK(decode_one(fr, n) && proto_parse_cmd(&got[0], &c, &detail) == 0);
    CHECK(c.type == PROTO_HEARTBEAT && c.seq == 0);

    n = proto_encode_get_info(fr);
    CHECK(decode_one(fr, n) && proto_parse_cmd(&got[0], &c, &detail) == 0);
    CHECK(c.type == PROTO_GET_INFO);

    n = proto_encode_clear_faults(fr, 0x8001, 0);
    CHECK(n == 5 + 3 + 2);
    CHECK(decode_one(fr, n) && proto_parse_cmd(&got[0], &c, &detail) == 0);
    CHECK(c.type == PROTO_CLEAR_FAULTS && c.seq == 0x8001 && c.flags == 0);

    {
        proto_cal_t a;
        a.board_id = 0xDEADBEEFu;
        a.dac_fs_mv = 2970;
        a.dac_offset_mv = -37;
        a.current_na_per_count = 1012345u;
        a.laser_min_um = -10000;
        a.laser_span_um = 200000u;
        n = proto_encode_set_calibration(fr, 0x0102, &a);
        CHECK(n == 5 + 22 + 2);
        CHECK(decode_one(fr, n) && proto_parse_cmd(&got[0], &c, &detail) == 0);
        CHECK(c.type == PROTO_SET_CALIBRATION && c.seq == 0x0102);
        CHECK(c.cal.board_id == a.board_id && c.cal.dac_fs_mv == 2970);
        CHECK(c.cal.dac_offset_mv == -37);
        CHECK(c.cal.current_na_per_count == 1012345u);
        CHECK(c.cal.laser_min_um == -10000 && c.cal.laser_span_um == 200000u);
        /* board_id's low byte right after seq */
        CHECK(fr[7] == 0xEF && fr[10] == 0xDE);
    }
    {
        proto_telemetry_t a, b;
        a.seq = 0xFEDC;
        a.t_us = 0x89ABCDEFu;
        a.ack = 42;
        a.commanded_mv = 3500;
        a.applied_mv = -2968;
        a.measured_mv = -2970;
        a.current_ua = -1249876;
        a.laser_adc = 4095;
        a.dac_code = 0x0FFF;
        a.faults = PROTO_FAULT_CLAMPED | PROTO_FAULT_RX_ERROR |
                   PROTO_FAULT_STAGE_ON;
        a.rx_errors = 255;
        n = proto_encode_telemetry(fr, &a);
        CHECK(n == 5 + 25 + 2);
        CHECK(decode_one(fr, n) && proto_parse_telemetry(&got[0], &b) == 0);
        CHECK(b.seq == a.seq && b.t_us == a.t_us && b.ack == a.ack);
        CHECK(b.commanded_mv == a.commanded_mv &&
              b.applied_mv == a.applied_mv && b.measured_mv == a.measured_mv);
        CHECK(b.current_ua == a.current_ua && b.laser_adc == a.laser_adc);
        CHECK(b.dac_code == a.dac_code);
        CHECK(b.faults == a.faults && b.rx_errors == a.rx_errors);
        /* Little-endian on the wire: seq's low byte first; faults at 22. */
        CHECK(fr[5] == 0xDC && fr[6] == 0xFE);
        CHECK(fr[5 + 22] == 0x0A && fr[5 + 23] == 0x01);
    }
    {
        proto_info_t a, b;
        a.fw_major = 2;
        a.fw_minor = 1;
        a.board_id = 0x01020304u;
        a.reset_cause = PROTO_RESET_WATCHDOG;
        a.cal_state = PROTO_CAL_ACCEPTED;
        a.rating_mv = 3000;
        a.hard_limit_mv = 2968;
        a.watchdog_ms = 100;
        a.hw_watchdog_ms = 32;
        a.telemetry_hz = 1000;
        a.dac_bits = 12;
        a.adc_bits = 12;
        a.laser_full_scale = 4096;
        a.overcurrent_ma = 1250;
        a.avcc_mv = 5006;
        n = proto_encode_info(fr, &a);
        CHECK(n == 5 + 25 + 2);
        CHECK(decode_one(fr, n) && proto_parse_info(&got[0], &b) == 0);
        CHECK(b.fw_major == 2 && b.fw_minor == 1);
        CHECK(b.board_id == a.board_id && b.reset_cause == 8);
        CHECK(b.cal_state == 2 && b.rating_mv == 3000);
        CHECK(b.hard_limit_mv == 2968 && b.watchdog_ms == 100);
        CHECK(b.hw_watchdog_ms == 32 && b.telemetry_hz == 1000);
        CHECK(b.dac_bits == 12 && b.adc_bits == 12);
        CHECK(b.laser_full_scale == 4096 && b.overcurrent_ma == 1250);
        CHECK(b.avcc_mv == 5006);
        CHECK(fr[5 + 6] == 8 && fr[5 + 23] == (5006 & 0xFF));
    }
    {
        proto_calibration_t a, b;
        a.cal_state = PROTO_CAL_CALIBRATED;
        a.dac_fs_mv = 2999;
        a.dac_offset_mv = 55;
        a.current_na_per_count = 950000u;
        a.laser_min_um = -99999;
        a.laser_span_um = 1000u;
        a.current_zero_counts = 2047;
        a.readback_zero_counts = 2050;
        n = proto_encode_calibration(fr, &a);
        CHECK(n == 5 + 21 + 2);
        CHECK(decode_one(fr, n) &&
              proto_parse_calibration(&got[0], &b) == 0);
        CHECK(b.cal_state == 1 && b.dac_fs_mv == 2999);
        CHECK(b.dac_offset_mv == 55 && b.current_na_per_count == 950000u);
        CHECK(b.laser_min_um == -99999 && b.laser_span_um == 1000u);
        CHECK(b.current_zero_counts == 2047 &&
              b.readback_zero_counts == 2050);
    }
    {
        n = proto_encode_error(fr, PROTO_ERR_REFUSED, PROTO_CLEAR_FAULTS);
        CHECK(decode_one(fr, n));
        CHECK(got[0].type == PROTO_ERROR && got[0].len == 2 &&
              got[0].payload[0] == 4 && got[0].payload[1] == 4);
    }
}

#ifdef __AVR__
/*
 * The decoder's cost on the MCU (cycles from Timer1 at 16 MHz, prescaler 1;
 * simavr counts the part's cycles), for main.c's budget: the worst push
 * (a 32-byte false candidate completes with a bad CRC, and the rescan
 * checks the shorter false candidates inside it), and an idle rescan of a
 * held buffer of false candidates.
 */
static uint16_t worst_push_cycles, worst_idle_cycles, tlm_cycles, crc_cycles;
static volatile uint16_t sink;

static void measure_decoder(void)
{
    proto_decoder_t d;
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t i;
    uint16_t t0, t1;
    TCCR1A = 0;
    TCCR1B = _BV(CS10);
    /* Candidates every 5 bytes: v2 unknown type 0x40 with a length that
     * ends each exactly at the end of the buffer (so each is complete
     * and its CRC is computed on the rescan). */
    for (i = 0; i < sizeof buf; i++)
        buf[i] = 0x11;
    for (i = 0; (unsigned)i + 7u <= sizeof buf; i = (uint8_t)(i + 5)) {
        buf[i] = 0xA5;
        buf[i + 1] = 0x5A;
        buf[i + 2] = 2;
        buf[i + 3] = 0x40;
        buf[i + 4] = (uint8_t)(sizeof buf - i - 7);
    }
    reset(&d);
    feed(&d, buf, sizeof buf - 1);
    t0 = TCNT1;
    proto_decoder_push(&d, buf[sizeof buf - 1], collect, 0);
    t1 = TCNT1;
    worst_push_cycles = (uint16_t)(t1 - t0);
    /* idle: the same candidates, one byte short, all held */
    reset(&d);
    feed(&d, buf, sizeof buf - 1);
    t0 = TCNT1;
    idle(&d);
    t1 = TCNT1;
    worst_idle_cycles = (uint16_t)(t1 - t0);
    CHECK(d.n == 0);
    /* a telemetry frame, encoded (the tick does it once) */
    {
        proto_telemetry_t t;
        uint8_t out[PROTO_MAX_FRAME];
        memset(&t, 0x5A, sizeof t);
        t0 = TCNT1;
        i = proto_encode_telemetry(out, &t);
        t1 = TCNT1;
        tlm_cycles = (uint16_t)(t1 - t0);
        CHECK(i == 32);
        t0 = TCNT1;
        sink = proto_crc16(out, 28);
        t1 = TCNT1;
        crc_cycles = (uint16_t)(t1 - t0);
    }
}
#endif

int main(void)
{
#ifdef __AVR__
    UCSR0B = _BV(TXEN0);
    stdout = stderr = &uart_out;
#endif
    test_crc();
    test_vectors();
    test_header_check();
    test_idle();
    test_resync();
    test_cmd_errors();
    test_round_trips();
#ifdef __AVR__
    measure_decoder();
    SAY("decoder on the MCU: worst push %u cycles, idle rescan %u cycles\n",
        worst_push_cycles, worst_idle_cycles);
    SAY("telemetry frame encoded in %u cycles (its CRC over 28 bytes: %u)\n",
        tlm_cycles, crc_cycles);
#endif
    SAY("protocol vectors: %d checks\n", checks);
    SAY("%d passed, %d failed\n", checks - failures, failures);
#ifdef __AVR__
    /* Sleeping with interrupts off is how simavr is told to stop (there is
     * no exit code: make test-avr reads the last line). Let the UART drain. */
    while (!(UCSR0A & _BV(TXC0)))
        ;
    cli();
    sleep_enable();
    sleep_cpu();
#endif
    return failures ? 1 : 0;
}
