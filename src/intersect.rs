//! Rays, primitives and the robust ray/primitive intersection tests.
//!
//! Everything here works on world-space geometry with `tmin` implicitly 0:
//! secondary rays do not use an epsilon `tmin` but start at an origin pushed off
//! the surface by its rounding-error bound
//! ([`spawn_origin`](crate::float_error::spawn_origin)). The tests are:
//!
//! * **Triangles** — the watertight test of Woop, Benthin and Wald,
//!   *"Watertight Ray/Triangle Intersection"*, JCGT 2(1), 2013, in `f32`, with
//!   the paper's fallback to `f64` for the edge functions when one of them is
//!   exactly 0, and the conservative `t > 0` test of Pharr, Jakob and Humphreys
//!   (*PBRT* 3rd ed., §3.9.6 "Robust Triangle Intersections"; its error bound
//!   of the sheared x, y corrected for unnormalised directions). The BVH runs
//!   the same arithmetic on 4 triangles at a time. On top of the paper a tie-breaking
//!   rule decides which triangle owns an edge (or vertex) that the ray hits
//!   exactly, so that a ray through an edge shared by two triangles hits
//!   *exactly one* of them (see [`intersect_triangle`]).
//! * **Spheres** — the numerically robust quadratic of Haines, Günther and
//!   Akenine-Möller, *"Precision Improvements for Ray/Sphere Intersection"*,
//!   Ray Tracing Gems ch. 7 (2019): the discriminant is computed from the
//!   vector `f = origin − center` minus its projection on the direction, and the
//!   roots from the stable `q = b' + sign(b')·√(aΔ)`. It runs in `f64` (as cheap
//!   as `f32` for scalar code) so origins far from a small sphere stay accurate.
//! * **Disks** — the ray is taken into the disk's local space by `to_local`
//!   (the direction is *not* renormalised, so `t` is the world-space `t`), and
//!   intersected with `z = 0`, accepting `x² + y² ≤ 1`; also in `f64`.

// The tests are written `!(a < b)` on purpose: they must also fail for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::float_error::gamma;
use glam::{DMat4, DVec3, Mat4, Vec3};

/// A ray `origin + t·dir` for `0 < t < tmax`. `dir` need not be normalised
/// (`t` is then in units of `dir`); `tmax` may be `f32::INFINITY`.
///
/// There is no `tmin`: a ray leaving a surface must start at
/// [`spawn_origin`](crate::float_error::spawn_origin)`(p, p_error, ng)`
/// instead of at `p`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Where the ray starts (`t = 0`, excluded).
    pub origin: Vec3,
    /// The direction; any length but zero.
    pub dir: Vec3,
    /// The end (excluded); may be infinite.
    pub tmax: f32,
}

impl Ray {
    /// A ray for `0 < t < tmax`.
    pub fn new(origin: Vec3, dir: Vec3, tmax: f32) -> Ray {
        Ray { origin, dir, tmax }
    }

    /// A ray without an upper bound.
    pub fn infinite(origin: Vec3, dir: Vec3) -> Ray {
        Ray::new(origin, dir, f32::INFINITY)
    }
}

/// World-space geometry as the BVH sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    /// Corners `v0, v1, v2`; both sides are hit.
    Triangle([Vec3; 3]),
    /// Both sides are hit (a ray starting inside hits the far side).
    Sphere {
        /// The center.
        center: Vec3,
        /// The radius (its absolute value is used).
        radius: f32,
    },
    /// The unit disk `x² + y² ≤ 1, z = 0` in the local space of `to_local`
    /// (world → local, an invertible affine map); both sides are hit.
    Disk {
        /// World → local (the inverse of the disk's placement).
        to_local: Mat4,
    },
}

/// A ray/primitive intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit, `0 < t < ray.tmax`.
    pub t: f32,
    /// Index of the primitive in the slice given to [`crate::bvh::Bvh::build`]
    /// (or to [`closest_hit_brute_force`]).
    pub prim: u32,
    /// Barycentric coordinate of `v1` (triangles; 0 for spheres and disks).
    pub b1: f32,
    /// Barycentric coordinate of `v2` (triangles; 0 for spheres and disks).
    /// The hit point is `(1 − b1 − b2)·v0 + b1·v1 + b2·v2`.
    pub b2: f32,
}

/// A ray with its per-ray constants computed once: the inverse direction and
/// octant for the BVH node test, and the axis permutation and shear of the
/// watertight triangle test (Woop et al. 2013, §3: `kz` is the dominant axis of
/// the direction, `kx, ky` the other two, swapped when `dir[kz] < 0` to keep the
/// winding; `sx = dx/dz`, `sy = dy/dz`, `sz = 1/dz`, here as products with
/// `1/dz`: as watertight, since the constants are shared by all triangles).
///
/// Built by [`PreparedRay::new`], which refuses rays that cannot hit anything
/// meaningful: a non-finite origin or direction, a zero direction, or a `tmax`
/// that is not `> 0` (NaN included).
#[derive(Clone, Copy, Debug)]
pub struct PreparedRay {
    /// The ray's origin.
    pub origin: Vec3,
    /// The ray's direction.
    pub dir: Vec3,
    /// The ray's `tmax`.
    pub tmax: f32,
    /// `1 / dir`, per component (±∞ for a zero component).
    pub inv_dir: Vec3,
    /// Octant bits in obvhs's `oct_inv4` convention (child traversal order).
    pub oct_inv4: u32,
    pub(crate) kx: usize,
    pub(crate) ky: usize,
    pub(crate) kz: usize,
    /// The origin's coordinates in the permuted order `kx, ky, kz`.
    pub(crate) okx: f32,
    pub(crate) oky: f32,
    pub(crate) okz: f32,
    pub(crate) sx: f32,
    pub(crate) sy: f32,
    pub(crate) sz: f32,
}

