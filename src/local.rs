//! The local illumination model (MODEL.md, "Local and global modes"): for
//! each camera ray the nearest hit, then emission, ambient, and one
//! shadow-ray-tested term per light, several samples per area light. No light
//! travels between surfaces.
//!
//! L = Le + ka·Ia + Σ_lights A·S·V·[reflected light]
//!
//! with the reflected light of the physical or classic reading (`brdf.rs`).
//! Shading modes (MODEL.md, "Shading across a triangle"):
//! - `none`: the unlit colour kd (plus Le, so lamps still show);
//! - `flat`: the model once per triangle, at its centroid with the face
//!   normal (v toward the eye from the centroid; shadow rays from the centroid);
//! - `gouraud`: the model at the three vertices (vertex normal, v toward the
//!   eye, shadow rays from each vertex), interpolated with the barycentrics;
//! - `phong`: normals interpolated, the model at the hit.
//!
//! Analytic spheres and disks have no vertices or faces: `flat` and
//! `gouraud` shade them as `phong` (MODEL.md: tessellate a sphere to see
//! flat or Gouraud shading).

use crate::area_light::{AreaLight, AreaSample};
use crate::brdf;
use crate::brdf::SurfaceMaterial;
use crate::bvh::PACKET_SIZE;
use crate::float_error::barycentric_error;
use crate::geometry::facing;
use crate::intersect::{Hit, Ray};
use crate::lights::{DeltaLight, LightSample, sample_light};
use crate::render::Settings;
use crate::sampler::Sampler;
use crate::scene::{Model, Rgb, Shading};
use crate::world::{PrimRef, SpawnSide, World, mutual_ray, shadow_ray};
use glam::Vec3;

#[cfg(target_arch = "x86_64")]
mod packet;
#[cfg(target_arch = "x86_64")]
mod surface;

/// The radiance the local model sends back along `ray` at `settings`; `rays`
/// counts the rays cast (this camera ray included).
pub fn local_radiance(
    world: &World,
    settings: &Settings,
    ray: &Ray,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    local_radiance_split(world, settings, ray, sampler, rays, &mut ())
}

/// The local model's terms along one camera ray: MODEL.md's local formula
/// `L = Le + ka·Ia + Σ_lights A·S·V·[diffuse + specular]` taken apart, for
/// `illum render --aov` and the view's terms (the lecture's terms shown one
/// at a time).
///
/// - `emission` Le, `ambient` ka·Ia;
/// - `diffuse` and `specular`: each light's term split into its two parts,
///   summed over the lights whose shadow ray is unblocked. Physical reading:
///   A·S·I·(kd/π)·cos θ and A·S·I·ks·(α+2)/(2π)·cos^α φ·cos θ; classic:
///   kd·I_d·cos θ and ks·I_s·cos^α φ (`brdf::reflected`'s two parts).
///   Shading `none` puts its unlit colour kd in `diffuse`. Flat and Gouraud
///   shading split each evaluation (at the centroid, at the vertices, the
///   vertices' terms weighed by the barycentrics as the radiance is);
/// - `visibility`: V, the shadow rays' verdict: the mean over the lights that
///   reach the point (a non-zero term before the shadow test: in front of
///   the surface, inside a spot's cone) of the fraction of that light's
///   shadow rays that are unblocked (1 ray for a point, spot or directional
///   light, `light_samples` for an area light). 1 where no light reaches the
///   point (V does not apply there: the dark comes from cos θ, not from a
///   shadow), and with `shadows = false`; 0 where the ray hits nothing.
///
/// emission + ambient + diffuse + specular is [`local_radiance`] up to f32
/// rounding (the terms are added in another order); the radiance itself is
/// computed as `local_radiance` computes it, bit for bit, and returned.
pub fn local_terms(
    world: &World,
    settings: &Settings,
    ray: &Ray,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> (Rgb, LocalTerms) {
    let mut terms = LocalTerms::default();
    let radiance = local_radiance_split(world, settings, ray, sampler, rays, &mut terms);
    (radiance, terms)
}

/// The local model's terms at one camera ray ([`local_terms`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LocalTerms {
    pub emission: Rgb,
    pub ambient: Rgb,
    pub diffuse: Rgb,
    pub specular: Rgb,
    /// V in [0, 1].
    pub visibility: f32,
}

