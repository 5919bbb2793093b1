#!/usr/bin/env bash
# The global mode's two integrators side by side (issue #13): path.rs (one path
# at a time) and the wavefront (src/wavefront.rs) at each SIMD width this CPU
# has, on the issue's two benchmark scenes. Run it on a quiet machine.
#
#   bash benches/wavefront.sh [REPEATS]        (default 3)
#
# Prints one line per run: scene, integrator, width, and illum's own summary
# (wall time, rays, Mrays/s). ILLUM_INTEGRATOR=path|wavefront picks the
# integrator, ILLUM_SIMD=scalar|avx2|avx512 caps the width (src/cpu.rs: the
# wavefront's lanes, and for both integrators the BVH's AVX2 traversal), so each
# width runs both.
# The images are the same bit for bit in every run of a scene (tests/global_mode.rs).
#
# Instruction counts instead of time (load-independent; valgrind has no AVX-512,
# so under it the widest width is AVX2):
#   for i in path wavefront; do ILLUM_INTEGRATOR=$i valgrind --tool=callgrind \
#     --callgrind-out-file=/tmp/cg.$i ./target/release/illum render scenes/cornell.toml \
#     --mode global --width 64 --height 64 --spp 16 --threads 1 -o /tmp/$i.exr; done
set -euo pipefail
cd "$(dirname "$0")/.."
repeats=${1:-3}
cargo build --release --quiet --bin illum
lscpu | grep -E "Model name|Flags" | sed 's/\(Flags:\).*\(avx512f\).*/\1 … \2 …/' | head -2
out=$(mktemp -d)
widths=(scalar avx2 avx512)
run() { # scene label flags...
    local scene=$1 label=$2
    shift 2
    for ((r = 0; r < repeats; r++)); do
        for w in "${widths[@]}"; do
            for i in path wavefront; do
                line=$(ILLUM_INTEGRATOR=$i ILLUM_SIMD=$w ./target/release/illum render "$scene" --mode global "$@" -o "$out/$i.exr" 2>&1 | tail -1)
                echo "$label $i $w $line"
            done
            cmp -s "$out/path.exr" "$out/wavefront.exr" || echo "  (the images differ!)"
        done
    done
}
run scenes/cornell.toml cornell-256-64spp --width 256 --height 256 --spp 64 --max-depth 8
run scenes/kitchen.toml kitchen-320x180-64spp --width 320 --height 180 --spp 64 --max-depth 8
rm -rf "$out"
