#!/usr/bin/env bash
# The speed-against-error chart of README.md ("Speed against error"): illum's
# sweep of a scene with Mitsuba 3's curve on the same axes, all in one run on
# one machine.
#
#   bash benches/sweep.sh [SCENE] [OUT]        (default scenes/cornell.toml, out/sweep)
#   SPP=1,2,4,...,256 DEPTHS=3,8 SAMPLERS=independent,sobol REFERENCE_SPP=16384 REFERENCE_DEPTH=-1 bash benches/sweep.sh
#   FLAGS="--width 320 --height 180 --target-error 0.05" ...   (more flags for both illum sweeps)
#
# README's kitchen sweep (about 25 minutes here, 17 of them the reference):
#   SPP=1,2,4,...,64 DEPTHS=2,3,8 REFERENCE_SPP=1024 REFERENCE_DEPTH=8 \
#     FLAGS="--width 320 --height 180 --target-error 0.05" bash benches/sweep.sh scenes/kitchen.toml out/kitchen_sweep
#
# 1. illum sweep renders the reference (global, REFERENCE_DEPTH: default -1, no depth limit);
# 2. tests/mitsuba/sweep_mitsuba.py renders the scene in Mitsuba (llvm_ad_rgb
#    after its JIT warm-up) at the same spp and the last max_depth, against it
#    (RMSE and robust relMSE);
# 3. illum sweep renders its curves against the same reference and draws
#    Mitsuba's beside them: OUT/sweep.png, sweep.csv, sweep.json, mitsuba.csv;
#    then the speed ratio at equal spp is printed.
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-scenes/cornell.toml}
out=${2:-out/sweep}
spp=${SPP:-1,2,4,...,256}
depths=${DEPTHS:-3,8}
samplers=${SAMPLERS:-independent,sobol}
mitsuba_depth=${depths##*,}
read -r -a flags <<< "${FLAGS:-}"
source tests/mitsuba/setup.sh
cargo build --release --quiet --bin illum --example mitsuba_compare
illum=./target/release/illum
# 1. The reference (the one cheap curve beside it is thrown away; without
#    --reference-depth the reference would take that curve's max_depth 1).
#    16384 spp: the sweep refuses a reference whose noise is more than a third
#    of the smallest error; against 1024 spp (noise RMSE 0.0058 on the Cornell
#    box) the Sobol curve's 0.0074 at 256 spp is refused, and about 13 200 spp
#    are needed (scenes/renders/cornell_sweep.json).
"$illum" sweep "$scene" -o "$out" --modes global --max-depth 1 --spp 1 --reference-spp "${REFERENCE_SPP:-16384}" \
    --reference-depth "${REFERENCE_DEPTH:--1}" "${flags[@]}"
# 2. Mitsuba's curve against it.
python3 tests/mitsuba/sweep_mitsuba.py "$scene" --reference "$out/reference.exr" -o "$out/mitsuba.csv" \
    --spp "$spp" --max-depth "$mitsuba_depth" --no-build
# 3. illum's curves against the same reference, with Mitsuba's on the chart.
"$illum" sweep "$scene" -o "$out" --spp "$spp" --max-depth "$depths" --sampler "$samplers" \
    --reference "$out/reference.exr" --mitsuba-csv "$out/mitsuba.csv" "${flags[@]}"
# The README's copy of the default run.
if [ "$scene" = scenes/cornell.toml ] && [ "$out" = out/sweep ]; then
    cp "$out/sweep.png" scenes/renders/cornell_sweep.png
    cp "$out/sweep.csv" scenes/renders/cornell_sweep.csv
    cp "$out/sweep.json" scenes/renders/cornell_sweep.json
    cp "$out/mitsuba.csv" scenes/renders/cornell_sweep_mitsuba.csv
fi
if [ "$scene" = scenes/kitchen.toml ] && [ "$out" = out/kitchen_sweep ]; then
    for f in sweep.png sweep.csv sweep.json; do cp "$out/$f" "scenes/renders/kitchen_$f"; done
    cp "$out/mitsuba.csv" scenes/renders/kitchen_sweep_mitsuba.csv
fi
# Samples per second at equal spp, illum (independent sampler) over Mitsuba.
python3 - "$out" "$mitsuba_depth" <<'PY'
import csv, json, sys
out, depth = sys.argv[1], int(sys.argv[2])
report = json.load(open(f"{out}/sweep.json"))
ours = {p["spp"]: p for p in report["points"]
        if p["mode"] == "global" and p["max_depth"] == depth and p["sampler"] == "independent"}
print(f"global mode at max_depth {depth}: illum (independent) against Mitsuba at equal spp")
print(f"{'spp':>6} {'illum s':>9} {'Mitsuba s':>10} {'speed ratio':>12} {'illum RMSE':>11} {'Mitsuba RMSE':>13}")
for row in csv.DictReader(open(f"{out}/mitsuba.csv")):
    spp = int(row["spp"])
    if spp in ours:
        p, m = ours[spp], float(row["seconds"])
        print(f"{spp:6d} {p['seconds']:9.3f} {m:10.3f} {m / p['seconds']:12.2f} {p['rmse']:11.4e} {float(row['error']):13.4e}")
PY
