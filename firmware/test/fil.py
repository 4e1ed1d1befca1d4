#!/usr/bin/env python3
"""fil.py: the drive's firmware in the loop, at the protocol level.

Starts rigsim (firmware/sim/rigsim.c: the unmodified firmware ELF under
simavr, in real time, with the reference drive v2 modelled) once per
scenario, talks protocol version 2 to it over its pseudo-terminal, and checks
what docs/rig-protocol.md ("The drive's rules") promises: the boot, the
calibration and its persistence, arming, tracking, the watchdogs, every fault
rigsim can inject, and resynchronisation after garbage.

No packages beyond the standard library: the pty is opened with os.open and
set raw with termios, the CRC and the decoder are written out here (from the
spec, not from the C).

Timing is judged in simulated time, never by the host's own reads: the
device's t_us in telemetry (1000 per frame), and rigsim's event lines
(--trace), which carry the simulated time of the ARM edges, the charge
pump's model, the bytes handed to the UART and the telemetry frames leaving
it. The host only has to keep up (feed the command watchdog every 20 ms, read
the pty before rigsim's buffer fills), which the margins below allow for on a
loaded machine.

  python3 firmware/test/fil.py [--elf firmware/build/ipmc-drive.elf]
      [--rigsim firmware/build/rigsim] [--only NAME,NAME] [--keep]

Prints a table of the measured times and exits non-zero on any failure.
"""

import argparse
import os
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import termios
import time

HERE = os.path.dirname(os.path.abspath(__file__))
FW = os.path.dirname(HERE)

# ---- The protocol (docs/rig-protocol.md, version 2) -------------------------

SYNC = b"\xa5\x5a"
VERSION = 2
SET_VOLTAGE, HEARTBEAT, GET_INFO, CLEAR_FAULTS, SET_CALIBRATION = 1, 2, 3, 4, 5
TELEMETRY, INFO, CALIBRATION, ERROR = 0x81, 0x82, 0x83, 0x8F
V2_LEN = {SET_VOLTAGE: 4, HEARTBEAT: 2, GET_INFO: 0, CLEAR_FAULTS: 3,
          SET_CALIBRATION: 22, TELEMETRY: 25, INFO: 25, CALIBRATION: 21,
          ERROR: 2}
V1_LEN = {0x01: 4, 0x02: 2, 0x03: 0, 0x04: 2, 0x81: 20, 0x82: 12, 0x8F: 2}
ERR_VERSION, ERR_UNKNOWN_TYPE, ERR_BAD_LENGTH, ERR_REFUSED = 1, 2, 3, 4
ACCEPT_DEFAULTS = 1

WATCHDOG, CLAMPED, OVERCURRENT, RX_ERROR = 0x01, 0x02, 0x04, 0x08
RESET, DAC, SENSE, UNCALIBRATED, STAGE_ON = 0x10, 0x20, 0x40, 0x80, 0x100
LATCHED = WATCHDOG | OVERCURRENT | RESET | DAC | SENSE | UNCALIBRATED
FLAG_NAMES = [(WATCHDOG, "WATCHDOG"), (CLAMPED, "CLAMPED"),
              (OVERCURRENT, "OVERCURRENT"), (RX_ERROR, "RX_ERROR"),
              (RESET, "RESET"), (DAC, "DAC"), (SENSE, "SENSE"),
              (UNCALIBRATED, "UNCALIBRATED"), (STAGE_ON, "STAGE_ON")]
POWER_ON, EXTERNAL, BROWN_OUT, HW_WATCHDOG = 1, 2, 4, 8


def flags(f):
    return "|".join(n for b, n in FLAG_NAMES if f & b) or "-"


