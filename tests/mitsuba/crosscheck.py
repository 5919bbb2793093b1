#!/usr/bin/env python3
"""The live Mitsuba 3 cross-check of illum's global mode (issues #4, #14).

    python3 tests/mitsuba/crosscheck.py [SCENE.toml ...] [--depths 2,3,8] [--size 128]
                                        [--spp 64] [--mitsuba-spp 1024] [--scale K]
                                        [--centre X,Y,Z] [--at-scale-1] [--quick] [--out DIR]

For each scene and max_depth: export it (``illum export-mitsuba
--global-mode``; a scene Mitsuba cannot express is listed as refused, with
illum's reason) moved so that its centre (the camera's target, or
mitsuba_common.CENTRES) is at the origin and scaled by k (default 100:
positions x k, point and spot intensities x k^2, radiance unchanged; see
``illum::crosscheck::moved_and_scaled``), where Mitsuba's ray offset of
8.94e-5 (1 + max|p|) is negligible (MODEL.md, last paragraph); render it in
Mitsuba 3.9.1 (``llvm_ad_rgb`` when it loads, else ``scalar_rgb``; the variant
is printed) with the ``path`` integrator and per-pixel variance, at k and, with
another seed, at 10k; compare those two by the block test below: where they
differ, Mitsuba has not converged in scale and the case is reported as
"Mitsuba not converged in scale", not counted as illum's pass or failure.
Else render the scene as it is in illum at the same resolution and depth and
compare it with Mitsuba's render at k by the noise-aware test of
``illum::crosscheck`` (8x8 block means and whole-image means, z-scores from
both sides' per-pixel variances, Sidak-corrected at family-wise level 1e-3
per case): the same code as ``tests/mitsuba_references.rs``, run through
``examples/mitsuba_compare.rs``.

Default scenes: every scene in scenes/ at max_depth 2, 3 and its own, and
tests/scenes/ (specular 2 and 6, spots 2, bunny 2 and 5, far 3, ear 2).
For far.toml (10^4 from the origin) and ear.toml (a close-up of the bunny's
ear), and for every case with --at-scale-1, a row for the record: Mitsuba's
own render at scale 1 (the same seed) against its render at k (expected to
fail: Mitsuba 3.9.1 loses shadows there; not counted), with illum against
that scale-1 render and each renderer's worst 8x8-block change between scale
1 and k (``illum::crosscheck::worst_block_change``; illum renders the moved
and scaled scene with the same seed).

Prints one table (scene, max_depth, relMSE, max|z|, bias, verdict, and
max|z| of Mitsuba at 10k against k) and writes it to DIR/crosscheck.json (and
as Markdown to DIR/crosscheck.md). No timings: the seconds are in the JSON
for the record; speed is measured by benches/ (README, "Speed"). Exit code 0
only when every counted case passes.
"""

import argparse
import json
import sys
import tomllib
from pathlib import Path

import mitsuba_common as mc

import mitsuba as mi

ROOT = mc.ROOT
# far_origin.toml is far.toml moved to the origin (centre (10^4, 0, 10^4), k = 1),
# the Mitsuba scene of the stored reference far_d3; the live check scales far.toml itself.
SKIP = {'tests/scenes/far_origin.toml'}
TEST_SCENES = [('tests/scenes/specular.toml', [2, 6]), ('tests/scenes/spots.toml', [2]),
               ('tests/scenes/bunny.toml', [2, 5]), ('tests/scenes/far.toml', [3]),
               ('tests/scenes/ear.toml', [2])]
AT_SCALE_1 = {'tests/scenes/far.toml', 'tests/scenes/ear.toml'}
QUICK = [('scenes/cornell.toml', [3]), ('scenes/spot.toml', [2]), ('tests/scenes/specular.toml', [2])]
NOT_CONVERGED = 'Mitsuba not converged in scale'


def default_cases():
    cases = []
    for p in sorted((ROOT / 'scenes').glob('*.toml')):
        rel = str(p.relative_to(ROOT))
        own = tomllib.loads(p.read_text()).get('render', {}).get('max_depth', 8)
        cases.append((rel, sorted({2, 3, own}, key=lambda d: (d < 0, d))))
    return cases + TEST_SCENES


def film_size(scene_toml, size):
    """The scene's aspect ratio at `size` pixels wide (height rounded to a multiple of 8)."""
    r = tomllib.loads(Path(scene_toml).read_text()).get('render', {})
    w, h = r.get('width', 512), r.get('height', 512)
    return size, max(8, int(round(size * h / w / 8)) * 8)


def case_placement(scene, args):
    centre, k = mc.placement(scene)
    if args.centre:
        centre = [float(x) for x in args.centre.split(',')]
    return centre, (args.scale or k)


