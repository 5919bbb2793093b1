//! The one-light stage's area-light terms in lanes of the chosen width, for
//! the paths whose material is diffuse-only (`SurfaceMaterial::is_diffuse_only`)
//! and whose chosen light is made of triangles: the stage draws the numbers
//! and picks the triangle per path (`AreaLight::triangle_at`), then the
//! kernel ([`area_term`]) computes, lane for lane, what
//! `estimator::area_light_ray` computes for such a path, operation for
//! operation, so bit for bit on every width (MODEL.md, "Local and global
//! modes"): the point on the triangle (`area_light::sample_triangle`), the
//! direction and distance to it and the cosine there (`AreaLight::sample_from`),
//! cos θ and the BRDF's density (`brdf::eval_toward`: for such a material
//! f_r = kd/π and pdf = (1 − p_s)·cos θ/π), the light's density
//! pmf·pdf_area·d²/cos θ_light (`AreaLight::pdf_li`), the power heuristic,
//! the contribution f·Le·(cos θ·w/p_light), and the shadow ray between the
//! two points (`world::mutual_ray`, with `float_error::spawn_origin`'s ulp
//! steps). Where the scalar code branches to `None`, the lanes compute on
//! and mask the result.
//!
//! The inputs and outputs are structure-of-arrays scratch vectors with one
//! entry per path taken, padded to a multiple of 16 lanes; the kernel is
//! written once over `lanes::F32s<N>` and instantiated at 16 lanes in an
//! AVX-512 function, at 8 in an AVX2 one, and at 1 in portable code (as
//! `diffuse.rs`).

use super::estimator::Vertex;
use crate::area_light::AreaLight;
use crate::brdf::SurfaceMaterial;
use crate::cpu::Width;
use crate::float_error::gamma;
use crate::intersect::Ray;
use crate::lanes::{F32s, Mask, V3s};
use crate::scene::Rgb;
use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

/// γ₇, the bound of `float_error::barycentric_error`.
const GAMMA_7: f32 = gamma(7);

/// Entries a block holds: the kernel runs when it is full (and at the end
/// of the stage), so the entries stay in the L1 cache and their index is
/// masked, with no bounds check.
const BLOCK: usize = 64;

/// The area-light terms of a block of entries, one per path taken
/// ([`AreaBlock::take`]), as structure of arrays, in the order taken.
pub struct AreaBlock {
    /// Entries taken since the last flush (`BLOCK` at most).
    len: usize,
    /// The path of each entry.
    path: [u32; BLOCK],
    // Inputs: the triangle's corners and unit normal, the two numbers of
    // the point on it; the vertex's position, its error bound, its
    // geometric normal and its shading normal; the light's pmf and density
    // per unit area; 1 − p_s; f·Le = kd/π·Le.
    corners: [Lanes3; 3],
    light_n: Lanes3,
    u1: Lanes,
    u2: Lanes,
    p: Lanes3,
    p_error: Lanes3,
    ng: Lanes3,
    n: Lanes3,
    pmf: Lanes,
    pdf_area: Lanes,
    pdf_scale: Lanes,
    f_le: Lanes3,
    // Outputs: the shadow ray, the contribution, whether the point sends
    // something finite (the scalar's `Some`), and whether the ray exists.
    origin: Lanes3,
    dir: Lanes3,
    tmax: Lanes,
    contribution: Lanes3,
    lit: [bool; BLOCK],
    has_ray: [bool; BLOCK],
}

/// One f32 per entry of a block.
type Lanes = [f32; BLOCK];
/// One 3-vector per entry of a block, a coordinate an array.
type Lanes3 = [Lanes; 3];

