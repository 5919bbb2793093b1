"""Mitsuba 3 plugins for what illum has and Mitsuba 3 does not (MODEL.md, the
table "Mitsuba equivalents"):

- ``illum_phong``: the physical modified Phong BRDF of Lafortune and Willems
  (Mitsuba 0.6's ``phong``, dropped in Mitsuba 3), one-sided (the exporter
  wraps it in ``twosided``, as every illum surface reflects on both sides):

      f(wi, wo) = kd/pi + ks (alpha+2)/(2 pi) max(r.wo, 0)^alpha,  r = mirror of wi,

  sampled as illum samples it: the specular lobe with probability
  mean(ks) / (mean(kd) + mean(ks)), cos^alpha about the mirror direction with
  pdf (alpha+1)/(2 pi) cos^alpha, else cosine-weighted; a specular sample
  below the surface is rejected (zero weight), as in Mitsuba 0.6. pdf() is
  the mixture of both lobes.

- ``illum_spot``: the spot light of MODEL.md: intensity I, cone half-angle
  ``cutoff_angle`` (degrees) about ``direction``, falloff cos^e(phi) inside the
  cone and, with ``beam_width``, Mitsuba's linear ramp (in the angle) from
  ``beam_width`` to ``cutoff_angle``; without it no ramp (Mitsuba's own ``spot``
  has no cos^e and defaults beam_width to 3/4 of the cutoff). A delta light:
  I S(phi) / d^2 at distance d.

``register()`` registers both for the current variant (call it after
``mi.set_variant``). ``python3 tests/mitsuba/illum_plugins.py`` runs their
numerical self-tests (``self_test()``).
"""

import math
import sys

import drjit as dr
import mitsuba as mi


def _mean3(c):
    return (float(c[0]) + float(c[1]) + float(c[2])) / 3.0


def _zeros(cls, like):
    """A zero-initialised ``cls`` as wide as ``like`` (JIT variants), or a default one (scalar)."""
    if mi.variant().startswith('scalar'):
        return cls()
    return dr.zeros(cls, dr.width(like))


def _cos_pow(c, alpha):
    """max(c, 0)^alpha, 0 wherever c <= 0 (also for alpha = 0), as illum's cos_pow."""
    return dr.select(c > 0, dr.power(dr.minimum(c, 1.0), alpha), 0.0)


def spot_factor(cos_phi, cutoff_deg, exponent, beam_width_deg):
    """S(phi) of MODEL.md, as illum's ``lights::spot_factor``, in drjit arithmetic."""
    cos_phi = dr.clip(cos_phi, -1.0, 1.0)
    cutoff = math.radians(cutoff_deg)
    if exponent == 0.0:
        falloff = dr.full(mi.Float, 1.0, dr.width(cos_phi)) if dr.width(cos_phi) > 1 else mi.Float(1.0)
    else:
        falloff = dr.power(dr.maximum(cos_phi, 0.0), exponent)
    if beam_width_deg is not None and beam_width_deg < cutoff_deg:
        beam = math.radians(beam_width_deg)
        ramp = dr.clip((cutoff - dr.acos(cos_phi)) / (cutoff - beam), 0.0, 1.0)
        falloff = dr.select(cos_phi < math.cos(beam), falloff * ramp, falloff)
    return dr.select(cos_phi < math.cos(cutoff), 0.0, falloff)


