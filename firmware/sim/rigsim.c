/*
 * rigsim: the rig's drive firmware under simavr, in real time, with the
 * analog world modelled and the host link on a pseudo-terminal.
 *
 *   rigsim [--link PATH] [--open-circuit-after S] [--short-after S]
 *          [--duration S] [--verbose] firmware.elf
 *
 * - Loads the ELF into an ATmega328P at 16 MHz (AVCC = AREF = 5 V).
 * - UART0 <-> a pseudo-terminal (raw). "pty: /dev/pts/N" goes to stderr and
 *   PATH, if given, becomes a symlink to it.
 * - Decodes the MCP4921 words (SPI output + CS on PB2) into the drive
 *   voltage: Vdac = 4.096 V * code / 4096, Vout = 2 * Vdac - 4.096 V. The
 *   DAC starts at code 0 (-4.096 V); the stage drives only while PB1 (its
 *   enable) is high, and is open (no current) otherwise.
 * - Models the strip and feeds ADC0 (current sense) and ADC1 (laser):
 *     i = (v - v_c) / R_s,  C dv_c/dt = i - v_c / R_p
 *     R_s = 20 ohm (1 ohm after --short-after), C = 20 mF, R_p = 500 ohm
 *     (--open-circuit-after: i = 0, C discharges through R_p)
 *     current sense: 1 ohm shunt x gain 5 + 2.5 V bias -> ADC0
 *     tip_mm: first order towards K v, K = 6 mm/V, tau = 0.114 s (v: the
 *     drive voltage, or the strip's own v_c while it is not driven)
 *     laser: 0..5 V over -10..+10 mm -> ADC1
 * - Runs the MCU in 1 ms chunks, each ended by sleeping until its wall-clock
 *   deadline, so telemetry comes out at the firmware's real 1 kHz.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_spi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define F_CPU 16000000u
#define CHUNK_NS 1000000ull              /* 1 ms of MCU time per chunk */
#define CHUNK_CYCLES (F_CPU / 1000u)
#define SUBSTEPS 10                      /* model steps per chunk */

/* ---- The analog world ---------------------------------------------------- */
#define R_S 20.0       /* ohm, series (drive + wiring + shunt) */
#define R_S_SHORT 1.0  /* ohm, after --short-after */
#define C_STRIP 0.020  /* F */
#define R_P 500.0      /* ohm, leakage */
#define CS_GAIN 5.0    /* V/A: 1 ohm shunt x instrumentation amp gain 5 */
#define CS_BIAS 2.5    /* V */
#define K_MM_PER_V 6.0
#define TAU_S 0.114
#define LASER_MM_RANGE 10.0 /* +-10 mm over 0..5 V */
#define VREF_DAC 4.096
#define AVCC_MV 5000

static struct {
    double v;      /* drive output voltage, V */
    double v_c;    /* strip capacitor voltage, V */
    double i;      /* strip current, A */
    double tip_mm; /* strip tip deflection */
    double open_after, short_after; /* s; < 0: never */
    int enabled;   /* the output stage's enable, PB1 */
    unsigned dac_writes;
} w = {-VREF_DAC, 0, 0, 0, -1, -1, 0, 0};

static void model_step(double t, double dt)
{
    double rs = (w.short_after >= 0 && t >= w.short_after) ? R_S_SHORT : R_S;
    int driven = w.enabled && !(w.open_after >= 0 && t >= w.open_after);
    w.i = driven ? (w.v - w.v_c) / rs : 0.0;
    w.v_c += dt * (w.i - w.v_c / R_P) / C_STRIP;
    w.tip_mm += dt * (K_MM_PER_V * (driven ? w.v : w.v_c) - w.tip_mm) / TAU_S;
}

/*
 * An ideal 10-bit ADC (ref 5 V, round to nearest) gives count n; simavr
 * computes floor(mV * 1023 / AVCC). Hand it the millivolt value in the middle
 * of its bin for n, so the firmware sees the ideal converter's count.
 */
static uint32_t adc_mv_for(double volts)
{
    double n = floor(volts * 1024.0 / (AVCC_MV / 1000.0) + 0.5);
    if (n < 0)
        n = 0;
    if (n > 1023)
        n = 1023;
    return (uint32_t)ceil((n + 0.5) * AVCC_MV / 1023.0);
}

static double clamp(double x, double lo, double hi)
{
    return x < lo ? lo : x > hi ? hi : x;
}

static avr_irq_t *adc_irq[2];

static void feed_adcs(void)
{
    double vcs = clamp(CS_BIAS + CS_GAIN * w.i, 0.0, 5.0);
    double vlaser = clamp(2.5 + w.tip_mm * 2.5 / LASER_MM_RANGE, 0.0, 5.0);
    avr_raise_irq(adc_irq[0], adc_mv_for(vcs));
    avr_raise_irq(adc_irq[1], adc_mv_for(vlaser));
}

/* ---- MCP4921 on SPI, CS = PB2 --------------------------------------------- */
static int cs_low, spi_bytes;
static uint16_t spi_word;
static int verbose;

static void dac_latch(uint16_t word)
{
    double vdac;
    if (word & 0x8000u)
        return; /* MCP4921: bit 15 set = ignore this command */
    if (!(word & 0x1000u)) {
        vdac = 0.0; /* /SHDN = 0: output off, pulled to ground */
    } else {
        double gain = (word & 0x2000u) ? 1.0 : 2.0;
        vdac = clamp(VREF_DAC * (word & 0x0FFFu) / 4096.0 * gain, 0.0, 5.0);
    }
    w.v = 2.0 * vdac - VREF_DAC;
    w.dac_writes++;
}

