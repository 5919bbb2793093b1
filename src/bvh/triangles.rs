//! The watertight triangle test of `intersect::intersect_triangle` on SIMD
//! lanes: the same `f32` operations in the same order (no fused
//! multiply-adds), so each lane's result is bit-identical to the scalar
//! test's; the scalar test also handles the rare (ray, triangle) whose edge
//! function is exactly 0 (its `f64` fallback and tie break).
//!
//! One core, [`watertight`], over a lane type ([`Lanes`]: 4 lanes of SSE or
//! 8 of AVX2) serves three layouts:
//! - `sse::block`: one ray against the 4 triangles of a [`Block`];
//! - `avx2::pair`: one ray against the 8 triangles of two blocks;
//! - `packet`: one triangle against 8 rays, a ray a lane (`bvh::packet`).

use super::{Block, PreparedRay, Ray, intersect_triangle};

/// The scalar test on the `lanes` of a block, nearest first-found.
#[cold]
#[cfg_attr(not(target_arch = "x86_64"), inline(always))]
fn block_scalar(
    blk: &Block,
    lanes: u32,
    r: &PreparedRay,
    mut tmax: f32,
) -> Option<(u32, f32, f32, f32)> {
    let mut best = None;
    let mut m = lanes;
    while m != 0 {
        let l = m.trailing_zeros();
        m &= m - 1;
        let v = |vertex| blk.vertex(vertex, l as usize);
        if let Some((t, b1, b2)) = intersect_triangle(r, &v(0), &v(1), &v(2), tmax) {
            best = Some((l, t, b1, b2));
            tmax = t;
        }
    }
    best
}

/// `block_scalar` for the plain ray, prepared here (the rare fallback of
/// the SIMD tests, which keep their `PreparedRay` in registers).
#[cfg(target_arch = "x86_64")]
#[cold]
#[inline(never)]
fn block_scalar_ray(blk: &Block, lanes: u32, ray: &Ray, tmax: f32) -> Option<(u32, f32, f32, f32)> {
    block_scalar(blk, lanes, &PreparedRay::new(ray)?, tmax)
}

#[cfg(not(target_arch = "x86_64"))]
pub(super) struct TriRay;

#[cfg(not(target_arch = "x86_64"))]
impl TriRay {
    #[inline(always)]
    pub(super) fn new(_: &PreparedRay) -> TriRay {
        TriRay
    }
}

#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
pub(super) fn block(
    blk: &Block,
    lanes: u32,
    _: &Ray,
    r: &PreparedRay,
    _: &TriRay,
    tmax: f32,
) -> Option<(u32, f32, f32, f32)> {
    block_scalar(blk, lanes, r, tmax)
}

#[cfg(target_arch = "x86_64")]
pub(super) use sse::{TriRay, block};

