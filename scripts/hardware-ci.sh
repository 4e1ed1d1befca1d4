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

PACKAGES=(gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config make gcc)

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

# Filled in with the Rust CLI (ipmc rig check / ipmc run) against "$1".
run_fil_checks() {
    local link=$1
    echo "todo: ipmc rig check / ipmc run against $link"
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
echo "hardware CI: done"
