/*
 * rigsim: the drive's firmware under simavr, in real time, with the
 * reference drive v2's analog side modelled and the host link on a
 * pseudo-terminal.
 *
 *   rigsim [--link PATH] [--eeprom FILE] [--strip-ohm R | --dummy-ohm R] [--duration S]
 *          [--start-on-input] [--trace] [--verbose]
 *          [--open-circuit-after S] [--short-after S] [--dac-stuck-after S]
 *          [--dac-shutdown-after S] [--adc-dead-after S] [--hang-after S]
 *          [--brownout-after S [--brownout-ms MS]] [--reset-after S]
 *          [--stage-dead-after S] [--readback-offset-after S MV]
 *          [--current-offset-after S MA] firmware.elf
 *
 * - Loads the ELF into an ATmega328P at 16 MHz (AVCC = AREF = 5 V); the
 *   first boot is a power-on reset (MCUSR = PORF).
 * - UART0 <-> a pseudo-terminal (raw). "pty: /dev/pts/N" goes to stderr and
 *   PATH, if given, becomes a symlink to it. --start-on-input holds the MCU
 *   (in reset) until the host's first byte arrives, so a host can see the
 *   boot from its first millisecond.
 * - The board (the board notes, docs/rig-wiring.md):
 *   DAC: MCP4921 words from the SPI and /CS on PB2; VDD = VREF = 3.000 V:
 *     V_dac = clamp(3.0 V * code / 4096 * gain, 0, 3.0 V); shut down, its
 *     output is 500k to ground and the board's 100k/100k divider from 3.0 V
 *     holds it at V_MID_SHDN (1.364 V). It powers up at code 0.
 *   ARM (PB1) and the charge pump: the stage turns on PUMP_ON_MS after ARM
 *     edges began (edges at most PUMP_GAP_MS apart) and off PUMP_OFF_MS after
 *     the last edge. On: V_out = 1.96 * (V_dac - 1.5 V) through relay K1's NO
 *     contact, the op-amp's current limited to +-1.6 A; off: the strip's +
 *     terminal goes through K1's NC contact and 10 ohm to its - terminal.
 *   Strip: i = (v - v_c) / (R_s + 0.1 ohm shunt), C dv_c/dt = i - v_c / R_p,
 *     R_s = --strip-ohm (20), C = 20 mF, R_p = 500 ohm; tip_mm first order
 *     towards 6 mm/V * (the strip's terminal voltage), tau = 0.114 s.
 *     --short-after: 0.05 ohm across the strip's terminals (the op-amp's
 *     limit holds it at 1.5 A); --open-circuit-after: the strip is gone.
 *     --stage-dead-after: the stage does not follow: the op-amp's output
 *     sits at 0 V (it still sinks and sources, within its limit) while the
 *     charge pump, relay K1, the DAC and its monitor work as before.
 *   ADC: MCP3208 bit-banged on PD4 (/CS), PD5 (CLK), PD6 (DIN), PD7 (DOUT,
 *     10k pull-up: reads 1 when the ADC does not drive it); VREF 4.096 V:
 *     CH0 2.048 V + 1 V/A * i, CH1 2.048 V + V_strip+ / 2, CH2 0.8192 *
 *     V_laser (0..5 V over -10..+10 mm), CH3 V_dac, CH4..7 0 V.
 *     --readback-offset-after S MV: MV millivolts added to CH1's input from
 *     S on (MV counts; 2 * MV at the strip), e.g. a drifted reference in
 *     the read-back amplifier; S = 0: present from the power-on.
 *     --current-offset-after S MA: an offset of MA milliamps (MA mV, MA
 *     counts) at CH0's input from S on, e.g. the shunt amplifier's;
 *     S = 0: present from the power-on.
 *   PB0: the firmware's tick test point: rigsim times the ticks.
 * - --eeprom FILE: the EEPROM's 1 KB, loaded at start if FILE exists, and
 *   written back whenever the firmware changed it and at exit.
 * - Faults at S seconds from the start (sim time), each reported on stderr
 *   as "rigsim: event=..." lines (key=value, machine-readable): the onset,
 *   the stage going off and the time from the onset (and, for dac-stuck,
 *   from the first word the DAC did not apply), and MCU resets with their
 *   cause.
 * - Runs the MCU in 1 ms chunks, each ended by sleeping until its wall-clock
 *   deadline, so telemetry comes out at the firmware's real 1 kHz. Times in
 *   events are simulated time (MCU cycles, plus the time it was held in
 *   reset), which the host's scheduling does not blur.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_eeprom.h"
#include "avr_ioport.h"
#include "avr_spi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"

#include "protocol.h"

#define F_CPU 16000000u
#define CHUNK_NS 1000000ull /* 1 ms of MCU time per chunk */
#define CHUNK_CYCLES (F_CPU / 1000u)
#define SUBSTEPS 10 /* model steps per chunk */
#define SUB_CYCLES (CHUNK_CYCLES / SUBSTEPS)

#define MCUSR_ADDR 0x54 /* data address on the ATmega328P */
#define PORF_BIT 0x01
#define EXTRF_BIT 0x02
#define BORF_BIT 0x04
#define WDRF_BIT 0x08

/* ---- The board ------------------------------------------------------------ */
#define V_REF3 3.000    /* the DAC's VDD and VREF */
#define V_MID 1.500     /* the stage's mid reference */
#define STAGE_G 1.96    /* 2 * 0.98 (hardware/README.md: R2/R1 = 19.6k/10.0k) */
/* Shut down, the DAC's output is 500k to ground; the board's 100k to 3.0 V
 * and 100k to ground hold it at 3.0 * (100k || 500k) / (100k + 100k || 500k) */
