#!/usr/bin/env python3
"""The problem `tcf bench-fit` exports, solved by scipy.optimize.least_squares.

The residuals are tcf's direction residuals of a sine texture, in numpy: per sample the
phase gradient through the interpolated attributes (weights' gradients included), the
model's image direction, and the difference of the doubled-angle unit vectors of model
and stroke. Prints one JSON line: time, function evaluations, costs.

    python fit_scipy.py PROBLEM.json [METHOD]
"""
import json
import sys
import time

import numpy as np
from scipy.optimize import least_squares


def load(path):
    with open(path) as f:
        problem = json.load(f)
    s = problem["samples"]
    arrays = {k: np.array([x[k] for x in s], dtype=float) for k in ("p", "ax", "ay", "t", "w", "gw")}
    points = problem["points"]
    arrays["offset"] = np.array([p["offset"] for p in points], dtype=float)
    arrays["scale"] = np.array([p["scale"] for p in points], dtype=float)
    arrays["rotation"] = np.array([p["rotation_rad"] for p in points], dtype=float)
    return problem, arrays


def residuals(x, a):
    rotation = x.reshape(-1, 3)
    w, gw = a["w"], a["gw"]                          # (m, n), (m, n, 3)
    interp = lambda attr: w @ attr                   # (m, 3)
    grad = lambda attr: np.einsum("mnd,na->mad", gw, attr)  # (m, 3 components, 3 directions)
    t_off, g_off = interp(a["offset"]), grad(a["offset"])
    r, g_r = interp(rotation), grad(rotation)
    s, g_s = interp(a["scale"]), grad(a["scale"])
    ry, rz = r[:, 1], r[:, 2]
    cy, sy, cz, sz = np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    normal = np.stack([cz * cy, sz * cy, -sy], axis=1)
    d_ry = np.stack([-cz * sy, -sz * sy, -cy], axis=1)
    d_rz = np.stack([-sz * cy, cz * cy, np.zeros_like(cy)], axis=1)
    d = a["p"] - t_off
    sx = s[:, 0]
    phase = np.sum(normal * d, axis=1) / sx
    gradient = (
        normal
        - np.einsum("mk,mkd->md", normal, g_off)
        + np.sum(d_ry * d, axis=1)[:, None] * g_r[:, 1, :]
        + np.sum(d_rz * d, axis=1)[:, None] * g_r[:, 2, :]
    ) / sx[:, None] - phase[:, None] * g_s[:, 0, :] / sx[:, None]
    mx = np.sum(a["ax"] * gradient, axis=1)
    my = np.sum(a["ay"] * gradient, axis=1)
    q = mx * mx + my * my
    tx, ty = a["t"][:, 0], a["t"][:, 1]
    r0 = (mx * mx - my * my) / q - (tx * tx - ty * ty)
    r1 = 2 * mx * my / q - 2 * tx * ty
    return np.stack([r0, r1], axis=1).ravel()


def main():
    problem, arrays = load(sys.argv[1])
    method = sys.argv[2] if len(sys.argv) > 2 else "trf"
    x0 = np.array(problem["x0"], dtype=float)
    start_cost = 0.5 * np.sum(residuals(x0, arrays) ** 2)
    if abs(start_cost - problem["start_cost"]) > 1e-8 * max(1.0, problem["start_cost"]):
        sys.exit(f"the numpy residuals differ from tcf's: cost {start_cost} against {problem['start_cost']}")
    best = None
    for _ in range(3):
        clock = time.perf_counter()
        result = least_squares(residuals, x0, args=(arrays,), method=method)
        seconds = time.perf_counter() - clock
        if best is None or seconds < best[0]:
            best = (seconds, result)
    seconds, result = best
    print(json.dumps({
        "solver": f"scipy.optimize.least_squares({method})",
        "parameters": int(x0.size),
        "residuals": int(result.fun.size),
        "seconds": seconds,
        "function_evaluations": int(result.nfev),
        "start_cost": float(start_cost),
        "final_cost": float(result.cost),
        "status": int(result.status),
    }))


if __name__ == "__main__":
    main()
