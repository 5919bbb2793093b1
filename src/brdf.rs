//! The Phong reflectance in its two readings (MODEL.md, "Materials"), and the
//! sampling of the physical one for the global mode (MODEL.md, "Local and
//! global modes").
//!
//! Notation as in MODEL.md: n the unit shading normal already flipped to the
//! side of v, l the unit direction to the light, v the unit direction to the
//! eye, r = 2(l·n)n − l, cos θ = l·n, cos φ = r·v.

use crate::lanes::{self, F32s, V3s};
use crate::scene::{Material, Rgb};
use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

/// r = 2(l·n)n − l, the mirror of `l` about `n` (MODEL.md, Notation; the lecture's r).
#[inline]
pub fn reflect(l: Vec3, n: Vec3) -> Vec3 {
    2.0 * l.dot(n) * n - l
}

/// max(c, 0)^α, which MODEL.md defines as 0 wherever c ≤ 0, also for α = 0.
#[inline]
pub fn cos_pow(c: f32, alpha: f32) -> f32 {
    if c <= 0.0 {
        0.0
    } else {
        c.min(1.0).powf(alpha)
    }
}

/// The specular lobe's normalisation (α+2)/(2π), which makes the lobe's
/// cosine-weighted integral at normal incidence equal to 1 (MODEL.md, physical reading).
#[inline]
pub fn specular_normalisation(alpha: f32) -> f32 {
    (alpha + 2.0) * (0.5 * FRAC_1_PI)
}

/// A cosine below which `cos_pow(c, α)` is exactly 0 in f32: c^α < 2⁻¹⁵²
/// there, under half the smallest subnormal, so `powf` returns 0 (its error
/// is far below that margin). 2^(−152/α), rounded down; 0 for α = 0, where
/// cos^α is 1.
fn zero_below(alpha: f32) -> f32 {
    let t = (-152.0 / alpha as f64).exp2();
    let rounded = t as f32;
    if rounded as f64 > t {
        rounded.next_down()
    } else {
        rounded
    }
}

/// A material prepared for shading, once per material at world build
/// (`World::materials`): the scene's [`Material`] (read through `Deref`) and
/// the constants of its reflectance, so that shading a point computes only
/// what depends on the point.
#[derive(Clone, Debug)]
pub struct SurfaceMaterial {
    material: Material,
    /// kd/π, the physical reading's diffuse term.
    pub(crate) diffuse: Rgb,
    /// ks ≠ 0: only then is there a specular term to evaluate.
    pub(crate) specular: bool,
    /// (α+2)/(2π) (`specular_normalisation`).
    pub(crate) normalisation: f32,
    /// Where cos^α φ is 0 in f32 (`zero_below`).
    pub(crate) zero_below: f32,
    /// `specular_lobe_probability`, and the parts of `phong_pdf` and
    /// `sample_phong` that do not depend on the directions:
    /// 1 − p_s, p_s·(α+1)/(2π) and 1/(α+1).
    lobe: Option<f32>,
    /// p_s > 0: sampling can pick the specular lobe.
    samples_specular: bool,
    diffuse_pdf_scale: f32,
    specular_pdf_scale: f32,
    inverse_exponent: f32,
    /// Le > 0 (`Material::is_emissive`).
    emissive: bool,
}

impl SurfaceMaterial {
    pub fn new(material: &Material) -> SurfaceMaterial {
        let (kd, ks, alpha) = (material.kd, material.ks, material.shininess);
        let lobe = specular_lobe_probability(material);
        let p_spec = lobe.unwrap_or(0.0);
        SurfaceMaterial {
            material: material.clone(),
            diffuse: kd * FRAC_1_PI,
            specular: ks != Rgb::ZERO,
            normalisation: specular_normalisation(alpha),
            zero_below: zero_below(alpha),
            lobe,
            samples_specular: p_spec > 0.0,
            diffuse_pdf_scale: 1.0 - p_spec,
            specular_pdf_scale: p_spec * (alpha + 1.0) * (0.5 * FRAC_1_PI),
            inverse_exponent: 1.0 / (alpha + 1.0),
            emissive: material.is_emissive(),
        }
    }

    /// No specular term and no specular sampling (ks = 0): the BRDF is
    /// kd/π and its sampling cosine-weighted, which the wavefront's lanes
    /// run for a batch made only of such materials.
    #[inline]
    pub fn is_diffuse_only(&self) -> bool {
        !self.specular && !self.samples_specular
    }

