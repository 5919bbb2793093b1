#!/usr/bin/env bash
# What the renderer spends beyond casting its rays (issue #5: at most 25 %).
#
#   bash benches/overhead.sh [SCENE] [MODE] [extra illum render flags]
#   (default: scenes/kitchen.toml local --width 480 --height 270)
#
# Counts instructions with valgrind's callgrind (repeatable whatever the
# machine's load; one thread) over the render loop (`render_with`), and the
# part of them inside the ray-casting core (`Bvh::closest_hit`, `Bvh::occluded`,
# with everything they call or inline). Prints the share of each and the
# overhead = (render − ray casting) / ray casting. Instructions are not
# seconds: traversal misses the cache more than shading does, so its share of
# the time is, if anything, larger than its share of the instructions.
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-scenes/kitchen.toml}
mode=${2:-local}
shift $(( $# > 2 ? 2 : $# )) || true
extra=("$@")
[ ${#extra[@]} -eq 0 ] && extra=(--width 480 --height 270)
command -v valgrind >/dev/null || { echo "needs valgrind (apt-get install valgrind)"; exit 1; }
cargo build --release --quiet --bin illum
out=$(mktemp -d)
# Three runs of the same (deterministic) render: one collecting the render
# loop, one each collecting only inside a ray-casting entry point (callees and
# inlined code included, whatever file they come from; callgrind honours one
# --toggle-collect pattern at a time).
instructions() {
    valgrind --tool=callgrind --callgrind-out-file="$out/cg" "$@" \
        ./target/release/illum render "$scene" --mode "$mode" "${extra[@]}" --threads 1 -o "$out/image.exr" \
        >/dev/null 2>"$out/log"
    grep -E '^(summary|totals):' "$out/cg" | head -1 | awk '{print $2}'
}
total=$(instructions --toggle-collect='*render_with*')
closest=$(instructions --toggle-collect='*Bvh*closest_hit*')
occluded=$(instructions --toggle-collect='*Bvh*occluded*')
python3 - "$total" "$closest" "$occluded" <<'PY'
import sys
total, closest, occluded = (int(a) for a in sys.argv[1:])
cast = closest + occluded
print(f"closest hits  {closest:>15,} instructions")
print(f"shadow rays   {occluded:>15,} instructions")
print(f"render loop   {total:>15,} instructions")
print(f"ray casting   {cast:>15,} ({100 * cast / total:.1f} %)")
print(f"the rest      {total - cast:>15,} ({100 * (total - cast) / total:.1f} %)")
print(f"overhead over ray casting: {100 * (total - cast) / cast:.1f} % (target: at most 25 %)")
PY
rm -rf "$out"
