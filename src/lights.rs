//! Point, spot and directional lights (MODEL.md, "Lights"): the direction to
//! the light, its distance and the intensity that arrives at a point, A·S·I.
//! Ambient light has no direction and is added by the integrators directly;
//! area lights (emissive objects) are in `area_light.rs`.

use crate::scene::{Light, Rgb};
use glam::Vec3;

/// What one light delivers at a point, before the BRDF and visibility.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightSample {
    /// Unit direction from the point to the light (MODEL.md's l).
    pub dir: Vec3,
    /// Distance to the light; infinite for a directional light.
    pub distance: f32,
    /// A·S·I (point, spot) or E (directional): the physical reading's incident intensity.
    pub intensity: Rgb,
    /// The classic reading's A·S·I_d and A·S·I_s (equal to `intensity` unless the light sets them).
    pub diffuse: Rgb,
    pub specular: Rgb,
}

/// A = 1/(a + b·d + c·d²) (MODEL.md; the lecture's softened inverse square law).
/// [0, 0, 1] is the inverse square law of Mitsuba's `point`. A zero denominator
/// (d = 0 with a = 0) gives +∞, which callers treat as no contribution.
#[inline]
pub fn attenuation([a, b, c]: [f32; 3], d: f32) -> f32 {
    1.0 / (a + b * d + c * d * d)
}

/// The spot factor S (MODEL.md): with φs the angle between the axis and P − P0,
/// S = cos^e(φs)·ramp(φs) for φs ≤ θc, else 0; ramp = 1 up to θb, then
/// (θc − φs)/(θc − θb), linear in the angle as in Mitsuba's `spot`. Without a
/// beam width there is no ramp (the lecture's and OpenGL's spot). Exactly at
/// the cutoff the spot still lights (φs ≤ θc), with S = cos^e(θc) (0 with a ramp).
pub fn spot_factor(
    cos_phi: f32,
    cutoff_deg: f32,
    exponent: f32,
    beam_width_deg: Option<f32>,
) -> f32 {
    SpotCone::new(cutoff_deg, exponent, beam_width_deg).factor(cos_phi)
}

/// A spot's cone with its angles converted once, at world build: the
/// [`spot_factor`] of every shading point then costs no trigonometry inside
/// the beam.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpotCone {
    /// θc in radians, and its cosine.
    cutoff: f32,
    cos_cutoff: f32,
    exponent: f32,
    /// θb in radians and its cosine, where the spot has a ramp.
    beam: Option<(f32, f32)>,
}

impl SpotCone {
    pub fn new(cutoff_deg: f32, exponent: f32, beam_width_deg: Option<f32>) -> SpotCone {
        let cutoff = cutoff_deg.to_radians();
        SpotCone {
            cutoff,
            cos_cutoff: cutoff.cos(),
            exponent,
            beam: beam_width_deg.map(|b| (b.to_radians(), b.to_radians().cos())),
        }
    }

    /// cos θc: the spot lights nothing at cos φs below it.
    pub(crate) fn cos_cutoff(&self) -> f32 {
        self.cos_cutoff
    }

    /// S at cos φs (see [`spot_factor`]).
    #[inline]
    pub fn factor(&self, cos_phi: f32) -> f32 {
        let cos_phi = cos_phi.clamp(-1.0, 1.0);
        if cos_phi < self.cos_cutoff {
            return 0.0;
        }
        let falloff = if self.exponent == 0.0 {
            1.0
        } else {
            cos_phi.max(0.0).powf(self.exponent)
        };
        let ramp = match self.beam {
            Some((beam, cos_beam)) if cos_phi < cos_beam => {
                ((self.cutoff - cos_phi.acos()) / (self.cutoff - beam)).clamp(0.0, 1.0)
            }
            _ => 1.0,
        };
        falloff * ramp
    }

