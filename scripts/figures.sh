#!/usr/bin/env bash
# Reproduces the paper's Figs. 5, 6 and 7 from the control sets in data/examples/ into
# docs/figures/: Fig. 5 as CSV + SVG (normalised basis functions in 1D), Figs. 6 and 7
# as PNG slices of the plane z = 2.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
tcf=target/release/tcf
out=docs/figures
mkdir -p "$out"
ex=data/examples

# Fig. 5: w_i(x) along the x axis for control points -3, -1, 1.5, 2.
python3 -c 'print("x,y,z"); [print(f"{-6 + i * 0.01:.2f},0,0") for i in range(1201)]' > "$out/fig5-points.csv"
"$tcf" eval --controls "$ex/fig5.json" --points "$out/fig5-points.csv" --weights \
  | cut -d, -f1,8- | sed '1s/.*/x,w1,w2,w3,w4/' > "$out/fig5.csv"
rm "$out/fig5-points.csv"
python3 scripts/plot_fig5.py "$out/fig5.csv" "$out/fig5.svg"

# Fig. 6: sine and checker with three control points; Fig. 7: 360° and 720° windings.
for name in fig6-sine fig6-checker fig7a-360 fig7b-720; do
  "$tcf" slice --controls "$ex/$name.json" --axis z --at 2 --extent=-5,5 --size 384 -o "$out/$name.png"
done
echo "figures written to $out/"