#define R_PAR_K (100.0 * 500.0 / (100.0 + 500.0))
#define V_MID_SHDN (V_REF3 * R_PAR_K / (100.0 + R_PAR_K)) /* 1.3636 V */
#define I_LIMIT 1.6     /* A, the OPA548's limit (R9 = 30.9 k) */
#define R_SHUNT 0.1
#define R_DISCHARGE 0.05 /* K1's NC contacts short the strip (hardware/README.md) */
#define C_STRIP 0.020
#define R_P 500.0
#define R_S_SHORT 0.05
#define K_MM_PER_V 6.0
#define TAU_S 0.114
#define LASER_MM_RANGE 10.0 /* +-10 mm over 0..5 V */
#define AVCC_MV 5000

/* The charge pump and relay K1. These two (and the gap) are the model's
 * assumptions from the board notes ("on <= 8 ms, off <= 5 ms"); they come
 * from hardware/spice (the ngspice deck of the charge pump), to be reconciled
 * with its measured numbers. */
#define PUMP_ON_MS 3.0  /* on this long after ARM edges began (ngspice: 3.0-3.2 ms) */
#define PUMP_OFF_MS 4.5 /* off this long after the last edge (ngspice: strip shorted 4.4 ms nominal, 3.6-6.4 ms over the corners) */
#define PUMP_GAP_MS 2.0 /* edges further apart than this restart the count */

static avr_t *avr;
static avr_cycle_count_t held_cycles; /* simulated time the MCU did not run */
static int verbose, trace;

static double now_s(void)
{
    return (double)(avr->cycle + held_cycles) / F_CPU;
}

static double clampd(double x, double lo, double hi)
{
    return x < lo ? lo : x > hi ? hi : x;
}

static void event(const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "rigsim: event=");
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

/* ---- Faults ---------------------------------------------------------------- */
enum {
    F_OPEN, F_SHORT, F_DAC_STUCK, F_DAC_SHUTDOWN, F_ADC_DEAD, F_HANG,
    F_BROWNOUT, F_RESET, F_STAGE_DEAD, F_READBACK_OFFSET, F_CURRENT_OFFSET,
    NFAULTS
};
static struct fault {
    const char *name;
    double after;        /* s; < 0: never */
    int active;
    double at;           /* when it began (sim time) */
    int safe_reported;   /* its stage-off line was printed */
    int reset_reported;
    double first_ignored; /* dac-stuck: the first word not applied; < 0 none */
} faults[NFAULTS] = {
    {"open-circuit", -1, 0, 0, 0, 0, -1}, {"short", -1, 0, 0, 0, 0, -1},
    {"dac-stuck", -1, 0, 0, 0, 0, -1},    {"dac-shutdown", -1, 0, 0, 0, 0, -1},
    {"adc-dead", -1, 0, 0, 0, 0, -1},     {"hang", -1, 0, 0, 0, 0, -1},
    {"brownout", -1, 0, 0, 0, 0, -1},     {"reset", -1, 0, 0, 0, 0, -1},
    {"stage-dead", -1, 0, 0, 0, 0, -1},   {"readback-offset", -1, 0, 0, 0, 0, -1},
    {"current-offset", -1, 0, 0, 0, 0, -1},
};
static double brownout_ms = 50;
static double readback_offset_mv; /* --readback-offset-after's MV */
static double current_offset_ma;  /* --current-offset-after's MA */
static double strip_ohm = 20;
static int dummy; /* --dummy-ohm: a resistor, no capacitance (calibration, bring-up) */

/* ---- The charge pump ------------------------------------------------------- */
static struct {
    int level;         /* ARM's last output level */
    int have_edge;
    double run_start;  /* first edge of the present run (gaps <= PUMP_GAP) */
    double last_edge;
    int on;
    double on_at, off_at;
} pump;

/* ---- The DAC ----------------------------------------------------------------- */
static struct {
    uint16_t code;
    int gain2;   /* /GA = 0 */
    int shdn;    /* /SHDN = 0 */
    unsigned writes;
} dac;

static double dac_vdac(void)
{
    if (faults[F_DAC_SHUTDOWN].active || dac.shdn)
        return V_MID_SHDN;
    return clampd(V_REF3 * dac.code / 4096.0 * (dac.gain2 ? 2.0 : 1.0), 0.0,
                  V_REF3);
}

static double stage_vout(void)
{
    if (faults[F_STAGE_DEAD].active)
        return 0.0; /* the op-amp's output does not follow */
    return STAGE_G * (dac_vdac() - V_MID);
}

/* ---- The strip -------------------------------------------------------------- */
static struct {
    double v_c;      /* capacitor */
    double i_shunt;  /* through the 0.1 ohm shunt (the ADC's current) */
    double i_strip;  /* into the strip's + terminal */
    double v_plus;   /* the strip's + terminal, after the relay */
    double tip_mm;
    double peak_a;   /* |i_shunt|, largest */
} w;

/*
 * The network across the strip's terminals (V_t = V+ - V-): the strip
 * (R_s in series with C at v_c; gone when open), a short (R_S_SHORT across
 * the terminals, after --short-after), and with the stage off K1's NC
 * contact (10 ohm). Stage on: the op-amp drives V+ = V_out, the current
 * returns through the 0.1 ohm shunt (V- = 0.1 i), limited to +-1.5 A (then
 * V+ is what the limit allows). Stage off: no current in the shunt.
 */
