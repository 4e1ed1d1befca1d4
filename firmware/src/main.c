/*
 * ipmc-drive: firmware for the reference drive v2 (docs/rig-protocol.md,
 * "The drive's rules"; the board: hardware/ and docs/rig-wiring.md).
 *
 * Arduino Uno (ATmega328P, 16 MHz, no bootloader, WDTON):
 *   UART0 500 000 baud (U2X, UBRR 3: exact at 16 MHz)  host link
 *   SPI + PB2 (D10) as /CS                            MCP4921 12-bit DAC
 *   PD4..PD7 (D4..D7), bit-banged                     MCP3208 12-bit ADC
 *   PB1 (D9), toggled once per tick                   ARM: the charge pump
 *                                                     that holds the stage on
 *   PB0 (D8), high while a tick runs                  test point (spare pin)
 *   internal ADC, once at boot                        AVCC via the bandgap
 *   Timer1 CTC at 1 kHz                               control tick
 *
 * The ISRs only move bytes; the tick's work (the four ADC reads, the checks,
 * the DAC word, the ARM edge, telemetry, the hardware watchdog) and the
 * command handling run in the main loop, one after the other, so they share
 * state without locks. The tick has priority over input.
 *
 * Timing, in the part's cycles (16 000 per tick). simavr counts them
 * instruction by instruction; rigsim times the PB0 test point with
 * avr->cycle, test-avr times the protocol code with Timer1:
 *   a tick: at most 7 718 cycles (482 us) over all of fil.py's runs
 *     (armed, a few ticks after STAGE_ON following a reset), mean ~5 800
 *     (ISRs that fire meanwhile included): the four MCP3208 reads ~1 900
 *     (24 clocks of >= 5 + 5 cycles each), the current's 32-bit division
 *     and the current zero's sum ~800 (its own division once, at tick 72),
 *     the checks and the word ~400, the telemetry frame ~3 000 (encoding and
 *     CRC 1 282, queueing 32 bytes, the first UDRE interrupt, answers'
 *     bytes going out meanwhile).
 *   between ticks, per received byte: at most 6 465 cycles (the decoder's
 *     worst push: a 32-byte false candidate completing with a bad CRC over
 *     shorter complete false candidates), an idle rescan at most 2 143, an
 *     answer (INFO + CALIBRATION) ~3 000, the EEPROM block's read-back and
 *     CALIBRATION ~6 000 (in the main loop, not the tick).
 *   ISRs (~50 cycles a byte) at full line rate: ~2 500 cycles per ms
 *     receiving, ~1 600 sending 32 bytes.
 * A tick is never lost: if input work or ISRs delay one, tick_pending
 * holds it and it runs at once (t_us stays exact, the ARM edge is a fraction
 * of a millisecond late); the charge pump tolerates 2 ms between edges and
 * the hardware watchdog 32 ms.
 */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <stdint.h>
#include <util/atomic.h>

#include "protocol.h"

#if F_CPU != 16000000UL
#error "timings below assume a 16 MHz clock (Arduino Uno)"
#endif

#define FW_MAJOR 2
#define FW_MINOR 0

/* ---- The board's rating and the stage ----------------------------------
 * V_dac = 3.000 V * code / 4096 (VDD = VREF = the 3.000 V reference, so
 * V_dac is in [0, 3.000 V] whatever is written); the stage
 * V_out = G * (V_dac - 1.500 V), G = 2 * 0.98 * RATING_MV / 3000 (hardware/:
 * the op-amp's offset and the parts' tolerances take the other 2 %). The
 * design's full scale (the calibration's default) is 0.98 of the rating. */
#ifdef HARD_LIMIT_MV
#error "protocol v2: the hard limit is min(RATING_MV, the calibrated reach); build with RATING_MV=<the strip rating the board is built for>"
#endif
#ifndef RATING_MV
#define RATING_MV 3000
#endif
#if RATING_MV < 100 || RATING_MV > 5000
#error "RATING_MV outside 100..5000 mV (the stage's +-6 V rails cannot drive more)"
#endif
#define DAC_FS_DESIGN_MV ((RATING_MV * 98L) / 100L)
#define DAC_MID 2048
#define VDAC_FS_MV 3000L /* the DAC's supply and reference */

/* ---- Safety constants (docs/rig-protocol.md) ---------------------------- */
#define WATCHDOG_MS 100        /* command watchdog */
#define HW_WATCHDOG_MS 32      /* WDTO_30MS: 32 ms nominal */
#define TELEMETRY_HZ 1000
#define OVERCURRENT_MA 1250
#define OVERCURRENT_UA (OVERCURRENT_MA * 1000L)
#define OVERCURRENT_TICKS 2    /* consecutive ticks above the trip level */
#define SENSE_TICKS 2          /* consecutive invalid reads of a channel */
/* The zeros after a reset (docs/rig-protocol.md, "At reset"). The
 * read-back zero is not measured: it is the design's READBACK_ZERO counts
 * (0.1 % parts and the MCP3208's offset keep the chain within +-10 mV at the
 * strip, inside every read-back tolerance; measuring it at boot would catch a
 * strip still discharging through K1's NC contact). The current zero is the
 * mean of ZERO_TICKS ticks after the first ZERO_SKIP_TICKS (ticks 9..72):
 * after a reset in a run the charge pump holds K1 closed for up to 5 ms, and
 * the strip's charge flows through the shunt meanwhile. Until it is measured
 * the drive is zeroing (CLEAR_FAULTS refused); a current zero more than
 * ZERO_TOL_COUNTS from 2048 latches SENSE until the next reset. */
