#!/usr/bin/env bash
# Runs `illum render` on each bad input below and prints the README's table
# row for it: the input, the exit code and the first line of what illum says.
# Usage: bash fuzz/bad_inputs.sh   (after `cargo build --release`)
set -uo pipefail
cd "$(dirname "$0")/.."
illum="$PWD/target/release/illum"
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT

cam='[camera]
eye = [0, 0, 5]
target = [0, 0, 0]'
obj='[[objects]]
shape = "sphere"'
light='[[lights]]
type = "point"
position = [1, 2, 3]
intensity = 10'

# name|description|scene text (printf %b) — the scene file is s.toml in $dir
cases=()
add() { cases+=("$1"); printf '%b' "$2" > "$dir/$1.toml"; }

add empty          ''
add garbage        'ÿþ\x00\x01 not toml at all [[['
printf '\xff\xfe\x00' > "$dir/notutf8.toml"; cases+=(notutf8)
add unknown        "$cam\nzoom = 2\n$obj\n"
add wrongtype      "[render]\nwidth = \"big\"\n$cam\n$obj\n"
add negshininess   "$cam\n[materials.m]\nshininess = -1\n$obj\n"
add nancolour      "$cam\n[materials.m]\nkd = [nan, 0, 0]\n$obj\n"
add hugenumber     "$cam\n[materials.m]\nkd = 1e39\n$obj\n"
add zerodir        "$cam\n$obj\n[[lights]]\ntype = \"directional\"\ndirection = [0, 0, 0]\nirradiance = 1\n"
add missingmesh    "$cam\n[[objects]]\nshape = \"mesh\"\nfile = \"nope.obj\"\n"
add sphereshear    "$cam\n$obj\ntransform = { scale = [1, 2, 1] }\n"
add singularobj    "$cam\n[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,0,0],[0,0,0,1]] }\n"
add upparallel     "[camera]\neye = [0, 5, 0]\ntarget = [0, 0, 0]\n$obj\n"
add fovzero        "$cam\nfov = 0\n$obj\n"
add fov180         "$cam\nfov = 180\n$obj\n"
add camsingular    "[camera]\nmatrix = [[1,0,0,0],[0,1,0,0],[0,0,0,0],[0,0,0,1]]\n$obj\n"
add camscale       "[camera]\nmatrix = [[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]\n$obj\n"
add nocamera       "$obj\n"
add noobjects      "$cam\n"
add widthzero      "[render]\nwidth = 0\n$cam\n$obj\n"
add maxdepthzero   "[render]\nmax_depth = 0\n$cam\n$obj\n"
add hugeimage      "[render]\nwidth = 100000\nheight = 100000\n$cam\n$obj\n"
add hugespp        "[render]\nspp = 4000000000\n$cam\n$obj\n"
add hugerrdepth    "[render]\nrr_depth = 4000000000\nmax_depth = -1\n$cam\n$obj\n"
add hugelightsamples "[render]\nlight_samples = 4000000000\n$cam\n$obj\n"
add hugetess       "$cam\n[[objects]]\nshape = \"sphere\"\ntessellate = [100000, 100000]\n"
add manytess       "$cam\n$(for i in 1 2 3 4 5; do printf '[[objects]]\nshape = "sphere"\ntessellate = [2048, 2048]\n'; done)\n"
add hugegeometry   "$cam\n[[objects]]\nshape = \"sphere\"\nradius = 1e20\n"
add kdks           "[render]\nmax_depth = -1\nwidth = 16\nheight = 16\nspp = 4\n$cam\n[materials.m]\nkd = 1e20\nks = 1e20\n[[objects]]\nshape = \"sphere\"\nmaterial = \"m\"\nradius = 10\n$light\n"
python3 -c "print('x = ' + '['*100000 + ']'*100000)" > "$dir/deepnest.toml"; cases+=(deepnest)

