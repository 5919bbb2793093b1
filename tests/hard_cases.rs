//! Numerical stability on hard cases (issue #6). Every test renders or traces
//! and compares with a reference computed independently (in f64, or in closed
//! form); each names the bug it would catch. Tolerances are derived in the
//! comments from float error bounds or standard errors.

// `!(x > y)` on purpose: true for NaN too (as in the crate).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use glam::{DVec3, Vec3};
use illum::intersect::{Primitive, Ray, closest_hit_brute_force, occluded_brute_force};
use illum::render::{Mode, Rendered, Settings, render};
use illum::rng::Rng;
use illum::sampler::SamplerKind;
use illum::scene::{Scene, parse_scene};
use illum::world::World;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

fn scene(toml: &str) -> Scene {
    parse_scene(toml, Path::new("hard_cases.toml"))
        .unwrap_or_else(|e| panic!("scene parses: {e}\n{toml}"))
}

fn world(toml: &str) -> World {
    World::build(&scene(toml)).expect("scene builds")
}

/// The world of `toml` and the settings of its `[render]` table.
fn build(toml: &str) -> (World, Settings) {
    let s = scene(toml);
    (
        World::build(&s).expect("scene builds"),
        Settings::of(&s.render),
    )
}

/// `settings` on the independent sampler: for the tests that recompute a
/// pixel's jitter from its counter-based stream (`Rng::new(seed, pixel, s)`)
/// or take a standard error from the per-pixel sample variance (the variance
/// of a pixel's mean for independent samples only: `sampler.rs`).
fn independent(settings: Settings) -> Settings {
    Settings {
        sampler: SamplerKind::Independent,
        ..settings
    }
}

fn rendered(w: &World, settings: &Settings, mode: Mode) -> Rendered {
    render(w, settings, mode, &|| {})
}

/// The render of `toml` at its `[render]` settings.
fn rendered_toml(toml: &str, mode: Mode) -> Rendered {
    let (w, settings) = build(toml);
    rendered(&w, &settings, mode)
}

/// Every pixel finite and no sample dropped as NaN/∞ by the image loop.
fn assert_all_finite(r: &Rendered, what: &str) {
    assert_eq!(
        r.stats.non_finite_samples, 0,
        "{what}: NaN/∞ samples, first at {:?}",
        r.stats.first_non_finite
    );
    assert!(r.image.is_finite(), "{what}: non-finite pixel");
}

/// One unit in the last place of an f32 of magnitude `x`.
fn ulp32(x: f64) -> f64 {
    let x = (x.abs() as f32).max(f32::MIN_POSITIVE);
    (x.next_up() - x) as f64
}

// ---------------------------------------------------------------------------
// 1. Self-intersection at scale
// ---------------------------------------------------------------------------

/// The grazing-light scene in local units: a floor y = 0, |x|, |z| ≤ 20, and a
/// box [-0.5, 0.5] × [0, 1] × [-0.5, 0.5] standing on it; a directional light
/// at 89.5° from the floor's normal and a point light 0.3 above the floor
/// (87°–88° on the floor in view). World = T + s·local; the camera and the
/// point light follow, and the point light's intensity is multiplied by s² so
/// that every radiance is the same at every scale.
struct Grazing {
    t: DVec3,
    s: f64,
}

const GRAZING_W: u32 = 96;
const GRAZING_H: u32 = 64;
const GRAZING_KD: f64 = 0.5;
const SUN_E: f64 = 50.0;
const LAMP_I: f64 = 20.0;

impl Grazing {
    fn eye() -> DVec3 {
        DVec3::new(-3.0, 2.5, 7.0)
    }
    fn target() -> DVec3 {
        DVec3::new(3.0, 0.0, 0.0)
    }
    fn lamp() -> DVec3 {
        DVec3::new(-6.0, 0.3, 2.0)
    }
    /// Unit vector towards the sun: 89.5° from +y, from the −x side.
    fn sun() -> DVec3 {
        let (theta, phi) = (89.5f64.to_radians(), 15f64.to_radians());
        DVec3::new(
            -theta.sin() * phi.cos(),
            theta.cos(),
            -theta.sin() * phi.sin(),
        )
    }
    fn fov() -> f64 {
        50.0
    }

    fn w(&self, p: DVec3) -> DVec3 {
        self.t + self.s * p
    }

    fn toml(&self) -> String {
        let (t, s) = (self.t, self.s);
        let v = |p: DVec3| format!("[{:e}, {:e}, {:e}]", p.x, p.y, p.z);
        let sun = -Self::sun();
        format!(
            r#"
            [render]
            width = {GRAZING_W}
            height = {GRAZING_H}
            spp = 1
            [camera]
            eye = {eye}
            target = {target}
            fov = {fov}
            [materials.matte]
            kd = {GRAZING_KD}
            [[objects]]
            name = "floor"
            shape = "rectangle"
            material = "matte"
            transform = {{ matrix = [[{a:e}, 0, 0, {tx:e}], [0, 0, {s:e}, {ty:e}], [0, {na:e}, 0, {tz:e}], [0, 0, 0, 1]] }}
            [[objects]]
            name = "box"
            shape = "cube"
            material = "matte"
            transform = {{ matrix = [[{h:e}, 0, 0, {tx:e}], [0, {h:e}, 0, {by:e}], [0, 0, {h:e}, {tz:e}], [0, 0, 0, 1]] }}
            [[lights]]
            type = "directional"
            direction = [{sx:e}, {sy:e}, {sz:e}]
            irradiance = {SUN_E}
            [[lights]]
            type = "point"
            position = {lamp}
            intensity = {li:e}
            "#,
            eye = v(self.w(Self::eye())),
            target = v(self.w(Self::target())),
            fov = Self::fov(),
            a = 20.0 * s,
            na = -20.0 * s,
            tx = t.x,
            ty = t.y,
            tz = t.z,
            h = 0.5 * s,
            by = t.y + 0.5 * s,
            sx = sun.x,
            sy = sun.y,
            sz = sun.z,
            lamp = v(self.w(Self::lamp())),
            li = LAMP_I * s * s,
        )
    }
}

/// Exact (f64) ray casting in the grazing scene's local units.
mod grazing_ref {
    use super::*;

    /// Which surface a ray hits: 0 = floor, 1..=6 = the box's faces (by axis and sign).
    pub fn hit(o: DVec3, d: DVec3) -> Option<(f64, u32, DVec3)> {
        let mut best: Option<(f64, u32, DVec3)> = None;
        if d.y != 0.0 {
            let t = -o.y / d.y;
            let p = o + t * d;
            if t > 0.0 && p.x.abs() <= 20.0 && p.z.abs() <= 20.0 {
                best = Some((t, 0, DVec3::Y));
            }
        }
        if let Some((t, face, n)) = box_entry(o, d, f64::INFINITY)
            && best.is_none_or(|b| t < b.0)
        {
            best = Some((t, face, n));
        }
        best
    }

    /// The first entry into the box with 0 < t < tmax: (t, face id, outward normal).
    pub fn box_entry(o: DVec3, d: DVec3, tmax: f64) -> Option<(f64, u32, DVec3)> {
        let lo = DVec3::new(-0.5, 0.0, -0.5);
        let hi = DVec3::new(0.5, 1.0, 0.5);
        let (mut t0, mut t1) = (0.0f64, tmax);
        let mut face = (0u32, DVec3::ZERO);
        for k in 0..3 {
            if d[k] == 0.0 {
                if o[k] < lo[k] || o[k] > hi[k] {
                    return None;
                }
                continue;
            }
            let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
            let (near, far) = if a < b { (a, b) } else { (b, a) };
            if near > t0 {
                t0 = near;
                let mut n = DVec3::ZERO;
                n[k] = if d[k] > 0.0 { -1.0 } else { 1.0 };
                face = (1 + 2 * k as u32 + u32::from(d[k] < 0.0), n);
            }
            t1 = t1.min(far);
        }
        (t0 < t1 && t0 > 0.0).then_some((t0, face.0, face.1))
    }

    /// Radiance towards the eye at `p` on surface `surf` (outward normal `n`),
    /// and whether shadow ray `k` (0 sun, 1 lamp) is blocked, from origin `o`.
    pub fn lights(p: DVec3) -> [(DVec3, f64, f64); 2] {
        let to_lamp = Grazing::lamp() - p;
        let dist = to_lamp.length();
        [
            (Grazing::sun(), f64::INFINITY, SUN_E),
            (to_lamp / dist, dist, LAMP_I / (dist * dist)),
        ]
    }

    /// Whether the shadow ray from `o` along `l` (to distance `dist`) is blocked
    /// by the box (the floor cannot block a ray that leaves it upwards, and the
    /// box is convex, so nothing else can block).
    pub fn blocked(o: DVec3, l: DVec3, dist: f64) -> bool {
        box_entry(o, l, dist).is_some()
    }
}

