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
    let cos_phi = cos_phi.clamp(-1.0, 1.0);
    let cutoff = cutoff_deg.to_radians();
    if cos_phi < cutoff.cos() {
        return 0.0;
    }
    let falloff = if exponent == 0.0 {
        1.0
    } else {
        cos_phi.max(0.0).powf(exponent)
    };
    let ramp = match beam_width_deg {
        Some(beam) if cos_phi < beam.to_radians().cos() => {
            let beam = beam.to_radians();
            ((cutoff - cos_phi.acos()) / (cutoff - beam)).clamp(0.0, 1.0)
        }
        _ => 1.0,
    };
    falloff * ramp
}

/// The light arriving at `p` from `light`, or `None` where it sends none
/// (outside a spot's cone, at the light's own position, an ambient light).
pub fn sample_light(light: &Light, p: Vec3) -> Option<LightSample> {
    let from_position = |position: Vec3| {
        let to_light = position - p;
        let distance = to_light.length();
        (distance > 0.0 && distance.is_finite()).then(|| (to_light / distance, distance))
    };
    let sample = |dir, distance, scale: f32, i: Rgb, d: &Option<Rgb>, s: &Option<Rgb>| {
        if !(scale > 0.0 && scale.is_finite()) {
            return None;
        }
        Some(LightSample {
            dir,
            distance,
            intensity: i * scale,
            diffuse: d.unwrap_or(i) * scale,
            specular: s.unwrap_or(i) * scale,
        })
    };
    match light {
        Light::Ambient { .. } => None,
        Light::Point {
            position,
            intensity,
            attenuation: abc,
            diffuse,
            specular,
        } => {
            let (dir, distance) = from_position(*position)?;
            sample(
                dir,
                distance,
                attenuation(*abc, distance),
                *intensity,
                diffuse,
                specular,
            )
        }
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
        } => {
            let (dir, distance) = from_position(*position)?;
            // φs is measured at the light, between its axis and P − P0 = −dir.
            let s = spot_factor(direction.dot(-dir), *cutoff, *exponent, *beam_width);
            sample(
                dir,
                distance,
                s * attenuation(*abc, distance),
                *intensity,
                diffuse,
                specular,
            )
        }
        Light::Directional {
            direction,
            irradiance,
            diffuse,
            specular,
        } => sample(
            -*direction,
            f32::INFINITY,
            1.0,
            *irradiance,
            diffuse,
            specular,
        ),
    }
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
        let s = sample_light(&light, Vec3::ZERO).unwrap();
        assert_eq!(s.dir, Vec3::Y);
        assert_eq!(s.distance, 2.0);
        assert_eq!(s.intensity, Vec3::splat(2.0));
        // At the light's own position there is no direction: no light.
        assert!(sample_light(&light, Vec3::new(0.0, 2.0, 0.0)).is_none());
    }

    #[test]
    fn directional_light_comes_from_minus_its_direction() {
        let light = Light::Directional {
            direction: Vec3::new(0.0, -1.0, 0.0),
            irradiance: Vec3::new(1.0, 2.0, 3.0),
            diffuse: None,
            specular: Some(Vec3::ONE),
        };
        let s = sample_light(&light, Vec3::new(5.0, 0.0, -7.0)).unwrap();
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
            sample_light(&light, Vec3::ZERO).unwrap().intensity,
            Vec3::splat(10.0)
        );
        // At 20° off axis on the plane y = 0: d = 1/cos 20°, S = cos² 20°, A = cos² 20°.
        let p = Vec3::new((20f32).to_radians().tan(), 0.0, 0.0);
        let c2 = (20f32).to_radians().cos().powi(2);
        let i = sample_light(&light, p).unwrap().intensity.x;
        assert!((i - 10.0 * c2 * c2).abs() < 1e-4, "{i}");
        // Outside the cone: nothing.
        assert!(sample_light(&light, Vec3::new(1.0, 0.0, 0.0)).is_none());
    }
}
