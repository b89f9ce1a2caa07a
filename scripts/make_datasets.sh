#!/usr/bin/env bash
# Writes the scene folders (scripts/make_scenes.py), then the bundled example dataset
# data/examples/drum-marble/ (tcf simulate of data/scenes/drum-marble, seed 1) and its
# figure docs/figures/drum-marble-annotated.svg. With --all, also simulates every scene of
# data/scenes/ into target/datasets/<scene>/; the real-scan scene links its mesh from
# ../shared/data/real (its licence allows no copy here) and is skipped where that is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
tcf=target/release/tcf
python3 scripts/make_scenes.py
rm -rf data/examples/drum-marble
"$tcf" simulate data/scenes/drum-marble -o data/examples/drum-marble --seed 1
mkdir -p docs/figures
python3 scripts/overlay_svg.py data/examples/drum-marble drum_01.jpg docs/figures/drum-marble-annotated.svg
du -sh data/examples/drum-marble
if [ "${1:-}" = "--all" ]; then
  for scene in data/scenes/*/; do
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
    "$tcf" simulate "$scene" -o "target/datasets/$name" --seed 1
    printf '%-20s %6.2f s\n' "$name" "$(echo "$(date +%s.%N) - $start" | bc)"
  done
fi