#[cfg(target_arch = "x86_64")]
pub(super) use simd::{Lanes, watertight};

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    use crate::float_error::gamma;

    /// The lane operations the test needs. Every method is an intrinsic;
    /// the `__m256` ones need AVX (their callers are inlined into AVX2
    /// functions).
    pub(in super::super) trait Lanes: Copy {
        unsafe fn splat(x: f32) -> Self;
        unsafe fn add(self, o: Self) -> Self;
        unsafe fn sub(self, o: Self) -> Self;
        unsafe fn mul(self, o: Self) -> Self;
        unsafe fn div(self, o: Self) -> Self;
        unsafe fn max(self, o: Self) -> Self;
        unsafe fn and(self, o: Self) -> Self;
        unsafe fn or(self, o: Self) -> Self;
        unsafe fn xor(self, o: Self) -> Self;
        /// `!self & o`, bit by bit.
        unsafe fn andnot(self, o: Self) -> Self;
        /// Ordered, quiet comparisons (false for NaN): SSE's cmpeq/cmplt/cmpgt.
        unsafe fn eq(self, o: Self) -> Self;
        unsafe fn lt(self, o: Self) -> Self;
        unsafe fn gt(self, o: Self) -> Self;
        unsafe fn abs(self) -> Self;
        /// The sign bits, lane `i` at bit `i`.
        unsafe fn bits(self) -> u32;
        fn lane(self, i: u32) -> f32;
    }

    macro_rules! lanes {
        ($t:ty, $n:literal, $set1:ident, $add:ident, $sub:ident, $mul:ident, $div:ident,
         $max:ident, $and:ident, $or:ident, $xor:ident, $andnot:ident, $movemask:ident, $cast:ident, $set1i:ident,
         $eq:path, $lt:path, $gt:path) => {
            impl Lanes for $t {
                #[inline(always)]
                unsafe fn splat(x: f32) -> Self {
                    unsafe { $set1(x) }
                }
                #[inline(always)]
                unsafe fn add(self, o: Self) -> Self {
                    unsafe { $add(self, o) }
                }
                #[inline(always)]
                unsafe fn sub(self, o: Self) -> Self {
                    unsafe { $sub(self, o) }
                }
                #[inline(always)]
                unsafe fn mul(self, o: Self) -> Self {
                    unsafe { $mul(self, o) }
                }
                #[inline(always)]
                unsafe fn div(self, o: Self) -> Self {
                    unsafe { $div(self, o) }
                }
                #[inline(always)]
                unsafe fn max(self, o: Self) -> Self {
                    unsafe { $max(self, o) }
                }
                #[inline(always)]
                unsafe fn and(self, o: Self) -> Self {
                    unsafe { $and(self, o) }
                }
                #[inline(always)]
                unsafe fn or(self, o: Self) -> Self {
                    unsafe { $or(self, o) }
                }
                #[inline(always)]
                unsafe fn xor(self, o: Self) -> Self {
                    unsafe { $xor(self, o) }
                }
                #[inline(always)]
                unsafe fn andnot(self, o: Self) -> Self {
                    unsafe { $andnot(self, o) }
                }
                #[inline(always)]
                unsafe fn eq(self, o: Self) -> Self {
                    unsafe { $eq(self, o) }
                }
                #[inline(always)]
                unsafe fn lt(self, o: Self) -> Self {
                    unsafe { $lt(self, o) }
                }
                #[inline(always)]
                unsafe fn gt(self, o: Self) -> Self {
                    unsafe { $gt(self, o) }
                }
                #[inline(always)]
                unsafe fn abs(self) -> Self {
                    unsafe { $and(self, $cast($set1i(0x7fff_ffff))) }
                }
                #[inline(always)]
                unsafe fn bits(self) -> u32 {
                    unsafe { $movemask(self) as u32 }
                }
                #[inline(always)]
                fn lane(self, i: u32) -> f32 {
                    // SAFETY: same size; any bits are a valid f32.
                    unsafe { std::mem::transmute::<$t, [f32; $n]>(self)[i as usize] }
                }
            }
        };
    }

    lanes!(
        __m128,
        4,
        _mm_set1_ps,
        _mm_add_ps,
        _mm_sub_ps,
        _mm_mul_ps,
        _mm_div_ps,
        _mm_max_ps,
        _mm_and_ps,
        _mm_or_ps,
        _mm_xor_ps,
        _mm_andnot_ps,
        _mm_movemask_ps,
        _mm_castsi128_ps,
        _mm_set1_epi32,
        _mm_cmpeq_ps,
        _mm_cmplt_ps,
        _mm_cmpgt_ps
    );
    lanes!(
        __m256,
        8,
        _mm256_set1_ps,
        _mm256_add_ps,
        _mm256_sub_ps,
        _mm256_mul_ps,
        _mm256_div_ps,
        _mm256_max_ps,
        _mm256_and_ps,
        _mm256_or_ps,
        _mm256_xor_ps,
        _mm256_andnot_ps,
        _mm256_movemask_ps,
        _mm256_castsi256_ps,
        _mm256_set1_epi32,
        _mm256_cmp_ps::<_CMP_EQ_OQ>,
        _mm256_cmp_ps::<_CMP_LT_OQ>,
        _mm256_cmp_ps::<_CMP_GT_OQ>
    );

    /// What [`watertight`] found among its lanes.
    pub(in super::super) struct Outcome<V> {
        /// The lanes asked for whose edge function is exactly 0: they need
        /// the scalar test. With `STOP_AT_ZERO`, nothing else is computed
        /// when there is one (`hits` is 0).
        pub(in super::super) exact_zero: u32,
        /// The other lanes asked for that are hit with `0 < t < tmax`, and
        /// their `t`, edge functions `w1`, `w2` and `1/det` (barycentrics
        /// `w1·rcp`, `w2·rcp`).
        pub(in super::super) hits: u32,
        pub(in super::super) t: V,
        pub(in super::super) w1: V,
        pub(in super::super) w2: V,
        pub(in super::super) rcp: V,
        /// |t·det| and |det|: the `tmax` test is |t·det| < tmax·|det|.
        pub(in super::super) abs_t: V,
        pub(in super::super) abs_det: V,
    }

    impl<V: Lanes> Outcome<V> {
        #[inline(always)]
        unsafe fn miss(exact_zero: u32) -> Outcome<V> {
            // SAFETY: the caller's (`watertight`'s) contract.
            let z = unsafe { V::splat(0.0) };
            Outcome {
                exact_zero,
                hits: 0,
                t: z,
                w1: z,
                w2: z,
                rcp: z,
                abs_t: z,
                abs_det: z,
            }
        }
    }

    /// max(|a|, |b|, |c|) lane by lane. (A function, not a closure: a
    /// closure LLVM leaves out of line lacks the caller's target features,
    /// and its intrinsics become calls.)
    #[inline(always)]
    unsafe fn max3<V: Lanes>(a: V, b: V, c: V) -> V {
        unsafe { a.abs().max(b.abs()).max(c.abs()) }
    }

    /// The watertight test on `lanes`: `v[vertex][k]` holds the vertices'
    /// coordinates on the ray's permuted axes (`k` = 0, 1, 2 for kx, ky,
    /// kz), `o` the ray origin's on the same axes, `s` the shear
    /// (sx, sy, sz), `tmax` the bound, all per lane (a value common to all
    /// lanes broadcast). The operations are `intersect_triangle`'s.
    ///
    /// # Safety
    /// The CPU must have what `V`'s operations use (AVX for `__m256`).
    #[inline(always)]
    pub(in super::super) unsafe fn watertight<V: Lanes, const STOP_AT_ZERO: bool>(
        v: [[V; 3]; 3],
        o: [V; 3],
        s: [V; 3],
        tmax: V,
        lanes: u32,
    ) -> Outcome<V> {
        unsafe {
            let z = V::splat(0.0);
            let [[v0x, v0y, v0z], [v1x, v1y, v1z], [v2x, v2y, v2z]] = v;
            let [ox, oy, oz] = o;
            let [sx, sy, sz] = s;
            let a_z = v0z.sub(oz);
            let b_z = v1z.sub(oz);
            let c_z = v2z.sub(oz);
            let ax = v0x.sub(ox).sub(sx.mul(a_z));
            let ay = v0y.sub(oy).sub(sy.mul(a_z));
            let bx = v1x.sub(ox).sub(sx.mul(b_z));
            let by = v1y.sub(oy).sub(sy.mul(b_z));
            let cx = v2x.sub(ox).sub(sx.mul(c_z));
            let cy = v2y.sub(oy).sub(sy.mul(c_z));
            let u = cx.mul(by).sub(cy.mul(bx));
            let w1 = ax.mul(cy).sub(ay.mul(cx));
            let w2 = bx.mul(ay).sub(by.mul(ax));
            let exact_zero = u.eq(z).or(w1.eq(z)).or(w2.eq(z)).bits() & lanes;
            if STOP_AT_ZERO && exact_zero != 0 {
                return Outcome::miss(exact_zero);
            }
            // Inside: u, w1, w2 all > 0 or all < 0. Off the exact-zero
            // lanes, that is "their sign bits agree" (`bits` of the XORs
            // clear), except for NaN, which the sign bits do not see: a NaN
            // edge function makes `det` NaN, and the `tmax` test below
            // (ordered) fails for it, as the comparisons here would have.
            let differ = u.xor(w1).or(u.xor(w2)).bits();
            let mut m = !differ & lanes & !exact_zero;
            if m == 0 {
                return Outcome::miss(exact_zero);
            }
            let det = u.add(w1).add(w2);
            let az = sz.mul(a_z);
            let bz = sz.mul(b_z);
            let cz = sz.mul(c_z);
            let ts = u.mul(az).add(w1.mul(bz)).add(w2.mul(cz));
            let (abs_t, abs_det) = (ts.abs(), det.abs());
            // `det` and `ts` of one sign (`intersect_triangle`'s det > 0 and
            // t > 0, or both < 0) by their sign bits: `det` is not 0 (a sum
            // of three nonzero values of one sign); a `ts` of ±0 passes here
            // but fails the conservative `abs_t > delta_t_det` below (the
            // bound is ≥ 0 or NaN), as it failed the comparisons; a NaN `ts`
            // or `det` fails the ordered `tmax` comparison.
            let in_range = abs_t.lt(tmax.mul(abs_det));
            m &= det.xor(ts).andnot(in_range).bits();
            if m == 0 {
                return Outcome::miss(exact_zero);
            }
            // Conservative t > 0, as `triangle_finish`. There `max_zt` is
            // max(|sz·a_z|, |sz·b_z|, |sz·c_z|): the same value as
            // |sz|·max(|a_z|, |b_z|, |c_z|), as rounding is monotonic and
            // symmetric, in every lane still hit (where a NaN or infinite
            // sz·a_z made `ts` NaN or infinite, and the `tmax` test failed).
            let max_z = max3(a_z, b_z, c_z);
            let max_zt = sz.abs().mul(max_z);
            let max_xt = max3(ax, bx, cx);
            let max_yt = max3(ay, by, cy);
            let delta_z = V::splat(gamma(3)).mul(max_zt);
            let delta_x = V::splat(gamma(5)).mul(max_xt.add(max_z));
            let delta_y = V::splat(gamma(5)).mul(max_yt.add(max_z));
            let delta_e = V::splat(2.0).mul(
                V::splat(gamma(2))
                    .mul(max_xt)
                    .mul(max_yt)
                    .add(delta_y.mul(max_xt))
                    .add(delta_x.mul(max_yt)),
            );
            let max_e = max3(u, w1, w2);
            let delta_t_det = V::splat(3.0).mul(
                V::splat(gamma(3))
                    .mul(max_e)
                    .mul(max_zt)
                    .add(delta_e.mul(max_zt))
                    .add(delta_z.mul(max_e)),
            );
            m &= abs_t.gt(delta_t_det).bits();
            if m == 0 {
                return Outcome::miss(exact_zero);
            }
            let rcp = V::splat(1.0).div(det);
            let t = ts.mul(rcp);
            m &= t.lt(tmax).bits();
            Outcome {
                exact_zero,
                hits: m,
                t,
                w1,
                w2,
                rcp,
                abs_t,
                abs_det,
            }
        }
    }

    /// The lane with the smallest `t` among `m` (not empty); ties: the lowest.
    #[inline(always)]
    pub(in super::super) fn nearest<V: Lanes>(m: u32, t: V) -> u32 {
        let mut best = m.trailing_zeros();
        let mut rest = m & (m - 1);
        while rest != 0 {
            let l = rest.trailing_zeros();
            rest &= rest - 1;
            if t.lane(l) < t.lane(best) {
                best = l;
            }
        }
        best
    }
}