#define READBACK_ZERO 2048     /* counts: the design's, CALIBRATION reports it */
#define ZERO_SKIP_TICKS 8      /* K1 may still be closed: the charge pump's release */
#define ZERO_TICKS 64          /* the current zero's ticks, after those */
#define ZERO_END_TICK (ZERO_SKIP_TICKS + ZERO_TICKS) /* 72: zeroing ends */
#define ZERO_TOL_COUNTS 100    /* the current zero further than this from 2048: SENSE */
#define MONITOR_TOL_MV 60      /* dac_monitor vs the word's V_dac */
#define MONITOR_SKIP_TICKS 2   /* after the word changed */
#define FOLLOW_TOL_MV 100      /* + 5 % of |applied|: measured vs applied */
#define READBACK_TICKS 3       /* consecutive ticks off the tolerance: DAC */
#define ARM_MEASURED_MV 50     /* |measured| below this to start the enable */
#define STAGE_SETTLE_TICKS 10  /* the relay has closed */
#define RX_IDLE_TICKS 3        /* the third tick without a byte: idle */
#define LASER_FULL_SCALE 4096  /* 0.8192 * 5 V = 4.096 V = 4096 counts */

/* Calibration ranges SET_CALIBRATION accepts (and the EEPROM block must
 * meet at boot). */
#define CAL_FS_TOL_MV (DAC_FS_DESIGN_MV / 10)
#define CAL_OFFSET_MAX_MV 100
#define CAL_NA_NOMINAL 1000000UL
#define CAL_NA_TOL 100000UL
#define CAL_LASER_MIN_MAX_UM 100000L
#define CAL_SPAN_MIN_UM 1000UL
#define CAL_SPAN_MAX_UM 200000UL

/* ---- Pins ---------------------------------------------------------------- */
#define ADC_CS PD4   /* MCP3208 /CS, idle high */
#define ADC_CLK PD5  /* idle low (mode 0,0) */
#define ADC_DIN PD6  /* MCU -> ADC */
#define ADC_DOUT PD7 /* ADC -> MCU; 10k pull-up on the board, no internal one */
#define ARM_PIN PB1
#define DAC_CS PB2
#define TICK_PIN PB0

/* ---- Reset cause: MCUSR, captured before anything else ------------------
 * .init3 runs after the stack and r1 are set up and before .data/.bss are
 * initialised, so the variable lives in .noinit. MCUSR is cleared (the next
 * reset's cause must not be mixed with this one's), then the hardware
 * watchdog is set to its period at once: after a watchdog reset it runs at
 * 16 ms (WDRF keeps WDE set), and with WDTON it is always on. */
static uint8_t reset_cause __attribute__((section(".noinit")));

static void early_init(void) __attribute__((naked, used, section(".init3")));
static void early_init(void)
{
    reset_cause = (uint8_t)(MCUSR & 0x0Fu);
    MCUSR = 0;
    wdt_enable(WDTO_30MS);
}

/* ---- UART: interrupt-driven rings ---------------------------------------
 * Power-of-two sizes so the index wrap is a mask. RX 128 bytes is over 2 ms
 * of input at 500 kbaud; TX 256 bytes holds 7 telemetry frames of 32 bytes
 * (a frame drains in 0.64 ms at 500 kbaud, so one is pending at a time in
 * steady state), or an INFO + CALIBRATION answer, its 2-frame reserve and
 * the frame being sent. */
#define RX_SIZE 128u
#define TX_SIZE 256u
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail; /* head: ISR writes */
static volatile uint8_t rx_overflow;      /* bytes lost, set by the ISR */
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail; /* tail: ISR reads */

#define FRAME_LEN(payload) (PROTO_HEADER_LEN + (payload) + 2u)
#define TLM_FRAME_LEN FRAME_LEN(PROTO_LEN_TELEMETRY) /* 32 */
#define ANSWER_RESERVE (2u * TLM_FRAME_LEN)
/* An answer to GET_INFO (INFO then CALIBRATION) fits with its reserve and a
 * telemetry frame still in the ring. */
typedef char tx_ring_holds_the_answers
    [(TX_SIZE - 1u >= TLM_FRAME_LEN + FRAME_LEN(PROTO_LEN_INFO) +
                          FRAME_LEN(PROTO_LEN_CALIBRATION) + ANSWER_RESERVE)
         ? 1
         : -1];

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
 * host a resync), leaving `reserve` bytes free: answers (INFO, CALIBRATION,
 * ERROR) keep room for the next two telemetry frames, so a flood of bad
 * frames cannot starve telemetry. Never blocks. */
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
 * and then raises /CS (which latches the MCP4921: /LDAC is tied low). */
