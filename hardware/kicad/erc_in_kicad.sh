#!/usr/bin/env bash
# Opens the schematic in KiCad 6's eeschema under a virtual X server, runs its ERC and saves
# screenshots: erc-screenshot.png (the ERC dialog) and eeschema-screenshot.png (a part of the
# sheet). A manual check (KiCad 6 has no command-line ERC); not part of CI. Needs Debian's
# kicad, xvfb, xdotool, openbox and imagemagick:
#   apt-get install -y --no-install-recommends kicad xvfb xdotool openbox imagemagick
# It uses a scratch HOME (KiCad's first-run dialogs are skipped with an empty library table).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
out=${1:-$here}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp "$here"/ipmc-drive.kicad_sch "$here"/ipmc-drive.kicad_pro "$here"/ipmc-drive.kicad_sym "$here"/sym-lib-table "$work"/
mkdir -p "$work/home/.config/kicad/6.0"
printf '(sym_lib_table\n)\n' > "$work/home/.config/kicad/6.0/sym-lib-table"
printf '(fp_lib_table\n)\n' > "$work/home/.config/kicad/6.0/fp-lib-table"
echo '{"meta": {"filename": "kicad_common.json", "version": 1}}' > "$work/home/.config/kicad/6.0/kicad_common.json"
cat > "$work/run.sh" << 'INNER'
#!/usr/bin/env bash
cd "$WORK"
export HOME=$WORK/home
openbox > /dev/null 2>&1 &
ob=$!
sleep 2
eeschema "$WORK/ipmc-drive.kicad_sch" > "$WORK/eeschema.log" 2>&1 &
ee=$!
for _ in $(seq 30); do w=$(xdotool search --name "Schematic Editor" 2> /dev/null | head -n 1); [[ -n $w ]] && break; sleep 1; done
sleep 5
xdotool windowactivate --sync "$w"; xdotool windowsize "$w" 1900 1150; xdotool windowmove "$w" 0 0
sleep 2
xdotool mousemove 960 600 key Home; sleep 2                        # zoom to fit, then into the Uno's block
xdotool mousemove 330 270; for _ in 1 2 3; do xdotool key F1; sleep 1; done
sleep 2
import -window root "$WORK/sheet.png"
xdotool key Home; sleep 1
xdotool key --window "$w" alt+i; sleep 2; xdotool key Return      # Inspect > Electrical Rules Checker
for _ in $(seq 20); do d=$(xdotool search --name "Electrical Rules" 2> /dev/null | head -n 1); [[ -n $d ]] && break; sleep 1; done
xdotool windowactivate --sync "$d"; xdotool key Return             # Run ERC
sleep 20
import -window root "$WORK/erc.png"
kill "$ee" 2> /dev/null; sleep 1; kill -9 "$ee" 2> /dev/null || true; kill "$ob" 2> /dev/null || true
INNER
chmod +x "$work/run.sh"
WORK=$work timeout 120 xvfb-run -a -s "-screen 0 1920x1200x24" "$work/run.sh" || true
[[ -f $work/erc.png ]] || { echo "erc_in_kicad.sh: no screenshot (eeschema did not start?)" >&2; cat "$work/eeschema.log" >&2; exit 1; }
# the ERC dialog opens centred on the 1920x1200 screen
convert "$work/erc.png" -crop 760x440+580+400 "$out/erc-screenshot.png"
convert "$work/sheet.png" -crop 1300x1000+650+60 -resize 75% "$out/eeschema-screenshot.png"
echo "wrote $out/erc-screenshot.png and $out/eeschema-screenshot.png: look at the ERC's error and warning counts"
