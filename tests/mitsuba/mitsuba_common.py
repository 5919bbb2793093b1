"""What crosscheck.py and regenerate_references.py share: the variant, the
plugins, exporting with illum, rendering a Mitsuba estimate with per-pixel
variance, and EXR files.

Per-pixel variance. Mitsuba's own ``moment`` integrator records the second
moment of the nested integrator's samples converted to XYZ, from which the
per-channel RGB variance cannot be recovered (it would need the cross
moments). ``illum_moment`` below does the same in RGB: it returns the nested
integrator's radiance and, as three AOVs, its per-channel square, so one
render gives the pixel mean m1 and second moment m2, and the unbiased
per-pixel sample variance is (m2 - m1^2) n/(n-1). In ``scalar_rgb``, where a
Python integrator is very slow, the variance comes instead from several
independent renders (seeds) of the plain ``path`` integrator: the sample
variance of their means, times the samples per render.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import drjit as dr
import mitsuba as mi

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE))

import illum_plugins  # noqa: E402


def setup():
    """Sets ``llvm_ad_rgb`` if it loads, else ``scalar_rgb``; registers the plugins. Returns the variant."""
    variant = illum_plugins.set_variant()
    illum_plugins.register()
    mi.register_integrator('illum_moment', lambda props: _moment_class()(props))
    return variant


def _moment_class():
    class MomentRGB(mi.SamplingIntegrator):
        """The nested integrator's radiance, with its per-channel square as AOVs."""

        def __init__(self, props):
            mi.SamplingIntegrator.__init__(self, props)
            self.nested = props['nested']

        def sample(self, scene, sampler, ray, medium=None, active=True):
            L, valid, _ = self.nested.sample(scene, sampler, ray, medium, active)
            return L, valid, [L[0] * L[0], L[1] * L[1], L[2] * L[2]]

        def aov_names(self):
            return ['m2.R', 'm2.G', 'm2.B']

        def traverse(self, callback):
            pass

        def to_string(self):
            return 'illum_moment'

    return MomentRGB


def cargo_build():
    """Builds illum and the comparison example (release)."""
    subprocess.run(['cargo', 'build', '--release', '--quiet', '--bin', 'illum', '--example', 'mitsuba_compare'],
                   cwd=ROOT, check=True)


def illum_binary():
    return ROOT / 'target' / 'release' / 'illum'


def compare_binary():
    return ROOT / 'target' / 'release' / 'examples' / 'mitsuba_compare'


# Mitsuba's side of every comparison is rendered with the scene moved so that
# a centre is at the origin and scaled by SCALE about it (MODEL.md, last
# paragraph), and again at 10 x SCALE to show that it has converged in scale.
SCALE = 100.0
# The centre where the camera's target is not the right one (default_centre).
CENTRES = {
    # The point of the ear's lit rim seen at the middle of 8x8 block (7, 11)
    # (pixel (60, 92)). About the camera's target, 0.052 away from it, Mitsuba's
    # offset there stays 8.94e-5 (1/k + 0.052) in scene units at any scale k,
    # enough to leave that block at |z| 6.35 against illum (k = 100) while k and
    # 10k agree; about this point Mitsuba's image there moves to illum's
    # (README, "Mitsuba cross-check", and src/crosscheck.rs).
    'tests/scenes/ear.toml': [-0.0745, 0.8775, -0.0253],
}


def placement(scene_rel):
    """(centre, scale) of Mitsuba's render of a scene (its path relative to the repository)."""
    return CENTRES.get(scene_rel) or default_centre(ROOT / scene_rel), SCALE


def default_centre(scene_toml):
    """The point Mitsuba's side is scaled about by default: the camera's target,
    the middle of what the image shows (the origin for a `matrix` camera)."""
    import tomllib
    camera = tomllib.loads(Path(scene_toml).read_text()).get('camera', {})
    return [float(x) for x in camera.get('target', [0.0, 0.0, 0.0])]


