/*
 * ipmc-drive: firmware for the rig's drive (docs/rig-wiring.md,
 * docs/rig-protocol.md).
 *
 * Arduino Uno (ATmega328P, 16 MHz):
 *   UART0 500 000 baud (U2X, UBRR 3: exact at 16 MHz)  host link
 *   SPI + PB2 (D10) as CS                             MCP4921 12-bit DAC
 *   PB1 (D9), high = enabled                          output stage enable
 *   ADC0                                              strip current sense
 *   ADC1                                              laser analog output
 *   Timer1 CTC at 1 kHz                               control tick
 *
 * The ISRs only move bytes and samples; the tick's work (watchdog,
 * overcurrent trip, DAC write, telemetry) and the command handling run in
 * the main loop, one after the other, so they share state without locks.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <util/atomic.h>

#include "protocol.h"

#if F_CPU != 16000000UL
#error "timings below assume a 16 MHz clock (Arduino Uno)"
#endif

#define FW_MAJOR 1
#define FW_MINOR 0

/* ---- Output stage ------------------------------------------------------
 * MCP4921 with Vref = 4.096 V, gain 1x: Vdac = code * 1 mV.
 * Power op-amp as a difference amplifier: Vout = 2 * Vdac - 4.096 V.
 * So code 2048 = 0 V, one code = 2 mV, range -4096 .. +4094 mV.          */
#define DAC_MID 2048
#define DAC_MV_PER_CODE 2
#define STAGE_MIN_MV (-DAC_MID * DAC_MV_PER_CODE)      /* -4096 */
#define STAGE_MAX_MV ((4095 - DAC_MID) * DAC_MV_PER_CODE) /* +4094 */

/* Safety: the compiled-in hard limit, |applied_mv| <= this. */
#ifndef HARD_LIMIT_MV
#define HARD_LIMIT_MV 3000
#endif
#if HARD_LIMIT_MV > STAGE_MAX_MV || HARD_LIMIT_MV < 0
#error "HARD_LIMIT_MV outside the output stage's range (0..4094 mV)"
#endif

/* Safety: no SET_VOLTAGE/HEARTBEAT for this long -> 0 V, latched. */
#define WATCHDOG_MS 100
#define TELEMETRY_HZ 1000

/* ---- Current sense -----------------------------------------------------
 * 1 ohm shunt, instrumentation amp gain 5, reference at 2.5 V:
 * Vadc = 2.5 V + 5 V/A * I. ADC ref AVCC = 5 V, 10 bits: 4.8828 mV/count
 * = 976.5625 uA/count = 15625/16 uA. Counts 0..1023 span -500..+499 mA. */
#define CS_ZERO_COUNTS 512
#define CS_UA_NUM 15625L
#define CS_UA_DEN 16L

/* Safety: |current| above this trips OVERCURRENT (latched). A step from
 * 0 V to 3 V draws 150 mA, but a full reversal (+3 V held, then -3 V, with
 * the strip charged to +2.9 V) draws up to 295 mA: 300 mA (as the host's
 * device model, ipmc_rig::device) trips on a short, not on a reversal. */
#ifndef OVERCURRENT_UA
#define OVERCURRENT_UA 300000L
#endif
#if OVERCURRENT_UA > 490000L
#error "OVERCURRENT_UA outside the current-sense range (500 mA)"
#endif

/* Laser: 0..5 V over -10..+10 mm, read raw; full range = 1023 counts. */
#define LASER_FULL_SCALE 1023

/* ---- UART: interrupt-driven rings ---------------------------------------
 * Power-of-two sizes so the index wrap is a mask. RX 128 bytes is over 2 ms
 * of input at 500 kbaud; TX 256 bytes holds 9 telemetry frames.           */
#define RX_SIZE 128u
#define TX_SIZE 256u
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail; /* head: ISR writes */
static volatile uint8_t rx_overflow;      /* bytes lost, set by the ISR */
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail; /* tail: ISR reads */

ISR(USART_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if (next == rx_tail) {
        rx_overflow = 1; /* drop: the decoder will see a broken frame */
        return;
    }
    rx_buf[rx_head] = b;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0); /* empty: stop until the next frame */
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (TX_SIZE - 1u));
}

/* Queues a whole frame or nothing (a frame cut short would only cost the
 * host a resync), leaving `reserve` bytes free: answers (INFO, ERROR) keep
 * room for the next two telemetry frames, so a flood of bad frames cannot
 * starve telemetry. Never blocks. */