# OBJ files, each loaded by m_NAME.toml
mesh() { printf '%b' "$2" > "$dir/$1.obj"; printf '%b' "$cam\n[[objects]]\nshape = \"mesh\"\nfile = \"$1.obj\"\n$light\n" > "$dir/m_$1.toml"; cases+=("m_$1"); }
mesh objoob        'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n'
mesh objzero       'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n'
mesh objnan        'v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 0\nf 1 2 3\nf 1 2 4\n'
mesh objdegenerate 'v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 1 4\nf 1 2 4\n'
mesh objzerovn     'v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 0\nf 1//1 2//1 3//1\n'
mesh objnofaces    'v 0 0 0\nv 1 0 0\n'
mesh objbadtoken   'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n'
mesh objbinary     '\x00\x01\x02\xff\xfe garbage\n\x7f'
mesh objmtlmissing 'mtllib none.mtl\nusemtl red\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n'
printf 'newmtl red\nKd 0.5 x 0.5\n' > "$dir/bad.mtl"
mesh objmtlbad     'mtllib bad.mtl\nusemtl red\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n'

declare -A what=(
    [empty]="an empty file"
    [garbage]="not TOML"
    [notutf8]="not UTF-8"
    [unknown]="an unknown field"
    [wrongtype]="a string for width"
    [negshininess]="shininess −1"
    [nancolour]="a NaN colour"
    [hugenumber]="kd = 1e39 (beyond f32)"
    [zerodir]="a zero-length light direction"
    [missingmesh]="a missing mesh file"
    [sphereshear]="non-uniform scale on an analytic sphere"
    [singularobj]="a singular object matrix"
    [upparallel]="camera looking straight down with the default up"
    [fovzero]="fov = 0"
    [fov180]="fov = 180"
    [camsingular]="a singular camera matrix"
    [camscale]="a camera matrix with scale"
    [nocamera]="no [camera]"
    [noobjects]="no objects"
    [widthzero]="width = 0"
    [maxdepthzero]="max_depth = 0"
    [hugeimage]="100000 × 100000 pixels"
    [hugespp]="4·10⁹ spp"
    [hugerrdepth]="rr_depth = 4·10⁹ with max_depth −1"
    [hugelightsamples]="light_samples = 4·10⁹"
    [hugetess]="tessellate = [100000, 100000]"
    [manytess]="five spheres of 2048 × 2048"
    [hugegeometry]="a sphere of radius 1e20"
    [kdks]="kd = ks = 1e20, max_depth −1, global mode"
    [deepnest]="arrays nested 100000 deep"
    [m_objoob]="OBJ: a face index past the last vertex"
    [m_objzero]="OBJ: face index 0"
    [m_objnan]="OBJ: a NaN vertex"
    [m_objdegenerate]="OBJ: zero-area and repeated-vertex triangles"
    [m_objzerovn]="OBJ: a zero-length vertex normal"
    [m_objnofaces]="OBJ: vertices and no faces"
    [m_objbadtoken]="OBJ: a face index that is not a number"
    [m_objbinary]="OBJ: binary garbage"
    [m_objmtlmissing]="OBJ: its MTL file missing"
    [m_objmtlbad]="OBJ: a malformed MTL"
)

echo "| input | file | exit | what illum says (first line) |"
echo "|---|---|---|---|"
for c in "${cases[@]}"; do
    # A small image, except where the size itself is the bad input.
    case "$c" in
        hugespp|hugeimage|widthzero|kdks|hugelightsamples) size=() ;;
        *) size=(--width 16 --height 16 --spp 2) ;;
    esac
    mode=()
    [ "$c" = kdks ] && mode=(--mode global)
    out=$(cd "$dir" && timeout 60 "$illum" render "$c.toml" -o "$dir/out.png" "${size[@]}" "${mode[@]}" 2>&1 >/dev/null)
    rc=$?
    first=$(printf '%s\n' "$out" | grep -v '^\s*$' | head -n 1 | cut -c1-160 | sed 's/|/\\|/g')
    [ -z "$first" ] && first="(nothing: an image was written)"
    echo "| ${what[$c]} | \`$c.toml\` | $rc | $first |"
done
