#!/usr/bin/env bash
# Hardware CI for the rig's drive: builds the firmware with Debian's gcc-avr and
# avr-libc, runs the protocol vectors on the host and on the ATmega328P under
# simavr, builds the simavr harness (rigsim), and runs the firmware in the loop
# against it over a pseudo-terminal.
#
# What this proves and what it does not: docs/rig-wiring.md, "What CI runs".
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

step() { printf '\n== %s\n' "$*"; }

PACKAGES=(gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config make gcc python3 ffmpeg)
PACKAGES+=(ngspice) # hardware/: the ngspice checks

step "packages: ${PACKAGES[*]}"
missing=()
for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2> /dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
    SUDO=()
    [[ $(id -u) -eq 0 ]] || SUDO=(sudo)
    "${SUDO[@]}" apt-get update
    DEBIAN_FRONTEND=noninteractive "${SUDO[@]}" apt-get install -y --no-install-recommends "${missing[@]}"
else
    echo "all present"
fi

# hardware/ (the reference drive v2's board): its analog checks under ngspice, and the
# schematic against the BOM, the pin map and the SPICE netlist. hardware/README.md.
step "hardware: ngspice checks and schematic/BOM consistency"
timeout --kill-after=10 900 hardware/spice/check.sh
python3 hardware/kicad/check_schematic.py

step "make -C firmware (build/ipmc-drive.elf, .hex)"
make -C firmware

step "make -C firmware test (protocol vectors on the host)"
make -C firmware test

step "make -C firmware test-avr (protocol vectors on the ATmega328P under simavr)"
timeout --kill-after=10 600 make -C firmware test-avr

step "make -C firmware sim (rigsim)"
make -C firmware sim

# Protocol v2 at the protocol level, no host CLI needed: one rigsim per scenario (boot and
# INFO/CALIBRATION, calibration in EEPROM across a restart, arming, tracking, the command
# and hardware watchdogs, every fault rigsim injects, resync after garbage), its times to
# safe in a table.
step "firmware in the loop, protocol level: firmware/test/fil.py (rigsim, one run per scenario)"
timeout --kill-after=10 900 python3 firmware/test/fil.py

# firmware in the loop: the real host CLI against rigsim ----------------------
# rigsim runs ipmc-drive.elf in real time and puts its UART on a pty ($WORK/NAME.pty, a
# symlink), opened by the host like a serial port. One board's EEPROM ($WORK/board.eeprom)
# goes through the whole story: blank, checked, calibrated on a dummy, brought up, then
# driving a strip, then the faults the host must see and report.

# The host side is the real CLI (built here if CI has not built it yet).
IPMC=${IPMC:-target/release/ipmc}
if [[ ! -x $IPMC ]]; then
    cargo build --quiet --release -p ipmc-cli
fi

# host ARGS...: the host CLI, bounded. A command that hangs fails its step with its name
# instead of holding CI until its hard limit.
HOST_TIMEOUT_S=${HOST_TIMEOUT_S:-180}
host() {
    local status=0
    timeout --kill-after=10 "$HOST_TIMEOUT_S" "$IPMC" "$@" || status=$?
    if ((status == 124 || status == 137)); then
        echo "ipmc $* did not end within $HOST_TIMEOUT_S s" >&2
    fi
    return "$status"
}

# Passes when the JSON on stdin has the given compact "key":value fragment.
expect() { grep -q -- "$1" || { echo "expected $1" >&2; return 1; }; }

RIGSIM_PID=
# start_rigsim NAME [rigsim options...]: a rigsim on $WORK/NAME.pty, log $WORK/NAME.log.
start_rigsim() {
    local name=$1
    shift
    LINK="$WORK/$name.pty"
    firmware/build/rigsim --link "$LINK" "$@" firmware/build/ipmc-drive.elf > "$WORK/$name.log" 2>&1 &
    RIGSIM_PID=$!
    for _ in $(seq 100); do
        [[ -e $LINK ]] && break
        kill -0 "$RIGSIM_PID" 2> /dev/null || break
        sleep 0.1
    done
    if [[ ! -e $LINK ]]; then
        echo "rigsim did not create $LINK:" >&2
        cat "$WORK/$name.log" >&2
        exit 1
    fi
}

