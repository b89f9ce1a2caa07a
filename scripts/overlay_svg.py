#!/usr/bin/env python3
"""Draws a dataset photograph's labelme strokes over it, as one self-contained SVG (the
photograph embedded as a data URI, strokes as polylines, outliers from simulation.json in
another colour). Standard library only:

    python3 scripts/overlay_svg.py DATASET IMAGE_NAME OUT.svg
"""
import base64
import json
import os
import sys


def main():
    dataset, name, out = sys.argv[1:4]
    with open(os.path.join(dataset, "images", name), "rb") as f:
        data = base64.b64encode(f.read()).decode("ascii")
    mime = "image/png" if name.lower().endswith(".png") else "image/jpeg"
    stem = os.path.splitext(name)[0]
    with open(os.path.join(dataset, "annotations", stem + ".json")) as f:
        labelme = json.load(f)
    kinds = []
    record = os.path.join(dataset, "simulation.json")
    if os.path.exists(record):
        with open(record) as f:
            for photo in json.load(f)["photos"]:
                if photo["name"] == name:
                    kinds = photo["strokes"]
    w, h = labelme["imageWidth"], labelme["imageHeight"]
    lines = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">',
        f'<image href="data:{mime};base64,{data}" width="{w}" height="{h}"/>',
    ]
    strokes = [s for s in labelme["shapes"] if s["shape_type"] in ("line", "linestrip")]
    for i, shape in enumerate(strokes):
        outlier = i < len(kinds) and kinds[i] == "outlier"
        colour = "#ff3b30" if outlier else "#ffd60a"
        points = " ".join(f"{x:.2f},{y:.2f}" for x, y in shape["points"])
        lines.append(f'<polyline points="{points}" fill="none" stroke="{colour}" stroke-width="1.6" '
                     'stroke-linejoin="round" stroke-linecap="round"/>')
        for x, y in shape["points"]:
            lines.append(f'<circle cx="{x:.2f}" cy="{y:.2f}" r="1.3" fill="{colour}"/>')
    lines.append("</svg>")
    with open(out + ".partial", "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(out + ".partial", out)


if __name__ == "__main__":
    main()
