//! Area lights: every object whose material has an emission Le > 0
//! (MODEL.md, "Lights"). Radiance Le leaves the front side only, the side the
//! geometric normal points to, as Mitsuba's `area` emitter. Points are sampled
//! uniformly by area, so the density per unit area is 1/area everywhere on
//! the light; a triangle mesh picks its triangle in proportion to its area.

use crate::float_error::{barycentric_error, gamma, sphere_point_error};
use crate::geometry::{Disk, Sphere};
use crate::scene::Rgb;
use glam::{Vec2, Vec3};
use std::f32::consts::PI;

/// The shape of one area light, in world space.
#[derive(Clone, Debug)]
pub enum EmitterShape {
    /// Triangles with the cumulative distribution of their areas (last entry = total area).
    Triangles {
        corners: Vec<[Vec3; 3]>,
        /// Each triangle's unit normal, (b − a) × (c − a) normalised.
        normals: Vec<Vec3>,
        cdf: Vec<f32>,
    },
    Sphere(Sphere),
    Disk(Disk),
}

#[derive(Clone, Debug)]
pub struct AreaLight {
    /// The object's name, for messages.
    pub name: String,
    pub emission: Rgb,
    pub area: f32,
    /// 1/area, the density of every sample per unit area.
    pdf_area: f32,
    pub shape: EmitterShape,
}

/// A point on an area light.
#[derive(Clone, Copy, Debug)]
pub struct AreaSample {
    pub p: Vec3,
    /// Unit normal of the emitting (front) side at `p`.
    pub n: Vec3,
    /// Density per unit area: 1/area.
    pub pdf_area: f32,
    /// A bound on the rounding error of each coordinate of `p` (for
    /// [`crate::float_error::spawn_origin`]).
    pub p_error: Vec3,
}

/// Uniform point on the triangle (a, b, c) (Shirley's square-root map), with
/// the bound on its rounding error.
fn sample_triangle([a, b, c]: [Vec3; 3], u1: f32, u2: f32) -> (Vec3, Vec3) {
    let su = u1.sqrt();
    let (b1, b2) = (1.0 - su, u2 * su);
    let b0 = 1.0 - b1 - b2;
    (
        a * b0 + b * b1 + c * b2,
        barycentric_error(a, b, c, b0, b1, b2),
    )
}

/// Uniform point on the unit disk (Shirley and Chiu's concentric map).
pub fn sample_unit_disk(u1: f32, u2: f32) -> Vec2 {
    let (x, y) = (2.0 * u1 - 1.0, 2.0 * u2 - 1.0);
    if x == 0.0 && y == 0.0 {
        return Vec2::ZERO;
    }
    let (r, theta) = if x.abs() > y.abs() {
        (x, PI / 4.0 * (y / x))
    } else {
        (y, PI / 2.0 - PI / 4.0 * (x / y))
    };
    Vec2::new(r * theta.cos(), r * theta.sin())
}

/// A point on an area light as seen from a surface point.
#[derive(Clone, Copy, Debug)]
pub struct LightPoint {
    pub sample: AreaSample,
    /// Unit direction from the surface point to the light point.
    pub dir: Vec3,
    /// Squared distance between them.
    pub distance_squared: f32,
    /// Cosine at the light, > 0: the light point faces the surface point.
    pub cos_light: f32,
}

impl AreaLight {
    /// A uniformly placed point on the light, seen from `p`; `None` where it
    /// sends nothing to `p` (its back side faces `p`, or `p` lies on it).
    #[inline(always)]
    pub fn sample_from(&self, p: Vec3, u0: f32, u1: f32, u2: f32) -> Option<LightPoint> {
        let sample = self.sample(u0, u1, u2);
        let to_light = sample.p - p;
        let distance_squared = to_light.length_squared();
        if !(distance_squared > 0.0) {
            return None;
        }
        let dir = to_light / distance_squared.sqrt();
        let cos_light = -sample.n.dot(dir);
        (cos_light > 0.0).then_some(LightPoint {
            sample,
            dir,
            distance_squared,
            cos_light,
        })
    }

    /// A light made of triangles; `None` when they have no area.
    pub fn from_triangles(
        name: String,
        emission: Rgb,
        corners: Vec<[Vec3; 3]>,
    ) -> Option<AreaLight> {
        let mut total = 0.0f32;
        let (cdf, normals): (Vec<f32>, Vec<Vec3>) = corners
            .iter()
            .map(|[a, b, c]| {
                let n = (*b - *a).cross(*c - *a);
                total += 0.5 * n.length();
                (total, n.normalize())
            })
            .unzip();
        (total > 0.0 && total.is_finite()).then(|| {
            AreaLight::new(
                name,
                emission,
                total,
                EmitterShape::Triangles {
                    corners,
                    normals,
                    cdf,
                },
            )
        })
    }