static void model_step(double dt)
{
    double g_s = faults[F_OPEN].active ? 0.0 : 1.0 / strip_ohm;
    double g_sh = faults[F_SHORT].active ? 1.0 / R_S_SHORT : 0.0;
    double v_t;
    if (pump.on) {
        double v = stage_vout();
        if (g_s + g_sh == 0.0) { /* nothing connected */
            v_t = v;
            w.i_shunt = 0;
        } else {
            /* (v - V_t) / R_shunt = V_t g_sh + (V_t - v_c) g_s */
            double g_r = 1.0 / R_SHUNT;
            double i;
            v_t = (g_r * v + g_s * w.v_c) / (g_r + g_sh + g_s);
            i = (v - v_t) * g_r;
            if (fabs(i) > I_LIMIT) {
                i = i > 0 ? I_LIMIT : -I_LIMIT;
                v_t = (i + g_s * w.v_c) / (g_sh + g_s);
            }
            w.i_shunt = i;
        }
        w.v_plus = v_t + R_SHUNT * w.i_shunt;
    } else {
        double g_nc = 1.0 / R_DISCHARGE;
        v_t = g_s * w.v_c / (g_nc + g_sh + g_s);
        w.i_shunt = 0;
        w.v_plus = v_t; /* V- at ground: no current in the shunt */
    }
    w.i_strip = (v_t - w.v_c) * g_s;
    if (!dummy)
        w.v_c += dt * (w.i_strip - w.v_c / R_P) / C_STRIP;
    /* the tip follows the strip's own voltage (its capacitor's, open) */
    w.tip_mm += dt * (K_MM_PER_V * (g_s > 0 ? v_t : w.v_c) - w.tip_mm) /
                TAU_S;
    if (fabs(w.i_shunt) > w.peak_a)
        w.peak_a = fabs(w.i_shunt);
}

/* ---- Events tied to the stage ------------------------------------------------ */
static void report_safe(double off_t)
{
    int f;
    for (f = 0; f < NFAULTS; f++) {
        struct fault *x = &faults[f];
        if (!x->active || x->safe_reported || f == F_OPEN)
            continue;
        x->safe_reported = 1;
        if (x->first_ignored >= 0)
            event("fault-safe fault=%s onset=%.6f off=%.6f ms=%.3f "
                  "first_ignored=%.6f ms_after_ignored=%.3f",
                  x->name, x->at, off_t, (off_t - x->at) * 1e3,
                  x->first_ignored, (off_t - x->first_ignored) * 1e3);
        else
            event("fault-safe fault=%s onset=%.6f off=%.6f ms=%.3f", x->name,
                  x->at, off_t, (off_t - x->at) * 1e3);
    }
}

static void pump_update(double t)
{
    if (pump.on) {
        if (!pump.have_edge || t - pump.last_edge > PUMP_OFF_MS / 1e3) {
            pump.on = 0;
            pump.off_at = pump.last_edge + PUMP_OFF_MS / 1e3;
            event("stage-off t=%.6f", pump.off_at);
            report_safe(pump.off_at);
        }
    } else if (pump.have_edge && t - pump.last_edge <= PUMP_GAP_MS / 1e3 &&
               t - pump.run_start >= PUMP_ON_MS / 1e3) {
        double v = stage_vout();
        pump.on = 1;
        pump.on_at = pump.run_start + PUMP_ON_MS / 1e3;
        event("stage-on t=%.6f vout=%+.4f", pump.on_at, v);
        /* The firmware's promise: the stage comes on only at 0 V. */
        if (fabs(v) > 0.001)
            fprintf(stderr,
                    "rigsim: warning: stage enabled while V_out = %+.4f V "
                    "(|V_out| > 1 mV) at %.6f s\n",
                    v, pump.on_at);
    }
}

static void arm_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    int level = value & 1;
    double t = now_s();
    (void)irq;
    (void)param;
    if (level == pump.level)
        return;
    pump.level = level;
    if (!pump.have_edge || t - pump.last_edge > PUMP_GAP_MS / 1e3)
        pump.run_start = t;
    pump.last_edge = t;
    pump.have_edge = 1;
}

/* ---- MCP4921 on SPI, /CS = PB2 --------------------------------------------- */
static int dac_cs_low = 0, spi_bytes;
static uint16_t spi_word;

static void dac_latch(uint16_t word)
{
    uint16_t code = word & 0x0FFFu;
    int gain2 = !(word & 0x2000u), shdn = !(word & 0x1000u);
    if (word & 0x8000u)
        return; /* MCP4921: bit 15 set = ignore this command */
    dac.writes++;
    if (faults[F_DAC_STUCK].active) {
        struct fault *x = &faults[F_DAC_STUCK];
        if (x->first_ignored < 0 &&
            (code != dac.code || gain2 != dac.gain2 || shdn != dac.shdn)) {
            x->first_ignored = now_s();
            event("dac-word-ignored t=%.6f code=%u held=%u", x->first_ignored,
                  code, dac.code);
        }
        return;
    }
    dac.code = code;
    dac.gain2 = gain2;
    dac.shdn = shdn;
}

static void dac_cs_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    int low = !(value & 1);
    (void)irq;
    (void)param;
    if (low && !dac_cs_low) {
        spi_bytes = 0;
        spi_word = 0;
    } else if (!low && dac_cs_low) {
        if (spi_bytes == 2)
            dac_latch(spi_word); /* /LDAC tied low: latch on /CS rising */
    }
    dac_cs_low = low;
}

