//! Light selection for the global mode's next-event estimation: at each path
//! vertex the path tracer picks ONE light, delta (point, spot, directional)
//! and area lights together, with a probability mass function p(light), and
//! divides what that light delivers by p(light). The estimator stays unbiased
//! for any p that is positive wherever a light can contribute (MODEL.md,
//! "Local and global modes": the global mode estimates the same integral as
//! Mitsuba's `path`, which picks one emitter uniformly), and a vertex costs
//! one shadow ray whatever the number of lights.
//!
//! Strategies ([`Strategy`]):
//! - `Bvh` (the default): pbrt-v4's `BVHLightSampler` (`light_sampler/bvh.rs`):
//!   a hierarchy over the lights, walked from the root choosing each child
//!   in proportion to a bound on what its lights send to the shading point
//!   (power over squared distance, emission cones, the receiver's cosine);
//!   directional lights beside it. Spatial: near lights that face the point
//!   are chosen more often, lights that cannot reach it never. O(log n).
//! - `Power`: p ∝ the light's power Φ, as pbrt-v4's
//!   `PowerLightSampler` (point 4π·I, spot I·∫S dω, directional π r²·E over
//!   the disk bounding the scene, area π·Le·area; `DeltaLight::power`,
//!   `AreaLight::power`). Where every power is 0 or one is not finite, it
//!   falls back to the uniform choice, as pbrt-v4 does for all-zero powers.
//! - `Uniform`: p = 1/n, Mitsuba 3's choice.
//! - `EveryLight`: the estimator illum had before: every light at every
//!   vertex, p = 1 for each. A benchmark switch only (`ILLUM_LIGHT_SAMPLER=all`),
//!   kept so that `benches/many_lights.sh` can compare against it in one binary.
//!
//! The default was chosen by measurement (README, "Many lights"): on the
//! 64-light scene the BVH sampler's per-sample variance is 1/6 of the power
//! sampler's and 1/12 of the uniform choice's, for about 1.5× their time a
//! sample; on the spot-lit scene of `tests/global_mode.rs` the power sampler
//! is the worst of the three (a spot's power is small, its intensity not).
//!
//! `ILLUM_LIGHT_SAMPLER=bvh|power|uniform|all` picks the strategy for a whole
//! process (read once; an unknown value is ignored with one warning).
//!
//! `Power` and `Uniform` select in O(log n): a binary search over the
//! cumulative distribution; `Bvh` in O(log n) too, a walk down its tree.
//! [`LightSampler::pmf`] is O(1), for the MIS weight of a BRDF-sampled ray
//! that hits an area light: its light-sampling density is p(light) times the
//! light's own density in solid angle.

mod bvh;

use crate::area_light::AreaLight;
use crate::lights::DeltaLight;
pub use bvh::BvhLightSampler;
use glam::Vec3;
use std::sync::OnceLock;

/// One of the world's lights: `Delta(i)` is `World::lights[i]`, `Area(i)`
/// is `World::area_lights[i]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightRef {
    Delta(u32),
    Area(u32),
}

/// Where a light is chosen for: the path vertex's position and its shading
/// normal (flipped to the side of v). The MIS weight of a BRDF-sampled ray
/// that hits an area light asks [`LightSampler::pmf`] at the vertex the ray
/// left from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadingPoint {
    pub p: Vec3,
    pub n: Vec3,
}

/// How the light of a vertex is chosen (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    Bvh,
    Power,
    Uniform,
    /// Every light at every vertex (benchmark switch; see the module doc).
    EveryLight,
}