def _plugin_classes():
    """The plugin classes, defined for the current variant (mi.BSDF and
    mi.Emitter exist only once a variant is set)."""

    class PhongBSDF(mi.BSDF):
        """The physical modified Phong BRDF (illum's ``brdf.rs``)."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.kd = mi.ScalarColor3f(props.get('kd', mi.ScalarColor3d(0.5, 0.5, 0.5)))
            self.ks = mi.ScalarColor3f(props.get('ks', mi.ScalarColor3d(0.0, 0.0, 0.0)))
            self.alpha = float(props.get('shininess', 1.0))
            d, s = _mean3(self.kd), _mean3(self.ks)
            self.p_spec = s / (d + s) if d + s > 0 else 0.0
            diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
            glossy = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
            self.m_components = [diffuse, glossy]
            self.m_flags = diffuse | glossy

        def _f_cos_pdf(self, si, wo, active):
            cos_i = mi.Frame3f.cos_theta(si.wi)
            cos_o = mi.Frame3f.cos_theta(wo)
            ok = active & (cos_i > 0) & (cos_o > 0)
            cos_phi = dr.dot(mi.reflect(si.wi), wo)
            lobe = _cos_pow(cos_phi, self.alpha)
            f = mi.Color3f(self.kd) * dr.inv_pi + mi.Color3f(self.ks) * ((self.alpha + 2.0) * 0.5 * dr.inv_pi * lobe)
            pdf = (1.0 - self.p_spec) * cos_o * dr.inv_pi + self.p_spec * (self.alpha + 1.0) * 0.5 * dr.inv_pi * lobe
            value = dr.select(ok, f * cos_o, 0.0)
            pdf = dr.select(ok, pdf, 0.0)
            return value, pdf

        def sample(self, ctx, si, sample1, sample2, active=True):
            use_spec = sample1 < self.p_spec
            wo_diffuse = mi.warp.square_to_cosine_hemisphere(sample2)
            cos_phi = dr.power(sample2.x, 1.0 / (self.alpha + 1.0))
            sin_phi = dr.safe_sqrt(1.0 - cos_phi * cos_phi)
            s, c = dr.sincos(dr.two_pi * sample2.y)
            local = mi.Vector3f(c * sin_phi, s * sin_phi, cos_phi)
            wo_spec = mi.Frame3f(mi.reflect(si.wi)).to_world(local)
            wo = dr.normalize(dr.select(use_spec, wo_spec, wo_diffuse))
            value, pdf = self._f_cos_pdf(si, wo, active)
            ok = pdf > 0
            bs = _zeros(mi.BSDFSample3f, wo)
            bs.wo = wo
            bs.pdf = pdf
            bs.eta = 1.0
            bs.sampled_type = dr.select(use_spec, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                        mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
            bs.sampled_component = dr.select(use_spec, mi.UInt32(1), mi.UInt32(0))
            return bs, dr.select(ok, value / dr.select(ok, pdf, 1.0), 0.0)

        def eval(self, ctx, si, wo, active=True):
            return self._f_cos_pdf(si, wo, active)[0]

        def pdf(self, ctx, si, wo, active=True):
            return self._f_cos_pdf(si, wo, active)[1]

        def eval_pdf(self, ctx, si, wo, active=True):
            return self._f_cos_pdf(si, wo, active)

        def traverse(self, callback):
            pass

        def parameters_changed(self, keys):
            pass

        def to_string(self):
            return f'illum_phong[kd={list(self.kd)}, ks={list(self.ks)}, shininess={self.alpha}]'


    class SpotEmitter(mi.Emitter):
        """MODEL.md's spot: I cos^e(phi) ramp(phi) / d^2 inside the cone."""

        def __init__(self, props):
            mi.Emitter.__init__(self, props)
            p = props['position']
            d = props['direction']
            self.position = mi.ScalarPoint3f(float(p[0]), float(p[1]), float(p[2]))
            n = math.sqrt(sum(float(x) ** 2 for x in d))
            self.axis = mi.ScalarVector3f(float(d[0]) / n, float(d[1]) / n, float(d[2]) / n)
            self.intensity = mi.ScalarColor3f(props['intensity'])
            self.cutoff = float(props.get('cutoff_angle', 20.0))
            self.exponent = float(props.get('exponent', 0.0))
            self.beam_width = float(props['beam_width']) if 'beam_width' in props else None
            self.m_flags = mi.EmitterFlags.DeltaPosition

        def _radiant(self, to_point):
            """Intensity toward `to_point` (P - P0, not normalised) over d^2."""
            dist2 = dr.squared_norm(to_point)
            cos_phi = dr.dot(mi.Vector3f(self.axis), to_point) * dr.rsqrt(dist2)
            s = spot_factor(cos_phi, self.cutoff, self.exponent, self.beam_width)
            return mi.Color3f(self.intensity) * (s / dist2)

        def sample_direction(self, it, sample, active=True):
            ds = _zeros(mi.DirectionSample3f, it.p)
            ds.p = mi.Point3f(self.position)
            ds.n = mi.Normal3f(0.0)
            ds.time = it.time
            ds.pdf = 1.0
            ds.delta = True
            ds.emitter = self if mi.variant().startswith('scalar') else mi.EmitterPtr(self)
            d = ds.p - it.p
            ds.dist = dr.norm(d)
            ds.d = d / ds.dist
            return ds, dr.select(active, self._radiant(it.p - ds.p), 0.0)

        def pdf_direction(self, it, ds, active=True):
            return mi.Float(0.0)

        def eval_direction(self, it, ds, active=True):
            return dr.select(active, self._radiant(it.p - ds.p), 0.0)

        def eval(self, si, active=True):
            return mi.Color3f(0.0)

        def sample_position(self, time, sample, active=True):
            ps = _zeros(mi.PositionSample3f, time)
            ps.p = mi.Point3f(self.position)
            ps.time = time
            ps.pdf = 1.0
            ps.delta = True
            return ps, mi.Float(1.0)

        def pdf_position(self, ps, active=True):
            return mi.Float(0.0)

        def bbox(self):
            return mi.ScalarBoundingBox3f(self.position)

        def traverse(self, callback):
            pass

        def parameters_changed(self, keys):
            pass

        def to_string(self):
            return (f'illum_spot[position={list(self.position)}, direction={list(self.axis)}, '
                    f'cutoff={self.cutoff}, exponent={self.exponent}, beam_width={self.beam_width}]')


    return PhongBSDF, SpotEmitter