def export(scene_toml, out_dir, global_mode=True, centre=None, scale=1.0):
    """``illum export-mitsuba``; returns scene.xml's path, or raises with illum's message.

    With a centre or a scale other than 1: the scene moved so that `centre` is
    at the origin and scaled by `scale` about it (positions x scale, point and
    spot intensities x scale^2: ``illum::crosscheck::moved_and_scaled``),
    exported in the global mode by examples/mitsuba_compare.rs.
    """
    if centre is None and scale == 1:
        cmd = [str(illum_binary()), 'export-mitsuba', str(scene_toml), '-o', str(out_dir)]
        if global_mode:
            cmd.append('--global-mode')
    else:
        assert global_mode, 'a moved or scaled scene is exported in the global mode only'
        c = centre if centre is not None else [0.0, 0.0, 0.0]
        cmd = [str(compare_binary()), str(scene_toml), f'--centre={c[0]!r},{c[1]!r},{c[2]!r}',
               '--scale', repr(float(scale)), '--export-mitsuba', str(out_dir)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip())
    return Path(out_dir) / 'scene.xml'


def load(xml, width, height, max_depth, rr_depth=None):
    params = dict(width=width, height=height, max_depth=max_depth)
    if rr_depth is not None:
        params['rr_depth'] = rr_depth
    return mi.load_file(str(xml), **params)


