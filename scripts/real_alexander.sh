#!/usr/bin/env bash
# The real photogrammetry chain of ../shared/data/real/alexander_sfm (57 photographs of the
# British Museum's marble head of Alexander, posed by COLMAP 3.8 on a CPU, a Poisson mesh of
# its sparse points, the upstream object masks): `tcf verify` of a one-point control set on
# the folder as it is on disk, and the table of how each photograph's render lines up with
# its mask (IoU, outline offset), as the README quotes it.
#
#   scripts/real_alexander.sh [OUT]        # default target/real_alexander
#
# The data are read in place (their licence forbids copies). Standard tools only, besides
# the release build of tcf.
set -euo pipefail
cd "$(dirname "$0")/.."
data=../shared/data/real/alexander_sfm
if [ ! -d "$data" ]; then
    echo "skipped: $data is not present" >&2
    exit 0
fi
out=${1:-target/real_alexander}
cargo build --release --quiet
rm -rf "$out"
mkdir -p "$out"
# One point: the weights are 1 everywhere, so where it sits does not matter.
cat > "$out/controls.json" <<'JSON'
{"version": 1, "order": 2, "radius": 1, "control_points": [
  {"position": [0, 0, 0], "texture": "marble", "colour1": [0.55, 0.52, 0.48], "colour2": [0.35, 0.33, 0.3]}]}
JSON
/usr/bin/time -f "verify: %e s, peak %M kB" target/release/tcf verify "$data" \
    --controls "$out/controls.json" -o "$out/verify"
python3 - "$out/verify/metrics.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
rows = sorted(((p["alignment"]["iou"], p["alignment"]["boundary_offset_px"], p["name"],
                p["alignment"]["disagrees"]) for p in m["photos"] if p.get("alignment")))
print(f"{'photograph':<14} {'IoU':>6} {'offset px':>10}")
for iou, offset, name, bad in rows:
    print(f"{name:<14} {iou:6.3f} {offset:10.1f}{'  pose, mesh or mask disagree' if bad else ''}")
a = m["overall"]["alignment"]
print(f"{a['photographs']} photographs: IoU median {a['median_iou']:.3f}, smallest "
      f"{a['min_iou']:.3f}; outlines {a['median_boundary_offset_px']:.1f} px apart (median); "
      f"disagreeing: {', '.join(a['disagreeing']) or 'none'}")
PY
echo "report: $out/verify/report.html"