impl Default for AreaBlock {
    fn default() -> AreaBlock {
        let (one, three) = ([0.0; BLOCK], [[0.0; BLOCK]; 3]);
        AreaBlock {
            len: 0,
            path: [0; BLOCK],
            corners: [three; 3],
            light_n: three,
            u1: one,
            u2: one,
            p: three,
            p_error: three,
            ng: three,
            n: three,
            pmf: one,
            pdf_area: one,
            pdf_scale: one,
            f_le: three,
            origin: three,
            dir: three,
            tmax: one,
            contribution: three,
            lit: [false; BLOCK],
            has_ray: [false; BLOCK],
        }
    }
}

/// Writes `x` into entry `k` of `v`.
#[inline(always)]
fn put3(v: &mut Lanes3, k: usize, x: Vec3) {
    v[0][k] = x.x;
    v[1][k] = x.y;
    v[2][k] = x.z;
}

/// Entry `k` of `v`.
#[inline(always)]
fn get3(v: &Lanes3, k: usize) -> Vec3 {
    Vec3::new(v[0][k], v[1][k], v[2][k])
}

impl AreaBlock {
    /// Takes path `path`'s term from the area light `light` (chosen with
    /// probability `pmf`) at the vertex `at` with the numbers (u0, u1, u2),
    /// where the lanes compute it: where `m` is diffuse-only and `light` is
    /// made of triangles. Returns whether it took it; where it did, the
    /// term comes out of the next [`AreaBlock::flush`] (none where kd/π is
    /// 0, as `brdf::eval_toward`'s `None`), which the caller must run as
    /// soon as the block [`is_full`](AreaBlock::is_full).
    #[inline(always)]
    pub fn take(
        &mut self,
        path: usize,
        light: &AreaLight,
        pmf: f32,
        m: &SurfaceMaterial,
        at: &Vertex,
        (u0, u1, u2): (f32, f32, f32),
    ) -> bool {
        if !m.is_diffuse_only() {
            return false;
        }
        let Some(([a, b, c], light_n)) = light.triangle_at(u0) else {
            return false;
        };
        // f_r = kd/π for such a material (`brdf::phong_brdf_above`); where
        // it is 0, eval_toward gives None whatever the point.
        let f = m.diffuse;
        if f == Rgb::ZERO {
            return true;
        }
        debug_assert!(
            self.len < BLOCK,
            "a full block is flushed before the next take"
        );
        let k = self.len % BLOCK;
        self.len += 1;
        self.path[k] = path as u32;
        put3(&mut self.corners[0], k, a);
        put3(&mut self.corners[1], k, b);
        put3(&mut self.corners[2], k, c);
        put3(&mut self.light_n, k, light_n);
        self.u1[k] = u1;
        self.u2[k] = u2;
        put3(&mut self.p, k, at.p);
        put3(&mut self.p_error, k, at.p_error);
        put3(&mut self.ng, k, at.ng);
        put3(&mut self.n, k, at.n);
        self.pmf[k] = pmf;
        self.pdf_area[k] = light.pdf_area();
        self.pdf_scale[k] = m.diffuse_pdf_scale();
        // The contribution's first product, f·Le, as the scalar's
        // `f * light.emission * (…)` does it first.
        put3(&mut self.f_le, k, f * light.emission);
        true
    }

    /// The block holds `BLOCK` entries: flush it before the next take.
    #[inline(always)]
    pub fn is_full(&self) -> bool {
        self.len >= BLOCK
    }

    /// Runs [`area_term`] over the block's entries at `width` (narrowed to
    /// what the CPU has), hands each term that sends something finite to
    /// `term(path, the shadow ray or None where its two ends coincide, the
    /// contribution)` in the order taken (what `estimator::area_light_ray`
    /// returns for each), and empties the block.
    pub fn flush(&mut self, width: Width, mut term: impl FnMut(usize, Option<Ray>, Rgb)) {
        if self.len == 0 {
            return;
        }
        self.run(width);
        for k in 0..self.len.min(BLOCK) {
            if !self.lit[k] {
                continue;
            }
            let ray = self.has_ray[k].then(|| Ray {
                origin: get3(&self.origin, k),
                dir: get3(&self.dir, k),
                tmax: self.tmax[k],
            });
            term(self.path[k] as usize, ray, get3(&self.contribution, k));
        }
        self.len = 0;
    }

