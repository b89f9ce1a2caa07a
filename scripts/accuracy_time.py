#!/usr/bin/env python3
"""The accuracy-time study: what each knob of a fit costs in time and buys in accuracy.

On round-trip datasets (`tcf simulate` of data/scenes/sphere-sine and drum-marble), one knob
at a time is moved away from the defaults and `tcf fit` is timed (wall clock of the whole
command, as a user pays it); `tcf verify` then measures the fit against truth.json. Knobs:

  data (re-simulated):  strokes per photograph (annotations.max_strokes), photograph
                        resolution (cameras.txt scaled, strokes drawn at the new size) and
                        antialiasing samples per pixel of the photographs (photos.antialiasing:
                        the fit's pixel model samples one point per pixel, real photographs
                        integrate over it)
  solver (project.json): sample_spacing_px, colour_stride_px, photometric_weight (the pixel
                        stage on or off), levels (free or crest), nearest (K nearest control
                        points, 0 = exact weights), tolerance, phase_gradient (exact, or the
                        weights' gradient ignored)

plus two presets (quick preview, final; the normal fit is the defaults). Every run is
repeated for each simulation seed (photograph noise and strokes drawn anew). Writes
OUT/accuracy_time.csv (one row per fit and seed) and OUT/accuracy_time.svg (vein-axis error
against time, the mean over the seeds with their range as a bar, Pareto front of the means
marked, one panel per scene). Usage: scripts/accuracy_time.py [--out docs/study]
[--scenes sphere-sine,...] [--seeds 1,2,3] [--plot-only]. Takes about 5 minutes per seed on
two cores.
"""
import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TCF = ROOT / "target" / "release" / "tcf"
WORK = ROOT / "target" / "study"

# Knobs of the solver: (project.json solver field, values other than the default); the
# default run is the CSV's knob "default".
SOLVER_KNOBS = [
    ("sample_spacing_px", [2.0, 8.0, 16.0]),
    ("colour_stride_px", [2, 8, 16]),
    ("photometric_weight", [0.0]),
    ("levels", ["free"]),
    ("tolerance", [1e-2, 1e-4, 1e-10]),
    ("phase_gradient", ["attributes_held"]),
]
# Data knobs, re-simulated.
STROKE_COUNTS = [5, 10, 60]
RESOLUTIONS = [0.5, 2.0]
ANTIALIASING = [4, 16]
# Presets a user might pick, measured like the rest (the normal fit is the defaults).
PRESETS = {
    "preset quick": {"sample_spacing_px": 16.0, "colour_stride_px": 16, "photometric_weight": 0.0,
                     "tolerance": 1e-2},
    "preset final": {"sample_spacing_px": 2.0, "colour_stride_px": 2},
}
# Parameters per camera model that scale with the image (focal lengths, principal point).
SCALED_PARAMS = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 3, "RADIAL": 3, "OPENCV": 4}


def run(*args):
    result = subprocess.run([str(a) for a in args], capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"{' '.join(map(str, args))} failed:\n{result.stderr}")
    return result


def scene_variant(scene, name, strokes=None, resolution=None, antialiasing=None):
    """A copy of the scene folder with fewer or more strokes, scaled cameras, or
    antialiased photographs."""
    folder = WORK / "scenes" / name
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(scene, folder)
    if strokes is not None:
        path = folder / "project.json"
        project = json.loads(path.read_text()) if path.exists() else {"version": 1}
        project.setdefault("annotations", {})["max_strokes"] = strokes
        path.write_text(json.dumps(project, indent=2))
    if antialiasing is not None:
        path = folder / "project.json"
        project = json.loads(path.read_text()) if path.exists() else {"version": 1}
        project.setdefault("photos", {})["antialiasing"] = antialiasing
        path.write_text(json.dumps(project, indent=2))
    if resolution is not None:
        lines = []
        for line in (folder / "cameras.txt").read_text().splitlines():
            parts = line.split()
            if line.startswith("#") or len(parts) < 5:
                lines.append(line)
                continue
            model, width, height = parts[1], int(parts[2]), int(parts[3])
            params = [float(p) for p in parts[4:]]
            k = SCALED_PARAMS[model]
            params = [p * resolution for p in params[:k]] + params[k:]
            lines.append(" ".join([parts[0], model, str(round(width * resolution)),
                                   str(round(height * resolution))] + [repr(p) for p in params]))
        (folder / "cameras.txt").write_text("\n".join(lines) + "\n")
    return folder


def simulate(scene, name, seed):
    data = WORK / "data" / f"{name}-seed{seed}"
    run(TCF, "simulate", scene, "-o", data, "--seed", str(seed))
    return data


def with_solver(data, name, solver):
    """The dataset seen through links, with its project.json's solver settings changed."""
    folder = WORK / "fits" / name / "data"
    if folder.parent.exists():
        shutil.rmtree(folder.parent)
    folder.mkdir(parents=True)
    for entry in data.iterdir():
        if entry.name != "project.json":
            os.symlink(entry.resolve(), folder / entry.name)
    project = json.loads((data / "project.json").read_text())
    project.setdefault("solver", {}).update(solver)
    (folder / "project.json").write_text(json.dumps(project, indent=2))
    return folder


