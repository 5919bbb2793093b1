#!/usr/bin/env bash
# The speed-against-error chart of README.md ("Speed against error"): illum's
# sweep of a scene with Mitsuba 3's curve on the same axes, all in one run on
# one machine.
#
#   bash benches/sweep.sh [SCENE] [OUT]        (default scenes/cornell.toml, out/sweep)
#   SPP=1,2,4,...,256 DEPTHS=2,3,8 REFERENCE_SPP=1024 bash benches/sweep.sh
#
# 1. illum sweep renders the reference (global, no depth limit) and the curves;
# 2. tests/mitsuba/sweep_mitsuba.py renders the scene in Mitsuba (llvm_ad_rgb
#    after its JIT warm-up) at the same spp and max_depth, against that reference;
# 3. illum sweep again, against the same reference, with Mitsuba's curve:
#    OUT/sweep.png, sweep.csv, sweep.json, mitsuba.csv.
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-scenes/cornell.toml}
out=${2:-out/sweep}
spp=${SPP:-1,2,4,...,256}
depths=${DEPTHS:-2,3,8}
mitsuba_depth=${depths##*,}
source tests/mitsuba/setup.sh
cargo build --release --quiet --bin illum --example mitsuba_compare
illum=./target/release/illum
"$illum" sweep "$scene" -o "$out" --spp "$spp" --max-depth "$depths" --reference-spp "${REFERENCE_SPP:-1024}"
python3 tests/mitsuba/sweep_mitsuba.py "$scene" --reference "$out/reference.exr" -o "$out/mitsuba.csv" \
    --spp "$spp" --max-depth "$mitsuba_depth" --illum-json "$out/sweep.json" --no-build
"$illum" sweep "$scene" -o "$out" --spp "$spp" --max-depth "$depths" --reference "$out/reference.exr" \
    --mitsuba-csv "$out/mitsuba.csv"
