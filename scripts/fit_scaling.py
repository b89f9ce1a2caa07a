#!/usr/bin/env python3
"""How a whole fit's time grows with control points and with strokes: runs
scripts/many_points.py at every N of --points (N sine control points on a sphere, 12
photographs, the 16 nearest, smoothness 1) and scripts/many_strokes.py at every N of
--strokes (the bundled drum's 60 strokes drawn again until there are about N), fits each
series' log-log exponent by least squares and writes, into OUT:

  scaling_fit_points.csv, .svg   wall time and median axis error against control points
  scaling_fit_strokes.csv, .svg  wall time and median axis error against strokes drawn

Usage: scripts/fit_scaling.py [--points 10,30,100,300,1000,2000]
                              [--strokes 60,300,1000,3000,10000] [--out docs/study]

Run it on an otherwise idle machine: about 25 minutes on two cores, most of it the two
largest point counts. Standard library only, besides the release build of tcf.
"""
import argparse
import csv
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from scaling import exponent, plot  # noqa: E402  (the log-log fit and plot of the benches)

WORK = ROOT / "target" / "fit_scaling"


def run(script, *args):
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *map(str, args)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{script} {' '.join(map(str, args))} failed:\n{result.stderr}")
    return result.stdout


def points_fit(n):
    """(seconds, median axis error in degrees) of the many-points round trip at n points."""
    out = run("many_points.py", "--points", n, "--variants", "1", "--work", WORK / f"points-{n}")
    m = re.search(r"smoothness 1: (\d+) s, median axis error ([\d.]+) deg", out)
    return float(m.group(1)), float(m.group(2))


def strokes_fit(n):
    """(strokes drawn, seconds, median axis error in degrees) of the drum at about n strokes."""
    out = run("many_strokes.py", "--strokes", n, "--work", WORK / f"strokes-{n}")
    drawn = re.search(r"\((\d+) drawn (\d+) times", out)
    m = re.search(r"time ([\d.]+) s, .* median axis error ([\d.]+) deg", out)
    return int(drawn.group(1)) * int(drawn.group(2)), float(m.group(1)), float(m.group(2))


def write(name, xlabel, title, rows, out):
    """rows: (x, seconds, median axis error)."""
    with open(out / f"scaling_fit_{name}.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([xlabel.split()[-1], "fit (s)", "median axis error (deg)"])
        writer.writerows([x, f"{t:.4g}", f"{e:.3g}"] for x, t, e in rows)
    data = {"whole fit": [(x, t) for x, t, _ in rows]}
    slopes = {"whole fit": exponent(data["whole fit"])}
    plot(title, xlabel, data, slopes, 1, out / f"scaling_fit_{name}.svg")
    print(f"{name}: time ∝ {xlabel.split()[-1]}^{slopes['whole fit']:.2f}; " +
          ", ".join(f"{x}: {t:.1f} s, {e:.2f}°" for x, t, e in rows), flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", default="10,30,100,300,1000,2000")
    parser.add_argument("--strokes", default="60,300,1000,3000,10000")
    parser.add_argument("--out", default=str(ROOT / "docs" / "study"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.strokes:
        rows = [strokes_fit(int(n)) for n in args.strokes.split(",")]
        write("strokes", "strokes drawn S", "Whole fit of the drum against strokes", rows, out)
    if args.points:
        rows = [(int(n), *points_fit(int(n))) for n in args.points.split(",")]
        write("points", "control points N", "Whole fit against control points (12 photographs)",
              rows, out)


if __name__ == "__main__":
    main()
