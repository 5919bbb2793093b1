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
#
#   MEASURE=instructions bash benches/parts_cost.sh   # PER_SPP=4 ILLUM=target/release/illum
#
# The same accounting in instructions (valgrind --tool=callgrind: user-space
# instructions, load-independent, so figures of a loaded machine hold; the
# kernel's work, page faults and the file's writing, is not in them: peak RSS
# is shown beside them, from /usr/bin/time). Per mode, each process --threads 1:
#   P1: a 1-sample part (--samples 0..1 of SPP); R1, Rk: one process of 1 and
#   PER_SPP spp to EXR; s = (Rk - R1) / (PER_SPP - 1), the instructions of one
#   spp; M: the merge of PARTS 1-sample parts (--spp PARTS --part K/PARTS: a
#   merge's work is its files', not their samples').
# What a part costs besides its samples is P1 - s; a one-process render of SPP
# spp is R1 + (SPP - 1) s, of which R1 - s is fixed; so PARTS parts and their
# merge cost PARTS (P1 - s) + M - (R1 - s) more than the one process. ILLUM
# names the binary (to count another build's); the default builds this one.
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${SIZE:-256}
SPP=${SPP:-1024}
PARTS=${PARTS:-64}
MODES=${MODES:-global local}
RAY=${RAY:-1}
MEASURE=${MEASURE:-cpu}
PER_SPP=${PER_SPP:-4}
if [ -n "${ILLUM:-}" ]; then
    illum=$(realpath "$ILLUM")
else
    cargo build --release --quiet --bin illum
    illum=$PWD/target/release/illum
fi
scene=scenes/cornell.toml
out=out/parts_cost
rm -rf "$out" && mkdir -p "$out"

# instructions NAME COMMAND...: runs it under callgrind, prints "NAME: I
# instructions, peak RSS R MiB" and sets $ir.
instructions() {
    local name=$1
    shift
    local cg=$out/callgrind.out rss=$out/rss
    /usr/bin/time -f %M -o "$rss" valgrind --tool=callgrind --callgrind-out-file="$cg" "$@" >/dev/null 2>&1
    ir=$(awk '/^(summary|totals):/ {print $2; exit}' "$cg")
    # Peak RSS under valgrind is the tool's, not the program's: measure it alone.
    /usr/bin/time -f %M -o "$rss" "$@" >/dev/null 2>&1
    python3 -c "print(f'{\"$name:\":<44} {$ir:>15,} instructions   peak RSS {$(cat "$rss") / 1024:6.1f} MiB')"
}
if [ "$MEASURE" = instructions ]; then
    common=(--width "$SIZE" --height "$SIZE" --threads 1)
    echo "scenes/cornell.toml, ${SIZE}², $SPP spp, $PARTS parts; callgrind instruction counts; $illum"
    for mode in $MODES; do
        echo "== $mode"
        instructions "P1, a 1-sample part" "$illum" render "$scene" --mode "$mode" "${common[@]}" \
            --spp "$SPP" --samples 0..1 -o "$out/$mode-1.npz"
        p1=$ir
        instructions "R1, one process of 1 spp" "$illum" render "$scene" --mode "$mode" "${common[@]}" \
            --spp 1 -o "$out/$mode-1.exr"
        r1=$ir
        instructions "Rk, one process of $PER_SPP spp" "$illum" render "$scene" --mode "$mode" \
            "${common[@]}" --spp "$PER_SPP" -o "$out/$mode-$PER_SPP.exr"
        rk=$ir
        dir=$out/$mode-merge
        mkdir -p "$dir"
        seq 1 "$PARTS" | xargs -P 2 -I K "$illum" render "$scene" --mode "$mode" "${common[@]}" \
            --spp "$PARTS" --part K/"$PARTS" -o "$dir/K.npz" >/dev/null 2>&1
        instructions "M, merge of $PARTS parts" "$illum" merge "$dir"/*.npz -o "$dir/merged.exr"
        m=$ir
        python3 - "$p1" "$r1" "$rk" "$m" "$PER_SPP" "$SPP" "$PARTS" <<'PY'
import sys
p1, r1, rk, m, k, spp, parts = map(int, sys.argv[1:])
s = (rk - r1) / (k - 1)
one = r1 + (spp - 1) * s
part = p1 - s
extra = parts * part + m - (r1 - s)
print(f"  one spp s = {s:,.0f}; one process of {spp} spp = R1 + {spp - 1} s = {one:,.0f}")
print(f"  a part besides its samples P1 - s = {part:,.0f} (the one process's fixed R1 - s = {r1 - s:,.0f})")
print(f"  {parts} parts and the merge cost {parts} x {part:,.0f} + {m:,.0f} - {r1 - s:,.0f} = "
      f"{extra:,.0f} more: {100 * extra / one:+.2f} % of the one process")
PY
    done
    exit 0
fi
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
