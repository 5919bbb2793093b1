#!/usr/bin/env python3
"""illum against Mitsuba 3 at equal spp, the two interleaved in one run (issue #13).

    source tests/mitsuba/setup.sh
    python3 benches/equal_spp.py [SCENE] [--width W --height H] [--spp 64] [--max-depth 8]
                                 [--repeats 5] [--env NAME=VALUE ...]

Exports SCENE (default scenes/cornell.toml) for Mitsuba (``illum export-mitsuba
--global-mode``, as tests/mitsuba/sweep_mitsuba.py does), then REPEATS times, in
turn: ``illum render --mode global`` (a process; its own printed wall time, the
render alone, without loading and building the scene) and Mitsuba's ``path``
integrator (``llvm_ad_rgb`` after its JIT warm-up, else ``scalar_rgb``) on the
same scene, size, spp and max_depth. The runs alternate so that a shared,
noisy machine slows both alike; the medians and their ratio are printed, with
the CPU's name (illum runs at the widest SIMD width the CPU has
unless ``ILLUM_SIMD`` narrows it: src/cpu.rs). ``--env`` sets a variable for
illum's runs only (e.g. ``ILLUM_SIMD=scalar``); ``--sampler`` is passed on.
"""

import argparse
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'tests' / 'mitsuba'))
import mitsuba_common as mc  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def cpu_name():
    for line in subprocess.run(['lscpu'], capture_output=True, text=True).stdout.splitlines():
        if line.startswith('Model name:'):
            return line.split(':', 1)[1].strip()
    return 'unknown CPU'


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scene', nargs='?', default='scenes/cornell.toml')
    ap.add_argument('--width', type=int, default=256)
    ap.add_argument('--height', type=int, default=256)
    ap.add_argument('--spp', type=int, default=64)
    ap.add_argument('--max-depth', type=int, default=8)
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--sampler', default=None, help="illum's --sampler (default: illum's default)")
    ap.add_argument('--env', action='append', default=[], help='NAME=VALUE for illum only')
    args = ap.parse_args()

    variant = mc.setup()
    illum = ROOT / 'target' / 'release' / 'illum'
    scene_path = Path(args.scene).resolve()
    out = ROOT / 'out' / 'equal_spp'
    out.mkdir(parents=True, exist_ok=True)
    xml = mc.export(scene_path, out / 'mitsuba_export')
    scene = mc.load(xml, args.width, args.height, args.max_depth)
    env = dict(os.environ)
    for item in args.env:
        name, _, value = item.partition('=')
        env[name] = value
    cmd = [str(illum), 'render', str(scene_path), '--mode', 'global', '--width', str(args.width),
           '--height', str(args.height), '--spp', str(args.spp), '--max-depth', str(args.max_depth),
           '-o', str(out / 'illum.exr')]
    if args.sampler:
        cmd += ['--sampler', args.sampler]

    ours, theirs = [], []
    for _ in range(args.repeats):
        run = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
        # illum's summary line: "SECONDS s, RAYS rays, ..." (warnings go to stderr).
        summary = re.search(r'^([0-9.]+) s, [0-9]+ rays', run.stdout + run.stderr, re.M)
        ours.append(float(summary.group(1)))
        seconds, _ = mc.time_plain(scene, args.spp, seed=3)
        theirs.append(seconds)
    a, b = statistics.median(ours), statistics.median(theirs)
    print(f'{cpu_name()}, {os.cpu_count()} cores; illum {" ".join(args.env) or "(default width)"}; '
          f'Mitsuba {mc.mi.__version__} {variant}')
    print(f'{args.scene} {args.width}x{args.height}, {args.spp} spp, max_depth {args.max_depth}, '
          f'{args.repeats} interleaved runs each')
    print(f'  illum   s: {" ".join(f"{t:.3f}" for t in ours)}  median {a:.3f}')
    print(f'  Mitsuba s: {" ".join(f"{t:.3f}" for t in theirs)}  median {b:.3f}')
    print(f'  illum samples/s over Mitsuba\'s: {b / a:.2f}x')


if __name__ == '__main__':
    main()
