#!/usr/bin/env bash
# Fuzzes every reader with cargo-fuzz (libFuzzer), each for a bounded time:
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]      # default 600 s each, every target
#
# Targets (fuzz/fuzz_targets/): obj, ply, colmap, colmap_binary, labelme, control_set,
# project, photograph, points. Each starts from the broken files of tests/corpus and, where
# ../shared/data/real is present, the real files there. cargo-fuzz needs nightly
# features; RUSTC_BOOTSTRAP=1 lets the stable toolchain build them. Install it once with
# `cargo install cargo-fuzz`. A crash, or an input taking over 30 s, is saved under
# fuzz/artifacts/<target>/: fix it and keep it as a test beside the reader's own.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-600}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(obj ply colmap colmap_binary labelme control_set project photograph points)
fi
real=../shared/data/real
# seed TARGET MAX_BYTES PATTERN...: copies the files matching PATTERN of at most
# MAX_BYTES into the target's corpus (large seeds slow libFuzzer more than they teach it).
seed() {
    local target=$1 limit=$2
    shift 2
    mkdir -p "fuzz/corpus/$target"
    for pattern in "$@"; do
        for f in $pattern; do
            if [ -f "$f" ] && [ "$(stat -c %s "$f")" -le "$limit" ]; then
                cp "$f" "fuzz/corpus/$target/$(echo "$f" | tr '/' '_')"
            fi
        done
    done
}
seed obj 262144 'tests/corpus/obj/*' "$real/*/*.obj"
seed ply 262144 'tests/corpus/ply/*' "$real/*/*.ply"
seed colmap 65536 'tests/corpus/cameras/*' 'tests/corpus/images/*' "$real/*/sparse/*.txt" "$real/*/sparse/*/*.txt"
# colmap_binary: cameras.bin's length (u32), cameras.bin, then the first three images of
# images.bin, from every real binary model.
mkdir -p fuzz/corpus/colmap_binary
for model in "$real"/*/sparse/0; do
    [ -f "$model/cameras.bin" ] && [ -f "$model/images.bin" ] || continue
    python3 - "$model" "fuzz/corpus/colmap_binary/$(echo "$model" | tr '/' '_')" <<'PY'
import struct, sys
model, out = sys.argv[1], sys.argv[2]
cameras = open(f"{model}/cameras.bin", "rb").read()
images = open(f"{model}/images.bin", "rb").read()
at = 8
for _ in range(min(3, struct.unpack_from("<Q", images)[0])):
    at = images.index(b"\0", at + 68) + 1
    at += 8 + 24 * struct.unpack_from("<Q", images, at)[0]
kept = struct.pack("<Q", min(3, struct.unpack_from("<Q", images)[0])) + images[8:at]
open(out, "wb").write(struct.pack("<I", len(cameras)) + cameras + kept)
PY
done
seed labelme 65536 'tests/corpus/labelme/*' "$real/labelme_examples/*/*.json" "$real/labelme_examples/*/*/*.json"
seed control_set 65536 'tests/corpus/controls/*' 'data/examples/*.json' 'data/scenes/*/controls.json'
seed project 65536 'tests/corpus/project/*' 'data/scenes/*/project.json'
seed photograph 16384 'tests/corpus/photographs/*' 'docs/figures/*.png' "$real/*/*.jpg" "$real/*/images/*"
export RUSTC_BOOTSTRAP=1
for target in "${targets[@]}"; do
    echo "== $target: $seconds s"
    (cd fuzz && cargo fuzz run -O "$target" -- -max_total_time="$seconds" -timeout=30 -rss_limit_mb=4096 \
        -print_final_stats=1 2>&1 | grep -E "^(Done|stat::number_of_executed_units|==[0-9]+==|SUMMARY|artifact_prefix|Test unit written)" || true)
done
if compgen -G "fuzz/artifacts/*/*" > /dev/null; then
    echo "crashes found:"
    ls fuzz/artifacts/*/*
    exit 1
fi
echo "nothing found"