impl LocalTerms {
    /// emission + ambient + diffuse + specular, in that order.
    pub fn sum(&self) -> Rgb {
        self.emission + self.ambient + self.diffuse + self.specular
    }
}

/// Where [`shade_point_split`] puts the terms it computes: nowhere for
/// `()` (the renderer's path: the same code as before the split), a
/// [`PointTerms`] for the terms.
pub trait TermSink {
    /// Records ka·Ia.
    fn ambient(&mut self, ambient: Rgb);
    /// Records a light's term at the point: its diffuse and specular parts
    /// (computed only here, so `()` costs nothing) if `visible`.
    fn light_term(&mut self, light: usize, visible: bool, parts: impl FnOnce() -> (Rgb, Rgb));
    /// Light `light` reaches the point with `samples` shadow rays (called
    /// before its terms).
    fn light_reaches(&mut self, light: usize, samples: u32);
}

impl TermSink for () {
    #[inline(always)]
    fn ambient(&mut self, _: Rgb) {}
    #[inline(always)]
    fn light_term(&mut self, _: usize, _: bool, _: impl FnOnce() -> (Rgb, Rgb)) {}
    #[inline(always)]
    fn light_reaches(&mut self, _: usize, _: u32) {}
}

/// The terms at one shading point, and per light the shadow rays cast
/// (`reached[j]`) and unblocked (`unblocked[j]`) for V.
#[derive(Default)]
pub struct PointTerms {
    pub ambient: Rgb,
    pub diffuse: Rgb,
    pub specular: Rgb,
    reached: Vec<u32>,
    unblocked: Vec<u32>,
}

impl PointTerms {
    fn slot(&mut self, light: usize) {
        if self.reached.len() <= light {
            self.reached.resize(light + 1, 0);
            self.unblocked.resize(light + 1, 0);
        }
    }

    /// V at the point ([`local_terms`]).
    pub fn visibility(&self) -> f32 {
        let (mut sum, mut lights) = (0.0f64, 0u32);
        for (&r, &u) in self.reached.iter().zip(&self.unblocked) {
            if r > 0 {
                sum += f64::from(u) / f64::from(r);
                lights += 1;
            }
        }
        if lights == 0 {
            1.0
        } else {
            (sum / f64::from(lights)) as f32
        }
    }
}

impl TermSink for PointTerms {
    fn ambient(&mut self, ambient: Rgb) {
        self.ambient += ambient;
    }
    fn light_term(&mut self, light: usize, visible: bool, parts: impl FnOnce() -> (Rgb, Rgb)) {
        self.slot(light);
        if visible {
            self.unblocked[light] += 1;
            let (d, s) = parts();
            self.diffuse += d;
            self.specular += s;
        }
    }
    fn light_reaches(&mut self, light: usize, samples: u32) {
        self.slot(light);
        self.reached[light] += samples;
    }
}

/// The sink of [`local_radiance_split`]: `()` or [`LocalTerms`].
pub trait RayTermSink {
    type Point: TermSink + Default;
    /// Records Le.
    fn emission(&mut self, emission: Rgb);
    /// Records a shading point's terms weighed by `w` (1 but for Gouraud's vertices).
    fn point(&mut self, w: f32, point: &Self::Point);
    /// Records shading `none`'s unlit colour.
    fn unlit(&mut self, kd: Rgb);
}

impl RayTermSink for () {
    type Point = ();
    #[inline(always)]
    fn emission(&mut self, _: Rgb) {}
    #[inline(always)]
    fn point(&mut self, _: f32, _: &()) {}
    #[inline(always)]
    fn unlit(&mut self, _: Rgb) {}
}

impl RayTermSink for LocalTerms {
    type Point = PointTerms;
    fn emission(&mut self, emission: Rgb) {
        self.emission = emission;
    }
    fn point(&mut self, w: f32, p: &PointTerms) {
        self.ambient += w * p.ambient;
        self.diffuse += w * p.diffuse;
        self.specular += w * p.specular;
        self.visibility += w * p.visibility();
    }
    fn unlit(&mut self, kd: Rgb) {
        self.diffuse = kd;
        self.visibility = 1.0;
    }
}

