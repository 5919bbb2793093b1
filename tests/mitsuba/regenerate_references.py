#!/usr/bin/env python3
"""Renders the Mitsuba 3 references stored in tests/references/ (issues #4, #14).

    python3 tests/mitsuba/regenerate_references.py [NAME ...]

For each case of CASES: export the scene with ``illum export-mitsuba
--global-mode`` moved so that its centre is at the origin and scaled by k
(``mitsuba_common.placement``: the camera's target or the case's entry in
``mitsuba_common.CENTRES``, k = 100; positions x k, point and spot
intensities x k^2, radiance unchanged: ``illum::crosscheck::moved_and_scaled``),
where Mitsuba's ray offset is negligible (MODEL.md, last paragraph); render
it in Mitsuba (``llvm_ad_rgb`` when it loads, else ``scalar_rgb``) with the
``path`` integrator at the case's max_depth, at k and, with another seed, at
10k; stop with an error if the two differ by the block z-test of
``illum::crosscheck`` (Mitsuba not converged in scale: no reference); else write

- ``NAME.exr``: the mean radiance at k (float32 RGB),
- ``NAME.var.exr``: the per-pixel unbiased sample variance (float16 RGB; the
  pixel mean's variance is this over spp), see mitsuba_common.py,
- ``NAME.json``: the scene, centre, scale, settings, variant, Mitsuba
  version, seconds, the convergence check's figures, and the reference's own
  noise (the median over 8x8 blocks of a block mean's relative standard
  error), plus the spp illum renders it with in ``tests/mitsuba_references.rs``;
- for the cases marked so, ``NAME.scale1.exr`` and ``NAME.scale1.var.exr``:
  Mitsuba's render of the scene as it is (scale 1, the same seed), which
  ``tests/mitsuba_references.rs`` shows to fail against ``NAME.exr``.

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

# name: (scene, max_depth, reference spp, illum spp in the Rust test, whether
#        Mitsuba's render at scale 1 is stored too)
CASES = {
    'cornell_d2': ('scenes/cornell.toml', 2, 4096, 256, False),
    'cornell_d3': ('scenes/cornell.toml', 3, 4096, 256, False),
    'cornell_d8': ('scenes/cornell.toml', 8, 4096, 192, False),
    # MODEL.md identity 2 also holds for -1 (no limit; Russian roulette from rr_depth 5).
    'cornell_dinf': ('scenes/cornell.toml', -1, 4096, 128, False),
    'specular_d2': ('tests/scenes/specular.toml', 2, 4096, 256, False),
    'specular_d6': ('tests/scenes/specular.toml', 6, 4096, 256, False),
    'spot_d2': ('scenes/spot.toml', 2, 16384, 64, False),
    'spots_d2': ('tests/scenes/spots.toml', 2, 16384, 64, False),
    'bunny_d2': ('tests/scenes/bunny.toml', 2, 4096, 128, False),
    'bunny_d5': ('tests/scenes/bunny.toml', 5, 4096, 192, False),
    # MODEL.md: Mitsuba 3.9.1 loses the shadows of far.toml (10^4 from the
    # origin) at scale 1; moved to the origin (its camera's target) and scaled
    # it renders them.
    'far_d3': ('tests/scenes/far.toml', 3, 4096, 192, True),
    # MODEL.md: Mitsuba's offset moves the grazing shadow boundaries on the
    # bunny's ear in this close-up at scale 1.
    'ear_d2': ('tests/scenes/ear.toml', 2, 4096, 1024, True),
}


def block_noise(mean, var, spp, block=8):
    """Median over blocks of a block mean's relative standard error (grey, all channels)."""
    h, w, _ = mean.shape
    bh, bw = h // block, w // block
    m = mean[:bh * block, :bw * block].sum(axis=2).reshape(bh, block, bw, block).sum(axis=(1, 3))
    v = var[:bh * block, :bw * block].sum(axis=2).reshape(bh, block, bw, block).sum(axis=(1, 3)) / spp
    ok = m > 0
    return float(np.median(np.sqrt(v[ok]) / m[ok])) if ok.any() else 0.0


def write_reference(name, mean, var):
    mc.write_exr(REFS / f'{name}.exr', mean)
    mi.Bitmap(np.ascontiguousarray(var, dtype=np.float16), mi.Bitmap.PixelFormat.RGB).write(
        str(mc.variance_path(REFS / f'{name}.exr')))


def render_case(name, variant, work):
    scene, depth, spp, illum_spp, store_scale_1 = CASES[name]
    centre, k = mc.placement(scene)
    exr = Path(work) / f'{name}.exr'
    m = mc.converged_in_scale(mc.ROOT / scene, centre, k, Path(work) / name, SIZE, SIZE, depth, spp, variant,
                              1, exr)
    if not m['converged']:
        sys.exit(f"{name}: Mitsuba not converged in scale (k = {k:g} against {10 * k:g}), no reference "
                 f"written: {m['check']['summary']}")
    mean, var, n = mc.read_exr(exr), mc.read_exr(mc.variance_path(exr)), m['spp']
    write_reference(name, mean, var)
    meta = {
        'scene': scene,
        'centre': centre,
        'scale': k,
        'max_depth': depth,
        'rr_depth': 5,
        'width': SIZE,
        'height': SIZE,
        'spp': n,
        'illum_spp': illum_spp,
        'mitsuba': mi.__version__,
        'variant': variant,
        'integrator': 'path inside illum_moment' if variant.startswith('llvm') else 'path, several seeds',
        'seconds': round(m['seconds'], 2),
        'machine': f'{platform.machine()}, {platform.processor() or "cpu"}',
        'block_noise': block_noise(mean, var, n),
        'mean': [float(x) for x in mean.mean(axis=(0, 1))],
        'scale_check': {'scale': 10 * k, 'max_abs_z': m['check']['max_abs_z'],
                        'threshold': m['check']['threshold'], 'passes': m['check']['passes']},
    }
    if store_scale_1:
        exr1 = Path(work) / f'{name}.scale1.exr'
        n1, _, _ = mc.render_at_scale(mc.ROOT / scene, None, 1.0, Path(work) / f'{name}_scale1', SIZE, SIZE,
                                      depth, spp, variant, 1, exr1)
        write_reference(f'{name}.scale1', mc.read_exr(exr1), mc.read_exr(mc.variance_path(exr1)))
        check = mc.compare_images(mc.ROOT / scene, exr1, n1, exr, n)
        meta['scale_1'] = {'file': f'{name}.scale1.exr', 'spp': n1, 'max_abs_z': check['max_abs_z'],
                           'worst_block_change': check['worst_block_change']}
    (REFS / f'{name}.json').write_text(json.dumps(meta, indent=1) + '\n')
    print(f'{name:<12} {scene:<28} depth {depth:>2}  {n:>5} spp  {m["seconds"]:7.1f} s  '
          f'block noise {100 * meta["block_noise"]:.3f} %  {10 * k:g} vs {k:g}: max|z| '
          f'{m["check"]["max_abs_z"]:.2f}', flush=True)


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