static volatile uint8_t spi_state; /* 0 idle, 1 high byte out, 2 low byte out */
static volatile uint8_t spi_lo;

ISR(SPI_STC_vect)
{
    if (spi_state == 1) {
        spi_state = 2;
        SPDR = spi_lo;
    } else {
        PORTB |= _BV(DAC_CS);
        spi_state = 0;
    }
}

/* Returns 0 if the last word is still on the bus (2 us of a 1 ms tick on
 * the part, 200 us in simavr: never in practice), so the caller knows what
 * the DAC was sent. */
static uint8_t dac_write(uint16_t code)
{
    /* MCP4921 word: 0 (DAC A), BUF=0, /GA=1 (1x), /SHDN=1 (on), 12 data. */
    uint16_t word = (uint16_t)(0x3000u | (code & 0x0FFFu));
    if (spi_state)
        return 0;
    spi_lo = (uint8_t)word;
    spi_state = 1;
    PORTB &= (uint8_t)~_BV(DAC_CS);
    SPDR = (uint8_t)(word >> 8);
    return 1;
}

/* The DAC's own output for a word, mV (what dac_monitor should read). */
static int16_t word_vdac_mv(uint16_t code)
{
    return (int16_t)(((uint32_t)code * (uint32_t)VDAC_FS_MV) >> 12);
}

/* ---- ADC: MCP3208, bit-banged (mode 0,0) ---------------------------------
 * 24 clocks: 5 leading zeros, start, SGL, D2 D1 D0 (clocks 1..10, DIN set
 * before the rising edge), clock 11 samples, the null bit is read after the
 * rising edge of clock 12, B11..B0 after those of clocks 13..24. The MCP3208
 * at 5 V wants CLK high and low >= 250 ns (4 cycles) and DOUT is valid 200 ns
 * after a falling edge: each half clock below is >= 4 cycles (rigsim checks
 * the half periods it sees). */
#define ADC_INVALID 0xFFFFu
#define CLK_HI() (PORTD |= _BV(ADC_CLK))
#define CLK_LO() (PORTD &= (uint8_t)~_BV(ADC_CLK))
#define HALF_WAIT() __builtin_avr_delay_cycles(3)

static uint16_t adc_read(uint8_t ch)
{
    uint8_t i, cmd = (uint8_t)(0x18u | ch); /* start, SGL, D2 D1 D0 */
    uint16_t v = 0;
    uint8_t null_bit;

    PORTD &= (uint8_t)~_BV(ADC_DIN);
    PORTD &= (uint8_t)~_BV(ADC_CS);
    for (i = 0; i < 5; i++) { /* clocks 1..5: leading zeros */
        HALF_WAIT();
        CLK_HI();
        HALF_WAIT();
        CLK_LO();
    }
    for (i = 0; i < 5; i++) { /* clocks 6..10 */
        if (cmd & 0x10u)
            PORTD |= _BV(ADC_DIN);
        else
            PORTD &= (uint8_t)~_BV(ADC_DIN);
        cmd = (uint8_t)(cmd << 1);
        HALF_WAIT();
        CLK_HI();
        HALF_WAIT();
        CLK_LO();
    }
    PORTD &= (uint8_t)~_BV(ADC_DIN);
    HALF_WAIT(); /* clock 11: the sample */
    CLK_HI();
    HALF_WAIT();
    CLK_LO();
    HALF_WAIT(); /* clock 12: the null bit */
    CLK_HI();
    HALF_WAIT();
    null_bit = (uint8_t)(PIND & _BV(ADC_DOUT));
    CLK_LO();
    for (i = 0; i < 12; i++) { /* clocks 13..24: B11..B0 */
        HALF_WAIT();
        CLK_HI();
        HALF_WAIT();
        v = (uint16_t)(v << 1);
        if (PIND & _BV(ADC_DOUT))
            v |= 1u;
        CLK_LO();
    }
    PORTD |= _BV(ADC_CS);
    return null_bit ? ADC_INVALID : v;
}

enum { CH_CURRENT = 0, CH_READBACK = 1, CH_LASER = 2, CH_MONITOR = 3, NCH };

/* ---- Internal ADC: AVCC through the 1.1 V bandgap, once at boot ----------
 * AVCC reference, the bandgap as input (MUX 0b1110), prescaler 128 (125 kHz:
 * 200 us for the first conversion, 104 us for the next). The first
 * conversion is discarded (the bandgap settles after its selection). A
 * conversion that does not end in ~3 ms (a simulator without one) gives 0. */
static uint16_t measure_avcc(void)
{
    uint16_t count = 0, n;
    uint8_t k;
    ADMUX = (uint8_t)(_BV(REFS0) | 0x0Eu);
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    for (k = 0; k < 2; k++) {
        ADCSRA |= _BV(ADSC);
        for (n = 0; ADCSRA & _BV(ADSC); n++) {
            if (n > 6000u) { /* ~8 cycles a turn: ~3 ms */
                count = 0;
                goto out;
            }
        }
        count = ADC;
    }
out:
    ADCSRA = 0; /* off: nothing else uses it */
    if (!count)
        return 0;
    if (count < 18u) /* above 65 535 mV: not a supply */
        return 0xFFFFu;
    return (uint16_t)((1100UL * 1024UL) / count);
}