#define TLM_FRAME_LEN (PROTO_HEADER_LEN + PROTO_LEN_TELEMETRY + 2u)
#define ANSWER_RESERVE (2u * TLM_FRAME_LEN)
static uint8_t tx_frame(const uint8_t *p, uint8_t len, uint8_t reserve)
{
    uint8_t used = (uint8_t)((tx_head - tx_tail) & (TX_SIZE - 1u));
    uint8_t i;
    if ((uint16_t)(TX_SIZE - 1u - used) < (uint16_t)(len + reserve))
        return 0;
    for (i = 0; i < len; i++) {
        tx_buf[tx_head] = p[i];
        tx_head = (uint8_t)((tx_head + 1u) & (TX_SIZE - 1u));
    }
    /* UCSR0B is out of reach of sbi: a read-modify-write the UDRE ISR must
     * not interleave with. */
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { UCSR0B |= _BV(UDRIE0); }
    return 1;
}

/* ---- ADC: free-running round robin over ADC0 and ADC1 -------------------
 * Each conversion (prescaler 128: 125 kHz, 104 us) is summed; the tick takes
 * the sums, so each reading is the mean of ~4-5 samples over the last 1 ms. */
static volatile uint16_t adc_sum[2];
static volatile uint8_t adc_cnt[2];
static volatile uint8_t adc_ch;

ISR(ADC_vect)
{
    /* Read the result before touching ADMUX: on the part the result is the
     * channel selected at the start of the conversion, but simavr computes
     * it when ADCL is read, from the ADMUX of that moment. */
    uint16_t v = ADC;
    uint8_t ch = adc_ch;
    if (adc_cnt[ch] < 60) { /* 60 * 1023 fits in 16 bits */
        adc_sum[ch] += v;
        adc_cnt[ch]++;
    }
    ch ^= 1u;
    adc_ch = ch;
    ADMUX = (uint8_t)(_BV(REFS0) | ch); /* AVCC reference */
    ADCSRA |= _BV(ADSC);
}

/* ---- Timer1: the 1 kHz tick --------------------------------------------- */
static volatile uint8_t tick_pending;

ISR(TIMER1_COMPA_vect)
{
    if (tick_pending < 255)
        tick_pending++;
}

/* ---- DAC ----------------------------------------------------------------
 * The 16-bit word goes out by the SPI interrupt, so the tick never waits
 * for the bus: the first byte is written here, the ISR writes the second
 * and then raises CS (which latches the MCP4921: /LDAC is tied low). */
static volatile uint8_t spi_state; /* 0 idle, 1 high byte out, 2 low byte out */
static volatile uint8_t spi_lo;

ISR(SPI_STC_vect)
{
    if (spi_state == 1) {
        spi_state = 2;
        SPDR = spi_lo;
    } else {
        PORTB |= _BV(PB2);
        spi_state = 0;
    }
}

/* The output stage's enable (D9, pulled down on the board: disabled while
 * the pin floats, i.e. during reset and the bootloader, when the DAC may sit
 * at code 0 = -4.096 V). */
static void stage_enable(uint8_t on)
{
    if (on)
        PORTB |= _BV(PB1);
    else
        PORTB &= (uint8_t)~_BV(PB1);
}

/* Returns 0 if the last word is still on the bus (2 us of a 1 ms tick on
 * the part, 200 us in simavr: never in practice), so the caller knows what
 * the DAC really holds. */
static uint8_t dac_write(uint16_t code)
{
    /* MCP4921 word: 0 (DAC A), BUF=0, /GA=1 (1x), /SHDN=1 (on), 12 data. */
    uint16_t word = (uint16_t)(0x3000u | (code & 0x0FFFu));
    if (spi_state)
        return 0;
    spi_lo = (uint8_t)word;
    spi_state = 1;
    PORTB &= (uint8_t)~_BV(PB2);
    SPDR = (uint8_t)(word >> 8);
    return 1;
}

/* mv must already be within the hard limit. Rounds toward zero, so the
 * applied magnitude never exceeds the request (nor the limit). */
static uint16_t mv_to_code(int16_t mv)
{
    return (uint16_t)(DAC_MID + mv / DAC_MV_PER_CODE);
}

