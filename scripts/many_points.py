#!/usr/bin/env python3
"""Many control points: a round trip with N sine control points on a unit sphere.

The truth's rotations vary smoothly over the sphere (rz = 60 x + 40 y degrees,
ry = 30 z), order 2 and radius half the points' spacing (so the 16 nearest leave out about
3 % of the weight); 12 cameras of 1280 x 960 look at it from all round. `tcf simulate` makes the
dataset; the start is the truth with every rotation angle moved by a uniform error of up
to +-10 degrees (seeded), as a user refining a rough set would have it. Each variant then
runs `tcf fit` (rotations only, the K nearest control points, no global start) and is
compared with the truth by the median vein-axis error. Usage:

    scripts/many_points.py [--points 1000] [--nearest 16] [--strokes 200] [--variants none,1]
                           [--colour-budget N] [--work target/many] [--mesh OBJ]

where each variant is a smoothness_weight ("none" for 0), --nearest a comma-separated
list of K (0: every control point's weight, exactly), each fitted with every variant on
the same dataset, --strokes the most strokes per photograph, and --colour-budget sets
solver.max_colour_samples (0: every 4th pixel whatever the photographs' size; without it,
tcf's default). With --mesh the sphere becomes that OBJ (a real scan, say), its points
spread over its vertices, the rotations and cameras scaled to its bounding sphere. At 1000
points on two cores, simulating the photographs takes under a minute and each variant's fit
about a minute more. Standard library only, besides the release build of tcf.
"""
import argparse
import json
import math
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TCF = ROOT / "target" / "release" / "tcf"
sys.path.insert(0, str(ROOT / "scripts"))
import make_scenes  # noqa: E402  (the scene writers)


def fibonacci(n):
    golden = math.pi * (3 - math.sqrt(5))
    for i in range(n):
        z = 1 - 2 * (i + 0.5) / n
        r = math.sqrt(1 - z * z)
        yield [r * math.cos(golden * i), r * math.sin(golden * i), z]


