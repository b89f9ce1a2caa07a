#!/usr/bin/env python3
"""Compares a fitted control set with the truth, point by point: the angle between the
vein-normal axes R e_x (undirected, degrees), the relative error of the scale along it
(the observable one for sine and marble), and the CIE76 colour difference of both palette
colours. Standard library only:

    python3 scripts/compare_sets.py DATASET/truth.json FIT/controls.json
"""
import json
import math
import sys


def axis(rotation):
    ry, rz = math.radians(rotation[1]), math.radians(rotation[2])
    return [math.cos(rz) * math.cos(ry), math.sin(rz) * math.cos(ry), -math.sin(ry)]


def linear(c):
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def lab(srgb):
    r, g, b = (linear(c) for c in srgb)
    x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047
    y = 0.2126 * r + 0.7152 * g + 0.0722 * b
    z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883
    f = lambda t: t ** (1 / 3) if t > 0.008856 else 7.787 * t + 16 / 116
    return [116 * f(y) - 16, 500 * (f(x) - f(y)), 200 * (f(y) - f(z))]


def colour(value):
    if isinstance(value, str):
        return [int(value[i:i + 2], 16) / 255 for i in (1, 3, 5)]
    return value


def main():
    truth, fitted = (json.load(open(p))["control_points"] for p in sys.argv[1:3])
    rows = []
    print("point  axis_deg  scale_rel  dE_colour1  dE_colour2")
    for i, (t, f) in enumerate(zip(truth, fitted)):
        dot = abs(sum(a * b for a, b in zip(axis(t.get("rotation", [0] * 3)), axis(f.get("rotation", [0] * 3)))))
        angle = math.degrees(math.acos(min(1.0, dot)))
        scale = f.get("scale", [1] * 3)[0] / t.get("scale", [1] * 3)[0] - 1
        de = [math.dist(lab(colour(t.get(k, d))), lab(colour(f.get(k, d))))
              for k, d in (("colour1", [0, 0, 0]), ("colour2", [1, 1, 1]))]
        rows.append((angle, abs(scale), *de))
        print(f"{i:5d}  {angle:8.3f}  {scale:+9.4f}  {de[0]:10.2f}  {de[1]:10.2f}")
    median = lambda v: sorted(v)[len(v) // 2]
    print("median {:8.3f}  {:9.4f}  {:10.2f}  {:10.2f}".format(*(median([r[k] for r in rows]) for k in range(4))))


if __name__ == "__main__":
    main()