static void spi_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (dac_cs_low) {
        spi_word = (uint16_t)((spi_word << 8) | (value & 0xFFu));
        spi_bytes++;
    }
}

/* ---- MCP3208 on PD4..PD7 ---------------------------------------------------- */
static avr_irq_t *dout_irq;
static struct {
    int cs, clk, din;   /* the MCU's pin levels as the ADC sees them */
    int started;        /* the start bit was clocked in */
    int cfg_bits;       /* SGL D2 D1 D0 clocked in */
    uint8_t cfg;
    int falls;          /* falling edges after the configuration */
    uint16_t sample;
    int dout;
    avr_cycle_count_t last_edge;
    avr_cycle_count_t min_hi, min_lo;
    unsigned long conversions;
} adc = {1, 0, 0, 0, 0, 0, 0, 0, 1, 0, ~0ull, ~0ull, 0};

static void set_dout(int level)
{
    if (faults[F_ADC_DEAD].active)
        level = 1; /* floats: the 10k pull-up */
    adc.dout = level;
    avr_raise_irq(dout_irq, (uint32_t)level);
}

static uint16_t volts_to_counts(double v)
{
    double n = floor(v * 1000.0 + 0.5); /* 4.096 V / 4096: 1 mV per count */
    return (uint16_t)clampd(n, 0, 4095);
}

static uint16_t adc_channel(int ch)
{
    switch (ch) {
    case 0: {
        double off = faults[F_CURRENT_OFFSET].active ? current_offset_ma / 1e3
                                                      : 0.0;
        return volts_to_counts(2.048 + 1.0 * w.i_shunt + off);
    }
    case 1: {
        double off = faults[F_READBACK_OFFSET].active ? readback_offset_mv / 1e3
                                                       : 0.0;
        return volts_to_counts(2.048 + w.v_plus / 2.0 + off);
    }
    case 2: {
        double vl = clampd(2.5 + w.tip_mm * 2.5 / LASER_MM_RANGE, 0.0, 5.0);
        return volts_to_counts(0.8192 * vl);
    }
    case 3: return volts_to_counts(dac_vdac());
    default: return 0;
    }
}

static void adc_cs_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    int cs = value & 1;
    (void)irq;
    (void)param;
    if (cs == adc.cs)
        return;
    adc.cs = cs;
    adc.started = adc.cfg_bits = adc.falls = 0;
    set_dout(1); /* not driven either way: the pull-up */
}

static void adc_din_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    adc.din = value & 1;
}

static void adc_clk_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    int clk = value & 1;
    avr_cycle_count_t c = avr->cycle, half;
    (void)irq;
    (void)param;
    if (clk == adc.clk)
        return;
    adc.clk = clk;
    if (adc.cs) /* not selected: the ADC ignores the clock */
        return;
    half = c - adc.last_edge;
    adc.last_edge = c;
    if (clk) { /* rising: the ADC samples DIN */
        if (half < adc.min_lo)
            adc.min_lo = half;
        if (!adc.started) {
            if (adc.din)
                adc.started = 1;
        } else if (adc.cfg_bits < 4) {
            adc.cfg = (uint8_t)((adc.cfg << 1) | adc.din);
            adc.cfg_bits++;
        }
        return;
    }
    /* falling: the ADC drives DOUT */
    if (half < adc.min_hi)
        adc.min_hi = half;
    if (adc.cfg_bits < 4)
        return;
    adc.falls++;
    if (adc.falls == 2) { /* the end of the sample: the null bit */
        int ch = adc.cfg & 0x07;
        adc.sample = (adc.cfg & 0x08) ? adc_channel(ch) : 0; /* SGL only */
        adc.conversions++;
        set_dout(0);
    } else if (adc.falls >= 3 && adc.falls <= 14) {
        set_dout((adc.sample >> (14 - adc.falls)) & 1);
    } else if (adc.falls > 14) {
        set_dout(0);
    }
}

/* ---- The tick test point (PB0) ---------------------------------------------- */
static struct {
    int level;
    avr_cycle_count_t start, max;
    double sum;
    unsigned long n, max_at; /* max_at: the tick (since the last reset) */
    unsigned long since_reset;
} tickp;

static void tick_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    int level = value & 1;
    (void)irq;
    (void)param;
    if (level == tickp.level)
        return;
    tickp.level = level;
    if (level)
        tickp.start = avr->cycle;
    else if (tickp.start) {
        avr_cycle_count_t d = avr->cycle - tickp.start;
        tickp.since_reset++;
        if (d > tickp.max) {
            tickp.max = d;
            tickp.max_at = tickp.since_reset;
        }
        tickp.sum += (double)d;
        tickp.n++;
    }
}

/* ---- UART0 <-> pseudo-terminal -------------------------------------------- */
static uint8_t rx_q[4096]; /* host -> MCU, waiting for room in the UART */
static size_t rx_r, rx_w;
static uint8_t tx_q[4096]; /* MCU -> host, written once per chunk */
static size_t tx_n;
static int uart_xoff = 1; /* no room until the firmware enables RX */
/* The wire's pace: 500 000 baud, 8N1 = 10 bits = 320 cycles a byte. simavr's
 * UART would otherwise hand a firmware two bytes per byte time from its
 * FIFO (it models the 2-byte receive buffer that way), i.e. twice the line
 * rate, which no real link delivers. */
#define RX_BYTE_CYCLES (F_CPU / 500000u * 10u)
static avr_cycle_count_t rx_next;
static avr_irq_t *uart_in;
static unsigned long tx_dropped;

/* --trace: bursts of host bytes (delivered to the UART), and what the
 * telemetry acknowledges, in sim time. */
