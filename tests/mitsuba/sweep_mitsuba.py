#!/usr/bin/env python3
"""Mitsuba's curve for ``illum sweep --mitsuba-csv`` (issue #5).

    python3 tests/mitsuba/sweep_mitsuba.py SCENE.toml --reference REF.exr -o mitsuba.csv
                                           [--spp 1,2,4,...,256] [--max-depth 8] [--no-build]

Exports the scene (``illum export-mitsuba --global-mode``), renders it in
Mitsuba 3.9.1 (``llvm_ad_rgb`` when it loads, else ``scalar_rgb``; the
variant is in the file) with the ``path`` integrator at the reference's size,
once per spp, and writes ``variant,spp,seconds,error,robust_relmse``: the wall
time of the render (each spp is rendered once untimed first with the same seed,
so that Dr.Jit's kernel compilation is not counted: Mitsuba "after its JIT
warm-up"), its RMSE against the reference over all pixels and channels
(``error``), and its robust relMSE (relMSE with epsilon 0.01, the largest
0.01 % of per-pixel errors left out), by the same formulas as illum's
(src/metrics.rs; here tests/mitsuba/error_metrics.py, which checks itself
against the Rust unit test's hand-computed example when run). ``illum sweep``
takes its time-to-equal-error ratios in the robust relMSE (by RMSE only from
an older CSV without that column).

Also prints, at each spp, illum's samples per second relative to Mitsuba's
when given ``--illum-json`` (an ``illum sweep`` report of the same scene): of
its independent curve, like for like with Mitsuba's ``independent`` sampler,
so that sweep needs ``--sampler independent`` or ``independent,sobol`` (its
default is illum's default, Sobol).
"""

import argparse
import json
from pathlib import Path


import error_metrics
import mitsuba_common as mc

import mitsuba as mi


def expand_spp(text):
    """1,2,4,...,256 -> [1, 2, 4, ..., 256] (illum's rule: `...` goes on by the last ratio)."""
    out, pending = [], False
    for item in (s.strip() for s in text.split(',')):
        if item == '...':
            pending = True
            continue
        n = int(item)
        if pending:
            ratio = 2 if len(out) < 2 else max(2, out[-1] // out[-2])
            nxt = out[-1] * ratio
            while nxt < n:
                out.append(nxt)
                nxt *= ratio
            pending = False
        out.append(n)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scene', help='the illum scene (TOML)')
    ap.add_argument('--reference', required=True, help='the EXR to measure against (e.g. DIR/reference.exr of illum sweep)')
    ap.add_argument('-o', '--output', required=True, help='the CSV to write')
    ap.add_argument('--spp', default='1,2,4,...,256')
    ap.add_argument('--max-depth', type=int, default=None, help="default: the scene's")
    ap.add_argument('--seed', type=int, default=3)
    ap.add_argument('--illum-json', help='an illum sweep.json of the same scene, for the speed ratio')
    ap.add_argument('--no-build', action='store_true', help='do not run cargo build first')
    args = ap.parse_args()

    variant = mc.setup()
    if not args.no_build:
        mc.cargo_build()
    import tomllib
    depth = args.max_depth
    if depth is None:
        depth = tomllib.loads(Path(args.scene).read_text()).get('render', {}).get('max_depth', 8)
    reference = mc.read_exr(args.reference)
    h, w = reference.shape[:2]
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    xml = mc.export(Path(args.scene).resolve(), out.parent / 'mitsuba_export')
    scene = mc.load(xml, w, h, depth)

    illum_rate = {}
    if args.illum_json:
        report = json.loads(Path(args.illum_json).read_text())
        for p in report['points']:
            if p['mode'] == 'global' and p['max_depth'] == depth and p.get('sampler', 'independent') == 'independent':
                illum_rate[p['spp']] = p['samples_per_second']

    rows = ['variant,spp,seconds,error,robust_relmse']
    print(f'Mitsuba {mi.__version__} {variant}, {w}x{h}, max_depth {depth}')
    print(f"{'spp':>6} {'seconds':>9} {'RMSE':>11} {'robust':>11} {'Msamples/s':>11} {'illum/Mitsuba':>14}")
    for spp in expand_spp(args.spp):
        # After the same call once untimed (mc.time_plain: Dr.Jit's compilation
        # and the warm-up's own run are not counted).
        seconds, arr = mc.time_plain(scene, spp, seed=args.seed)
        rmse = error_metrics.rmse(arr, reference)
        robust = error_metrics.robust_relmse(arr, reference)
        rate = w * h * spp / seconds
        ratio = f'{illum_rate[spp] / rate:14.2f}' if spp in illum_rate else f"{'-':>14}"
        print(f'{spp:6d} {seconds:9.3f} {rmse:11.4e} {robust:11.4e} {rate / 1e6:11.3f} {ratio}', flush=True)
        rows.append(f'{variant},{spp},{seconds:.6f},{rmse:.6e},{robust:.6e}')
    tmp = out.with_suffix('.csv.tmp')
    tmp.write_text('\n'.join(rows) + '\n')
    tmp.replace(out)
    print(f'-> {out}')


if __name__ == '__main__':
    main()