/// [`local_radiance`], the terms put in `terms` ([`local_terms`]).
fn local_radiance_split<T: RayTermSink>(
    world: &World,
    settings: &Settings,
    ray: &Ray,
    sampler: &mut Sampler,
    rays: &mut u64,
    terms: &mut T,
) -> Rgb {
    *rays += 1;
    let Some(hit) = world.bvh().closest_hit(ray) else {
        return Rgb::ZERO; // no environment: black, as Mitsuba without an envmap
    };
    let sp = world.surface_point(ray, &hit);
    let m = &world.materials()[sp.material as usize];
    // Le leaves the front side only (Mitsuba's `area`).
    let emitted = if sp.ng.dot(ray.dir) < 0.0 {
        m.emission
    } else {
        Rgb::ZERO
    };
    terms.emission(emitted);
    let eye = world.camera().eye;

    let triangle = match sp.prim {
        PrimRef::Triangle { mesh, tri } => Some((&world.meshes()[mesh as usize], tri as usize)),
        _ => None,
    };
    let reflected = match (settings.shading, triangle) {
        (Shading::None, _) => {
            terms.unlit(m.kd);
            m.kd
        }
        (Shading::Flat, Some((mesh, tri))) => {
            let [a, b, c] = mesh.corners(tri);
            let third = 1.0 / 3.0;
            let centroid = a * third + b * third + c * third;
            let error = barycentric_error(a, b, c, third, third, third);
            let v = (eye - centroid).normalize();
            let mut point = T::Point::default();
            let radiance = shade_point_split(
                world,
                settings,
                m,
                centroid,
                error,
                sp.ng,
                SpawnSide::TowardRay,
                sp.ng,
                v,
                sampler,
                rays,
                &mut point,
            );
            terms.point(1.0, &point);
            radiance
        }
        (Shading::Gouraud, Some((mesh, tri))) => {
            let corners = mesh.corners(tri);
            let [i, j, k] = mesh.indices[tri];
            let weights = [1.0 - sp.b1 - sp.b2, sp.b1, sp.b2];
            let mut sum = Rgb::ZERO;
            for ((corner, vertex), w) in corners.into_iter().zip([i, j, k]).zip(weights) {
                let ns = mesh.normals.as_ref().map_or(sp.ng, |n| n[vertex as usize]);
                let v = (eye - corner).normalize();
                // A vertex is exact: no rounding error to step over.
                let viewer_side = facing(sp.ng, v);
                let mut point = T::Point::default();
                sum += w * shade_point_split(
                    world,
                    settings,
                    m,
                    corner,
                    Vec3::ZERO,
                    sp.ng,
                    SpawnSide::Fixed(viewer_side),
                    ns,
                    v,
                    sampler,
                    rays,
                    &mut point,
                );
                terms.point(w, &point);
            }
            sum
        }
        _ => {
            let mut point = T::Point::default();
            let radiance = shade_point_split(
                world,
                settings,
                m,
                sp.p,
                sp.p_error,
                sp.ng,
                SpawnSide::TowardRay,
                sp.ns,
                -ray.dir,
                sampler,
                rays,
                &mut point,
            );
            terms.point(1.0, &point);
            radiance
        }
    };
    emitted + reflected
}