static struct {
    int open;
    double start, last;
    unsigned long n;
} burst;
static proto_decoder_t tx_dec;
static int have_tlm;
static uint16_t last_ack, last_faults;

static void on_tx_frame(const proto_frame_t *f, void *ctx)
{
    proto_telemetry_t t;
    (void)ctx;
    if (proto_parse_telemetry(f, &t))
        return;
    /* the frame's last byte is leaving the MCU now */
    if (!have_tlm || t.ack != last_ack || t.faults != last_faults) {
        event("tlm t=%.6f t_us=%lu ack=%u applied=%d measured=%d "
              "faults=0x%04x",
              now_s(), (unsigned long)t.t_us, t.ack, t.applied_mv,
              t.measured_mv, t.faults);
        have_tlm = 1;
        last_ack = t.ack;
        last_faults = t.faults;
    }
}

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (tx_n < sizeof tx_q)
        tx_q[tx_n++] = (uint8_t)value;
    else
        tx_dropped++;
    if (trace)
        proto_decoder_push(&tx_dec, (uint8_t)value, on_tx_frame, 0);
}

static void uart_xon_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value)
        uart_xoff = 0;
}

static void uart_xoff_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uart_xoff = value ? 1 : 0;
}

static int pty_master = -1, pty_hold = -1;

static int pty_open(char *name, size_t cap)
{
    struct termios t;
    const char *slave;
    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master))
        return -1;
    slave = ptsname(pty_master);
    if (!slave)
        return -1;
    snprintf(name, cap, "%s", slave);
    /* Hold the slave open: the line settings stay raw, and reading the master
     * does not fail with EIO while no host is connected. */
    pty_hold = open(slave, O_RDWR | O_NOCTTY);
    if (pty_hold < 0 || tcgetattr(pty_hold, &t))
        return -1;
    cfmakeraw(&t);
    cfsetispeed(&t, B500000);
    cfsetospeed(&t, B500000);
    if (tcsetattr(pty_hold, TCSANOW, &t))
        return -1;
    return fcntl(pty_master, F_SETFL, O_NONBLOCK);
}

static void pty_pump(void)
{
    /* MCU -> host. With nobody reading, the pty buffer fills and the rest is
     * dropped, as bytes on a serial line with nothing attached. */
    if (tx_n) {
        ssize_t k = write(pty_master, tx_q, tx_n);
        if (k < 0)
            k = 0;
        tx_dropped += tx_n - (size_t)k;
        tx_n = 0;
    }
    /* host -> MCU queue (compacted when empty). */
    if (rx_r == rx_w)
        rx_r = rx_w = 0;
    if (rx_w < sizeof rx_q) {
        ssize_t k = read(pty_master, rx_q + rx_w, sizeof rx_q - rx_w);
        if (k > 0)
            rx_w += (size_t)k;
    }
}

/* ---- EEPROM persistence ------------------------------------------------------ */
static const char *eeprom_path;
static uint8_t *ee_live; /* simavr's own buffer */
static uint8_t ee_saved[1024];
static unsigned ee_size;

static void eeprom_setup(void)
{
    avr_eeprom_desc_t d;
    FILE *fp;
    memset(&d, 0, sizeof d);
    d.ee = 0; /* ask for simavr's buffer itself */
    d.offset = 0;
    d.size = 1024;
    avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);
    ee_live = d.ee;
    ee_size = 1024;
    if (!ee_live) {
        fprintf(stderr, "rigsim: no EEPROM in this simavr core\n");
        exit(1);
    }
    if (eeprom_path && (fp = fopen(eeprom_path, "rb"))) {
        uint8_t buf[1024];
        size_t n = fread(buf, 1, sizeof buf, fp);
        fclose(fp);
        if (n) {
            memset(&d, 0, sizeof d);
            d.ee = buf;
            d.offset = 0;
            d.size = (uint32_t)n;
            avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
        }
        fprintf(stderr, "rigsim: eeprom %s loaded (%zu bytes)\n", eeprom_path,
                n);
    } else if (eeprom_path)
        fprintf(stderr, "rigsim: eeprom %s absent: erased (0xFF)\n",
                eeprom_path);
    memcpy(ee_saved, ee_live, ee_size);
}

static void eeprom_save(int force)
{
    char tmp[4096];
    FILE *fp;
    if (!eeprom_path || (!force && !memcmp(ee_saved, ee_live, ee_size)))
        return;
    memcpy(ee_saved, ee_live, ee_size);
    snprintf(tmp, sizeof tmp, "%s.tmp", eeprom_path);
    fp = fopen(tmp, "wb");
    if (!fp || fwrite(ee_saved, 1, ee_size, fp) != ee_size || fclose(fp)) {
        perror("rigsim: eeprom");
        return;
    }
    if (rename(tmp, eeprom_path))
        perror("rigsim: eeprom rename");
}

/* ---- MCU resets ---------------------------------------------------------------- */
static int hang_patched;
static uint32_t hang_pc;
static uint8_t hang_orig[2];
static int reset_seen;
static double reset_t;
static double hold_until = -1; /* the MCU held in reset until then */
static unsigned resets;

static const char *cause_name(uint8_t mcusr)
{
    if (mcusr & WDRF_BIT)
        return "watchdog";
    if (mcusr & BORF_BIT)
        return "brown-out";
    if (mcusr & EXTRF_BIT)
        return "external";
    if (mcusr & PORF_BIT)
        return "power-on";
    return "none";
}