    /// The share of the diffuse lobe in BRDF sampling, 1 − p_s.
    #[inline]
    pub(crate) fn diffuse_pdf_scale(&self) -> f32 {
        self.diffuse_pdf_scale
    }

    /// Le > 0: the object is an area light.
    #[inline]
    pub fn is_emissive(&self) -> bool {
        self.emissive
    }

    /// kd = ks = 0 (or channel means that round to 0): nothing is
    /// reflected, and there is no lobe to sample (`specular_lobe_probability`
    /// is `None`). The `_above` functions and `eval_toward`/`sample_toward`
    /// are for the other materials.
    #[inline]
    pub fn is_black(&self) -> bool {
        self.lobe.is_none()
    }

    /// max(c, 0)^α (`cos_pow`), skipping `powf` where the result is 0.
    #[inline]
    fn cos_pow(&self, c: f32) -> f32 {
        if c < self.zero_below {
            0.0
        } else {
            cos_pow(c, self.material.shininess)
        }
    }
}

impl std::ops::Deref for SurfaceMaterial {
    type Target = Material;
    fn deref(&self) -> &Material {
        &self.material
    }
}

/// The physical reading: f_r(l, v) = kd/π + ks·(α+2)/(2π)·max(r·v, 0)^α
/// (Lafortune and Willems 1994; Mitsuba 0.6's `phong`). Zero unless l and v
/// are both on the side of n.
#[inline]
pub fn phong_brdf(m: &SurfaceMaterial, n: Vec3, l: Vec3, v: Vec3) -> Rgb {
    if l.dot(n) <= 0.0 || v.dot(n) <= 0.0 {
        return Rgb::ZERO;
    }
    phong_brdf_above(m, n, l, v)
}

/// `phong_brdf` where l and v are known to lie on the side of n. Without a
/// specular term, or where cos^α φ is 0, f_r is kd/π: adding ks·0 would
/// change no bit.
#[inline]
fn phong_brdf_above(m: &SurfaceMaterial, n: Vec3, l: Vec3, v: Vec3) -> Rgb {
    if !m.specular {
        return m.diffuse;
    }
    let lobe = m.cos_pow(reflect(l, n).dot(v));
    if lobe == 0.0 {
        return m.diffuse;
    }
    m.diffuse + m.ks * (m.normalisation * lobe)
}

/// The radiance reflected toward v from light arriving along l, for one light
/// whose incident intensity (A·S·I, or E for a directional light) is given
/// per term: `diffuse` is I_d, `specular` is I_s (equal unless a classic light
/// gives them apart).
///
/// - physical: I·f_r(l, v)·max(l·n, 0)
/// - classic: kd·I_d·max(l·n, 0) + ks·I_s·max(r·v, 0)^α, the specular term
///   only where l·n > 0 (MODEL.md: OpenGL's fixed pipeline)
#[inline]
pub fn reflected(
    classic: bool,
    m: &SurfaceMaterial,
    n: Vec3,
    l: Vec3,
    v: Vec3,
    diffuse: Rgb,
    specular: Rgb,
) -> Rgb {
    let cos_theta = l.dot(n);
    if cos_theta <= 0.0 {
        return Rgb::ZERO;
    }
    if classic {
        let lit = m.kd * diffuse * cos_theta;
        if !m.specular {
            return lit + Rgb::ZERO;
        }
        let lobe = m.cos_pow(reflect(l, n).dot(v));
        if lobe == 0.0 {
            // ks·I_s·0 is 0 unless I_s overflowed f32; the term is then
            // dropped either way (NaN before, now the lit part alone).
            return lit + Rgb::ZERO;
        }
        lit + m.ks * specular * lobe
    } else {
        if v.dot(n) <= 0.0 {
            return Rgb::ZERO;
        }
        phong_brdf_above(m, n, l, v) * diffuse * cos_theta
    }
}

/// Probability of picking the specular lobe when sampling: proportional to the
/// channel means of kd and ks (MODEL.md). `None` for a black material.
#[inline]
pub fn specular_lobe_probability(m: &Material) -> Option<f32> {
    let d = m.kd.element_sum() / 3.0;
    let s = m.ks.element_sum() / 3.0;
    if d + s <= 0.0 {
        None
    } else {
        Some(s / (d + s))
    }
}