/// Renders the grazing scene at translation `t` and scale `s` and checks
/// every sample against the exact answer: camera ray → first surface →
/// kd/π·Σ E·cos θ·V. This catches shadow acne (a lit sample found dark: the
/// shadow ray hit its own surface) and lost or leaking shadows (a shadowed
/// sample found lit: the spawned ray started past the box or below the floor,
/// or a blocker closer than some absolute distance was skipped, as obvhs's
/// own traversal does below 1e-4).
///
/// Samples whose exact answer depends on the geometry's rounding are left
/// out: a sample is *marginal* when the surface its camera ray hits, or any of
/// its shadow answers, changes as the ray origins move to the 8 corners of a
/// cube of half-size m around them. m covers every legitimate f32 error, in
/// world units: the vertices, eye and light are rounded to f32 (½ ulp of the
/// largest coordinate M each), the hit point from barycentrics is within 3 ulp
/// (γ₃), and a spawned ray's origin may be pushed off its surface by up to
/// 8 ulp; 16·ulp(M) bounds their sum. The f32 camera direction is within
/// 1e-6 relative (normalisation and matrix rounding, a few 2⁻²⁴), so 1e-5·D
/// (D the distance to the hit) is added.
///
/// The value of a non-marginal sample must match to the error of its cosines:
/// the face normal comes from rounded vertices, so it is off by at most
/// 4·ulp(M)/(edge length) (40·s on the floor, s on the box), plus 1e-5 for the
/// f32 evaluation; per light the tolerance is kd/π·E·that.
fn check_grazing(g: &Grazing) -> (usize, usize) {
    let (w, settings) = build(&g.toml());
    let r = rendered(&w, &independent(settings), Mode::Local);
    assert_all_finite(&r, "grazing");
    let biggest = [
        g.w(Grazing::eye()),
        g.w(DVec3::new(20.0, 1.0, 20.0)),
        g.w(DVec3::new(-20.0, 0.0, -20.0)),
        g.w(Grazing::lamp()),
    ]
    .iter()
    .map(|p| p.abs().max_element())
    .fold(0.0f64, f64::max);
    let m_world = 16.0 * ulp32(biggest);
    // The floor's edges are 40·s long, the box's s.
    let cos_err =
        |surf: u32| 4.0 * ulp32(biggest) / (g.s * if surf == 0 { 40.0 } else { 1.0 }) + 1e-5;

    // The exact camera (Mitsuba's look_at, fov along x).
    let eye = Grazing::eye();
    let dir = (Grazing::target() - eye).normalize();
    let left = DVec3::Y.cross(dir).normalize();
    let up = dir.cross(left);
    let tan_x = (Grazing::fov().to_radians() / 2.0).tan();
    let tan_y = tan_x * GRAZING_H as f64 / GRAZING_W as f64;

    let (mut checked, mut shadowed, mut marginal) = (0usize, 0usize, 0usize);
    let mut sun_shadowed = 0;
    let mut failures = Vec::new();
    for y in 0..GRAZING_H {
        for x in 0..GRAZING_W {
            let mut rng = Rng::new(0, (y * GRAZING_W + x) as u64, 0);
            let (jx, jy) = rng.next_2d();
            let (fx, fy) = (x as f64 + jx as f64, y as f64 + jy as f64);
            let cx = (1.0 - 2.0 * fx / GRAZING_W as f64) * tan_x;
            let cy = (1.0 - 2.0 * fy / GRAZING_H as f64) * tan_y;
            let d = (cx * left + cy * up + dir).normalize();
            let got = r.image.get(x, y).as_dvec3();
            let Some((t, surf, n)) = grazing_ref::hit(eye, d) else {
                assert_eq!(got, DVec3::ZERO, "pixel ({x}, {y}) sees nothing");
                continue;
            };
            let m = m_world / g.s + 1e-5 * t;
            let corners = (0..8).map(|c| {
                DVec3::new(
                    if c & 1 == 0 { -m } else { m },
                    if c & 2 == 0 { -m } else { m },
                    if c & 4 == 0 { -m } else { m },
                )
            });
            let p = eye + t * d;
            let lights = grazing_ref::lights(p);
            let mut is_marginal = corners
                .clone()
                .any(|c| grazing_ref::hit(eye + c, d).map(|h| h.1) != Some(surf));
            let mut expect = 0.0;
            let mut tol = 0.0;
            let mut dark = false;
            for &(l, dist, e) in &lights {
                let cos = n.dot(l);
                if cos <= 0.0 {
                    continue;
                }
                let blocked = surf == 0 && grazing_ref::blocked(p, l, dist);
                // A spawned ray may start up to m off its surface, on the side it
                // leaves into (the floor's +y), never below it: that is the leak.
                if surf == 0
                    && corners.clone().any(|c| {
                        grazing_ref::blocked(p + DVec3::new(c.x, c.y.max(0.0), c.z), l, dist)
                            != blocked
                    })
                {
                    is_marginal = true;
                }
                dark |= blocked;
                if !blocked {
                    expect += GRAZING_KD / PI * e * cos;
                }
                tol += GRAZING_KD / PI * e * cos_err(surf);
            }
            if is_marginal {
                marginal += 1;
                continue;
            }
            checked += 1;
            shadowed += usize::from(surf == 0 && dark);
            if surf == 0 && grazing_ref::blocked(p, lights[0].0, lights[0].1) {
                sun_shadowed += 1;
            }
            if (got.x - expect).abs() > tol {
                failures.push(format!(
                    "pixel ({x}, {y}) surface {surf}: {} vs exact {expect} (tol {tol:e})",
                    got.x
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "translation {} scale {}: {} of {checked} samples wrong, e.g.\n{}",
        g.t,
        g.s,
        failures.len(),
        failures[..failures.len().min(8)].join("\n")
    );
    eprintln!(
        "translation {} scale {}: {checked} samples checked, {shadowed} of them in shadow ({sun_shadowed} sun), {marginal} marginal",
        g.t, g.s
    );
    // The margins are a few pixels wide along every edge at 10⁵ (m = 0.125
    // units, a pixel 0.07): most samples must still be checked, and among them
    // the sun's shadow, whose rays pass the box within 0.1 of the floor.
    assert!(
        checked > 3 * (checked + marginal) / 4,
        "only {checked} samples checked, {marginal} marginal"
    );
    assert!(
        sun_shadowed >= 100 && shadowed > sun_shadowed + 100,
        "{sun_shadowed} samples in the sun's shadow, {shadowed} in any"
    );
    (checked, shadowed)
}

#[test]
fn self_intersection_grazing_light_at_the_origin() {
    check_grazing(&Grazing {
        t: DVec3::ZERO,
        s: 1.0,
    });
}

#[test]
fn self_intersection_translated_1e4() {
    check_grazing(&Grazing {
        t: 1e4 * DVec3::new(0.6, 1.0, -0.8),
        s: 1.0,
    });
}

#[test]
fn self_intersection_translated_1e5() {
    check_grazing(&Grazing {
        t: 1e5 * DVec3::new(0.6, 1.0, -0.8),
        s: 1.0,
    });
}

#[test]
fn self_intersection_scale_1e_minus_4() {
    check_grazing(&Grazing {
        t: DVec3::ZERO,
        s: 1e-4,
    });
}

#[test]
fn self_intersection_scale_1e4() {
    check_grazing(&Grazing {
        t: DVec3::ZERO,
        s: 1e4,
    });
}

// ---------------------------------------------------------------------------
// 2. Watertightness
// ---------------------------------------------------------------------------

/// A uniform random unit vector.
fn random_unit(rng: &mut Rng) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.next_f32() as f64 * 2.0 - 1.0,
            rng.next_f32() as f64 * 2.0 - 1.0,
            rng.next_f32() as f64 * 2.0 - 1.0,
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    }
}

/// Rays aimed exactly at the vertices and edges (as rounded to f32) of closed
/// convex meshes: a tessellated sphere 8×16 and 48×96 and a cube, each
/// rotated, scaled and moved off the origin; 10⁶ rays in all, half from
/// outside, half from inside.
///
/// A target X on an edge or at a vertex belongs to the faces F that share it.
/// From outside, the ray arrives in a direction d that enters every one of
/// them (d·n_F ≤ −0.1·|d|), from an origin X − d: the segment before X is
/// outside the (convex) solid and the line is inside it after X, so the first
/// hit must be at X, t = 1. From inside (a random point of the inner half of
/// the solid), the ray leaves through X: again the first hit is at t = 1. A
/// crack lets the ray from outside through to the far side (t near 2 or more)
/// and the ray from inside out of the mesh (no hit). Tolerance: X is within
/// ½ ulp per coordinate of the true edge, which moves the crossing along the
/// ray by at most 0.87·ulp(|X|)/(cos_min·|d|) (cos_min the smallest |d̂·n_F|),
/// doubled, plus 4 ulp(1) for t's own rounding. occluded() must agree.
#[test]
fn closed_meshes_are_watertight_at_edges_and_vertices() {
    use std::collections::HashMap;
    let w = world(
        r#"
        [camera]
        eye = [0, 0, 10]
        target = [0, 0, 0]
        [[objects]]
        shape = "sphere"
        radius = 1.3
        tessellate = [8, 16]
        transform = { rotate = { axis = [1, 2, 3], angle = 37 }, translate = [1000.5, -20.25, 3.125] }
        [[objects]]
        shape = "sphere"
        radius = 0.07
        tessellate = [48, 96]
        transform = { rotate = { axis = [-2, 1, 0.5], angle = 71 }, translate = [-3.3, 0.7, 0.9] }
        [[objects]]
        shape = "cube"
        transform = { scale = [0.3, 2, 0.7], rotate = { axis = [0, 1, 1], angle = 29 }, translate = [5, 5, -400] }
        "#,
    );
    assert_eq!(w.meshes().len(), 3);
    let key = |p: Vec3| p.to_array().map(f32::to_bits);
    let mut rng = Rng::new(6, 0, 0);
    let mut failures = Vec::new();
    let mut tested = 0usize;
    for (mesh, count) in w.meshes().iter().zip([300_000usize, 400_000, 300_000]) {
        // Outward face normals of the triangles at each vertex position (the
        // cube's faces do not share vertex indices, only positions).
        let n = mesh.positions.len() as f64;
        let centre = mesh.positions.iter().map(|p| p.as_dvec3()).sum::<DVec3>() / n;
        let mut faces_at: HashMap<[u32; 3], Vec<usize>> = HashMap::new();
        let mut normals = Vec::new();
        for t in 0..mesh.indices.len() {
            let [a, b, c] = mesh.corners(t);
            let f = (b - a).cross(c - a).as_dvec3().normalize();
            normals.push(if f.dot(a.as_dvec3() - centre) >= 0.0 {
                f
            } else {
                -f
            });
            for v in [a, b, c] {
                faces_at.entry(key(v)).or_default().push(t);
            }
        }
        // Every mesh here is convex and holds the ball of half its smallest
        // centre–face distance.
        let inner = (0..mesh.indices.len())
            .map(|t| normals[t].dot(mesh.corners(t)[0].as_dvec3() - centre))
            .fold(f64::INFINITY, f64::min)
            * 0.5;
        assert!(inner > 0.0);
        let mut made = 0;
        while made < count {
            let corners = mesh.corners((rng.next_u64() % mesh.indices.len() as u64) as usize);
            let k = (rng.next_u64() % 3) as usize;
            let (p, q) = (corners[k], corners[(k + 1) % 3]);
            let (target, faces): (Vec3, Vec<usize>) = match rng.next_u64() % 3 {
                0 => (p, faces_at[&key(p)].clone()),
                r => {
                    let x = if r == 1 {
                        0.5 * (p + q)
                    } else {
                        p + rng.next_f32() * (q - p)
                    };
                    (
                        x,
                        faces_at[&key(p)]
                            .iter()
                            .filter(|t| faces_at[&key(q)].contains(t))
                            .copied()
                            .collect(),
                    )
                }
            };
            assert!(faces.len() >= 2, "an open edge in a closed mesh");
            let x = target.as_dvec3();
            let from_outside = made % 2 == 0;
            let origin = if from_outside {
                // Inwards through every face at X: around the mean inward normal.
                let mean = -faces.iter().map(|&t| normals[t]).sum::<DVec3>().normalize();
                let d = (mean + 0.8 * random_unit(&mut rng)).normalize();
                let size = (p - q).length() as f64;
                x - d * size * (0.05 + 20.0 * rng.next_f32() as f64)
            } else {
                centre + random_unit(&mut rng) * inner * rng.next_f32() as f64
            };
            let o = origin.as_vec3();
            let d = target - o;
            let dd = d.as_dvec3();
            let cos_min = faces
                .iter()
                .map(|&t| (dd.normalize().dot(normals[t])).abs())
                .fold(1.0, f64::min);
            let enters = faces.iter().all(|&t| dd.dot(normals[t]) < 0.0);
            if cos_min < 0.1 || enters != from_outside {
                continue; // too grazing, or (rounded) not entering/leaving every face at X
            }
            made += 1;
            let ulp_x = ulp32(x.abs().max_element());
            let tol = 2.0 * 0.87 * ulp_x / (cos_min * dd.length()) + 4.0 * f32::EPSILON as f64;
            let ray = Ray::infinite(o, d);
            let hit = w.bvh().closest_hit(&ray);
            let ok = hit.is_some_and(|h| (h.t as f64 - 1.0).abs() <= tol);
            if !ok || !w.bvh().occluded(&ray) {
                failures.push(format!(
                    "{} ray {ray:?}: {hit:?}, tol {tol:e}",
                    if from_outside { "outside" } else { "inside" }
                ));
            }
        }
        tested += made;
    }
    assert_eq!(tested, 1_000_000);
    assert!(
        failures.is_empty(),
        "{} rays through cracks, e.g.\n{}",
        failures.len(),
        failures[..failures.len().min(5)].join("\n")
    );
}

// ---------------------------------------------------------------------------
// 3. Degenerate geometry
// ---------------------------------------------------------------------------

/// A scratch folder under the target directory, emptied first.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("hard_cases")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A lit quad with smooth normals, with and without junk: zero-area and
/// repeated-vertex triangles, NaN and infinite vertices, a zero-length vertex
/// normal, in two objects. Loading warns once per mesh with the counts, and
/// the junk changes nothing: local and global renders are bit-identical to
/// those of the clean file (the junk is dropped before the BVH, and the
/// zero-length normal is replaced by the face normal, which the clean file
/// gives). An index out of range is an error naming the file and line.
#[test]
fn degenerate_triangles_warn_and_change_nothing() {
    let dir = scratch("degenerate");
    let clean = "o quad\nv -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 1//1 3//1 4//1\n\
                 o tri\nv -1 -1 0.5\nv -0.5 -1 0.5\nv -1 -0.5 0.5\nf 5//1 6//1 7//1\n";
    let junk = "o quad\nv -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvn 0 0 1\nvn 0 0 0\nv nan 0 0\nv 1e39 0 0\nv 0 -1 0\nv 2 0 0\n\
                f 1//1 2//1 3//2\nf 1//1 3//1 4//1\nf 1//1 1//1 2//1\nf 1//1 2//1 5//1\nf 1//1 6//1 3//1\nf 1//1 7//1 2//1\n\
                o tri\nv -1 -1 0.5\nv -0.5 -1 0.5\nv -1 -0.5 0.5\nv -0.75 -1 0.5\nf 9//1 10//1 11//1\nf 9//1 10//1 12//1\nf 9//1 9//1 9//1\n";
    std::fs::write(dir.join("clean.obj"), clean).unwrap();
    std::fs::write(dir.join("junk.obj"), junk).unwrap();
    let toml = |file: &str| {
        format!(
            r#"
            [render]
            width = 24
            height = 24
            spp = 4
            max_depth = 4
            [camera]
            eye = [0.3, -0.2, 3]
            target = [0, 0, 0]
            [materials.m]
            kd = 0.6
            ks = 0.3
            shininess = 20
            [[objects]]
            shape = "mesh"
            file = "{file}"
            material = "m"
            [[objects]]
            shape = "rectangle"
            transform = {{ scale = 3, translate = [0, 0, -0.5] }}
            [[lights]]
            type = "point"
            position = [0.5, 0.5, 2]
            intensity = 3
            "#
        )
    };
    let build = |file: &str| {
        let s = parse_scene(&toml(file), &dir.join("scene.toml")).unwrap();
        World::build(&s).unwrap()
    };
    let (a, b) = (build("clean.obj"), build("junk.obj"));
    assert!(a.warnings().is_empty(), "{:?}", a.warnings());
    assert_eq!(
        b.warnings().len(),
        2,
        "one warning per mesh: {:?}",
        b.warnings()
    );
    assert!(
        b.warnings()[0].contains("dropped 4 triangles"),
        "{}",
        b.warnings()[0]
    );
    assert!(
        b.warnings()[0].contains("non-finite") && b.warnings()[0].contains("zero-area"),
        "{}",
        b.warnings()[0]
    );
    assert!(
        b.warnings()[0].contains("replaced 1 zero-length"),
        "{}",
        b.warnings()[0]
    );
    assert!(
        b.warnings()[1].contains("dropped 2 triangles"),
        "{}",
        b.warnings()[1]
    );
    assert_eq!(a.triangle_count(), b.triangle_count());
    for mode in [Mode::Local, Mode::Global] {
        // Both files' scenes have the same [render] table.
        let settings = Settings::of(
            &parse_scene(&toml("clean.obj"), &dir.join("scene.toml"))
                .unwrap()
                .render,
        );
        let (ra, rb) = (rendered(&a, &settings, mode), rendered(&b, &settings, mode));
        assert_all_finite(&rb, "junk");
        assert!(ra.image.mean().x > 0.01, "the quad is lit");
        assert_eq!(
            ra.image.pixels, rb.image.pixels,
            "{mode:?}: the junk changed the image"
        );
    }

    std::fs::write(
        dir.join("oob.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n",
    )
    .unwrap();
    let s = parse_scene(&toml("oob.obj"), &dir.join("scene.toml")).unwrap();
    let e = World::build(&s)
        .err()
        .expect("an index out of range is an error")
        .to_string();
    assert!(e.contains("oob.obj:5"), "{e}");
}

/// Scale invariance down to and up to the ends of the f32 range. Scaling a
/// scene by a power of two is exact in floating point (every coordinate,
/// ray and t scales exactly), and a directional light makes the radiance
/// independent of the scale, so the image must be the same bit for bit.
/// What breaks it: a vector whose squared length underflows or overflows in
/// f32 (a normal computed as normalize(p − c) on a sphere of radius 2⁻⁶⁶ or
/// 2⁶⁶ becomes 0 or NaN, a disk's normal from its inverse transform), or an
/// absolute epsilon anywhere. Analytic spheres and disks (intersected in f64)
/// at 2⁻⁶⁶ and 2⁴⁰ (geometry beyond world::MAX_COORDINATE ≈ 2⁴³ is refused:
/// obvhs's builder overflows there, see `huge_geometry_is_refused`); triangle
/// meshes at 2⁻⁴⁰ and 2⁴⁰: the watertight test's t is a product of three
/// coordinates, which stays within f32's normal range (≥ 2⁻¹²⁶) down to 2⁻⁴².
#[test]
fn scale_invariance_to_the_ends_of_f32() {
    let toml = |k: i32, triangles: bool| {
        let s = 2f64.powi(k);
        let shapes = if triangles {
            format!(
                r#"
                [[objects]]
                shape = "sphere"
                material = "m"
                radius = {r:e}
                tessellate = [8, 16]
                transform = {{ rotate = {{ axis = [1, 1, 0], angle = 30 }} }}
                [[objects]]
                shape = "cube"
                material = "m"
                transform = {{ scale = {c:e}, translate = [{x:e}, 0, 0] }}
                "#,
                r = s,
                c = 0.5 * s,
                x = 2.0 * s
            )
        } else {
            format!(
                r#"
                [[objects]]
                shape = "sphere"
                material = "m"
                radius = {r:e}
                [[objects]]
                shape = "disk"
                material = "m"
                transform = {{ scale = {d:e}, rotate = {{ axis = [0, 1, 0], angle = 60 }}, translate = [{x:e}, 0, 0] }}
                "#,
                r = s,
                d = 0.75 * s,
                x = 2.0 * s
            )
        };
        format!(
            r#"
            [render]
            width = 32
            height = 24
            spp = 2
            max_depth = 3
            [camera]
            eye = [{ex:e}, {ey:e}, {ez:e}]
            target = [{tx:e}, 0, 0]
            fov = 60
            [materials.m]
            kd = 0.7
            ks = 0.2
            shininess = 30
            {shapes}
            [[lights]]
            type = "directional"
            direction = [-1, -2, -1.5]
            irradiance = 2
            "#,
            ex = 0.5 * s,
            ey = 1.0 * s,
            ez = 5.0 * s,
            tx = 0.75 * s,
        )
    };
    for (triangles, small) in [(false, -66), (true, -40)] {
        for mode in [Mode::Local, Mode::Global] {
            let reference = rendered_toml(&toml(0, triangles), mode);
            assert!(
                reference.image.mean().x > 0.02,
                "{}",
                reference.image.mean()
            );
            for k in [small, 40] {
                let r = rendered_toml(&toml(k, triangles), mode);
                assert_all_finite(&r, "scaled");
                let differ = r
                    .image
                    .pixels
                    .iter()
                    .zip(&reference.image.pixels)
                    .filter(|(a, b)| a != b)
                    .count();
                assert_eq!(
                    differ, 0,
                    "{mode:?}, scale 2^{k}, triangles {triangles}: {differ} pixels differ from scale 1"
                );
            }
        }
    }
}

/// Geometry past world::MAX_COORDINATE is a clear error, not a panic in the
/// BVH builder (a sphere of radius 2⁶⁴ made obvhs index out of bounds).
#[test]
fn huge_geometry_is_refused() {
    for object in [
        "shape = \"sphere\"\nradius = 1.8e19",
        "shape = \"sphere\"\ncenter = [3e14, 0, 0]",
        "shape = \"cube\"\ntransform = { scale = 1e20 }",
        "shape = \"disk\"\ntransform = { translate = [0, -1e30, 0] }",
    ] {
        let toml = format!(
            "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[[objects]]\nname = \"big\"\n{object}\n"
        );
        let e = World::build(&scene(&toml))
            .err()
            .unwrap_or_else(|| panic!("{object}: accepted"))
            .to_string();
        assert!(
            e.starts_with("big: reaches") && e.contains("must lie within ±1e13"),
            "{e}"
        );
    }
}

// ---------------------------------------------------------------------------
// 4. Shading normals against geometric normals
// ---------------------------------------------------------------------------

/// Ray/triangle in f64 (Möller–Trumbore): (t, b1, b2).
fn triangle_f64(o: DVec3, d: DVec3, [a, b, c]: [DVec3; 3]) -> Option<(f64, f64, f64)> {
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det == 0.0 {
        return None;
    }
    let s = o - a;
    let u = s.dot(p) / det;
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    let t = e2.dot(q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some((t, u, v))
}

/// The rule, which is Mitsuba 3's: the BRDF is evaluated in the *shading*
/// frame only (`SurfaceInteraction::to_local` uses `sh_frame`; `diffuse`
/// tests cos θ of wi and wo in that frame), and `twosided` flips the frame to
/// the side of the viewer by the sign of the shading-frame cos θ of wi, i.e.
/// n' = sign(ns·v)·ns. No test against the geometric normal anywhere in the
/// BRDF or the integrator. The geometric normal enters only through
/// visibility: a shadow ray leaves from the side of ng that faces the light
/// (`Interaction::offset_p`: mulsign(n, dot(n, d))). So a light below the
/// facet's plane lights the facet only if nothing is in the way, and on a
/// closed mesh the mesh itself is in the way: on a convex mesh
///   L = kd/π · E · max(n'·l, 0) · [l·ng_out > 0]
/// exactly (a ray leaving a face outwards cannot meet a convex solid again;
/// one leaving inwards must cross it). The terminator therefore follows the
/// facets (a staircase of black facets where n'·l > 0 but l is below the
/// facet): that band is what the model implies, and nothing else may be dark
/// or bright. With `shadows = false` (no visibility), L = kd/π·E·max(n'·l, 0).
///
/// Checked sample by sample on an 8×16 sphere under a light 80° from the
/// view direction, against an f64 ray cast and the mesh's own vertex normals.
/// Catches: shading with ng, flipping by ng instead of ns, an extra
/// geometric-normal test (not Mitsuba's), and shadow acne on the facets that
/// the light grazes. Samples within 1e-6 of an edge (which facet they fall on
/// is a matter of rounding) or with |l·ng| < 1e-5 (the shadow answer is) are
/// left out. Tolerance 1e-5·kd/π·E: the interpolated normal is renormalised
/// f32, its error a few 1e-7.
#[test]
fn shading_normals_follow_mitsubas_rule_on_a_low_poly_sphere() {
    let toml = |shadows: bool| {
        format!(
            r#"
            [render]
            width = 96
            height = 96
            spp = 1
            shadows = {shadows}
            [camera]
            eye = [0, 0, 4]
            target = [0, 0, 0]
            fov = 35
            [materials.m]
            kd = 0.8
            [[objects]]
            shape = "sphere"
            material = "m"
            tessellate = [8, 16]
            transform = {{ rotate = {{ axis = [1, 0.2, 0], angle = 70 }} }}
            [[lights]]
            type = "directional"
            direction = [-0.98, -0.1, 0.17]
            irradiance = 2
            "#
        )
    };
    let l = -DVec3::new(-0.98, -0.1, 0.17).normalize();
    let scale = 0.8 / PI * 2.0;
    for shadows in [true, false] {
        let (w, settings) = build(&toml(shadows));
        let r = rendered(&w, &independent(settings), Mode::Local);
        assert_all_finite(&r, "low-poly sphere");
        let mesh = &w.meshes()[0];
        let normals = mesh
            .normals
            .as_ref()
            .expect("a tessellated sphere has vertex normals");
        let eye = w.camera().eye.as_dvec3();
        let (mut checked, mut band, mut flipped) = (0, 0, 0);
        for y in 0..96u32 {
            for x in 0..96u32 {
                let mut rng = Rng::new(0, (y * 96 + x) as u64, 0);
                let (jx, jy) = rng.next_2d();
                let d = w
                    .camera()
                    .direction(x as f32 + jx, y as f32 + jy)
                    .as_dvec3();
                let mut best: Option<(f64, usize, f64, f64)> = None;
                for t in 0..mesh.indices.len() {
                    let corners = mesh.corners(t).map(|p| p.as_dvec3());
                    if let Some((tt, u, v)) = triangle_f64(eye, d, corners)
                        && best.is_none_or(|b| tt < b.0)
                    {
                        best = Some((tt, t, u, v));
                    }
                }
                let got = r.image.get(x, y).as_dvec3().x;
                let Some((_, t, b1, b2)) = best else {
                    assert_eq!(got, 0.0, "pixel ({x}, {y})");
                    continue;
                };
                let [a, b, c] = mesh.corners(t).map(|p| p.as_dvec3());
                let ng = (b - a).cross(c - a).normalize(); // outward (the front)
                let [i, j, k] = mesh.indices[t];
                let ns = ((1.0 - b1 - b2) * normals[i as usize].as_dvec3()
                    + b1 * normals[j as usize].as_dvec3()
                    + b2 * normals[k as usize].as_dvec3())
                .normalize();
                let v = -d;
                let n = if ns.dot(v) < 0.0 { -ns } else { ns };
                if b1.min(b2).min(1.0 - b1 - b2) < 1e-6 || (shadows && l.dot(ng).abs() < 1e-5) {
                    continue;
                }
                let lit = !shadows || l.dot(ng) > 0.0;
                let expect = if lit { scale * n.dot(l).max(0.0) } else { 0.0 };
                assert!(
                    (got - expect).abs() <= 1e-5 * scale,
                    "shadows {shadows}, pixel ({x}, {y}): {got} vs the rule's {expect} (l·ng {}, l·n' {})",
                    l.dot(ng),
                    l.dot(n)
                );
                checked += 1;
                band += usize::from(!lit && n.dot(l) > 0.0);
                flipped += usize::from(ns.dot(v) < 0.0);
            }
        }
        assert!(checked > 2000, "{checked}");
        if shadows {
            // The rule's terminator band is in the picture: samples that face
            // the light by their shading normal but lie below it by their facet.
            assert!(band > 20, "only {band} samples in the terminator band");
        }
        eprintln!(
            "shadows {shadows}: {checked} samples, {band} in the terminator band, {flipped} with ns away from the eye"
        );
    }
}

// ---------------------------------------------------------------------------
// 5. Extreme shininess
// ---------------------------------------------------------------------------

fn phong_material(kd: f32, ks: f32, alpha: f32) -> illum::brdf::SurfaceMaterial {
    illum::brdf::SurfaceMaterial::new(&illum::scene::Material {
        name: "m".into(),
        ka: Vec3::splat(kd),
        kd: Vec3::splat(kd),
        ks: Vec3::splat(ks),
        shininess: alpha,
        emission: Vec3::ZERO,
    })
}

/// ∫ g(θ)·2π sin θ dθ over the lobe around the normal by Simpson's rule on
/// [0, min(π/2, 14/√(α+1))] (the lobe ∝ cos^α θ ≈ e^(−αθ²/2) is below e⁻⁹⁸
/// past 14 widths), 40 000 intervals: its own error is far below 1e-6.
fn lobe_integral(alpha: f32, g: impl Fn(Vec3) -> f64) -> f64 {
    let top = (14.0 / ((alpha as f64) + 1.0).sqrt()).min(PI / 2.0);
    let n = 40_000;
    let h = top / n as f64;
    let mut sum = 0.0;
    for i in 0..=n {
        let theta = i as f64 * h;
        let l = DVec3::new(theta.sin(), 0.0, theta.cos()).as_vec3();
        let w = if i == 0 || i == n {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        sum += w * g(l) * 2.0 * PI * theta.sin();
    }
    sum * h / 3.0
}

/// α = 0, 1, 10⁴, 10⁶. MODEL.md: the normalised lobe ks·(α+2)/(2π)·cos^α φ
/// has cosine-weighted integral 1 at normal incidence (v = n), and the
/// sampling density (α+1)/(2π)·cos^α φ about the mirror direction integrates
/// to 1. Both are integrated from the renderer's own f32 functions. The
/// tolerance, 1e-3, is the f32 evaluation's at α = 10⁶: the cosine is rounded
/// to ±u/2 = 3e-8, so each cos^α errs by a factor e^(±α·3e-8) = ±3%; the
/// rounding errors take both signs, and the lobe (1 − cos φ up to
/// 14²/(2α) ≈ 1e-4) spans ~1600 f32 steps, which average them to about
/// 3%/√1600 ≈ 1e-3. At α ≤ 10⁴ the same bound is 3e-4/40 ≈ 1e-5.
///
/// Sampling: 4096 stratified (u1, u2) pairs per α and a view 30° off the
/// normal give unit directions (or a rejection below the surface), a finite
/// positive pdf, and finite f·cos/pdf.
#[test]
fn extreme_shininess_lobe_integrates_and_samples_stay_valid() {
    use illum::brdf::{phong_brdf, phong_pdf, sample_phong};
    let n = Vec3::Z;
    for alpha in [0.0f32, 1.0, 1e4, 1e6] {
        let m = phong_material(0.0, 1.0, alpha);
        let albedo = lobe_integral(alpha, |l| phong_brdf(&m, n, l, n).x as f64 * l.z as f64);
        let tol = if alpha > 1e5 { 1e-3 } else { 2e-5 };
        assert!((albedo - 1.0).abs() < tol, "α {alpha}: ∫ f cos = {albedo}");
        let pdf = lobe_integral(alpha, |l| phong_pdf(&m, n, n, l) as f64);
        assert!((pdf - 1.0).abs() < tol, "α {alpha}: ∫ pdf = {pdf}");

        let m = phong_material(0.3, 0.7, alpha);
        let v = Vec3::new(0.5, 0.0, 0.75f32.sqrt());
        let mut accepted = 0;
        for i in 0..64 {
            for j in 0..64 {
                let (u1, u2) = ((i as f32 + 0.5) / 64.0, (j as f32 + 0.5) / 64.0);
                for u0 in [0.1, 0.9] {
                    let Some(l) = sample_phong(&m, n, v, u0, u1, u2) else {
                        continue;
                    };
                    accepted += 1;
                    assert!(
                        l.is_finite() && (l.length() - 1.0).abs() < 1e-5 && l.z > 0.0,
                        "α {alpha}: l {l}"
                    );
                    let p = phong_pdf(&m, n, v, l);
                    let f = phong_brdf(&m, n, l, v);
                    assert!(p.is_finite() && p > 0.0, "α {alpha}: pdf {p} at {l}");
                    assert!((f * l.z / p).is_finite(), "α {alpha}: weight at {l}");
                }
            }
        }
        assert!(accepted > 4096, "α {alpha}: {accepted}");
    }
}

// ---------------------------------------------------------------------------
// 6. Lights at the singularity
// ---------------------------------------------------------------------------

/// Renders the floor z = 0 (|x|, |y| ≤ 4, kd = 0.5) seen from 1 above with
/// `lights`, and checks every sample against `expect(p)` (the radiance at the
/// floor point p, in f64, and its tolerance; `None` leaves a sample out).
fn check_floor_lights(
    lights: &str,
    expect: impl Fn(DVec3) -> Option<(f64, f64)>,
    what: &str,
) -> usize {
    let (w, settings) = build(&format!(
        r#"
        [render]
        width = 48
        height = 48
        spp = 2
        [camera]
        eye = [0.01, 0.02, 1]
        target = [0, 0, 0]
        up = [0, 1, 0]
        fov = 60
        [materials.m]
        kd = 0.5
        [[objects]]
        shape = "rectangle"
        material = "m"
        transform = {{ scale = 4 }}
        {lights}
        "#
    ));
    let r = rendered(&w, &independent(settings), Mode::Local);
    assert_all_finite(&r, what);
    let eye = w.camera().eye.as_dvec3();
    let mut checked = 0;
    for y in 0..48u32 {
        for x in 0..48u32 {
            let (mut sum, mut tol) = (0.0, 0.0);
            let mut skip = false;
            for s in 0..2 {
                let mut rng = Rng::new(0, (y * 48 + x) as u64, s);
                let (jx, jy) = rng.next_2d();
                let d = w
                    .camera()
                    .direction(x as f32 + jx, y as f32 + jy)
                    .as_dvec3();
                let p = eye + d * (-eye.z / d.z);
                match expect(p) {
                    Some((v, t)) => {
                        sum += v;
                        tol += t;
                    }
                    None => skip = true,
                }
            }
            if skip {
                continue;
            }
            let want = sum / 2.0;
            let got = r.image.get(x, y).x as f64;
            assert!(
                (got - want).abs() <= tol / 2.0,
                "{what}: pixel ({x}, {y}): {got} vs {want} (tol {:e})",
                tol / 2.0
            );
            checked += 1;
        }
    }
    checked
}

/// A point light 10⁻⁶ above the floor: E = I·h/d³ with d² = ρ² + h², finite
/// everywhere, up to I/h² = 10¹² under the light (no pixel sample lands
/// exactly there). Tolerance: the renderer's hit point comes from f32
/// barycentrics on triangles 8 across, ≤ 3u·8 ≈ 2e-6 off in x and y, which
/// moves E ∝ ρ⁻³ by 3·2e-6/ρ relative; plus 1e-5 for the f32 evaluation. Exactly on the floor (h = 0): cos θ = 0 for every point, so the
/// floor is black (and the point under the light itself has no direction to
/// the light: no light, `sample_light` returns None). A spot exactly at its
/// cutoff still lights (φ ≤ θc) with S = cos^e θc, 0 with a beam-width ramp
/// (lights.rs); on the floor, samples within 10⁻⁴ rad of the cutoff or the
/// beam width are left out (which side f32 puts them on is rounding).
/// A directional light parallel to the floor: cos θ = 0 exactly, black;
/// 10⁻⁷ rad from parallel: E·10⁻⁷, finite and exact to 1e-5.
#[test]
fn lights_at_the_singularity() {
    let kd_pi = 0.5 / PI;
    let point = |h: f64| {
        move |p: DVec3| {
            let d2 = p.x * p.x + p.y * p.y + h * h;
            let v = kd_pi * 3.0 * h / (d2 * d2.sqrt());
            Some((v, v * (1e-5 + 6e-6 / d2.sqrt())))
        }
    };
    let n = check_floor_lights(
        "[[lights]]\ntype = \"point\"\nposition = [0, 0, 1e-6]\nintensity = 3",
        point(1e-6),
        "point 1e-6 above",
    );
    assert!(n > 2000);
    check_floor_lights(
        "[[lights]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = 3",
        |_| Some((0.0, 0.0)),
        "point on the floor",
    );
    check_floor_lights(
        "[[lights]]\ntype = \"point\"\nposition = [0.3, -0.2, 0]\nintensity = 3",
        |_| Some((0.0, 0.0)),
        "point on the floor, off centre",
    );

    let (cutoff, beam, e) = (20f64.to_radians(), 12f64.to_radians(), 5.0);
    let spot = |ramp: bool| {
        move |p: DVec3| {
            let q = DVec3::new(p.x, p.y, -1.0); // from the spot at (0, 0, 1)
            let d = q.length();
            let phi = (-q.z / d).acos();
            if (phi - cutoff).abs() < 1e-4 || (ramp && (phi - beam).abs() < 1e-4) {
                return None;
            }
            let falloff = if phi > cutoff { 0.0 } else { phi.cos().powf(e) };
            let ramp = if ramp && phi > beam {
                (cutoff - phi) / (cutoff - beam)
            } else {
                1.0
            };
            let lit = kd_pi * 3.0 * falloff * (1.0 / d) / (d * d);
            // f32 evaluation, 1e-4 relative; the hit point is ≤ 2e-6 off (see
            // above), which moves φ by ≤ 3e-6 and the ramp by 3e-6/(θc − θb).
            Some((lit * ramp, lit * (1e-4 + 3e-6 / (cutoff - beam))))
        }
    };
    let light = |extra: &str| {
        format!(
            "[[lights]]\ntype = \"spot\"\nposition = [0, 0, 1]\ndirection = [0, 0, -1]\nintensity = 3\ncutoff = 20\nexponent = 5\n{extra}"
        )
    };
    let n = check_floor_lights(&light(""), spot(false), "spot");
    assert!(n > 1000);
    check_floor_lights(&light("beam_width = 12"), spot(true), "spot with a ramp");
    // Exactly at the cutoff (the f32 cosine of 20°): S = cos⁵ 20° without a ramp, 0 with one.
    let c = 20f32.to_radians().cos();
    assert_eq!(illum::lights::spot_factor(c, 20.0, 5.0, None), c.powf(5.0));
    assert!(
        illum::lights::spot_factor(c, 20.0, 5.0, Some(12.0)) <= 1e-3,
        "the ramp ends at the cutoff"
    );
    assert_eq!(
        illum::lights::spot_factor(c.next_down(), 20.0, 5.0, None),
        0.0,
        "one ulp past the cutoff"
    );

    check_floor_lights(
        "[[lights]]\ntype = \"directional\"\ndirection = [1, 0, 0]\nirradiance = 2",
        |_| Some((0.0, 0.0)),
        "directional, parallel",
    );
    check_floor_lights(
        "[[lights]]\ntype = \"directional\"\ndirection = [1, 0, -1e-7]\nirradiance = 2",
        |_| Some((kd_pi * 2.0 * 1e-7, kd_pi * 2.0 * 1e-7 * 1e-5)),
        "directional, 1e-7 from parallel",
    );
}

// ---------------------------------------------------------------------------
// 8. Energy
// ---------------------------------------------------------------------------

/// The camera at the centre of a unit sphere, a point light of intensity π
/// there: every camera ray meets the wall at normal incidence.
fn furnace(kd: f64, ks: f64, alpha: f64, max_depth: i32, spp: u32) -> String {
    format!(
        r#"
        [render]
        width = 16
        height = 16
        spp = {spp}
        max_depth = {max_depth}
        [camera]
        eye = [0, 0, 0]
        target = [1, 0.3, 0.2]
        fov = 90
        [materials.wall]
        kd = {kd:e}
        ks = {ks:e}
        shininess = {alpha}
        [[objects]]
        shape = "sphere"
        material = "wall"
        [[lights]]
        type = "point"
        position = [0, 0, 0]
        intensity = 3.14159265358979
        "#
    )
}

/// MODEL.md, "Physical reading of a classic material": where m = max(kd + ks)
/// exceeds 1 the physical reading uses kd/m and ks/m, with one warning
/// naming the factor. Furnace at max_depth 2 (see
/// `furnace_with_kd_plus_ks_one_converges_to_its_analytic_value`): every
/// pixel is exactly kd' + ks'·(α+2)/2 with the scaled coefficients. kd 0.9,
/// ks 0.3, α 10: m = 1.2, kd' = 0.75, ks' = 0.25, pixel 0.75 + 0.25·6 = 2.25
/// (the file's numbers would give 0.9 + 0.3·6 = 2.7).
#[test]
fn energy_creating_materials_are_scaled_in_the_physical_reading() {
    let (w, settings) = build(&furnace(0.9, 0.3, 10.0, 2, 4));
    assert_eq!(w.warnings().len(), 1, "{:?}", w.warnings());
    assert!(
        w.warnings()[0].contains("`wall` has kd + ks = 1.2000 > 1 in a channel: the physical reading scales its kd and ks by 0.8333"),
        "{}",
        w.warnings()[0]
    );
    let r = rendered(&w, &settings, Mode::Global);
    for p in &r.image.pixels {
        assert!((p.x - 2.25).abs() < 1e-5 * 2.25, "scaled: {} vs 2.25", p.x);
    }
    // The local mode reads the same scaled coefficients (identity 1).
    let r = rendered(&w, &settings, Mode::Local);
    for p in &r.image.pixels {
        assert!((p.x - 2.25).abs() < 1e-5 * 2.25, "local: {} vs 2.25", p.x);
    }

    // --keep-coefficients: the file's numbers, and a warning that says so.
    let mut s = scene(&furnace(0.9, 0.3, 10.0, 2, 4));
    s.keep_coefficients = true;
    let w = World::build(&s).expect("scene builds");
    let settings = Settings::of(&s.render);
    assert_eq!(w.warnings().len(), 1, "{:?}", w.warnings());
    assert!(
        w.warnings()[0].contains("kept as the file gives it (--keep-coefficients)")
            && w.warnings()[0].contains("the global image may diverge"),
        "{}",
        w.warnings()[0]
    );
    let r = rendered(&w, &settings, Mode::Global);
    for p in &r.image.pixels {
        assert!((p.x - 2.7).abs() < 1e-5 * 2.7, "kept: {} vs 2.7", p.x);
    }

    // The classic reading keeps the file's numbers and does not warn:
    // kd·I·cos 0/1² + ks·I·1 = (0.9 + 0.3)·π.
    let classic = format!("model = \"classic\"\n{}", furnace(0.9, 0.3, 10.0, 2, 4));
    let (w, settings) = build(&classic);
    assert!(w.warnings().is_empty(), "{:?}", w.warnings());
    let r = rendered(&w, &settings, Mode::Local);
    let expected = 1.2 * std::f32::consts::PI;
    for p in &r.image.pixels {
        assert!(
            (p.x - expected).abs() < 1e-5 * expected,
            "classic: {} vs {expected}",
            p.x
        );
    }

    let w = world(&furnace(0.6, 0.4, 10.0, -1, 1));
    assert!(
        w.warnings().is_empty(),
        "kd + ks = 1 is allowed: {:?}",
        w.warnings()
    );
}

/// Kept energy-creating coefficients (--keep-coefficients) with no depth
/// limit: the throughput grows without bound, and the image stays finite
/// (a path ends when its throughput overflows f32). Every sample the path
/// tracer returns is finite (each path's radiance, as
/// `wavefront::trace_row` hands it over); the image loop drops those of
/// magnitude 2^31 or more (beyond its exact sums' range, `sample_sum`), and
/// only those.
#[test]
fn kept_energy_creating_materials_stay_finite() {
    use illum::scene::Rgb;
    use illum::wavefront::{PathSink, Wavefront, trace_row};
    /// Checks each sample and counts those beyond the sums' range.
    struct Samples {
        seen: u64,
        beyond: u64,
    }
    impl PathSink for Samples {
        fn path(&mut self, _offset: u32, l: Rgb) {
            assert!(l.is_finite(), "a sample {l}");
            self.seen += 1;
            if l.abs().max_element() >= illum::sample_sum::CHANNEL_LIMIT {
                self.beyond += 1;
            }
        }
        fn batch_ended(&mut self, _pixels: std::ops::Range<u32>) {}
    }
    for (kd, ks) in [(0.9, 0.3), (1e20, 1e20)] {
        let mut s = scene(&furnace(kd, ks, 10.0, -1, 16));
        s.keep_coefficients = true;
        let w = World::build(&s).expect("scene builds");
        assert_eq!(w.warnings().len(), 1, "{:?}", w.warnings());
        let settings = Settings::of(&s.render);
        let mut samples = Samples { seen: 0, beyond: 0 };
        let mut rays = 0;
        for y in 0..w.height() {
            let spp = 0..settings.spp;
            trace_row(
                &w,
                &settings,
                y,
                spp,
                Wavefront::chosen(),
                &mut samples,
                &mut rays,
            );
        }
        let pixels = u64::from(w.width()) * u64::from(w.height());
        assert_eq!(
            samples.seen,
            pixels * u64::from(settings.spp),
            "kd {kd} ks {ks}"
        );
        let r = rendered(&w, &settings, Mode::Global);
        assert_eq!(r.stats.rays, rays, "kd {kd} ks {ks}: the same paths");
        assert_eq!(
            r.stats.non_finite_samples, samples.beyond,
            "kd {kd} ks {ks}"
        );
        assert!(
            r.image.is_finite() && r.variance.is_finite(),
            "kd {kd} ks {ks}"
        );
    }
    // Scaled (the default), kd = ks = 1e20 becomes kd = ks = 0.5: finite too.
    let (w, settings) = build(&furnace(1e20, 1e20, 10.0, -1, 16));
    assert!(
        w.warnings()[0].contains("kd + ks = 2.000e20 > 1 in a channel: the physical reading scales its kd and ks by 5.000e-21"),
        "{}",
        w.warnings()[0]
    );
    assert_all_finite(
        &rendered(&w, &settings, Mode::Global),
        "kd = ks = 1e20 scaled",
    );
}

/// A furnace with kd + ks = 1 (kd 0.6, ks 0.4, α = 3) and the analytic value
/// of each bounce. The camera and a point light of intensity π sit at the
/// centre of a unit sphere, so every camera ray meets the wall at normal
/// incidence, v = n, and the light arrives along n: with A = ks(α+2)/2,
/// - max_depth 2 (direct): π·f_r·cos 0/1² = kd + A, exactly (no noise);
/// - max_depth 3 adds ∫ f_r(l, n) L₁(l) cos θ dω, where L₁, the direct light
///   leaving the wall point hit along l back towards the first point, is
///   kd + A cos^α θ (a chord makes equal angles with both normals), so the
///   bounce is 2∫₀¹ c (kd + A c^α)² dc = kd² + 2 kd ks + ks²(α+2)²/(4(α+1)).
///
/// (max_depth −1 has no finite value here: with albedo 1 at normal incidence
/// every bounce adds about as much again.) Each pixel's estimator has the same
/// distribution (the sphere is symmetric about the camera and light), so the
/// image mean is tested with the pooled per-sample variance: z < 4.
#[test]
fn furnace_with_kd_plus_ks_one_converges_to_its_analytic_value() {
    let (kd, ks, alpha) = (0.6f64, 0.4f64, 3.0f64);
    let a = ks * (alpha + 2.0) / 2.0;
    let direct = kd + a;
    let bounce = kd * kd + 2.0 * kd * ks + ks * ks * (alpha + 2.0).powi(2) / (4.0 * (alpha + 1.0));
    let r = rendered_toml(&furnace(kd, ks, alpha, 2, 4), Mode::Global);
    assert_all_finite(&r, "furnace depth 2");
    for p in &r.image.pixels {
        assert!(
            (p.x as f64 - direct).abs() < 1e-5 * direct,
            "depth 2: {} vs {direct}",
            p.x
        );
    }
    let spp = 256;
    let (w, settings) = build(&furnace(kd, ks, alpha, 3, spp));
    let r = rendered(&w, &independent(settings), Mode::Global);
    assert_all_finite(&r, "furnace depth 3");
    let n = r.image.pixels.len() as f64;
    let mean = r.image.pixels.iter().map(|p| p.x as f64).sum::<f64>() / n;
    let variance = r.variance.pixels.iter().map(|v| v.x as f64).sum::<f64>() / n;
    let se = (variance / (spp as f64 * n)).sqrt();
    let z = (mean - (direct + bounce)) / se;
    assert!(
        z.abs() < 4.0,
        "depth 3: {mean} vs {} (se {se:e}, z {z})",
        direct + bounce
    );
}

// ---------------------------------------------------------------------------
// 7. Degenerate cameras
// ---------------------------------------------------------------------------

/// A camera inside a closed object is legitimate and sees the inside: inside
/// a sphere of radius 2 (kd 0.5) with a point light of intensity 4 at its
/// centre, every camera ray meets the wall at normal incidence, so every
/// pixel is kd/π·I/r² = 0.5/π exactly (local mode; no sample may be black,
/// which back-face culling or a shadow ray blocked by the wall itself would
/// give). Tolerance 1e-5: f32 evaluation.
///
/// The clear errors, each naming its field: `up` parallel to the view
/// direction (also the default up looking straight down), `fov` 0, 180, more,
/// or negative, and a singular `matrix`. Legitimate but extreme cameras render
/// finite images: fov 10⁻⁶° and 179.999°, and an up 10⁻⁴ rad from the view
/// direction (look_at is computed in f64).
#[test]
fn degenerate_cameras() {
    let inside = |camera: &str| {
        format!(
            r#"
            [render]
            width = 16
            height = 12
            spp = 2
            [camera]
            {camera}
            [materials.m]
            kd = 0.5
            [[objects]]
            shape = "sphere"
            radius = 2
            material = "m"
            center = [0.1, 0.2, 0.3]
            [[lights]]
            type = "point"
            position = [0.1, 0.2, 0.3]
            intensity = 4
            "#
        )
    };
    let expect = 0.5 / PI;
    let r = rendered_toml(
        &inside("eye = [0.1, 0.2, 0.3]\ntarget = [1, 1, 1]"),
        Mode::Local,
    );
    assert_all_finite(&r, "inside");
    for p in &r.image.pixels {
        assert!(
            (p.x as f64 - expect).abs() < 1e-5 * expect,
            "inside the sphere: {} vs {expect}",
            p.x
        );
    }
    // Off centre inside, the image is no longer uniform, but nothing is black.
    let r = rendered_toml(
        &inside("eye = [1.2, -0.5, 0.3]\ntarget = [0, 1, 0]"),
        Mode::Local,
    );
    assert!(
        r.image.pixels.iter().all(|p| p.x > 0.0),
        "a black pixel inside the sphere"
    );

    for (camera, field, text) in [
        (
            "eye = [0, 0, 0]\ntarget = [0, 0, 1]\nup = [0, 0, 2]",
            "camera.up",
            "parallel to the view direction",
        ),
        (
            "eye = [0, 5, 0]\ntarget = [0, 0, 0]",
            "camera.up",
            "parallel to the view direction",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [0, 0, 1]\nup = [0, 0, -1]",
            "camera.up",
            "parallel",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [0, 0, 0]",
            "camera.target",
            "zero-length",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [1, 0, 0]\nfov = 0",
            "camera.fov",
            "(0, 180)",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [1, 0, 0]\nfov = 180",
            "camera.fov",
            "(0, 180)",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [1, 0, 0]\nfov = 270",
            "camera.fov",
            "(0, 180)",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [1, 0, 0]\nfov = -30",
            "camera.fov",
            "(0, 180)",
        ),
        (
            "eye = [0, 0, 0]\ntarget = [1, 0, 0]\nfov = nan",
            "camera.fov",
            "finite",
        ),
        (
            "matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]",
            "camera.matrix",
            "singular",
        ),
        (
            "matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 1]]",
            "camera.matrix",
            "singular",
        ),
        (
            "matrix = [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]",
            "camera.matrix",
            "scale",
        ),
    ] {
        let e = parse_scene(&inside(camera), Path::new("cam.toml"))
            .err()
            .unwrap_or_else(|| panic!("accepted: {camera}"))
            .to_string();
        assert!(
            e.starts_with("cam.toml:") && e.contains(&format!(": {field}: ")) && e.contains(text),
            "{camera}: {e}"
        );
    }

    let tilted = 1e-4f64;
    for camera in [
        "eye = [0.1, 0.2, 0.3]\ntarget = [1, 1, 1]\nfov = 1e-6".to_string(),
        "eye = [0.1, 0.2, 0.3]\ntarget = [1, 1, 1]\nfov = 179.999".to_string(),
        format!(
            "eye = [0.1, 0.2, 0.3]\ntarget = [0.1, 0.2, 2]\nup = [{:e}, 0, 1]",
            tilted.tan()
        ),
    ] {
        let r = rendered_toml(&inside(&camera), Mode::Local);
        assert_all_finite(&r, &camera);
        assert!(
            r.image.pixels.iter().all(|p| p.x > 0.0),
            "{camera}: black pixels"
        );
    }
}

// ---------------------------------------------------------------------------
// 9. Random rays against brute force, through the world
// ---------------------------------------------------------------------------

/// The world's BVH primitives as `Primitive`s, in the world's order.
fn world_primitives(w: &World) -> Vec<Primitive> {
    use illum::world::PrimRef;
    w.prims()
        .iter()
        .map(|p| match *p {
            PrimRef::Triangle { mesh, tri } => {
                Primitive::Triangle(w.meshes()[mesh as usize].corners(tri as usize))
            }
            PrimRef::Sphere(i) => Primitive::Sphere {
                center: w.spheres()[i as usize].center,
                radius: w.spheres()[i as usize].radius,
            },
            PrimRef::Disk(i) => Primitive::Disk {
                to_local: w.disks()[i as usize].to_local,
            },
        })
        .collect()
}

mod world_vs_brute_force {
    use super::{
        Primitive, Ray, Scene, Vec3, World, closest_hit_brute_force, occluded_brute_force,
        random_unit, scene, world_primitives,
    };
    use glam::{Mat4, Quat};
    use illum::rng::Rng;
    use illum::scene::{Object, Shape};
    use proptest::prelude::*;

    fn random_scene(rng: &mut Rng, n: usize, scale: f32, offset: Vec3) -> Scene {
        let mut s =
            scene("[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"cube\"\n");
        s.objects.clear();
        let mut u = || rng.next_f32();
        for i in 0..n {
            let centre =
                offset + scale * Vec3::new(u() * 2.0 - 1.0, u() * 2.0 - 1.0, u() * 2.0 - 1.0);
            let size = scale * 10f32.powf(-2.0 * u());
            let axis = Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5 + 1e-3).normalize();
            let rot = Quat::from_axis_angle(axis, u() * std::f32::consts::TAU);
            let stretch = Vec3::new(size, size * (0.1 + u()), size * (0.1 + u()));
            let to_world = Mat4::from_scale_rotation_translation(stretch, rot, centre);
            let (shape, to_world) = match i % 5 {
                0 => (
                    Shape::Sphere {
                        center: centre,
                        radius: size,
                        tessellate: None,
                    },
                    Mat4::IDENTITY,
                ),
                1 => (
                    Shape::Sphere {
                        center: Vec3::ZERO,
                        radius: 1.0,
                        tessellate: Some((3 + (u() * 6.0) as u32, 3 + (u() * 9.0) as u32)),
                    },
                    to_world,
                ),
                2 => (Shape::Disk, to_world),
                3 => (Shape::Rectangle, to_world),
                _ => (Shape::Cube, to_world),
            };
            s.objects.push(Object {
                name: format!("o{i}"),
                shape,
                material: None,
                to_world,
            });
        }
        s
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

        /// Random rectangles, cubes, tessellated and analytic spheres and
        /// disks at random scales (10⁻³…10³) and offsets (0 or 10³ scales away),
        /// built by `World::build`; random rays, half aimed at a primitive's
        /// vertex or centre. The world's BVH closest hit equals the brute-force
        /// loop over the world's primitives: same primitive (another only at
        /// the same t within 1e-5 relative: a tie at a shared edge or vertex,
        /// which the BVH's 4-wide triangle test may round one ulp apart from
        /// the scalar test), t within 1e-5 relative; and occluded()
        /// agrees with the brute-force any hit, with and without a finite tmax.
        #[test]
        fn world_bvh_matches_brute_force(seed in any::<u64>(), n in 1usize..40, log_scale in -3.0f32..3.0, far in any::<bool>()) {
            let mut rng = Rng::new(seed, 1, 2);
            let scale = 10f32.powf(log_scale);
            let offset = if far { random_unit(&mut rng).as_vec3() * scale * 1e3 } else { Vec3::ZERO };
            let w = World::build(&random_scene(&mut rng, n, scale, offset)).unwrap();
            let prims = world_primitives(&w);
            for k in 0..64 {
                let o = offset + random_unit(&mut rng).as_vec3() * scale * 2.0 * rng.next_f32();
                let dir = if k % 2 == 0 {
                    random_unit(&mut rng).as_vec3()
                } else {
                    let target = match prims[(rng.next_u64() % prims.len() as u64) as usize] {
                        Primitive::Triangle([a, b, c]) => [a, b, c][(rng.next_u64() % 3) as usize],
                        Primitive::Sphere { center, radius } => center + radius * random_unit(&mut rng).as_vec3(),
                        Primitive::Disk { to_local } => to_local.inverse().transform_point3(Vec3::ZERO),
                    };
                    target - o
                };
                let tmax = if k % 3 == 0 { scale * 2.0 * rng.next_f32() / dir.length().max(1e-30) } else { f32::INFINITY };
                let ray = Ray::new(o, dir, tmax);
                let (got, want) = (w.bvh().closest_hit(&ray), closest_hit_brute_force(&prims, &ray));
                match (got, want) {
                    (None, None) => {}
                    (Some(g), Some(b)) => {
                        prop_assert!((g.t - b.t).abs() <= 1e-5 * b.t, "t: bvh {g:?} brute force {b:?} for {ray:?}");
                        prop_assert!(g.prim == b.prim || (g.t - b.t).abs() <= 1e-5 * b.t, "primitive: bvh {g:?} brute force {b:?} for {ray:?}");
                    }
                    _ => prop_assert!(false, "bvh {got:?} brute force {want:?} for {ray:?}"),
                }
                prop_assert_eq!(w.bvh().occluded(&ray), occluded_brute_force(&prims, &ray), "occluded for {:?}", ray);
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Bad input: sizes
// ---------------------------------------------------------------------------

/// An image too large is refused before anything is allocated: by the scene
/// limits (2^28 pixels, 2^40 samples: `check_render`, in the parser and for
/// the command line's overrides) and by the machine's memory
/// (`check_memory`, 60 bytes a pixel at the peak). The command line answers
/// at once with the message: a process that tried to allocate 65536² pixels
/// (250 GiB) would be killed or take minutes, not exit 1 within seconds.
#[test]
fn oversized_images_are_refused_before_allocating() {
    use illum::render::{PEAK_BYTES_PER_PIXEL, check_memory};
    use illum::scene::file::check_render;
    let mut r = illum::scene::RenderSettings {
        width: 16384,
        height: 16384,
        ..Default::default()
    };
    assert!(check_render(&r).is_ok(), "2^28 pixels are allowed");
    r.height += 1;
    assert!(check_render(&r).unwrap_err().1.contains("image too large"));
    let r = illum::scene::RenderSettings {
        width: 1024,
        height: 1024,
        spp: 1 << 21,
        ..Default::default()
    };
    assert!(check_render(&r).unwrap_err().1.contains("samples"));
    // A machine of 1 GiB takes 1024² pixels (60 MiB), not 8192² (3.75 GiB).
    assert!(check_memory(1024, 1024, Some(1 << 30)).is_ok());
    let e = check_memory(8192, 8192, Some(1 << 30)).unwrap_err();
    assert!(e.contains("need about 3.8 GiB, it has 1.0 GiB"), "{e}");
    assert_eq!(
        check_memory(8192, 8192, None),
        Ok(()),
        "unknown memory: the scene limits alone"
    );
    const { assert!(16384u64 * 16384 * PEAK_BYTES_PER_PIXEL < 16 << 30) };

    let dir = scratch("oversized");
    let file = dir.join("s.toml");
    std::fs::write(
        &file,
        "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"sphere\"\n",
    )
    .unwrap();
    for (args, text) in [
        (
            vec!["--width", "65536", "--height", "65536"],
            "image too large",
        ),
        (vec!["--spp", "4294967295"], "samples"),
    ] {
        let start = std::time::Instant::now();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_illum"))
            .args([
                "render",
                file.to_str().unwrap(),
                "-o",
                dir.join("o.png").to_str().unwrap(),
            ])
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(text),
            "{args:?}: {stderr}"
        );
        assert!(
            start.elapsed().as_secs() < 20,
            "{args:?}: took {:?}",
            start.elapsed()
        );
    }
    std::fs::write(&file, "[render]\nwidth = 100000\nheight = 100000\n[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"sphere\"\n").unwrap();
    let e = illum::scene::load_scene(&file).unwrap_err().to_string();
    assert!(e.contains("s.toml:1: render: image too large"), "{e}");
}

/// The spawn offset on its own (`float_error::spawn_origin`, which replaced the
/// Wächter–Binder offset): rays leaving a triangle from a hit point computed
/// as the renderer computes it (f32 barycentrics, `barycentric_error`) never
/// hit that triangle or its coplanar neighbour across a shared edge, for
/// triangles 10⁻⁴ … 10⁵ across, 0 … 10⁵ from the origin, any orientation, any
/// direction into the side left, grazing ones included (cos down to 10⁻⁶);
/// the same for analytic spheres (outwards: no hit; inwards: only the far
/// side) through `World::surface_point`. 4·10⁵ rays.
#[test]
fn spawned_rays_never_hit_their_own_surface() {
    use illum::float_error::{barycentric_error, spawn_origin};
    let mut rng = Rng::new(11, 0, 0);
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f32() as f64;
    let mut tested = 0;
    let mut failures = Vec::new();
    for i in 0..300_000 {
        let size = 10f64.powf(uniform(-4.0, 5.0));
        let dist = if i % 8 == 0 {
            0.0
        } else {
            10f64.powf(uniform(-4.0, 5.0))
        };
        let mut r2 = Rng::new(12, i, 0);
        let centre = random_unit(&mut r2) * dist;
        let (e1, e2) = (random_unit(&mut r2) * size, random_unit(&mut r2) * size);
        let [a, b, c, d] =
            [centre, centre + e1, centre + e1 + e2, centre + e2].map(|p| p.as_vec3());
        let n64 = (b - a).as_dvec3().cross((c - a).as_dvec3());
        if !(n64.length() > 1e-2 * (b - a).length() as f64 * (c - a).length() as f64) {
            continue; // a sliver after rounding
        }
        let n = n64.normalize();
        // The point, as World::surface_point computes it.
        let (b1, b2) = (r2.next_f32(), r2.next_f32());
        let (b1, b2) = if b1 + b2 > 1.0 {
            (1.0 - b1, 1.0 - b2)
        } else {
            (b1, b2)
        };
        let b0 = 1.0 - b1 - b2;
        let p = a * b0 + b * b1 + c * b2;
        let err = barycentric_error(a, b, c, b0, b1, b2);
        let side = if i % 2 == 0 { n } else { -n };
        let mut dir = random_unit(&mut r2);
        if dir.dot(side) < 0.0 {
            dir = -dir;
        }
        if i % 4 == 0 {
            // Grazing: cos θ between 1e-6 and 1e-2 from the plane.
            let t = (dir - side * dir.dot(side)).normalize();
            let cos = 10f64.powf(-6.0 + 4.0 * r2.next_f32() as f64);
            dir = (t * (1.0 - cos * cos).sqrt() + side * cos).normalize();
        }
        let o = spawn_origin(p, err, side.as_vec3());
        let ray = Ray::infinite(o, dir.as_vec3());
        let quad = [
            Primitive::Triangle([a, b, c]),
            Primitive::Triangle([a, c, d]),
        ];
        if let Some(h) = closest_hit_brute_force(&quad, &ray) {
            failures.push(format!(
                "triangle {:?} p {p} o {o} dir {dir}: {h:?}",
                [a, b, c]
            ));
        }
        tested += 1;
    }
    assert!(tested > 250_000, "{tested}");

    // Spheres, through the world (surface_point re-projects the hit).
    for i in 0..100_000u64 {
        let mut r2 = Rng::new(13, i, 0);
        let dist = if i % 8 == 0 {
            0.0
        } else {
            10f64.powf(-4.0 + 9.0 * r2.next_f32() as f64)
        };
        let centre = (random_unit(&mut r2) * dist).as_vec3();
        let radius = (10f64.powf(-4.0 + 9.0 * r2.next_f32() as f64)).max(1e-3 * dist) as f32;
        let w = world(&format!(
            "[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"sphere\"\ncenter = [{:e}, {:e}, {:e}]\nradius = {radius:e}\n",
            centre.x, centre.y, centre.z
        ));
        let s = w.spheres()[0];
        // A camera ray from outside to a random point of the sphere.
        let target = s.center.as_dvec3() + random_unit(&mut r2) * s.radius as f64;
        let from = target + random_unit(&mut r2) * s.radius as f64 * 3.0;
        let ray = Ray::infinite(from.as_vec3(), (target - from).as_vec3());
        let Some(hit) = w.bvh().closest_hit(&ray) else {
            continue;
        };
        let sp = w.surface_point(&ray, &hit);
        let outwards = i % 2 == 0;
        let side = if outwards { sp.ng } else { -sp.ng };
        let mut dir = random_unit(&mut r2).as_vec3();
        if dir.dot(side) < 0.0 {
            dir = -dir;
        }
        let o = spawn_origin(sp.p, sp.p_error, side);
        let h = w.bvh().closest_hit(&Ray::infinite(o, dir));
        let ok = match h {
            None => outwards,
            // Inwards, the far side: at least a chord of length 2r·cos θ away.
            Some(h) => {
                !outwards && h.t as f64 >= 0.5 * 2.0 * s.radius as f64 * dir.dot(side) as f64
            }
        };
        if !ok {
            failures.push(format!(
                "sphere {s:?} p {} o {o} dir {dir} outwards {outwards}: {h:?}",
                sp.p
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} self-hits, e.g.\n{}",
        failures.len(),
        failures[..failures.len().min(5)].join("\n")
    );
}

/// No input makes a render run without end. Before rr_depth only max_depth
/// ends a path; with max_depth = −1 in a closed furnace of albedo 1 (kd = 1:
/// the throughput stays exactly 1), a path runs rr_depth bounces, so rr_depth
/// is at most 1000 (4·10⁹ was accepted): at 1000 such a render finishes, with
/// every pixel finite and at least rr_depth − 1 = 999 (each bounce adds the
/// direct light kd·I/(π r²) = 1 before roulette can stop it). Shadow rays to
/// area lights, pixels × spp × light_samples, are capped at 2⁴⁰ like the
/// samples.
#[test]
fn path_length_and_shadow_ray_count_are_bounded() {
    let text = furnace(1.0, 0.0, 1.0, -1, 1).replace(
        "max_depth = -1",
        "max_depth = -1\nrr_depth = 1000\nwidth = 4\nheight = 4",
    );
    let text = text
        .replacen("width = 16\n", "", 1)
        .replacen("height = 16\n", "", 1);
    let r = rendered_toml(&text, Mode::Global);
    assert_all_finite(&r, "albedo-1 furnace, rr_depth 1000");
    assert!(
        r.image.pixels.iter().all(|p| p.x >= 999.0),
        "{:?}",
        r.image.pixels[0]
    );
    let e = parse_scene(
        &text.replace("rr_depth = 1000", "rr_depth = 1001"),
        Path::new("f.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("render.rr_depth: must be at most 1000"), "{e}");
    let e = parse_scene(
        &text
            .replace("rr_depth = 1000", "light_samples = 4000000000")
            .replace("spp = 1\n", "spp = 1000\n"),
        Path::new("f.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("render.light_samples: too large"), "{e}");
}