def run_case(scene, depth, args, variant, out, seed):
    """One comparison; returns the row."""
    name = Path(scene).stem
    tag = f'{name}_d{depth}'
    centre, k = case_placement(scene, args)
    w, h = film_size(ROOT / scene, args.size)
    ref = out / f'{tag}.mitsuba.exr'
    try:
        # The scene as it is first: a refusal names the file's own numbers.
        mc.export(ROOT / scene, out / 'export' / name / 'scale_1')
    except RuntimeError as e:
        return {'scene': scene, 'max_depth': depth, 'verdict': 'refused', 'reason': str(e)}
    m = mc.converged_in_scale(ROOT / scene, centre, k, out / 'export' / name, w, h, depth,
                              args.mitsuba_spp, variant, seed, ref)
    r = mc.compare_with_illum(ROOT / scene, ref, m['spp'], w, h, args.spp, depth, seed=7,
                              save=out / f'{tag}.illum.exr')
    verdict = NOT_CONVERGED if not m['converged'] else 'pass' if r['passes'] else 'FAIL'
    return {
        'scene': scene, 'max_depth': depth, 'width': w, 'height': h, 'centre': centre, 'scale': k,
        'illum_spp': args.spp, 'mitsuba_spp': m['spp'], 'seed': seed, 'relmse': r['relmse'],
        'max_abs_z': r['max_abs_z'], 'image_z': r['image_z'], 'threshold': r['threshold'],
        'fraction_beyond_4_sigma': r['fraction_beyond_4_sigma'], 'bias': r['relative_bias'],
        'block_noise': r['median_block_noise'], 'verdict': verdict, 'counted': m['converged'],
        'scale_check_max_abs_z': m['check']['max_abs_z'], 'scale_check': m['check']['summary'],
        'illum_seconds': r['illum_seconds'], 'mitsuba_reference_seconds': m['seconds'],
        'summary': r['summary'],
    }


def mitsuba_at_scale_1(case, args, variant, out):
    """For the record: Mitsuba's render of the scene as it is against its render at k (the same seed)."""
    scene, depth, w, h = case['scene'], case['max_depth'], case['width'], case['height']
    tag = f'{Path(scene).stem}_d{depth}'
    ref = out / f'{tag}.mitsuba.exr'
    cand = out / f'{tag}.mitsuba_scale1.exr'
    n, _, _ = mc.render_at_scale(ROOT / scene, None, 1.0, out / 'export' / f'{tag}_scale1', w, h, depth,
                                 args.mitsuba_spp, variant, case['seed'], cand)
    r = mc.compare_images(ROOT / scene, cand, n, ref, case['mitsuba_spp'])
    illum_at_1 = mc.compare_with_illum(ROOT / scene, cand, n, w, h, args.spp, depth, seed=7)
    illum_at_k = mc.compare_with_illum(ROOT / scene, ref, case['mitsuba_spp'], w, h, args.spp, depth, seed=7,
                                       save=out / f'{tag}.illum_scaled.exr', centre=case['centre'],
                                       scale=case['scale'])
    illum_change = mc.compare_images(ROOT / scene, out / f'{tag}.illum_scaled.exr', args.spp,
                                     out / f'{tag}.illum.exr', args.spp)
    return {
        'scene': f'{scene} (Mitsuba itself at scale 1)', 'max_depth': depth, 'relmse': r['relmse'],
        'max_abs_z': r['max_abs_z'], 'image_z': r['image_z'], 'threshold': r['threshold'],
        'bias': r['relative_bias'],
        'verdict': 'Mitsuba fails (expected)' if not r['passes'] else 'Mitsuba passes',
        'summary': r['summary'], 'counted': False,
        'mitsuba_worst_block_change': r['worst_block_change'],
        'illum_worst_block_change': illum_change['worst_block_change'],
        'illum_against_mitsuba_at_scale_1': {'max_abs_z': illum_at_1['max_abs_z'],
                                             'image_z': illum_at_1['image_z'], 'summary': illum_at_1['summary']},
        'illum_scaled_against_mitsuba': illum_at_k['summary'],
    }


def fmt_row(r):
    if r['verdict'] == 'refused':
        reason = r['reason'].split('cannot export to Mitsuba 3: ')[-1].split(' (local-mode')[0]
        return f"{r['scene']:<40} {'-':>5}  refused: {reason}"
    t = lambda k, f: (f % r[k]) if r.get(k) is not None else '-'  # noqa: E731
    return (f"{r['scene']:<40} {r['max_depth']:>5} {t('relmse', '%9.2e')} {t('max_abs_z', '%7.2f')} "
            f"{100 * r['bias']:+8.3f}% {r['verdict']:<8} {t('scale_check_max_abs_z', '%7.2f')}")