impl PreparedRay {
    /// The per-ray constants of `ray`, or `None` for a ray that hits nothing.
    ///
    /// Every traversal starts here, so it is written for few instructions
    /// and no branch on the dominant axis, a coin toss for incoherent rays
    /// (the nested `if`s of `tests::prepared_reference`, which it equals,
    /// compiled to two branches that mispredict often).
    #[inline(always)]
    pub fn new(ray: &Ray) -> Option<PreparedRay> {
        let (o, d) = (ray.origin, ray.dir);
        // `x − x` is 0 exactly for finite `x` and NaN for ±∞ and NaN, so the
        // sum below is 0 iff all six coordinates are finite (one comparison
        // of the sum instead of six finiteness tests and their branches).
        #[allow(clippy::eq_op)] // `x − x` on purpose: the finiteness test
        let f = (o - o) + (d - d);
        let ad = d.abs();
        // A sum of non-negative floats is at least their maximum: 0 iff all
        // three are (for finite ones; the others are refused anyway). One
        // comparison again, where `d == Vec3::ZERO` made three (and the
        // vector `==` above four): ~15 instructions fewer a ray.
        let nonzero = ad.x + ad.y + ad.z != 0.0;
        if !((ray.tmax > 0.0) & (f.x + f.y + f.z == 0.0) & nonzero) {
            return None;
        }
        // kz: x if |dx| > |dy| and |dx| > |dz|; else y if |dy| > |dz| (and
        // |dx| ≤ |dy|); else z. In arithmetic on the comparisons: as `if`s
        // (even on bools combined with `&`), LLVM kept two branches. The
        // product is 0 for x, 2 − 1 for y, 2 − 0 for z: in 0..=2, which LLVM
        // sees (no bounds checks on the indexing below).
        let x_gt_y = ad.x > ad.y;
        let is_x = x_gt_y & (ad.x > ad.z);
        let is_y = !x_gt_y & (ad.y > ad.z);
        let kz = (!is_x) as usize * (2 - is_y as usize);
        // Arrays, not `Vec3`'s indexing (a branch per access on this
        // unpredictable axis choice).
        let (oa, da) = (o.to_array(), d.to_array());
        // kx = (kz + 1) mod 3, ky = (kz + 2) mod 3, without a table in memory.
        let kx = if kz == 2 { 0 } else { kz + 1 };
        let ky = if kz == 0 { 2 } else { kz - 1 };
        let (kx, ky) = if da[kz] < 0.0 { (ky, kx) } else { (kx, ky) };
        let oct_inv4 = (if d.x < 0.0 { 0 } else { 0x0404_0404 })
            | (if d.y < 0.0 { 0 } else { 0x0202_0202 })
            | (if d.z < 0.0 { 0 } else { 0x0101_0101 });
        let inv_dir = Vec3::ONE / d;
        let inv_kz = inv_dir.to_array()[kz];
        Some(PreparedRay {
            origin: o,
            dir: d,
            tmax: ray.tmax,
            inv_dir,
            oct_inv4,
            kx,
            ky,
            kz,
            okx: oa[kx],
            oky: oa[ky],
            okz: oa[kz],
            // The paper divides; multiplying by 1/dz is as watertight (the
            // constants are per ray, shared by all triangles) and cheaper.
            sx: da[kx] * inv_kz,
            sy: da[ky] * inv_kz,
            sz: inv_kz,
        })
    }
}

/// Whether a triangle owns its edge `P → Q` (2-D sheared coordinates,
/// `dx, dy = Q − P`, already multiplied by the sign of the triangle's
/// determinant) when the ray passes exactly through it (edge function exactly
/// 0). This is the rasterisers' "top-left" rule, derived from moving the ray by
/// an infinitesimal `(η, η²)`: the perturbed edge function is `η·dy − η²·dx`, so
/// the ray is inside iff `dy > 0`, or `dy == 0` and `dx < 0`. The edge seen
/// from the neighbouring triangle is `−(dx, dy)`, so exactly one of two
/// triangles sharing an edge (and, as the perturbation is one consistent point,
/// exactly one of a fan around a shared vertex) owns the ray.
#[inline(always)]
fn owns_edge(dx: f32, dy: f32) -> bool {
    dy > 0.0 || (dy == 0.0 && dx < 0.0)
}

/// Vertices relative to the ray origin, permuted and sheared (Woop et al. §3).
#[derive(Clone, Copy)]
struct Sheared {
    ax: f32,
    ay: f32,
    bx: f32,
    by: f32,
    cx: f32,
    cy: f32,
    az: f32,
    bz: f32,
    cz: f32,
}

/// The watertight ray/triangle test (Woop, Benthin, Wald 2013), for
/// `0 < t < tmax`. Vertices are read as `[x, y, z, _]`. Returns
/// `(t, b1, b2)` with `b1, b2` the barycentrics of `v1, v2`.
///
/// After translating the vertices to the ray origin, permuting the axes so the
/// ray's dominant axis is `z` and shearing so that the ray becomes the `+z` axis,
/// the hit test is three 2-D edge functions `U, V, W` at the origin. Shared
/// vertices of neighbouring triangles are transformed bit-identically, so the
/// edge function of a shared edge is the exact negation in both; the signs are
/// exact (a rounded product difference that is not 0 has the exact sign, and
/// when it is 0 the edge functions are recomputed in `f64`, where the products
/// of `f32` are exact). There are therefore no cracks between triangles; an edge
/// function that is still exactly 0 means the ray passes exactly through the
/// edge, and the tie is broken by `owns_edge` (a "top-left" rule) so that only
/// one triangle reports it. The distance test is made conservative with PBRT's error bound
/// `δt` on the computed `t` (hits with `t ≤ δt` may lie behind the origin and
/// are refused).
#[inline(always)]
pub fn intersect_triangle(
    r: &PreparedRay,
    v0: &[f32; 4],
    v1: &[f32; 4],
    v2: &[f32; 4],
    tmax: f32,
) -> Option<(f32, f32, f32)> {
    // `& 3` lets the compiler drop the bounds checks (kx, ky, kz < 3).
    let (kx, ky, kz) = (r.kx & 3, r.ky & 3, r.kz & 3);
    let a_z = v0[kz] - r.okz;
    let b_z = v1[kz] - r.okz;
    let c_z = v2[kz] - r.okz;
    let s = Sheared {
        ax: (v0[kx] - r.okx) - r.sx * a_z,
        ay: (v0[ky] - r.oky) - r.sy * a_z,
        bx: (v1[kx] - r.okx) - r.sx * b_z,
        by: (v1[ky] - r.oky) - r.sy * b_z,
        cx: (v2[kx] - r.okx) - r.sx * c_z,
        cy: (v2[ky] - r.oky) - r.sy * c_z,
        az: a_z,
        bz: b_z,
        cz: c_z,
    };
    let u = s.cx * s.by - s.cy * s.bx;
    let v = s.ax * s.cy - s.ay * s.cx;
    let w = s.bx * s.ay - s.by * s.ax;
    if u == 0.0 || v == 0.0 || w == 0.0 {
        return triangle_exact_edges(r, &s, tmax);
    }
    // Written so that NaN fails.
    let inside = (u > 0.0 && v > 0.0 && w > 0.0) || (u < 0.0 && v < 0.0 && w < 0.0);
    if !inside {
        return None;
    }
    triangle_finish(r, &s, u, v, w, tmax)
}

