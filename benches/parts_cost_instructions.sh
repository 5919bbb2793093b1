#!/usr/bin/env bash
# The cost of splitting in instructions (issue 16), which no phase of a shared
# host changes: callgrind counts of one part of a 64-part split
# (`--part 1/64`), of the one process at 16 and 32 spp (the one process of
# SPP spp is then R16 + (SPP/16 − 1)·(R32 − R16)), and of the merge of the
# 64 parts; prints 64 parts and their merge against the one process.
#
#   bash benches/parts_cost_instructions.sh [BIN]     # MODE=local SPP=1024
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${MODE:-local}
SPP=${SPP:-1024}
command -v valgrind >/dev/null || { echo "needs valgrind (apt-get install valgrind)"; exit 1; }
bin=${1:-}
if [ -z "$bin" ]; then
    cargo build --release --quiet --bin illum
    bin="$PWD/target/release/illum"
fi
scene=scenes/cornell.toml
out=out/parts_cost_instructions
rm -rf "$out" && mkdir -p "$out/parts"
common=(--mode "$MODE" --threads 1)
count() {
    valgrind --tool=callgrind --callgrind-out-file="$out/cg" "$@" >/dev/null 2>&1
    callgrind_annotate "$out/cg" 2>/dev/null | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1}'
}
p=$(count "$bin" render $scene "${common[@]}" --spp "$SPP" --part 1/64 -o "$out/p.npz")
r16=$(count "$bin" render $scene "${common[@]}" --spp 16 -o "$out/r16.exr")
r32=$(count "$bin" render $scene "${common[@]}" --spp 32 -o "$out/r32.exr")
for k in $(seq 1 64); do
    "$bin" render $scene "${common[@]}" --spp "$SPP" --part "$k/64" -o "$out/parts/$k.npz" >/dev/null 2>&1
done
m=$(count "$bin" merge $(for k in $(seq 1 64); do echo "$out/parts/$k.npz"; done) -o "$out/merged.exr")
echo "$scene, $MODE, 256², $SPP spp, 64 parts; $(lscpu | sed -n 's/^Model name: *//p'), family $(lscpu | sed -n 's/^CPU family: *//p') model $(lscpu | sed -n 's/^Model: *//p')"
python3 -c "
p, r16, r32, m, spp = $p, $r16, $r32, $m, $SPP
one = r16 + (spp // 16 - 1) * (r32 - r16)
print(f'a part (1/64): {p/1e6:.1f} M; one process 16 spp {r16/1e6:.1f} M, 32 spp {r32/1e6:.1f} M, so {spp} spp {one/1e9:.3f} G')
print(f'64 parts {64*p/1e9:.3f} G + merge {m/1e6:.1f} M = {(64*p+m)/1e9:.3f} G: {100*((64*p+m)/one-1):+.2f} % instructions')
"