    pub fn from_sphere(name: String, emission: Rgb, sphere: Sphere) -> AreaLight {
        let area = 4.0 * PI * sphere.radius * sphere.radius;
        AreaLight::new(name, emission, area, EmitterShape::Sphere(sphere))
    }

    pub fn from_disk(name: String, emission: Rgb, disk: Disk) -> AreaLight {
        AreaLight::new(name, emission, disk.area, EmitterShape::Disk(disk))
    }

    /// The light's power Φ = π·Le·area, the channel mean of pbrt-v4's
    /// `DiffuseAreaLight::Phi` for a one-sided emitter: radiance Le leaves
    /// the front side of every point into the hemisphere, whose projected
    /// solid angle is π (MODEL.md, "Lights": area). For choosing lights in
    /// proportion to their power (`light_sampler.rs`).
    pub fn power(&self) -> f32 {
        let mean = (self.emission.x + self.emission.y + self.emission.z) / 3.0;
        PI * mean * self.area
    }

    /// The light's axis-aligned bounding box (lo, hi), for the BVH light
    /// sampler (`light_sampler/bvh.rs`); a disk's is the box of its
    /// transformed square [−1, 1]².
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let corners: Vec<Vec3> = match &self.shape {
            EmitterShape::Triangles { corners, .. } => corners.iter().flatten().copied().collect(),
            EmitterShape::Sphere(s) => vec![
                s.center - Vec3::splat(s.radius),
                s.center + Vec3::splat(s.radius),
            ],
            EmitterShape::Disk(d) => [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
                .map(|(x, y)| d.to_world.transform_point3(Vec3::new(x, y, 0.0)))
                .to_vec(),
        };
        corners.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), c| (lo.min(*c), hi.max(*c)),
        )
    }

    /// A cone that holds the normals of the emitting side, (unit axis, cos
    /// of its half-angle; −1 for every direction), for the BVH light
    /// sampler: a disk's normal; a sphere's every direction; a mesh's
    /// area-weighted mean normal and the widest angle from it to a
    /// triangle's normal (widened by 10⁻⁴ in the cosine against rounding),
    /// or every direction where the mean vanishes (a closed mesh).
    pub fn normal_cone(&self) -> (Vec3, f32) {
        match &self.shape {
            EmitterShape::Disk(d) => (d.normal, 1.0),
            EmitterShape::Sphere(_) => (Vec3::Z, -1.0),
            EmitterShape::Triangles { normals, cdf, .. } => {
                let mut previous = 0.0;
                let mut sum = Vec3::ZERO;
                for (n, c) in normals.iter().zip(cdf) {
                    if n.is_finite() {
                        sum += *n * (c - previous);
                    }
                    previous = *c;
                }
                let axis = sum.normalize_or_zero();
                if axis == Vec3::ZERO {
                    return (Vec3::Z, -1.0);
                }
                let cos = normals
                    .iter()
                    .filter(|n| n.is_finite())
                    .map(|n| n.dot(axis))
                    .fold(1.0f32, f32::min);
                (axis, (cos - 1e-4).max(-1.0))
            }
        }
    }

    fn new(name: String, emission: Rgb, area: f32, shape: EmitterShape) -> AreaLight {
        AreaLight {
            name,
            emission,
            area,
            pdf_area: 1.0 / area,
            shape,
        }
    }

    /// pbrt-v4's `PDF_Li`: the density per unit solid angle with which
    /// [`sample_from`](AreaLight::sample_from) picks the direction toward a
    /// point of the light at squared distance `distance_squared` from the
    /// shading point, where the cosine between the light's normal and the
    /// direction back is `cos_light` (> 0). Points are placed uniformly by
    /// area, density 1/area, and a patch dA seen at distance d under cosine
    /// cos θ_light spans dω = cos θ_light·dA/d², so
    /// p_ω = p_A·d²/cos θ_light (MODEL.md, "Lights"; Veach 1997, §4.2.3).
    ///
    /// The one place that density is written: the path tracer weighs its
    /// light samples with it and the emission its BRDF samples find, so a
    /// better sampler (solid angle or cone sampling of a sphere, say) changes
    /// this function and `sample`, and the MIS weights follow.
    #[inline(always)]
    pub fn pdf_li(&self, distance_squared: f32, cos_light: f32) -> f32 {
        self.pdf_area * distance_squared / cos_light
    }

    /// The density per unit area of every point [`sample`](AreaLight::sample)
    /// places: 1/area.
    #[inline(always)]
    pub fn pdf_area(&self) -> f32 {
        self.pdf_area
    }

    /// The light is a triangle mesh (`EmitterShape::Triangles`).
    #[inline]
    pub fn is_made_of_triangles(&self) -> bool {
        matches!(self.shape, EmitterShape::Triangles { .. })
    }

    /// The triangle (corners, unit normal) that [`sample`](AreaLight::sample)
    /// picks from `u0` for a light made of triangles, in proportion to its
    /// area; `None` for a sphere or a disk. The point on it is then
    /// `sample_triangle`'s (for the wavefront's lanes, which compute it there).
    #[inline(always)]
    pub fn triangle_at(&self, u0: f32) -> Option<([Vec3; 3], Vec3)> {
        match &self.shape {
            EmitterShape::Triangles {
                corners,
                normals,
                cdf,
            } => {
                let i = self.triangle_of(cdf, u0);
                Some((corners[i], normals[i]))
            }
            _ => None,
        }
    }

    /// The index of the triangle whose share of the cumulative areas `cdf`
    /// holds u0·area.
    #[inline(always)]
    fn triangle_of(&self, cdf: &[f32], u0: f32) -> usize {
        let target = u0 * self.area;
        cdf.partition_point(|&c| c <= target).min(cdf.len() - 1)
    }

    /// A uniformly distributed point on the light, from three uniforms in [0, 1).
    /// (Always inlined, with the triangles' case: the path tracer's lights
    /// are mostly meshes; the sphere's and the disk's are calls.)
    #[inline(always)]
    pub fn sample(&self, u0: f32, u1: f32, u2: f32) -> AreaSample {
        let pdf_area = self.pdf_area;
        match &self.shape {
            EmitterShape::Triangles {
                corners,
                normals,
                cdf,
            } => {
                let i = self.triangle_of(cdf, u0);
                let (p, p_error) = sample_triangle(corners[i], u1, u2);
                AreaSample {
                    p,
                    n: normals[i],
                    pdf_area,
                    p_error,
                }
            }
            EmitterShape::Sphere(s) => sample_sphere(s, pdf_area, u1, u2),
            EmitterShape::Disk(d) => sample_disk(d, pdf_area, u1, u2),
        }
    }
}

