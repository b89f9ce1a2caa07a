#!/usr/bin/env python3
"""How a whole fit's time grows with control points and with strokes: runs
scripts/many_points.py at every N of --points (N sine control points on a sphere, 12
photographs, the 16 nearest, smoothness 1) and scripts/many_strokes.py at every N of
--strokes (the bundled drum's 60 strokes drawn again until there are about N; the
tracings of one vein merged, as by default, and counted apart, `same_vein_px` 0), fits
each series' log-log exponent by least squares and writes, into OUT:

  scaling_fit_points.csv, .svg   wall time and median axis error against control points
  scaling_fit_strokes.csv, .svg  the same against strokes drawn, merged and apart

Usage: scripts/fit_scaling.py [--points 10,30,100,300,1000,2000]
                              [--strokes 60,300,1000,3000,10000] [--out docs/study]

An empty list skips its study. Run it on an otherwise idle machine: about 13 minutes on
two cores, most of it the two largest point counts and the 10 000 strokes counted apart.
Standard library only, besides the release build of tcf.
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


def strokes_fit(n, solver):
    """(strokes drawn, seconds, median axis error in degrees) of the drum at about n strokes,
    with `solver` merged into project.json's solver."""
    out = run("many_strokes.py", "--strokes", n, "--work", WORK / f"strokes-{n}", "--solver", solver)
    drawn = re.search(r"\((\d+) drawn (\d+) times", out)
    m = re.search(r"time ([\d.]+) s, .* median axis error ([\d.]+) deg", out)
    return int(drawn.group(1)) * int(drawn.group(2)), float(m.group(1)), float(m.group(2))


def write(name, xlabel, title, series, out):
    """series: {label: [(x, seconds, median axis error)]}, every series at the same x."""
    with open(out / f"scaling_fit_{name}.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([xlabel.split()[-1]] + [f"{label}: {what}" for label in series
                                                 for what in ("fit (s)", "median axis error (deg)")])
        for i, (x, *_) in enumerate(next(iter(series.values()))):
            writer.writerow([x] + [f"{v:.4g}" for rows in series.values() for v in rows[i][1:]])
    data = {label: [(x, t) for x, t, _ in rows] for label, rows in series.items()}
    slopes = {label: exponent(rows) for label, rows in data.items()}
    plot(title, xlabel, data, slopes, 1, out / f"scaling_fit_{name}.svg")
    for label, rows in series.items():
        print(f"{name}, {label}: time ∝ {xlabel.split()[-1]}^{slopes[label]:.2f}; " +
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
        variants = {"tracings of a vein merged": "{}", "counted apart": '{"same_vein_px": 0}'}
        series = {label: [strokes_fit(int(n), solver) for n in args.strokes.split(",")]
                  for label, solver in variants.items()}
        write("strokes", "strokes drawn S", "Whole fit of the drum against strokes", series, out)
    if args.points:
        rows = [(int(n), *points_fit(int(n))) for n in args.points.split(",")]
        write("points", "control points N", "Whole fit against control points (12 photographs)",
              {"whole fit": rows}, out)


if __name__ == "__main__":
    main()