/* ---- Calibration --------------------------------------------------------
 * EEPROM block at address 0: u16 magic, u8 layout version, the 20 bytes of
 * SET_CALIBRATION after its seq (board_id ... laser_span_um, little-endian,
 * as on the wire), u16 CRC-16/CCITT-FALSE of the 23 bytes before it. */
#define EE_ADDR 0
#define EE_MAGIC 0x5049u /* "IP" */
#define EE_LAYOUT 1u
#define EE_CAL_LEN (PROTO_LEN_SET_CALIBRATION - 2u) /* 20 */
#define EE_LEN (3u + EE_CAL_LEN + 2u)               /* 25 */

static proto_cal_t cal;      /* in use */
static uint8_t cal_valid;    /* a valid block in EEPROM */
static uint8_t cal_state;    /* PROTO_CAL_* */
static int16_t hard_limit_mv;
static uint16_t zero_code;   /* the 0 V word */
static int16_t na_q, na_r;   /* current_na_per_count = 1000 q + r */

static void cal_defaults(proto_cal_t *c)
{
    c->board_id = 0;
    c->dac_fs_mv = (uint16_t)DAC_FS_DESIGN_MV;
    c->dac_offset_mv = 0;
    c->current_na_per_count = CAL_NA_NOMINAL;
    c->laser_min_um = -10000L; /* 0..5 V over -10..+10 mm */
    c->laser_span_um = 20000UL;
}

static uint8_t cal_in_range(const proto_cal_t *c)
{
    int32_t dfs = (int32_t)c->dac_fs_mv - DAC_FS_DESIGN_MV;
    int32_t dna = (int32_t)(c->current_na_per_count - CAL_NA_NOMINAL);
    if (c->current_na_per_count > CAL_NA_NOMINAL + CAL_NA_TOL)
        return 0;
    return dfs <= CAL_FS_TOL_MV && dfs >= -CAL_FS_TOL_MV &&
           c->dac_offset_mv <= CAL_OFFSET_MAX_MV &&
           c->dac_offset_mv >= -CAL_OFFSET_MAX_MV &&
           dna >= -(int32_t)CAL_NA_TOL &&
           c->laser_min_um <= CAL_LASER_MIN_MAX_UM &&
           c->laser_min_um >= -CAL_LASER_MIN_MAX_UM &&
           c->laser_span_um >= CAL_SPAN_MIN_UM &&
           c->laser_span_um <= CAL_SPAN_MAX_UM;
}

/* The word for a setpoint: 2048 + trunc((mv - offset) * 2048 / fs). mv must
 * be within the hard limit (then the word is in 1..4095). */
static uint16_t mv_to_word(int16_t mv)
{
    int32_t d = ((int32_t)mv - cal.dac_offset_mv) * 2048L;
    return (uint16_t)(DAC_MID + (int16_t)(d / (int32_t)cal.dac_fs_mv));
}

/* The calibration's value of a word: offset + fs * (code - 2048) / 2048. */
static int16_t word_to_mv(uint16_t code)
{
    int32_t d = (int32_t)((int16_t)code - DAC_MID) * (int32_t)cal.dac_fs_mv;
    return (int16_t)(cal.dac_offset_mv + (int16_t)(d / 2048L));
}

static void cal_apply(void)
{
    int16_t off = cal.dac_offset_mv < 0 ? (int16_t)-cal.dac_offset_mv
                                        : cal.dac_offset_mv;
    int32_t reach = ((int32_t)cal.dac_fs_mv * 2047L) / 2048L - off;
    hard_limit_mv = (int16_t)(reach < RATING_MV ? reach : RATING_MV);
    zero_code = mv_to_word(0);
    na_q = (int16_t)(cal.current_na_per_count / 1000UL);
    na_r = (int16_t)(cal.current_na_per_count % 1000UL);
}

/* Parses the 20 calibration bytes by the protocol's own parser. */
static void cal_parse(const uint8_t *bytes, proto_cal_t *c)
{
    proto_frame_t f;
    proto_cmd_t cmd;
    uint8_t i, detail;
    f.ver = PROTO_VERSION;
    f.type = PROTO_SET_CALIBRATION;
    f.len = PROTO_LEN_SET_CALIBRATION;
    f.payload[0] = f.payload[1] = 0;
    for (i = 0; i < EE_CAL_LEN; i++)
        f.payload[2 + i] = bytes[i];
    proto_parse_cmd(&f, &cmd, &detail);
    *c = cmd.cal;
}

/* Reads and checks the EEPROM block; 1 and fills c if it is valid. */
static uint8_t ee_load(proto_cal_t *c)
{
    uint8_t img[EE_LEN];
    eeprom_read_block(img, (const void *)EE_ADDR, EE_LEN);
    if ((uint16_t)(img[0] | (img[1] << 8)) != EE_MAGIC || img[2] != EE_LAYOUT)
        return 0;
    if (proto_crc16(img, EE_LEN - 2u) !=
        (uint16_t)(img[EE_LEN - 2u] | (img[EE_LEN - 1u] << 8)))
        return 0;
    cal_parse(img + 3, c);
    return cal_in_range(c);
}

