#!/usr/bin/env bash
# Ray casting alone, illum against Mitsuba 3 (Embree under llvm_ad_rgb), on
# one scene's incoherent rays: from points uniform in a box, in directions
# uniform on the sphere (the rays a path tracer casts inside a room).
#
#   bash benches/mitsuba_rays.sh [SCENE] [--rays N] [--box LO,HI]
#   (default scenes/cornell.toml, 4M rays from [-0.8, 0.8]^3; 2 threads each:
#   Mitsuba uses every core, and this machine has 2)
set -euo pipefail
cd "$(dirname "$0")/.."
scene=scenes/cornell.toml
if [ $# -gt 0 ] && [ "${1#--}" = "$1" ]; then
    scene=$1
    shift
fi
source tests/mitsuba/setup.sh
cargo build --release --quiet --bin illum --example scene_rays
./target/release/examples/scene_rays "$scene" --threads 2 "$@"
python3 tests/mitsuba/ray_casting_mitsuba.py "$scene" "$@"
