/*
 * Host-side test of firmware/src/protocol.c against docs/rig-protocol.md:
 * the spec's byte vectors, the CRC check value, the decoder's resync rule,
 * and round trips of every message type. Exits non-zero on any failure.
 */
#include <stdio.h>
#include <string.h>

#include "protocol.h"

/*
 * The same file also builds for the ATmega328P (make test-avr) and runs
 * under simavr: output goes to UART0, and the check texts stay in flash
 * (2 KB of RAM would not hold them).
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
#define REPORT(line, text) \
    printf_P(PSTR("vectors.c:%d: FAILED: %S\n"), line, PSTR(text))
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

static void test_vectors(void)
{
    static const uint8_t set_voltage[] = {0xA5, 0x5A, 0x01, 0x01, 0x04, 0x01,
                                          0x00, 0xDC, 0x05, 0x52, 0xF3};
    static const uint8_t heartbeat[] = {0xA5, 0x5A, 0x01, 0x02, 0x02,
                                        0x34, 0x12, 0x77, 0xC3};
    static const uint8_t get_info[] = {0xA5, 0x5A, 0x01, 0x03,
                                       0x00, 0xFF, 0xAE};
    uint8_t out[PROTO_MAX_FRAME];
    uint8_t n;

    n = proto_encode_set_voltage(out, 1, 1500);
    CHECK(n == sizeof set_voltage && !memcmp(out, set_voltage, n));
    n = proto_encode_heartbeat(out, 0x1234);
    CHECK(n == sizeof heartbeat && !memcmp(out, heartbeat, n));
    n = proto_encode_get_info(out);
    CHECK(n == sizeof get_info && !memcmp(out, get_info, n));

    /* And they decode back to the same commands. */
    {
        proto_decoder_t d;
        proto_cmd_t c;
        uint8_t detail;
        reset(&d);
        feed(&d, set_voltage, sizeof set_voltage);
        feed(&d, heartbeat, sizeof heartbeat);
        feed(&d, get_info, sizeof get_info);
        CHECK(ngot == 3);
        CHECK(proto_parse_cmd(&got[0], &c, &detail) == 0);
        CHECK(c.type == PROTO_SET_VOLTAGE && c.seq == 1 && c.mv == 1500);
        CHECK(proto_parse_cmd(&got[1], &c, &detail) == 0);
        CHECK(c.type == PROTO_HEARTBEAT && c.seq == 0x1234);
        CHECK(proto_parse_cmd(&got[2], &c, &detail) == 0);
        CHECK(c.type == PROTO_GET_INFO);
        CHECK(d.garbage == 0 && d.bad_frames == 0);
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

    /* A length above 32 rejects the A5 at once (after the LEN byte). */
    {
        static const uint8_t bad_len[] = {0xA5, 0x5A, 0x01, 0x01, 33};
        reset(&d);
        feed(&d, bad_len, sizeof bad_len);
        CHECK(d.bad_frames == 1 && d.n == 0);
        n = proto_encode_get_info(fr);
        feed(&d, fr, n);
        CHECK(ngot == 1 && got[0].type == PROTO_GET_INFO);
    }

    /* A real frame that starts inside a rejected candidate is still found:
     * a false header announcing 20 bytes swallows a whole GET_INFO and the
     * start of a HEARTBEAT; rejecting the false A5 rescans and finds both. */
    {
        static const uint8_t false_hdr[] = {0xA5, 0x5A, 0x01, 0x01, 20};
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
        n = proto_encode_clear_faults(fr, 9);
        memcpy(buf + k, fr, n);
        k += n;
        feed(&d, buf, k);
        CHECK(ngot == 3);
        CHECK(ngot >= 3 && got[0].type == PROTO_GET_INFO);
        CHECK(ngot >= 3 && got[1].type == PROTO_HEARTBEAT);
        CHECK(ngot >= 3 && got[2].type == PROTO_CLEAR_FAULTS);
        CHECK(d.bad_frames == 1);
    }

    /* A truncated frame followed by a good one: the good one survives. */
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
    uint8_t fr[PROTO_MAX_FRAME], n, detail = 0;
    static const uint8_t two[2] = {1, 0};

    /* VER = 2 with a good CRC: delivered, answered ERROR(VERSION, 2). */
    reset(&d);
    n = proto_encode_ver(fr, 2, PROTO_SET_VOLTAGE, two, 2);
    feed(&d, fr, n);
    CHECK(ngot == 1 && d.bad_frames == 0);
    CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_VERSION);
    CHECK(detail == 2);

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

    /* Bad length for the type. */
    reset(&d);
    n = proto_encode(fr, PROTO_SET_VOLTAGE, two, 2);
    feed(&d, fr, n);
    CHECK(ngot == 1);
    CHECK(proto_parse_cmd(&got[0], &c, &detail) == PROTO_ERR_BAD_LENGTH);
    CHECK(detail == PROTO_SET_VOLTAGE);
    n = proto_encode(fr, PROTO_GET_INFO, two, 1);
    reset(&d);
    feed(&d, fr, n);
    CHECK(ngot == 1 && proto_parse_cmd(&got[0], &c, &detail) ==
                           PROTO_ERR_BAD_LENGTH);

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
    return ngot == 1;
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

    n = proto_encode_clear_faults(fr, 0x8001);
    CHECK(decode_one(fr, n) && proto_parse_cmd(&got[0], &c, &detail) == 0);
    CHECK(c.type == PROTO_CLEAR_FAULTS && c.seq == 0x8001);

    {
        proto_telemetry_t a, b;
        a.seq = 0xFEDC;
        a.t_us = 0x89ABCDEFu;
        a.ack = 42;
        a.commanded_mv = 3500;
        a.applied_mv = -3000;
        a.current_ua = -149876;
        a.laser_adc = 1023;
        a.faults = PROTO_FAULT_CLAMPED | PROTO_FAULT_RX_ERROR;
        a.rx_errors = 255;
        n = proto_encode_telemetry(fr, &a);
        CHECK(n == 5 + 20 + 2);
        CHECK(decode_one(fr, n) && proto_parse_telemetry(&got[0], &b) == 0);
        CHECK(b.seq == a.seq && b.t_us == a.t_us && b.ack == a.ack);
        CHECK(b.commanded_mv == a.commanded_mv &&
              b.applied_mv == a.applied_mv);
        CHECK(b.current_ua == a.current_ua && b.laser_adc == a.laser_adc);
        CHECK(b.faults == a.faults && b.rx_errors == a.rx_errors);
        /* Little-endian on the wire: seq's low byte first. */
        CHECK(fr[5] == 0xDC && fr[6] == 0xFE);
    }
    {
        proto_info_t a, b;
        a.fw_major = 1;
        a.fw_minor = 2;
        a.hard_limit_mv = 3000;
        a.watchdog_ms = 100;
        a.telemetry_hz = 1000;
        a.dac_bits = 12;
        a.adc_bits = 10;
        a.laser_full_scale = 1023;
        n = proto_encode_info(fr, &a);
        CHECK(n == 5 + 12 + 2);
        CHECK(decode_one(fr, n) && proto_parse_info(&got[0], &b) == 0);
        CHECK(b.fw_major == 1 && b.fw_minor == 2);
        CHECK(b.hard_limit_mv == 3000 && b.watchdog_ms == 100);
        CHECK(b.telemetry_hz == 1000 && b.dac_bits == 12);
        CHECK(b.adc_bits == 10 && b.laser_full_scale == 1023);
    }
    {
        n = proto_encode_error(fr, PROTO_ERR_VERSION, 2);
        CHECK(decode_one(fr, n));
        CHECK(got[0].type == PROTO_ERROR && got[0].len == 2 &&
              got[0].payload[0] == 1 && got[0].payload[1] == 2);
    }
}

int main(void)
{
#ifdef __AVR__
    UCSR0B = _BV(TXEN0);
    stdout = stderr = &uart_out;
#endif
    test_crc();
    test_vectors();
    test_resync();
    test_cmd_errors();
    test_round_trips();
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