/* The block being written, one byte per tick (an EEPROM byte takes 3.4 ms
 * on the part: the tick never waits for it). */
static uint8_t ee_img[EE_LEN];
static uint8_t ee_pos;     /* next byte to write */
static uint8_t ee_pending; /* 1: writing; 2: written, to verify */

/* ---- Device state (main loop only) -------------------------------------- */
enum { STAGE_OFF, STAGE_ENABLING, STAGE_RUNNING };

static proto_decoder_t dec;
static uint16_t faults = PROTO_FAULT_RESET; /* latched; start disarmed */
static uint8_t stage = STAGE_OFF;
static uint8_t stage_ticks;   /* ticks since the enable started */
static uint8_t clamped;       /* the last SET_VOLTAGE exceeded the limit */
static uint8_t rx_bad;        /* a bad frame since the last telemetry */
static uint8_t rx_errors;     /* bad frames since reset, saturating */
static uint8_t rx_quiet;      /* ticks since the last byte */
static uint16_t ack;          /* seq of the last accepted command */
static int16_t commanded_mv;  /* the last SET_VOLTAGE, before clamping */
static uint16_t setpoint_code; /* the setpoint's word (clamped); the 0 V
                                * word unless the stage is running */
static uint16_t since_feed;   /* ms since the last SET_VOLTAGE/HEARTBEAT */
static uint16_t dac_code;     /* the word last written */
static int16_t applied_mv;    /* its value, 0 while the stage is not on */
static uint8_t monitor_skip;  /* ticks left without the monitor check */
static uint16_t tlm_seq;
static uint32_t t_us;
static uint16_t avcc_mv;

static uint16_t counts[NCH];  /* last valid read of each channel */
static uint8_t bad_reads[NCH];/* consecutive invalid reads */
static uint8_t oc_ticks, follow_ticks;
/* The current zero (see ZERO_TICKS): the valid reads of ticks
 * ZERO_SKIP_TICKS + 1 .. ZERO_END_TICK. */
typedef char zero_ticks_fit_uint8[(ZERO_END_TICK <= 255) ? 1 : -1];
static uint8_t boot_ticks;    /* ticks since the reset, while zeroing */
static uint8_t zeroing = 1;   /* the current zero not yet measured */
static uint32_t zero_sum;
static uint8_t zero_n;
static uint16_t current_zero = 2048;
static uint8_t zero_bad;      /* out of range: SENSE until the next reset */
static int32_t current_ua;
static int16_t measured_mv;

static void count_rx_error(void)
{
    rx_bad = 1;
    if (rx_errors != 255)
        rx_errors++;
}

/* A latched fault: the stage's enable stops at once (ARM held at its idle
 * high level, the charge pumps let go within 5 ms), the setpoint goes to 0 V. */
static void latch(uint16_t bits)
{
    faults |= bits;
    PORTB |= _BV(ARM_PIN);
    stage = STAGE_OFF;
    setpoint_code = zero_code;
}

static void send_error(uint8_t code, uint8_t detail)
{
    uint8_t out[PROTO_MAX_FRAME];
    count_rx_error();
    tx_frame(out, proto_encode_error(out, code, detail), ANSWER_RESERVE);
}

static void send_calibration(void)
{
    uint8_t out[PROTO_MAX_FRAME];
    proto_calibration_t c;
    c.cal_state = cal_state;
    c.dac_fs_mv = cal.dac_fs_mv;
    c.dac_offset_mv = cal.dac_offset_mv;
    c.current_na_per_count = cal.current_na_per_count;
    c.laser_min_um = cal.laser_min_um;
    c.laser_span_um = cal.laser_span_um;
    c.current_zero_counts = current_zero;
    c.readback_zero_counts = READBACK_ZERO;
    tx_frame(out, proto_encode_calibration(out, &c), ANSWER_RESERVE);
}

static void send_info(void)
{
    uint8_t out[PROTO_MAX_FRAME];
    proto_info_t info;
    info.fw_major = FW_MAJOR;
    info.fw_minor = FW_MINOR;
    info.board_id = cal.board_id;
    info.reset_cause = reset_cause;
    info.cal_state = cal_state;
    info.rating_mv = RATING_MV;
    info.hard_limit_mv = (uint16_t)hard_limit_mv;
    info.watchdog_ms = WATCHDOG_MS;
    info.hw_watchdog_ms = HW_WATCHDOG_MS;
    info.telemetry_hz = TELEMETRY_HZ;
    info.dac_bits = 12;
    info.adc_bits = 12;
    info.laser_full_scale = LASER_FULL_SCALE;
    info.overcurrent_ma = OVERCURRENT_MA;
    info.avcc_mv = avcc_mv;
    tx_frame(out, proto_encode_info(out, &info), ANSWER_RESERVE);
}