static void cs_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (!value) {
        cs_low = 1;
        spi_bytes = 0;
        spi_word = 0;
    } else {
        if (cs_low && spi_bytes == 2)
            dac_latch(spi_word); /* /LDAC tied low: latch on CS rising */
        cs_low = 0;
    }
}

static void enable_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    /* The firmware's promise: the stage comes on only at 0 V. */
    if (value && !w.enabled && fabs(w.v) > 0.001)
        fprintf(stderr, "rigsim: output stage enabled at %+.3f V\n", w.v);
    w.enabled = value != 0;
}

static void spi_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (cs_low) {
        spi_word = (uint16_t)((spi_word << 8) | (value & 0xFFu));
        spi_bytes++;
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

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (tx_n < sizeof tx_q)
        tx_q[tx_n++] = (uint8_t)value;
    else
        tx_dropped++;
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

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    /* simavr's default sleeps in wall-clock time on SLEEP; the chunk loop
     * does the pacing, so an idle MCU just skips ahead. */
    (void)avr;
    (void)how_long;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: rigsim [--link PATH] [--open-circuit-after S] "
            "[--short-after S] [--duration S] [--verbose] firmware.elf\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *link_path = 0, *elf_path = 0;
    double duration = -1;
    char pty_name[128];
    elf_firmware_t fw;
    avr_t *avr;
    uint32_t flags = 0;
    uint64_t t0, t_start, k, late = 0, rebases = 0;
    double max_lag_ms = 0;
    int i, state;

    /* simavr's own messages go to stdout: keep them in order with ours. */
    setvbuf(stdout, NULL, _IOLBF, 0);
    for (i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--link") && i + 1 < argc)
            link_path = argv[++i];
        else if (!strcmp(argv[i], "--open-circuit-after") && i + 1 < argc)
            w.open_after = atof(argv[++i]);
        else if (!strcmp(argv[i], "--short-after") && i + 1 < argc)
            w.short_after = atof(argv[++i]);
        else if (!strcmp(argv[i], "--duration") && i + 1 < argc)
            duration = atof(argv[++i]);
        else if (!strcmp(argv[i], "--verbose") || !strcmp(argv[i], "-v"))
            verbose = 1;
        else if (argv[i][0] == '-' || elf_path)
            usage();
        else
            elf_path = argv[i];
    }
    if (!elf_path)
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
        avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT),
        spi_hook, 0);
    avr_irq_register_notify(
        avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 2), cs_hook, 0);
    avr_irq_register_notify(
        avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 1), enable_hook, 0);

    adc_irq[0] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    adc_irq[1] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1);
    feed_adcs();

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

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGHUP, on_signal);
    signal(SIGPIPE, SIG_IGN);

    t0 = t_start = now_ns();
    state = cpu_Running;
    for (k = 1; !stop; k++) {
        avr_cycle_count_t end = (avr_cycle_count_t)k * CHUNK_CYCLES;
        double t_chunk = (double)(k - 1) / 1000.0;
        uint64_t deadline, now;
        int s;

        /* The MCU's millisecond, with the model stepped SUBSTEPS times so
         * the ADCs see the current change within the chunk. */
        for (s = 1; s <= SUBSTEPS && state != cpu_Done && state != cpu_Crashed;
             s++) {
            avr_cycle_count_t sub = end - CHUNK_CYCLES +
                                    (avr_cycle_count_t)CHUNK_CYCLES * s / SUBSTEPS;
            while (avr->cycle < sub) {
                /* Hand the UART the next byte at the line rate, while its
                 * FIFO has room. */
                if (rx_r != rx_w && !uart_xoff && avr->cycle >= rx_next) {
                    avr_raise_irq(uart_in, rx_q[rx_r++]);
                    rx_next = avr->cycle + RX_BYTE_CYCLES;
                }
                state = avr_run(avr);
                if (state == cpu_Done || state == cpu_Crashed)
                    break;
            }
            model_step(t_chunk + s / (1000.0 * SUBSTEPS), 1e-3 / SUBSTEPS);
            feed_adcs();
        }
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "rigsim: MCU %s at %.3f s\n",
                    state == cpu_Done ? "stopped" : "crashed", t_chunk);
            break;
        }
        pty_pump();

        if (verbose && k % 1000 == 0)
            fprintf(stderr,
                    "t=%.0fs v=%+.3fV %s i=%+.2fmA v_c=%+.3fV tip=%+.3fmm "
                    "dac_writes=%u late=%llu\n",
                    k / 1000.0, w.v, w.enabled ? "on" : "off", w.i * 1e3,
                    w.v_c, w.tip_mm, w.dac_writes, (unsigned long long)late);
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

    if (link_path)
        unlink(link_path);
    fprintf(stderr,
            "rigsim: %.3f s simulated in %.3f s, %llu chunks late > 1 ms "
            "(max %.1f ms), %llu clock restarts, %lu tx bytes dropped\n",
            (double)avr->cycle / F_CPU, (double)(now_ns() - t_start) / 1e9,
            (unsigned long long)late, max_lag_ms,
            (unsigned long long)rebases, tx_dropped);
    return state == cpu_Crashed ? 1 : 0;
}
