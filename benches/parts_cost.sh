#!/usr/bin/env bash
# The cost of splitting a render into parts (issue 16: at most 5 % more CPU).
#
#   bash benches/parts_cost.sh            # SIZE=256 SPP=1024 PARTS=64 MODES="global local" RAY=1
#
# For each mode, scenes/cornell.toml at SIZE² (the scene's own 256²) and SPP spp:
# - one process (`illum render`, --threads 1): CPU seconds (user + sys) and wall;
# - PARTS parts (`--part K/PARTS`, each its own process, --threads 1) one after
#   another (one worker) and two at a time (two workers, xargs -P 2), then
#   `illum merge`: CPU seconds of all the processes, wall, and the merged EXR
#   against the one-process one (cmp);
# - what a part costs besides its samples (process start, scene, BVH, hashing,
#   the file): the CPU of a 1-sample part less 1/SPP of the one-process CPU,
#   times PARTS;
# - with RAY=1 and illum-ray on PATH (pip install ./python): the same parts on
#   a local Ray cluster of one node and then two (benches/parts_cost_ray.py),
#   wall time and the byte-for-byte check.
# CPU seconds come from bash's `time` (the children's rusage). Run it on a quiet
# machine: figures taken while other work runs are loose.
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${SIZE:-256}
SPP=${SPP:-1024}
PARTS=${PARTS:-64}
MODES=${MODES:-global local}
RAY=${RAY:-1}
cargo build --release --quiet --bin illum
illum=$PWD/target/release/illum
scene=scenes/cornell.toml
out=out/parts_cost
rm -rf "$out" && mkdir -p "$out"
TIMEFORMAT='%R %U %S'
# measure NAME COMMAND...: runs it, prints "NAME: wall W s, CPU C s" and sets $cpu.
measure() {
    local name=$1
    shift
    local t
    t=$( { time "$@" >/dev/null 2>&1; } 2>&1 | tail -1)
    read -r wall user sys <<<"$t"
    cpu=$(python3 -c "print(f'{$user + $sys:.2f}')")
    printf '%-44s wall %7.2f s   CPU %7.2f s\n' "$name:" "$wall" "$cpu"
}
common=(--width "$SIZE" --height "$SIZE" --spp "$SPP" --threads 1)
echo "scenes/cornell.toml, ${SIZE}², $SPP spp, $PARTS parts; $(nproc) CPUs; $(uptime | sed 's/.*load/load/')"
for mode in $MODES; do
    echo "== $mode"
    measure "one process" "$illum" render "$scene" --mode "$mode" "${common[@]}" -o "$out/$mode-one.exr"
    one=$cpu
    for workers in 1 2; do
        dir=$out/$mode-parts-$workers
        mkdir -p "$dir"
        measure "$PARTS parts, $workers worker(s)" bash -c "seq 1 $PARTS | xargs -P $workers -I K \
            '$illum' render '$scene' --mode $mode ${common[*]} --part K/$PARTS -o '$dir/K.npz'"
        parts=$cpu
        measure "  merge" "$illum" merge "$dir"/*.npz -o "$dir/merged.exr"
        total=$(python3 -c "print(f'{$parts + $cpu:.2f}')")
        same=$(cmp -s "$out/$mode-one.exr" "$dir/merged.exr" && echo yes || echo NO)
        echo "  parts + merge CPU $total s: $(python3 -c "print(f'{100 * ($total / $one - 1):+.1f} %')") against one process; merged EXR = one-process EXR: $same"
    done
    measure "a 1-sample part" "$illum" render "$scene" --mode "$mode" "${common[@]}" --samples 0..1 -o "$out/$mode-1.npz"
    python3 -c "f = $cpu - $one / $SPP; print(f'  fixed cost of a part {f:.3f} s CPU; x $PARTS = {f * $PARTS:.2f} s = {100 * f * $PARTS / $one:.1f} % of one process')"
    if [ "$RAY" = 1 ] && command -v illum-ray >/dev/null; then
        python3 benches/parts_cost_ray.py "$illum" "$PWD/$scene" "$out/$mode-one.exr" "$out" "$PARTS" \
            --mode "$mode" --width "$SIZE" --height "$SIZE" --spp "$SPP"
    fi
done