/* ---- Device state (main loop only) -------------------------------------- */
static proto_decoder_t dec;
static uint8_t faults = PROTO_FAULT_RESET; /* start disarmed */
static uint8_t clamped;       /* the last SET_VOLTAGE exceeded the limit */
static uint8_t rx_bad;        /* a bad frame since the last telemetry */
static uint8_t rx_errors;     /* bad frames since reset, saturating */
static uint16_t ack;          /* seq of the last accepted command */
static int16_t commanded_mv;  /* the last SET_VOLTAGE, before clamping */
static int16_t setpoint_mv;   /* clamped; forced to 0 by latched faults */
static uint16_t since_feed;   /* ms since the last SET_VOLTAGE/HEARTBEAT */
static uint16_t dac_code = DAC_MID; /* the word last sent to the DAC */
static uint16_t tlm_seq;
static uint32_t t_us;

static void count_rx_error(void)
{
    rx_bad = 1;
    if (rx_errors != 255)
        rx_errors++;
}

static void send_info(void)
{
    uint8_t out[PROTO_MAX_FRAME];
    proto_info_t info;
    info.fw_major = FW_MAJOR;
    info.fw_minor = FW_MINOR;
    info.hard_limit_mv = HARD_LIMIT_MV;
    info.watchdog_ms = WATCHDOG_MS;
    info.telemetry_hz = TELEMETRY_HZ;
    info.dac_bits = 12;
    info.adc_bits = 10;
    info.laser_full_scale = LASER_FULL_SCALE;
    tx_frame(out, proto_encode_info(out, &info), ANSWER_RESERVE);
}

static void on_frame(const proto_frame_t *f, void *ctx)
{
    proto_cmd_t cmd;
    uint8_t detail = 0, err;
    (void)ctx;

    err = proto_parse_cmd(f, &cmd, &detail);
    if (err) {
        uint8_t out[PROTO_MAX_FRAME];
        count_rx_error();
        tx_frame(out, proto_encode_error(out, err, detail), ANSWER_RESERVE);
        return;
    }
    switch (cmd.type) {
    case PROTO_SET_VOLTAGE: {
        int16_t mv = cmd.mv;
        ack = cmd.seq;
        commanded_mv = mv;
        since_feed = 0;
        /* Clamp in 16 bits is safe: HARD_LIMIT_MV <= 4094. */
        clamped = (mv > HARD_LIMIT_MV || mv < -(HARD_LIMIT_MV));
        if (mv > HARD_LIMIT_MV)
            mv = HARD_LIMIT_MV;
        else if (mv < -(HARD_LIMIT_MV))
            mv = -(HARD_LIMIT_MV);
        /* Acknowledged but not applied while a latched fault is set. */
        if (!(faults & PROTO_FAULTS_LATCHED))
            setpoint_mv = mv;
        break;
    }
    case PROTO_HEARTBEAT:
        ack = cmd.seq;
        since_feed = 0;
        break;
    case PROTO_GET_INFO:
        send_info();
        break;
    case PROTO_CLEAR_FAULTS:
        ack = cmd.seq;
        faults &= (uint8_t)~PROTO_FAULTS_LATCHED;
        stage_enable(1); /* at 0 V: the DAC has held mid-scale since the trip */
        setpoint_mv = 0; /* stays 0 V until the next SET_VOLTAGE */
        commanded_mv = 0; /* as ipmc_rig::device does */
        since_feed = 0;  /* restart the watchdog */
        break;
    }
}