static void on_frame(const proto_frame_t *f, void *ctx)
{
    proto_cmd_t cmd;
    uint8_t detail = 0, err;
    (void)ctx;

    err = proto_parse_cmd(f, &cmd, &detail);
    if (err) {
        send_error(err, detail);
        return;
    }
    switch (cmd.type) {
    case PROTO_SET_VOLTAGE: {
        int16_t mv = cmd.mv;
        ack = cmd.seq;
        commanded_mv = mv;
        since_feed = 0;
        clamped = (mv > hard_limit_mv || mv < -hard_limit_mv);
        if (mv > hard_limit_mv)
            mv = hard_limit_mv;
        else if (mv < -hard_limit_mv)
            mv = (int16_t)-hard_limit_mv;
        /* Acknowledged but not applied while a latched fault is set or the
         * stage is not yet on. */
        if (!(faults & PROTO_FAULTS_LATCHED) && stage == STAGE_RUNNING)
            setpoint_code = mv_to_word(mv);
        break;
    }
    case PROTO_HEARTBEAT:
        ack = cmd.seq;
        since_feed = 0;
        break;
    case PROTO_GET_INFO:
        send_info();
        send_calibration();
        break;
    case PROTO_CLEAR_FAULTS: {
        uint16_t clear = PROTO_FAULTS_LATCHED;
        if (zeroing) { /* measuring the current zero */
            send_error(PROTO_ERR_REFUSED, PROTO_CLEAR_FAULTS);
            break;
        }
        ack = cmd.seq;
        if ((cmd.flags & PROTO_CLEAR_ACCEPT_DEFAULTS) && !cal_valid)
            cal_state = PROTO_CAL_ACCEPTED; /* until the next reset */
        if (!cal_valid && cal_state != PROTO_CAL_ACCEPTED)
            clear &= (uint16_t)~PROTO_FAULT_UNCALIBRATED;
        faults &= (uint16_t)~clear;
        /* Arming starts at the next tick whose conditions hold; a fault
         * whose cause persists latches again there. */
        setpoint_code = zero_code;
        commanded_mv = 0;
        clamped = 0;
        since_feed = 0; /* restart the command watchdog */
        break;
    }
    case PROTO_SET_CALIBRATION: {
        uint8_t i;
        const uint8_t *p = f->payload + 2;
        if (!(faults & PROTO_FAULTS_LATCHED) || ee_pending ||
            !cal_in_range(&cmd.cal)) {
            send_error(PROTO_ERR_REFUSED, PROTO_SET_CALIBRATION);
            break;
        }
        ack = cmd.seq;
        ee_img[0] = (uint8_t)EE_MAGIC;
        ee_img[1] = (uint8_t)(EE_MAGIC >> 8);
        ee_img[2] = EE_LAYOUT;
        for (i = 0; i < EE_CAL_LEN; i++)
            ee_img[3 + i] = p[i];
        {
            uint16_t crc = proto_crc16(ee_img, EE_LEN - 2u);
            ee_img[EE_LEN - 2u] = (uint8_t)crc;
            ee_img[EE_LEN - 1u] = (uint8_t)(crc >> 8);
        }
        ee_pos = 0;
        ee_pending = 1; /* CALIBRATION answers once it is written */
        break;
    }
    }
}

/* One step of the EEPROM write, from the tick: a byte when the EEPROM is
 * free (the tick never waits for it). */
static void ee_step(void)
{
    if (ee_pending != 1 || (EECR & _BV(EEPE)))
        return;
    eeprom_update_byte((uint8_t *)(EE_ADDR + ee_pos), ee_img[ee_pos]);
    if (++ee_pos == EE_LEN)
        ee_pending = 2;
}

/* The block written: read it back and take it into use, from the main loop
 * (~6 000 cycles with the CALIBRATION answer: not the tick's business). */
static void ee_finish(void)
{
    proto_cal_t c;
    ee_pending = 0;
    if (!ee_load(&c)) {
        send_error(PROTO_ERR_REFUSED, PROTO_SET_CALIBRATION);
        return;
    }
    cal = c;
    cal_valid = 1;
    cal_state = PROTO_CAL_CALIBRATED;
    cal_apply();
    /* disarmed (SET_CALIBRATION is refused otherwise): the 0 V word of the
     * new calibration from the next tick */
    setpoint_code = zero_code;
    send_calibration();
}

static int16_t abs16(int16_t x)
{
    return x < 0 ? (int16_t)-x : x;
}

