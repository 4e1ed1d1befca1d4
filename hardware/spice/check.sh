#!/usr/bin/env bash
# The reference drive v2's analog checks under ngspice (batch mode): the stage stays off
# unless ARM toggles, |V_out| <= the rating at the DAC's extremes and the tolerance
# corners, the on/off times, the current limit and the fuse, the sense channels' scales.
# The decks are written by cases.py into build/ (board.cir, blocks.lib, models.lib are
# the circuit); it prints a table of the measured values and exits non-zero on a failure.
#
#   hardware/spice/check.sh            all groups
#   hardware/spice/check.sh --keep     also keep ngspice's output (build/*.log)
#   hardware/spice/check.sh --only timing
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
command -v ngspice > /dev/null || { echo "check.sh: ngspice is not installed (apt-get install ngspice)" >&2; exit 2; }
command -v python3 > /dev/null || { echo "check.sh: python3 is not installed" >&2; exit 2; }
echo "ngspice: $(ngspice -v 2> /dev/null | grep -o 'ngspice-[0-9.]*' | head -n 1)"
exec python3 cases.py "$@"
