#!/usr/bin/env bash
# Regenerates every picture in scenes/renders/ (the ones README.md shows):
# each scene in the local mode at its own settings, the four shading modes,
# the Cornell box in the global mode, and `illum compare` strips and ladders
# for cornell.toml and lecture.toml, and the kitchen's strip at 320×180,
# 64 spp (about 30 s here).
#   bash scenes/render_all.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
illum=target/release/illum
out=scenes/renders
mkdir -p "$out"

for scene in cornell lecture shininess spot shading attenuation kitchen dragon; do
  "$illum" render "scenes/$scene.toml" -o "$out/$scene.png"
done
for shading in none flat gouraud phong; do
  "$illum" render scenes/shading.toml --shading "$shading" -o "$out/shading_$shading.png"
done
"$illum" render scenes/cornell.toml --mode global -o "$out/cornell_global.png"

for scene in cornell lecture; do
  tmp=$(mktemp -d)
  "$illum" compare "scenes/$scene.toml" -o "$tmp" --ladder 2,3,4,8,-1 | grep -v "^-> " > "$out/${scene}_compare.txt"
  cp "$tmp/compare.png" "$out/${scene}_compare.png"
  cp "$tmp/ladder.png" "$out/${scene}_ladder.png"
  cp "$tmp/report.json" "$out/${scene}_report.json"
  rm -rf "$tmp"
done

tmp=$(mktemp -d)
"$illum" compare scenes/kitchen.toml -o "$tmp" --width 320 --height 180 --spp 64 \
  | grep -v "^-> " > "$out/kitchen_compare.txt"
cp "$tmp/compare.png" "$out/kitchen_compare.png"
cp "$tmp/report.json" "$out/kitchen_report.json"
rm -rf "$tmp"