/// Shading normals against geometric normals (MODEL.md leaves it to
/// Mitsuba 3, and this is what Mitsuba 3 does; the path tracer follows the
/// same rule): the BRDF sees only the shading normal `ns`, flipped to the
/// side of v (Mitsuba's `twosided` flips by the sign of the shading-frame
/// cos θ of wi), and zero wherever l·n ≤ 0 in that frame. There is no test
/// against the geometric normal `ng` in the BRDF. `ng` only chooses the side a
/// shadow ray leaves from (the side facing the light, as Mitsuba's
/// `offset_p`), so a light below a facet's plane is seen only if nothing
/// blocks it: on a closed mesh the mesh itself does, and the terminator of a
/// low-poly sphere follows its facets. `tests/hard_cases.rs`
/// (`shading_normals_follow_mitsubas_rule_on_a_low_poly_sphere`) checks this
/// sample by sample.
///
/// The local model at one point at `settings`: ka·Ia plus every light's
/// shadow-tested term.
/// `p_error` bounds the rounding error of `p`'s coordinates, `ng` is the
/// geometric normal and `side` the side shadow rays start on (`SpawnSide`;
/// all three for shadow-ray origins), `ns` the shading
/// normal, flipped here to the side of `v` (every surface reflects on both
/// sides, MODEL.md, Notation).
#[allow(clippy::too_many_arguments)]
pub fn shade_point(
    world: &World,
    settings: &Settings,
    m: &SurfaceMaterial,
    p: Vec3,
    p_error: Vec3,
    ng: Vec3,
    side: SpawnSide,
    ns: Vec3,
    v: Vec3,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    shade_point_split(
        world,
        settings,
        m,
        p,
        p_error,
        ng,
        side,
        ns,
        v,
        sampler,
        rays,
        &mut (),
    )
}

/// [`shade_point`], its terms also put in `terms` (the radiance is the same
/// bit for bit: the terms are recorded beside it, not summed into it).
/// Lights are numbered delta lights first, then area lights.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn shade_point_split<T: TermSink>(
    world: &World,
    settings: &Settings,
    m: &SurfaceMaterial,
    p: Vec3,
    p_error: Vec3,
    ng: Vec3,
    side: SpawnSide,
    ns: Vec3,
    v: Vec3,
    sampler: &mut Sampler,
    rays: &mut u64,
    terms: &mut T,
) -> Rgb {
    let n = facing(ns, v);
    let classic = world.model() == Model::Classic;
    let mut radiance = m.ka * settings.ambient_of(world);
    terms.ambient(radiance);
    for (j, light) in world.lights().iter().enumerate() {
        let Some((term, ls)) = delta_light_term(classic, m, light, p, n, v) else {
            continue;
        };
        terms.light_reaches(j, 1);
        let visible = !settings.shadows
            || world.shadow_ray_visibility(p, p_error, ng, side, ls.dir, ls.distance, rays);
        if visible {
            radiance += term;
        }
        terms.light_term(j, visible, || {
            reflected_parts(classic, m, n, ls.dir, v, ls.diffuse, ls.specular)
        });
    }
    // The area lights, one at a time in order: Le·cos θ_light/d² per unit
    // area, estimated with `light_samples` uniformly placed points.
    let samples = settings.light_samples.max(1);
    for (k, light) in world.area_lights().iter().enumerate() {
        let j = world.lights().len() + k;
        for _ in 0..samples {
            let Some(AreaTerm {
                term,
                sample: s,
                dir,
                e,
            }) = area_light_sample(classic, samples, light, m, p, n, v, sampler)
            else {
                continue;
            };
            terms.light_reaches(j, 1);
            let visible = !settings.shadows
                || world.mutual_visibility(p, p_error, ng, side, s.p, s.p_error, s.n, rays);
            if visible {
                radiance += term;
            }
            terms.light_term(j, visible, || reflected_parts(classic, m, n, dir, v, e, e));
        }
    }
    radiance
}

/// `brdf::reflected`'s two parts, diffuse and specular (MODEL.md,
/// "Materials"): physical, I·(kd/π)·cos θ and I·ks·(α+2)/(2π)·cos^α φ·cos θ;
/// classic, kd·I_d·cos θ and ks·I_s·cos^α φ; both zero where cos θ ≤ 0 (and,
/// physical, where v·n ≤ 0). Their sum is `reflected` up to f32 rounding.
fn reflected_parts(
    classic: bool,
    m: &SurfaceMaterial,
    n: Vec3,
    l: Vec3,
    v: Vec3,
    diffuse: Rgb,
    specular: Rgb,
) -> (Rgb, Rgb) {
    let cos_theta = l.dot(n);
    if cos_theta <= 0.0 || (!classic && v.dot(n) <= 0.0) {
        return (Rgb::ZERO, Rgb::ZERO);
    }
    let lobe = if m.specular {
        brdf::cos_pow(brdf::reflect(l, n).dot(v), m.shininess)
    } else {
        0.0
    };
    if classic {
        (m.kd * diffuse * cos_theta, m.ks * specular * lobe)
    } else {
        // m.diffuse = kd/π, m.normalisation = (α+2)/(2π).
        (
            m.diffuse * diffuse * cos_theta,
            m.ks * (m.normalisation * lobe) * diffuse * cos_theta,
        )
    }
}

