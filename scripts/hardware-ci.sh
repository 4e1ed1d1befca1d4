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

PACKAGES=(gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config make gcc ffmpeg)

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

step "make -C firmware (build/ipmc-drive.elf, .hex)"
make -C firmware

step "make -C firmware test (protocol vectors on the host)"
make -C firmware test

step "make -C firmware test-avr (protocol vectors on the ATmega328P under simavr)"
make -C firmware test-avr

step "make -C firmware sim (rigsim)"
make -C firmware sim

# firmware in the loop: ipmc rig check / ipmc run against rigsim ---------------
# rigsim runs ipmc-drive.elf in real time and puts its UART on a pty; $LINK is a
# symlink to that pty, to be opened by the host side like a serial port.

# The host side is the real CLI (built here if CI has not built it yet).
IPMC=${IPMC:-target/release/ipmc}
if [[ ! -x $IPMC ]]; then
    cargo build --quiet --release -p ipmc-cli
fi

# Passes when the JSON on stdin has the given compact "key":value fragment.
expect() { grep -q -- "$1" || { echo "expected $1" >&2; return 1; }; }

run_fil_checks() {
    local link=$1
    step "firmware in the loop: ipmc rig check (protocol, disarmed start, hard limit, resync, version, watchdog)"
    "$IPMC" rig check --drive "serial:$link"
    step "firmware in the loop: ipmc run, the PID on the laser at 1 kHz, 2 mm step for 5 s"
    # The check above left the drive tripped by its watchdog: ipmc run re-arms it.
    "$IPMC" run --drive "serial:$link" --feedback laser --reference step:2 --duration 5 --rest 0.5 \
        --log "$WORK/fil-log.csv" --json > "$WORK/fil-run.json"
    cat "$WORK/fil-run.json"
    expect '"reason":"completed"' < "$WORK/fil-run.json"
    expect '"held_to_end":true' < "$WORK/fil-run.json"
    step "firmware in the loop: ipmc run --open-loop, a 0.5 Hz square for identification, then ipmc identify"
    "$IPMC" run --drive "serial:$link" --feedback laser --open-loop --input square:0.5:1 --duration 4 --rest 0.5 \
        --out "$WORK/fil-rec.csv" --json > /dev/null
    "$IPMC" identify --input "$WORK/fil-rec.csv" --order 1
}

# A second rigsim whose strip comes unplugged: ipmc run must stop at 0 V and say why.
run_fil_open_circuit() {
    step "firmware in the loop: the strip unplugged 3 s in (rigsim --open-circuit-after 3), a square reference"
    local link="$WORK/rig-open.pty"
    firmware/build/rigsim --link "$link" --open-circuit-after 3 firmware/build/ipmc-drive.elf > "$WORK/rigsim-open.log" 2>&1 &
    local pid=$!
    for _ in $(seq 100); do [[ -e $link ]] && break; sleep 0.1; done
    # A square reference: the drive's current sense reads ~1 mA steps, and a healthy strip
    # held still draws less than that, so the open circuit shows at the next edge's transient.
    if "$IPMC" run --drive "serial:$link" --feedback laser --reference square:0.5:2 --duration 8 --rest 0.5 --json > "$WORK/fil-open.json"; then
        echo "ipmc run did not stop on the open circuit" >&2
        kill "$pid"
        return 1
    fi
    kill "$pid" 2> /dev/null || true
    wait "$pid" 2> /dev/null || true
    cat "$WORK/fil-open.json"
    expect '"fault":"open_circuit"' < "$WORK/fil-open.json"
    expect '"final_applied_v":0.0' < "$WORK/fil-open.json"
}

# The camera through ffmpeg: the emulator's Y4M (Cmono) decoded and re-encoded by ffmpeg as
# 4:2:0, as a webcam's `ffmpeg -f v4l2 … -f yuv4mpegpipe -` gives it, into `ipmc run --camera -`.
run_ffmpeg_camera() {
    step "camera through ffmpeg: ipmc rig emulate | ffmpeg (yuv420p) | ipmc run --camera -"
    local link="$WORK/rig-ffmpeg"
    # When ipmc run ends, ffmpeg and the emulator upstream end on a broken pipe: only
    # ipmc run's status counts.
    set +o pipefail
    "$IPMC" rig emulate --link "$link" --video - --duration 30 2> "$WORK/emulate.log" \
        | ffmpeg -loglevel fatal -f yuv4mpegpipe -i - -pix_fmt yuv420p -f yuv4mpegpipe - \
        | "$IPMC" run --drive "serial:$link" --camera - --reference step:5 --duration 4 --rest 0.5 --json > "$WORK/ffmpeg-run.json"
    local status=${PIPESTATUS[2]}
    set -o pipefail
    [[ $status -eq 0 ]] || { echo "ipmc run exited with $status" >&2; return 1; }
    cat "$WORK/ffmpeg-run.json"
    expect '"reason":"completed"' < "$WORK/ffmpeg-run.json"
    expect '"lost_frames":0' < "$WORK/ffmpeg-run.json"
}

step "firmware in the loop: rigsim"
WORK=$(mktemp -d)
LINK="$WORK/rig.pty"
RIGSIM_PID=
cleanup() {
    if [[ -n $RIGSIM_PID ]] && kill -0 "$RIGSIM_PID" 2> /dev/null; then
        kill "$RIGSIM_PID" 2> /dev/null || true
        wait "$RIGSIM_PID" 2> /dev/null || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT

firmware/build/rigsim --link "$LINK" firmware/build/ipmc-drive.elf > "$WORK/rigsim.log" 2>&1 &
RIGSIM_PID=$!
for _ in $(seq 100); do
    [[ -e $LINK ]] && break
    kill -0 "$RIGSIM_PID" 2> /dev/null || break
    sleep 0.1
done
if [[ ! -e $LINK ]]; then
    echo "rigsim did not create $LINK:" >&2
    cat "$WORK/rigsim.log" >&2
    exit 1
fi
cat "$WORK/rigsim.log"

run_fil_checks "$LINK"

# rigsim must have survived the checks.
if ! kill -0 "$RIGSIM_PID" 2> /dev/null; then
    echo "rigsim exited during the checks:" >&2
    cat "$WORK/rigsim.log" >&2
    exit 1
fi
kill "$RIGSIM_PID"
wait "$RIGSIM_PID" 2> /dev/null || true
RIGSIM_PID=
tail -n 1 "$WORK/rigsim.log" # its run statistics (real-time lag, dropped bytes)

run_fil_open_circuit
run_ffmpeg_camera
echo "hardware CI: done"