    /// ∫ S dω over the sphere of directions: the solid angle the spot lights,
    /// weighted by its factor, so that a spot of intensity I emits the power
    /// Φ = I·∫ S dω (pbrt-v4's `SpotLight::Phi`, for MODEL.md's spot). With
    /// S = cos^e φ inside θb (θc without a ramp), that part is closed form:
    /// 2π ∫₀^θb cos^e φ sin φ dφ = 2π (1 − cos^{e+1} θb)/(e + 1) (for e > 0
    /// only up to 90°: cos^e φ is 0 beyond, as `factor` takes it). The ramp
    /// from θb to θc is integrated by Simpson's rule over 256 intervals, ample
    /// for a smooth integrand that only weighs light selection. With e = 0 it
    /// has the closed form 2π [1 − (sin θc − sin θb)/(θc − θb)], which the
    /// tests check it against.
    pub fn solid_angle_weight(&self) -> f32 {
        use std::f64::consts::{FRAC_PI_2, TAU};
        let (cutoff, exponent) = (self.cutoff as f64, self.exponent as f64);
        let limit = |theta: f64| {
            if exponent > 0.0 {
                theta.min(FRAC_PI_2)
            } else {
                theta
            }
        };
        let inner = limit(self.beam.map_or(cutoff, |(beam, _)| beam as f64));
        let core = if exponent > 0.0 {
            TAU * (1.0 - inner.cos().max(0.0).powf(exponent + 1.0)) / (exponent + 1.0)
        } else {
            TAU * (1.0 - inner.cos())
        };
        let ramp = match self.beam {
            Some((beam, _)) if limit(cutoff) > beam as f64 => {
                let (a, b) = (beam as f64, limit(cutoff));
                const N: usize = 256;
                let h = (b - a) / N as f64;
                let f = |phi: f64| self.factor(phi.cos() as f32) as f64 * phi.sin();
                let inner_sum: f64 = (1..N)
                    .map(|i| f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 })
                    .sum();
                TAU * h / 3.0 * (f(a) + inner_sum + f(b))
            }
            _ => 0.0,
        };
        (core + ramp) as f32
    }
}

/// How a light's intensity falls off with distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Falloff {
    /// A = 1/d², the attenuation [0, 0, 1] (the default, Mitsuba's `point`):
    /// 0 + 0·d + 1·d·d is d·d exactly, so this is [`attenuation`] bit for bit.
    InverseSquare,
    /// A = 1/(a + b·d + c·d²).
    Attenuation([f32; 3]),
}

impl Falloff {
    fn new(abc: [f32; 3]) -> Falloff {
        if abc == [0.0, 0.0, 1.0] {
            Falloff::InverseSquare
        } else {
            Falloff::Attenuation(abc)
        }
    }

    #[inline]
    fn at(self, d: f32) -> f32 {
        match self {
            Falloff::InverseSquare => 1.0 / (d * d),
            Falloff::Attenuation(abc) => attenuation(abc, d),
        }
    }
}

/// Where a delta light's light comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Emitter {
    /// A point light, or a spot light with its cone.
    Positional {
        position: Vec3,
        falloff: Falloff,
        /// The cone's unit axis and its shape.
        spot: Option<(Vec3, SpotCone)>,
    },
    /// Light from the unit direction `to_light` (minus the light's direction).
    Directional { to_light: Vec3 },
}

/// A point, spot or directional light prepared at world build: the scene's
/// [`Light`] matched once, its optional classic intensities resolved and its
/// spot angles converted, so that [`sample_light`] does only the per-point work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeltaLight {
    pub(crate) emitter: Emitter,
    /// I (point, spot) or E (directional).
    pub(crate) intensity: Rgb,
    /// The classic reading's I_d and I_s (`intensity` where the light leaves them out).
    pub(crate) diffuse: Rgb,
    pub(crate) specular: Rgb,
}