/// A point, spot or directional light's term at `p` before its shadow ray
/// (`n` the shading normal on the side of `v`), with the light's sample;
/// `None` where the term is zero (or not finite), which needs no shadow ray.
#[inline]
fn delta_light_term(
    classic: bool,
    m: &SurfaceMaterial,
    light: &DeltaLight,
    p: Vec3,
    n: Vec3,
    v: Vec3,
) -> Option<(Rgb, LightSample)> {
    let ls = sample_light(light, p)?;
    let term = brdf::reflected(classic, m, n, ls.dir, v, ls.diffuse, ls.specular);
    (term != Rgb::ZERO && term.is_finite()).then_some((term, ls))
}

/// One of an area light's `samples` terms at `p` (`n` on the side of `v`),
/// drawing its point from `sampler`, before its shadow ray: with the point
/// sampled on the light; `None` where the term is zero or not finite.
/// E = Le·cos θ_light/(d²·pdf_A·samples).
#[allow(clippy::too_many_arguments)]
#[inline]
fn area_light_term(
    classic: bool,
    samples: u32,
    light: &AreaLight,
    m: &SurfaceMaterial,
    p: Vec3,
    n: Vec3,
    v: Vec3,
    sampler: &mut Sampler,
) -> Option<(Rgb, AreaSample)> {
    area_light_sample(classic, samples, light, m, p, n, v, sampler).map(|a| (a.term, a.sample))
}

/// What [`area_light_term`] computes: the term, the point on the light, the
/// direction l to it and E.
struct AreaTerm {
    term: Rgb,
    sample: AreaSample,
    dir: Vec3,
    e: Rgb,
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn area_light_sample(
    classic: bool,
    samples: u32,
    light: &AreaLight,
    m: &SurfaceMaterial,
    p: Vec3,
    n: Vec3,
    v: Vec3,
    sampler: &mut Sampler,
) -> Option<AreaTerm> {
    let u0 = sampler.next_1d();
    let (u1, u2) = sampler.next_2d();
    let lp = light.sample_from(p, u0, u1, u2)?;
    let s = lp.sample;
    let e = light.emission * (lp.cos_light / (lp.distance_squared * s.pdf_area * samples as f32));
    let term = brdf::reflected(classic, m, n, lp.dir, v, e, e);
    (term != Rgb::ZERO && term.is_finite()).then_some(AreaTerm {
        term,
        sample: s,
        dir: lp.dir,
        e,
    })
}

/// [`local_radiance`] for the camera rays of up to [`PACKET_SIZE`] pixels,
/// bit for bit (`out[i]` for `rays[i]`, drawing from `samplers[i]`). The
/// camera rays are traced as a packet, and, under `phong` shading, so are
/// the shadow rays of each point, spot and directional light and of each
/// area-light sample (`Bvh::closest_hits`, `Bvh::occluded_each`;
/// each pixel draws its area-light samples from its own sampler); a pixel's
/// terms are added in the same order as one ray at a time. With AVX2, `phong`
/// shading computes the surface points and the point, spot and directional
/// lights' terms for the 8 pixels at once (`packet`). `flat` and `gouraud`
/// shading, whose shadow rays leave from centroids and vertices, go one ray
/// at a time.
pub fn local_radiance_packet(
    world: &World,
    settings: &Settings,
    rays: &[Ray],
    samplers: &mut [Sampler],
    count: &mut u64,
    out: &mut [Rgb],
) {
    let shading = settings.shading;
    if matches!(shading, Shading::Flat | Shading::Gouraud) {
        for ((ray, sampler), out) in rays.iter().zip(samplers.iter_mut()).zip(out.iter_mut()) {
            *out = local_radiance(world, settings, ray, sampler, count);
        }
        return;
    }
    let n = rays.len();
    *count += n as u64;
    let mut hits = [None; PACKET_SIZE];
    world.bvh().closest_hits(rays, &mut hits[..n]);
    #[cfg(target_arch = "x86_64")]
    if shading == Shading::Phong
        && let Some(avx2) = world.bvh().avx2()
    {
        packet::phong_radiance(
            avx2,
            world,
            settings,
            rays,
            &hits[..n],
            samplers,
            count,
            out,
        );
        return;
    }
    shade_hits(world, settings, rays, &hits[..n], samplers, count, out);
}

/// What the lights' terms at a shading point need: the point `p`, the bound
/// `p_error` on its rounding error and the geometric normal `ng` (for the
/// shadow rays' origins), the shading normal `n` on the side of `v`, the
/// direction `v` to the eye, and the material.
#[derive(Clone, Copy)]
struct ShadingPoint<'a> {
    p: Vec3,
    p_error: Vec3,
    ng: Vec3,
    n: Vec3,
    v: Vec3,
    m: &'a SurfaceMaterial,
}

