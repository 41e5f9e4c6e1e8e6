#!/usr/bin/env bash
# The demo: what `make demo` runs, on the real CMU clips bundled in fixtures/.
set -euo pipefail
BIN=${1:-.venv/bin}
OUT=${2:-demo-out}
mkdir -p "$OUT"
echo "== the bundled clips (fixtures/cmu) =="
for amc in fixtures/cmu/*.amc; do
  "$BIN/bmsdb" info "$amc" --json | "$BIN/python" -c '
import json, sys
d = json.load(sys.stdin)
print(f"{d[\"clip\"]:>6}: {d[\"frames\"]:5d} frames at {d[\"fps\"]:g} fps = {d[\"duration_s\"]:.2f} s, skeleton {d[\"skeleton\"]} ({d[\"height_m\"]:.2f} m, {len(d[\"bones\"])} bones)")'
done
echo
echo "== mirror image of the walk 07_01 =="
"$BIN/bmsdb" mirror fixtures/cmu/07_01.amc -o "$OUT/07_01-mirror.amc"
"$BIN/bmsdb" info "$OUT/07_01-mirror.amc" --asf fixtures/cmu/07.asf
