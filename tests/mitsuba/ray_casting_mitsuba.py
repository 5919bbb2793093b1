#!/usr/bin/env python3
"""Mitsuba 3's ray casting on a scene, for ``benches/mitsuba_rays.sh``.

    python3 tests/mitsuba/ray_casting_mitsuba.py SCENE.toml [--rays N] [--box LO,HI] [--reps R]

Exports the scene (``illum export-mitsuba --global-mode``), loads it in
``llvm_ad_rgb`` (Embree traverses it, one wide kernel over all the rays) and
times ``Scene.ray_intersect_preliminary`` (the closest hit's distance and
primitive, what illum's ``Bvh::closest_hit`` returns) and ``Scene.ray_test``
(any hit) on N rays from points uniform in the box [LO, HI]^3, in directions
uniform on the sphere, unbounded: the distribution of
``examples/scene_rays.rs``. Each run draws new rays (so Dr.Jit cannot reuse
a result) and waits for the kernel to finish; the first run, which compiles
the kernels, is not counted; the figure is the median of the rest.
"""

import argparse
import tempfile
import time
from pathlib import Path

import drjit as dr

import mitsuba_common as mc

import mitsuba as mi


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('scene', type=Path)
    ap.add_argument('--rays', type=int, default=4_000_000)
    ap.add_argument('--box', default='-0.8,0.8')
    ap.add_argument('--reps', type=int, default=5)
    a = ap.parse_args()
    lo, hi = (float(x) for x in a.box.split(','))
    variant = mc.setup()
    with tempfile.TemporaryDirectory() as tmp:
        scene = mc.load(mc.export(a.scene, tmp), 64, 64, 8)
    n = a.rays
    closest, test, hits = [], [], 0
    for rep in range(a.reps + 1):
        rng = mi.PCG32(size=n, initstate=rep + 1)
        o = mi.Point3f(*(lo + (hi - lo) * rng.next_float32() for _ in range(3)))
        z = 2 * rng.next_float32() - 1
        phi = 2 * dr.pi * rng.next_float32()
        r = dr.sqrt(dr.maximum(1 - z * z, 0))
        ray = mi.Ray3f(o, mi.Vector3f(r * dr.cos(phi), r * dr.sin(phi), z))
        dr.eval(ray.o, ray.d)
        dr.sync_thread()
        t = time.perf_counter()
        si = scene.ray_intersect_preliminary(ray)
        count = dr.count(si.is_valid())
        dr.eval(count)
        dr.sync_thread()
        t1 = time.perf_counter() - t
        t = time.perf_counter()
        blocked = dr.count(scene.ray_test(ray))
        dr.eval(blocked)
        dr.sync_thread()
        t2 = time.perf_counter() - t
        if rep > 0:
            closest.append(n / t1 / 1e6)
            test.append(n / t2 / 1e6)
            hits = int(count[0] if hasattr(count, '__getitem__') else count)
    median = lambda v: sorted(v)[len(v) // 2]
    print(f"Mitsuba {variant} {a.scene}: {n} rays from [{lo:g}, {hi:g}]^3: closest "
          f"{median(closest):.1f} Mrays/s, any hit {median(test):.1f} Mrays/s, "
          f"{100 * hits / n:.1f} % hit")


if __name__ == '__main__':
    main()