/// An orthonormal basis (t, b, n) around the unit vector n (Duff et al.
/// 2017): one lane of `lanes::basis`, the one formula.
#[inline]
pub fn basis(n: Vec3) -> (Vec3, Vec3) {
    let (t, b) = lanes::basis(V3s::from_vec3s(&[n]));
    (t.lane(0), b.lane(0))
}

/// The direction at polar angle acos(`cos`) and azimuth 2π·`u` about `axis`:
/// one lane of `lanes::direction_about` (its sine and cosine are
/// `lanes::sin_cos_turns`, a polynomial, so that the wavefront's lanes of
/// every width give this bit for bit).
#[inline]
pub(crate) fn direction_about(axis: Vec3, cos: f32, u: f32) -> Vec3 {
    lanes::direction_about(V3s::from_vec3s(&[axis]), F32s([cos]), F32s([u])).lane(0)
}

/// Density (per solid angle) of `sample_phong` choosing `l`:
/// p_d·cos θ/π + p_s·(α+1)/(2π)·max(l·r_v, 0)^α, with r_v the mirror of v;
/// zero below the surface.
#[inline]
pub fn phong_pdf(m: &SurfaceMaterial, n: Vec3, v: Vec3, l: Vec3) -> f32 {
    let cos_theta = l.dot(n);
    if m.lobe.is_none() || cos_theta <= 0.0 || v.dot(n) <= 0.0 {
        return 0.0;
    }
    phong_pdf_above(m, n, v, l, cos_theta)
}

/// `phong_pdf` where v·n > 0 and cos θ = l·n > 0 are known, for a material
/// that is not black.
#[inline]
fn phong_pdf_above(m: &SurfaceMaterial, n: Vec3, v: Vec3, l: Vec3, cos_theta: f32) -> f32 {
    let mut pdf = m.diffuse_pdf_scale * cos_theta * FRAC_1_PI;
    if m.samples_specular {
        pdf += m.specular_pdf_scale * m.cos_pow(reflect(v, n).dot(l));
    }
    pdf
}

/// Samples a direction l for the physical Phong BRDF seen from v: the diffuse
/// lobe (cosine-weighted) or the specular lobe (∝ cos^α φ about the mirror of
/// v) with the probabilities of `specular_lobe_probability`. A specular sample
/// below the surface is rejected (`None`), as in Mitsuba 0.6. `u0` picks the
/// lobe, (`u1`, `u2`) the direction.
#[inline]
pub fn sample_phong(
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    u0: f32,
    u1: f32,
    u2: f32,
) -> Option<Vec3> {
    if m.lobe.is_none() || v.dot(n) <= 0.0 {
        return None;
    }
    sample_phong_above(m, n, v, u0, u1, u2).map(|(l, _)| l)
}

/// `sample_phong` where v·n > 0 is known, for a material that is not black;
/// with l its cos θ = l·n > 0.
#[inline]
fn sample_phong_above(
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    u0: f32,
    u1: f32,
    u2: f32,
) -> Option<(Vec3, f32)> {
    let l = if m.lobe.is_some_and(|p_spec| u0 < p_spec) {
        // cos φ = u^(1/(α+1)) has density (α+1)/(2π)·cos^α φ per solid angle.
        let cos_phi = u1.powf(m.inverse_exponent);
        direction_about(reflect(v, n), cos_phi, u2)
    } else {
        // Cosine-weighted: cos θ = sqrt(1 − u) has density cos θ/π.
        direction_about(n, (1.0 - u1).sqrt(), u2)
    };
    let cos_theta = l.dot(n);
    (cos_theta > 0.0).then_some((l, cos_theta))
}

/// The physical BRDF toward a light sample, for the path tracer's next-event
/// estimation: f_r(l, v), cos θ = l·n and the density `phong_pdf` of BRDF
/// sampling choosing l, or `None` where f_r·cos θ is 0. As `phong_brdf` and
/// `phong_pdf` bit for bit, where v·n > 0 (the caller's to check: nothing
/// is reflected elsewhere) and the material is not black.
#[inline]
pub fn eval_toward(m: &SurfaceMaterial, n: Vec3, v: Vec3, l: Vec3) -> Option<(Rgb, f32, f32)> {
    let cos_theta = l.dot(n);
    if cos_theta <= 0.0 {
        return None;
    }
    let f = phong_brdf_above(m, n, l, v);
    if f == Rgb::ZERO {
        return None;
    }
    Some((f, cos_theta, phong_pdf_above(m, n, v, l, cos_theta)))
}

