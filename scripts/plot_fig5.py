#!/usr/bin/env python3
"""Plots the normalised basis functions of the paper's Fig. 5 as an SVG (standard library only).

Usage: plot_fig5.py WEIGHTS.csv OUT.svg, where WEIGHTS.csv has columns x,w0,w1,...
"""
import csv
import sys

COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def main():
    rows = list(csv.reader(open(sys.argv[1])))
    header, data = rows[0], [[float(v) for v in r] for r in rows[1:]]
    xs = [r[0] for r in data]
    width, height, margin = 720, 360, 50
    x0, x1 = min(xs), max(xs)

    def sx(x):
        return margin + (x - x0) / (x1 - x0) * (width - 2 * margin)

    def sy(y):
        return height - margin - y * (height - 2 * margin)

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="sans-serif" font-size="12">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<line x1="{margin}" y1="{sy(0)}" x2="{width - margin}" y2="{sy(0)}" stroke="black"/>',
           f'<line x1="{margin}" y1="{sy(0)}" x2="{margin}" y2="{sy(1)}" stroke="black"/>']
    for t in range(int(x0), int(x1) + 1):
        out.append(f'<line x1="{sx(t)}" y1="{sy(0)}" x2="{sx(t)}" y2="{sy(0) + 5}" stroke="black"/>')
        out.append(f'<text x="{sx(t)}" y="{sy(0) + 18}" text-anchor="middle">{t}</text>')
    for v in (0, 0.25, 0.5, 0.75, 1):
        out.append(f'<text x="{margin - 8}" y="{sy(v) + 4}" text-anchor="end">{v}</text>')
        out.append(f'<line x1="{margin}" y1="{sy(v)}" x2="{width - margin}" y2="{sy(v)}" stroke="#ddd"/>')
    for i, name in enumerate(header[1:]):
        pts = " ".join(f"{sx(r[0]):.2f},{sy(r[i + 1]):.2f}" for r in data)
        colour = COLOURS[i % len(COLOURS)]
        out.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="2"/>')
        out.append(f'<text x="{width - margin + 4}" y="{margin + 16 * i}" fill="{colour}">{name}</text>')
    out.append(f'<text x="{width / 2}" y="{height - 10}" text-anchor="middle">x (control points at -3, -1, 1.5, 2; k = 2)</text>')
    out.append("</svg>")
    open(sys.argv[2], "w").write("\n".join(out) + "\n")


if __name__ == "__main__":
    main()
