#!/usr/bin/env bash
# The fit against scipy.optimize.least_squares on the very same residuals, in one run:
# a sphere with 16 sine control points is simulated (seed 1), its start is the truth with
# every angle moved by up to ±15°, and the rotations are fitted to the direction samples
# alone by tcf's Levenberg–Marquardt (tcf bench-fit) and by scipy (trf and lm, with its
# default finite-difference Jacobian) from that start. scipy is installed in a virtual
# environment (target/peers-venv). Prints both and the ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/peers-venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -c "import numpy, scipy" 2>/dev/null || "$venv/bin/pip" install --quiet numpy scipy
cargo build --release --quiet
tcf=target/release/tcf
work=target/bench-fit
rm -rf "$work" && mkdir -p "$work/scene"
python3 - "$work/scene" <<'PY'
import json, math, os, random, sys
folder = sys.argv[1]
random.seed(1)
nu, nv = 96, 48
with open(os.path.join(folder, "mesh.obj"), "w") as f:
    for j in range(nv + 1):
        for i in range(nu):
            a, b = 2 * math.pi * i / nu, math.pi * (j / nv - 0.5)
            f.write(f"v {math.cos(b) * math.cos(a)} {math.cos(b) * math.sin(a)} {math.sin(b)}\n")
    for j in range(nv):
        for i in range(nu):
            v = lambda i, j: j * nu + i % nu + 1
            f.write(f"f {v(i, j)} {v(i + 1, j)} {v(i + 1, j + 1)}\nf {v(i, j)} {v(i + 1, j + 1)} {v(i, j + 1)}\n")
with open(os.path.join(folder, "cameras.txt"), "w") as f:
    f.write("1 PINHOLE 640 480 600 600 320 240\n")
def look_at(c):
    norm = lambda v: [x / math.sqrt(sum(y * y for y in v)) for x in v]
    cross = lambda a, b: [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    fwd = norm([-x for x in c]); right = norm(cross(fwd, [0, 0, 1])); down = cross(fwd, right)
    r = [right, down, fwd]
    tr = r[0][0] + r[1][1] + r[2][2]
    w = math.sqrt(max(0.0, 1 + tr)) / 2
    q = [w, (r[2][1] - r[1][2]) / (4 * w), (r[0][2] - r[2][0]) / (4 * w), (r[1][0] - r[0][1]) / (4 * w)]
    t = [-sum(r[i][k] * c[k] for k in range(3)) for i in range(3)]
    return q, t
with open(os.path.join(folder, "images.txt"), "w") as f:
    for i in range(6):
        a = 2 * math.pi * (i + 0.3) / 6
        q, t = look_at([3.6 * math.cos(a), 3.6 * math.sin(a), 1.2 * (-1) ** i])
        f.write(" ".join(str(x) for x in [i + 1] + q + t) + f" 1 view{i}.png\n\n")
points = []
golden = math.pi * (3 - math.sqrt(5))
for k in range(16):
    z = 1 - (k + 0.5) / 8
    r = math.sqrt(1 - z * z)
    p = [r * math.cos(golden * k), r * math.sin(golden * k), z]
    points.append({"position": p, "texture": "sine", "scale": [0.35, 1, 1],
                   "rotation": [random.uniform(-90, 90), random.uniform(-40, 40), random.uniform(-180, 180)],
                   "colour1": [0.9, 0.88, 0.85], "colour2": [0.25, 0.25, 0.3]})
with open(os.path.join(folder, "controls.json"), "w") as f:
    json.dump({"order": 2, "radius": 0.6, "control_points": points}, f)
with open(os.path.join(folder, "project.json"), "w") as f:
    json.dump({"fit": ["rotation"], "annotations": {"jitter_px": 0.5, "max_strokes": 40}}, f)
PY
"$tcf" simulate "$work/scene" -o "$work/data" --seed 1 > /dev/null 2>&1
python3 - "$work/data" <<'PY'
import json, random, sys
random.seed(2)
truth = json.load(open(f"{sys.argv[1]}/truth.json"))
for p in truth["control_points"]:
    p["rotation"] = [a + random.uniform(-15, 15) for a in p["rotation"]]
json.dump(truth, open(f"{sys.argv[1]}/controls.json", "w"))
PY
ours=$("$tcf" bench-fit "$work/data" --export "$work/problem.json")
trf=$("$venv/bin/python" scripts/peers/fit_scipy.py "$work/problem.json" trf)
lm=$("$venv/bin/python" scripts/peers/fit_scipy.py "$work/problem.json" lm)
python3 - "$ours" "$trf" "$lm" <<'PY'
import json, sys
ours, *peers = (json.loads(a) for a in sys.argv[1:])
print(f"{ours['parameters']} parameters, {ours['residuals']} residuals, start cost {ours['start_cost']:.6g}")
print(f"{'solver':42s} {'seconds':>9s} {'final cost':>12s}  iterations / evaluations")
print(f"{'tcf Levenberg-Marquardt (analytic Jacobian)':42s} {ours['seconds']:9.4f} {ours['final_cost']:12.6g}  {ours['iterations']} iterations ({ours['termination']})")
for p in peers:
    print(f"{p['solver']:42s} {p['seconds']:9.4f} {p['final_cost']:12.6g}  {p['function_evaluations']} evaluations")
for p in peers:
    print(f"speed-up over {p['solver']}: {p['seconds'] / ours['seconds']:.1f}x at cost ratio {ours['final_cost'] / p['final_cost']:.4f}")
PY