def spread_vertices(path, n):
    """`n` vertices of the OBJ at `path` spread over it (farthest-point sampling of every
    vertex of a regular subsample of about 20 n), with the mesh's bounding centre and radius."""
    vertices = [[float(v) for v in line.split()[1:4]] for line in open(path) if line.startswith("v ")]
    lo = [min(v[k] for v in vertices) for k in range(3)]
    hi = [max(v[k] for v in vertices) for k in range(3)]
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    radius = math.dist(lo, hi) / 2
    pool = vertices[::max(1, len(vertices) // (20 * n))]
    chosen = [pool[0]]
    nearest = [math.dist(v, pool[0]) for v in pool]
    while len(chosen) < n:
        i = max(range(len(pool)), key=nearest.__getitem__)
        chosen.append(pool[i])
        nearest = [min(d, math.dist(v, pool[i])) for d, v in zip(nearest, pool)]
    return chosen, centre, radius


def axis(rotation):
    """The vein-normal axis R e_x of a rotation in degrees."""
    _, ry, rz = (math.radians(a) for a in rotation)
    return [math.cos(rz) * math.cos(ry), math.sin(rz) * math.cos(ry), -math.sin(ry)]


def axis_errors(truth, fitted):
    errors = []
    for t, f in zip(truth["control_points"], fitted["control_points"]):
        cos = abs(sum(a * b for a, b in zip(axis(t["rotation"]), axis(f["rotation"]))))
        errors.append(math.degrees(math.acos(min(1.0, cos))))
    return errors


def median(values):
    s = sorted(values)
    return s[len(s) // 2]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1000)
    parser.add_argument("--nearest", default="16")
    parser.add_argument("--colour-budget", type=int, default=None)
    parser.add_argument("--variants", default="none,1")
    parser.add_argument("--strokes", type=int, default=200, help="most strokes per photograph")
    parser.add_argument("--work", default=str(ROOT / "target" / "many"))
    parser.add_argument("--mesh", default=None,
                        help="an OBJ to use instead of the unit sphere (linked in, not copied): the "
                             "points are spread over its vertices and the rotations, scale and "
                             "cameras follow its bounding centre and radius")
    args = parser.parse_args()
    work = Path(args.work)
    if work.exists():
        shutil.rmtree(work)
    scene = work / "scene"
    scene.mkdir(parents=True)
    subprocess.run(["cargo", "build", "--release", "--manifest-path", str(ROOT / "Cargo.toml")], check=True,
                   capture_output=True)

    def sphere(u, v):
        a, b = 2 * math.pi * u, math.pi * (v - 0.5)
        return [math.cos(b) * math.cos(a), math.cos(b) * math.sin(a), math.sin(b)]

    if args.mesh is None:
        make_scenes.write_obj(str(scene), *make_scenes.grid(256, 128, sphere, closed_u=True))
        positions, centre, size = list(fibonacci(args.points)), [0.0, 0.0, 0.0], 1.0
        spacing = math.sqrt(4 * math.pi / args.points)
    else:
        (scene / "mesh.obj").symlink_to(Path(args.mesh).resolve())
        positions, centre, size = spread_vertices(args.mesh, args.points)
        spacing = median([min(math.dist(p, q) for q in positions if q is not p) for p in positions])
    views = [(f"view_{i:02}.png", [c + 3.5 * size * x for c, x in zip(centre, d)], centre,
              (0, 0, 1) if abs(d[2]) < 0.9 else (1, 0, 0))
             for i, d in enumerate(fibonacci(12))]
    make_scenes.write_cameras(str(scene), views, width=1280, height=960, focal=1100.0)
    points = []
    for p in positions:
        u = [(a - c) / size for a, c in zip(p, centre)]
        points.append({"position": p, "texture": "sine", "rotation": [0, 30 * u[2], 60 * u[0] + 40 * u[1]],
                       "scale": [0.15 * size] * 3, "colour1": "#f2efe9", "colour2": "#3d4a5c"})
    (scene / "controls.json").write_text(json.dumps(
        {"version": 1, "order": 2, "radius": 0.5 * spacing, "control_points": points}, indent=1))
    (scene / "project.json").write_text(json.dumps({
        "version": 1, "fit": ["rotation"],
        "photos": {"noise_sigma": 0.01},
        "annotations": {"jitter_px": 0.5, "max_strokes": args.strokes}}, indent=1))
    data = work / "data"
    subprocess.run([str(TCF), "simulate", str(scene), "-o", str(data)], check=True, capture_output=True)
    truth = json.loads((data / "truth.json").read_text())
    rng = random.Random(1)
    start = json.loads(json.dumps(truth))
    for p in start["control_points"]:
        p["rotation"] = [a + rng.uniform(-10, 10) for a in p["rotation"]]
        p.pop("uncertainty", None)
    (data / "controls.json").write_text(json.dumps(start, indent=1))
    print(f"{args.points} points, radius {0.5 * spacing:.3f}, start median axis error "
          f"{median(axis_errors(truth, start)):.2f} deg")
    runs = [(k, v) for k in args.nearest.split(",") for v in args.variants.split(",")]
    for nearest, variant in runs:
        project = json.loads((data / "project.json").read_text())
        project["solver"] = {"nearest": int(nearest), "global_start": False,
                             "smoothness_weight": 0.0 if variant == "none" else float(variant)}
        if args.colour_budget is not None:
            project["solver"]["max_colour_samples"] = args.colour_budget
        (data / "project.json").write_text(json.dumps(project, indent=1))
        out = work / f"fit-{nearest}-{variant}"
        clock = time.monotonic()
        subprocess.run([str(TCF), "fit", str(data), "-o", str(out), "--quiet"], check=True)
        seconds = time.monotonic() - clock
        fitted = json.loads((out / "controls.json").read_text())
        summary = json.loads((out / "summary.json").read_text())
        stages = ", ".join(f"{s['name']} {s['iterations']} it {s['start_cost']:.3g} -> {s['end_cost']:.3g}"
                           f" ({s.get('termination')})" for s in summary["stages"] if s["iterations"])
        obs = summary["observations"]
        print(f"nearest {nearest}, smoothness {variant}: {seconds:.0f} s, median axis error {median(axis_errors(truth, fitted)):.2f} deg,"
              f" {obs['strokes']} strokes, {obs['direction_samples']} direction and {obs['level_samples']} level"
              f" samples, {obs['colour_samples']} colour samples (stride {obs['colour_stride_px']}),"
              f" weight left out {obs['neglected_weight']['measured_mean']:.3f}; {stages}", flush=True)


if __name__ == "__main__":
    main()
