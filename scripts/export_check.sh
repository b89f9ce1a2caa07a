#!/usr/bin/env bash
# Checks `tcf export` the way its users' tools will read it: the .glb through the Khronos
# glTF validator (npm's gltf-validator) and opened in a browser viewer (Google's
# <model-viewer>, from npm) in headless Chromium, screenshotted.
#
#   scripts/export_check.sh [DATASET [CONTROLS]] [--texture-size N] [--screenshot OUT.png]
#
# Default: the bundled drum (data/examples/drum-marble), fitted first. Needs Node.js with
# npm and Debian's chromium package (apt-get install chromium) for the screenshot. The
# npm packages go to a temporary folder, never into the repository. Exits 1 when the
# validator reports an error. Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
screenshot=""
texture=()
args=()
while [ $# -gt 0 ]; do
    case "$1" in
        --screenshot) screenshot=$(realpath -m "$2"); shift 2 ;;
        --texture-size) texture=(--texture-size "$2"); shift 2 ;;
        *) args+=("$1"); shift ;;
    esac
done
dataset=${args[0]:-data/examples/drum-marble}
work=$(mktemp -d)
trap 'kill "${server:-0}" 2>/dev/null || true; rm -rf "$work"' EXIT
cargo build --release --quiet
if [ ${#args[@]} -ge 2 ]; then
    controls=${args[1]}
else
    target/release/tcf fit "$dataset" -o "$work/fit" --quiet
    controls=$work/fit/controls.json
fi
target/release/tcf export --controls "$controls" "$dataset" -o "$work/export" "${texture[@]}"
ls -l "$work/export"
(cd "$work" && npm install --silent --no-audit --no-fund gltf-validator @google/model-viewer > /dev/null)
cat > "$work/validate.js" <<'JS'
const validator = require('gltf-validator');
const bytes = new Uint8Array(require('fs').readFileSync(process.argv[2]));
validator.validateBytes(bytes).then((report) => {
  const i = report.issues;
  console.log(`gltf-validator ${report.validatorVersion}: ${i.numErrors} errors, ${i.numWarnings} warnings, ` +
    `${i.numInfos} infos, ${i.numHints} hints`);
  for (const m of i.messages) console.log(`  ${m.severity} ${m.code} ${m.pointer || ''}: ${m.message}`);
  process.exit(i.numErrors > 0 ? 1 : 0);
});
JS
(cd "$work" && node validate.js export/textured.glb)
if [ -n "$screenshot" ]; then
    browser=$(command -v chromium || command -v chromium-browser || true)
    if [ -z "$browser" ]; then
        echo "$0: chromium not found (apt-get install chromium)" >&2
        exit 1
    fi
    cp "$work/node_modules/@google/model-viewer/dist/model-viewer-umd.min.js" "$work/export/"
    cat > "$work/export/index.html" <<'HTML'
<!doctype html><html><head><meta charset="utf-8"><title>tcf export</title>
<script src="model-viewer-umd.min.js"></script></head>
<body style="margin:0;background:#f4f4f4">
<model-viewer src="textured.glb" camera-controls camera-orbit="-35deg 62deg auto" environment-image="neutral" exposure="1.1"
  interaction-prompt="none" style="width:100vw;height:100vh"></model-viewer>
</body></html>
HTML
    port=$((20000 + RANDOM % 20000))
    (cd "$work/export" && python3 -m http.server "$port" --bind 127.0.0.1 > /dev/null 2>&1) &
    server=$!
    sleep 1
    profile=$(mktemp -d)
    "$browser" --headless --no-sandbox --disable-quic --no-first-run \
        --disable-background-networking --disable-component-update --disable-sync \
        --enable-unsafe-swiftshader --use-angle=swiftshader \
        --user-data-dir="$profile" --hide-scrollbars --window-size=1000,800 \
        --virtual-time-budget=20000 --screenshot="$screenshot" \
        "http://127.0.0.1:$port/index.html" 2>/dev/null
    rm -rf "$profile"
    echo "wrote $screenshot"
fi
