#!/usr/bin/env python3
"""Renders the Mitsuba 3 references stored in tests/references/ (issue #4).

    python3 tests/mitsuba/regenerate_references.py [NAME ...]

For each case of CASES: export the scene with ``illum export-mitsuba
--global-mode``, render it in Mitsuba (``llvm_ad_rgb`` when it loads, else
``scalar_rgb``) with the ``path`` integrator at the case's max_depth, and
write

- ``NAME.exr``: the mean radiance (float32 RGB),
- ``NAME.var.exr``: the per-pixel unbiased sample variance (float16 RGB; the
  pixel mean's variance is this over spp), see mitsuba_common.py,
- ``NAME.json``: the scene, settings, variant, Mitsuba version, seconds, and
  the reference's own noise (the median over 8x8 blocks of a block mean's
  relative standard error), plus the spp illum renders it with in
  ``tests/mitsuba_references.rs``.

The references' spp are chosen so that their block noise is a fraction of
illum's at the spp the Rust tests use, so that the test's resolution is
set by the cheap side.
"""

import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

import mitsuba_common as mc

import mitsuba as mi

REFS = mc.ROOT / 'tests' / 'references'
SIZE = 128

# name: (scene exported to Mitsuba, max_depth, reference spp, illum spp in the
#        Rust test, scene illum renders when it differs from the exported one)
CASES = {
    'cornell_d2': ('scenes/cornell.toml', 2, 4096, 256, None),
    'cornell_d3': ('scenes/cornell.toml', 3, 4096, 256, None),
    'cornell_d8': ('scenes/cornell.toml', 8, 4096, 192, None),
    # MODEL.md identity 2 also holds for -1 (no limit; Russian roulette from rr_depth 5).
    'cornell_dinf': ('scenes/cornell.toml', -1, 4096, 128, None),
    'specular_d2': ('tests/scenes/specular.toml', 2, 4096, 256, None),
    'specular_d6': ('tests/scenes/specular.toml', 6, 4096, 256, None),
    'spot_d2': ('scenes/spot.toml', 2, 16384, 64, None),
    'spots_d2': ('tests/scenes/spots.toml', 2, 16384, 64, None),
    'bunny_d2': ('tests/scenes/bunny.toml', 2, 4096, 128, None),
    'bunny_d5': ('tests/scenes/bunny.toml', 5, 4096, 192, None),
    # MODEL.md: Mitsuba 3.9.1 loses the shadows of far.toml (10^4 from the
    # origin); illum's render of far.toml is compared with Mitsuba's render
    # of the same scene at the origin.
    'far_d3': ('tests/scenes/far_origin.toml', 3, 4096, 192, 'tests/scenes/far.toml'),
}


def block_noise(mean, var, spp, block=8):
    """Median over blocks of a block mean's relative standard error (grey, all channels)."""
    h, w, _ = mean.shape
    bh, bw = h // block, w // block
    m = mean[:bh * block, :bw * block].sum(axis=2).reshape(bh, block, bw, block).sum(axis=(1, 3))
    v = var[:bh * block, :bw * block].sum(axis=2).reshape(bh, block, bw, block).sum(axis=(1, 3)) / spp
    ok = m > 0
    return float(np.median(np.sqrt(v[ok]) / m[ok])) if ok.any() else 0.0


def render_case(name, variant, work):
    scene, depth, spp, illum_spp, illum_scene = CASES[name]
    xml = mc.export(mc.ROOT / scene, Path(work) / name)
    sc = mc.load(xml, SIZE, SIZE, depth)
    mean, var, n, seconds = mc.render_estimate(sc, variant, spp, depth, 5, seed=1)
    mc.write_exr(REFS / f'{name}.exr', mean)
    mi.Bitmap(np.ascontiguousarray(var, dtype=np.float16), mi.Bitmap.PixelFormat.RGB).write(
        str(mc.variance_path(REFS / f'{name}.exr')))
    meta = {
        'scene': scene,
        'illum_scene': illum_scene or scene,
        'max_depth': depth,
        'rr_depth': 5,
        'width': SIZE,
        'height': SIZE,
        'spp': n,
        'illum_spp': illum_spp,
        'mitsuba': mi.__version__,
        'variant': variant,
        'integrator': 'path inside illum_moment' if variant.startswith('llvm') else 'path, several seeds',
        'seconds': round(seconds, 2),
        'machine': f'{platform.machine()}, {platform.processor() or "cpu"}',
        'block_noise': block_noise(mean, var, n),
        'mean': [float(x) for x in mean.mean(axis=(0, 1))],
    }
    (REFS / f'{name}.json').write_text(json.dumps(meta, indent=1) + '\n')
    print(f'{name:<12} {scene:<28} depth {depth:>2}  {n:>5} spp  {seconds:7.1f} s  '
          f'block noise {100 * meta["block_noise"]:.3f} %')


def main(names):
    variant = mc.setup()
    print(f'Mitsuba {mi.__version__}, variant {variant}')
    mc.cargo_build()
    REFS.mkdir(parents=True, exist_ok=True)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        sys.exit(f'unknown case(s) {unknown}; known: {list(CASES)}')
    with tempfile.TemporaryDirectory() as work:
        for name in names or CASES:
            render_case(name, variant, work)


if __name__ == '__main__':
    main(sys.argv[1:])