impl DeltaLight {
    /// `None` for an ambient light, which has no direction.
    pub fn new(light: &Light) -> Option<DeltaLight> {
        let prepared = |emitter, intensity: Rgb, d: &Option<Rgb>, s: &Option<Rgb>| DeltaLight {
            emitter,
            intensity,
            diffuse: d.unwrap_or(intensity),
            specular: s.unwrap_or(intensity),
        };
        Some(match light {
            Light::Ambient { .. } => return None,
            Light::Point {
                position,
                intensity,
                attenuation: abc,
                diffuse,
                specular,
            } => prepared(
                Emitter::Positional {
                    position: *position,
                    falloff: Falloff::new(*abc),
                    spot: None,
                },
                *intensity,
                diffuse,
                specular,
            ),
            Light::Spot {
                position,
                direction,
                intensity,
                attenuation: abc,
                cutoff,
                exponent,
                beam_width,
                diffuse,
                specular,
            } => prepared(
                Emitter::Positional {
                    position: *position,
                    falloff: Falloff::new(*abc),
                    spot: Some((*direction, SpotCone::new(*cutoff, *exponent, *beam_width))),
                },
                *intensity,
                diffuse,
                specular,
            ),
            Light::Directional {
                direction,
                irradiance,
                diffuse,
                specular,
            } => prepared(
                Emitter::Directional {
                    to_light: -*direction,
                },
                *irradiance,
                diffuse,
                specular,
            ),
        })
    }
}

impl DeltaLight {
    /// The light's power Φ, the channel mean of pbrt-v4's `Light::Phi`, for
    /// choosing lights in proportion to it (`light_sampler.rs`):
    /// - point: Φ = 4π·I (I radiant intensity, MODEL.md's point light);
    /// - spot: Φ = I·∫ S dω ([`SpotCone::solid_angle_weight`]);
    /// - directional: Φ = π r²·E, the irradiance E through the disk of radius
    ///   `scene_radius` that bounds the scene seen from the light's direction
    ///   (pbrt-v4's `DistantLight::Phi`).
    ///
    /// The attenuation [a, b, c] is left out: it is MODEL.md's (and the
    /// lecture's) softened fall-off, not part of what the light emits; with
    /// the default [0, 0, 1] this is the physical power exactly.
    pub fn power(&self, scene_radius: f32) -> f32 {
        let mean = (self.intensity.x + self.intensity.y + self.intensity.z) / 3.0;
        match self.emitter {
            Emitter::Positional { spot: None, .. } => 4.0 * std::f32::consts::PI * mean,
            Emitter::Positional {
                spot: Some((_, cone)),
                ..
            } => cone.solid_angle_weight() * mean,
            Emitter::Directional { .. } => {
                std::f32::consts::PI * scene_radius * scene_radius * mean
            }
        }
    }
}