def markdown(rows):
    """The table as Markdown (README.md's "Results")."""
    out = ['| scene | max_depth | relMSE | max \\|z\\| | bias | verdict | Mitsuba 10k vs k: max \\|z\\| |',
           '|---|---|---|---|---|---|---|']
    seen = set()
    for r in rows:
        if r['verdict'] == 'refused':
            if r['scene'] in seen:
                continue
            seen.add(r['scene'])
            reason = r['reason'].split('cannot export to Mitsuba 3: ')[-1].split(' (local-mode')[0]
            out.append(f"| {r['scene']} | - | | | | refused: {reason} | |")
            continue
        f = lambda k, fmt: (fmt % r[k]) if r.get(k) is not None else '-'  # noqa: E731
        out.append(f"| {r['scene']} | {r['max_depth']} | {f('relmse', '%.2e')} | {f('max_abs_z', '%.2f')} | "
                   f"{100 * r['bias']:+.3f} % | {r['verdict']} | {f('scale_check_max_abs_z', '%.2f')} |")
    return '\n'.join(out) + '\n'


HEADER = (f"{'scene':<40} {'depth':>5} {'relMSE':>9} {'max|z|':>7} {'bias':>9} {'verdict':<8} "
          f"{'10k vs k':>8}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenes', nargs='*', help='scene files (default: scenes/*.toml and tests/scenes/)')
    ap.add_argument('--depths', help='comma-separated max_depth values for the scenes given')
    ap.add_argument('--size', type=int, default=128, help='image width in pixels (height keeps the aspect)')
    ap.add_argument('--spp', type=int, default=64, help="illum's samples per pixel")
    ap.add_argument('--mitsuba-spp', type=int, default=1024, help="Mitsuba's samples per pixel")
    ap.add_argument('--scale', type=float, help=f'k: Mitsuba renders at k and 10k (default {mc.SCALE:g})')
    ap.add_argument('--centre', help='X,Y,Z: the point moved to the origin before scaling, for every scene '
                    '(default: mitsuba_common.CENTRES, else the camera target)')
    ap.add_argument('--at-scale-1', action='store_true',
                    help="every case also against Mitsuba's render at scale 1, for the record")
    ap.add_argument('--quick', action='store_true', help='the CI subset: cornell at 3, spot at 2, specular at 2, 64 px')
    ap.add_argument('--out', default=str(ROOT / 'out' / 'crosscheck'), help='folder for images and crosscheck.json')
    ap.add_argument('--no-build', action='store_true', help='do not run cargo build first')
    args = ap.parse_args()

    variant = mc.setup()
    print(f'Mitsuba {mi.__version__}, variant {variant}'
          + ('' if variant.startswith('llvm') else ' (not llvm_ad_rgb: see README, libllvm19; slow with the Python plugins)'))
    if not args.no_build:
        mc.cargo_build()
    if args.quick:
        args.size = min(args.size, 64)
        cases = QUICK
    elif args.scenes:
        depths = [int(d) for d in args.depths.split(',')] if args.depths else None
        cases = []
        for s in args.scenes:
            p = Path(s).resolve()
            rel = str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)
            own = tomllib.loads(p.read_text()).get('render', {}).get('max_depth', 8)
            cases.append((rel, depths or sorted({2, 3, own}, key=lambda d: (d < 0, d))))
    else:
        cases = default_cases()
    out = Path(args.out)
    (out / 'export').mkdir(parents=True, exist_ok=True)

    rows = []
    print(HEADER)
    seed = 1
    for scene, depths in cases:
        if scene in SKIP:
            continue
        for d in depths:
            row = run_case(scene, d, args, variant, out, seed)
            seed += 1
            rows.append(row)
            print(fmt_row(row), flush=True)
            if row['verdict'] == 'refused':
                break  # the same reason at every depth
            if scene in AT_SCALE_1 or args.at_scale_1:
                m = mitsuba_at_scale_1(row, args, variant, out)
                rows.append(m)
                print(fmt_row(m) + f"   (Mitsuba's worst block changes by {100 * m['mitsuba_worst_block_change']:.2f} %"
                      f" from scale 1 to {row['scale']:g}, illum's by {100 * m['illum_worst_block_change']:.3f} %)",
                      flush=True)
    counted = [r for r in rows if r.get('counted', True) and r['verdict'] != 'refused']
    for r in rows:
        if r['verdict'] == NOT_CONVERGED:
            print(f"{NOT_CONVERGED}: {r['scene']} at max_depth {r['max_depth']} (not counted): {r['scale_check']}")
    failed = [r for r in counted if r['verdict'] != 'pass']
    result = {'mitsuba': mi.__version__, 'variant': variant, 'size': args.size, 'illum_spp': args.spp,
              'mitsuba_spp': args.mitsuba_spp, 'cases': rows, 'passed': len(counted) - len(failed),
              'failed': len(failed)}
    (out / 'crosscheck.json').write_text(json.dumps(result, indent=1) + '\n')
    (out / 'crosscheck.md').write_text(markdown(rows))
    print(f"{sum(r['verdict'] == 'refused' for r in rows)} refused; table -> {out / 'crosscheck.json'}")
    print(f"crosscheck: {len(counted) - len(failed)} passed, {len(failed)} failed")
    for r in failed:
        print(f"FAIL {r['scene']} at max_depth {r['max_depth']}: {r.get('summary', '')}")
    return 0 if not failed and counted else 1


if __name__ == '__main__':
    sys.exit(main())