/// A uniform point on the sphere `s` (density `pdf_area`).
#[inline(never)]
fn sample_sphere(s: &Sphere, pdf_area: f32, u1: f32, u2: f32) -> AreaSample {
    // Uniform on the sphere: z = 1 − 2u, azimuth 2πu'.
    let z = 1.0 - 2.0 * u1;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (sin, cos) = (2.0 * PI * u2).sin_cos();
    let n = Vec3::new(r * cos, r * sin, z);
    let p_error = sphere_point_error(s.center, s.radius);
    AreaSample {
        p: s.center + s.radius * n,
        n,
        pdf_area,
        p_error,
    }
}

/// A uniform point on the disk `d` (density `pdf_area`).
#[inline(never)]
fn sample_disk(d: &Disk, pdf_area: f32, u1: f32, u2: f32) -> AreaSample {
    let q = sample_unit_disk(u1, u2);
    // M·q + t, two products and two sums per coordinate.
    let m = d.to_world;
    let p_error = gamma(4)
        * (m.x_axis.truncate().abs() * q.x.abs()
            + m.y_axis.truncate().abs() * q.y.abs()
            + m.w_axis.truncate().abs());
    AreaSample {
        p: m.transform_point3(q.extend(0.0)),
        n: d.normal,
        pdf_area,
        p_error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat4;

    #[test]
    fn triangles_are_picked_by_area() {
        // Two triangles with areas 1 and 3: a quarter of the samples land on the first.
        let small = [
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let big = [
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(13.0, 0.0, 0.0),
            Vec3::new(10.0, 2.0, 0.0),
        ];
        let light = AreaLight::from_triangles("t".into(), Vec3::ONE, vec![small, big]).unwrap();
        assert_eq!(light.area, 4.0);
        let n = 10_000;
        let on_small = (0..n)
            .filter(|&i| light.sample((i as f32 + 0.5) / n as f32, 0.3, 0.6).p.x < 5.0)
            .count();
        assert_eq!(on_small, n / 4);
        let s = light.sample(0.1, 0.2, 0.3);
        assert_eq!(s.n, Vec3::Z);
        assert_eq!(s.pdf_area, 0.25);
    }

    #[test]
    fn disk_and_sphere_samples_lie_on_the_shape() {
        let disk = Disk::new(Mat4::from_scale(Vec3::new(2.0, 1.0, 1.0)), 0);
        let light = AreaLight::from_disk("d".into(), Vec3::ONE, disk);
        assert!((light.area - 2.0 * PI).abs() < 1e-5);
        for i in 0..100 {
            let s = light.sample(0.0, (i as f32 * 0.37) % 1.0, (i as f32 * 0.73) % 1.0);
            assert!((s.p.x / 2.0).powi(2) + s.p.y.powi(2) <= 1.0 + 1e-5);
            assert_eq!(s.p.z, 0.0);
        }
        let sphere = Sphere {
            center: Vec3::new(1.0, 2.0, 3.0),
            radius: 0.5,
            material: 0,
        };
        let light = AreaLight::from_sphere("s".into(), Vec3::ONE, sphere);
        let s = light.sample(0.0, 0.3, 0.8);
        assert!(((s.p - sphere.center).length() - 0.5).abs() < 1e-6);
        assert!((s.n - (s.p - sphere.center) / 0.5).length() < 1e-5);
    }

    /// Σ 1/pdf_li over the light's samples seen from `p` (a midpoint rule
    /// on an n × n grid of (u1, u2) for each u0 in `u0s`, in f64): with
    /// pdf_li the density of the directions `sample_from` picks, this is
    /// the solid angle the light's front side subtends at `p`.
    fn solid_angle_by_pdf_li(light: &AreaLight, p: Vec3, u0s: &[f32], n: u32) -> f64 {
        let mut sum = 0.0f64;
        for &u0 in u0s {
            for i in 0..n {
                for j in 0..n {
                    let (u1, u2) = ((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                    if let Some(lp) = light.sample_from(p, u0, u1, u2) {
                        let pdf = light.pdf_li(lp.distance_squared, lp.cos_light);
                        sum += 1.0 / pdf as f64;
                    }
                }
            }
        }
        sum / (u0s.len() as f64 * n as f64 * n as f64)
    }

    /// The square [−1, 1]² (two triangles, front +z) seen from h = 0.7 on
    /// its axis subtends Ω = 4·asin(a²/(a² + h²)) with a = 1 (the solid
    /// angle of a 2a × 2a rectangle from a point above its centre), 2.94299;
    /// the integrand area·cos/d² is smooth and the grid's relative error
    /// (with the f32 sample points') measured 4.5e-6: the bound is 2e-5.
    /// (With the density per unit area instead, Σ 1/pdf would be the area, 4.)
    /// From below (the back side) the light sends nothing: Ω = 0.
    #[test]
    fn pdf_li_integrates_to_a_rectangles_solid_angle() {
        let (a, b, c, d) = (
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        );
        let light =
            AreaLight::from_triangles("square".into(), Vec3::ONE, vec![[a, b, c], [a, c, d]])
                .unwrap();
        let h = 0.7f64;
        let want = 4.0 * (1.0 / (1.0 + h * h)).asin();
        let got = solid_angle_by_pdf_li(&light, Vec3::new(0.0, 0.0, h as f32), &[0.25, 0.75], 512);
        assert!((got - want).abs() < 2e-5 * want, "{got} vs {want}");
        let below = solid_angle_by_pdf_li(&light, Vec3::new(0.0, 0.0, -0.7), &[0.25, 0.75], 64);
        assert_eq!(below, 0.0);
    }

    /// A sphere of radius r seen from distance D subtends the cone
    /// Ω = 2π(1 − sqrt(1 − r²/D²)); the points facing the viewer are the
    /// visible cap, each direction of the cone meeting it once. r = 0.5,
    /// D = 2: Ω = 0.199517. The integrand falls to 0 at the cap's rim, so the
    /// grid's error stays small: measured 1e-7 relative, the bound is 1e-5.
    #[test]
    fn pdf_li_integrates_to_a_spheres_solid_angle() {
        let sphere = Sphere {
            center: Vec3::new(0.3, -0.2, 0.1),
            radius: 0.5,
            material: 0,
        };
        let light = AreaLight::from_sphere("s".into(), Vec3::ONE, sphere);
        let p = sphere.center + Vec3::new(2.0, 0.0, 0.0);
        let (r, distance) = (0.5f64, 2.0f64);
        let want =
            2.0 * std::f64::consts::PI * (1.0 - (1.0 - r * r / (distance * distance)).sqrt());
        let got = solid_angle_by_pdf_li(&light, p, &[0.5], 1024);
        assert!((got - want).abs() < 1e-5 * want, "{got} vs {want}");
    }
}
