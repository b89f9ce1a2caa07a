#!/usr/bin/env python3
"""Round trips on the scenes the estimator was not tuned on: every scene x seed is
simulated (`tcf simulate --seed`), fitted from the default start (`tcf fit`, timed as a user
pays for it, both cores) and compared with its truth: the vein-normal axes (median and worst
over the points), the scale along them, the palette's CIE76 colour difference, and the fit's
own verdict. A fit meets its scene's goal or not; its verdict is right when it says
"explained" exactly for the fits that meet the goal.

    python3 scripts/hard_round_trips.py [--seeds 5] [--scenes slab-sine,drum-winding]
        [--tcf PATH] [--solver '{"photograph_field": false}']

Writes docs/study/hard_round_trips.csv (one row per fit) and prints the table the README
quotes. The Nefertiti scene links its mesh from ../shared/data/real and is skipped where
that is absent. Standard library only, besides the release build of tcf.
"""
import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TCF = ROOT / "target" / "release" / "tcf"
WORK = ROOT / "target" / "hard"
NEFERTITI = ROOT.parent / "shared" / "data" / "real" / "meshes_common3d" / "nefertiti.obj"
sys.path.insert(0, str(ROOT / "scripts"))
from compare_sets import axis, colour, lab  # noqa: E402

# scene: (folder under data/scenes, project.json changes, goal: median axis deg, worst axis
# deg, scale, delta E)
SCENES = {
    "slab-sine": ("slab-sine", None, (1.0, 3.0, 0.03, 3.0)),
    "slab-marble": ("slab-marble", None, (2.0, 5.0, 0.05, 3.0)),
    "drum-winding": ("drum-winding", None, (2.0, 5.0, 0.05, 3.0)),
    "nefertiti-hard": ("nefertiti-hard", None, (2.0, 5.0, 0.05, 3.0)),
    "slab-sine-no-strokes": ("slab-sine", "no strokes", (2.0, 5.0, 0.05, 3.0)),
}


def run(*args):
    result = subprocess.run([str(a) for a in args], capture_output=True, text=True)
    if result.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(map(str, args))} failed:\n{result.stderr}")
    return result


def scene_folder(folder, tmp):
    """The scene, with the Nefertiti mesh linked in where it has none."""
    scene = ROOT / "data" / "scenes" / folder
    if (scene / "mesh.obj").exists() or (scene / "mesh.ply").exists():
        return scene
    if not NEFERTITI.exists():
        return None
    linked = Path(tmp) / folder
    shutil.copytree(scene, linked)
    os.symlink(NEFERTITI.resolve(), linked / "mesh.obj")
    return linked


def errors(truth, fitted):
    axes, scales, colours = [], [], []
    for t, f in zip(truth["control_points"], fitted["control_points"]):
        dot = abs(sum(a * b for a, b in zip(axis(t.get("rotation", [0] * 3)), axis(f.get("rotation", [0] * 3)))))
        axes.append(math.degrees(math.acos(min(1.0, dot))))
        scales.append(abs(f.get("scale", [1] * 3)[0] / t.get("scale", [1] * 3)[0] - 1))
        for key, default in (("colour1", [0, 0, 0]), ("colour2", [1, 1, 1])):
            colours.append(math.dist(lab(colour(t.get(key, default))), lab(colour(f.get(key, default)))))
    median = lambda v: sorted(v)[len(v) // 2]
    return median(axes), max(axes), median(scales), median(colours)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--scenes", default=",".join(SCENES))
    parser.add_argument("--csv", default=str(ROOT / "docs" / "study" / "hard_round_trips.csv"))
    parser.add_argument("--tcf", help="another tcf binary to measure (default: the release build)")
    parser.add_argument("--solver", help="JSON merged into project.json's solver before each fit")
    args = parser.parse_args()
    global TCF
    if args.tcf:
        TCF = Path(args.tcf)
    else:
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes.split(","):
            folder, variant, goal = SCENES[name]
            scene = scene_folder(folder, tmp)
            if scene is None:
                print(f"skipped {name}: {NEFERTITI} is not present", file=sys.stderr)
                continue
            for seed in range(1, args.seeds + 1):
                base = WORK / name / str(seed)
                shutil.rmtree(base, ignore_errors=True)
                data, out = base / "data", base / "fit"
                run(TCF, "simulate", scene, "-o", data, "--seed", seed)
                if variant == "no strokes":
                    shutil.rmtree(data / "annotations")
                    (data / "annotations").mkdir()
                if args.solver:
                    project = json.loads((data / "project.json").read_text())
                    project.setdefault("solver", {}).update(json.loads(args.solver))
                    (data / "project.json").write_text(json.dumps(project, indent=2))
                start = time.monotonic()
                run(TCF, "fit", data, "-o", out, "--quiet")
                seconds = time.monotonic() - start
                truth = json.loads((data / "truth.json").read_text())
                fitted = json.loads((out / "controls.json").read_text())
                summary = json.loads((out / "summary.json").read_text())
                median_axis, worst_axis, scale, delta_e = errors(truth, fitted)
                met = (median_axis <= goal[0] and worst_axis <= goal[1] and scale <= goal[2]
                       and delta_e <= goal[3])
                # A tcf from before the verdict has none.
                explained = summary.get("verdict", {}).get("explained")
                rows.append({
                    "scene": name, "seed": seed, "median_axis_deg": round(median_axis, 3),
                    "worst_axis_deg": round(worst_axis, 3), "scale_error": round(scale, 4),
                    "delta_e": round(delta_e, 2), "goal_met": met, "explained": explained,
                    "verdict_right": met == explained, "converged": summary["converged"],
                    "seconds": round(seconds, 2),
                })
                print(",".join(str(v) for v in rows[-1].values()), file=sys.stderr)
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print("| scene | seeds meeting the goal | median axis (median seed, worst seed) | worst axis (worst seed) "
          "| scale (worst seed) | ΔE (worst seed) | verdict right | time (median seed) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in dict.fromkeys(r["scene"] for r in rows):
        rs = [r for r in rows if r["scene"] == name]
        mid = lambda key: sorted(r[key] for r in rs)[len(rs) // 2]
        worst = lambda key: max(r[key] for r in rs)
        print(f"| {name} | {sum(r['goal_met'] for r in rs)} of {len(rs)} "
              f"| {mid('median_axis_deg'):.2f}°, {worst('median_axis_deg'):.2f}° | {worst('worst_axis_deg'):.2f}° "
              f"| {100 * worst('scale_error'):.1f} % | {worst('delta_e'):.2f} "
              f"| {sum(r['verdict_right'] for r in rs)} of {len(rs)} | {mid('seconds'):.1f} s |")


if __name__ == "__main__":
    main()