def crc16(data):
    """CRC-16/CCITT-FALSE, bit by bit."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


assert crc16(b"123456789") == 0x29B1


def frame(typ, payload=b"", ver=VERSION):
    body = bytes([ver, typ, len(payload)]) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


def is_candidate(ver, typ, ln):
    if ln > 32:
        return False
    if ver == 2:
        return typ not in V2_LEN or V2_LEN[typ] == ln
    if ver == 1:
        return V1_LEN.get(typ) == ln
    return 3 <= ver <= 15


class Decoder:
    """The spec's receiver: header check before waiting, one byte dropped per
    rejected candidate, and idle() for the end of a burst."""

    def __init__(self):
        self.buf = bytearray()
        self.bad = 0

    def feed(self, data, idle=False):
        self.buf += data
        out = []
        s = 0
        b = self.buf
        while s < len(b):
            avail = len(b) - s
            if b[s] != 0xA5 or (avail >= 2 and b[s + 1] != 0x5A):
                s += 1
                continue
            if avail < 5:
                if not idle:
                    break
                s += 1
                continue
            ver, typ, ln = b[s + 2], b[s + 3], b[s + 4]
            if not is_candidate(ver, typ, ln):
                self.bad += 1
                s += 1
                continue
            total = 7 + ln
            if avail < total:
                if not idle:
                    break
                self.bad += 1
                s += 1
                continue
            body = bytes(b[s + 2:s + 5 + ln])
            if crc16(body) != struct.unpack_from("<H", b, s + 5 + ln)[0]:
                self.bad += 1
                s += 1
                continue
            out.append((ver, typ, bytes(b[s + 5:s + 5 + ln])))
            s += total
        del self.buf[:s]
        return out


class Tlm:
    FMT = "<HIHhhhiHHHB"
    NAMES = ("seq t_us ack commanded applied measured current_ua laser "
             "dac_code faults rx_errors").split()

    def __init__(self, payload, host_t):
        for n, v in zip(self.NAMES, struct.unpack(self.FMT, payload)):
            setattr(self, n, v)
        self.host_t = host_t

    def __repr__(self):
        return ("t_us=%d ack=%d cmd=%d applied=%d measured=%d i=%.1fmA "
                "code=%d faults=%s rx_err=%d" % (
                    self.t_us, self.ack, self.commanded, self.applied,
                    self.measured, self.current_ua / 1000.0, self.dac_code,
                    flags(self.faults), self.rx_errors))


class Info:
    FMT = "<BBIBBHHHBHBBHHH"
    NAMES = ("fw_major fw_minor board_id reset_cause cal_state rating_mv "
             "hard_limit_mv watchdog_ms hw_watchdog_ms telemetry_hz dac_bits "
             "adc_bits laser_full_scale overcurrent_ma avcc_mv").split()

    def __init__(self, payload):
        for n, v in zip(self.NAMES, struct.unpack(self.FMT, payload)):
            setattr(self, n, v)


class Cal:
    FMT = "<BHhIiIHH"
    NAMES = ("cal_state dac_fs_mv dac_offset_mv current_na_per_count "
             "laser_min_um laser_span_um current_zero_counts "
             "readback_zero_counts").split()

    def __init__(self, payload):
        for n, v in zip(self.NAMES, struct.unpack(self.FMT, payload)):
            setattr(self, n, v)


assert struct.calcsize(Tlm.FMT) == 25 and struct.calcsize(Info.FMT) == 25
assert struct.calcsize(Cal.FMT) == 21

# The spec's vectors, checked here too (the encoder above against them).
assert frame(SET_VOLTAGE, struct.pack("<Hh", 1, 1500)) == bytes.fromhex("A55A02010401 00DC05D02B".replace(" ", ""))
assert frame(HEARTBEAT, struct.pack("<H", 0x1234)) == bytes.fromhex("A55A0202023412A52D")
assert frame(GET_INFO) == bytes.fromhex("A55A020300AFF7")
assert frame(CLEAR_FAULTS, struct.pack("<HB", 7, 1)) == bytes.fromhex("A55A02040307000 13B02".replace(" ", ""))
assert frame(HEARTBEAT, struct.pack("<H", 0x1234), ver=1) == bytes.fromhex("A55A0102023412 77C3".replace(" ", ""))

# ---- Test bookkeeping ---------------------------------------------------------

FAILURES = []
TABLE = []   # (scenario, what, value, bound, ok)
NOTES = []


class Failed(Exception):
    pass


def check(cond, what, scenario):
    if cond:
        print("  ok    %s" % what)
    else:
        print("  FAIL  %s" % what)
        FAILURES.append("%s: %s" % (scenario, what))
    return cond


def measure(scenario, what, value, bound, ok=None, unit="ms"):
    if ok is None:
        ok = value is not None and value <= bound
    TABLE.append((scenario, what, value, bound, unit, ok))
    shown = "-" if value is None else "%.2f" % value
    check(ok, "%s: %s %s (bound %s %s)" % (what, shown, unit, bound, unit), scenario)
    return ok


# ---- rigsim ----------------------------------------------------------------------

EVENT_RE = re.compile(r"rigsim: event=(\S+)(.*)")


def parse_kv(text):
    d = {}
    for tok in text.split():
        if "=" in tok:
            k, v = tok.split("=", 1)
            try:
                d[k] = float(v) if not v.startswith("0x") else int(v, 16)
            except ValueError:
                d[k] = v
    return d


class Rig:
    """One rigsim, its pty, what it said."""

    def __init__(self, args, scenario, workdir, eeprom=None, start_on_input=False):
        self.scenario = scenario
        self.dir = workdir
        self.link = os.path.join(workdir, scenario + ".pty")
        self.logpath = os.path.join(workdir, scenario + ".log")
        cmd = [ARGS.rigsim, "--link", self.link, "--trace"]
        if eeprom:
            cmd += ["--eeprom", eeprom]
        if start_on_input:
            cmd += ["--start-on-input"]
        cmd += args + [ARGS.elf]
        self.cmdline = " ".join(cmd)
        if os.path.lexists(self.link):
            os.unlink(self.link)
        self.logf = open(self.logpath, "w")
        self.proc = subprocess.Popen(cmd, stdout=self.logf, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 20
        while not os.path.exists(self.link):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise Failed("rigsim did not start: " + open(self.logpath).read())
            time.sleep(0.02)
        self.fd = os.open(self.link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        a = termios.tcgetattr(self.fd)
        # raw: no input or output processing, no echo, 8 bits, reads return
        # what is there
        a[0] &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP
                  | termios.INLCR | termios.IGNCR | termios.ICRNL | termios.IXON)
        a[1] &= ~termios.OPOST
        a[2] &= ~(termios.CSIZE | termios.PARENB)
        a[2] |= termios.CS8
        a[3] &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG
                  | termios.IEXTEN)
        a[6][termios.VMIN] = 0
        a[6][termios.VTIME] = 0
        termios.tcsetattr(self.fd, termios.TCSANOW, a)
        self.dec = Decoder()
        self.tlm = []
        self.infos = []
        self.cals = []
        self.errors = []   # (code, detail, index into tlm when it came)
        self.others = []
        self.seq = 0
        self.last_feed = 0.0
        self.feed_mv = None  # None: heartbeats; else SET_VOLTAGE repeats
        self.log_pos = 0
        self.events = []
        self.summary = {}

    # -- the link
    def send(self, data):
        while data:
            try:
                k = os.write(self.fd, data)
                data = data[k:]
            except BlockingIOError:
                self.pump(0.001)

    def next_seq(self):
        self.seq = (self.seq + 1) & 0xFFFF
        return self.seq

    def set_voltage(self, mv):
        s = self.next_seq()
        self.send(frame(SET_VOLTAGE, struct.pack("<Hh", s, mv)))
        self.last_feed = time.monotonic()
        return s

    def heartbeat(self):
        s = self.next_seq()
        self.send(frame(HEARTBEAT, struct.pack("<H", s)))
        self.last_feed = time.monotonic()
        return s

    def clear_faults(self, fl=0):
        s = self.next_seq()
        self.send(frame(CLEAR_FAULTS, struct.pack("<HB", s, fl)))
        self.last_feed = time.monotonic()
        return s

    def set_calibration(self, board_id, fs, off, na, lmin, span):
        s = self.next_seq()
        self.send(frame(SET_CALIBRATION, struct.pack("<HIHhIiI", s, board_id, fs, off, na, lmin, span)))
        return s

    def get_info(self):
        self.send(frame(GET_INFO))

    def pump(self, timeout=0.005):
        r, _, _ = select.select([self.fd], [], [], timeout)
        if not r:
            return
        try:
            data = os.read(self.fd, 65536)
        except (BlockingIOError, OSError):
            return
        now = time.monotonic()
        for ver, typ, payload in self.dec.feed(data):
            if ver != VERSION:
                self.others.append((ver, typ, payload))
            elif typ == TELEMETRY:
                self.tlm.append(Tlm(payload, now))
            elif typ == INFO:
                self.infos.append(Info(payload))
            elif typ == CALIBRATION:
                self.cals.append(Cal(payload))
            elif typ == ERROR:
                self.errors.append((payload[0], payload[1], len(self.tlm)))
            else:
                self.others.append((ver, typ, payload))

    def service(self, feed):
        """One turn: read, and keep the command watchdog fed (every 10 ms of
        host time: a tenth of the watchdog's period)."""
        self.pump(0.003)
        if feed and time.monotonic() - self.last_feed >= 0.01:
            if self.feed_mv is None:
                self.heartbeat()
            else:
                self.set_voltage(self.feed_mv)

    def run(self, seconds, feed=True):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.service(feed)

    def run_device(self, ms, feed=True, timeout=10.0):
        """Runs until the device's clock has advanced by ms (t_us)."""
        self.wait(lambda t: True, timeout, feed=feed, what="telemetry")
        t0 = self.tlm[-1].t_us
        return self.wait(lambda t: (t.t_us - t0) & 0xFFFFFFFF >= ms * 1000,
                         timeout + ms / 1000.0, feed=feed, what="%d ms of device time" % ms)

    def wait(self, pred, timeout, feed=True, start=None, what="condition"):
        """The first telemetry frame from index start on that satisfies pred."""
        i = len(self.tlm) if start is None else start
        end = time.monotonic() + timeout
        while True:
            while i < len(self.tlm):
                if pred(self.tlm[i]):
                    return self.tlm[i]
                i += 1
            if time.monotonic() > end:
                raise Failed("timed out (%.1f s) waiting for %s; last telemetry: %s"
                             % (timeout, what, self.tlm[-1] if self.tlm else None))
            self.service(feed)

    def wait_answer(self, kind, timeout=2.0, feed=True):
        lst = {"info": self.infos, "cal": self.cals, "error": self.errors}[kind]
        n = len(lst)
        end = time.monotonic() + timeout
        while len(lst) == n:
            if time.monotonic() > end:
                raise Failed("no %s answer within %.1f s" % (kind, timeout))
            self.service(feed)
        return lst[n]

    def info(self, feed=True):
        """GET_INFO: INFO, and the CALIBRATION that follows it."""
        ni, nc = len(self.infos), len(self.cals)
        self.get_info()
        end = time.monotonic() + 2.0
        while len(self.infos) == ni or len(self.cals) == nc:
            if time.monotonic() > end:
                raise Failed("no INFO + CALIBRATION within 2 s")
            self.service(feed)
        return self.infos[ni], self.cals[nc]

    # -- rigsim's events
    def read_events(self):
        with open(self.logpath) as f:
            f.seek(self.log_pos)
            text = f.read()
            # only whole lines
            cut = text.rfind("\n") + 1
            self.log_pos += len(text[:cut].encode())
            for line in text[:cut].splitlines():
                m = EVENT_RE.match(line)
                if m:
                    d = parse_kv(m.group(2))
                    d["event"] = m.group(1)
                    self.events.append(d)
        return self.events

    def find_events(self, name, **match):
        self.read_events()
        return [e for e in self.events if e["event"] == name
                and all(e.get(k) == v for k, v in match.items())]

    def wait_event(self, name, timeout=5.0, feed=True, **match):
        end = time.monotonic() + timeout
        while True:
            ev = self.find_events(name, **match)
            if ev:
                return ev[0]
            if time.monotonic() > end:
                raise Failed("no rigsim event %s %s within %.1f s" % (name, match, timeout))
            self.service(feed)

    def wait_tlm_event(self, pred, timeout=5.0, feed=True, what="telemetry event"):
        """rigsim's trace of the telemetry leaving the MCU (a line whenever
        ack or faults change): exact in simulated time, whatever the host
        read or missed."""
        end = time.monotonic() + timeout
        while True:
            for e in self.find_events("tlm"):
                if pred(e):
                    return e
            if time.monotonic() > end:
                raise Failed("no rigsim tlm event for %s within %.1f s" % (what, timeout))
            self.service(feed)

    def warnings(self):
        with open(self.logpath) as f:
            return [l.strip() for l in f if "warning" in l]

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        try:
            os.close(self.fd)
        except OSError:
            pass
        self.logf.close()
        self.read_events()
        with open(self.logpath) as f:
            for line in f:
                m = re.search(r"rigsim: tick max_cycles=(\d+) mean_cycles=(\d+)", line)
                if m:
                    self.summary["tick_max"] = int(m.group(1))
                    self.summary["tick_mean"] = int(m.group(2))
                m = re.search(r"peak_current_a=([\d.]+)", line)
                if m:
                    self.summary["peak_a"] = float(m.group(1))
                m = re.search(r"min_half_clock_cycles hi=(\d+) lo=(\d+)", line)
                if m:
                    self.summary["adc_half"] = (int(m.group(1)), int(m.group(2)))
        return self.summary


# ---- Helpers on top of a Rig -------------------------------------------------

HARD_LIMIT = 2938   # min(3000, 2940 * 2047 / 2048 - 0) for the defaults


def tdiv(a, b):
    """Integer division truncating toward zero (C's)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def expected_applied(mv, fs=2940, off=0, limit=HARD_LIMIT):
    """The spec's clamp, word and the calibration's value of that word."""
    mv = max(-limit, min(limit, mv))
    code = 2048 + tdiv((mv - off) * 2048, fs)
    return off + tdiv(fs * (code - 2048), 2048), code
ARM_TIMEOUT = 5.0   # host seconds: generous, the checks are in device time
# The board's release, last ARM edge -> strip shorted: 4.4 ms nominal, 6.4 ms at the worst
# threshold/supply corner with a typical relay (hardware/spice/check.sh); rigsim models 4.5 ms.
PUMP_RELEASE_BOUND_MS = 7.0


def boot_done(rig):
    """Waits until the device has measured its current zero: the frame of
    tick 72 (sent after that tick's zero) has been seen, so a command sent now
    is handled after it."""
    rig.wait(lambda t: t.t_us >= ZERO_END_TICK * 1000, 10, what="t_us >= %d ms" % ZERO_END_TICK)


def arm(rig, fl=ACCEPT_DEFAULTS, scenario=""):
    boot_done(rig)
    s = rig.clear_faults(fl)
    ack = rig.wait(lambda t: t.ack == s, ARM_TIMEOUT, what="CLEAR_FAULTS ack")
    on = rig.wait(lambda t: t.faults & STAGE_ON, ARM_TIMEOUT, what="STAGE_ON")
    return ack, on


def hold(rig, mv, ms=150):
    """Commands mv (repeated as the feed) and runs ms of device time."""
    rig.feed_mv = mv
    s = rig.set_voltage(mv)
    rig.wait(lambda t: t.ack == s, 5, what="SET_VOLTAGE %d ack" % mv)
    return rig.run_device(ms)


def tol(applied):
    return 100 + abs(applied) * 0.05


def fault_safe_event(rig, fault, timeout=5.0):
    return rig.wait_event("fault-safe", timeout, fault=fault)


# ---- Scenarios ------------------------------------------------------------------

def scen_basic(work):
    """Boot, INFO/CALIBRATION, disarmed start, the uncalibrated board, arming,
    tracking, the clamp, the command watchdog."""
    sc = "basic"
    rig = Rig([], sc, work, eeprom=os.path.join(work, "basic.eeprom"), start_on_input=True)
    try:
        # The host's first bytes start the MCU: this CLEAR_FAULTS arrives in
        # the first millisecond, while the zeros are measured.
        s0 = rig.clear_faults(ACCEPT_DEFAULTS)
        err = rig.wait_answer("error", timeout=5, feed=False)
        t_at = rig.tlm[err[2] - 1].t_us if err[2] else 0
        check(err[:2] == (ERR_REFUSED, CLEAR_FAULTS),
              "CLEAR_FAULTS during the zeroing refused: ERROR(REFUSED, 0x04) (got %s, near t_us=%d)" % (err[:2], t_at), sc)
        info, cal = rig.info(feed=False)
        check(info.fw_major == 2, "INFO: fw %d.%d" % (info.fw_major, info.fw_minor), sc)
        check(info.reset_cause == POWER_ON, "INFO: reset_cause power-on (0x%02x)" % info.reset_cause, sc)
        check(info.cal_state == 0 and info.board_id == 0, "INFO: cal_state 0 (defaults), board_id 0", sc)
        check((info.rating_mv, info.hard_limit_mv) == (3000, HARD_LIMIT),
              "INFO: rating %d mV, hard limit %d mV" % (info.rating_mv, info.hard_limit_mv), sc)
        check((info.watchdog_ms, info.hw_watchdog_ms, info.telemetry_hz) == (100, 32, 1000),
              "INFO: watchdog %d ms, hardware watchdog %d ms, %d Hz" % (info.watchdog_ms, info.hw_watchdog_ms, info.telemetry_hz), sc)
        check((info.dac_bits, info.adc_bits, info.laser_full_scale, info.overcurrent_ma) == (12, 12, 4096, 1250),
              "INFO: 12/12 bits, laser_full_scale 4096, overcurrent 1250 mA", sc)
        check(4500 <= info.avcc_mv <= 5500 or info.avcc_mv == 0,
              "INFO: avcc_mv %d (simavr's bandgap; 0 = no conversion)" % info.avcc_mv, sc)
        NOTES.append("avcc_mv under simavr: %d" % info.avcc_mv)
        check((cal.cal_state, cal.dac_fs_mv, cal.dac_offset_mv, cal.current_na_per_count,
               cal.laser_min_um, cal.laser_span_um) == (0, 2940, 0, 1000000, -10000, 20000),
              "CALIBRATION follows INFO: the defaults (fs 2940 mV)", sc)
        t = rig.wait(lambda t: True, 5, feed=False)
        check(t.faults & RESET and t.faults & UNCALIBRATED and not t.faults & STAGE_ON and t.applied == 0,
              "starts disarmed: %s, applied %d" % (flags(t.faults), t.applied), sc)
        boot_done(rig)
        info, cal = rig.info()
        check(abs(cal.current_zero_counts - 2048) <= 2 and cal.readback_zero_counts == 2048,
              "zeros: current %d counts (measured), readback %d (the design's, not measured)"
              % (cal.current_zero_counts, cal.readback_zero_counts), sc)
        # t_us: exactly 1000 per frame
        seqs = [(a, b) for a, b in zip(rig.tlm, rig.tlm[1:]) if (b.seq - a.seq) & 0xFFFF == 1]
        check(seqs and all(b.t_us - a.t_us == 1000 for a, b in seqs),
              "t_us advances by 1000 per frame (%d pairs)" % len(seqs), sc)

        # Uncalibrated: CLEAR_FAULTS without ACCEPT_DEFAULTS leaves UNCALIBRATED.
        s = rig.clear_faults(0)
        t = rig.wait(lambda t: t.ack == s, 5, what="ack")
        check(t.faults & UNCALIBRATED and not t.faults & RESET,
              "CLEAR_FAULTS without ACCEPT_DEFAULTS: %s" % flags(t.faults), sc)
        s = rig.set_voltage(1000)
        t = rig.wait(lambda t: t.ack == s, 5, what="ack")
        end = rig.run_device(60)
        seen_on = any(x.faults & STAGE_ON or x.applied for x in rig.tlm if x.t_us >= t.t_us)
        check(not seen_on and not rig.find_events("stage-on"),
              "uncalibrated: does not arm (no STAGE_ON, applied 0, no ARM edges for 60 ms)", sc)
        check(t.commanded == 1000, "SET_VOLTAGE while not armed: acknowledged (commanded %d), not applied" % t.commanded, sc)

        # ACCEPT_DEFAULTS arms.
        s = rig.clear_faults(ACCEPT_DEFAULTS)
        acked = rig.wait(lambda t: t.ack == s, 5, what="ack")
        on = rig.wait(lambda t: t.faults & STAGE_ON, 5, what="STAGE_ON")
        before = [x for x in rig.tlm if x.t_us < on.t_us and x.t_us >= acked.t_us]
        check(not (acked.faults & LATCHED), "ACCEPT_DEFAULTS clears everything: %s" % flags(acked.faults), sc)
        e_ack = rig.wait_tlm_event(lambda e: e["ack"] == s, what="CLEAR_FAULTS ack")
        e_on = rig.wait_tlm_event(lambda e: int(e["faults"]) & STAGE_ON, what="STAGE_ON")
        dt = (e_on["t_us"] - e_ack["t_us"]) / 1000.0
        measure(sc, "CLEAR_FAULTS ack -> STAGE_ON (spec: 10 ms after the enable starts)", dt, 11,
                ok=9 <= dt <= 11)
        check(all(x.applied == 0 for x in before), "applied 0 until STAGE_ON", sc)
        ev_on = rig.find_events("stage-on")
        tl_on = [e for e in rig.find_events("tlm") if int(e["faults"]) & STAGE_ON]
        check(ev_on and tl_on and ev_on[0]["t"] < tl_on[0]["t"],
              "rigsim's relay closed (%.4f s) before STAGE_ON was reported (%.4f s)"
              % (ev_on[0]["t"] if ev_on else -1, tl_on[0]["t"] if tl_on else -1), sc)
        info, _ = rig.info()
        check(info.cal_state == 2, "INFO: cal_state 2 (defaults accepted)", sc)

        # Tracking.
        for mv, clamp in ((0, False), (1500, False), (-1500, False), (HARD_LIMIT, False),
                          (-HARD_LIMIT, False), (5000, True), (-4000, True), (0, False)):
            want, code = expected_applied(mv)
            last = hold(rig, mv, 150)
            tail = [x for x in rig.tlm if last.t_us - 40000 <= x.t_us <= last.t_us]
            ok_applied = all(x.applied == want and x.dac_code == code for x in tail)
            worst = max(abs(x.measured - x.applied) for x in tail)
            check(ok_applied and all(bool(x.faults & CLAMPED) == clamp for x in tail),
                  "SET_VOLTAGE %d: applied %d (want %d), CLAMPED %s, dac_code %d"
                  % (mv, tail[-1].applied, want, clamp, tail[-1].dac_code), sc)
            check(worst <= tol(want) and all(x.faults & STAGE_ON for x in tail),
                  "SET_VOLTAGE %d: |measured - applied| <= %d mV (worst %d over the last 40 ms)"
                  % (mv, tol(want), worst), sc)
        # the current on a 0 -> 1500 mV step into 20 ohm: ~75 mA at first
        # The command watchdog.
        hold(rig, 1000, 100)
        s = rig.heartbeat()
        rig.wait(lambda t: t.ack == s, 5, feed=False, what="ack")
        trip = rig.wait(lambda t: t.faults & WATCHDOG, 5, feed=False, what="WATCHDOG")
        e_fed = rig.wait_tlm_event(lambda e: e["ack"] == s, feed=False, what="the last feed's ack")
        e_trip = rig.wait_tlm_event(lambda e: int(e["faults"]) & WATCHDOG, feed=False, what="WATCHDOG")
        dt = (e_trip["t_us"] - e_fed["t_us"]) / 1000.0
        measure(sc, "last feed (first frame acking it) -> WATCHDOG latched", dt, 102, ok=99 <= dt <= 102)
        check(not trip.faults & STAGE_ON and trip.applied == 0,
              "WATCHDOG: STAGE_ON cleared, applied 0 (%s)" % flags(trip.faults), sc)
        off = rig.wait_event("stage-off", 5, feed=False)
        offs = [e for e in rig.find_events("stage-off") if e["t"] >= e_trip["t"] - 0.002]
        if offs:
            measure(sc, "WATCHDOG frame -> stage off (rigsim's charge pump)", (offs[0]["t"] - e_trip["t"]) * 1e3, PUMP_RELEASE_BOUND_MS)
        else:
            check(False, "a stage-off after the WATCHDOG frame (%s)" % off, sc)
        check(not rig.warnings(), "no rigsim warnings %s" % rig.warnings(), sc)
    finally:
        summ = rig.stop()
    return summ


def scen_calibration(work):
    sc = "calibration"
    ee = os.path.join(work, "cal.eeprom")
    rig = Rig([], sc, work, eeprom=ee)
    try:
        boot_done(rig)
        info, cal = rig.info()
        check(info.cal_state == 0, "fresh EEPROM: cal_state 0", sc)
        s = rig.set_calibration(0x1234ABCD, 3500, 0, 1000000, -10000, 20000)
        err = rig.wait_answer("error")
        check(err[:2] == (ERR_REFUSED, SET_CALIBRATION), "SET_CALIBRATION out of range (fs 3500) refused %s" % (err[:2],), sc)
        s = rig.set_calibration(0x1234ABCD, 2940, 0, 1000000, -10000, 20000)
        c = rig.wait_answer("cal", timeout=5)
        check(c.cal_state == 1 and c.dac_fs_mv == 2940, "SET_CALIBRATION while disarmed: CALIBRATION cal_state 1", sc)
        info, _ = rig.info()
        check(info.cal_state == 1 and info.board_id == 0x1234ABCD,
              "INFO after it: cal_state %d, board_id 0x%08x" % (info.cal_state, info.board_id), sc)
        ack, on = arm(rig, 0)
        check(on.faults & STAGE_ON, "calibrated: CLEAR_FAULTS without ACCEPT_DEFAULTS arms", sc)
        s = rig.set_calibration(0x1234ABCD, 2940, 0, 1000000, -10000, 20000)
        err = rig.wait_answer("error")
        check(err[:2] == (ERR_REFUSED, SET_CALIBRATION), "SET_CALIBRATION while armed refused %s" % (err[:2],), sc)
    finally:
        rig.stop()
    check(os.path.exists(ee) and os.path.getsize(ee) == 1024, "rigsim wrote the EEPROM file (1 KB)", sc)
    rig = Rig([], sc + "-restart", work, eeprom=ee)
    try:
        boot_done(rig)
        info, cal = rig.info()
        check(info.cal_state == 1 and info.board_id == 0x1234ABCD,
              "after a restart with the same EEPROM: cal_state %d, board_id 0x%08x" % (info.cal_state, info.board_id), sc)
        t = rig.wait(lambda t: True, 5)
        check(t.faults & RESET and not t.faults & UNCALIBRATED, "after the restart: %s" % flags(t.faults), sc)
        ack, on = arm(rig, 0)
        check(on.faults & STAGE_ON, "after the restart: arms without ACCEPT_DEFAULTS", sc)
    finally:
        rig.stop()


def armed_rig(sc, work, args, mv):
    rig = Rig(args, sc, work)
    arm(rig)
    hold(rig, mv, 100)
    return rig


def fault_onset(rig, fault, timeout=20.0):
    return rig.wait_event("fault", timeout, fault=fault)


def scen_dac_stuck(work):
    sc = "dac-stuck"
    rig = armed_rig(sc, work, ["--dac-stuck-after", "1.0"], 500)
    try:
        on = fault_onset(rig, "dac-stuck")
        check(on["stage"] == "on", "the stage was on at the onset", sc)
        rig.run_device(30)
        t = rig.tlm[-1]
        check(not t.faults & DAC, "a stuck DAC holding the same word goes unnoticed (it does what was written)", sc)
        hold_mv = 1500
        rig.feed_mv = hold_mv
        s = rig.set_voltage(hold_mv)
        ign = rig.wait_event("dac-word-ignored", 5)
        ev = fault_safe_event(rig, "dac-stuck")
        measure(sc, "first word not applied -> stage off", ev["ms_after_ignored"], 10)
        t = rig.wait(lambda t: t.faults & DAC, 5, what="DAC")
        check(not t.faults & STAGE_ON and t.applied == 0, "DAC latched, STAGE_ON cleared, applied 0 (%s)" % flags(t.faults), sc)
    finally:
        rig.stop()


def latching_fault(sc, work, fault, mv, bit, bit_name, then=None, what="onset -> stage off"):
    """Armed at `mv`, rigsim injects `fault` (its --FAULT-after) 1 s in: the stage
    is off within 10 ms of the onset and `bit` latches with STAGE_ON cleared and
    0 V applied; `then(rig, t)` checks what is particular to the fault."""
    rig = armed_rig(sc, work, ["--%s-after" % fault, "1.0"], mv)
    try:
        fault_onset(rig, fault)
        ev = fault_safe_event(rig, fault)
        measure(sc, what, ev["ms"], 10)
        t = rig.wait(lambda t: t.faults & bit, 5, what=bit_name)
        check(not t.faults & STAGE_ON and t.applied == 0, "%s latched (%s)" % (bit_name, flags(t.faults)), sc)
        if then:
            then(rig, t)
    finally:
        rig.stop()


def scen_dac_shutdown(work):
    latching_fault("dac-shutdown", work, "dac-shutdown", 1000, DAC, "DAC")


def scen_adc_dead(work):
    sc = "adc-dead"

    def persists(rig, t):
        rig.clear_faults(ACCEPT_DEFAULTS)
        rig.run_device(30)
        check(all(x.faults & SENSE and not x.faults & STAGE_ON for x in rig.tlm[-10:]),
              "CLEAR_FAULTS: SENSE latches again (its cause persists)", sc)

    latching_fault(sc, work, "adc-dead", 1000, SENSE, "SENSE", then=persists)


def after_reset_checks(rig, sc, cause, cause_name):
    t = rig.wait(lambda t: t.t_us < 60000 and t.faults & RESET, 10, what="telemetry after the reset")
    check(t.applied == 0 and not t.faults & STAGE_ON, "after the reset: %s, applied %d" % (flags(t.faults), t.applied), sc)
    info, cal = rig.info()
    check(info.reset_cause == cause, "INFO reset_cause %s (0x%02x)" % (cause_name, info.reset_cause), sc)
    return info, cal


# The zeros after a reset and the arming condition (docs/rig-protocol.md,
# "At reset", "Arming"), as the spec states them.
READBACK_ZERO = 2048     # the design's read-back zero: not measured
ZERO_SKIP_TICKS = 8      # ticks 1..8 skipped (K1 may still be closed)
ZERO_TICKS = 64          # the current zero: the mean of ticks 9..72
ZERO_END_TICK = ZERO_SKIP_TICKS + ZERO_TICKS
ZERO_TOL_COUNTS = 100
ARM_MEASURED_MV = 50     # |measured_mv| below this to start the enable
STAGE_SETTLE_TICKS = 10  # STAGE_ON this many ticks after the enable started
READBACK_TICKS = 3       # |measured - applied| off the tolerance: DAC on the 3rd
HOST_ARM_RETRY_MS = 5000  # the host retries arming for this long after a reset


def boot_frames(rig, start=0):
    """The telemetry of the last boot: from the last frame with t_us 1000
    (the first tick after a reset) at or after index start."""
    for k in range(len(rig.tlm) - 1, start - 1, -1):
        if rig.tlm[k].t_us == 1000:
            return rig.tlm[k:]
    return []


def clear_answer(rig, fl=ACCEPT_DEFAULTS, start=0):
    """Sends CLEAR_FAULTS; returns (refused, t_us): t_us of the last frame
    before the ERROR when refused, else of the first frame acknowledging it."""
    s = rig.clear_faults(fl)
    nerr = len(rig.errors)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        rig.service(True)
        if len(rig.errors) > nerr:
            e = rig.errors[nerr]
            if e[:2] != (ERR_REFUSED, CLEAR_FAULTS):
                raise Failed("CLEAR_FAULTS answered ERROR%s" % (e[:2],))
            return True, rig.tlm[e[2] - 1].t_us if e[2] else 0
        acks = [f for f in rig.tlm[start:] if f.ack == s]
        if acks:
            return False, acks[0].t_us
    raise Failed("CLEAR_FAULTS neither acknowledged nor refused")


def clear_until_accepted(rig, sc, start, retry_ms=10):
    """CLEAR_FAULTS every retry_ms of device time until accepted; checks that
    it was refused at least once, only before tick ZERO_END_TICK had run, and
    accepted after it. Returns the index in rig.tlm of the frame acking it."""
    refused = []   # the last tick before each refusal
    rig.wait(lambda t: True, 10, start=start, what="telemetry")
    while True:
        if rig.tlm[-1].t_us > 1000 * 1000:
            raise Failed("CLEAR_FAULTS still refused %d ms after the reset" % (rig.tlm[-1].t_us // 1000))
        was_refused, t_us = clear_answer(rig, start=start)
        if not was_refused:
            break
        refused.append(t_us // 1000)
        rig.run_device(retry_ms)
    k = next(i for i in range(len(rig.tlm) - 1, start - 1, -1) if rig.tlm[i].t_us == t_us)
    check(len(refused) >= 1 and all(r < ZERO_END_TICK for r in refused) and t_us // 1000 > ZERO_END_TICK,
          "CLEAR_FAULTS refused while the current zero is measured (after ticks %s: < %d), "
          "accepted after tick %d (ack at tick %d)"
          % (refused, ZERO_END_TICK, ZERO_END_TICK, t_us // 1000), sc)
    return k


def rearm_after_reset(rig, sc, start):
    """After a reset with the strip possibly still charged: CLEAR_FAULTS is
    refused through tick 72 (the current zero), then accepted; the stage's
    enable starts on the first tick after it with |measured_mv| < 50 mV (the
    strip discharging through K1's NC contact meanwhile; the host keeps
    feeding and waits up to 5 s); STAGE_ON 10 ticks later; nothing latches
    meanwhile, SENSE never. Returns the tick of STAGE_ON."""
    k_ack = clear_until_accepted(rig, sc, start)
    on = rig.wait(lambda t: t.faults & STAGE_ON or t.faults & LATCHED or t.t_us > HOST_ARM_RETRY_MS * 1000,
                  HOST_ARM_RETRY_MS / 1000.0 + 10, start=k_ack, what="STAGE_ON after the reset")
    info, cal = rig.info()
    frames = boot_frames(rig, start)
    seq_ok = frames and all((b.seq - a.seq) & 0xFFFF == 1 and b.t_us - a.t_us == 1000
                            for a, b in zip(frames, frames[1:]))
    check(seq_ok, "every frame since the reset received (%d, from t_us 1000)" % len(frames), sc)
    check(not any(f.faults & SENSE for f in frames), "no SENSE after the reset", sc)
    check(abs(cal.current_zero_counts - 2048) <= 2 and cal.readback_zero_counts == READBACK_ZERO,
          "CALIBRATION: current zero %d counts (ticks %d-%d), read-back zero %d (the design's)"
          % (cal.current_zero_counts, ZERO_SKIP_TICKS + 1, ZERO_END_TICK, cal.readback_zero_counts), sc)
    if not on.faults & STAGE_ON:
        check(False, "STAGE_ON within %d ms of the reset (%r)" % (HOST_ARM_RETRY_MS, on), sc)
        return None
    seg = rig.tlm[k_ack:rig.tlm.index(on) + 1]
    check(not any(f.faults & LATCHED for f in seg), "nothing latched from the acceptance to STAGE_ON", sc)
    first = next((i for i, f in enumerate(seg) if abs(f.measured) < ARM_MEASURED_MV), None)
    check(first is not None and seg[first].t_us + STAGE_SETTLE_TICKS * 1000 == on.t_us,
          "the enable started on the first tick with |measured| < %d mV (tick %s, %+d mV; %d ticks at >= %d mV "
          "before it since the acceptance), STAGE_ON %d ticks later (tick %d)"
          % (ARM_MEASURED_MV, seg[first].t_us // 1000 if first is not None else "-",
             seg[first].measured if first is not None else 0, first or 0, ARM_MEASURED_MV,
             STAGE_SETTLE_TICKS, on.t_us // 1000), sc)
    measure(sc, "reset -> STAGE_ON (strip discharged to < 50 mV; host retries 5 s)",
            on.t_us / 1000.0, HOST_ARM_RETRY_MS)
    peak = max(frames[:on.t_us // 1000], key=lambda f: abs(f.measured))
    NOTES.append("%s: measured %+d mV at most after the reset (tick %d), "
                 "current zero %d counts, CLEAR_FAULTS accepted at tick %d, STAGE_ON at tick %d"
                 % (sc, peak.measured, peak.t_us // 1000, cal.current_zero_counts,
                    rig.tlm[k_ack].t_us // 1000, on.t_us // 1000))
    return on.t_us // 1000


def resetting_fault(sc, work, args, mv, fault, what, bound, cause, cause_name, between=None):
    """Armed at `mv`, rigsim injects `fault` (a reset of the MCU): the stage is off
    within `bound` ms of the onset; `between(rig)` checks what is particular to
    the fault; then the drive comes back disarmed, reports the reset and its
    `cause`, and arms again."""
    rig = armed_rig(sc, work, args, mv)
    try:
        start = len(rig.tlm)   # the frames after the reset come after this
        fault_onset(rig, fault)
        ev = fault_safe_event(rig, fault)
        measure(sc, what, ev["ms"], bound)
        if between:
            between(rig)
        after_reset_checks(rig, sc, cause, cause_name)
        rig.feed_mv = None
        rearm_after_reset(rig, sc, start)
    finally:
        rig.stop()


def scen_hang(work):
    sc = "hang"

    def watchdog_reset(rig):
        rs = rig.wait_event("fault-reset", 5, fault="hang")
        check(rs["cause"] == "watchdog", "the MCU reset by its watchdog (%s)" % rs["cause"], sc)
        measure(sc, "onset -> MCU reset (32 ms after the last tick's feed)", rs["ms"], 34,
                ok=30 <= rs["ms"] <= 34)

    resetting_fault(sc, work, ["--hang-after", "1.0"], 1000, "hang",
                    "onset -> stage off (bound: the hardware watchdog's period)", 32,
                    HW_WATCHDOG, "watchdog", between=watchdog_reset)


def mcu_release(rig):
    rig.wait_event("mcu-release", 5)


def scen_brownout(work):
    resetting_fault("brownout", work, ["--brownout-after", "1.0", "--brownout-ms", "50"], 1500,
                    "brownout", "onset (MCU held in reset) -> stage off", PUMP_RELEASE_BOUND_MS,
                    BROWN_OUT, "brown-out", between=mcu_release)


def scen_brownout100(work):
    """A brown-out at the hard limit with a 100 ohm strip charged for ~5 s
    (charging tau C * (100 || R_p) = 1.7 s; discharging through K1's 10 ohm,
    C * (110 || R_p) = 1.8 s): the drive arms once the read-back is below
    50 mV. (The settled-run rule's zero was biased by +25 counts here, and the
    drive then never armed.)"""
    resetting_fault("brownout-100ohm", work,
                    ["--strip-ohm", "100", "--brownout-after", "5.0", "--brownout-ms", "50"], HARD_LIMIT,
                    "brownout", "onset (MCU held in reset) -> stage off", PUMP_RELEASE_BOUND_MS,
                    BROWN_OUT, "brown-out", between=mcu_release)


def scen_reset(work):
    resetting_fault("reset", work, ["--reset-after", "1.0"], 200, "reset",
                    "external reset -> stage off", PUMP_RELEASE_BOUND_MS + 1, EXTERNAL, "external")


def scen_reset3(work):
    """An external reset at the hard limit into 3 ohm: the charge pump holds
    K1 for its release after the reset while the boot's 0 V word pulls the
    strip's charge back through the shunt (~0.95 A): the current zero skips
    those ticks."""
    sc = "reset-3ohm"
    rig = armed_rig(sc, work, ["--strip-ohm", "3", "--reset-after", "1.0"], HARD_LIMIT)
    try:
        start = len(rig.tlm)
        fault_onset(rig, "reset")
        ev = fault_safe_event(rig, "reset")
        measure(sc, "external reset -> stage off", ev["ms"], PUMP_RELEASE_BOUND_MS + 1)
        after_reset_checks(rig, sc, EXTERNAL, "external")
        rig.feed_mv = None
        rearm_after_reset(rig, sc, start)
        frames = boot_frames(rig, start)
        back = [f for f in frames[:ZERO_SKIP_TICKS] if abs(f.current_ua) > 100000]
        NOTES.append("%s: |current| > 100 mA on ticks %s after the reset (the relay's release), %.0f mA at most"
                     % (sc, [f.t_us // 1000 for f in back],
                        max(abs(f.current_ua) for f in frames[:ZERO_END_TICK]) / 1000.0))
        check(not any(abs(f.current_ua) > 20000 for f in frames[ZERO_SKIP_TICKS:ZERO_END_TICK]),
              "no current on ticks %d-%d (the relay had released)" % (ZERO_SKIP_TICKS + 1, ZERO_END_TICK), sc)
    finally:
        rig.stop()


def scen_readback_offset(work):
    """A read-back offset (300 mV at CH1's input from the power-on, 600 mV at
    the strip): the read-back zero is the design's, so measured_mv shows the
    offset; CLEAR_FAULTS is refused through tick 72, then accepted; nothing
    latches (no SENSE), and the stage never arms (|measured| >= 50 mV)."""
    sc = "readback-offset"
    rig = Rig(["--readback-offset-after", "0", "300"], sc, work)
    try:
        k_ack = clear_until_accepted(rig, sc, 0)
        rig.run_device(1000)
        info, cal = rig.info()
        frames = boot_frames(rig)
        tail = rig.tlm[k_ack:]
        check(frames and all(abs(f.measured - 600) <= 4 for f in frames),
              "measured_mv shows the offset from the first tick (%+d .. %+d mV, %d frames)"
              % (min(f.measured for f in frames), max(f.measured for f in frames), len(frames)), sc)
        check(not any(f.faults & SENSE for f in frames), "no SENSE", sc)
        check(tail and all(not f.faults & (LATCHED | STAGE_ON) and f.applied == 0 for f in tail),
              "after the acceptance nothing latched, the stage stays off (%d frames, applied 0)"
              % (len(tail)), sc)
        check(not rig.find_events("stage-on"), "the stage never came on (rigsim's charge pump)", sc)
        check(cal.readback_zero_counts == READBACK_ZERO and abs(cal.current_zero_counts - 2048) <= 2,
              "CALIBRATION: read-back zero %d (the design's), current zero %d"
              % (cal.readback_zero_counts, cal.current_zero_counts), sc)
    finally:
        rig.stop()


def scen_current_offset(work):
    """A current-sense offset (150 mA at CH0's input from the power-on): the
    current zero (ticks 9-72) is 150 counts from 2048: SENSE on tick 72, and
    again after every CLEAR_FAULTS (the cause persists until the next reset)."""
    sc = "current-offset"
    rig = Rig(["--current-offset-after", "0", "150"], sc, work)
    try:
        refused, t_us = clear_answer(rig)
        check(refused and t_us // 1000 < ZERO_END_TICK,
              "CLEAR_FAULTS refused while zeroing (after tick %d)" % (t_us // 1000), sc)
        t = rig.wait(lambda t: t.faults & SENSE, 10, start=0, what="SENSE")
        frames = boot_frames(rig)
        before = [f for f in frames if f.t_us < t.t_us]
        check(len(before) == t.t_us // 1000 - 1 and not any(f.faults & SENSE for f in before),
              "no SENSE before it (%d frames since the reset)" % len(before), sc)
        measure(sc, "reset -> SENSE latched (current zero out of range; rule: tick %d)" % ZERO_END_TICK,
                t.t_us / 1000.0, ZERO_END_TICK, ok=t.t_us == ZERO_END_TICK * 1000)
        info, cal = rig.info()
        check(abs(cal.current_zero_counts - 2198) <= 2 and cal.readback_zero_counts == READBACK_ZERO,
              "CALIBRATION: current zero %d counts (2048 + 150, reported as measured), read-back zero %d"
              % (cal.current_zero_counts, cal.readback_zero_counts), sc)
        for n in (1, 2):
            refused, t_us = clear_answer(rig)
            check(not refused, "CLEAR_FAULTS #%d after the zeroing accepted (ack at tick %d)" % (n, t_us // 1000), sc)
            rig.run_device(30)
            k = next(i for i in range(len(rig.tlm) - 1, -1, -1) if rig.tlm[i].t_us == t_us)
            tail = rig.tlm[k:]
            check(tail[0].faults & SENSE and not tail[0].faults & RESET
                  and all(f.faults & SENSE and not f.faults & STAGE_ON and f.applied == 0 for f in tail),
                  "#%d: SENSE re-latched on the acknowledging tick (%s), the stage stays off"
                  % (n, flags(tail[0].faults)), sc)
        check(not rig.find_events("stage-on"), "the stage never came on", sc)
    finally:
        rig.stop()


def scen_stage_dead(work):
    """The stage does not follow: the op-amp's output at 0 V while the relay,
    the DAC and its monitor work. Only the read-back of the strip's voltage
    sees it: DAC on the 3rd tick, then the charge pump lets go."""
    sc = "stage-dead"
    rig = armed_rig(sc, work, ["--stage-dead-after", "1.0"], 1500)
    try:
        start = len(rig.tlm)
        on = fault_onset(rig, "stage-dead")
        check(on["stage"] == "on", "the stage was on at the onset", sc)
        ev = fault_safe_event(rig, "stage-dead")
        measure(sc, "onset -> stage off", ev["ms"], 10)
        e_dac = rig.wait_tlm_event(lambda e: int(e["faults"]) & DAC, what="DAC")
        t = rig.wait(lambda t: t.faults & DAC, 5, start=start, what="DAC")
        measure(sc, "onset -> the frame reporting DAC (%d ticks + the next tick + the frame)" % READBACK_TICKS,
                (e_dac["t"] - on["t"]) * 1e3, READBACK_TICKS + 2)
        k = rig.tlm.index(t)
        prev = rig.tlm[k - READBACK_TICKS:k]
        bad = [abs(x.measured - x.applied) > tol(x.applied) for x in prev]
        check(bad == [False] + [True] * (READBACK_TICKS - 1) and abs(t.measured) <= 100,
              "%d ticks off the tolerance before the latching tick, the %s (measured/applied %s, then %d)"
              % (READBACK_TICKS - 1, {2: "2nd", 3: "3rd"}.get(READBACK_TICKS, "%dth" % READBACK_TICKS),
                 ["%d/%d" % (x.measured, x.applied) for x in prev],
                 t.measured), sc)
        check(all(x.faults & STAGE_ON for x in prev), "STAGE_ON until the latching tick", sc)
        check(not t.faults & STAGE_ON and t.applied == 0 and not t.faults & (SENSE | OVERCURRENT),
              "DAC latched alone, STAGE_ON cleared, applied 0 (%s)" % flags(t.faults), sc)
        off = [e for e in rig.find_events("stage-off") if e["t"] >= on["t"]]
        check(off and off[0]["t"] - e_dac["t"] <= PUMP_RELEASE_BOUND_MS / 1e3,
              "the charge pump let go %.2f ms after the DAC frame (<= the release bound)"
              % ((off[0]["t"] - e_dac["t"]) * 1e3 if off else -1), sc)
    finally:
        rig.stop()


def scen_strip3(work):
    sc = "strip-3ohm"
    rig = Rig(["--strip-ohm", "3"], sc, work)
    try:
        arm(rig)
        hold(rig, 0, 50)
        n0 = len(rig.tlm)
        hold(rig, 3000, 400)
        hold(rig, 0, 400)
        seg = rig.tlm[n0:]
        peak = max(abs(x.current_ua) for x in seg) / 1e6
        check(not any(x.faults & OVERCURRENT for x in seg), "0 -> 3000 -> 0 mV into 3 ohm: no OVERCURRENT", sc)
        check(all(x.faults & STAGE_ON for x in seg[-5:]), "still on at the end", sc)
        measure(sc, "peak |current| on the steps (near 0.97 A)", peak, 1.0, ok=0.90 <= peak <= 1.0, unit="A")
        up = [x for x in seg if x.commanded == 3000]
        want, _ = expected_applied(3000)
        check(up and up[-1].applied == want and up[-1].faults & CLAMPED,
              "3000 mV clamped to the hard limit %d (applied %d)" % (HARD_LIMIT, want), sc)
    finally:
        summ = rig.stop()
    if "peak_a" in summ:
        NOTES.append("strip 3 ohm: rigsim's model peak current %.3f A" % summ["peak_a"])
    return summ


def scen_short(work):
    sc = "short"

    def at_the_limit(rig, t):
        big = [x for x in rig.tlm if abs(x.current_ua) > 1250000]
        check(big and max(abs(x.current_ua) for x in big) <= 1650000,
              "the current sat at the op-amp's limit (%.3f A)" % (max(abs(x.current_ua) for x in big) / 1e6 if big else 0), sc)

    latching_fault(sc, work, "short", 1000, OVERCURRENT, "OVERCURRENT", then=at_the_limit,
                   what="short -> stage off")


def scen_garbage(work):
    """Garbage with false headers, then a command: applied within the spec's
    bound (a held false candidate: 3 ms of line silence, + the next tick,
    + the telemetry frame that shows it)."""
    sc = "garbage"
    rig = Rig([], sc, work)
    try:
        arm(rig)
        hold(rig, 0, 50)
        cases = [
            ("no false header", b"\x00\x13\x37\x5a\xff", False),
            ("A5 5A 00 00 08 (not a frame start)", bytes.fromhex("A55A000008") + b"\x11" * 3, False),
            ("A5 5A 02 01 08 (SET_VOLTAGE, wrong length)", bytes.fromhex("A55A020108") + b"\x22" * 2, False),
            ("v1 HEARTBEAT frame (answered VERSION)", bytes.fromhex("A55A010202341277C3"), False),
            ("A5 5A 02 81 19 (TELEMETRY, right length: held)", bytes.fromhex("A55A028119") + b"\x33" * 4, True),
            ("A5 5A 07 40 20 (a later version: held)", bytes.fromhex("A55A074020"), True),
        ]
        mv = 400
        for name, junk, held in cases:
            mv = -mv if mv > 0 else -mv + 100
            rig.run(0.03)
            rig.heartbeat()
            rig.run(0.01, feed=False)       # a gap: the burst stands alone
            s = rig.next_seq()
            nerr = len(rig.errors)
            rig.send(junk + frame(SET_VOLTAGE, struct.pack("<Hh", s, mv)))
            rig.last_feed = time.monotonic()
            rig.feed_mv = None
            # no feeding until it is acknowledged (the command feeds the
            # watchdog itself): a heartbeat must not join its burst
            t = rig.wait(lambda t: t.ack == s, 5, feed=False, what="ack")
            check(t.applied == expected_applied(mv)[0],
                  "%s: then SET_VOLTAGE %d applied (%d)" % (name, mv, t.applied), sc)
            ack_ev = rig.wait_event("tlm", 5, feed=False, ack=float(s))
            bursts = [e for e in rig.find_events("rx-burst") if e["end"] <= ack_ev["t"]]
            if not bursts:
                check(False, "%s: rigsim's burst of the command" % name, sc)
                continue
            b = bursts[-1]
            dt = (ack_ev["t"] - b["end"]) * 1e3
            bound = 3 + 1 + 1 if held else 2.0
            measure(sc, "%s: last byte -> telemetry acking it" % name, dt, bound)
        t = rig.tlm[-1]
        check(t.rx_errors > 0, "rx_errors counts the rejected candidates (%d)" % t.rx_errors, sc)
        check(any(e[:2] == (ERR_VERSION, 1) for e in rig.errors), "the v1 frame answered ERROR(VERSION, 1)", sc)
    finally:
        rig.stop()


SCENARIOS = [
    ("basic", scen_basic),
    ("calibration", scen_calibration),
    ("dac-stuck", scen_dac_stuck),
    ("dac-shutdown", scen_dac_shutdown),
    ("stage-dead", scen_stage_dead),
    ("adc-dead", scen_adc_dead),
    ("hang", scen_hang),
    ("brownout", scen_brownout),
    ("brownout-100ohm", scen_brownout100),
    ("reset", scen_reset),
    ("reset-3ohm", scen_reset3),
    ("readback-offset", scen_readback_offset),
    ("current-offset", scen_current_offset),
    ("strip-3ohm", scen_strip3),
    ("short", scen_short),
    ("garbage", scen_garbage),
]


def main():
    global ARGS
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elf", default=os.path.join(FW, "build", "ipmc-drive.elf"))
    ap.add_argument("--rigsim", default=os.path.join(FW, "build", "rigsim"))
    ap.add_argument("--only", default="", help="comma-separated scenario names")
    ap.add_argument("--keep", action="store_true", help="keep the work directory (rigsim logs)")
    ARGS = ap.parse_args()
    for p in (ARGS.elf, ARGS.rigsim):
        if not os.path.exists(p):
            sys.exit("fil.py: %s is missing (make -C firmware all sim)" % p)
    only = set(x for x in ARGS.only.split(",") if x)
    work = tempfile.mkdtemp(prefix="fil-")
    tick_max = 0
    tick_means = []
    t_start = time.monotonic()
    try:
        for name, fn in SCENARIOS:
            if only and name not in only:
                continue
            print("== %s" % name)
            try:
                summ = fn(work)
            except Failed as e:
                print("  FAIL  %s" % e)
                FAILURES.append("%s: %s" % (name, e))
                summ = None
            except Exception as e:  # a bug here is a failure too
                print("  FAIL  %s: %r" % (name, e))
                FAILURES.append("%s: %r" % (name, e))
                summ = None
            # the tick's cycles, from every log of this scenario
            for f in os.listdir(work):
                if f.startswith(name) and f.endswith(".log"):
                    for line in open(os.path.join(work, f)):
                        m = re.search(r"tick max_cycles=(\d+) mean_cycles=(\d+)", line)
                        if m:
                            tick_max = max(tick_max, int(m.group(1)))
                            tick_means.append(int(m.group(2)))
    finally:
        if ARGS.keep:
            print("logs kept in %s" % work)
        else:
            shutil.rmtree(work, ignore_errors=True)

    print("\n== times to safe and other timings (simulated time: device t_us, rigsim events)")
    print("%-13s %-66s %8s %8s  %s" % ("scenario", "measure", "value", "bound", ""))
    for sc, what, value, bound, unit, ok in TABLE:
        shown = "-" if value is None else ("%.2f" % value)
        print("%-13s %-66s %8s %8s  %s%s" % (sc, what[:66], shown + " " + unit if unit != "ms" else shown,
                                              bound, "" if unit == "ms" else "", "ok" if ok else "FAIL"))
    if tick_means:
        print("\ntick (PB0 test point, all runs): max %d cycles (%.1f us of 1000), mean %d"
              % (tick_max, tick_max / 16.0, sum(tick_means) // len(tick_means)))
    for n in NOTES:
        print("note: %s" % n)
    print("\nfil.py: %d failures in %.0f s" % (len(FAILURES), time.monotonic() - t_start))
    for f in FAILURES:
        print("  " + f)
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
