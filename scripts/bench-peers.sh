#!/usr/bin/env bash
# The peers side by side in one run, as ratios:
#   1. the TCF's weights and 16 attributes: tcf (`cargo bench --bench tcf_eval -- pairs`)
#      against the same formulas in vectorised numpy (scripts/peers/tcf_numpy.py), with the
#      share of the compiled-loop limit that tcf reaches (`peak/fma` of the same bench:
#      independent fused multiply-adds on every core, as fast as this processor runs them);
#   2. the fit: tcf's Levenberg–Marquardt against scipy.optimize.least_squares on the very
#      same residuals (scripts/bench-fit-scipy.sh);
#   3. ray casting: tcf against Mitsuba 3 (scripts/bench-mitsuba.sh).
# Installs numpy, scipy and Mitsuba in a virtual environment (target/peers-venv); Mitsuba's
# LLVM variant needs Debian's libllvm19. Run it on an otherwise idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/peers-venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -c "import numpy, scipy, mitsuba" 2>/dev/null ||
  "$venv/bin/pip" install --quiet numpy scipy mitsuba
mkdir -p target/peers

echo "== 1. TCF evaluation (weights + 16 attributes, f64, 1e6 points, both cores)"
cargo bench --bench tcf_eval -- 'pairs|peak' 2>/dev/null > target/peers/tcf_eval.txt
"$venv/bin/python" scripts/peers/tcf_numpy.py > target/peers/tcf_numpy.txt
python3 - target/peers/tcf_eval.txt target/peers/tcf_numpy.txt <<'PY'
import re, sys
units = {"Kelem/s": 1e3, "Melem/s": 1e6, "Gelem/s": 1e9}
ours, name, limit = {}, None, None
for line in open(sys.argv[1]):
    m = re.match(r"^pairs/(k[\d.]+)/(\d+)", line)
    if m:
        name = (m.group(1), int(m.group(2)))
    if line.startswith("peak/fma"):
        name = "peak"
    m = re.search(r"thrpt:\s+\[\S+ \S+ (\S+) (\S+)", line)
    if m and name == "peak":
        limit, name = float(m.group(1)) * units[m.group(2)], None
    elif m and name and name not in ours:
        ours[name] = float(m.group(1)) * units[m.group(2)]
theirs = {}
for line in open(sys.argv[2]):
    _, order, n, rate = line.split()
    theirs[(order, int(n))] = float(rate)
# FLOPs per pair as the formulas are written: |p − c|² / r² (9), (d²)^k and 1/(1 + ·) (3;
# the other orders' square roots or exp(k ln d²) counted the same), the sum and the
# normalisation (2), 16 attributes times a multiply-add (32).
flops_per_pair = 46
mhz = max(float(l.split(":")[1]) for l in open("/proc/cpuinfo") if l.startswith("cpu MHz"))
cores = sum(1 for l in open("/proc/cpuinfo") if l.startswith("processor"))
flags = next(l for l in open("/proc/cpuinfo") if l.startswith("flags")).split()
# f64 FLOPs per cycle and core: two FMA pipes of 256 bits (Zen 4, and AVX2 cores generally)
# or of 512 bits (AVX-512 Intel server cores) would double it; counted as 2 × 4 lanes × 2.
per_cycle = 16 if "avx2" in flags and "fma" in flags else 4
nominal = cores * per_cycle * mhz * 1e6
print(f"nominal peak: {cores} cores × {per_cycle} f64 FLOPs/cycle × {mhz:.0f} MHz = {nominal / 1e9:.1f} GFLOP/s"
      f" (the clock may run above the nominal one)")
print(f"compiled-loop limit (peak/fma, measured): {limit / 1e9:.1f} GFLOP/s; {flops_per_pair} FLOPs per pair")
peak = limit
print(f"{'order':>6} {'N':>5} {'tcf pairs/s':>13} {'numpy pairs/s':>14} {'ratio':>7} {'tcf GFLOP/s':>12} {'of limit':>8}")
for key in sorted(ours):
    if key in theirs:
        gflops = ours[key] * flops_per_pair / 1e9
        print(f"{key[0]:>6} {key[1]:>5} {ours[key]:13.4g} {theirs[key]:14.4g} {ours[key] / theirs[key]:6.1f}× "
              f"{gflops:12.1f} {100 * gflops * 1e9 / peak:7.0f} %")
PY

echo
echo "== 2. The fit against scipy.optimize.least_squares"
scripts/bench-fit-scipy.sh

echo
echo "== 3. Ray casting against Mitsuba 3"
scripts/bench-mitsuba.sh