def render_estimate(scene, variant, spp, max_depth, rr_depth, seed=0, pass_spp=None, passes_scalar=16):
    """Mean and per-pixel unbiased sample variance (float64 arrays H x W x 3) and seconds.

    llvm: passes of ``pass_spp`` samples (default: all at once, capped so that
    the wavefront stays modest) with the moment integrator. scalar: ``passes_scalar``
    independent renders of ``spp / passes_scalar`` samples each.
    """
    film = scene.sensors()[0].film()
    w, h = film.size()
    start = time.perf_counter()
    if variant.startswith('scalar'):
        k = max(2, passes_scalar)
        per = max(1, spp // k)
        means = []
        for i in range(k):
            means.append(np.array(mi.render(scene, spp=per, seed=seed * 1000 + i), dtype=np.float64)[:, :, :3])
        means = np.stack(means)
        mean = means.mean(axis=0)
        # Variance of a pass mean, times the samples per pass: a per-sample variance.
        var = means.var(axis=0, ddof=1) * per
        return mean, var, per * k, time.perf_counter() - start
    integrator = mi.load_dict({'type': 'illum_moment',
                               'nested': {'type': 'path', 'max_depth': int(max_depth), 'rr_depth': int(rr_depth)}})
    if pass_spp is None:
        pass_spp = max(1, min(spp, (1 << 24) // (w * h)))
    passes = max(1, -(-spp // pass_spp))
    m1 = np.zeros((h, w, 3))
    m2 = np.zeros((h, w, 3))
    for i in range(passes):
        img = np.array(mi.render(scene, integrator=integrator, spp=pass_spp, seed=seed * 1000 + i), dtype=np.float64)
        m1 += img[:, :, 0:3]
        m2 += img[:, :, 3:6]
    n = pass_spp * passes
    m1 /= passes
    m2 /= passes
    var = np.maximum(m2 - m1 * m1, 0.0) * n / (n - 1)
    return m1, var, n, time.perf_counter() - start


def time_plain(scene, spp, seed=0):
    """Seconds for a plain ``path`` render at ``spp``, after the same call once untimed: Dr.Jit
    compiles a kernel per (spp, seed), and its compilation is not Mitsuba's rendering time."""
    np.array(mi.render(scene, spp=spp, seed=seed))  # waits for the kernel, unlike dr.eval
    start = time.perf_counter()
    img = mi.render(scene, spp=spp, seed=seed)
    dr.eval(img)
    np.array(img)
    return time.perf_counter() - start, np.array(img, dtype=np.float64)[:, :, :3]


def write_exr(path, array):
    """A float32 RGB EXR."""
    mi.Bitmap(np.ascontiguousarray(array, dtype=np.float32), mi.Bitmap.PixelFormat.RGB).write(str(path))


def read_exr(path):
    return np.array(mi.Bitmap(str(path)), dtype=np.float64)[:, :, :3]


def variance_path(mean_exr):
    """NAME.exr -> NAME.var.exr (illum's crosscheck::variance_path)."""
    p = Path(mean_exr)
    return p.with_name(p.stem + '.var.exr')


def compare_with_illum(scene_toml, reference_exr, reference_spp, width, height, spp, max_depth, seed=1,
                       save=None, centre=None, scale=1.0):
    """Runs the Rust comparison (examples/mitsuba_compare.rs): illum's global
    mode against the reference, the same test as tests/mitsuba_references.rs.
    With a centre or a scale, illum renders the scene moved and scaled as
    ``export`` moves and scales it (to show that illum's image does not change).
    illum renders with the independent sampler, said explicitly (illum's default is
    Sobol): the z-scores take its noise from the per-pixel sample variance, which is
    the variance of a pixel's mean for independent samples only."""
    import json
    cmd = [str(compare_binary()), str(scene_toml), '--reference', str(reference_exr),
           '--reference-spp', str(reference_spp), '--width', str(width), '--height', str(height),
           '--spp', str(spp), '--max-depth', str(max_depth), '--seed', str(seed),
           '--sampler', 'independent']
    if centre is not None or scale != 1:
        c = centre if centre is not None else [0.0, 0.0, 0.0]
        cmd += [f'--centre={c[0]!r},{c[1]!r},{c[2]!r}', '--scale', repr(float(scale))]
    if save is not None:
        cmd += ['--save', str(save)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip())
    return json.loads(p.stdout)


def compare_images(scene_toml, candidate_exr, candidate_spp, reference_exr, reference_spp):
    """Two stored estimates (each with its NAME.var.exr) by the same block
    z-test (examples/mitsuba_compare.rs --candidate); returns its JSON, with
    ``worst_block_change`` (``illum::crosscheck::worst_block_change``)."""
    import json
    cmd = [str(compare_binary()), str(scene_toml), '--reference', str(reference_exr),
           '--reference-spp', str(reference_spp), '--candidate', str(candidate_exr),
           '--candidate-spp', str(candidate_spp)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip())
    return json.loads(p.stdout)


def render_at_scale(scene_toml, centre, scale, work, width, height, max_depth, spp, variant, seed, exr):
    """Mitsuba's estimate of the scene moved by -centre and scaled by `scale`
    (``export``), written to `exr` and its .var.exr; returns (spp, seconds, scene)."""
    xml = export(scene_toml, Path(work) / f'scale_{scale:g}', centre=centre, scale=scale)
    sc = load(xml, width, height, max_depth)
    mean, var, n, seconds = render_estimate(sc, variant, spp, max_depth, 5, seed=seed)
    write_exr(exr, mean)
    write_exr(variance_path(exr), var)
    return n, seconds, sc


def converged_in_scale(scene_toml, centre, scale, work, width, height, max_depth, spp, variant, seed, exr):
    """Mitsuba's side where its ray offset is negligible (MODEL.md, last paragraph).

    Renders the scene moved by -centre and scaled by `scale` into `exr` (the
    reference), and again at 10 x `scale` with another seed into
    NAME.scale10.exr, and compares the two by the block z-test: Mitsuba has
    converged in scale when they agree within noise. Returns a dict: spp,
    seconds (the reference's), scene (the loaded reference scene), converged,
    and check (the comparison's JSON).
    """
    n, seconds, sc = render_at_scale(scene_toml, centre, scale, work, width, height, max_depth, spp,
                                     variant, seed, exr)
    exr10 = Path(exr).with_name(Path(exr).stem + '.scale10.exr')
    n10, _, _ = render_at_scale(scene_toml, centre, 10 * scale, work, width, height, max_depth, spp,
                                variant, seed + 500, exr10)
    check = compare_images(scene_toml, exr10, n10, exr, n)
    return {'spp': n, 'seconds': seconds, 'scene': sc, 'converged': check['passes'], 'check': check}