/* Called by avr_reset (every reset: the watchdog's, ours): the pins are
 * hi-Z, so the board's view of them starts over. */
static void on_mcu_reset(avr_io_t *io)
{
    (void)io;
    if (hang_patched) {
        avr->flash[hang_pc] = hang_orig[0];
        avr->flash[hang_pc + 1] = hang_orig[1];
        hang_patched = 0;
    }
    reset_seen = 1;
    reset_t = now_s();
    resets++;
    uart_xoff = 1;
    dac_cs_low = 0;
    adc.cs = 1;
    adc.clk = 0;
    adc.started = adc.cfg_bits = adc.falls = 0;
    tickp.level = 0;
    tickp.start = 0;
    tickp.since_reset = 0;
    proto_decoder_init(&tx_dec);
    have_tlm = 0;
    /* ARM hi-Z: no more edges; pump.level stays as it was (a pin going
     * hi-Z is not an edge the AC-coupled pump sees as a toggle train). */
}

static avr_io_t reset_watch = {.kind = "rigsim-reset", .reset = on_mcu_reset};

/* Reports a reset once the MCU has run after it (the watchdog's cause is set
 * by simavr's own reset handling). */
static void report_reset(uint8_t cause)
{
    int f;
    event("mcu-reset t=%.6f cause=%s mcusr=0x%02x", reset_t, cause_name(cause),
          cause);
    for (f = 0; f < NFAULTS; f++) {
        struct fault *x = &faults[f];
        if (x->active && !x->reset_reported) {
            x->reset_reported = 1;
            event("fault-reset fault=%s onset=%.6f reset=%.6f ms=%.3f cause=%s",
                  x->name, x->at, reset_t, (reset_t - x->at) * 1e3,
                  cause_name(cause));
        }
    }
}

static void external_reset(uint8_t cause)
{
    avr_reset(avr);
    avr->data[MCUSR_ADDR] = cause;
    report_reset(cause);
    reset_seen = 0;
}

/* The fault onsets, at substep boundaries. */
static void faults_update(double t)
{
    int f;
    for (f = 0; f < NFAULTS; f++) {
        struct fault *x = &faults[f];
        if (x->after < 0 || x->active || t < x->after)
            continue;
        if (f == F_HANG) {
            /* The main loop, not an ISR: wait for the I flag (ISRs run with
             * it clear). The word at the PC becomes rjmp .-2 (itself). */
            if (!avr->sreg[S_I])
                continue;
            hang_pc = avr->pc;
            hang_orig[0] = avr->flash[hang_pc];
            hang_orig[1] = avr->flash[hang_pc + 1];
            avr->flash[hang_pc] = 0xFF; /* 0xCFFF, little-endian */
            avr->flash[hang_pc + 1] = 0xCF;
            hang_patched = 1;
        }
        x->active = 1;
        x->at = t;
        event("fault fault=%s t=%.6f stage=%s", x->name, t,
              pump.on ? "on" : "off");
        if (f == F_HANG)
            fprintf(stderr, "rigsim: hang: pc 0x%04x patched\n",
                    (unsigned)hang_pc);
        if (f == F_READBACK_OFFSET)
            fprintf(stderr, "rigsim: readback-offset: %+.1f mV at CH1's input\n",
                    readback_offset_mv);
        if (f == F_CURRENT_OFFSET)
            fprintf(stderr, "rigsim: current-offset: %+.1f mA at CH0's input\n",
                    current_offset_ma);
        if (!pump.on) {
            /* already off: nothing to time */
            x->safe_reported = 1;
        }
        if (f == F_ADC_DEAD)
            set_dout(1);
        if (f == F_BROWNOUT) {
            hold_until = t + brownout_ms / 1e3;
            avr_reset(avr);
            avr->data[MCUSR_ADDR] = BORF_BIT;
            report_reset(BORF_BIT);
            reset_seen = 0;
            rx_r = rx_w; /* what the host sends meanwhile is lost */
        }
        if (f == F_RESET)
            external_reset(EXTRF_BIT);
    }
}

/* ---- Main loop ------------------------------------------------------------ */
static volatile sig_atomic_t stop;

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    /* simavr's default sleeps in wall-clock time on SLEEP; the chunk loop
     * does the pacing, so an idle MCU just skips ahead. */
    (void)a;
    (void)how_long;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: rigsim [--link PATH] [--eeprom FILE] [--strip-ohm R | --dummy-ohm R] "
            "[--duration S] [--start-on-input] [--trace] [--verbose]\n"
            "              [--open-circuit-after S] [--short-after S] "
            "[--dac-stuck-after S] [--dac-shutdown-after S]\n"
            "              [--adc-dead-after S] [--hang-after S] "
            "[--brownout-after S [--brownout-ms MS]] [--reset-after S]\n"
            "              [--stage-dead-after S] [--readback-offset-after S MV] "
            "[--current-offset-after S MA] firmware.elf\n");
    exit(2);
}

static avr_irq_t *port_irq(char port, int pin)
{
    return avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), pin);
}