static void tick(void)
{
    uint16_t sum0, sum1;
    uint8_t n0, n1;
    static int32_t current_ua;
    static uint16_t laser_adc;
    int16_t applied_mv;
    uint16_t code;

    t_us += 1000u;

    /* Take the ADC sums of the last millisecond. */
    cli();
    sum0 = adc_sum[0];
    n0 = adc_cnt[0];
    sum1 = adc_sum[1];
    n1 = adc_cnt[1];
    adc_sum[0] = adc_sum[1] = 0;
    adc_cnt[0] = adc_cnt[1] = 0;
    sei();
    if (n0) /* else keep the last reading */
        current_ua = ((int32_t)sum0 - (int32_t)CS_ZERO_COUNTS * n0) *
                     CS_UA_NUM / (CS_UA_DEN * n0);
    if (n1)
        laser_adc = (uint16_t)((sum1 + n1 / 2u) / n1);

    /* Watchdog, while armed (a latched fault already holds 0 V). A feed
     * lands between two ticks, so at the k-th tick after it since_feed = k
     * and k - 1 < silence <= k ms: tripping when it exceeds WATCHDOG_MS
     * trips after 100..101 ms, never before 100. */
    if (since_feed < 0xFFFFu)
        since_feed++;
    if (since_feed > WATCHDOG_MS && !(faults & PROTO_FAULTS_LATCHED))
        faults |= PROTO_FAULT_WATCHDOG;

    if (current_ua > OVERCURRENT_UA || current_ua < -(OVERCURRENT_UA)) {
        /* 0 V is not enough into a short (the strip would discharge through
         * it into the stage): switch the stage off until CLEAR_FAULTS. */
        faults |= PROTO_FAULT_OVERCURRENT;
        stage_enable(0);
    }

    if (faults & PROTO_FAULTS_LATCHED)
        setpoint_mv = 0;

    /* Rewritten every tick (a word lost to a glitch lasts 1 ms at most). */
    code = mv_to_code(setpoint_mv);
    if (dac_write(code))
        dac_code = code;
    applied_mv = (int16_t)(((int16_t)dac_code - DAC_MID) * DAC_MV_PER_CODE);

    {
        uint8_t out[PROTO_MAX_FRAME];
        proto_telemetry_t t;
        t.seq = tlm_seq++;
        t.t_us = t_us;
        t.ack = ack;
        t.commanded_mv = commanded_mv;
        t.applied_mv = applied_mv;
        t.current_ua = current_ua;
        t.laser_adc = laser_adc;
        t.faults = (uint8_t)(faults | (clamped ? PROTO_FAULT_CLAMPED : 0) |
                             (rx_bad ? PROTO_FAULT_RX_ERROR : 0));
        t.rx_errors = rx_errors;
        if (tx_frame(out, proto_encode_telemetry(out, &t), 0))
            rx_bad = 0; /* reported */
    }
}

static void hw_init(void)
{
    /* SPI master, mode 0, f/2 = 8 MHz (MCP4921: 20 MHz max). SS (PB2) is
     * the DAC's CS and an output, so the SPI stays master. */
    PORTB |= _BV(PB2); /* CS high before it becomes an output */
    DDRB |= _BV(PB1) | _BV(PB2) | _BV(PB3) | _BV(PB5); /* PB1 low: stage off */
    SPCR = _BV(SPIE) | _BV(SPE) | _BV(MSTR);
    SPSR = _BV(SPI2X);

    /* UART0: 500 000 baud = 16 MHz / (8 * (3 + 1)) with U2X; 8N1. U2X and
     * the frame format go first: simavr derives its byte time when UBRR is
     * written (the real part does not care about the order). */
    UCSR0A = _BV(U2X0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UBRR0 = 3;
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    /* ADC: AVCC reference, ADC0 first, prescaler 128, interrupt. */
    DIDR0 = _BV(ADC0D) | _BV(ADC1D);
    ADMUX = _BV(REFS0);
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0) |
             _BV(ADSC);

    /* Timer1 CTC: 16 MHz / 64 / 250 = 1 kHz. */
    OCR1A = 249;
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10);
    TIMSK1 = _BV(OCIE1A);
}

int main(void)
{
    proto_decoder_init(&dec);
    hw_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    /* 0 V on the DAC first, then the stage on: never a moment of -4 V. */
    dac_write(DAC_MID);
    while (spi_state)
        ;
    stage_enable(1);

    for (;;) {
        uint8_t lost;
        /* Input waits while a tick is due: the tick (watchdog, trip, DAC,
         * telemetry) must not starve behind a flood of bytes; the ring
         * holds them meanwhile (and counts an overflow if it cannot). */
        while (rx_tail != rx_head && !tick_pending) {
            uint16_t bad = dec.bad_frames;
            uint8_t b = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
            proto_decoder_push(&dec, b, on_frame, 0);
            while (bad != dec.bad_frames) { /* LEN > 32 or CRC mismatch */
                bad++;
                count_rx_error();
            }
        }
        cli();
        lost = rx_overflow;
        rx_overflow = 0;
        sei();
        if (lost)
            count_rx_error();

        if (tick_pending) {
            cli();
            tick_pending--;
            sei();
            tick();
            continue; /* look at the input again before sleeping */
        }

        /* Sleep until the next interrupt (byte, sample or tick). The check
         * and the sleep are atomic: sei takes effect after sleep_cpu. */
        cli();
        if (rx_tail == rx_head && !tick_pending) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