def register():
    """Registers ``illum_phong`` and ``illum_spot`` for the current variant."""
    phong, spot = _plugin_classes()
    mi.register_bsdf('illum_phong', lambda props: phong(props))
    mi.register_emitter('illum_spot', lambda props: spot(props))


# ----------------------------------------------------------------------------
# Self-tests: python3 tests/mitsuba/illum_plugins.py

def _phong(kd, ks, alpha):
    return mi.load_dict({'type': 'illum_phong', 'kd': mi.ScalarColor3d(kd, kd, kd),
                         'ks': mi.ScalarColor3d(ks, ks, ks), 'shininess': alpha})


def _si(n, theta_deg):
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    t = math.radians(theta_deg)
    si.wi = mi.Vector3f(math.sin(t), 0.0, math.cos(t))
    return si


def _hemisphere_grid(n):
    """Midpoint grid in (cos theta, phi) over the upper hemisphere: directions and d(omega)."""
    i = dr.arange(mi.UInt32, n * n)
    u = (mi.Float(i % n) + 0.5) / n
    v = (mi.Float(i // n) + 0.5) / n
    cos_t = u
    sin_t = dr.safe_sqrt(1 - cos_t * cos_t)
    s, c = dr.sincos(dr.two_pi * v)
    return mi.Vector3f(c * sin_t, s * sin_t, cos_t), 2 * math.pi / (n * n)


_COUNTS = {'passed': 0, 'failed': 0}


def _check(name, ok, detail):
    print(f"  {'ok  ' if ok else 'FAIL'} {name}: {detail}")
    _COUNTS['passed' if ok else 'failed'] += 1
    return ok


def self_test():
    """The plugins' numerical checks; returns True when all pass."""
    ok = True
    ctx = mi.BSDFContext()
    print('illum_phong:')
    # 1. The formula, against a direct transcription at fixed directions.
    b = _phong(0.3, 0.6, 20.0)
    t_i, t_o = math.radians(30), math.radians(25)
    si = dr.zeros(mi.SurfaceInteraction3f, 1)
    si.wi = mi.Vector3f(math.sin(t_i), 0, math.cos(t_i))
    wo = mi.Vector3f(-math.sin(t_o), 0, math.cos(t_o))
    cos_phi = math.cos(t_i - t_o)
    expect = (0.3 / math.pi + 0.6 * 22 / (2 * math.pi) * cos_phi ** 20) * math.cos(t_o)
    got = b.eval(ctx, si, wo)[0][0]
    ok &= _check('eval = (kd/pi + ks (a+2)/(2pi) cos^a phi) cos theta_o', abs(got - expect) < 1e-5 * expect,
                 f'{got:.7f} vs {expect:.7f}')
    for kd, ks, alpha, theta in [(0.5, 0.5, 1.0, 0.0), (0.2, 0.7, 30.0, 40.0), (0.0, 0.9, 200.0, 10.0), (0.1, 0.8, 60.0, 20.0),
                                 (0.8, 0.1, 5.0, 75.0)]:
        b = _phong(kd, ks, alpha)
        n = 1500
        wo, dw = _hemisphere_grid(n)
        si = _si(n * n, theta)
        pdf = b.pdf(ctx, si, wo)
        integral = dr.sum(pdf)[0] * dw
        # 2. pdf integrates to 1; the specular lobe loses what falls below the
        #    surface (rejected samples), so at grazing incidence it is < 1.
        label = f'kd {kd} ks {ks} alpha {alpha} theta_i {theta}'
        if theta <= 40:
            ok &= _check(f'pdf integrates to 1 ({label})', abs(integral - 1) < 5e-3, f'{integral:.5f}')
        else:
            ok &= _check(f'pdf integrates to <= 1 ({label})', integral <= 1 + 2e-3, f'{integral:.5f}')
        # 3. Energy: with kd + ks <= 1 the albedo is <= 1 at normal-ish incidence.
        albedo = dr.sum(b.eval(ctx, si, wo)[0])[0] * dw
        if theta <= 10:
            ok &= _check(f'albedo <= 1 ({label})', albedo <= 1 + 5e-3, f'{albedo:.5f}')
        # 4. The sample weight is eval/pdf.
        m = 100000
        sampler = mi.load_dict({'type': 'independent'})
        sampler.seed(7, m)
        si = _si(m, theta)
        bs, weight = b.sample(ctx, si, sampler.next_1d(), sampler.next_2d())
        value, pdf = b.eval_pdf(ctx, si, bs.wo)
        valid = weight[0] > 0
        expect_w = dr.select(valid, value[0] / dr.select(valid, pdf, 1), 0)
        err = dr.max(dr.abs(weight[0] - expect_w) / dr.maximum(expect_w, 1e-3))[0]
        ok &= _check(f'sample weight = eval/pdf ({label})', err < 1e-4, f'max rel. error {err:.2e}')
        # 5. Sampling matches pdf: Mitsuba's own chi-square test.
        from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
        t = math.radians(theta)
        sample_func, pdf_func = BSDFAdapter('illum_phong', {
            'type': 'illum_phong', 'kd': mi.ScalarColor3d(kd, kd, kd), 'ks': mi.ScalarColor3d(ks, ks, ks),
            'shininess': alpha}, wi=[math.sin(t), 0, math.cos(t)])
        chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                             sample_dim=3, sample_count=1000000, res=201, ires=32)
        passed = chi2.run(significance_level=0.01, quiet=True)
        ok &= _check(f'chi-square: sampling matches pdf ({label})', passed, chi2.messages.strip().splitlines()[-1]
                     if chi2.messages else '')

    print('illum_spot:')
    # 6. The spot matches its formula, and at exponent 0 with a beam width it is Mitsuba's spot.
    pos = [0.3, 2.0, -0.4]
    axis = [0.2, -1.0, 0.1]
    an = math.sqrt(sum(a * a for a in axis))
    axis_n = [a / an for a in axis]
    n = 20000
    sampler = mi.load_dict({'type': 'independent'})
    sampler.seed(3, n)
    pts = mi.Point3f(sampler.next_1d() * 6 - 3, sampler.next_1d() * 1.5 - 1, sampler.next_1d() * 6 - 3)
    it = dr.zeros(mi.Interaction3f, n)
    it.p = pts
    for cutoff, exponent, beam in [(25.0, 0.0, None), (30.0, 10.0, None), (25.0, 50.0, None), (30.0, 5.0, 20.0),
                                   (25.0, 0.0, 15.0)]:
        props = {'type': 'illum_spot', 'position': mi.ScalarPoint3f(pos), 'direction': mi.ScalarVector3f(axis),
                 'intensity': mi.ScalarColor3d(10, 10, 10), 'cutoff_angle': cutoff, 'exponent': exponent}
        if beam is not None:
            props['beam_width'] = beam
        e = mi.load_dict(props)
        ds, spec = e.sample_direction(it, mi.Point2f(0.5))
        got = spec[0].numpy()
        px, py, pz = (pts.x.numpy(), pts.y.numpy(), pts.z.numpy())
        worst = 0.0
        lit = 0
        for k in range(n):
            v = [px[k] - pos[0], py[k] - pos[1], pz[k] - pos[2]]
            d2 = sum(x * x for x in v)
            c = max(-1.0, min(1.0, sum(v[j] * axis_n[j] for j in range(3)) / math.sqrt(d2)))
            phi = math.degrees(math.acos(c))
            if phi > cutoff:
                s = 0.0
            else:
                s = c ** exponent if exponent > 0 else 1.0
                if beam is not None and phi > beam:
                    s *= (cutoff - phi) / (cutoff - beam)
            expect = 10 * s / d2
            lit += expect > 0
            # Points within 0.01 degrees of the cutoff may fall either way in f32.
            if abs(phi - cutoff) > 1e-2:
                # Relative to I/d^2: near the cutoff S -> 0 and f32's acos sets the error.
                worst = max(worst, abs(got[k] - expect) * d2 / 10)
        label = f'cutoff {cutoff} exponent {exponent} beam_width {beam}'
        ok &= _check(f'I S(phi)/d^2 ({label})', worst < 1e-5 and lit > 100, f'max error {worst:.1e} of I/d^2, {lit} lit points')
        if exponent == 0.0 and beam is not None:
            up = [1, 0, 0]
            native = mi.load_dict({'type': 'spot', 'intensity': {'type': 'rgb', 'value': [10, 10, 10]},
                                   'cutoff_angle': cutoff, 'beam_width': beam,
                                   'to_world': mi.ScalarTransform4f().look_at(
                                       origin=pos, target=[pos[j] + axis_n[j] for j in range(3)], up=up)})
            _, spec_native = native.sample_direction(it, mi.Point2f(0.5))
            d2 = dr.squared_norm(pts - mi.Point3f(pos))
            diff = dr.max(dr.abs(spec_native[0] - spec[0]) * d2 / 10)[0]
            ok &= _check(f"= Mitsuba's spot ({label})", diff < 1e-5, f'max difference {diff:.1e} of I/d^2')
        pdf = e.pdf_direction(it, ds)
        ok &= _check(f'delta light: pdf_direction = 0, ds.delta ({label})',
                     dr.all(pdf == 0) and dr.all(ds.delta), '')
    return bool(ok)


def set_variant():
    """``llvm_ad_rgb`` if it loads, else ``scalar_rgb``; returns the name.
    ``ILLUM_MITSUBA_VARIANT`` forces one (to test the fallback)."""
    import os
    forced = os.environ.get('ILLUM_MITSUBA_VARIANT')
    for v in ((forced,) if forced else ('llvm_ad_rgb', 'scalar_rgb')):
        try:
            mi.set_variant(v)
            return v
        except Exception as e:  # noqa: BLE001 - any failure to load means: try the next
            print(f'{v} does not load here: {e}', file=sys.stderr)
    raise RuntimeError('neither llvm_ad_rgb nor scalar_rgb loads')


if __name__ == '__main__':
    variant = set_variant()
    print(f'Mitsuba {mi.__version__}, variant {variant}')
    register()
    if variant.startswith('scalar'):
        # The checks evaluate the plugins on arrays of directions at once.
        print('the self-tests need a JIT variant (llvm_ad_rgb: see README, libllvm19); not run')
        sys.exit(0)
    ok = self_test()
    print(f"illum_plugins: {_COUNTS['passed']} passed, {_COUNTS['failed']} failed")
    sys.exit(0 if ok else 1)
