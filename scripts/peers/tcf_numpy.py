#!/usr/bin/env python3
"""The TCF's weights and attributes (SPEC 3.1-3.2) in vectorised numpy, f64: the same
control sets, points and orders as `cargo bench --bench tcf_eval -- pairs`
(benches/tcf_eval.rs). For each order k and count N, prints one line
`numpy_pairs kK N PAIRS_PER_SECOND` (a pair is one point against one control point: its
weight plus all 16 attributes), the best of three passes over 1e6 points.
"""
import time

import numpy as np

POINTS = 1_000_000
BLOCK = 16_384
RADIUS = 2.0


def control_set(n):
    t = np.arange(n, dtype=np.float64)
    positions = np.stack([(t * 0.618) % 1.0 * 10.0 - 5.0, (t * 0.414) % 1.0 * 10.0 - 5.0,
                          (t * 0.732) % 1.0 * 2.0], axis=1)
    # The 16 attributes of each control point: rotation (3), scale (3), offset (3),
    # colour1 (3), colour2 (3), turbulence (1).
    attributes = np.zeros((n, 16))
    attributes[:, 1] = 10.0 * t
    attributes[:, 2] = 37.0 * t
    attributes[:, 3] = 1.0 + (t * 0.3) % 1.0
    attributes[:, 4:6] = 1.0
    attributes[:, 9:12] = [0.9, 0.88, 0.85]
    attributes[:, 12:15] = [0.2, 0.22, 0.3]
    return positions, attributes


def points():
    t = np.arange(POINTS, dtype=np.float64)
    return np.stack([(t * 0.000123) % 1.0 * 12.0 - 6.0, (t * 0.377) % 1.0 * 12.0 - 6.0,
                     (t * 0.051) % 1.0 * 3.0], axis=1)


def attributes(p, positions, values, order):
    """Interpolated attributes at the points `p` (rows): A_0 + sum_i w_i (A_i - A_0)."""
    d2 = ((p[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2) / (RADIUS * RADIUS)
    if order == 2.0:
        f = 1.0 / (1.0 + d2 * d2)
    elif order == 2.5:
        # As tcf raises orders in quarters: by multiplication and a square root.
        f = 1.0 / (1.0 + d2 * d2 * np.sqrt(d2))
    else:
        f = 1.0 / (1.0 + np.power(d2, order))
    w = f / f.sum(axis=1, keepdims=True)
    return values[0] + w @ (values - values[0])


def main():
    p = points()
    for order in (2.0, 2.5, 2.3):
        for n in (4, 16, 64, 256):
            positions, values = control_set(n)
            best = np.inf
            for _ in range(3):
                start = time.perf_counter()
                for s in range(0, POINTS, BLOCK):
                    attributes(p[s:s + BLOCK], positions, values, order)
                best = min(best, time.perf_counter() - start)
            print(f"numpy_pairs k{order:g} {n} {POINTS * n / best:.6g}", flush=True)


if __name__ == "__main__":
    main()
