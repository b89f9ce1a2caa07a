#!/usr/bin/env python3
"""Primary rays per second of Mitsuba 3 (its LLVM variant, Embree-class BVH) into the same
bumpy sphere of 1,000,000 triangles and the same 1024 x 1024 pinhole view as
`cargo bench --bench ray_cast` (benches/ray_cast.rs). Prints one line: `mitsuba_rays_per_s N`.
"""
import sys
import tempfile
import time

import numpy as np
import mitsuba as mi
import drjit as dr

mi.set_variant("llvm_ad_rgb")

RINGS, SEGMENTS, SIZE, FOCAL = 500, 1000, 1024, 1100.0


def bumpy_sphere():
    theta = np.pi * np.arange(RINGS + 1) / RINGS
    phi = 2 * np.pi * np.arange(SEGMENTS) / SEGMENTS
    t, p = np.meshgrid(theta, phi, indexing="ij")
    r = 1.0 + 0.02 * np.sin(7 * t) * np.cos(11 * p)
    v = np.stack([np.sin(t) * np.cos(p) * r, np.sin(t) * np.sin(p) * r, np.cos(t) * r], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(RINGS), np.arange(SEGMENTS), indexing="ij")
    a = i * SEGMENTS + j
    b = (i + 1) * SEGMENTS + j
    c = (i + 1) * SEGMENTS + (j + 1) % SEGMENTS
    d = i * SEGMENTS + (j + 1) % SEGMENTS
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v.astype(np.float32), f.astype(np.uint32)


def main():
    v, f = bumpy_sphere()
    with tempfile.NamedTemporaryFile(suffix=".ply", delete=False) as out:
        header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
                  f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
        out.write(header.encode())
        out.write(v.tobytes())
        faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        faces["n"] = 3
        faces["i"] = f
        out.write(faces.tobytes())
        path = out.name
    scene = mi.load_dict({"type": "scene", "mesh": {"type": "ply", "filename": path}})
    x, y = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    u, w = ((x - 512) / FOCAL).ravel(), ((y - 512) / FOCAL).ravel()
    d = np.stack([u, np.ones_like(u), -w], -1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origin = mi.Point3f(np.zeros(len(u)), np.full(len(u), -3.0), np.zeros(len(u)))
    direction = mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    ray = mi.Ray3f(origin, direction)
    hits = None
    for _ in range(2):  # warm up the JIT
        si = scene.ray_intersect(ray)
        hits = dr.count(si.is_valid())
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        si = scene.ray_intersect(ray)
        dr.eval(si.t, si.prim_index)
        dr.sync_thread()
        best = min(best, time.perf_counter() - start)
    print(f"mitsuba_hits {int(hits[0]) if hasattr(hits, '__getitem__') else int(hits)}", file=sys.stderr)
    print(f"mitsuba_rays_per_s {len(u) / best:.0f}")


if __name__ == "__main__":
    main()