impl Strategy {
    /// The name `ILLUM_LIGHT_SAMPLER` takes.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Bvh => "bvh",
            Strategy::Power => "power",
            Strategy::Uniform => "uniform",
            Strategy::EveryLight => "all",
        }
    }

    fn parse(name: &str) -> Option<Strategy> {
        match name.trim().to_ascii_lowercase().as_str() {
            "bvh" => Some(Strategy::Bvh),
            "power" => Some(Strategy::Power),
            "uniform" => Some(Strategy::Uniform),
            "all" | "every" => Some(Strategy::EveryLight),
            _ => None,
        }
    }

    /// The default strategy (chosen by `benches/many_lights.sh`; README, "Many lights").
    pub const DEFAULT: Strategy = Strategy::Bvh;

    /// [`Strategy::DEFAULT`] unless `ILLUM_LIGHT_SAMPLER` names another;
    /// read once per process.
    pub fn chosen() -> Strategy {
        static CHOSEN: OnceLock<Strategy> = OnceLock::new();
        *CHOSEN.get_or_init(|| match std::env::var("ILLUM_LIGHT_SAMPLER") {
            Err(_) => Strategy::DEFAULT,
            Ok(value) => Strategy::parse(&value).unwrap_or_else(|| {
                eprintln!(
                    "warning: ILLUM_LIGHT_SAMPLER={value:?} is not bvh, power, uniform or all; using {}",
                    Strategy::DEFAULT.name()
                );
                Strategy::DEFAULT
            }),
        })
    }
}

/// The distribution over the world's lights, built once with the world.
#[derive(Clone, Debug)]
pub struct LightSampler {
    strategy: Strategy,
    /// How many delta lights come first in the index space (then the area lights).
    delta_count: u32,
    /// p(light) for index i (delta lights, then area lights); sums to 1.
    pmf: Vec<f32>,
    /// cdf[i] = p(0) + … + p(i), the last entry exactly 1.
    cdf: Vec<f32>,
    /// The spatial sampler, under `Bvh` (then `pmf` and `cdf` are unused).
    bvh: Option<BvhLightSampler>,
}

impl LightSampler {
    /// The sampler of [`Strategy::chosen`] over `delta` and `area`;
    /// `scene_radius` bounds the scene (for a directional light's power).
    /// A scene of one light samples it at every vertex ([`Strategy::EveryLight`]):
    /// every strategy's pmf is 1 there (or 0 where it cannot reach), so the
    /// estimator is the same, and the vertex pays for no choice (on the
    /// Cornell box the choice's draw and bookkeeping cost ~10–20 % of the render).
    pub fn new(delta: &[DeltaLight], area: &[AreaLight], scene_radius: f32) -> LightSampler {
        let strategy = if delta.len() + area.len() == 1 {
            Strategy::EveryLight
        } else {
            Strategy::chosen()
        };
        LightSampler::with_strategy(strategy, delta, area, scene_radius)
    }

    pub fn with_strategy(
        strategy: Strategy,
        delta: &[DeltaLight],
        area: &[AreaLight],
        scene_radius: f32,
    ) -> LightSampler {
        let radius = if scene_radius > 0.0 && scene_radius.is_finite() {
            scene_radius
        } else {
            1.0
        };
        let n = delta.len() + area.len();
        let weights: Vec<f64> = match strategy {
            Strategy::Power => {
                let powers: Vec<f64> = delta
                    .iter()
                    .map(|l| l.power(radius) as f64)
                    .chain(area.iter().map(|l| l.power() as f64))
                    .map(|p| p.max(0.0))
                    .collect();
                let total: f64 = powers.iter().sum();
                if total > 0.0 && total.is_finite() {
                    powers
                } else {
                    vec![1.0; n]
                }
            }
            Strategy::Uniform | Strategy::EveryLight | Strategy::Bvh => vec![1.0; n],
        };
        let total: f64 = weights.iter().sum();
        let pmf: Vec<f32> = weights.iter().map(|w| (w / total) as f32).collect();
        let mut running = 0.0f64;
        let mut cdf: Vec<f32> = weights
            .iter()
            .map(|w| {
                running += w;
                (running / total) as f32
            })
            .collect();
        if let Some(last) = cdf.last_mut() {
            *last = 1.0;
        }
        LightSampler {
            strategy,
            delta_count: delta.len() as u32,
            pmf,
            cdf,
            bvh: (strategy == Strategy::Bvh).then(|| BvhLightSampler::new(delta, area)),
        }
    }

    pub fn strategy(&self) -> Strategy {
        self.strategy
    }

    /// The number of lights (delta and area).
    pub fn len(&self) -> usize {
        self.pmf.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pmf.is_empty()
    }

    /// True for the benchmark switch `ILLUM_LIGHT_SAMPLER=all`: the path
    /// tracer then samples every light and [`LightSampler::pmf`] is 1.
    pub fn samples_every_light(&self) -> bool {
        self.strategy == Strategy::EveryLight
    }

