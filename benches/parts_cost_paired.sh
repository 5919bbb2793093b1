#!/usr/bin/env bash
# The cost of splitting (issue 16), with the machine's drift cancelled: the
# one-process render and the PARTS parts (one after another, then their
# merge) run AT THE SAME TIME, each pinned to its own CPU (taskset), so that
# both see the same phases of a shared host; then again with the CPUs
# swapped. CPU = user + sys of each side (bash's `time`).
#
#   bash benches/parts_cost_paired.sh [BIN]     # MODE=local PAIRS=3 SPP=1024 PARTS=64
#
# Prints each pair's one-process and parts-and-merge CPU seconds and the
# ratio, and whether the merged EXR is the one-process EXR byte for byte;
# quote the median of the ratios. Needs 2 CPUs.
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${MODE:-local}
PAIRS=${PAIRS:-3}
SPP=${SPP:-1024}
PARTS=${PARTS:-64}
bin=${1:-}
if [ -z "$bin" ]; then
    cargo build --release --quiet --bin illum
    bin="$PWD/target/release/illum"
fi
scene=scenes/cornell.toml
out=out/parts_cost_paired
common="--mode $MODE --threads 1 --spp $SPP"
TIMEFORMAT='%U %S'
cpu_of() { python3 -c "import sys; print(round(sum(map(float, open(sys.argv[1]).read().split()[-2:])), 2))" "$1"; }
echo "$scene, $MODE, 256², $SPP spp, $PARTS parts; $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs"
for r in $(seq "$PAIRS"); do
    for placement in "0 1" "1 0"; do
        set -- $placement
        rm -rf "$out" && mkdir -p "$out"
        ( { time taskset -c "$1" "$bin" render $scene $common -o "$out/one.exr" >/dev/null 2>&1; } 2> "$out/one.time" ) &
        one=$!
        ( { time taskset -c "$2" bash -c "for k in \$(seq 1 $PARTS); do '$bin' render $scene $common --part \$k/$PARTS -o '$out/'\$k.npz >/dev/null 2>&1; done; '$bin' merge \$(for k in \$(seq 1 $PARTS); do echo '$out/'\$k.npz; done) -o '$out/merged.exr' >/dev/null 2>&1"; } 2> "$out/parts.time" ) &
        parts=$!
        wait $one $parts
        a=$(cpu_of "$out/one.time"); p=$(cpu_of "$out/parts.time")
        same=$(cmp -s "$out/one.exr" "$out/merged.exr" && echo yes || echo NO)
        python3 -c "print(f'pair $r, one process on CPU $1, parts on CPU $2: one {$a} s, parts and merge {$p} s: {100 * ($p / $a - 1):+.2f} %; merged = one: $same')"
    done
done
