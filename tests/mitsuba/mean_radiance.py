#!/usr/bin/env python3
"""Mitsuba's mean radiance of a scene, to set beside ``illum compare``'s or
``illum render``'s (README, the kitchen's comparison):

    python3 tests/mitsuba/mean_radiance.py SCENE.toml [--width 320] [--height 180]
                                           [--spp 64] [--max-depth 8]

Exports the scene as the global mode renders it (``illum export-mitsuba
--global-mode``, so materials with kd + ks > 1 are scaled as illum scales
them), renders it once with Mitsuba's ``path`` integrator (``llvm_ad_rgb``
where it loads) and prints the image's mean R, G, B.
"""

import argparse
import tempfile

import numpy as np

import mitsuba_common as mc

import mitsuba as mi


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scene')
    ap.add_argument('--width', type=int, default=320)
    ap.add_argument('--height', type=int, default=180)
    ap.add_argument('--spp', type=int, default=64)
    ap.add_argument('--max-depth', type=int, default=8)
    args = ap.parse_args()
    variant = mc.setup()
    mc.cargo_build()
    with tempfile.TemporaryDirectory() as work:
        xml = mc.export(args.scene, work)
        scene = mc.load(xml, args.width, args.height, args.max_depth)
        img = np.array(mi.render(scene, spp=args.spp), dtype=np.float64)[:, :, :3]
    mean = img.reshape(-1, 3).mean(axis=0)
    print(f'{args.scene} ({variant}, {args.width}x{args.height}, {args.spp} spp, max_depth {args.max_depth}): '
          f'mean radiance {mean[0]:.4f} {mean[1]:.4f} {mean[2]:.4f}')


if __name__ == '__main__':
    main()