def fit_and_measure(data, name):
    out = data.parent / "fit"
    start = time.perf_counter()
    run(TCF, "fit", data, "-o", out, "--quiet")
    seconds = time.perf_counter() - start
    run(TCF, "verify", data, "--controls", out / "controls.json", "-o", data.parent / "verify", "--quiet")
    truth = json.loads((data.parent / "verify" / "metrics.json").read_text())["against_truth"]
    summary = json.loads((out / "summary.json").read_text())
    return {
        "seconds": seconds,
        "axis_deg": truth["median_axis_deg"],
        "scale_error_pct": 100 * truth["median_abs_scale_error"],
        "colour_delta_e": 0.5 * (truth["median_colour1_delta_e"] + truth["median_colour2_delta_e"]),
        "iterations": sum(s["iterations"] for s in summary["stages"]),
        "converged": summary["converged"],
    }


def means(rows):
    """One row per scene and setting: mean time and axis error over the seeds, and the
    axis error's range."""
    groups = {}
    for r in rows:
        groups.setdefault((r["scene"], r["knob"], r["value"]), []).append(r)
    out = []
    for (scene, knob, value), runs in groups.items():
        axes = [r["axis_deg"] for r in runs]
        out.append({"scene": scene, "knob": knob, "value": value, "runs": len(runs),
                    "seconds": sum(r["seconds"] for r in runs) / len(runs),
                    "axis_deg": sum(axes) / len(axes), "axis_min": min(axes), "axis_max": max(axes)})
    return out


def pareto(rows):
    """Rows no other row beats in both time and axis error."""
    front, best = [], math.inf
    for row in sorted(rows, key=lambda r: (r["seconds"], r["axis_deg"])):
        if row["axis_deg"] < best:
            front.append(row)
            best = row["axis_deg"]
    return front


def label(row):
    """A run's name: the preset, or the knob and its value."""
    return row["knob"] if row["value"] in ("-", "") else f"{row['knob']} = {row['value']}"


