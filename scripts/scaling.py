#!/usr/bin/env python3
"""How time grows with the size of the problem: runs `cargo bench --bench scaling` (unless
--no-run), reads criterion's estimates, fits each series' log-log exponent by least squares
and writes, into OUT, one CSV and one SVG per study:

  scaling_weights       the fit's weight table (20 000 samples) against control points,
                        all weights and the 16 nearest (exponent over N >= 64)
  scaling_observations  one linearisation of the fit against direction samples
  scaling_mesh          BVH build and a 256 x 256 render against triangles
  scaling_image         a render against pixels

Usage: scripts/scaling.py [--out docs/study] [--no-run]. About 15 minutes on two cores.
"""
import argparse
import csv
import json
import math
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CRITERION = ROOT / "target" / "criterion"
COLOURS = ["#1f77b4", "#d62728", "#2ca02c"]

# name: (criterion group, {series label: criterion sub-folder or None}, x label, x from the
# folder name, smallest x in the fit, plot title)
STUDIES = {
    "weights": ("weights", {"all weights": "exact", "16 nearest": "nearest16"}, "control points N",
                int, 64, "Weight table of 20 000 samples against control points"),
    "observations": ("observations", {"one linearisation": None}, "direction samples M",
                     int, 1, "One step's residuals, Jacobian and normal equations (16 points, 48 parameters)"),
    "mesh": ("mesh", {"BVH build": "build", "256 x 256 marble render": "render"}, "triangles T",
             int, 1, "Mesh size"),
    "image": ("image", {"marble render (1e5 triangles)": None}, "pixels W x W",
              lambda name: int(name) ** 2, 1, "Image size"),
}


def seconds(folder):
    estimates = json.loads((folder / "new" / "estimates.json").read_text())
    return estimates["mean"]["point_estimate"] * 1e-9


def series(group, sub, to_x):
    folder = CRITERION / group / sub if sub else CRITERION / group
    names = [p.name for p in folder.iterdir() if p.name.isdigit()]
    return sorted((to_x(n), seconds(folder / n)) for n in names)


def exponent(points):
    """Least-squares slope of log t against log x."""
    xs = [math.log(x) for x, _ in points]
    ys = [math.log(t) for _, t in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def plot(title, xlabel, data, slopes, fit_min, path):
    w, h, m = 520, 360, 70
    xs = [x for rows in data.values() for x, _ in rows]
    ts = [t for rows in data.values() for _, t in rows]
    lx = (math.floor(math.log10(min(xs))), math.ceil(math.log10(max(xs))))
    ly = (math.floor(math.log10(min(ts))), math.ceil(math.log10(max(ts))))

    def px(x, t):
        return (m + (math.log10(x) - lx[0]) / (lx[1] - lx[0]) * w,
                m + h - (math.log10(t) - ly[0]) / (ly[1] - ly[0]) * h)

    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w + 2 * m}" height="{h + 2 * m}" '
           'font-family="sans-serif" font-size="11">',
           f'<rect width="{w + 2 * m}" height="{h + 2 * m}" fill="white"/>',
           f'<rect x="{m}" y="{m}" width="{w}" height="{h}" fill="none" stroke="#888"/>',
           f'<text x="{m + w / 2}" y="{m - 24}" text-anchor="middle" font-size="14">{title}</text>']
    for d in range(ly[0], ly[1] + 1):
        _, y = px(10.0 ** lx[0], 10.0 ** d)
        svg.append(f'<line x1="{m}" y1="{y:.1f}" x2="{m + w}" y2="{y:.1f}" stroke="#eee"/>')
        svg.append(f'<text x="{m - 6}" y="{y + 4:.1f}" text-anchor="end">{10.0 ** d:g} s</text>')
    for d in range(lx[0], lx[1] + 1):
        x, _ = px(10.0 ** d, 10.0 ** ly[0])
        svg.append(f'<line x1="{x:.1f}" y1="{m}" x2="{x:.1f}" y2="{m + h}" stroke="#eee"/>')
        svg.append(f'<text x="{x:.1f}" y="{m + h + 16}" text-anchor="middle">1e{d}</text>')
    svg.append(f'<text x="{m + w / 2}" y="{m + h + 36}" text-anchor="middle">{xlabel}</text>')
    for k, (label, rows) in enumerate(data.items()):
        colour = COLOURS[k % len(COLOURS)]
        pts = " ".join(f"{px(x, t)[0]:.1f},{px(x, t)[1]:.1f}" for x, t in rows)
        svg.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
        for x, t in rows:
            cx, cy = px(x, t)
            svg.append(f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="3" fill="{colour}"><title>{label} at {x}: '
                       f'{t:.3g} s</title></circle>')
        span = f" ({xlabel.split()[-1]} ≥ {fit_min})" if fit_min > 1 else ""
        svg.append(f'<text x="{m + 12}" y="{m + 18 + 16 * k}" fill="{colour}">{label}: time ∝ '
                   f'{xlabel.split()[-1]}^{slopes[label]:.2f}{span}</text>')
    svg.append("</svg>")
    path.write_text("\n".join(svg) + "\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "study"))
    parser.add_argument("--no-run", action="store_true", help="use the estimates already there")
    args = parser.parse_args()
    if not args.no_run:
        subprocess.run(["cargo", "bench", "--bench", "scaling", "--manifest-path", str(ROOT / "Cargo.toml")],
                       check=True, capture_output=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, (group, subs, xlabel, to_x, fit_min, title) in STUDIES.items():
        data = {label: series(group, sub, to_x) for label, sub in subs.items()}
        slopes = {label: exponent([(x, t) for x, t in rows if x >= fit_min]) for label, rows in data.items()}
        with open(out / f"scaling_{name}.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow([xlabel.split()[-1]] + [f"{label} (s)" for label in data])
            for i, (x, _) in enumerate(next(iter(data.values()))):
                writer.writerow([x] + [f"{rows[i][1]:.6g}" for rows in data.values()])
        plot(title, xlabel, data, slopes, fit_min, out / f"scaling_{name}.svg")
        for label, rows in data.items():
            print(f"{name:12} {label:32} exponent {slopes[label]:.2f}  " +
                  "  ".join(f"{x}: {t:.3g} s" for x, t in rows))


if __name__ == "__main__":
    main()
