#!/usr/bin/env bash
# The cost of splitting, repeated to see past a noisy machine (issue 16):
#
#   bash benches/parts_cost_repeat.sh [BIN...]     # MODE=local REPEATS=3 SPP=1024 PARTS=64
#
# For each repeat and each binary in turn (default: this build's), on
# scenes/cornell.toml at its 256², every process --threads 1, CPU = user + sys
# (bash's `time`): one process of SPP spp, PARTS parts one after another
# (`--part K/PARTS`), their merge, and the one process again; prints the parts
# and merge's CPU against the mean of the two one-process runs, and whether
# the merged EXR is the one-process EXR byte for byte. The binaries alternate
# run by run, so that a drift of the machine's speed falls on all of them;
# quote medians. benches/parts_cost.sh measures one run with the workers' wall
# time and the fixed cost of a part.
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${MODE:-local}
REPEATS=${REPEATS:-3}
SPP=${SPP:-1024}
PARTS=${PARTS:-64}
if [ $# -eq 0 ]; then
    cargo build --release --quiet --bin illum
    set -- "$PWD/target/release/illum"
fi
scene=scenes/cornell.toml
out=out/parts_cost_repeat
TIMEFORMAT='%U %S'
cpu() {
    local t
    t=$( { time "$@" >/dev/null 2>&1; } 2>&1 | tail -1)
    python3 -c "print(round(sum(map(float, '$t'.split())), 2))"
}
common=(--mode "$MODE" --threads 1 --spp "$SPP")
echo "$scene, $MODE, 256², $SPP spp, $PARTS parts; $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs"
for r in $(seq "$REPEATS"); do
    for bin in "$@"; do
        rm -rf "$out" && mkdir -p "$out"
        a=$(cpu "$bin" render "$scene" "${common[@]}" -o "$out/one.exr")
        p=$(cpu bash -c "for k in \$(seq 1 $PARTS); do '$bin' render '$scene' ${common[*]} --part \$k/$PARTS -o '$out/'\$k.npz; done")
        parts=()
        for k in $(seq 1 "$PARTS"); do parts+=("$out/$k.npz"); done
        m=$(cpu "$bin" merge "${parts[@]}" -o "$out/merged.exr")
        b=$(cpu "$bin" render "$scene" "${common[@]}" -o "$out/one2.exr")
        same=$(cmp -s "$out/one.exr" "$out/merged.exr" && echo yes || echo NO)
        python3 -c "one = ($a + $b) / 2; print(f'run $r, $bin: one process $a / $b s, parts $p s, merge $m s: {100 * (($p + $m) / one - 1):+.2f} %; merged = one: $same')"
    done
done