static void tick(void)
{
    uint8_t ch, invalid = 0;
    uint16_t latched;
    uint16_t code;

    PORTB |= _BV(TICK_PIN);
    t_us += 1000u;

    /* 1. The four channels. An invalid read keeps the channel's last valid
     * value for telemetry and skips the checks that use it this tick. */
    for (ch = 0; ch < NCH; ch++) {
        uint16_t r = adc_read(ch);
        if (r == ADC_INVALID) {
            invalid |= (uint8_t)(1u << ch);
            if (bad_reads[ch] != 255)
                bad_reads[ch]++;
        } else {
            bad_reads[ch] = 0;
            counts[ch] = r;
        }
    }

    /* The current zero, from the first tick after the reset (disarmed). */
    if (zeroing) {
        boot_ticks++;
        if (boot_ticks > ZERO_SKIP_TICKS && !(invalid & (1u << CH_CURRENT))) {
            zero_sum += counts[CH_CURRENT];
            zero_n++;
        }
        if (boot_ticks == ZERO_END_TICK) {
            uint16_t z0 = 0;
            if (zero_n)
                z0 = (uint16_t)((zero_sum + zero_n / 2u) / zero_n);
            /* kept (CALIBRATION reports it) even when out of range: then
             * SENSE holds the stage off until the next reset */
            current_zero = z0;
            if (abs16((int16_t)(z0 - 2048)) > ZERO_TOL_COUNTS)
                zero_bad = 1;
            zeroing = 0;
        }
    }

    {
        /* current_ua = (counts - zero) * na_per_count / 1000, as
         * d * q + d * r / 1000 (no 64-bit product: |d| <= 2148) */
        int16_t d = (int16_t)(counts[CH_CURRENT] - current_zero);
        current_ua = (int32_t)d * na_q + ((int32_t)d * na_r) / 1000L;
        measured_mv = (int16_t)(2 * ((int16_t)counts[CH_READBACK] -
                                     READBACK_ZERO));
    }

    /* 2. The checks, against the word of the previous tick. */
    for (ch = 0; ch < NCH; ch++)
        if (bad_reads[ch] >= SENSE_TICKS)
            latch(PROTO_FAULT_SENSE);
    if (zero_bad)
        latch(PROTO_FAULT_SENSE);

    if (!(invalid & (1u << CH_CURRENT))) {
        if (current_ua > OVERCURRENT_UA || current_ua < -OVERCURRENT_UA) {
            if (++oc_ticks >= OVERCURRENT_TICKS) {
                oc_ticks = OVERCURRENT_TICKS;
                latch(PROTO_FAULT_OVERCURRENT);
            }
        } else
            oc_ticks = 0;
    }

    if (monitor_skip)
        monitor_skip--;
    else if (!(invalid & (1u << CH_MONITOR)) &&
             abs16((int16_t)((int16_t)counts[CH_MONITOR] -
                             word_vdac_mv(dac_code))) > MONITOR_TOL_MV)
        latch(PROTO_FAULT_DAC);

    if (stage == STAGE_RUNNING && !(invalid & (1u << CH_READBACK))) {
        int16_t a = abs16(applied_mv);
        if (abs16((int16_t)(measured_mv - applied_mv)) >
            FOLLOW_TOL_MV + a / 20) {
            if (++follow_ticks >= READBACK_TICKS) {
                follow_ticks = 0;
                latch(PROTO_FAULT_DAC);
            }
        } else
            follow_ticks = 0;
    } else
        follow_ticks = 0;

    /* The command watchdog, while armed. A feed lands between two ticks, so
     * at the k-th tick after it since_feed = k and k - 1 < silence <= k ms:
     * tripping when it exceeds WATCHDOG_MS trips after 100..101 ms. */
    if (since_feed < 0xFFFFu)
        since_feed++;
    if (since_feed > WATCHDOG_MS && !(faults & PROTO_FAULTS_LATCHED))
        latch(PROTO_FAULT_WATCHDOG);

    /* Arming: nothing latched, the 0 V word written, the DAC's output where
     * it should be, the strip's terminals near 0 V. */
    latched = faults & PROTO_FAULTS_LATCHED;
    if (!latched) {
        if (stage == STAGE_OFF) {
            if (dac_code == zero_code && !(invalid & ((1u << CH_MONITOR) |
                                                      (1u << CH_READBACK))) &&
                abs16((int16_t)((int16_t)counts[CH_MONITOR] -
                                word_vdac_mv(zero_code))) <= MONITOR_TOL_MV &&
                abs16(measured_mv) < ARM_MEASURED_MV) {
                stage = STAGE_ENABLING;
                stage_ticks = 0;
                setpoint_code = zero_code;
            }
        } else if (stage == STAGE_ENABLING) {
            if (++stage_ticks >= STAGE_SETTLE_TICKS)
                stage = STAGE_RUNNING;
        }
    }

    /* 3. The new word, 4. written (every tick: a word lost to a glitch
     * lasts 1 ms at most). */
    code = stage == STAGE_RUNNING ? setpoint_code : zero_code;
    if (dac_write(code)) {
        if (code != dac_code)
            monitor_skip = MONITOR_SKIP_TICKS;
        dac_code = code;
    }
    /* The 0 V word reads 0 (it is within half a step of 0 V by the
     * calibration): a host waiting for 0 V applied sees it. */
    applied_mv = (stage == STAGE_RUNNING && dac_code != zero_code)
                     ? word_to_mv(dac_code)
                     : 0;

    /* 5. The stage's enable: an edge every tick while it should be on. */
    if (stage != STAGE_OFF)
        PINB = _BV(ARM_PIN); /* toggles */
    else
        PORTB |= _BV(ARM_PIN); /* idle high, as the board's pull-up holds it */

    /* 6. Telemetry. */
    {
        uint8_t out[PROTO_MAX_FRAME];
        proto_telemetry_t t;
        t.seq = tlm_seq++;
        t.t_us = t_us;
        t.ack = ack;
        t.commanded_mv = commanded_mv;
        t.applied_mv = applied_mv;
        t.measured_mv = measured_mv;
        t.current_ua = current_ua;
        t.laser_adc = counts[CH_LASER];
        t.dac_code = dac_code;
        t.faults = (uint16_t)(faults | (clamped ? PROTO_FAULT_CLAMPED : 0) |
                              (rx_bad ? PROTO_FAULT_RX_ERROR : 0) |
                              (stage == STAGE_RUNNING ? PROTO_FAULT_STAGE_ON
                                                      : 0));
        t.rx_errors = rx_errors;
        if (tx_frame(out, proto_encode_telemetry(out, &t), 0))
            rx_bad = 0; /* reported */
    }

    ee_step();
    if (dec.n && rx_quiet < 255)
        rx_quiet++;

    /* 7. The hardware watchdog: fed here and nowhere else. */
    wdt_reset();
    PORTB &= (uint8_t)~_BV(TICK_PIN);
}

