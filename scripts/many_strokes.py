#!/usr/bin/env python3
"""Many strokes: the bundled drum (data/examples/drum-marble) with every stroke drawn again
and again, as a team of annotators would, until there are about N strokes.

Each copy of a stroke has every vertex moved by Gaussian jitter (sigma 0.5 px by default,
`--jitter`; seeded), so the copies agree as independent tracings of the same vein do; the photographs, the
cameras and the truth are the bundled dataset's. `tcf fit` runs from the default start
under /usr/bin/time, and the script prints the wall time, the peak resident memory, the
samples the fit used (summary.json -> observations: direction and level samples, their
spacing and level stride) and the median vein-axis error against truth.json. Usage:

    scripts/many_strokes.py [--strokes 10000] [--jitter 0.5] [--work target/many_strokes]
        [--solver '{"same_vein_px": 0}']

Standard library only, besides the release build of tcf.
"""
import argparse
import json
import math
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TCF = ROOT / "target" / "release" / "tcf"
BUNDLED = ROOT / "data" / "examples" / "drum-marble"
sys.path.insert(0, str(ROOT / "scripts"))
from compare_sets import axis  # noqa: E402


def copied_strokes(annotation, copies, rng, jitter):
    """The labelme file with every vein stroke copied `copies` times, jittered by `jitter` px."""
    shapes = []
    for shape in annotation["shapes"]:
        shapes.append(shape)
        if shape["label"] != "vein":
            continue
        for _ in range(copies - 1):
            copy = dict(shape)
            copy["points"] = [[x + rng.gauss(0, jitter), y + rng.gauss(0, jitter)] for x, y in shape["points"]]
            shapes.append(copy)
    return dict(annotation, shapes=shapes)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--strokes", type=int, default=10_000)
    parser.add_argument("--jitter", type=float, default=0.5, help="vertex jitter of each copy, px")
    parser.add_argument("--work", default=str(ROOT / "target" / "many_strokes"))
    parser.add_argument("--solver", help="JSON merged into project.json's solver")
    args = parser.parse_args()
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    data = work / "data"
    shutil.copytree(BUNDLED, data)
    files = sorted((data / "annotations").glob("*.json"))
    annotations = [json.loads(f.read_text()) for f in files]
    strokes = sum(1 for a in annotations for s in a["shapes"] if s["label"] == "vein")
    copies = max(1, round(args.strokes / strokes))
    rng = random.Random(1)
    for f, a in zip(files, annotations):
        f.write_text(json.dumps(copied_strokes(a, copies, rng, args.jitter)))
    if args.solver:
        project = json.loads((data / "project.json").read_text())
        project.setdefault("solver", {}).update(json.loads(args.solver))
        (data / "project.json").write_text(json.dumps(project, indent=2))
    out = work / "fit"
    start = time.monotonic()
    result = subprocess.run(["/usr/bin/time", "-v", str(TCF), "fit", str(data), "-o", str(out), "--quiet"],
                            capture_output=True, text=True)
    seconds = time.monotonic() - start
    if result.returncode not in (0, 1):
        raise SystemExit(result.stderr)
    peak_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", result.stderr).group(1))
    summary = json.loads((out / "summary.json").read_text())
    truth = json.loads((data / "truth.json").read_text())
    fitted = json.loads((out / "controls.json").read_text())
    angles = []
    for t, f in zip(truth["control_points"], fitted["control_points"]):
        dot = abs(sum(a * b for a, b in zip(axis(t["rotation"]), axis(f["rotation"]))))
        angles.append(math.degrees(math.acos(min(1.0, dot))))
    angles.sort()
    o = summary["observations"]
    print(f"strokes {o['strokes']} ({strokes} drawn {copies} times, {o.get('merged_strokes', 0)} "
          f"merged), direction samples "
          f"{o['direction_samples']} every {o['sample_spacing_px']:.2f} px, level samples "
          f"{o['level_samples']} (every {o.get('level_stride', 1)}th vertex)")
    print(f"time {seconds:.1f} s, peak memory {peak_kb / 1024:.0f} MB, "
          f"median axis error {angles[len(angles) // 2]:.3f} deg, verdict explained "
          f"{summary['verdict']['explained']}")
    for stage in summary["stages"]:
        print(f"  {stage['name']}: {stage['seconds']:.1f} s, {stage['iterations']} iterations")


if __name__ == "__main__":
    main()