# stop_rigsim NAME: it must have survived; its events (times to safe) and statistics.
stop_rigsim() {
    local name=$1
    if ! kill -0 "$RIGSIM_PID" 2> /dev/null; then
        echo "rigsim exited early:" >&2
        cat "$WORK/$name.log" >&2
        exit 1
    fi
    kill "$RIGSIM_PID"
    wait "$RIGSIM_PID" 2> /dev/null || true
    RIGSIM_PID=
    grep -E 'event=(fault|reset|stage)' "$WORK/$name.log" | head -n 20 || true
    tail -n 1 "$WORK/$name.log"
}

run_fil_bringup() {
    step "firmware in the loop: a blank board on a 22 ohm dummy: rig check (uncalibrated), rig calibrate, rig bringup"
    start_rigsim dummy --dummy-ohm 22 --eeprom "$WORK/board.eeprom"
    host rig check --drive "serial:$LINK" --json > "$WORK/check-blank.json"
    expect '"calibration":"defaults"' < "$WORK/check-blank.json"
    expect '"passed":true' < "$WORK/check-blank.json"
    host rig calibrate --drive "serial:$LINK" --dummy-ohm 22 --board-id 1 --json > "$WORK/calibrate.json"
    cat "$WORK/calibrate.json"
    expect '"stored":true' < "$WORK/calibrate.json"
    host rig bringup --drive "serial:$LINK" --dummy-ohm 22
    stop_rigsim dummy
}

run_fil_strip() {
    step "firmware in the loop: the calibrated board on the strip: rig info, rig check, ipmc run (laser PID at 1 kHz, 2 mm step)"
    start_rigsim strip --eeprom "$WORK/board.eeprom"
    host rig info --drive "serial:$LINK" --json > "$WORK/info.json"
    cat "$WORK/info.json"
    expect '"state":"calibrated"' < "$WORK/info.json"
    expect '"board_id":1' < "$WORK/info.json"
    host rig check --drive "serial:$LINK"
    # The check left the drive tripped by its watchdog: ipmc run re-arms it.
    host run --drive "serial:$LINK" --feedback laser --reference step:2 --duration 5 --rest 0.5 \
        --log "$WORK/fil-log.csv" --json > "$WORK/fil-run.json"
    cat "$WORK/fil-run.json"
    expect '"reason":"completed"' < "$WORK/fil-run.json"
    expect '"held_to_end":true' < "$WORK/fil-run.json"
    step "firmware in the loop: ipmc run --open-loop, a 0.5 Hz square for identification, then ipmc identify"
    host run --drive "serial:$LINK" --feedback laser --open-loop --input square:0.5:1 --duration 4 --rest 0.5 \
        --out "$WORK/fil-rec.csv" --json > /dev/null
    host identify --input "$WORK/fil-rec.csv" --order 1
    stop_rigsim strip
}

# run_fil_fault NAME "RIGSIM OPTIONS" "RUN OPTIONS" FRAGMENT...: ipmc run must stop at 0 V
# with each JSON fragment in its summary.
run_fil_fault() {
    local name=$1 sim=$2 run=$3
    shift 3
    step "firmware in the loop: $name (rigsim $sim; ipmc run $run)"
    cp "$WORK/board.eeprom" "$WORK/$name.eeprom"
    # shellcheck disable=SC2086 # the options are words
    start_rigsim "$name" --eeprom "$WORK/$name.eeprom" $sim
    # shellcheck disable=SC2086
    if host run --drive "serial:$LINK" --feedback laser $run --rest 0.5 --json > "$WORK/$name.json"; then
        echo "ipmc run did not stop on $name" >&2
        cat "$WORK/$name.json" >&2
        return 1
    fi
    cat "$WORK/$name.json"
    local f
    for f in "$@" '"final_applied_v":0.0'; do
        expect "$f" < "$WORK/$name.json"
    done
    stop_rigsim "$name"
}

