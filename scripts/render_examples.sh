#!/usr/bin/env bash
# Renders every example scene under data/examples/scenes/ into docs/figures/scenes/<scene>/.
# The real-mesh scene (nefertiti-marble) links its mesh from ../shared/data/real at render
# time (its licence allows no copy here) and is skipped where that folder is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
tcf=target/release/tcf
out=docs/figures/scenes
mkdir -p "$out"
for scene in data/examples/scenes/*/; do
  name=$(basename "$scene")
  if [ ! -f "$scene/mesh.obj" ] && [ ! -f "$scene/mesh.ply" ]; then
    real=../shared/data/real/meshes_common3d/nefertiti.obj
    if [ ! -f "$real" ]; then
      echo "skipped $name: $real is not present"
      continue
    fi
    tmp=$(mktemp -d)
    cp "$scene"/* "$tmp"/
    ln -s "$(realpath "$real")" "$tmp/mesh.obj"
    scene=$tmp
  fi
  start=$(date +%s.%N)
  "$tcf" render "$scene" -o "$out/$name"
  printf '%-24s %6.2f s\n' "$name" "$(echo "$(date +%s.%N) - $start" | bc)"
done
