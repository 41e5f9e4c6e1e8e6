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
print("{clip:>6}: {frames:5d} frames at {fps:g} fps = {duration_s:.2f} s, skeleton {skeleton} ({height_m:.2f} m, {n} bones)".format(n=len(d["bones"]), **d))'
done
echo
echo "== mirror image of the walk 07_01 =="
"$BIN/bmsdb" mirror fixtures/cmu/07_01.amc -o "$OUT/07_01-mirror.amc"
"$BIN/bmsdb" info "$OUT/07_01-mirror.amc" --asf fixtures/cmu/07.asf
echo
echo "== bilateral motion spectra of the bundled clips (Z red, Z* cyan) =="
for amc in fixtures/cmu/*.amc; do
  stem=$(basename "$amc" .amc)
  "$BIN/bmsdb" spectrum "$amc" -o "$OUT/$stem-spectrum.png" --json > /dev/null
  "$BIN/bmsdb" spectrum "$amc" --view triangle -o "$OUT/$stem-triangle.png" --json > /dev/null
  echo "$stem: $OUT/$stem-spectrum.png (square), $OUT/$stem-triangle.png (triangle, time along the bottom)"
done
"$BIN/bmsdb" spectrum fixtures/cmu/07_01.amc --vs "$OUT/07_01-mirror.amc" --vs-asf fixtures/cmu/07.asf \
  -o "$OUT/07_01-vs-mirror.png" --json > /dev/null
echo "07_01 against its mirror image: $OUT/07_01-vs-mirror.png (Z and Z* trade colours)"
echo "brightness = 1 - theta/30°, theta the equivalent angle; the legend is on each image and the map in its PNG text"
echo
echo "== a BVH dance beside the CMU clips (any rig: twins, roles and the mirror from the rig) =="
DANCE=../shared/mocap/bvh/bandai/dataset-1_dance-short_normal_001.bvh
if [ ! -f "$DANCE" ]; then
  DANCE=fixtures/bvh/002_01.bvh   # CMU 02_01 retargeted to iClone's rig, bundled
  echo "(the Bandai-Namco dance in ../shared is absent: the bundled iClone BVH walk instead)"
fi
"$BIN/bmsdb" info "$DANCE"
"$BIN/bmsdb" spectrum "$DANCE" --view triangle --annotate -o "$OUT/bvh-triangle.png" --json > /dev/null
echo "its triangle spectrum with the motifs marked: $OUT/bvh-triangle.png"
"$BIN/bmsdb" motifs "$DANCE"
"$BIN/bmsdb" mirror "$DANCE" -o "$OUT/bvh-mirror.bvh"
echo
echo "== the archive: a fresh one in $OUT/archive, the bundled clips ingested with the CMU index =="
rm -rf "$OUT/archive"
"$BIN/bmsdb" --store "$OUT/archive" init > /dev/null
"$BIN/bmsdb" --store "$OUT/archive" ingest fixtures/cmu fixtures/bvh --meta fixtures/cmu/cmu-mocap-index.tsv --workers 2
"$BIN/bmsdb" --store "$OUT/archive" ls
"$BIN/bmsdb" --store "$OUT/archive" check
"$BIN/bmsdb" --store "$OUT/archive" info 07_01 --json | "$BIN/python" -c '
import json, sys
d = json.load(sys.stdin)
print("07_01 read back from the archive by name: {frames} frames at {fps:g} fps".format(**d))'
echo
echo "== motifs the ingest found (stored in the catalogue) =="
for clip in 07_01 09_06 05_11 60_10; do
  "$BIN/bmsdb" --store "$OUT/archive" motifs "$clip"
  echo
done
"$BIN/bmsdb" spectrum fixtures/cmu/07_01.amc --view triangle --annotate -o "$OUT/07_01-motifs.png" --json > /dev/null
echo "the walk's triangle spectrum with its motifs marked: $OUT/07_01-motifs.png"
echo "clips with anti-phase motion:"
"$BIN/bmsdb" --store "$OUT/archive" ls --motif anti_phase
echo
echo "== a reflected phrase query: where else is 07_01's first step (0.2-0.7 s) danced mirrored? =="
"$BIN/bmsdb" --store "$OUT/archive" query phrase 07_01 --from 0.2 --to 0.7 --reflected --tempo 0.75-1.33 --top 5
echo "(hits half a stride on are the other foot's steps)"
echo
echo "== across rigs: the same CMU trial as iClone BVH (002_01) finds the walk of the AMC archive =="
"$BIN/bmsdb" --store "$OUT/archive" query phrase 002_01 --from 0.5 --to 1.5 --top 5
"$BIN/bmsdb" --store "$OUT/archive" export 07_01 --format bvh -o "$OUT/07_01.bvh"
echo "the AMC walk 07_01 exported as BVH: $OUT/07_01.bvh"
echo
echo "== discovery: what recurs across the whole archive, plain, mirrored, reversed, re-timed =="
"$BIN/bmsdb" --store "$OUT/archive" discover --min-length 0.6
"$BIN/bmsdb" --store "$OUT/archive" families ls
echo
echo "== splice points and a motion graph: 07_01, its mirror image, 09_06 =="
"$BIN/bmsdb" splice fixtures/cmu/07_01.amc fixtures/cmu/07_01.amc --mirrored --top 10
echo "(07_01 into itself a stride on, and into its mirror image half a stride on)"
"$BIN/bmsdb" graph build fixtures/cmu/07_01.amc fixtures/cmu/09_06.amc -o "$OUT/walk-graph.json"
echo "(the run 09_06 meets the walk at 31° at best, over the 15° threshold: pruning keeps the walk and its mirror)"
"$BIN/bmsdb" graph walk "$OUT/walk-graph.json" --seconds 30 --seed 7 -o "$OUT/graph-walk.amc"
"$BIN/bmsdb" info "$OUT/graph-walk.amc"
echo "a 30 s walk synthesized from the graph: $OUT/graph-walk.amc (skeleton $OUT/graph-walk.asf)"

echo "== a motion graph across rigs: CMU 07_01 (Acclaim) and 002_01 (iClone BVH), retargeted onto the first =="
"$BIN/bmsdb" graph build fixtures/cmu/07_01.amc fixtures/bvh/002_01.bvh -o "$OUT/across-rigs.json"
"$BIN/bmsdb" graph walk "$OUT/across-rigs.json" --seconds 20 --seed 1 -o "$OUT/across-rigs.amc"
echo "a 20 s walk through both rigs' clips, on CMU's rig: $OUT/across-rigs.amc"
