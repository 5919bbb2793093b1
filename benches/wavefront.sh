#!/usr/bin/env bash
# The global mode's wavefront path tracer (src/wavefront.rs, issue #13) at each
# SIMD width this CPU has and at a few batch sizes, on the issue's two benchmark
# scenes. Run it on a quiet machine.
#
#   bash benches/wavefront.sh [REPEATS]        (default 3)
#
# Prints one line per run: scene, width, batch size (paths), and illum's own
# summary (wall time, rays, Mrays/s). ILLUM_SIMD=scalar|avx2|avx512 caps the
# width (src/cpu.rs: the wavefront's lanes and the BVH's AVX2 traversal; a width
# the CPU lacks runs as the widest it has below it), ILLUM_BATCH_PATHS the paths
# per batch (default 2048). Neither changes the image: every run of a scene must
# write the same EXR (tests/global_mode.rs), and the script says where one differs.
#
# Instruction counts instead of time (load-independent; valgrind has no AVX-512,
# so under it the widest width is AVX2):
#   valgrind --tool=callgrind --callgrind-out-file=/tmp/cg.wavefront \
#     ./target/release/illum render scenes/cornell.toml --mode global \
#     --width 64 --height 64 --spp 16 --threads 1 -o /tmp/wavefront.exr
#   callgrind_annotate --inclusive=yes /tmp/cg.wavefront | grep -E 'render_global|stages::'
set -euo pipefail
cd "$(dirname "$0")/.."
repeats=${1:-3}
cargo build --release --quiet --bin illum
lscpu | grep -E "Model name|Flags" | sed 's/\(Flags:\).*\(avx512f\).*/\1 … \2 …/' | head -2
out=$(mktemp -d)
widths=(scalar avx2 avx512)
batches=(256 2048 8192)
run() { # scene label flags...
    local scene=$1 label=$2
    shift 2
    rm -f "$out/first.exr"
    for ((r = 0; r < repeats; r++)); do
        for w in "${widths[@]}"; do
            for b in "${batches[@]}"; do
                line=$(ILLUM_SIMD=$w ILLUM_BATCH_PATHS=$b ./target/release/illum render "$scene" \
                    --mode global "$@" -o "$out/run.exr" 2>&1 | tail -1)
                echo "$label $w $b $line"
                if [[ -e $out/first.exr ]]; then
                    cmp -s "$out/first.exr" "$out/run.exr" || echo "  (the image differs from the first run's!)"
                else
                    cp "$out/run.exr" "$out/first.exr"
                fi
            done
        done
    done
}
run scenes/cornell.toml cornell-256-64spp --width 256 --height 256 --spp 64 --max-depth 8
run scenes/kitchen.toml kitchen-320x180-64spp --width 320 --height 180 --spp 64 --max-depth 8
rm -rf "$out"