    /// [`area_term`] over every entry (the lanes past `len` compute on stale
    /// inputs, and are not read).
    fn run(&mut self, width: Width) {
        crate::cpu::run_kernel_at!(width, run_lanes, AreaBlock, self)
    }
}

/// One lane group's inputs (see [`AreaBlock`]).
struct TermInputs<const N: usize> {
    corners: [V3s<N>; 3],
    light_n: V3s<N>,
    u1: F32s<N>,
    u2: F32s<N>,
    p: V3s<N>,
    p_error: V3s<N>,
    ng: V3s<N>,
    n: V3s<N>,
    pmf: F32s<N>,
    pdf_area: F32s<N>,
    pdf_scale: F32s<N>,
    f_le: V3s<N>,
}

/// One lane group's outputs (see [`AreaBlock`]).
struct TermOutputs<const N: usize> {
    origin: V3s<N>,
    dir: V3s<N>,
    tmax: F32s<N>,
    contribution: V3s<N>,
    lit: Mask<N>,
    has_ray: Mask<N>,
}

#[inline(always)]
fn load<const N: usize>(v: &Lanes, i: usize) -> F32s<N> {
    F32s(v[i..i + N].try_into().expect("N lanes"))
}

#[inline(always)]
fn load3<const N: usize>(v: &Lanes3, i: usize) -> V3s<N> {
    V3s::new(load(&v[0], i), load(&v[1], i), load(&v[2], i))
}

#[inline(always)]
fn store<const N: usize>(v: &mut Lanes, i: usize, x: F32s<N>) {
    v[i..i + N].copy_from_slice(&x.0);
}

#[inline(always)]
fn store3<const N: usize>(v: &mut Lanes3, i: usize, x: V3s<N>) {
    store(&mut v[0], i, x.x);
    store(&mut v[1], i, x.y);
    store(&mut v[2], i, x.z);
}

/// [`area_term`] over the block, N entries at a time.
#[inline(always)]
fn run_lanes<const N: usize>(s: &mut AreaBlock) {
    let groups = s.len.min(BLOCK).div_ceil(N);
    for i in (0..groups * N).step_by(N) {
        let out = area_term::<N>(TermInputs {
            corners: [
                load3(&s.corners[0], i),
                load3(&s.corners[1], i),
                load3(&s.corners[2], i),
            ],
            light_n: load3(&s.light_n, i),
            u1: load(&s.u1, i),
            u2: load(&s.u2, i),
            p: load3(&s.p, i),
            p_error: load3(&s.p_error, i),
            ng: load3(&s.ng, i),
            n: load3(&s.n, i),
            pmf: load(&s.pmf, i),
            pdf_area: load(&s.pdf_area, i),
            pdf_scale: load(&s.pdf_scale, i),
            f_le: load3(&s.f_le, i),
        });
        store3(&mut s.origin, i, out.origin);
        store3(&mut s.dir, i, out.dir);
        store(&mut s.tmax, i, out.tmax);
        store3(&mut s.contribution, i, out.contribution);
        s.lit[i..i + N].copy_from_slice(&out.lit.0);
        s.has_ray[i..i + N].copy_from_slice(&out.has_ray.0);
    }
}