/// A direction sampled for the path's next segment.
#[derive(Clone, Copy, Debug)]
pub struct PhongSample {
    pub l: Vec3,
    /// `phong_pdf` of l, > 0.
    pub pdf: f32,
    /// f_r(l, v)·cos θ/pdf, the throughput's factor.
    pub weight: Rgb,
}

/// `sample_phong` with the density and the weight of its sample (as
/// `phong_pdf` and `phong_brdf` give them, bit for bit); `None` where the
/// sample is rejected or its density is not positive. Where v·n > 0 (the
/// caller's to check) and the material is not black.
#[inline]
pub fn sample_toward(
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    u0: f32,
    u1: f32,
    u2: f32,
) -> Option<PhongSample> {
    let (l, cos_theta) = sample_phong_above(m, n, v, u0, u1, u2)?;
    let pdf = phong_pdf_above(m, n, v, l, cos_theta);
    if !(pdf > 0.0) {
        return None;
    }
    let weight = phong_brdf_above(m, n, l, v) * (cos_theta / pdf);
    Some(PhongSample { l, pdf, weight })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    fn material(kd: f32, ks: f32, alpha: f32) -> SurfaceMaterial {
        SurfaceMaterial::new(&Material {
            name: "test".into(),
            ka: Vec3::splat(kd),
            kd: Vec3::splat(kd),
            ks: Vec3::splat(ks),
            shininess: alpha,
            emission: Vec3::ZERO,
        })
    }

    #[test]
    fn reflection_of_l_about_n() {
        // l at 45° in the xz plane mirrors to the other side: r = 2(l·n)n − l.
        let n = Vec3::Z;
        let l = Vec3::new(1.0, 0.0, 1.0).normalize();
        let r = reflect(l, n);
        assert!((r - Vec3::new(-1.0, 0.0, 1.0).normalize()).length() < 1e-6);
        assert!((r.length() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn lambert_term_is_kd_over_pi_times_cos_theta() {
        let m = material(0.6, 0.0, 1.0);
        let n = Vec3::Z;
        let l = Vec3::new(0.0, (60f32).to_radians().sin(), (60f32).to_radians().cos());
        let out = reflected(false, &m, n, l, Vec3::Z, Vec3::ONE, Vec3::ONE);
        // 0.6/π · cos 60° = 0.095493
        assert!((out.x - 0.6 / PI * 0.5).abs() < 1e-7, "{out}");
        // classic: kd·cos θ = 0.3
        let out = reflected(true, &m, n, l, Vec3::Z, Vec3::ONE, Vec3::ONE);
        assert!((out.x - 0.3).abs() < 1e-7);
        // light below the surface: nothing, in both readings
        let below = Vec3::new(0.0, 0.6, -0.8);
        assert_eq!(
            reflected(false, &m, n, below, Vec3::Z, Vec3::ONE, Vec3::ONE),
            Vec3::ZERO
        );
        assert_eq!(
            reflected(true, &m, n, below, Vec3::Z, Vec3::ONE, Vec3::ONE),
            Vec3::ZERO
        );
    }

    #[test]
    fn specular_term_and_its_normalisation() {
        // α = 10, v at 20° off the mirror direction of l.
        let m = material(0.0, 0.5, 10.0);
        let n = Vec3::Z;
        let l = Vec3::new((30f32).to_radians().sin(), 0.0, (30f32).to_radians().cos());
        let mirror = reflect(l, n);
        let v = direction_about(mirror, (20f32).to_radians().cos(), 0.0);
        let cos_phi = (20f32).to_radians().cos();
        let f = phong_brdf(&m, n, l, v);
        let expect = 0.5 * (12.0 / (2.0 * PI)) * cos_phi.powf(10.0);
        assert!((f.x - expect).abs() < 1e-5 * expect, "{} vs {expect}", f.x);
        // classic: ks·cos^α φ with no normalisation and no cos θ.
        let c = reflected(true, &m, n, l, v, Vec3::ONE, Vec3::ONE);
        assert!((c.x - 0.5 * cos_phi.powf(10.0)).abs() < 1e-5);
        assert!((specular_normalisation(0.0) - 1.0 / PI).abs() < 1e-7);
        assert!((specular_normalisation(98.0) - 100.0 / (2.0 * PI)).abs() < 1e-5);
    }

    #[test]
    fn cos_pow_is_zero_at_and_below_zero_also_for_alpha_zero() {
        assert_eq!(cos_pow(0.0, 0.0), 0.0);
        assert_eq!(cos_pow(-0.1, 0.0), 0.0);
        assert_eq!(cos_pow(0.5, 0.0), 1.0);
        assert_eq!(cos_pow(0.5, 2.0), 0.25);
        assert!(cos_pow(0.999_999, 1e6).is_finite());
    }

    /// The shortcut of `SurfaceMaterial::cos_pow` changes no bit: below
    /// `zero_below(α)` powf gives exactly 0, for shininess from 0 to 10⁶.
    #[test]
    fn cos_pow_shortcut_is_exact() {
        for alpha in [
            0.0f32, 0.5, 1.0, 2.0, 8.889_798, 12.416_324, 250.0, 818.02, 1e4, 1e6,
        ] {
            let m = material(0.1, 0.5, alpha);
            let t = zero_below(alpha);
            assert!(
                (0.0..1.0).contains(&t) && (alpha > 0.0 || t == 0.0),
                "α {alpha}: {t}"
            );
            if alpha > 0.0 {
                assert_eq!(t.powf(alpha), 0.0, "α {alpha}");
            }
            // Every cosine near the threshold, and a grid over [−1, 1].
            let mut c = t;
            for _ in 0..4096 {
                c = c.next_down();
                assert_eq!(m.cos_pow(c).to_bits(), cos_pow(c, alpha).to_bits());
            }
            for i in 0..=20_000 {
                let c = i as f32 / 10_000.0 - 1.0;
                assert_eq!(
                    m.cos_pow(c).to_bits(),
                    cos_pow(c, alpha).to_bits(),
                    "α {alpha} c {c}"
                );
            }
        }
    }

    /// MODEL.md identity 3: classic = physical with kd scaled by π and the
    /// specular term's (α+2)/(2π)·cos θ factor removed. For every geometry,
    /// classic(kd, ks) = physical(π·kd, 0) + physical(0, ks)·2π/((α+2)·cos θ).
    #[test]
    fn identity_3_classic_is_physical_with_the_stated_conversion() {
        let n = Vec3::Z;
        for (lt, vt, alpha) in [(10f32, 40f32, 5f32), (50.0, 20.0, 30.0), (70.0, 65.0, 1.0)] {
            let l = Vec3::new(lt.to_radians().sin(), 0.0, lt.to_radians().cos());
            let v = Vec3::new(
                -vt.to_radians().sin() * 0.8,
                vt.to_radians().sin() * 0.6,
                vt.to_radians().cos(),
            )
            .normalize();
            let classic = reflected(
                true,
                &material(0.4, 0.3, alpha),
                n,
                l,
                v,
                Vec3::ONE,
                Vec3::ONE,
            );
            let diffuse_pi = material(0.4 * PI, 0.0, alpha);
            let spec = material(0.0, 0.3, alpha);
            let cos_theta = l.dot(n);
            let physical = reflected(false, &diffuse_pi, n, l, v, Vec3::ONE, Vec3::ONE)
                + reflected(false, &spec, n, l, v, Vec3::ONE, Vec3::ONE)
                    / (specular_normalisation(alpha) * cos_theta);
            assert!(
                (classic - physical).length() < 1e-5,
                "{classic} vs {physical}"
            );
        }
    }

    #[test]
    fn pdf_integrates_to_one_over_the_hemisphere() {
        // Midpoint rule in (cos θ, azimuth) over the upper hemisphere.
        let n = Vec3::Z;
        for (alpha, kd, ks, view) in [
            (1.0f32, 0.5, 0.5, 0.0f32),
            (30.0, 0.2, 0.7, 40.0),
            (200.0, 0.0, 0.9, 10.0),
        ] {
            let m = material(kd, ks, alpha);
            let v = Vec3::new(view.to_radians().sin(), 0.0, view.to_radians().cos());
            let (nc, nphi) = (1500, 1500);
            let mut sum = 0.0f64;
            for i in 0..nc {
                let c = (i as f32 + 0.5) / nc as f32;
                for j in 0..nphi {
                    let l = direction_about(n, c, (j as f32 + 0.5) / nphi as f32);
                    sum += phong_pdf(&m, n, v, l) as f64;
                }
            }
            let integral = sum * 2.0 * std::f64::consts::PI / (nc * nphi) as f64;
            // The specular lobe loses the part of its cone that falls below the
            // surface (rejected samples), so the integral is ≤ 1; at normal
            // view and moderate α the loss is tiny.
            assert!(integral <= 1.0 + 2e-3, "α {alpha}: {integral}");
            if view < 20.0 {
                assert!(integral > 0.99, "α {alpha}: {integral}");
            }
        }
    }

    /// Wilson–Hilferty: the chi-square quantile with `k` degrees of freedom
    /// exceeded with probability `p`.
    fn chi2_quantile(k: f64, p: f64) -> f64 {
        let z = crate::stats::two_sided_z(2.0 * p);
        k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
    }

    /// Pearson's chi-square test of `sample_phong` against `phong_pdf`
    /// (Mitsuba's chi2 test of its BSDFs): the hemisphere in 20 bands of
    /// cos θ × 40 sectors of φ about n, plus one bin for rejected samples
    /// (probability 1 − ∫ pdf). Expected counts from the pdf by an 8×8
    /// midpoint rule per bin; bins expecting fewer than 5 are pooled. The
    /// test fails at level 1e-3 per case.
    #[test]
    fn sampling_matches_the_pdf_chi_square() {
        let n = Vec3::Z;
        let mut rng = crate::rng::Rng::new(11, 0, 0);
        for (kd, ks, alpha, view_deg) in [
            (0.5f32, 0.0f32, 1.0f32, 30.0f32),
            (0.5, 0.5, 1.0, 0.0),
            (0.3, 0.6, 10.0, 45.0),
            (0.1, 0.8, 50.0, 70.0),
            (0.0, 0.9, 5.0, 80.0),
        ] {
            let m = material(kd, ks, alpha);
            let v = Vec3::new(
                view_deg.to_radians().sin(),
                0.0,
                view_deg.to_radians().cos(),
            );
            let (nz, nphi) = (20usize, 40usize);
            let samples = 200_000usize;
            let mut observed = vec![0f64; nz * nphi + 1];
            for _ in 0..samples {
                match sample_phong(&m, n, v, rng.next_f32(), rng.next_f32(), rng.next_f32()) {
                    Some(l) => {
                        let iz = ((l.z * nz as f32) as usize).min(nz - 1);
                        let phi = l.y.atan2(l.x).rem_euclid(2.0 * PI);
                        let ip = ((phi / (2.0 * PI) * nphi as f32) as usize).min(nphi - 1);
                        observed[iz * nphi + ip] += 1.0;
                    }
                    None => observed[nz * nphi] += 1.0,
                }
            }
            // Expected: ∫ pdf dω over each bin, dω = dz dφ.
            let mut expected = vec![0f64; nz * nphi + 1];
            let sub = 8;
            for iz in 0..nz {
                for ip in 0..nphi {
                    let mut sum = 0.0f64;
                    for a in 0..sub {
                        for b in 0..sub {
                            let z = (iz as f32 + (a as f32 + 0.5) / sub as f32) / nz as f32;
                            let phi = (ip as f32 + (b as f32 + 0.5) / sub as f32) / nphi as f32
                                * 2.0
                                * PI;
                            let r = (1.0 - z * z).max(0.0).sqrt();
                            let l = Vec3::new(r * phi.cos(), r * phi.sin(), z);
                            sum += phong_pdf(&m, n, v, l) as f64;
                        }
                    }
                    let area = (1.0 / nz as f64) * (2.0 * std::f64::consts::PI / nphi as f64);
                    expected[iz * nphi + ip] = sum / (sub * sub) as f64 * area * samples as f64;
                }
            }
            let accepted: f64 = expected.iter().sum();
            expected[nz * nphi] = (samples as f64 - accepted).max(0.0);
            // Pool the sparse bins into one.
            let (mut chi2, mut dof) = (0.0f64, 0usize);
            let (mut pool_o, mut pool_e) = (0.0f64, 0.0f64);
            for (o, e) in observed.iter().zip(&expected) {
                if *e < 5.0 {
                    pool_o += o;
                    pool_e += e;
                } else {
                    chi2 += (o - e) * (o - e) / e;
                    dof += 1;
                }
            }
            if pool_e >= 5.0 {
                chi2 += (pool_o - pool_e) * (pool_o - pool_e) / pool_e;
                dof += 1;
            } else {
                assert!(
                    pool_o <= 20.0,
                    "{pool_o} samples where the pdf expects {pool_e}"
                );
            }
            let limit = chi2_quantile((dof - 1) as f64, 1e-3);
            assert!(
                chi2 < limit,
                "kd {kd} ks {ks} α {alpha} view {view_deg}°: χ² = {chi2:.1} ≥ {limit:.1} ({dof} bins)"
            );
        }
    }

    /// The sample weight f·cos θ/pdf that the path tracer uses
    /// (`sample_toward`, checked against `phong_brdf`, `phong_pdf` and
    /// `eval_toward` bit for bit on every sample) is an unbiased estimate of
    /// the directional albedo ∫ f cos θ dω (computed here by quadrature):
    /// eval, pdf and sampling agree. Its standard error comes
    /// from the weights' own variance (4σ). For a diffuse material the
    /// weight is exactly kd.
    #[test]
    fn sample_weight_estimates_the_albedo() {
        let n = Vec3::Z;
        let mut rng = crate::rng::Rng::new(5, 0, 0);
        for (kd, ks, alpha, view_deg) in [
            (0.6f32, 0.0f32, 1.0f32, 20.0f32),
            (0.3, 0.6, 10.0, 45.0),
            (0.1, 0.8, 100.0, 60.0),
        ] {
            let m = material(kd, ks, alpha);
            let v = Vec3::new(
                view_deg.to_radians().sin(),
                0.0,
                view_deg.to_radians().cos(),
            );
            let count = 200_000;
            let (mut sum, mut sum2) = (0.0f64, 0.0f64);
            for _ in 0..count {
                let (u0, u1, u2) = (rng.next_f32(), rng.next_f32(), rng.next_f32());
                let sampled = sample_phong(&m, n, v, u0, u1, u2);
                // The path tracer's entry points are these functions bit
                // for bit: the same direction, pdf and weight, and toward
                // it the same f, cos θ and pdf.
                let toward = sample_toward(&m, n, v, u0, u1, u2);
                assert_eq!(toward.map(|s| s.l), sampled, "sample_toward's direction");
                if let Some(s) = toward {
                    let (f, pdf) = (phong_brdf(&m, n, s.l, v), phong_pdf(&m, n, v, s.l));
                    assert_eq!(s.pdf.to_bits(), pdf.to_bits(), "sample_toward's pdf");
                    assert_eq!(s.weight, f * (s.l.dot(n) / pdf), "sample_toward's weight");
                    let (ef, cos, epdf) = eval_toward(&m, n, v, s.l).expect("f·cos θ > 0");
                    assert_eq!(
                        (ef, cos.to_bits(), epdf.to_bits()),
                        (f, s.l.dot(n).to_bits(), pdf.to_bits())
                    );
                }
                if let Some(l) = sampled {
                    let w = (phong_brdf(&m, n, l, v).x * l.dot(n) / phong_pdf(&m, n, v, l)) as f64;
                    if ks == 0.0 {
                        assert!((w - kd as f64).abs() < 1e-5, "diffuse weight {w}");
                    }
                    sum += w;
                    sum2 += w * w;
                }
            }
            let mean = sum / count as f64;
            let se = ((sum2 / count as f64 - mean * mean) / count as f64).sqrt();
            let (nc, nphi) = (2000, 800);
            let mut albedo = 0.0f64;
            for i in 0..nc {
                let c = (i as f32 + 0.5) / nc as f32;
                for j in 0..nphi {
                    let l = direction_about(n, c, (j as f32 + 0.5) / nphi as f32);
                    albedo += (phong_brdf(&m, n, l, v).x * c) as f64;
                }
            }
            albedo *= 2.0 * std::f64::consts::PI / (nc * nphi) as f64;
            assert!(
                (mean - albedo).abs() < 4.0 * se.max(1e-9) + 1e-4 * albedo,
                "α {alpha}: sampled {mean} ± {se} vs quadrature {albedo}"
            );
        }
    }
}