/// [`local_radiance_packet`] after the camera rays, one pixel at a time
/// (`phong` and `none` shading; the lights' shadow rays still go as packets):
/// the radiance of `rays[i]`, whose hit is `hits[i]`, into `out[i]`.
fn shade_hits(
    world: &World,
    settings: &Settings,
    rays: &[Ray],
    hits: &[Option<Hit>],
    samplers: &mut [Sampler],
    count: &mut u64,
    out: &mut [Rgb],
) {
    let shading = settings.shading;
    let ambient = settings.ambient_of(world);
    // `out` holds Le until the end.
    let mut points: [Option<ShadingPoint>; PACKET_SIZE] = [None; PACKET_SIZE];
    let mut radiance = [Rgb::ZERO; PACKET_SIZE];
    for (i, (ray, hit)) in rays.iter().zip(hits).enumerate() {
        out[i] = Rgb::ZERO;
        let Some(hit) = hit else {
            continue; // no environment: black, as Mitsuba without an envmap
        };
        let sp = world.surface_point(ray, hit);
        let m = &world.materials()[sp.material as usize];
        // Le leaves the front side only (Mitsuba's `area`).
        if sp.ng.dot(ray.dir) < 0.0 {
            out[i] = m.emission;
        }
        if shading == Shading::None {
            out[i] += m.kd;
        } else {
            let v = -ray.dir;
            points[i] = Some(ShadingPoint {
                p: sp.p,
                p_error: sp.p_error,
                ng: sp.ng,
                n: facing(sp.ns, v),
                v,
                m,
            });
            radiance[i] = m.ka * ambient;
        }
    }
    if shading == Shading::None {
        return; // the unlit colour: no lights, no shadow rays
    }

    let classic = world.model() == Model::Classic;
    let shadows = settings.shadows;
    for light in world.lights() {
        // This light's terms, and the shadow rays that decide them.
        let mut batch = ShadowBatch::new();
        for (i, point) in points.iter().enumerate() {
            let Some(s) = point else { continue };
            let Some((term, ls)) = delta_light_term(classic, s.m, light, s.p, s.n, s.v) else {
                continue;
            };
            if shadows {
                *count += 1;
                let side = SpawnSide::TowardRay;
                batch.push(
                    i,
                    term,
                    shadow_ray(s.p, s.p_error, s.ng, side, ls.dir, ls.distance),
                );
            } else {
                radiance[i] += term;
            }
        }
        batch.add_unblocked(world, &mut radiance);
    }
    add_area_light_samples(world, settings, &points, samplers, count, &mut radiance);
    for (i, point) in points.iter().enumerate() {
        if point.is_some() {
            out[i] += radiance[i];
        }
    }
}

