//! The path tracer's formulas that more than one stage uses, each written
//! once (MODEL.md, "Local and global modes"): the guarded sum of a path's
//! radiance, the power heuristic of its MIS weights, and the light terms of
//! next-event estimation (a delta light's, and one point of an area light's,
//! each with the shadow ray that decides whether it arrives).

use crate::area_light::AreaLight;
use crate::brdf;
use crate::brdf::SurfaceMaterial;
use crate::intersect::Ray;
use crate::lights::{DeltaLight, sample_light};
use crate::scene::Rgb;
use crate::world::{SpawnSide, mutual_ray, shadow_ray};
use glam::Vec3;

/// Adds a path's contribution unless it overflowed f32 (NaN or ∞). Only a
/// material with kd + ks ≫ 1 gets there (the throughput grows by ~kd + ks a
/// bounce; Russian roulette keeps such a path going with q = 0.95): the path
/// is ended when its throughput overflows and a non-finite term is dropped,
/// so the image stays finite (an underestimate of an estimate that f32 cannot
/// hold). MODEL.md: the physical reading scales such materials down to
/// kd + ks ≤ 1 (`Material::physical_reading`) unless `--keep-coefficients`
/// asks for the file's numbers, and warns about each.
#[inline]
pub(super) fn add(radiance: &mut Rgb, contribution: Rgb) {
    let sum = *radiance + contribution;
    if sum.is_finite() {
        *radiance = sum;
    }
}

/// Power heuristic with β = 2 (Veach 1997), for two one-sample techniques
/// (MODEL.md, "Local and global modes": the MIS of light and BRDF sampling).
#[inline]
pub(super) fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 { a2 / (a2 + b2) } else { 0.0 }
}

/// A path vertex as next-event estimation sees it: the point with its
/// error bound and geometric normal (where a shadow ray leaves from), the
/// shading normal flipped to the side of v, and v, toward the previous
/// vertex.
#[derive(Clone, Copy, Default)]
pub(super) struct Vertex {
    pub p: Vec3,
    pub p_error: Vec3,
    pub ng: Vec3,
    pub n: Vec3,
    pub v: Vec3,
}

/// The shadow ray from the vertex `at` toward the delta light `light`, with
/// what the light sends through the BRDF of `m` toward v if it reaches the
/// vertex, f·I·A·S·cos θ (MODEL.md, physical reading); `None` where it sends
/// nothing.
#[inline(always)]
pub(super) fn delta_light_ray(
    light: &DeltaLight,
    m: &SurfaceMaterial,
    at: &Vertex,
) -> Option<(Ray, Rgb)> {
    let ls = sample_light(light, at.p)?;
    let term = brdf::reflected(false, m, at.n, ls.dir, at.v, ls.intensity, ls.intensity);
    if term == Rgb::ZERO || !term.is_finite() {
        return None;
    }
    let ray = shadow_ray(
        at.p,
        at.p_error,
        at.ng,
        SpawnSide::TowardRay,
        ls.dir,
        ls.distance,
    );
    Some((ray, term))
}

/// One point on the area light `light`, chosen with probability `pmf`, from
/// the uniforms (u0, u1, u2), MIS-weighted against BRDF sampling (power
/// heuristic): f·Le·cos θ·w / p_light, where p_light = pmf·pdf_area·d²/cos
/// θ_light is the density in solid angle of the whole light-sampling
/// technique, selection included (MODEL.md, "Local and global modes").
/// `None` where the point sends nothing finite to the vertex `at`; otherwise
/// the contribution with the shadow ray to the point, `None` where the two
/// ends coincide and no ray is cast (`World::mutual_visibility` counts a ray
/// either way, and so does [`super::stages`]).
#[inline(always)]
pub(super) fn area_light_ray(
    light: &AreaLight,
    pmf: f32,
    m: &SurfaceMaterial,
    at: &Vertex,
    (u0, u1, u2): (f32, f32, f32),
) -> Option<(Option<Ray>, Rgb)> {
    let lp = light.sample_from(at.p, u0, u1, u2)?;
    let (f, cos_theta, brdf_pdf) = brdf::eval_toward(m, at.n, at.v, lp.dir)?;
    let s = lp.sample;
    let light_pdf = pmf * light.pdf_li(lp.distance_squared, lp.cos_light);
    let weight = power_heuristic(light_pdf, brdf_pdf);
    let contribution = f * light.emission * (cos_theta * weight / light_pdf);
    if !contribution.is_finite() {
        return None;
    }
    let ray = mutual_ray(
        at.p,
        at.p_error,
        at.ng,
        SpawnSide::TowardRay,
        s.p,
        s.p_error,
        s.n,
    );
    Some((ray, contribution))
}

/// The light-sampling density, in solid angle, of the point of the area
/// light `light` that a BRDF-sampled ray hit at distance `t` with cos θ_light
/// `cos_light`, where the light sampler chose `light` with probability `pmf`
/// at the vertex the ray left from: pmf·pdf_area·t²/cos θ_light, the density
/// [`area_light_ray`] gives the same point (MODEL.md, "Local and global
/// modes"), for the emission's MIS weight.
#[inline(always)]
pub(super) fn light_pdf_of_hit(light: &AreaLight, pmf: f32, t: f32, cos_light: f32) -> f32 {
    pmf * light.pdf_li(t * t, cos_light)
}