/// Lane for lane `estimator::area_light_ray` for a diffuse-only material
/// and a triangle already picked: the point, its contribution
/// f·Le·(cos θ·w/p_light) with p_light = pmf·pdf_area·d²/cos θ_light and w
/// the power heuristic against p_brdf = (1 − p_s)·cos θ/π (MODEL.md, "Local
/// and global modes"), lit where d² > 0, cos θ_light > 0, cos θ is not ≤ 0
/// and the contribution is finite; and the shadow ray between the two points.
#[inline(always)]
fn area_term<const N: usize>(x: TermInputs<N>) -> TermOutputs<N> {
    let (q, q_error) = triangle_point(x.corners, x.u1, x.u2);
    // AreaLight::sample_from.
    let to_light = q.minus(x.p);
    let distance_squared = to_light.dot(to_light);
    let dir = to_light.divided_by(distance_squared.sqrt());
    let cos_light = -x.light_n.dot(dir);
    // brdf::eval_toward for kd/π alone.
    let cos_theta = dir.dot(x.n);
    let brdf_pdf = x.pdf_scale * cos_theta * FRAC_1_PI;
    // AreaLight::pdf_li, times the pmf.
    let light_pdf = x.pmf * (x.pdf_area * distance_squared / cos_light);
    let weight = power_heuristic(light_pdf, brdf_pdf);
    let contribution = x.f_le.scale(cos_theta * weight / light_pdf);
    let lit = distance_squared
        .gt(0.0)
        .and(cos_light.gt(0.0))
        .and(!cos_theta.le(0.0))
        .and(contribution.is_finite());
    let (origin, dir, tmax, has_ray) = mutual_ray(x.p, x.p_error, x.ng, q, q_error, x.light_n);
    TermOutputs {
        origin,
        dir,
        tmax,
        contribution,
        lit,
        has_ray,
    }
}

/// `area_light::sample_triangle` per lane: the point b0·a + b1·b + b2·c of
/// Shirley's square-root map (b1 = 1 − √u1, b2 = u2·√u1, b0 = 1 − b1 − b2)
/// and its error bound `float_error::barycentric_error`.
#[inline(always)]
fn triangle_point<const N: usize>(
    [a, b, c]: [V3s<N>; 3],
    u1: F32s<N>,
    u2: F32s<N>,
) -> (V3s<N>, V3s<N>) {
    let one = F32s::splat(1.0);
    let su = u1.sqrt();
    let (b1, b2) = (one - su, u2 * su);
    let b0 = one - b1 - b2;
    let p = a.scale(b0).plus(b.scale(b1)).plus(c.scale(b2));
    let error = a
        .abs()
        .scale(b0.abs())
        .plus(b.abs().scale(b1.abs()))
        .plus(c.abs().scale(b2.abs()))
        .scale(F32s::splat(GAMMA_7));
    (p, error)
}

/// `estimator::power_heuristic` per lane: a²/(a² + b²), 0 where that sum
/// is not > 0.
#[inline(always)]
fn power_heuristic<const N: usize>(a: F32s<N>, b: F32s<N>) -> F32s<N> {
    let (a2, b2) = (a * a, b * b);
    let sum = a2 + b2;
    F32s::select(sum.gt(0.0), a2 / sum, F32s::splat(0.0))
}

/// `geometry::facing` per lane: n where n·d ≥ 0, −n elsewhere.
#[inline(always)]
fn facing<const N: usize>(n: V3s<N>, d: V3s<N>) -> V3s<N> {
    V3s::select(n.dot(d).ge(0.0), n, -n)
}

/// `float_error::spawn_origin` per lane: p moved along n by |n|·p_error,
/// then each coordinate one ulp further where n's is non-zero.
#[inline(always)]
fn spawn_origin<const N: usize>(p: V3s<N>, p_error: V3s<N>, n: V3s<N>) -> V3s<N> {
    let d = n.abs().dot(p_error);
    let o = p.plus(n.scale(d));
    V3s::new(
        o.x.step_toward_sign_of(n.x),
        o.y.step_toward_sign_of(n.y),
        o.z.step_toward_sign_of(n.z),
    )
}

