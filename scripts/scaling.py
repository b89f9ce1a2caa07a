#!/usr/bin/env python3
"""Scaling of the fit's weight table with the number of control points, exact against the
16 nearest: runs `cargo bench --bench scaling` (unless --no-run), reads criterion's
estimates, fits the log-log exponent of each over N >= 64 by least squares, and writes
OUT/scaling_weights.csv and OUT/scaling_weights.svg. Usage:
scripts/scaling.py [--out docs/study] [--no-run]
"""
import argparse
import csv
import json
import math
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CRITERION = ROOT / "target" / "criterion" / "weights"
MODES = {"exact": "#1f77b4", "nearest16": "#d62728"}


def seconds(mode, n):
    estimates = json.loads((CRITERION / mode / str(n) / "new" / "estimates.json").read_text())
    return estimates["mean"]["point_estimate"] * 1e-9


def exponent(points):
    """Least-squares slope of log t against log N."""
    xs = [math.log(n) for n, _ in points]
    ys = [math.log(t) for _, t in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "study"))
    parser.add_argument("--no-run", action="store_true", help="use the estimates already there")
    args = parser.parse_args()
    if not args.no_run:
        subprocess.run(["cargo", "bench", "--bench", "scaling", "--manifest-path", str(ROOT / "Cargo.toml")],
                       check=True, capture_output=True)
    counts = sorted(int(p.name) for p in (CRITERION / "exact").iterdir() if p.name.isdigit())
    data = {mode: [(n, seconds(mode, n)) for n in counts] for mode in MODES}
    slopes = {mode: exponent([(n, t) for n, t in rows if n >= 64]) for mode, rows in data.items()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "scaling_weights.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["control_points", "exact_seconds", "nearest16_seconds"])
        for i, n in enumerate(counts):
            writer.writerow([n, f"{data['exact'][i][1]:.6g}", f"{data['nearest16'][i][1]:.6g}"])

    w, h, m = 520, 360, 70
    lx = (math.log10(min(counts)), math.log10(max(counts)))
    all_t = [t for rows in data.values() for _, t in rows]
    ly = (math.floor(math.log10(min(all_t))), math.ceil(math.log10(max(all_t))))

    def px(n, t):
        return (m + (math.log10(n) - lx[0]) / (lx[1] - lx[0]) * w,
                m + h - (math.log10(t) - ly[0]) / (ly[1] - ly[0]) * h)

    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w + 2 * m}" height="{h + 2 * m}" '
           'font-family="sans-serif" font-size="11">',
           f'<rect width="{w + 2 * m}" height="{h + 2 * m}" fill="white"/>',
           f'<rect x="{m}" y="{m}" width="{w}" height="{h}" fill="none" stroke="#888"/>',
           f'<text x="{m + w / 2}" y="{m - 24}" text-anchor="middle" font-size="14">'
           'Weight table of 20 000 samples against control points</text>']
    for d in range(ly[0], ly[1] + 1):
        _, y = px(counts[0], 10.0 ** d)
        svg.append(f'<line x1="{m}" y1="{y:.1f}" x2="{m + w}" y2="{y:.1f}" stroke="#eee"/>')
        svg.append(f'<text x="{m - 6}" y="{y + 4:.1f}" text-anchor="end">{10.0 ** d:g} s</text>')
    for n in counts:
        x, _ = px(n, 10.0 ** ly[0])
        svg.append(f'<text x="{x:.1f}" y="{m + h + 16}" text-anchor="middle">{n}</text>')
    svg.append(f'<text x="{m + w / 2}" y="{m + h + 36}" text-anchor="middle">control points N</text>')
    for k, (mode, colour) in enumerate(MODES.items()):
        pts = " ".join(f"{px(n, t)[0]:.1f},{px(n, t)[1]:.1f}" for n, t in data[mode])
        svg.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
        for n, t in data[mode]:
            x, y = px(n, t)
            svg.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="3" fill="{colour}"><title>{mode} N = {n}: '
                       f'{t:.3g} s</title></circle>')
        name = "all weights" if mode == "exact" else "16 nearest"
        svg.append(f'<text x="{m + 12}" y="{m + 18 + 16 * k}" fill="{colour}">{name}: time ∝ N^{slopes[mode]:.2f} '
                   '(N ≥ 64)</text>')
    svg.append("</svg>")
    (out / "scaling_weights.svg").write_text("\n".join(svg) + "\n")
    for mode in MODES:
        print(f"{mode:10} exponent {slopes[mode]:.2f}  " +
              "  ".join(f"N={n}: {t:.3g} s" for n, t in data[mode]))


if __name__ == "__main__":
    main()