    fn light_at(&self, i: usize) -> LightRef {
        let i = i as u32;
        if i < self.delta_count {
            LightRef::Delta(i)
        } else {
            LightRef::Area(i - self.delta_count)
        }
    }

    /// One light for the shading point `at`, from `u` uniform in [0, 1),
    /// with its probability p > 0; `None` where the world has no light. The
    /// light is the first i with cdf[i] > u, which has p(i) > 0 (a
    /// zero-power light is never chosen). (`Power` and `Uniform` do not
    /// depend on `at`; `Bvh` does.)
    #[inline]
    pub fn sample(&self, at: &ShadingPoint, u: f32) -> Option<(LightRef, f32)> {
        if let Some(bvh) = &self.bvh {
            return bvh.sample(at.p, at.n, u);
        }
        let last = self.cdf.len().checked_sub(1)?;
        let i = self.cdf.partition_point(|&c| c <= u).min(last);
        let p = self.pmf[i];
        (p > 0.0).then(|| (self.light_at(i), p))
    }

    /// p(light): the probability that [`LightSampler::sample`] picks `light`
    /// at `at` (1 under `EveryLight`, where every light is sampled).
    #[inline]
    pub fn pmf(&self, at: &ShadingPoint, light: LightRef) -> f32 {
        if let Some(bvh) = &self.bvh {
            return bvh.pmf(at.p, at.n, light);
        }
        if self.strategy == Strategy::EveryLight {
            return 1.0;
        }
        let i = match light {
            LightRef::Delta(i) => i,
            LightRef::Area(i) => self.delta_count + i,
        };
        self.pmf.get(i as usize).copied().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Sphere;
    use crate::scene::Light;
    use std::f32::consts::PI;

    const AT: ShadingPoint = ShadingPoint {
        p: Vec3::ZERO,
        n: Vec3::Y,
    };

    fn point(intensity: Vec3) -> DeltaLight {
        DeltaLight::new(&Light::Point {
            position: Vec3::new(0.0, 1.0, 0.0),
            intensity,
            attenuation: [0.0, 0.0, 1.0],
            diffuse: None,
            specular: None,
        })
        .unwrap()
    }

    fn spot(intensity: f32, cutoff: f32, exponent: f32, beam_width: Option<f32>) -> DeltaLight {
        DeltaLight::new(&Light::Spot {
            position: Vec3::ZERO,
            direction: Vec3::NEG_Y,
            intensity: Vec3::splat(intensity),
            attenuation: [0.0, 0.0, 1.0],
            cutoff,
            exponent,
            beam_width,
            diffuse: None,
            specular: None,
        })
        .unwrap()
    }

    fn directional(irradiance: f32) -> DeltaLight {
        DeltaLight::new(&Light::Directional {
            direction: Vec3::NEG_Y,
            irradiance: Vec3::splat(irradiance),
            diffuse: None,
            specular: None,
        })
        .unwrap()
    }

    /// A 2 × 1 rectangle of two triangles, emitting Le = `le`.
    fn rectangle(le: Vec3) -> AreaLight {
        let (a, b, c, d) = (
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(2.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        );
        AreaLight::from_triangles("rect".into(), le, vec![[a, b, c], [a, c, d]]).unwrap()
    }

    fn sphere(le: f32, radius: f32) -> AreaLight {
        let s = Sphere {
            center: Vec3::new(0.0, 3.0, 0.0),
            radius,
            material: 0,
        };
        AreaLight::from_sphere("sphere".into(), Vec3::splat(le), s)
    }

    fn close(a: f32, b: f32, what: &str) {
        assert!((a - b).abs() <= 1e-5 * b.abs(), "{what}: {a} != {b}");
    }

    #[test]
    fn powers_match_the_formulas() {
        // Point: 4π·I, I the channel mean (1 + 2 + 3)/3 = 2: 8π.
        close(
            point(Vec3::new(1.0, 2.0, 3.0)).power(1.0),
            8.0 * PI,
            "point",
        );
        // Spot, e = 0, θc = 60°, no ramp: I·2π(1 − cos 60°) = 3π for I = 3.
        close(spot(3.0, 60.0, 0.0, None).power(1.0), 3.0 * PI, "spot e=0");
        // Spot, e = 1, θc = 90°: I·2π·(1 − 0)/2 = π.
        close(spot(1.0, 90.0, 1.0, None).power(1.0), PI, "spot e=1");
        // Spot, e = 2, θc = 30°: 2π(1 − cos³ 30°)/3 = 0.7340456.
        close(
            spot(1.0, 30.0, 2.0, None).power(1.0),
            0.734_045_6,
            "spot e=2",
        );
        // Spot with e = 0 and a ramp from θb = 30° to θc = 60° (Mitsuba's spot):
        // 2π[1 − (sin 60° − sin 30°)/(π/6)] = 1.8908805 (closed form; the
        // code integrates the ramp numerically).
        close(
            spot(1.0, 60.0, 0.0, Some(30.0)).power(1.0),
            1.890_880_5,
            "spot ramp",
        );
        // Spot with a cutoff past 90° and e = 0: 2π(1 − cos 120°) = 3π.
        close(
            spot(1.0, 120.0, 0.0, None).power(1.0),
            3.0 * PI,
            "wide spot",
        );
        // Directional: π r²·E = π·9·2 for r = 3, E = 2.
        close(directional(2.0).power(3.0), 18.0 * PI, "directional");
        // Rectangle 2 × 1, Le = 4: π·4·2 = 8π.
        close(rectangle(Vec3::splat(4.0)).power(), 8.0 * PI, "rectangle");
        // Sphere of radius 0.5, Le = 1: π·1·4π·0.25 = π².
        close(sphere(1.0, 0.5).power(), PI * PI, "sphere");
    }

    /// The five lights of `powers_match_the_formulas`, with powers 8π, 3π,
    /// 18π (delta) and 8π, π² (area).
    fn five() -> (Vec<DeltaLight>, Vec<AreaLight>) {
        (
            vec![
                point(Vec3::new(1.0, 2.0, 3.0)),
                spot(3.0, 60.0, 0.0, None),
                directional(2.0),
            ],
            vec![rectangle(Vec3::splat(4.0)), sphere(1.0, 0.5)],
        )
    }

    const FIVE: [LightRef; 5] = [
        LightRef::Delta(0),
        LightRef::Delta(1),
        LightRef::Delta(2),
        LightRef::Area(0),
        LightRef::Area(1),
    ];

    #[test]
    fn power_pmf_is_proportional_to_power_and_sums_to_one() {
        let (delta, area) = five();
        let s = LightSampler::with_strategy(Strategy::Power, &delta, &area, 3.0);
        let total = 8.0 * PI + 3.0 * PI + 18.0 * PI + 8.0 * PI + PI * PI;
        let expect = [8.0 * PI, 3.0 * PI, 18.0 * PI, 8.0 * PI, PI * PI].map(|p| p / total);
        let mut sum = 0.0;
        for (light, e) in FIVE.iter().zip(expect) {
            close(s.pmf(&AT, *light), e, &format!("{light:?}"));
            sum += s.pmf(&AT, *light);
        }
        close(sum, 1.0, "sum");
        assert_eq!(s.len(), 5);
    }

    /// u = (k + ½)/N for k < N picks each light a number of times within
    /// one of N·p (the cdf's intervals have length p), and `sample` returns
    /// the light's own pmf.
    fn assert_sampling_follows_pmf(s: &LightSampler) {
        const N: usize = 100_000;
        let mut counts = [0usize; 5];
        for k in 0..N {
            let (light, p) = s.sample(&AT, (k as f32 + 0.5) / N as f32).unwrap();
            let i = FIVE.iter().position(|l| *l == light).unwrap();
            assert_eq!(p, s.pmf(&AT, light));
            counts[i] += 1;
        }
        for (i, light) in FIVE.iter().enumerate() {
            let expect = N as f32 * s.pmf(&AT, *light);
            assert!(
                (counts[i] as f32 - expect).abs() <= 1.5,
                "{light:?}: {} samples, expected {expect}",
                counts[i]
            );
        }
        // The ends of [0, 1) pick the first and the last light.
        assert_eq!(s.sample(&AT, 0.0).unwrap().0, FIVE[0]);
        assert_eq!(s.sample(&AT, 1.0 - f32::EPSILON / 2.0).unwrap().0, FIVE[4]);
    }

    #[test]
    fn power_sampling_follows_its_pmf() {
        let (delta, area) = five();
        assert_sampling_follows_pmf(&LightSampler::with_strategy(
            Strategy::Power,
            &delta,
            &area,
            3.0,
        ));
    }

    #[test]
    fn uniform_is_one_over_n() {
        let (delta, area) = five();
        let s = LightSampler::with_strategy(Strategy::Uniform, &delta, &area, 3.0);
        for light in FIVE {
            assert_eq!(s.pmf(&AT, light), 0.2);
        }
        assert_sampling_follows_pmf(&s);
    }

    #[test]
    fn a_dark_light_is_never_chosen_and_all_dark_falls_back_to_uniform() {
        let delta = vec![point(Vec3::ZERO), point(Vec3::ONE), point(Vec3::ZERO)];
        let s = LightSampler::with_strategy(Strategy::Power, &delta, &[], 1.0);
        assert_eq!(s.pmf(&AT, LightRef::Delta(0)), 0.0);
        assert_eq!(s.pmf(&AT, LightRef::Delta(1)), 1.0);
        assert_eq!(s.pmf(&AT, LightRef::Delta(2)), 0.0);
        for k in 0..1000 {
            let u = k as f32 / 1000.0;
            assert_eq!(s.sample(&AT, u), Some((LightRef::Delta(1), 1.0)), "u = {u}");
        }
        let dark = vec![point(Vec3::ZERO), point(Vec3::ZERO)];
        let s = LightSampler::with_strategy(Strategy::Power, &dark, &[], 1.0);
        assert_eq!(s.pmf(&AT, LightRef::Delta(0)), 0.5);
        assert_eq!(s.pmf(&AT, LightRef::Delta(1)), 0.5);
    }

    #[test]
    fn no_lights_no_sample_and_every_light_has_pmf_one() {
        let s = LightSampler::with_strategy(Strategy::Power, &[], &[], 1.0);
        assert!(s.is_empty());
        assert_eq!(s.sample(&AT, 0.5), None);
        let (delta, area) = five();
        let s = LightSampler::with_strategy(Strategy::EveryLight, &delta, &area, 3.0);
        assert!(s.samples_every_light());
        for light in FIVE {
            assert_eq!(s.pmf(&AT, light), 1.0);
        }
    }

    /// The wavefront skips the choice's number where the sampler holds one
    /// light (`one_light_stage`): then no `u` changes what is chosen, at
    /// points that face the light, that do not, and behind it.
    #[test]
    fn one_light_is_chosen_whatever_u() {
        let (delta, area) = five();
        let points = [
            AT,
            ShadingPoint {
                p: Vec3::new(0.0, 3.0, 0.0),
                n: Vec3::NEG_Y,
            },
            ShadingPoint {
                p: Vec3::new(0.5, -2.0, 0.3),
                n: Vec3::NEG_Y,
            },
        ];
        let ones: [(&[DeltaLight], &[AreaLight]); 4] = [
            (&delta[0..1], &[]),
            (&delta[1..2], &[]),
            (&delta[2..3], &[]),
            (&[], &area[0..1]),
        ];
        for strategy in [Strategy::Bvh, Strategy::Power, Strategy::Uniform] {
            for (d, a) in ones {
                let s = LightSampler::with_strategy(strategy, d, a, 3.0);
                assert_eq!(s.len(), 1);
                for at in &points {
                    let first = s.sample(at, 0.0);
                    for k in 1..1000 {
                        let u = k as f32 / 1000.0;
                        assert_eq!(s.sample(at, u), first, "{strategy:?} u = {u}");
                    }
                }
            }
        }
    }

    #[test]
    fn strategy_names_round_trip() {
        for s in [
            Strategy::Bvh,
            Strategy::Power,
            Strategy::Uniform,
            Strategy::EveryLight,
        ] {
            assert_eq!(Strategy::parse(s.name()), Some(s));
        }
        assert_eq!(Strategy::parse(" Uniform "), Some(Strategy::Uniform));
        assert_eq!(Strategy::parse("tree"), None);
    }
}