/// `world::mutual_ray` per lane from the vertex (p, its error bound, its
/// geometric normal; the side toward the light) to the light's point (q,
/// its error bound, its normal): (origin, dir, tmax, whether the ray
/// exists: tmax > 0 and finite).
#[inline(always)]
fn mutual_ray<const N: usize>(
    p: V3s<N>,
    p_error: V3s<N>,
    ng: V3s<N>,
    q: V3s<N>,
    q_error: V3s<N>,
    nq: V3s<N>,
) -> (V3s<N>, V3s<N>, F32s<N>, Mask<N>) {
    let d = q.minus(p);
    let origin = spawn_origin(p, p_error, facing(ng, d));
    let target = spawn_origin(q, q_error, facing(nq, -d));
    let to_target = target.minus(origin);
    let tmax = to_target.dot(to_target).sqrt();
    let has_ray = tmax.gt(0.0).and(tmax.is_finite());
    (origin, to_target.divided_by(tmax), tmax, has_ray)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Material;
    use crate::wavefront::estimator::area_light_ray;

    /// A small generator of test numbers (an LCG), uniform in [0, 1).
    struct Numbers(u32);

    impl Numbers {
        fn next(&mut self) -> f32 {
            self.0 = self.0.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (self.0 >> 8) as f32 / (1u32 << 24) as f32
        }

        fn in_box(&mut self, half: f32) -> Vec3 {
            Vec3::new(
                (self.next() - 0.5) * 2.0 * half,
                (self.next() - 0.5) * 2.0 * half,
                (self.next() - 0.5) * 2.0 * half,
            )
        }

        fn unit(&mut self) -> Vec3 {
            loop {
                let v = self.in_box(1.0);
                if v.length_squared() > 1e-4 {
                    return v.normalize();
                }
            }
        }
    }

    /// One test case: a light of one to three triangles, a diffuse-only
    /// material (now and then black, or with one channel 0), a vertex (now
    /// and then on a corner of the light, with u1 = 0 putting the point
    /// there too: d² = 0), a pmf (now and then 10⁻³⁰, now and then an
    /// emission of 10³⁸: contributions that overflow) and the numbers.
    struct Case {
        light: AreaLight,
        pmf: f32,
        material: SurfaceMaterial,
        at: Vertex,
        u: (f32, f32, f32),
    }

    fn case(r: &mut Numbers) -> Case {
        let triangles = 1 + (r.next() * 3.0) as usize;
        let corners: Vec<[Vec3; 3]> = (0..triangles)
            .map(|_| [r.in_box(2.0), r.in_box(2.0), r.in_box(2.0)])
            .collect();
        let emission = if r.next() < 0.05 {
            Vec3::splat(1e38)
        } else {
            r.in_box(5.0).abs()
        };
        let light = AreaLight::from_triangles("t".into(), emission, corners.clone())
            .expect("random triangles have an area");
        let mut kd = r.in_box(0.5).abs();
        let pick = r.next();
        if pick < 0.05 {
            kd = Vec3::ZERO;
        } else if pick < 0.15 {
            kd.y = 0.0;
        }
        let material = SurfaceMaterial::new(&Material {
            kd,
            ks: Vec3::ZERO,
            ..Material::default_grey()
        });
        let on_light = r.next() < 0.05;
        let p = if on_light {
            corners[0][1]
        } else {
            r.in_box(3.0)
        };
        let at = Vertex {
            p,
            p_error: p.abs() * (r.next() * 1e-6),
            ng: r.unit(),
            n: r.unit(),
            v: r.unit(),
        };
        let pmf = if r.next() < 0.05 {
            1e-30
        } else {
            r.next() + 1e-3
        };
        let u0 = if on_light { 0.0 } else { r.next() };
        let u1 = if on_light { 0.0 } else { r.next() };
        Case {
            light,
            pmf,
            material,
            at,
            u: (u0, u1, r.next()),
        }
    }

    fn bits(v: Vec3) -> [u32; 3] {
        v.to_array().map(f32::to_bits)
    }

    /// The lanes at `width` give `estimator::area_light_ray`'s term bit for
    /// bit on 4050 cases, 150 a batch (two full blocks, then a part of one):
    /// its None-ness, the contribution, the ray's None-ness, origin, dir and
    /// tmax. Counts the outcomes, so that each branch is seen.
    fn lanes_equal_the_scalar_term(width: Width) {
        let mut r = Numbers(0x2545_f491);
        let mut block = Box::<AreaBlock>::default();
        let (mut none, mut lit, mut rays) = (0, 0, 0);
        for _ in 0..27 {
            let cases: Vec<Case> = (0..150).map(|_| case(&mut r)).collect();
            let mut terms = Vec::new();
            for (i, c) in cases.iter().enumerate() {
                assert!(block.take(i, &c.light, c.pmf, &c.material, &c.at, c.u));
                if block.is_full() {
                    block.flush(width, |path, ray, term| terms.push((path, ray, term)));
                }
            }
            block.flush(width, |path, ray, term| terms.push((path, ray, term)));
            let mut terms = terms.into_iter().peekable();
            for (i, c) in cases.iter().enumerate() {
                let want = area_light_ray(&c.light, c.pmf, &c.material, &c.at, c.u);
                let got = terms.next_if(|(path, _, _)| *path == i);
                match (want, got) {
                    (None, None) => none += 1,
                    (Some((want_ray, want_c)), Some((_, got_ray, got_c))) => {
                        lit += 1;
                        assert_eq!(bits(got_c), bits(want_c), "case {i} at {width:?}");
                        match (want_ray, got_ray) {
                            (None, None) => {}
                            (Some(w), Some(g)) => {
                                rays += 1;
                                assert_eq!(bits(g.origin), bits(w.origin), "case {i}");
                                assert_eq!(bits(g.dir), bits(w.dir), "case {i}");
                                assert_eq!(g.tmax.to_bits(), w.tmax.to_bits(), "case {i}");
                            }
                            (w, g) => panic!("case {i} at {width:?}: ray {w:?} vs {g:?}"),
                        }
                    }
                    (w, g) => panic!(
                        "case {i} at {width:?}: scalar {:?} vs lanes {:?}",
                        w.map(|t| t.1),
                        g.map(|t| t.2)
                    ),
                }
            }
            assert!(terms.next().is_none());
        }
        // Roughly half the points face away or lie below; a few overflow.
        assert!(
            none > 500 && lit > 500 && rays == lit,
            "{none} {lit} {rays}"
        );
    }

    #[test]
    fn area_terms_in_lanes_equal_the_scalar_at_width_1() {
        lanes_equal_the_scalar_term(Width::Scalar);
    }

    #[test]
    fn area_terms_in_lanes_equal_the_scalar_at_width_8() {
        if !Width::supported().contains(&Width::Avx2) {
            println!("skipped: no AVX2");
            return;
        }
        lanes_equal_the_scalar_term(Width::Avx2);
    }

    #[test]
    fn area_terms_in_lanes_equal_the_scalar_at_width_16() {
        if !Width::supported().contains(&Width::Avx512) {
            println!("skipped: no AVX-512");
            return;
        }
        lanes_equal_the_scalar_term(Width::Avx512);
    }

    /// A light that is not made of triangles, or a material with a specular
    /// term, is left to the scalar code.
    #[test]
    fn only_diffuse_paths_toward_triangles_are_taken() {
        let mut r = Numbers(7);
        let c = case(&mut r);
        let mut scratch = Box::<AreaBlock>::default();
        let shiny = SurfaceMaterial::new(&Material {
            ks: Vec3::splat(0.2),
            ..Material::default_grey()
        });
        assert!(!scratch.take(0, &c.light, c.pmf, &shiny, &c.at, c.u));
        let sphere = crate::geometry::Sphere {
            center: Vec3::ZERO,
            radius: 1.0,
            material: 0,
        };
        let ball = AreaLight::from_sphere("s".into(), Vec3::ONE, sphere);
        assert!(!scratch.take(0, &ball, c.pmf, &c.material, &c.at, c.u));
        assert!(scratch.take(0, &c.light, c.pmf, &c.material, &c.at, c.u));
    }
}