/// The area lights' terms at the shading points of a packet, added to
/// `radiance`: each sample of each light at the 8 points (each point drawing
/// from its own sampler, in the order one ray at a time draws), then the 8
/// shadow rays as a packet.
fn add_area_light_samples(
    world: &World,
    settings: &Settings,
    points: &[Option<ShadingPoint>; PACKET_SIZE],
    samplers: &mut [Sampler],
    count: &mut u64,
    radiance: &mut [Rgb; PACKET_SIZE],
) {
    let shadows = settings.shadows;
    let classic = world.model() == Model::Classic;
    let samples = settings.light_samples.max(1);
    for light in world.area_lights() {
        for _ in 0..samples {
            let mut batch = ShadowBatch::new();
            for (i, point) in points.iter().enumerate() {
                let Some(s) = point else { continue };
                let Some((term, q)) = area_light_term(
                    classic,
                    samples,
                    light,
                    s.m,
                    s.p,
                    s.n,
                    s.v,
                    &mut samplers[i],
                ) else {
                    continue;
                };
                if !shadows {
                    radiance[i] += term;
                    continue;
                }
                // Counted whether or not it is cast, as `mutual_visibility`.
                *count += 1;
                let side = SpawnSide::TowardRay;
                if let Some(ray) = mutual_ray(s.p, s.p_error, s.ng, side, q.p, q.p_error, q.n) {
                    batch.push(i, term, ray);
                }
            }
            batch.add_unblocked(world, radiance);
        }
    }
}

/// Terms of up to [`PACKET_SIZE`] pixels that wait on their shadow rays:
/// the rays are traced as one packet, and each term whose ray is not
/// blocked is added to its pixel, in the order pushed.
struct ShadowBatch {
    terms: [(usize, Rgb); PACKET_SIZE],
    rays: [Ray; PACKET_SIZE],
    len: usize,
}

impl ShadowBatch {
    fn new() -> ShadowBatch {
        ShadowBatch {
            terms: [(0, Rgb::ZERO); PACKET_SIZE],
            rays: [Ray::new(Vec3::ZERO, Vec3::X, 0.0); PACKET_SIZE],
            len: 0,
        }
    }

    /// Pixel `pixel` gets `term` if `ray` is not blocked.
    fn push(&mut self, pixel: usize, term: Rgb, ray: Ray) {
        self.terms[self.len] = (pixel, term);
        self.rays[self.len] = ray;
        self.len += 1;
    }

    fn add_unblocked(&self, world: &World, radiance: &mut [Rgb; PACKET_SIZE]) {
        let unblocked = unblocked_rays(world, &self.rays[..self.len]);
        for (j, &(pixel, term)) in self.terms[..self.len].iter().enumerate() {
            if unblocked & (1 << j) != 0 {
                radiance[pixel] += term;
            }
        }
    }
}

/// The shadow rays among `rays` (at most [`PACKET_SIZE`]) that nothing
/// blocks, bit j for `rays[j]`, traced as one packet.
fn unblocked_rays(world: &World, rays: &[Ray]) -> u32 {
    if rays.is_empty() {
        return 0;
    }
    let mut blocked = [false; PACKET_SIZE];
    world.bvh().occluded_each(rays, &mut blocked[..rays.len()]);
    unblocked_bits(blocked, rays.len())
}

/// Bit `j` set where `blocked[j]` is false, for `j < len`. The 8 bytes (each
/// 0 or 1) become 8 bits in one multiplication: it adds byte `j`, shifted to
/// bit 56 + j, into the top byte (no carries: distinct bits), and the other
/// partial products land below bit 56 or wrap past bit 63 (hence `wrapping_mul`).
fn unblocked_bits(blocked: [bool; PACKET_SIZE], len: usize) -> u32 {
    let bytes = u64::from_le_bytes(blocked.map(u8::from));
    let blocked_bits = (bytes.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32;
    !blocked_bits & ((1 << len) - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unblocked_bits_are_the_lanes_not_blocked() {
        for pattern in 0u32..256 {
            let blocked: [bool; PACKET_SIZE] = std::array::from_fn(|j| pattern >> j & 1 == 1);
            for len in 0..=PACKET_SIZE {
                let want = (0..len).filter(|&j| !blocked[j]).fold(0, |m, j| m | 1 << j);
                assert_eq!(unblocked_bits(blocked, len), want, "{blocked:?}, {len}");
            }
        }
    }
}