/// The paper's `f64` fallback when an edge function is exactly 0 in `f32`,
/// plus the edge-ownership tie break.
#[cold]
#[inline(never)]
fn triangle_exact_edges(r: &PreparedRay, s: &Sheared, tmax: f32) -> Option<(f32, f32, f32)> {
    let f = |x: f32| x as f64;
    let ud = f(s.cx) * f(s.by) - f(s.cy) * f(s.bx);
    let vd = f(s.ax) * f(s.cy) - f(s.ay) * f(s.cx);
    let wd = f(s.bx) * f(s.ay) - f(s.by) * f(s.ax);
    let pos = ud >= 0.0 && vd >= 0.0 && wd >= 0.0;
    let neg = ud <= 0.0 && vd <= 0.0 && wd <= 0.0;
    if !(pos || neg) {
        return None;
    }
    let det = ud + vd + wd;
    if det == 0.0 {
        return None; // degenerate in projection (edge-on), or NaN
    }
    let sg = if det > 0.0 { 1.0 } else { -1.0 };
    // U is the edge v1 → v2, V is v2 → v0, W is v0 → v1.
    if ud == 0.0 && !owns_edge(sg * (s.cx - s.bx), sg * (s.cy - s.by)) {
        return None;
    }
    if vd == 0.0 && !owns_edge(sg * (s.ax - s.cx), sg * (s.ay - s.cy)) {
        return None;
    }
    if wd == 0.0 && !owns_edge(sg * (s.bx - s.ax), sg * (s.by - s.ay)) {
        return None;
    }
    triangle_finish(r, s, ud as f32, vd as f32, wd as f32, tmax)
}

