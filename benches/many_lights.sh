#!/usr/bin/env bash
# How the global mode's time grows with the number of lights, and the error
# each light-selection strategy reaches in equal time (issue #13).
#
#   bash benches/many_lights.sh [OUT]                      (default out/many_lights)
#   COUNTS="1 4 16 64 256" SPP=16 WIDTH=160 HEIGHT=120 STRATEGIES="all uniform power bvh" \
#     SWEEP_SPP=1,2,4,...,16 REFERENCE_SPP=2048 SWEEP_LIGHTS=64 bash benches/many_lights.sh
#
# The strategies are ILLUM_LIGHT_SAMPLER's (src/light_sampler.rs): `all` is
# the estimator illum had before light selection (a shadow ray to every light
# at every vertex, a benchmark switch only), `uniform` Mitsuba 3's one light
# chosen uniformly, `power` pbrt-v4's choice in proportion to
# power, `bvh` (the default) pbrt-v4's BVH light sampler.
#
# 1. Scaling: the scene of benches/many_lights_scene.sh with each of COUNTS
#    lights (written to a temporary folder; the lights' total intensity is
#    the same for every count), rendered in the global mode at SPP, one line
#    per count and strategy: seconds, rays, rays per sample.
# 2. Equal error: for the SWEEP_LIGHTS-light scene (and scenes/cornell.toml,
#    scenes/kitchen.toml at 160×90 unless SCENES says otherwise), a
#    converged reference (REFERENCE_SPP, the default strategy), then
#    `illum sweep` of each strategy against it (independent sampler,
#    max_depth 8); for each strategy and spp: seconds, RMSE and the
#    efficiency MSE × seconds (a Monte Carlo estimator's MSE falls as
#    1/time, so MSE × seconds is the time it needs to reach MSE 1: lower is
#    better; the ratio to the default's is the time it needs to reach the
#    default's error), and MSE × rays, the same with the rays cast as the
#    cost (what a loaded machine can still measure).
# Timings need a quiet machine: run nothing else meanwhile.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/many_lights}
counts=${COUNTS:-1 4 16 64 256}
spp=${SPP:-16}
width=${WIDTH:-160}
height=${HEIGHT:-120}
strategies=${STRATEGIES:-all uniform power bvh}
sweep_spp=${SWEEP_SPP:-1,2,4,...,16}
reference_spp=${REFERENCE_SPP:-2048}
sweep_lights=${SWEEP_LIGHTS:-64}
mkdir -p "$out"
cargo build --release --quiet --bin illum
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# A copy, so that a rebuild meanwhile does not change the binary under the run.
cp target/release/illum "$tmp/illum"
illum=$tmp/illum

echo "== 1. time against the number of lights ($width×$height, $spp spp, max_depth 8, global mode)"
printf '%-7s %-8s %9s %12s %15s\n' lights strategy seconds rays rays/sample
for n in $counts; do
    bash benches/many_lights_scene.sh "$n" "$width" "$height" "$spp" > "$tmp/lights_$n.toml"
    for s in $strategies; do
        line=$(ILLUM_LIGHT_SAMPLER=$s "$illum" render "$tmp/lights_$n.toml" --mode global \
            -o "$tmp/render.exr" 2>&1 | tail -n 1)
        # "1.234 s, 567 rays, 8.9 Mrays/s -> PATH"
        seconds=${line%% s,*}
        rays=${line#*s, }
        rays=${rays%% rays*}
        awk -v n="$n" -v s="$s" -v t="$seconds" -v r="$rays" -v px=$((width * height * spp)) \
            'BEGIN { printf "%-7d %-8s %9.3f %12d %15.2f\n", n, s, t, r, r / px }'
    done
done | tee "$out/scaling.txt"

echo "== 2. error at equal time (independent sampler, max_depth 8; reference $reference_spp spp)"
bash benches/many_lights_scene.sh "$sweep_lights" "$width" "$height" 16 > "$tmp/many_lights.toml"
scenes=${SCENES:-$tmp/many_lights.toml scenes/cornell.toml scenes/kitchen.toml}
for scene in $scenes; do
    name=$(basename "$scene" .toml)
    size=(--width "$width" --height "$height")
    # The kitchen at 16:9.
    [ "$name" = kitchen ] && size=(--width "$width" --height $((width * 9 / 16)))
    "$illum" sweep "$scene" -o "$out/$name/reference" --modes global --max-depth 1 --spp 1 \
        --reference-spp "$reference_spp" --reference-depth 8 "${size[@]}" > /dev/null
    # (The sweep refuses a reference whose noise is over a third of the
    # smallest error: `all` at 16 spp is the smallest; raise REFERENCE_SPP
    # or lower SWEEP_SPP if it says so.)
    refused=
    for s in $strategies; do
        ILLUM_LIGHT_SAMPLER=$s "$illum" sweep "$scene" -o "$out/$name/$s" --modes global --max-depth 8 \
            --sampler independent --spp "$sweep_spp" --reference "$out/$name/reference/reference.exr" \
            "${size[@]}" > /dev/null || refused=yes
    done
    if [ -n "$refused" ]; then
        echo "-- $name: a sweep was refused (see its message above); skipped"
        continue
    fi
    python3 - "$out/$name" "$name" $strategies <<'PY'
import csv, sys
root, name, strategies = sys.argv[1], sys.argv[2], sys.argv[3:]
rows = {s: list(csv.DictReader(open(f"{root}/{s}/sweep.csv"))) for s in strategies}
default = "bvh" if "bvh" in rows else strategies[-1]
print(f"-- {name}: per strategy seconds, RMSE, MSE × seconds and MSE × rays, each efficiency")
print(f"   also as a ratio to {default}'s (lower is better)")
print(f"{'strategy':>8} {'spp':>5} {'seconds':>9} {'RMSE':>11} {'MSE·s':>11} {'ratio':>6} {'MSE·rays':>11} {'ratio':>6}")
for s in strategies:
    for r, base in zip(rows[s], rows[default]):
        t, e, n = float(r["seconds"]), float(r["rmse"]), float(r["rays"])
        t0, e0, n0 = float(base["seconds"]), float(base["rmse"]), float(base["rays"])
        print(f"{s:>8} {r['spp']:>5} {t:>9.3f} {e:>11.4e} {e * e * t:>11.4e} {e * e * t / (e0 * e0 * t0):>6.2f}"
              f" {e * e * n:>11.4e} {e * e * n / (e0 * e0 * n0):>6.2f}")
PY
done | tee "$out/equal_error.txt"
