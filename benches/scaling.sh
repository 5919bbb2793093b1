#!/usr/bin/env bash
# How cost grows (issue #5): the same framing of bunny -> dragon_res4 ->
# dragon_res2 -> dragon (3.7k to 871k triangles) at 512x512, and of
# dragon_res2 at 256^2 -> 2048^2; local mode, 1 spp, one point light with
# shadows. Prints time per ray against triangle count and time against pixel
# count, as Markdown tables. Each figure is the median of three renders.
#   bash benches/scaling.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
illum=$PWD/target/release/illum
assets=$PWD/../shared/assets
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# mesh file, transform: each model about 0.2 units across, standing on y = 0.053
scene() {
  cat > "$tmp/scene.toml" <<TOML
[render]
spp = 1
[camera]
eye = [0, 0.13, 0.45]
target = [0, 0.12, 0]
fov = 30
[[objects]]
shape = "mesh"
file = "$assets/$1"
transform = $2
[[objects]]
shape = "rectangle"
transform = { scale = 1, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, 0.053, 0] }
[[lights]]
type = "point"
position = [0.2, 0.5, 0.4]
intensity = [0.3, 0.3, 0.3]
TOML
}

# median of three: "seconds rays"
measure() {
  for _ in 1 2 3; do
    "$illum" render "$tmp/scene.toml" -o "$tmp/out.exr" "$@" 2>/dev/null | awk '{print $1, $3}'
  done | sort -n | sed -n 2p
}

triangles() { "$illum" info "$tmp/scene.toml" 2>/dev/null | awk '/^primitives/ {print $2}'; }

echo "| mesh | triangles | rays | seconds | ns per ray |"
echo "|---|---|---|---|---|"
for m in "bunny.obj|{ scale = 0.017, translate = [0, 0.053, 0] }" \
         "dragon_res4.obj|{ scale = 1 }" "dragon_res2.obj|{ scale = 1 }" "dragon.obj|{ scale = 1 }"; do
  scene "${m%%|*}" "${m#*|}"
  read -r s rays < <(measure --width 512 --height 512)
  echo "| ${m%%|*} | $(triangles) | $rays | $s | $(awk -v s="$s" -v r="$rays" 'BEGIN { printf "%.0f", s / r * 1e9 }') |"
done

echo
echo "| pixels | rays | seconds | ns per pixel |"
echo "|---|---|---|---|"
scene dragon_res2.obj "{ scale = 1 }"
for n in 256 512 1024 2048; do
  read -r s rays < <(measure --width "$n" --height "$n")
  echo "| ${n}² | $rays | $s | $(awk -v s="$s" -v n="$n" 'BEGIN { printf "%.0f", s / (n * n) * 1e9 }') |"
done