/// Two adjacent blocks in one 8-lane AVX2 vector: lanes 0..4 are the
/// first block's, lanes 4..8 the second's. Each of the 9 vertex
/// coordinates is one 256-bit vector made of the two blocks' 128-bit rows
/// (`v[vertex][axis]`).
#[cfg(target_arch = "x86_64")]
pub(super) mod avx2 {
    use std::arch::x86_64::*;

    use super::simd::{Lanes, nearest, watertight};
    use super::sse::{TriRay, block};
    use super::{Block, PreparedRay, Ray};

    /// Row `v[vertex][k]` of `a` in the low half of a vector, of `b` in
    /// the high.
    #[inline(always)]
    unsafe fn pair_row(a: &Block, b: &Block, vertex: usize, k: usize) -> __m256 {
        // SAFETY: `Block` is 16-aligned; AVX is the caller's contract.
        unsafe {
            _mm256_set_m128(
                _mm_load_ps(b.v[vertex][k].as_ptr()),
                _mm_load_ps(a.v[vertex][k].as_ptr()),
            )
        }
    }

    /// Block `a`, then block `b` with `tmax` lowered to `a`'s hit: the
    /// exact sequence of the 4-lane traversal, for a pair where an active
    /// lane needs the scalar fallback (an edge function exactly 0).
    #[cold]
    #[inline(never)]
    fn sequential(
        a: &Block,
        b: &Block,
        lanes: u32,
        ray: &Ray,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        // Prepared here (rare) rather than passed: the caller keeps its
        // copies in registers.
        let r = &PreparedRay::new(ray)?;
        let tr = &TriRay::new(r);
        let first = block(a, lanes & 0xf, ray, r, tr, tmax);
        let tmax = first.map_or(tmax, |h| h.1);
        match block(b, lanes >> 4, ray, r, tr, tmax) {
            Some((l, t, b1, b2)) => Some((l + 4, t, b1, b2)),
            None => first,
        }
    }

