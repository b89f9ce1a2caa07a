#!/usr/bin/env bash
# Ray casting side by side with Mitsuba 3 in one run: installs Mitsuba in a virtual
# environment (target/peers-venv), casts the same 1024² primary rays into the same
# million-triangle mesh with both, and prints the ratio.
# Mitsuba's LLVM variant needs an LLVM newer than Debian's default 15: libllvm19 (apt).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/peers-venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet mitsuba numpy
fi
llvm=$(ls /usr/lib/x86_64-linux-gnu/libLLVM-19.so* /usr/lib/llvm-19/lib/libLLVM*.so* 2>/dev/null | head -1 || true)
if [ -z "$llvm" ]; then
  echo "libllvm19 is needed: apt-get install libllvm19" >&2
  exit 1
fi
ours=$(cargo bench --bench ray_cast -- primary/packets 2>/dev/null | awk '/thrpt:/ {print $4, $5; exit}')
theirs=$(DRJIT_LIBLLVM_PATH="$llvm" "$venv/bin/python" scripts/peers/mitsuba_rays.py | awk '{print $2}')
python3 - "$ours" "$theirs" <<'PY'
import sys
value, unit = sys.argv[1].split()
ours = float(value) * {"Kelem/s": 1e3, "Melem/s": 1e6, "Gelem/s": 1e9}[unit]
theirs = float(sys.argv[2])
print(f"tcf      {ours / 1e6:7.2f} M primary rays/s")
print(f"Mitsuba  {theirs / 1e6:7.2f} M primary rays/s")
print(f"ratio    {ours / theirs:7.2f} (goal: at least 0.33)")
PY