def svg_plot(rows, scenes, path):
    """Axis error against time, log-log, one panel per scene, Pareto front joined; `rows`
    from `means`."""
    panel_w, panel_h, margin = 420, 320, 60
    width = margin + len(scenes) * (panel_w + margin)
    height = panel_h + 2 * margin
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'font-family="sans-serif" font-size="11">',
           f'<rect width="{width}" height="{height}" fill="white"/>']
    for k, scene in enumerate(scenes):
        own = [r for r in rows if r["scene"] == scene]
        x0, y0 = margin + k * (panel_w + margin), margin
        ts = [r["seconds"] for r in own]
        es = [max(e, 1e-4) for r in own for e in (r["axis_min"], r["axis_max"])]
        lt = (math.floor(math.log10(min(ts)) * 2) / 2, math.ceil(math.log10(max(ts)) * 2) / 2)
        le = (math.floor(math.log10(min(es))), math.ceil(math.log10(max(es))))
        if le[1] == le[0]:
            le = (le[0], le[0] + 1)
        if lt[1] == lt[0]:
            lt = (lt[0], lt[0] + 0.5)

        def px(t, e):
            x = x0 + (math.log10(t) - lt[0]) / (lt[1] - lt[0]) * panel_w
            y = y0 + panel_h - (math.log10(max(e, 1e-4)) - le[0]) / (le[1] - le[0]) * panel_h
            return x, y

        out.append(f'<rect x="{x0}" y="{y0}" width="{panel_w}" height="{panel_h}" fill="none" stroke="#888"/>')
        out.append(f'<text x="{x0 + panel_w / 2}" y="{y0 - 20}" text-anchor="middle" font-size="14">{scene}</text>')
        for d in range(le[0], le[1] + 1):
            _, y = px(10 ** lt[0], 10.0 ** d)
            out.append(f'<line x1="{x0}" y1="{y:.1f}" x2="{x0 + panel_w}" y2="{y:.1f}" stroke="#eee"/>')
            out.append(f'<text x="{x0 - 6}" y="{y + 4:.1f}" text-anchor="end">{10.0 ** d:g}°</text>')
        for decade in range(math.floor(lt[0]), math.ceil(lt[1]) + 1):
            for tick in (10.0 ** decade, 3 * 10.0 ** decade):
                if not lt[0] - 1e-9 <= math.log10(tick) <= lt[1] + 1e-9:
                    continue
                x, _ = px(tick, 10.0 ** le[0])
                out.append(f'<line x1="{x:.1f}" y1="{y0}" x2="{x:.1f}" y2="{y0 + panel_h}" stroke="#eee"/>')
                out.append(f'<text x="{x:.1f}" y="{y0 + panel_h + 16}" text-anchor="middle">{tick:g} s</text>')
        out.append(f'<text x="{x0 + panel_w / 2}" y="{y0 + panel_h + 36}" text-anchor="middle">'
                   'wall time of tcf fit</text>')
        out.append(f'<text x="{x0 - 44}" y="{y0 + panel_h / 2}" text-anchor="middle" '
                   f'transform="rotate(-90 {x0 - 44} {y0 + panel_h / 2})">median vein-axis error</text>')
        front = pareto(own)
        points = " ".join(f"{px(r['seconds'], r['axis_deg'])[0]:.1f},{px(r['seconds'], r['axis_deg'])[1]:.1f}"
                          for r in front)
        out.append(f'<polyline points="{points}" fill="none" stroke="#d62728" stroke-width="1.5"/>')
        for r in own:
            x, y = px(r["seconds"], r["axis_deg"])
            on_front = r in front
            colour = "#d62728" if on_front else "#1f77b4"
            if r["runs"] > 1:
                _, low = px(r["seconds"], r["axis_min"])
                _, high = px(r["seconds"], r["axis_max"])
                out.append(f'<line x1="{x:.1f}" y1="{low:.1f}" x2="{x:.1f}" y2="{high:.1f}" '
                           f'stroke="{colour}" stroke-opacity="0.5"/>')
            out.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{4 if on_front else 3}" fill="{colour}">'
                       f'<title>{label(r)}: {r["seconds"]:.2f} s, {r["axis_deg"]:.3g}° '
                       f'({r["axis_min"]:.3g}° to {r["axis_max"]:.3g}° over {r["runs"]} seeds)</title></circle>')
        # Labels of the front, alternately above and below it so neighbours do not collide.
        for i, r in enumerate(front):
            x, y = px(r["seconds"], r["axis_deg"])
            dy = -7 if i % 2 == 0 else 15
            out.append(f'<text x="{x + 5:.1f}" y="{y + dy:.1f}" fill="#444">{label(r)}</text>')
    out.append("</svg>")
    path.write_text("\n".join(out) + "\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "study"), help="folder for the CSV and SVG")
    parser.add_argument("--scenes", default="sphere-sine,drum-marble", help="scenes of data/scenes/")
    parser.add_argument("--seeds", default="1,2,3", help="simulation seeds, each a repetition of every run")
    parser.add_argument("--plot-only", action="store_true",
                        help="redraw the SVG from OUT/accuracy_time.csv without fitting")
    args = parser.parse_args()
    out = Path(args.out)
    scenes = args.scenes.split(",")
    if args.plot_only:
        with open(out / "accuracy_time.csv") as f:
            rows = [{**r, "seconds": float(r["seconds"]), "axis_deg": float(r["axis_deg"])}
                    for r in csv.DictReader(f)]
        svg_plot(means(rows), scenes, out / "accuracy_time.svg")
        return
    run("cargo", "build", "--release", "--quiet", "--manifest-path", ROOT / "Cargo.toml")
    out.mkdir(parents=True, exist_ok=True)
    rows = []

    def record(scene, seed, knob, value, data, solver=None):
        name = f"{scene}-seed{seed}/{knob}={value}".replace(" ", "_")
        row = {"scene": scene, "seed": seed, "knob": knob, "value": value,
               **fit_and_measure(with_solver(data, name, solver or {}), name)}
        rows.append(row)
        print(f"{scene:12} {seed:3} {knob:20} {str(value):15} {row['seconds']:7.2f} s  "
              f"axis {row['axis_deg']:8.4f}°  scale {row['scale_error_pct']:7.3f} %  "
              f"ΔE {row['colour_delta_e']:6.2f}", flush=True)

    for seed in (int(s) for s in args.seeds.split(",")):
        for scene in scenes:
            source = ROOT / "data" / "scenes" / scene
            base = simulate(source, scene, seed)
            record(scene, seed, "default", "-", base)
            for knob, values in SOLVER_KNOBS:
                for value in values:
                    record(scene, seed, knob, value, base, {knob: value})
            controls = json.loads((source / "controls.json").read_text())["control_points"]
            for k in sorted({1, len(controls) - 1} - {0}):
                record(scene, seed, "nearest", k, base, {"nearest": k})
            variants = ([("max_strokes", count, {"strokes": count}) for count in STROKE_COUNTS]
                        + [("resolution", scale, {"resolution": scale}) for scale in RESOLUTIONS]
                        + [("antialiasing", n, {"antialiasing": n}) for n in ANTIALIASING])
            for knob, value, change in variants:
                name = f"{scene}-{knob}{value}"
                record(scene, seed, knob, value, simulate(scene_variant(source, name, **change), name, seed))
            for preset, solver in PRESETS.items():
                record(scene, seed, preset, "-", base, solver)
    fields = ["scene", "seed", "knob", "value", "seconds", "axis_deg", "scale_error_pct", "colour_delta_e",
              "iterations", "converged"]
    with open(out / "accuracy_time.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{row[k]:.6g}" if isinstance(row[k], float) else row[k]) for k in fields})
    svg_plot(means(rows), scenes, out / "accuracy_time.svg")
    print(f"wrote {out / 'accuracy_time.csv'} and {out / 'accuracy_time.svg'}")


if __name__ == "__main__":
    main()
