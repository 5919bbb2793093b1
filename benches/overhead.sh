#!/usr/bin/env bash
# What the renderer spends beyond casting its rays (issue #5: at most 25 %).
#
#   bash benches/overhead.sh [SCENE] [MODE] [extra illum render flags]
#   (default: scenes/kitchen.toml local --width 480 --height 270)
#
# Counts instructions with valgrind's callgrind (repeatable whatever the
# machine's load; one thread) over the render loop (`render_with`), and the
# part of them inside the ray-casting core (`Bvh::closest_hit`, `Bvh::occluded`,
# with everything inlined into them). Prints the share of each and the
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
valgrind --tool=callgrind --callgrind-out-file="$out/cg" --toggle-collect='*render_with*' \
    ./target/release/illum render "$scene" --mode "$mode" "${extra[@]}" --threads 1 -o "$out/image.exr" \
    >/dev/null 2>"$out/log"
callgrind_annotate --inclusive=yes "$out/cg" 2>/dev/null | python3 -c '
import re, sys
total = None; cast = 0
for line in sys.stdin:
    if "annotated source" in line:
        break  # the summary table ends here
    m = re.match(r"\s*([\d,]+) \(\s*[\d.]+%\)\s+(\S+)", line)
    if not m:
        continue
    n, where = int(m.group(1).replace(",", "")), m.group(2)
    if where == "PROGRAM" and total is None:
        total = n
    # Rows name file:function with their inclusive cost (callees included).
    if re.search(r":illum::bvh::Bvh::(closest_hit|occluded)$", where):
        cast += n
print(f"render loop   {total:>15,} instructions")
print(f"ray casting   {cast:>15,} ({100 * cast / total:.1f} %)")
print(f"the rest      {total - cast:>15,} ({100 * (total - cast) / total:.1f} %)")
print(f"overhead over ray casting: {100 * (total - cast) / cast:.0f} % (target: at most 25 %)")
'
rm -rf "$out"