run_fil_faults() {
    # A square reference: the open circuit shows at the next edge's transient.
    run_fil_fault unplug "--open-circuit-after 3" "--reference square:0.5:2 --duration 8" '"fault":"open_circuit"'
    # Open loop: a 2 V edge the stuck DAC does not follow (a closed loop moves the command by
    # a few mV a tick, and the host's open-circuit detector may see it first).
    run_fil_fault dac-stuck "--dac-stuck-after 3" "--open-loop --input square:0.5:1 --duration 8" '"fault":"drive"' 'dac'
    run_fil_fault reset "--reset-after 3" "--reference step:2 --duration 6" '"fault":"drive"' 'cause external'
    run_fil_fault brownout "--brownout-after 3" "--reference step:2 --duration 6" '"fault":"drive"' 'cause brown-out'
    run_fil_fault hang "--hang-after 3" "--reference step:2 --duration 6" 'cause watchdog'
    run_fil_fault short "--strip-ohm 3 --short-after 3" "--strip-ohm 3 --reference step:2 --duration 6" 'overcurrent'
    step "firmware in the loop: a 3 ohm strip (peaks near 1 A): no false trip"
    cp "$WORK/board.eeprom" "$WORK/3ohm.eeprom"
    start_rigsim 3ohm --eeprom "$WORK/3ohm.eeprom" --strip-ohm 3
    host run --drive "serial:$LINK" --feedback laser --strip-ohm 3 --reference square:0.5:2 --duration 4 --rest 0.5 --json > "$WORK/3ohm.json"
    cat "$WORK/3ohm.json"
    expect '"reason":"completed"' < "$WORK/3ohm.json"
    stop_rigsim 3ohm
}

# The camera through ffmpeg: the emulator's Y4M (Cmono) decoded and re-encoded by ffmpeg as
# 4:2:0, as a webcam's `ffmpeg -f v4l2 … -f yuv4mpegpipe -` gives it, into `ipmc run --camera -`.
run_ffmpeg_camera() {
    step "camera through ffmpeg: ipmc rig emulate | ffmpeg (yuv420p) | ipmc run --camera -"
    local link="$WORK/rig-ffmpeg"
    # When ipmc run ends, ffmpeg and the emulator upstream end on a broken pipe: only
    # ipmc run's status counts.
    set +o pipefail
    host rig emulate --link "$link" --video - --duration 30 2> "$WORK/emulate.log" \
        | ffmpeg -loglevel fatal -f yuv4mpegpipe -i - -pix_fmt yuv420p -f yuv4mpegpipe - \
        | host run --drive "serial:$link" --camera - --reference step:5 --duration 4 --rest 0.5 --json > "$WORK/ffmpeg-run.json"
    local status=${PIPESTATUS[2]}
    set -o pipefail
    [[ $status -eq 0 ]] || { echo "ipmc run exited with $status" >&2; return 1; }
    cat "$WORK/ffmpeg-run.json"
    expect '"reason":"completed"' < "$WORK/ffmpeg-run.json"
    expect '"lost_frames":0' < "$WORK/ffmpeg-run.json"
}

step "firmware in the loop: rigsim and the host"
WORK=$(mktemp -d)
cleanup() {
    if [[ -n $RIGSIM_PID ]] && kill -0 "$RIGSIM_PID" 2> /dev/null; then
        kill "$RIGSIM_PID" 2> /dev/null || true
        wait "$RIGSIM_PID" 2> /dev/null || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT

run_fil_bringup
run_fil_strip
run_fil_faults
run_ffmpeg_camera
echo "hardware CI: done"