int main(int argc, char **argv)
{
    const char *link_path = 0, *elf_path = 0;
    double duration = -1;
    int start_on_input = 0;
    char pty_name[128];
    elf_firmware_t fw;
    uint32_t flags = 0;
    uint64_t t0, t_start, k, late = 0, rebases = 0;
    double max_lag_ms = 0;
    int i, state;

    /* simavr's own messages go to stdout: keep them in order with ours. */
    setvbuf(stdout, NULL, _IOLBF, 0);
    setvbuf(stderr, NULL, _IOLBF, 0);
    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        int more = i + 1 < argc;
        if (!strcmp(a, "--link") && more)
            link_path = argv[++i];
        else if (!strcmp(a, "--eeprom") && more)
            eeprom_path = argv[++i];
        else if (!strcmp(a, "--dummy-ohm") && more) {
            dummy = 1;
            strip_ohm = atof(argv[++i]);
        } else if (!strcmp(a, "--strip-ohm") && more)
            strip_ohm = atof(argv[++i]);
        else if (!strcmp(a, "--open-circuit-after") && more)
            faults[F_OPEN].after = atof(argv[++i]);
        else if (!strcmp(a, "--short-after") && more)
            faults[F_SHORT].after = atof(argv[++i]);
        else if (!strcmp(a, "--dac-stuck-after") && more)
            faults[F_DAC_STUCK].after = atof(argv[++i]);
        else if (!strcmp(a, "--dac-shutdown-after") && more)
            faults[F_DAC_SHUTDOWN].after = atof(argv[++i]);
        else if (!strcmp(a, "--adc-dead-after") && more)
            faults[F_ADC_DEAD].after = atof(argv[++i]);
        else if (!strcmp(a, "--hang-after") && more)
            faults[F_HANG].after = atof(argv[++i]);
        else if (!strcmp(a, "--brownout-after") && more)
            faults[F_BROWNOUT].after = atof(argv[++i]);
        else if (!strcmp(a, "--brownout-ms") && more)
            brownout_ms = atof(argv[++i]);
        else if (!strcmp(a, "--reset-after") && more)
            faults[F_RESET].after = atof(argv[++i]);
        else if (!strcmp(a, "--stage-dead-after") && more)
            faults[F_STAGE_DEAD].after = atof(argv[++i]);
        else if (!strcmp(a, "--readback-offset-after") && i + 2 < argc) {
            faults[F_READBACK_OFFSET].after = atof(argv[++i]);
            readback_offset_mv = atof(argv[++i]);
        }
        else if (!strcmp(a, "--current-offset-after") && i + 2 < argc) {
            faults[F_CURRENT_OFFSET].after = atof(argv[++i]);
            current_offset_ma = atof(argv[++i]);
        }
        else if (!strcmp(a, "--duration") && more)
            duration = atof(argv[++i]);
        else if (!strcmp(a, "--start-on-input"))
            start_on_input = 1;
        else if (!strcmp(a, "--trace"))
            trace = 1;
        else if (!strcmp(a, "--verbose") || !strcmp(a, "-v"))
            verbose = 1;
        else if (a[0] == '-' || elf_path)
            usage();
        else
            elf_path = a;
    }
    if (!elf_path || !(strip_ohm > 0) || !(brownout_ms >= 0))
        usage();

    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf_path, &fw)) {
        fprintf(stderr, "rigsim: cannot read %s\n", elf_path);
        return 1;
    }
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = F_CPU;
    fw.vcc = fw.avcc = fw.aref = AVCC_MV;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "rigsim: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->sleep = no_sleep;
    avr->log = LOG_ERROR;
    avr_register_io(avr, &reset_watch);
    eeprom_setup();

    /* UART0: no console echo, no poll-sleep; our hooks do the I/O. */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(
        avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
        uart_out_hook, 0);
    avr_irq_register_notify(
        avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
        uart_xon_hook, 0);
    avr_irq_register_notify(
        avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
        uart_xoff_hook, 0);

    avr_irq_register_notify(
        avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT), spi_hook,
        0);
    avr_irq_register_notify(port_irq('B', 2), dac_cs_hook, 0);
    avr_irq_register_notify(port_irq('B', 1), arm_hook, 0);
    avr_irq_register_notify(port_irq('B', 0), tick_hook, 0);
    avr_irq_register_notify(port_irq('D', 4), adc_cs_hook, 0);
    avr_irq_register_notify(port_irq('D', 5), adc_clk_hook, 0);
    avr_irq_register_notify(port_irq('D', 6), adc_din_hook, 0);
    /* DOUT: rigsim drives the input pin (PIND7) by raising the port's pin
     * IRQ; the firmware leaves PD7's internal pull-up off, so simavr never
     * raises it itself. */
    dout_irq = port_irq('D', 7);
    set_dout(1);
    proto_decoder_init(&tx_dec);

    if (pty_open(pty_name, sizeof pty_name)) {
        perror("rigsim: pty");
        return 1;
    }
    if (link_path) {
        unlink(link_path); /* a stale link from an earlier run */
        if (symlink(pty_name, link_path)) {
            perror("rigsim: symlink");
            return 1;
        }
    }
    fprintf(stderr, "pty: %s\n", pty_name);
    if (link_path)
        fprintf(stderr, "link: %s -> %s\n", link_path, pty_name);
    fprintf(stderr,
            "rigsim: strip %.3g ohm + %.1f ohm shunt, C %.0f mF, R_p %.0f ohm; "
            "charge pump on %.1f ms after edges began, off %.1f ms after the "
            "last\n",
            strip_ohm, R_SHUNT, C_STRIP * 1e3, R_P, PUMP_ON_MS, PUMP_OFF_MS);

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGHUP, on_signal);
    signal(SIGPIPE, SIG_IGN);

    if (start_on_input) {
        /* Held in reset (not run) until the host's first byte. */
        while (!stop && rx_r == rx_w) {
            struct timespec ts = {0, 1000000};
            pty_pump();
            nanosleep(&ts, 0);
        }
    }
    /* The first boot: a power-on reset. */
    avr_reset(avr);
    reset_seen = 0;
    resets = 0;
    avr->data[MCUSR_ADDR] = PORF_BIT;
    event("mcu-reset t=%.6f cause=power-on mcusr=0x01", now_s());
    set_dout(1);

    t0 = t_start = now_ns();
    state = cpu_Running;
    for (k = 1; !stop; k++) {
        avr_cycle_count_t end = (avr_cycle_count_t)k * CHUNK_CYCLES;
        uint64_t deadline, now;
        int s;

        /* The MCU's millisecond, with the model stepped SUBSTEPS times so
         * the ADC sees the current change within the chunk. */
        for (s = 1; s <= SUBSTEPS; s++) {
            avr_cycle_count_t sub = end - CHUNK_CYCLES + SUB_CYCLES * s;
            double t;
            if (hold_until >= 0 && now_s() < hold_until) {
                /* held in reset: simulated time passes, the MCU does not */
                held_cycles = sub - avr->cycle;
                rx_r = rx_w;
            } else {
                if (hold_until >= 0) {
                    event("mcu-release t=%.6f", now_s());
                    hold_until = -1;
                }
                while (avr->cycle + held_cycles < sub) {
                    /* Hand the UART the next byte at the line rate, while
                     * its FIFO has room. */
                    if (rx_r != rx_w && !uart_xoff && avr->cycle >= rx_next) {
                        if (trace) {
                            double tb = now_s();
                            if (!burst.open) {
                                burst.open = 1;
                                burst.start = tb;
                                burst.n = 0;
                            }
                            burst.last = tb;
                            burst.n++;
                        }
                        avr_raise_irq(uart_in, rx_q[rx_r++]);
                        rx_next = avr->cycle + RX_BYTE_CYCLES;
                    }
                    state = avr_run(avr);
                    if (reset_seen) { /* the watchdog's: MCUSR is set now */
                        reset_seen = 0;
                        report_reset(avr->data[MCUSR_ADDR]);
                    }
                    if (state == cpu_Done || state == cpu_Crashed)
                        break;
                }
            }
            if (state == cpu_Done || state == cpu_Crashed)
                break;
            t = now_s();
            model_step(1e-3 / SUBSTEPS);
            pump_update(t);
            faults_update(t);
            if (trace && burst.open && t - burst.last > 1e-3) {
                event("rx-burst start=%.6f end=%.6f n=%lu", burst.start,
                      burst.last, burst.n);
                burst.open = 0;
            }
        }
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "rigsim: MCU %s at %.3f s\n",
                    state == cpu_Done ? "stopped" : "crashed", now_s());
            break;
        }
        pty_pump();
        eeprom_save(0);

        if (verbose && k % 1000 == 0)
            fprintf(stderr,
                    "t=%.0fs stage %s v_dac=%.4fV v_out=%+.4fV i=%+.2fmA "
                    "v_c=%+.3fV v+=%+.3fV tip=%+.3fmm dac_writes=%u "
                    "adc_conv=%lu late=%llu\n",
                    k / 1000.0, pump.on ? "on" : "off", dac_vdac(),
                    pump.on ? stage_vout() : 0.0, w.i_shunt * 1e3, w.v_c,
                    w.v_plus, w.tip_mm, dac.writes, adc.conversions,
                    (unsigned long long)late);
        if (duration >= 0 && k >= duration * 1000.0)
            break;

        /* Real time: sleep to this chunk's deadline. Far behind (the host is
         * overloaded), restart the clock rather than race to catch up. */
        deadline = t0 + k * CHUNK_NS;
        now = now_ns();
        if (now < deadline) {
            struct timespec ts;
            ts.tv_sec = (time_t)(deadline / 1000000000ull);
            ts.tv_nsec = (long)(deadline % 1000000000ull);
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, 0) ==
                       EINTR &&
                   !stop)
                ;
        } else {
            double lag = (double)(now - deadline) / 1e6;
            if (lag > 1.0)
                late++;
            if (lag > max_lag_ms)
                max_lag_ms = lag;
            if (lag > 100.0) {
                t0 = now - k * CHUNK_NS;
                rebases++;
            }
        }
    }

    eeprom_save(1);
    if (link_path)
        unlink(link_path);
    fprintf(stderr,
            "rigsim: tick max_cycles=%llu mean_cycles=%.0f ticks=%lu "
            "max_at_tick=%lu (test point PB0); MCP3208 min_half_clock_cycles "
            "hi=%llu lo=%llu conversions=%lu; peak_current_a=%.4f\n",
            (unsigned long long)tickp.max, tickp.n ? tickp.sum / tickp.n : 0.0,
            tickp.n, tickp.max_at, (unsigned long long)(adc.min_hi == ~0ull ? 0 : adc.min_hi),
            (unsigned long long)(adc.min_lo == ~0ull ? 0 : adc.min_lo),
            adc.conversions, w.peak_a);
    if (adc.conversions && (adc.min_hi < 4 || adc.min_lo < 4))
        fprintf(stderr, "rigsim: warning: MCP3208 clock half period below "
                        "250 ns (4 cycles at 16 MHz)\n");
    fprintf(stderr,
            "rigsim: %.3f s simulated in %.3f s, %llu chunks late > 1 ms "
            "(max %.1f ms), %llu clock restarts, %lu tx bytes dropped, %u "
            "resets\n",
            now_s(), (double)(now_ns() - t_start) / 1e9,
            (unsigned long long)late, max_lag_ms,
            (unsigned long long)rebases, tx_dropped, resets);
    return state == cpu_Crashed ? 1 : 0;
}