#[inline(always)]
fn triangle_finish(
    r: &PreparedRay,
    s: &Sheared,
    u: f32,
    v: f32,
    w: f32,
    tmax: f32,
) -> Option<(f32, f32, f32)> {
    let det = u + v + w;
    let az = r.sz * s.az;
    let bz = r.sz * s.bz;
    let cz = r.sz * s.cz;
    let t_scaled = u * az + v * bz + w * cz;
    // t = t_scaled / det must be > 0: same signs (fails for NaN and det == 0).
    if !((det > 0.0 && t_scaled > 0.0) || (det < 0.0 && t_scaled < 0.0)) {
        return None;
    }
    let (abs_t, abs_det) = (t_scaled.abs(), det.abs());
    // A cheap t < tmax before dividing (the exact test follows).
    if !(abs_t < tmax * abs_det) {
        return None;
    }
    // Conservative t > 0 (PBRT 3rd ed. §3.9.6): refuse t within its error
    // bound δt, compared as |t_scaled| > δt·|det| (no division).
    // PBRT bounds the error of the sheared x, y with the *scaled* z, which is
    // only right for normalised directions (|sz| ≥ 1); the shear uses the
    // unscaled z (times |sx|, |sy| ≤ 1), so that is what bounds it here.
    let max_zt = az.abs().max(bz.abs()).max(cz.abs());
    let max_z = s.az.abs().max(s.bz.abs()).max(s.cz.abs());
    let max_xt = s.ax.abs().max(s.bx.abs()).max(s.cx.abs());
    let max_yt = s.ay.abs().max(s.by.abs()).max(s.cy.abs());
    let delta_z = gamma(3) * max_zt;
    let delta_x = gamma(5) * (max_xt + max_z);
    let delta_y = gamma(5) * (max_yt + max_z);
    let delta_e = 2.0 * (gamma(2) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
    let max_e = u.abs().max(v.abs()).max(w.abs());
    let delta_t_det = 3.0 * (gamma(3) * max_e * max_zt + delta_e * max_zt + delta_z * max_e);
    if !(abs_t > delta_t_det) {
        return None;
    }
    let rcp = 1.0 / det;
    let t = t_scaled * rcp;
    if !(t < tmax) {
        return None;
    }
    Some((t, v * rcp, w * rcp))
}

/// Ray/sphere for `0 < t < tmax` (Haines et al., Ray Tracing Gems ch. 7), in
/// `f64`. Returns the nearer root in range, so a ray starting inside hits the
/// far side.
#[inline]
pub fn intersect_sphere(r: &PreparedRay, center: Vec3, radius: f32, tmax: f32) -> Option<f32> {
    sphere(r.origin, r.dir, center, radius, tmax)
}

/// [`intersect_sphere`] for the ray `origin + t·dir` (all it reads of the
/// prepared ray).
#[inline]
pub(crate) fn sphere(origin: Vec3, dir: Vec3, center: Vec3, radius: f32, tmax: f32) -> Option<f32> {
    let d = dir.as_dvec3();
    let f = origin.as_dvec3() - center.as_dvec3();
    let rr = radius as f64 * radius as f64;
    let a = d.dot(d);
    let bh = -f.dot(d); // b' = −f·d: the roots are (b' ± √(b'² − a·c)) / a
    // Δ/a = r² − |f − (f·d/a)·d|²: no cancellation of the large b'² and a·c.
    let l = f + (bh / a) * d;
    let disc = rr - l.dot(l);
    if !(disc >= 0.0) {
        return None;
    }
    let c = f.dot(f) - rr;
    let q = bh + (a * disc).sqrt().copysign(bh);
    let (t0, t1) = (c / q, q / a);
    let (near, far) = if t0 <= t1 { (t0, t1) } else { (t1, t0) };
    for t in [near, far] {
        let t32 = t as f32;
        if t32 > 0.0 && t32 < tmax {
            return Some(t32);
        }
    }
    None
}

/// Ray/disk for `0 < t < tmax`: the ray taken into local space by `to_local`
/// (direction not renormalised, so `t` is unchanged), hit with `z = 0`, inside
/// if `x² + y² ≤ 1`. In `f64`; `to_local` is read as an affine map.
#[inline]
pub fn intersect_disk(r: &PreparedRay, to_local: &Mat4, tmax: f32) -> Option<f32> {
    disk(r.origin, r.dir, to_local, tmax)
}

/// [`intersect_disk`] for the ray `origin + t·dir` (all it reads of the
/// prepared ray).
#[inline]
pub(crate) fn disk(origin: Vec3, dir: Vec3, to_local: &Mat4, tmax: f32) -> Option<f32> {
    let m = to_local.as_dmat4();
    let o = m.transform_point3(origin.as_dvec3());
    let d = m.transform_vector3(dir.as_dvec3());
    let t = -o.z / d.z; // ±∞ or NaN when parallel: refused below
    let t32 = t as f32;
    if !(t32 > 0.0 && t32 < tmax) {
        return None;
    }
    let x = o.x + t * d.x;
    let y = o.y + t * d.y;
    if x * x + y * y <= 1.0 {
        Some(t32)
    } else {
        None
    }
}

/// Intersect one primitive for `0 < t < tmax`: `(t, b1, b2)`.
#[inline]
pub fn intersect_primitive(
    prim: &Primitive,
    r: &PreparedRay,
    tmax: f32,
) -> Option<(f32, f32, f32)> {
    match prim {
        Primitive::Triangle([a, b, c]) => {
            let v = |p: &Vec3| [p.x, p.y, p.z, 0.0];
            intersect_triangle(r, &v(a), &v(b), &v(c), tmax)
        }
        Primitive::Sphere { center, radius } => {
            intersect_sphere(r, *center, *radius, tmax).map(|t| (t, 0.0, 0.0))
        }
        Primitive::Disk { to_local } => intersect_disk(r, to_local, tmax).map(|t| (t, 0.0, 0.0)),
    }
}

/// A conservative world-space bounding box `(min, max)` of a primitive, or
/// `None` when it is not finite (NaN or infinite coordinates, a singular disk
/// transform): such primitives are never hit, by the BVH or by the brute force.
///
/// Spheres and disks are bounded in `f64` and rounded outwards; a disk's box is
/// the exact box of the ellipse: for world axis `i`, `center_i ± √(ex_i² + ey_i²)`
/// with `ex, ey` the images of the local x and y axes under `to_local⁻¹`.
pub fn primitive_bounds(prim: &Primitive) -> Option<(Vec3, Vec3)> {
    let (lo, hi) = match prim {
        Primitive::Triangle([a, b, c]) => {
            if !(a.is_finite() && b.is_finite() && c.is_finite()) {
                return None;
            }
            (a.min(*b).min(*c), a.max(*b).max(*c))
        }
        Primitive::Sphere { center, radius } => {
            let c = center.as_dvec3();
            let r = DVec3::splat((*radius as f64).abs());
            outward(c - r, c + r)
        }
        Primitive::Disk { to_local } => {
            let to_world: DMat4 = to_local.as_dmat4().inverse();
            let c = to_world.w_axis.truncate();
            let ex = to_world.x_axis.truncate();
            let ey = to_world.y_axis.truncate();
            let ext = (ex * ex + ey * ey).map(f64::sqrt);
            // Pad for the rounding of the inverse (relative 1e-9 is far above it).
            let pad = (ext + c.abs()) * 1e-9;
            outward(c - ext - pad, c + ext + pad)
        }
    };
    (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
}

/// Round an `f64` box outwards to `f32`.
fn outward(lo: DVec3, hi: DVec3) -> (Vec3, Vec3) {
    (
        lo.as_vec3().map(f32::next_down),
        hi.as_vec3().map(f32::next_up),
    )
}

/// The nearest hit with `0 < t < ray.tmax` over all primitives, by testing each
/// one (the reference for the BVH). Ties in `t` go to the lowest index.
pub fn closest_hit_brute_force(prims: &[Primitive], ray: &Ray) -> Option<Hit> {
    let r = PreparedRay::new(ray)?;
    let mut best: Option<Hit> = None;
    let mut tmax = r.tmax;
    // (The bounds, a matrix inverse for a disk, are only needed on a hit.)
    for (i, p) in prims.iter().enumerate() {
        if let Some((t, b1, b2)) = intersect_primitive(p, &r, tmax)
            && primitive_bounds(p).is_some()
        {
            tmax = t;
            best = Some(Hit {
                t,
                prim: i as u32,
                b1,
                b2,
            });
        }
    }
    best
}

/// Whether any primitive is hit with `0 < t < ray.tmax`, by testing each one.
pub fn occluded_brute_force(prims: &[Primitive], ray: &Ray) -> bool {
    let Some(r) = PreparedRay::new(ray) else {
        return false;
    };
    prims
        .iter()
        .any(|p| intersect_primitive(p, &r, r.tmax).is_some() && primitive_bounds(p).is_some())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::float_error::{
        barycentric_error, disk_point_error, spawn_origin, sphere_point_error,
    };
    use glam::{DQuat, DVec2, Quat};

    /// A small deterministic generator (SplitMix64) for the many-sample tests.
    pub(crate) struct Rng(pub u64);

    impl Rng {
        pub(crate) fn u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        /// Uniform in [0, 1).
        pub(crate) fn f64(&mut self) -> f64 {
            (self.u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        pub(crate) fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.f64()
        }
        /// Log-uniform in [lo, hi].
        pub(crate) fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
            (lo.ln() + (hi.ln() - lo.ln()) * self.f64()).exp()
        }
        pub(crate) fn unit(&mut self) -> DVec3 {
            loop {
                let v = DVec3::new(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                let l = v.length();
                if l > 1e-3 && l <= 1.0 {
                    return v / l;
                }
            }
        }
        pub(crate) fn rotation(&mut self) -> DQuat {
            DQuat::from_axis_angle(self.unit(), self.range(0.0, std::f64::consts::TAU))
        }
        /// A unit direction in the hemisphere around `n`, with `cos ≥ min_cos`.
        pub(crate) fn hemisphere(&mut self, n: DVec3, min_cos: f64) -> DVec3 {
            loop {
                let d = self.unit();
                let d = if d.dot(n) < 0.0 { -d } else { d };
                if d.dot(n) > min_cos {
                    return d;
                }
            }
        }
    }

    fn tri(a: Vec3, b: Vec3, c: Vec3) -> Primitive {
        Primitive::Triangle([a, b, c])
    }

    fn hits(prims: &[Primitive], ray: &Ray) -> usize {
        let r = PreparedRay::new(ray).unwrap();
        prims
            .iter()
            .filter(|p| intersect_primitive(p, &r, r.tmax).is_some())
            .count()
    }

    #[test]
    fn triangle_basic_hit_and_barycentrics() {
        let t = [tri(Vec3::ZERO, Vec3::X, Vec3::Y)];
        let h = closest_hit_brute_force(&t, &Ray::infinite(Vec3::new(0.25, 0.5, 2.0), -Vec3::Z))
            .unwrap();
        assert_eq!(h.prim, 0);
        assert!((h.t - 2.0).abs() < 1e-6);
        assert!(
            (h.b1 - 0.25).abs() < 1e-6 && (h.b2 - 0.5).abs() < 1e-6,
            "{h:?}"
        );
        // Both sides, unnormalised direction: t in units of dir.
        let h = closest_hit_brute_force(
            &t,
            &Ray::infinite(Vec3::new(0.25, 0.25, -1.0), Vec3::Z * 4.0),
        )
        .unwrap();
        assert!((h.t - 0.25).abs() < 1e-6);
        // Misses: outside, behind, parallel.
        assert!(
            closest_hit_brute_force(&t, &Ray::infinite(Vec3::new(0.75, 0.75, 1.0), -Vec3::Z))
                .is_none()
        );
        assert!(
            closest_hit_brute_force(&t, &Ray::infinite(Vec3::new(0.25, 0.25, 1.0), Vec3::Z))
                .is_none()
        );
        assert!(
            closest_hit_brute_force(&t, &Ray::infinite(Vec3::new(-1.0, 0.25, 0.0), Vec3::X))
                .is_none()
        );
    }

    #[test]
    fn tmax_is_excluded() {
        let t = [tri(
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(3.0, -1.0, 0.0),
            Vec3::new(-1.0, 3.0, 0.0),
        )];
        let o = Vec3::new(0.0, 0.0, 1.0);
        assert!(closest_hit_brute_force(&t, &Ray::new(o, -Vec3::Z, 1.0)).is_none());
        assert!(closest_hit_brute_force(&t, &Ray::new(o, -Vec3::Z, 1.0f32.next_up())).is_some());
        assert!(!occluded_brute_force(&t, &Ray::new(o, -Vec3::Z, 1.0)));
    }

    #[test]
    fn invalid_rays_hit_nothing() {
        let prims = [
            tri(
                Vec3::new(-1.0, -1.0, 0.0),
                Vec3::new(3.0, -1.0, 0.0),
                Vec3::new(-1.0, 3.0, 0.0),
            ),
            Primitive::Sphere {
                center: Vec3::ZERO,
                radius: 0.5,
            },
            Primitive::Disk {
                to_local: Mat4::IDENTITY,
            },
        ];
        let o = Vec3::new(0.1, 0.1, 1.0);
        for ray in [
            Ray::infinite(o, Vec3::new(f32::NAN, 0.0, -1.0)),
            Ray::infinite(Vec3::new(0.0, f32::NAN, 1.0), -Vec3::Z),
            Ray::infinite(Vec3::new(0.0, 0.0, f32::INFINITY), -Vec3::Z),
            Ray::infinite(o, Vec3::ZERO),
            Ray::new(o, -Vec3::Z, f32::NAN),
            Ray::new(o, -Vec3::Z, 0.0),
            Ray::new(o, -Vec3::Z, -1.0),
        ] {
            assert!(closest_hit_brute_force(&prims, &ray).is_none(), "{ray:?}");
            assert!(!occluded_brute_force(&prims, &ray));
        }
    }

    /// The ray through the midpoint of the shared diagonal of a quad hits
    /// exactly one of its two triangles, for exact axis-aligned rays (edge
    /// functions exactly 0: the tie break decides) and random rays at random
    /// placements (rounded midpoints: the exact signs decide).
    #[test]
    fn quad_diagonal_hits_exactly_one() {
        let (a, b, c, d) = (Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y);
        for quad in [
            [tri(a, b, c), tri(a, c, d)],
            [tri(a, b, c), tri(c, a, d).flip()],
        ] {
            for (o, dir) in [
                (Vec3::new(0.5, 0.5, 1.0), -Vec3::Z),
                (Vec3::new(0.5, 0.5, -1.0), Vec3::Z),
                (Vec3::new(0.5, 0.5, 3.0), Vec3::new(0.0, 0.0, -0.1)),
                (Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.5, 0.5, -1.0)),
                (Vec3::new(1.0, 1.0, 1.0), Vec3::new(-0.25, -0.25, -0.5)),
                (Vec3::new(0.25, 0.25, 0.0), Vec3::new(1.0, 1.0, 0.0)), // in the plane: edge-on
            ] {
                let ray = Ray::infinite(o, dir);
                let n = hits(&quad, &ray);
                let expect = if o.z == 0.0 { 0 } else { 1 };
                assert_eq!(n, expect, "{o} {dir}");
            }
        }
        let mut rng = Rng(1);
        for _ in 0..20000 {
            let rot = rng.rotation();
            let s = rng.log_range(1e-3, 1e3);
            let off = rng.unit() * rng.log_range(1e-3, 1e4);
            let m = |p: Vec3| (rot * (p.as_dvec3() * s) + off).as_vec3();
            let (a, b, c, d) = (m(a), m(b), m(c), m(d));
            let quad = [tri(a, b, c), tri(a, c, d)];
            let mid = 0.5 * (a + c);
            let o = (mid.as_dvec3() + rng.unit() * s * rng.log_range(1e-2, 1e2)).as_vec3();
            if (o - mid).length() < 1e-4 * mid.length() {
                continue; // not representable so close
            }
            let ray = Ray::infinite(o, mid - o);
            let n = (b - a).cross(d - a).as_dvec3().normalize();
            if (mid - o).as_dvec3().normalize().dot(n).abs() < 1e-3 {
                continue; // grazing: the two may fold in projection
            }
            assert_eq!(hits(&quad, &ray), 1, "{a} {b} {c} {d} {o}");
        }
    }

    trait Flip {
        fn flip(self) -> Self;
    }
    impl Flip for Primitive {
        fn flip(self) -> Self {
            match self {
                Primitive::Triangle([a, b, c]) => Primitive::Triangle([a, c, b]),
                p => p,
            }
        }
    }

    /// A closed fan around a shared vertex: rays through the vertex hit exactly
    /// one triangle, whatever the winding of each triangle.
    #[test]
    fn fan_vertex_hits_exactly_one() {
        let mut rng = Rng(2);
        for case in 0..4000 {
            let k = 3 + (rng.u64() % 9) as usize;
            // Ring angles, sorted, spanning the full turn (gaps < π so the fan is closed).
            let mut ang: Vec<f64> = (0..k)
                .map(|i| (i as f64 + rng.range(0.3, 0.7)) * std::f64::consts::TAU / k as f64)
                .collect();
            ang.sort_by(f64::total_cmp);
            let planar = case % 2 == 0;
            let (rot, s, off) = if case < 400 {
                (DQuat::IDENTITY, 1.0, DVec3::ZERO)
            } else {
                (
                    rng.rotation(),
                    rng.log_range(1e-3, 1e3),
                    rng.unit() * rng.log_range(1e-3, 1e4),
                )
            };
            let m = |p: DVec3| (rot * (p * s) + off).as_vec3();
            let center = m(DVec3::ZERO);
            let ring: Vec<Vec3> = ang
                .iter()
                .map(|a| {
                    let h = if planar { 0.0 } else { rng.range(-0.05, 0.05) };
                    let len = rng.range(0.5, 1.5);
                    m(DVec3::new(a.cos() * len, a.sin() * len, h))
                })
                .collect();
            let fan: Vec<Primitive> = (0..k)
                .map(|i| {
                    let t = tri(center, ring[i], ring[(i + 1) % k]);
                    if case % 3 == 0 && rng.u64().is_multiple_of(2) {
                        t.flip()
                    } else {
                        t
                    }
                })
                .collect();
            for _ in 0..8 {
                // From either side, not grazing (no folds in projection).
                let axis = rot * DVec3::Z;
                let min_cos = if planar { 0.2 } else { 0.8 };
                let dir = rng.hemisphere(axis, min_cos)
                    * if rng.u64().is_multiple_of(2) {
                        1.0
                    } else {
                        -1.0
                    };
                let (o, d) = if case < 400 && rng.u64().is_multiple_of(2) {
                    // Exactly axis-aligned through the exact vertex.
                    let sign = if rng.u64().is_multiple_of(2) {
                        1.0
                    } else {
                        -1.0
                    };
                    (center + Vec3::Z * sign * 2.0, -Vec3::Z * sign)
                } else {
                    let o = (center.as_dvec3() - dir * s * rng.log_range(0.1, 10.0)).as_vec3();
                    (o, center - o)
                };
                if (o - center).length() < 1e-4 * center.length() {
                    continue; // not representable so close
                }
                let ray = Ray::infinite(o, d);
                assert_eq!(hits(&fan, &ray), 1, "case {case} fan {fan:?} ray {ray:?}");
            }
        }
    }

    /// No cracks and no double hits in a jittered triangulated grid.
    #[test]
    fn jittered_grid_is_watertight() {
        let mut rng = Rng(3);
        let n = 16;
        for case in 0..20 {
            let rot = rng.rotation();
            let s = rng.log_range(1e-3, 1e3);
            let off = rng.unit() * rng.log_range(1e-3, 1e4);
            let mut verts = Vec::new();
            for j in 0..=n {
                for i in 0..=n {
                    let mut jit = |e: usize| {
                        if e == 0 || e == n {
                            0.0
                        } else {
                            rng.range(-0.15, 0.15)
                        }
                    };
                    let (x, y) = (i as f64 + jit(i), j as f64 + jit(j));
                    verts.push(
                        (rot * (DVec3::new(x, y, rng.range(-0.05, 0.05)) * s) + off).as_vec3(),
                    );
                }
            }
            let mut prims = Vec::new();
            for j in 0..n {
                for i in 0..n {
                    let v = |i: usize, j: usize| verts[j * (n + 1) + i];
                    let (a, b, c, d) = (v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
                    if (i + j + case) % 2 == 0 {
                        prims.push(tri(a, b, c));
                        prims.push(tri(a, c, d));
                    } else {
                        prims.push(tri(a, b, d));
                        prims.push(tri(b, c, d));
                    }
                }
            }
            let axis = rot * DVec3::Z;
            for _ in 0..5000 {
                // Aim at a vertex, an edge midpoint or a random interior point.
                let (i, j) = (
                    1 + (rng.u64() % (n as u64 - 1)) as usize,
                    1 + (rng.u64() % (n as u64 - 1)) as usize,
                );
                let p = verts[j * (n + 1) + i];
                let target = match rng.u64() % 3 {
                    0 => p,
                    1 => 0.5 * (p + verts[j * (n + 1) + i + 1]),
                    _ => (rot
                        * (DVec3::new(
                            rng.range(2.0, n as f64 - 2.0),
                            rng.range(2.0, n as f64 - 2.0),
                            0.0,
                        ) * s)
                        + off)
                        .as_vec3(),
                };
                let dir = rng.hemisphere(axis, 0.7);
                let o = (target.as_dvec3() + dir * s * rng.log_range(0.5, 50.0)).as_vec3();
                let ray = Ray::infinite(o, target - o);
                let count = hits(&prims, &ray);
                assert!(count >= 1, "crack: case {case} ray {ray:?}");
                // A height field seen from within 45° of its axis: no folds.
                assert_eq!(count, 1, "double hit: case {case} ray {ray:?}");
            }
        }
    }

    /// Rays spawned at `spawn_origin(p, p_error, ng)` on the `ng` side never hit
    /// their own triangle, for triangles of size 1e-4 … 1e5 up to 1e5 from the
    /// origin, any orientation, and any direction including grazing ones.
    #[test]
    fn offset_triangle_no_self_hit() {
        let mut rng = Rng(4);
        let mut tested = 0;
        for _ in 0..300_000 {
            let s = rng.log_range(1e-4, 1e5);
            let dist = if rng.u64().is_multiple_of(8) {
                0.0
            } else {
                rng.log_range(1e-4, 1e5)
            };
            let c = rng.unit() * dist;
            let v: [Vec3; 3] = std::array::from_fn(|_| (c + rng.unit() * s).as_vec3());
            let (a, b, cc) = (v[0].as_dvec3(), v[1].as_dvec3(), v[2].as_dvec3());
            let n = (b - a).cross(cc - a);
            if n.length() == 0.0 || !(n.length() > 1e-3 * (b - a).length() * (cc - a).length()) {
                continue; // degenerate or a sliver after rounding
            }
            let n = n.normalize();
            let (u, w) = (rng.range(0.01, 0.98), rng.range(0.01, 0.98));
            let (u, w) = if u + w > 0.99 {
                (1.0 - u, 1.0 - w)
            } else {
                (u, w)
            };
            let p = ((1.0 - u - w) * a + u * b + w * cc).as_vec3();
            let ng = if rng.u64().is_multiple_of(2) { n } else { -n };
            let min_cos = if rng.u64().is_multiple_of(4) {
                0.0
            } else {
                1e-3
            };
            let d = rng.hemisphere(ng, min_cos).as_vec3();
            let (u32_, w32) = (u as f32, w as f32);
            let p_error = barycentric_error(v[0], v[1], v[2], 1.0 - u32_ - w32, u32_, w32);
            let o = spawn_origin(p, p_error, ng.as_vec3());
            let ray = Ray::infinite(o, d);
            let r = PreparedRay::new(&ray).unwrap();
            let h = intersect_primitive(&tri(v[0], v[1], v[2]), &r, f32::INFINITY);
            assert!(
                h.is_none(),
                "self hit {h:?}: tri {v:?} p {p} ng {ng} dir {d}"
            );
            tested += 1;
        }
        assert!(tested > 250_000);
    }

    /// Same for spheres (leaving outwards: no hit; inwards: only the far side)
    /// and disks (either side: no hit).
    #[test]
    fn offset_sphere_and_disk_no_self_hit() {
        let mut rng = Rng(5);
        for i in 0..200_000 {
            let dist = if i % 8 == 0 {
                0.0
            } else {
                rng.log_range(1e-4, 1e5)
            };
            let c = rng.unit() * dist;
            // The sphere must be representable where it is: r ≥ 1e-3·|c|.
            let r = rng.log_range((1e-3 * dist).max(1e-4), 1e5);
            let (c32, r32) = (c.as_vec3(), r as f32);
            let (c, r) = (c32.as_dvec3(), r32 as f64);
            let dir = rng.unit();
            let p = (c + dir * r).as_vec3();
            let n_out = (p.as_dvec3() - c).normalize();
            let sphere = Primitive::Sphere {
                center: c32,
                radius: r32,
            };
            if i % 2 == 0 {
                let d = rng.hemisphere(n_out, 0.0).as_vec3();
                let o = spawn_origin(p, sphere_point_error(c32, r32), n_out.as_vec3());
                let ray = Ray::infinite(o, d);
                let h =
                    intersect_primitive(&sphere, &PreparedRay::new(&ray).unwrap(), f32::INFINITY);
                assert!(
                    h.is_none(),
                    "outward self hit {h:?}: {sphere:?} p {p} dir {d}"
                );
            } else {
                let d = rng.hemisphere(-n_out, 1e-2).as_vec3();
                let o = spawn_origin(p, sphere_point_error(c32, r32), (-n_out).as_vec3());
                let ray = Ray::infinite(o, d);
                let h =
                    intersect_primitive(&sphere, &PreparedRay::new(&ray).unwrap(), f32::INFINITY);
                let t = h.map(|h| h.0 as f64).unwrap_or(0.0);
                // The far root from the actual origin (closest approach, in f64).
                let far = sphere_roots_f64(ray.origin, d, c32, r32).1;
                assert!(
                    (t - far).abs() <= 1e-5 * r,
                    "inward: t {t} far root {far}: {sphere:?} p {p}"
                );
            }
        }
        for i in 0..200_000 {
            let dist = if i % 8 == 0 {
                0.0
            } else {
                rng.log_range(1e-4, 1e5)
            };
            let s = rng.log_range((1e-3 * dist).max(1e-4), 1e5);
            let scale = DVec3::new(s, s * rng.range(0.1, 1.0), s * rng.range(0.1, 1.0));
            let to_world =
                DMat4::from_scale_rotation_translation(scale, rng.rotation(), rng.unit() * dist);
            let to_local = to_world.inverse().as_mat4();
            let m = to_local.as_dmat4();
            let inv = m.inverse();
            let q = DVec2::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)) * 0.7;
            let p = inv.transform_point3(DVec3::new(q.x, q.y, 0.0)).as_vec3();
            // The plane's normal: the gradient of local z.
            let n = DVec3::new(m.x_axis.z, m.y_axis.z, m.z_axis.z).normalize();
            let ng = if rng.u64().is_multiple_of(2) { n } else { -n };
            let min_cos = if rng.u64().is_multiple_of(4) {
                0.0
            } else {
                1e-3
            };
            let d = rng.hemisphere(ng, min_cos).as_vec3();
            let centre = inv.transform_point3(DVec3::ZERO).as_vec3();
            let o = spawn_origin(p, disk_point_error(p, centre), ng.as_vec3());
            let ray = Ray::infinite(o, d);
            let disk = Primitive::Disk { to_local };
            let h = intersect_primitive(&disk, &PreparedRay::new(&ray).unwrap(), f32::INFINITY);
            assert!(h.is_none(), "disk self hit {h:?}: p {p} ng {ng} d {d}");
        }
    }

    /// Reference roots by the closest approach in f64 (a different formula).
    fn sphere_roots_f64(o: Vec3, d: Vec3, c: Vec3, r: f32) -> (f64, f64) {
        let (o, d, c, r) = (o.as_dvec3(), d.as_dvec3(), c.as_dvec3(), r as f64);
        let a = d.dot(d);
        let t_ca = (c - o).dot(d) / a;
        let l = o + t_ca * d - c;
        let h = ((r * r - l.dot(l)) / a).sqrt();
        (t_ca - h, t_ca + h)
    }

    #[test]
    fn sphere_far_origin_is_accurate() {
        let mut rng = Rng(6);
        for _ in 0..10000 {
            let c = (rng.unit() * rng.range(0.0, 10.0)).as_vec3();
            let r = rng.log_range(1e-2, 10.0) as f32;
            let far = rng.log_range(1e2, 1e6);
            let dir = rng.unit();
            let o = (c.as_dvec3() + dir * far).as_vec3();
            // Aim at a point inside the disk of the sphere seen from o.
            let target = c.as_dvec3() + rng.unit() * r as f64 * 0.9;
            let d = (target - o.as_dvec3()).normalize();
            let ray = Ray::infinite(o, d.as_vec3());
            let Some(t) = intersect_sphere(&PreparedRay::new(&ray).unwrap(), c, r, f32::INFINITY)
            else {
                // Only possible when the rounded direction grazes.
                continue;
            };
            let t_exact = sphere_roots_f64(o, ray.dir, c, r).0;
            assert!(
                ((t as f64) - t_exact).abs() <= 1e-6 * t_exact,
                "t {t} exact {t_exact}"
            );
        }
        // From inside: the far side.
        let h = intersect_sphere(
            &PreparedRay::new(&Ray::infinite(Vec3::ZERO, Vec3::X)).unwrap(),
            Vec3::ZERO,
            2.0,
            f32::INFINITY,
        );
        assert_eq!(h, Some(2.0));
    }

    #[test]
    fn disk_hits_inside_the_ellipse() {
        // Unit disk scaled to an ellipse with semi-axes 2 (x) and 0.5 (y), at z = 3.
        let to_world = Mat4::from_scale_rotation_translation(
            Vec3::new(2.0, 0.5, 1.0),
            Quat::IDENTITY,
            Vec3::new(0.0, 0.0, 3.0),
        );
        let disk = [Primitive::Disk {
            to_local: to_world.inverse(),
        }];
        let down = -Vec3::Z;
        let h =
            closest_hit_brute_force(&disk, &Ray::infinite(Vec3::new(1.9, 0.0, 5.0), down)).unwrap();
        assert!((h.t - 2.0).abs() < 1e-6);
        assert!(
            closest_hit_brute_force(&disk, &Ray::infinite(Vec3::new(0.0, 0.6, 5.0), down))
                .is_none()
        );
        assert!(
            closest_hit_brute_force(
                &disk,
                &Ray::infinite(Vec3::new(0.0, 0.4, 0.0), Vec3::Z * 2.0)
            )
            .is_some_and(|h| (h.t - 1.5).abs() < 1e-6)
        );
        assert!(
            closest_hit_brute_force(&disk, &Ray::infinite(Vec3::new(0.0, 0.0, 5.0), Vec3::X))
                .is_none()
        );
        let (lo, hi) = primitive_bounds(&disk[0]).unwrap();
        assert!((lo - Vec3::new(-2.0, -0.5, 3.0)).abs().max_element() < 1e-5);
        assert!((hi - Vec3::new(2.0, 0.5, 3.0)).abs().max_element() < 1e-5);
    }

    /// Rays with a non-finite coordinate, a zero direction or `tmax ≤ 0` (or
    /// NaN) are refused; the largest finite ones are not.
    #[test]
    fn prepared_ray_refuses_non_finite_rays() {
        let ok = |o: Vec3, d: Vec3, tmax: f32| PreparedRay::new(&Ray::new(o, d, tmax)).is_some();
        let (o, d) = (Vec3::new(1.0, -2.0, 3.0), Vec3::new(0.5, 0.0, -1.0));
        assert!(ok(o, d, 1.0) && ok(o, d, f32::INFINITY));
        assert!(ok(Vec3::splat(f32::MAX), Vec3::splat(-f32::MAX), 1.0));
        assert!(!ok(o, d, 0.0) && !ok(o, d, -1.0) && !ok(o, d, f32::NAN));
        assert!(!ok(o, Vec3::ZERO, 1.0) && !ok(o, -Vec3::ZERO, 1.0));
        for bad in [f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
            for k in 0..3 {
                let (mut ob, mut db) = (o, d);
                ob[k] = bad;
                db[k] = bad;
                assert!(!ok(ob, d, 1.0) && !ok(o, db, 1.0), "{bad} at {k}");
            }
        }
    }

    /// `PreparedRay::new` written plainly (its former nested `if`s, the
    /// validity tests one by one): the reference it must equal, field for
    /// field.
    pub(crate) fn prepared_reference(ray: &Ray) -> Option<PreparedRay> {
        let (o, d) = (ray.origin, ray.dir);
        if !(ray.tmax > 0.0 && o.is_finite() && d.is_finite()) || d == Vec3::ZERO {
            return None;
        }
        let ad = d.abs();
        let kz = if ad.x > ad.y {
            if ad.x > ad.z { 0 } else { 2 }
        } else if ad.y > ad.z {
            1
        } else {
            2
        };
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let oct_inv4 = (if d.x < 0.0 { 0 } else { 0x0404_0404 })
            | (if d.y < 0.0 { 0 } else { 0x0202_0202 })
            | (if d.z < 0.0 { 0 } else { 0x0101_0101 });
        let inv_dir = Vec3::ONE / d;
        Some(PreparedRay {
            origin: o,
            dir: d,
            tmax: ray.tmax,
            inv_dir,
            oct_inv4,
            kx,
            ky,
            kz,
            okx: o[kx],
            oky: o[ky],
            okz: o[kz],
            sx: d[kx] * inv_dir[kz],
            sy: d[ky] * inv_dir[kz],
            sz: inv_dir[kz],
        })
    }

    /// Every field of a `PreparedRay`, floats as bits.
    fn prepared_bits(r: &PreparedRay) -> Vec<u64> {
        let floats = [
            r.origin.x,
            r.origin.y,
            r.origin.z,
            r.dir.x,
            r.dir.y,
            r.dir.z,
            r.tmax,
            r.inv_dir.x,
            r.inv_dir.y,
            r.inv_dir.z,
            r.okx,
            r.oky,
            r.okz,
            r.sx,
            r.sy,
            r.sz,
        ];
        let ints = [r.oct_inv4 as u64, r.kx as u64, r.ky as u64, r.kz as u64];
        floats
            .iter()
            .map(|f| f.to_bits() as u64)
            .chain(ints)
            .collect()
    }

    /// The branch-free `PreparedRay::new` equals the reference on random
    /// rays and on the ties of the axis choice (equal |components|, signed
    /// zeros), and refuses the same rays.
    #[test]
    fn prepared_ray_matches_reference() {
        let mut rng = Rng(11);
        let pick = [
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            0.5,
            -0.5,
            3.0,
            f32::MIN_POSITIVE,
            -1e-30,
            f32::MAX,
            f32::INFINITY,
            f32::NAN,
        ];
        for i in 0..200_000 {
            let mut c = [0.0f32; 7];
            for x in c.iter_mut() {
                *x = if i % 2 == 0 {
                    pick[(rng.u64() % pick.len() as u64) as usize]
                } else {
                    rng.range(-2.0, 2.0) as f32
                };
            }
            let ray = Ray::new(
                Vec3::new(c[0], c[1], c[2]),
                Vec3::new(c[3], c[4], c[5]),
                c[6].abs(),
            );
            let (a, b) = (PreparedRay::new(&ray), prepared_reference(&ray));
            assert_eq!(a.is_some(), b.is_some(), "{ray:?}");
            if let (Some(a), Some(b)) = (a, b) {
                assert_eq!(prepared_bits(&a), prepared_bits(&b), "{ray:?}");
            }
        }
    }

    #[test]
    fn bounds_are_conservative_and_reject_non_finite() {
        let s = Primitive::Sphere {
            center: Vec3::new(1e5, 0.1, -3.0),
            radius: 0.3,
        };
        let (lo, hi) = primitive_bounds(&s).unwrap();
        assert!(
            lo.as_dvec3()
                .cmple(DVec3::new(1e5 - 0.3, 0.1f32 as f64 - 0.3, -3.3))
                .all()
        );
        assert!(
            hi.as_dvec3()
                .cmpge(DVec3::new(1e5 + 0.3, 0.1f32 as f64 + 0.3, -2.7))
                .all()
        );
        assert!(
            primitive_bounds(&tri(Vec3::ZERO, Vec3::X, Vec3::new(f32::NAN, 0.0, 0.0))).is_none()
        );
        assert!(
            primitive_bounds(&Primitive::Sphere {
                center: Vec3::ZERO,
                radius: f32::INFINITY
            })
            .is_none()
        );
        assert!(
            primitive_bounds(&Primitive::Disk {
                to_local: Mat4::ZERO
            })
            .is_none()
        );
        let nan = [tri(Vec3::ZERO, Vec3::X, Vec3::new(f32::NAN, 0.0, 0.0))];
        assert!(
            closest_hit_brute_force(&nan, &Ray::infinite(Vec3::new(0.1, 0.1, 1.0), -Vec3::Z))
                .is_none()
        );
    }
}
