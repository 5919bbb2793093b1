#!/usr/bin/env python3
"""The live Mitsuba 3 cross-check of illum's global mode (issue #4).

    python3 tests/mitsuba/crosscheck.py [SCENE.toml ...] [--depths 2,3,8] [--size 128]
                                        [--spp 64] [--mitsuba-spp 1024] [--quick] [--out DIR]

For each scene and max_depth: export it (``illum export-mitsuba
--global-mode``; a scene Mitsuba cannot express is listed as refused, with
illum's reason), render it in Mitsuba 3.9.1 (``llvm_ad_rgb`` when it loads,
else ``scalar_rgb``; the variant is printed) with the ``path`` integrator and
per-pixel variance, render it in illum at the same resolution and depth, and
compare the two by the noise-aware test of ``illum::crosscheck`` (8x8 block
means and whole-image means, z-scores from both sides' per-pixel variances,
Sidak-corrected at family-wise level 1e-3 per case): the same code as
``tests/mitsuba_references.rs``, run through ``examples/mitsuba_compare.rs``.

Default scenes: every scene in scenes/ at max_depth 2, 3 and its own, and
tests/scenes/ (specular 2 and 6, spots 2, bunny 2 and 5). Always also the
far-from-origin case of MODEL.md: illum's render of tests/scenes/far.toml
(10^4 from the origin) against Mitsuba's render of the same scene at the
origin, and, for the record, Mitsuba's own render at 10^4 against it (Mitsuba
3.9.1 loses the shadows there: expected to fail, not counted).

Prints one table (scene, max_depth, relMSE, max|z|, bias, verdict, illum
seconds, Mitsuba seconds, illum's speed relative to Mitsuba at equal spp) and
writes it to DIR/crosscheck.json (and as Markdown to DIR/crosscheck.md). Exit code 0 only when every case passes.
"""

import argparse
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import mitsuba_common as mc

import mitsuba as mi

ROOT = mc.ROOT
SPECIAL = {'tests/scenes/far.toml', 'tests/scenes/far_origin.toml'}
TEST_SCENES = [('tests/scenes/specular.toml', [2, 6]), ('tests/scenes/spots.toml', [2]),
               ('tests/scenes/bunny.toml', [2, 5])]
QUICK = [('scenes/cornell.toml', [3]), ('scenes/spot.toml', [2]), ('tests/scenes/specular.toml', [2])]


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


def run_case(scene, depth, args, variant, out, seed, illum_scene=None):
    """One comparison; returns the row."""
    name = Path(scene).stem
    tag = f'{name}_d{depth}'
    try:
        xml = mc.export(ROOT / scene, out / 'export' / name)
    except RuntimeError as e:
        return {'scene': illum_scene or scene, 'max_depth': depth, 'verdict': 'refused', 'reason': str(e)}
    w, h = film_size(ROOT / scene, args.size)
    sc = mc.load(xml, w, h, depth)
    mean, var, n, m_seconds = mc.render_estimate(sc, variant, args.mitsuba_spp, depth, 5, seed=seed)
    ref = out / f'{tag}.mitsuba.exr'
    mc.write_exr(ref, mean)
    mc.write_exr(mc.variance_path(ref), var)
    plain_seconds, _ = mc.time_plain(sc, args.spp, seed=seed)
    r = mc.compare_with_illum(ROOT / (illum_scene or scene), ref, n, w, h, args.spp, depth, seed=7,
                              save=out / f'{tag}.illum.exr')
    return {
        'scene': illum_scene or scene, 'mitsuba_scene': scene, 'max_depth': depth, 'width': w, 'height': h,
        'illum_spp': args.spp, 'mitsuba_spp': n, 'relmse': r['relmse'], 'max_abs_z': r['max_abs_z'],
        'threshold': r['threshold'], 'fraction_beyond_4_sigma': r['fraction_beyond_4_sigma'],
        'bias': r['relative_bias'], 'block_noise': r['median_block_noise'],
        'verdict': 'pass' if r['passes'] else 'FAIL', 'illum_seconds': r['illum_seconds'],
        'mitsuba_seconds': plain_seconds, 'mitsuba_reference_seconds': m_seconds,
        'speed_ratio': plain_seconds / r['illum_seconds'] if r['illum_seconds'] > 0 else None,
        'summary': r['summary'],
    }