    /// The nearest hit `(lane, t, b1, b2)` among `lanes` (8 bits; lane
    /// `l < 4` is lane `l` of `a`, lane `l ≥ 4` lane `l − 4` of `b`), as
    /// `block(a)` then `block(b)` with `tmax` lowered to `a`'s hit (ties:
    /// the lowest lane). With `ANY`, some hit (whichever), or `None`
    /// exactly when that sequence finds none.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA. Not a `target_feature` function
    /// but always inlined, into `traverse_avx2` (which has the features):
    /// as a call it would force the ray's constants through memory.
    #[inline(always)]
    pub(in super::super) unsafe fn pair<const ANY: bool>(
        a: &Block,
        b: &Block,
        lanes: u32,
        ray: &Ray,
        r: &PreparedRay,
        tr: &TriRay,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        // SAFETY: `Block` is 16-aligned; AVX2 is the caller's contract.
        unsafe {
            let k = [r.kx.min(2), r.ky.min(2), r.kz.min(2)];
            // Row `v[vertex][k]` of `a` in the low half, of `b` in the high.
            // (Written out, as everywhere in these tests: a closure or
            // `array::map` that LLVM leaves out of line lacks the caller's
            // target features, and its intrinsics become calls.)
            let v = [
                [
                    pair_row(a, b, 0, k[0]),
                    pair_row(a, b, 0, k[1]),
                    pair_row(a, b, 0, k[2]),
                ],
                [
                    pair_row(a, b, 1, k[0]),
                    pair_row(a, b, 1, k[1]),
                    pair_row(a, b, 1, k[2]),
                ],
                [
                    pair_row(a, b, 2, k[0]),
                    pair_row(a, b, 2, k[1]),
                    pair_row(a, b, 2, k[2]),
                ],
            ];
            let o = [
                _mm256_broadcastss_ps(tr.okx),
                _mm256_broadcastss_ps(tr.oky),
                _mm256_broadcastss_ps(tr.okz),
            ];
            let s = [
                _mm256_broadcastss_ps(tr.sx),
                _mm256_broadcastss_ps(tr.sy),
                _mm256_broadcastss_ps(tr.sz),
            ];
            let hit = watertight::<__m256, true>(v, o, s, __m256::splat(tmax), lanes);
            if hit.exact_zero != 0 {
                return sequential(a, b, lanes, ray, tmax);
            }
            let mut m = hit.hits;
            if m == 0 {
                return None;
            }
            let t = hit.t;
            if ANY {
                // Any hit will do (the 4-lane sequence also finds one).
                let l = m.trailing_zeros();
                return Some((l, t.lane(l), 0.0, 0.0));
            }
            if m & 0xf != 0 && m > 0xf {
                // `b` is tested with `tmax` lowered to `a`'s nearest hit
                // `t1`: the lanes of `b` must also beat `t1` (the test's
                // two `tmax` comparisons, redone with `t1`).
                let t1 = __m256::splat(t.lane(nearest(m & 0xf, t)));
                m &= hit.abs_t.lt(t1.mul(hit.abs_det)).and(t.lt(t1)).bits() | 0xf;
            }
            let best = nearest(m, t);
            Some((
                best,
                t.lane(best),
                hit.w1.mul(hit.rcp).lane(best),
                hit.w2.mul(hit.rcp).lane(best),
            ))
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod sse {
    use std::arch::x86_64::*;

    use super::simd::{Lanes, nearest, watertight};
    use super::{Block, PreparedRay, Ray, block_scalar_ray};

    /// The per-ray constants of the test, broadcast.
    pub(in super::super) struct TriRay {
        pub(in super::super) okx: __m128,
        pub(in super::super) oky: __m128,
        pub(in super::super) okz: __m128,
        pub(in super::super) sx: __m128,
        pub(in super::super) sy: __m128,
        pub(in super::super) sz: __m128,
    }

    impl TriRay {
        #[inline(always)]
        pub(in super::super) fn new(r: &PreparedRay) -> TriRay {
            // SAFETY: SSE2 is part of the x86_64 baseline.
            unsafe {
                TriRay {
                    okx: _mm_set1_ps(r.okx),
                    oky: _mm_set1_ps(r.oky),
                    okz: _mm_set1_ps(r.okz),
                    sx: _mm_set1_ps(r.sx),
                    sy: _mm_set1_ps(r.sy),
                    sz: _mm_set1_ps(r.sz),
                }
            }
        }
    }

    /// The nearest hit `(lane, t, b1, b2)`, `t < tmax`, among `lanes`
    /// (ties: the lowest lane).
    #[inline(always)]
    pub(in super::super) fn block(
        blk: &Block,
        lanes: u32,
        ray: &Ray,
        r: &PreparedRay,
        tr: &TriRay,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        // SAFETY: SSE2 is part of the x86_64 baseline; `Block` is 16-aligned.
        unsafe {
            let k = [r.kx.min(2), r.ky.min(2), r.kz.min(2)];
            let row = |vertex: usize, k: usize| blk.v[vertex][k].as_ptr();
            // (Written out: see `avx2::pair`.)
            let v = [
                [
                    _mm_load_ps(row(0, k[0])),
                    _mm_load_ps(row(0, k[1])),
                    _mm_load_ps(row(0, k[2])),
                ],
                [
                    _mm_load_ps(row(1, k[0])),
                    _mm_load_ps(row(1, k[1])),
                    _mm_load_ps(row(1, k[2])),
                ],
                [
                    _mm_load_ps(row(2, k[0])),
                    _mm_load_ps(row(2, k[1])),
                    _mm_load_ps(row(2, k[2])),
                ],
            ];
            let o = [tr.okx, tr.oky, tr.okz];
            let s = [tr.sx, tr.sy, tr.sz];
            let hit = watertight::<__m128, true>(v, o, s, __m128::splat(tmax), lanes);
            if hit.exact_zero != 0 {
                return block_scalar_ray(blk, lanes, ray, tmax);
            }
            if hit.hits == 0 {
                return None;
            }
            let best = nearest(hit.hits, hit.t);
            Some((
                best,
                hit.t.lane(best),
                hit.w1.mul(hit.rcp).lane(best),
                hit.w2.mul(hit.rcp).lane(best),
            ))
        }
    }
}