/// The light arriving at `p` from `light`, or `None` where it sends none
/// (outside a spot's cone, at the light's own position).
#[inline(always)]
pub fn sample_light(light: &DeltaLight, p: Vec3) -> Option<LightSample> {
    let (dir, distance, scale) = match light.emitter {
        Emitter::Positional {
            position,
            falloff,
            spot,
        } => {
            let to_light = position - p;
            let distance = to_light.length();
            if !(distance > 0.0 && distance.is_finite()) {
                return None;
            }
            let dir = to_light / distance;
            let scale = match spot {
                None => falloff.at(distance),
                // φs is measured at the light, between its axis and P − P0 = −dir.
                Some((axis, cone)) => cone.factor(axis.dot(-dir)) * falloff.at(distance),
            };
            (dir, distance, scale)
        }
        Emitter::Directional { to_light } => (to_light, f32::INFINITY, 1.0),
    };
    // 0 < scale < ∞, which also refuses NaN (two comparisons, where
    // `is_finite` would classify the float).
    if !(scale > 0.0 && scale < f32::INFINITY) {
        return None;
    }
    Some(LightSample {
        dir,
        distance,
        intensity: light.intensity * scale,
        diffuse: light.diffuse * scale,
        specular: light.specular * scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attenuation_constant_linear_quadratic() {
        assert_eq!(attenuation([1.0, 0.0, 0.0], 3.0), 1.0);
        assert!((attenuation([0.0, 1.0, 0.0], 4.0) - 0.25).abs() < 1e-7);
        assert!((attenuation([0.0, 0.0, 1.0], 4.0) - 1.0 / 16.0).abs() < 1e-7);
        assert!((attenuation([1.0, 2.0, 3.0], 2.0) - 1.0 / 17.0).abs() < 1e-7);
    }

    #[test]
    fn spot_inside_at_and_beyond_the_cutoff() {
        let c = |deg: f32| deg.to_radians().cos();
        // exponent 0, no ramp: 1 inside, 1 at the cutoff, 0 beyond.
        assert_eq!(spot_factor(c(10.0), 30.0, 0.0, None), 1.0);
        assert_eq!(spot_factor(c(30.0) + 1e-7, 30.0, 0.0, None), 1.0);
        assert_eq!(spot_factor(c(30.5), 30.0, 0.0, None), 0.0);
        // exponent 10 at 20°: cos^10(20°) = 0.5368564
        assert!((spot_factor(c(20.0), 30.0, 10.0, None) - 0.536_856_4).abs() < 1e-5);
        // beam_width 20, cutoff 30: 1 inside 20°, (30 − 25)/(30 − 20) = 0.5 at 25°, 0 at 30°.
        assert_eq!(spot_factor(c(15.0), 30.0, 0.0, Some(20.0)), 1.0);
        assert!((spot_factor(c(25.0), 30.0, 0.0, Some(20.0)) - 0.5).abs() < 1e-4);
        assert!(spot_factor(c(30.0), 30.0, 0.0, Some(20.0)) < 1e-4);
        assert_eq!(spot_factor(c(31.0), 30.0, 0.0, Some(20.0)), 0.0);
    }

    #[test]
    fn point_light_is_intensity_over_distance_squared() {
        let light = Light::Point {
            position: Vec3::new(0.0, 2.0, 0.0),
            intensity: Vec3::splat(8.0),
            attenuation: [0.0, 0.0, 1.0],
            diffuse: None,
            specular: None,
        };
        let s = sample_light(&DeltaLight::new(&light).unwrap(), Vec3::ZERO).unwrap();
        assert_eq!(s.dir, Vec3::Y);
        assert_eq!(s.distance, 2.0);
        assert_eq!(s.intensity, Vec3::splat(2.0));
        // At the light's own position there is no direction: no light.
        assert!(
            sample_light(&DeltaLight::new(&light).unwrap(), Vec3::new(0.0, 2.0, 0.0)).is_none()
        );
    }

    #[test]
    fn directional_light_comes_from_minus_its_direction() {
        let light = Light::Directional {
            direction: Vec3::new(0.0, -1.0, 0.0),
            irradiance: Vec3::new(1.0, 2.0, 3.0),
            diffuse: None,
            specular: Some(Vec3::ONE),
        };
        let s = sample_light(&DeltaLight::new(&light).unwrap(), Vec3::new(5.0, 0.0, -7.0)).unwrap();
        assert_eq!(s.dir, Vec3::Y);
        assert!(s.distance.is_infinite());
        assert_eq!(s.intensity, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(s.diffuse, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(s.specular, Vec3::ONE);
    }

    #[test]
    fn spot_light_combines_cone_and_attenuation() {
        let light = Light::Spot {
            position: Vec3::new(0.0, 1.0, 0.0),
            direction: Vec3::NEG_Y,
            intensity: Vec3::splat(10.0),
            attenuation: [0.0, 0.0, 1.0],
            cutoff: 30.0,
            exponent: 2.0,
            beam_width: None,
            diffuse: None,
            specular: None,
        };
        // Straight below at distance 1: S = 1, A = 1.
        assert_eq!(
            sample_light(&DeltaLight::new(&light).unwrap(), Vec3::ZERO)
                .unwrap()
                .intensity,
            Vec3::splat(10.0)
        );
        // At 20° off axis on the plane y = 0: d = 1/cos 20°, S = cos² 20°, A = cos² 20°.
        let p = Vec3::new((20f32).to_radians().tan(), 0.0, 0.0);
        let c2 = (20f32).to_radians().cos().powi(2);
        let i = sample_light(&DeltaLight::new(&light).unwrap(), p)
            .unwrap()
            .intensity
            .x;
        assert!((i - 10.0 * c2 * c2).abs() < 1e-4, "{i}");
        // Outside the cone: nothing.
        assert!(
            sample_light(&DeltaLight::new(&light).unwrap(), Vec3::new(1.0, 0.0, 0.0)).is_none()
        );
    }
}