static void hw_init(void)
{
    /* Port B: ARM (PB1) high before it becomes an output (the board's 100k
     * pull-up holds it high in reset: configuring the pin makes no edge; no
     * edges, stage off); DAC /CS (PB2) high before it becomes an output; MOSI,
     * SCK; PB0 the tick test point. SPI master, mode 0, f/2 = 8 MHz (MCP4921:
     * 20 MHz max). SS (PB2) is an output, so the SPI stays master. */
    PORTB |= _BV(DAC_CS) | _BV(ARM_PIN);
    DDRB |= _BV(TICK_PIN) | _BV(ARM_PIN) | _BV(DAC_CS) | _BV(PB3) | _BV(PB5);
    SPCR = _BV(SPIE) | _BV(SPE) | _BV(MSTR);
    SPSR = _BV(SPI2X);

    /* Port D: the MCP3208. /CS high, CLK low, DIN low; DOUT an input
     * without the internal pull-up (the board's 10k does it). */
    PORTD = (uint8_t)((PORTD & ~(_BV(ADC_CLK) | _BV(ADC_DIN) | _BV(ADC_DOUT))) |
                      _BV(ADC_CS));
    DDRD = (uint8_t)((DDRD & ~_BV(ADC_DOUT)) | _BV(ADC_CS) | _BV(ADC_CLK) |
                     _BV(ADC_DIN));

    /* UART0: 500 000 baud = 16 MHz / (8 * (3 + 1)) with U2X; 8N1. U2X and
     * the frame format go first: simavr derives its byte time when UBRR is
     * written (the real part does not care about the order). */
    UCSR0A = _BV(U2X0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UBRR0 = 3;
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    /* Timer1 CTC: 16 MHz / 64 / 250 = 1 kHz. */
    OCR1A = 249;
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10);
    TIMSK1 = _BV(OCIE1A);
}

int main(void)
{
    /* MCUSR was taken and the hardware watchdog set in .init3. */
    proto_decoder_init(&dec);
    cal_defaults(&cal);
    if (ee_load(&cal)) {
        cal_valid = 1;
        cal_state = PROTO_CAL_CALIBRATED;
    } else {
        cal_defaults(&cal);
        faults |= PROTO_FAULT_UNCALIBRATED;
    }
    cal_apply();
    setpoint_code = zero_code;

    avcc_mv = measure_avcc();
    hw_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    /* The DAC's 0 V word (it powers up at code 0); the stage stays off. */
    dac_write(zero_code);
    while (spi_state)
        ;
    dac_code = zero_code;
    monitor_skip = MONITOR_SKIP_TICKS;
    wdt_reset(); /* the boot is done: from here only the tick feeds it */

    for (;;) {
        uint8_t lost;
        /* Input waits while a tick is due: the tick (checks, DAC, enable,
         * telemetry, watchdog) must not starve behind a flood of bytes; the
         * ring holds them meanwhile (and counts an overflow if it cannot). */
        while (rx_tail != rx_head && !tick_pending) {
            uint16_t bad = dec.bad_frames;
            uint8_t b = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
            rx_quiet = 0;
            proto_decoder_push(&dec, b, on_frame, 0);
            while (bad != dec.bad_frames) { /* header or CRC */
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

        if (ee_pending == 2 && !(EECR & _BV(EEPE))) {
            ee_finish();
            continue;
        }

        /* The line idle with bytes held: an incomplete candidate there is a
         * false one (the third tick without a byte: 2 to 3 ms of silence). */
        if (dec.n && rx_quiet >= RX_IDLE_TICKS && rx_tail == rx_head) {
            uint16_t bad = dec.bad_frames;
            proto_decoder_idle(&dec, on_frame, 0);
            while (bad != dec.bad_frames) {
                bad++;
                count_rx_error();
            }
            continue;
        }

        /* Sleep until the next interrupt (byte or tick). The check and the
         * sleep are atomic: sei takes effect after sleep_cpu. */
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