def mitsuba_far_case(args, variant, out, seed):
    """Mitsuba's render at 10^4 against its render at the origin (expected to fail)."""
    xml = mc.export(ROOT / 'tests/scenes/far.toml', out / 'export' / 'far')
    w, h = film_size(ROOT / 'tests/scenes/far.toml', args.size)
    sc = mc.load(xml, w, h, 3)
    mean, var, n, _ = mc.render_estimate(sc, variant, args.mitsuba_spp, 3, 5, seed=seed)
    cand = out / 'far_d3.mitsuba_far.exr'
    mc.write_exr(cand, mean)
    mc.write_exr(mc.variance_path(cand), var)
    p = subprocess.run([str(mc.compare_binary()), str(ROOT / 'tests/scenes/far.toml'), '--reference',
                        str(out / 'far_origin_d3.mitsuba.exr'), '--reference-spp', str(n), '--width', str(w),
                        '--height', str(h), '--spp', str(args.spp), '--max-depth', '3', '--candidate', str(cand),
                        '--candidate-spp', str(n)], capture_output=True, text=True, check=True)
    r = json.loads(p.stdout)
    return {
        'scene': 'tests/scenes/far.toml (Mitsuba itself)', 'mitsuba_scene': 'tests/scenes/far_origin.toml',
        'max_depth': 3, 'relmse': r['relmse'], 'max_abs_z': r['max_abs_z'], 'threshold': r['threshold'],
        'bias': r['relative_bias'], 'verdict': 'Mitsuba fails (expected)' if not r['passes'] else 'Mitsuba passes',
        'summary': r['summary'], 'counted': False,
    }


def fmt_row(r):
    if r['verdict'] == 'refused':
        reason = r['reason'].split('cannot export to Mitsuba 3: ')[-1].split(' (local-mode')[0]
        return f"{r['scene']:<40} {'-':>5}  refused: {reason}"
    t = lambda k, f: (f % r[k]) if r.get(k) is not None else '-'  # noqa: E731
    return (f"{r['scene']:<40} {r['max_depth']:>5} {t('relmse', '%9.2e')} {t('max_abs_z', '%7.2f')} "
            f"{100 * r['bias']:+8.3f}% {r['verdict']:<8} {t('illum_seconds', '%8.2f')} {t('mitsuba_seconds', '%8.2f')} "
            f"{t('speed_ratio', '%7.2f')}")


def markdown(rows):
    """The table as Markdown (README.md's "Results")."""
    out = ['| scene | max_depth | relMSE | max \\|z\\| | bias | verdict | illum s | Mitsuba s | speed |',
           '|---|---|---|---|---|---|---|---|---|']
    seen = set()
    for r in rows:
        if r['verdict'] == 'refused':
            if r['scene'] in seen:
                continue
            seen.add(r['scene'])
            reason = r['reason'].split('cannot export to Mitsuba 3: ')[-1].split(' (local-mode')[0]
            out.append(f"| {r['scene']} | - | | | | refused: {reason} | | | |")
            continue
        f = lambda k, fmt: (fmt % r[k]) if r.get(k) is not None else '-'  # noqa: E731
        out.append(f"| {r['scene']} | {r['max_depth']} | {f('relmse', '%.2e')} | {f('max_abs_z', '%.2f')} | "
                   f"{100 * r['bias']:+.3f} % | {r['verdict']} | {f('illum_seconds', '%.2f')} | "
                   f"{f('mitsuba_seconds', '%.2f')} | {f('speed_ratio', '%.2f')} |")
    return '\n'.join(out) + '\n'


HEADER = (f"{'scene':<40} {'depth':>5} {'relMSE':>9} {'max|z|':>7} {'bias':>9} {'verdict':<8} "
          f"{'illum s':>8} {'Mitsuba s':>8} {'speed':>7}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenes', nargs='*', help='scene files (default: scenes/*.toml and tests/scenes/)')
    ap.add_argument('--depths', help='comma-separated max_depth values for the scenes given')
    ap.add_argument('--size', type=int, default=128, help='image width in pixels (height keeps the aspect)')
    ap.add_argument('--spp', type=int, default=64, help="illum's samples per pixel")
    ap.add_argument('--mitsuba-spp', type=int, default=1024, help="Mitsuba's samples per pixel")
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
        if scene in SPECIAL:
            continue
        for d in depths:
            row = run_case(scene, d, args, variant, out, seed)
            seed += 1
            rows.append(row)
            print(fmt_row(row), flush=True)
            if row['verdict'] == 'refused':
                break  # the same reason at every depth
    if not args.quick and not args.scenes:
        row = run_case('tests/scenes/far_origin.toml', 3, args, variant, out, seed,
                       illum_scene='tests/scenes/far.toml')
        row['note'] = "illum at 10^4 against Mitsuba's render of the same scene at the origin"
        rows.append(row)
        print(fmt_row(row) + "   (against Mitsuba at the origin)", flush=True)
        m = mitsuba_far_case(args, variant, out, seed + 1)
        rows.append(m)
        print(fmt_row(m), flush=True)

    counted = [r for r in rows if r.get('counted', True) and r['verdict'] != 'refused']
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
