//! A lane type generic in its width: `N` values of `f32` ([`F32s`]) and of
//! 3-vectors ([`V3s`]), with element-wise operations that are plain loops
//! over arrays, always inlined. Kernels are written once over them; the
//! caller instantiates a kernel at N = 16 inside an AVX-512 function, at 8
//! inside an AVX2 one (`#[target_feature]`, behind a `cpu` token), and at 1
//! for the portable path, and LLVM emits the vectors of that width.
//!
//! Every lane does the scalar formula's operations in the same order (no
//! fused multiply-add: Rust never contracts a·b + c, and nothing here calls
//! `mul_add`), so each lane's result is the width-1 result bit for bit, on
//! every width. Where a library function (sin, cos) would block the vectors,
//! the kernel uses a polynomial written here over the lanes ([`sin_cos_turns`]),
//! which the scalar code calls too (at N = 1), so both agree.

use glam::Vec3;
use std::ops::{Add, Div, Mul, Neg, Not, Sub};

/// `N` lanes of `f32`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F32s<const N: usize>(pub [f32; N]);

/// `N` lanes of 3-vectors, one [`F32s`] per coordinate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V3s<const N: usize> {
    pub x: F32s<N>,
    pub y: F32s<N>,
    pub z: F32s<N>,
}

/// `N` lanes of truth values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mask<const N: usize>(pub [bool; N]);

/// `f` of each lane, as `<[T; N]>::map` but by an indexed loop, which LLVM
/// inlines and turns into vector instructions (`map`'s generic machinery
/// stayed a call per lane group inside the `#[target_feature]` kernels).
#[inline(always)]
fn each<const N: usize, T: Copy, U: Copy + Default>(x: [T; N], f: impl Fn(T) -> U) -> [U; N] {
    let mut out = [U::default(); N];
    #[allow(clippy::needless_range_loop)]
    for i in 0..N {
        out[i] = f(x[i]);
    }
    out
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const N: usize> $trait for F32s<N> {
            type Output = F32s<N>;
            #[inline(always)]
            #[allow(clippy::assign_op_pattern)]
            fn $method(self, rhs: F32s<N>) -> F32s<N> {
                let mut out = self.0;
                for i in 0..N {
                    out[i] = out[i] $op rhs.0[i];
                }
                F32s(out)
            }
        }
        impl<const N: usize> $trait<f32> for F32s<N> {
            type Output = F32s<N>;
            #[inline(always)]
            #[allow(clippy::assign_op_pattern)]
            fn $method(self, rhs: f32) -> F32s<N> {
                let mut out = self.0;
                for x in &mut out {
                    *x = *x $op rhs;
                }
                F32s(out)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const N: usize> Neg for F32s<N> {
    type Output = F32s<N>;
    #[inline(always)]
    fn neg(self) -> F32s<N> {
        F32s(each(self.0, |x| -x))
    }
}

impl<const N: usize> F32s<N> {
    #[inline(always)]
    pub fn splat(x: f32) -> F32s<N> {
        F32s([x; N])
    }

    /// IEEE square root (correctly rounded, as `f32::sqrt`).
    #[inline(always)]
    pub fn sqrt(self) -> F32s<N> {
        F32s(each(self.0, f32::sqrt))
    }

    /// `f32::max` per lane (for non-NaN `other`, as the scalar code uses it).
    #[inline(always)]
    pub fn max(self, other: f32) -> F32s<N> {
        F32s(each(self.0, |x| x.max(other)))
    }

    /// 1 with the sign of each lane (`1f32.copysign(x)`).
    #[inline(always)]
    pub fn sign(self) -> F32s<N> {
        F32s(each(self.0, |x| 1.0f32.copysign(x)))
    }

    #[inline(always)]
    pub fn gt(self, other: f32) -> Mask<N> {
        Mask(each(self.0, |x| x > other))
    }

    #[inline(always)]
    pub fn eq(self, other: f32) -> Mask<N> {
        Mask(each(self.0, |x| x == other))
    }

    #[inline(always)]
    pub fn lt(self, other: f32) -> Mask<N> {
        Mask(each(self.0, |x| x < other))
    }

    #[inline(always)]
    pub fn le(self, other: f32) -> Mask<N> {
        Mask(each(self.0, |x| x <= other))
    }

    #[inline(always)]
    pub fn ge(self, other: f32) -> Mask<N> {
        Mask(each(self.0, |x| x >= other))
    }

    /// `f32::is_finite` per lane.
    #[inline(always)]
    pub fn is_finite(self) -> Mask<N> {
        Mask(each(self.0, f32::is_finite))
    }

    /// `f32::abs` per lane.
    #[inline(always)]
    pub fn abs(self) -> F32s<N> {
        F32s(each(self.0, f32::abs))
    }

    /// Each lane one ulp further in the direction of the sign of `n`'s lane:
    /// `x.next_up()` where n > 0, `x.next_down()` where n < 0, x elsewhere
    /// (n = 0 or NaN), bit for bit (`float_error::spawn_origin`'s last step),
    /// in integer arithmetic and selects, no branch: a finite non-zero x
    /// moves one step of its bit pattern (up where the move is away from 0,
    /// down where toward it), ±0 goes to the subnormal nearest 0 on n's
    /// side, NaN stays, and so does an infinity moved further away.
    #[inline(always)]
    pub fn step_toward_sign_of(self, n: F32s<N>) -> F32s<N> {
        let mut out = self.0;
        #[allow(clippy::needless_range_loop)]
        for i in 0..N {
            let bits = self.0[i].to_bits();
            let magnitude = bits & 0x7fff_ffff;
            let (up, down) = (n.0[i] > 0.0, n.0[i] < 0.0);
            let negative = bits >> 31 != 0;
            let away = if up { !negative } else { negative };
            let common = if away {
                bits.wrapping_add(1)
            } else {
                bits.wrapping_sub(1)
            };
            let from_zero = if up { 1 } else { 0x8000_0001 };
            let stepped = if magnitude == 0 { from_zero } else { common };
            let stays =
                !(up | down) | (magnitude > 0x7f80_0000) | ((magnitude == 0x7f80_0000) & away);
            out[i] = f32::from_bits(if stays { bits } else { stepped });
        }
        F32s(out)
    }

    /// `if mask { a } else { b }` per lane.
    #[inline(always)]
    pub fn select(mask: Mask<N>, a: F32s<N>, b: F32s<N>) -> F32s<N> {
        // Indexed, not zipped: LLVM turns this form into blends.
        let mut out = b.0;
        #[allow(clippy::needless_range_loop)]
        for i in 0..N {
            if mask.0[i] {
                out[i] = a.0[i];
            }
        }
        F32s(out)
    }
}

impl<const N: usize> Not for Mask<N> {
    type Output = Mask<N>;
    #[inline(always)]
    fn not(self) -> Mask<N> {
        Mask(each(self.0, |m| !m))
    }
}

impl<const N: usize> Neg for V3s<N> {
    type Output = V3s<N>;
    #[inline(always)]
    fn neg(self) -> V3s<N> {
        V3s::new(-self.x, -self.y, -self.z)
    }
}

impl<const N: usize> Mask<N> {
    #[inline(always)]
    pub fn or(self, o: Mask<N>) -> Mask<N> {
        let mut out = self.0;
        #[allow(clippy::needless_range_loop)]
        for i in 0..N {
            out[i] |= o.0[i];
        }
        Mask(out)
    }

    #[inline(always)]
    pub fn and(self, o: Mask<N>) -> Mask<N> {
        let mut out = self.0;
        #[allow(clippy::needless_range_loop)]
        for i in 0..N {
            out[i] &= o.0[i];
        }
        Mask(out)
    }
}

impl<const N: usize> V3s<N> {
    #[inline(always)]
    pub fn new(x: F32s<N>, y: F32s<N>, z: F32s<N>) -> V3s<N> {
        V3s { x, y, z }
    }

    /// Lane i is `v[i]`.
    #[inline(always)]
    pub fn from_vec3s(v: &[Vec3; N]) -> V3s<N> {
        V3s {
            x: F32s(v.map(|v| v.x)),
            y: F32s(v.map(|v| v.y)),
            z: F32s(v.map(|v| v.z)),
        }
    }

    /// Lane i.
    #[inline(always)]
    pub fn lane(&self, i: usize) -> Vec3 {
        Vec3::new(self.x.0[i], self.y.0[i], self.z.0[i])
    }

    /// (x·x + y·y) + z·z, as `Vec3::dot`.
    #[inline(always)]
    pub fn dot(self, o: V3s<N>) -> F32s<N> {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// Each coordinate times `s`, as `Vec3 * f32`.
    #[inline(always)]
    pub fn scale(self, s: F32s<N>) -> V3s<N> {
        V3s::new(self.x * s, self.y * s, self.z * s)
    }

    #[inline(always)]
    pub fn plus(self, o: V3s<N>) -> V3s<N> {
        V3s::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }

    #[inline(always)]
    pub fn minus(self, o: V3s<N>) -> V3s<N> {
        V3s::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }

    /// Coordinate by coordinate, as `Vec3 * Vec3`.
    #[inline(always)]
    pub fn times(self, o: V3s<N>) -> V3s<N> {
        V3s::new(self.x * o.x, self.y * o.y, self.z * o.z)
    }

    /// Each coordinate divided by `s`, as `Vec3 / f32` (three divisions).
    #[inline(always)]
    pub fn divided_by(self, s: F32s<N>) -> V3s<N> {
        V3s::new(self.x / s, self.y / s, self.z / s)
    }

    #[inline(always)]
    pub fn abs(self) -> V3s<N> {
        V3s::new(self.x.abs(), self.y.abs(), self.z.abs())
    }

    /// `Vec3::is_finite`: every coordinate finite.
    #[inline(always)]
    pub fn is_finite(self) -> Mask<N> {
        self.x
            .is_finite()
            .and(self.y.is_finite())
            .and(self.z.is_finite())
    }

    /// `if mask { a } else { b }` per lane.
    #[inline(always)]
    pub fn select(mask: Mask<N>, a: V3s<N>, b: V3s<N>) -> V3s<N> {
        V3s::new(
            F32s::select(mask, a.x, b.x),
            F32s::select(mask, a.y, b.y),
            F32s::select(mask, a.z, b.z),
        )
    }

    /// `Vec3::normalize`: the vector times 1/sqrt(dot(v, v)).
    #[inline(always)]
    pub fn normalize(self) -> V3s<N> {
        let recip = F32s::splat(1.0) / self.dot(self).sqrt();
        self.scale(recip)
    }
}

/// Coefficients of sin θ ≈ θ + θ³·(s₁ + θ²·(s₂ + θ²·(s₃ + θ²·s₄))) and
/// cos θ ≈ 1 + θ²·(c₁ + θ²·(c₂ + θ²·(c₃ + θ²·c₄))) on |θ| ≤ π/4: the
/// Taylor series to θ⁹ and θ⁸, whose truncation errors there are below
/// (π/4)¹¹/11! < 1.8·10⁻⁹ and (π/4)¹⁰/10! < 2.5·10⁻⁸, under f32's rounding.
const SIN: [f32; 4] = [-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362_880.0];
/// 2²³: adding it to a number in [0, 2²³) rounds that to an integer.
const ROUNDING: f32 = 8_388_608.0;
const COS: [f32; 4] = [-0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40_320.0];

/// (sin 2πu, cos 2πu) for u in [0, 1], per lane, portable and identical on
/// every width (no library call, so it vectorises). The turn is reduced
/// exactly: q = 4u rounded to an integer, quarter turns, and r = u − q/4 ∈ [−⅛, ⅛] (exact in
/// f32: q/4 is a multiple of ¼ and |r| ≤ u, so r is a multiple of u's ulp that
/// fits); θ = 2π·r; the polynomials above; then the rotation by q mod 4
/// quarter turns, picked by comparisons (blends, in vectors).
/// Absolute error at most 2.5·10⁻⁷ against f64 (`tests::sin_cos_turns_against_f64`
/// measures it over 2²⁰ points and at the quadrant boundaries).
#[inline(always)]
pub fn sin_cos_turns<const N: usize>(u: F32s<N>) -> (F32s<N>, F32s<N>) {
    // 4u rounded to the nearest integer by the f32 adder itself: for
    // 0 ≤ 4u ≤ 4, 4u + 2²³ has no fraction bits left, so it is rounded
    // to an integer, which − 2²³ leaves exactly.
    let q = (u * 4.0 + ROUNDING) - ROUNDING;
    let r = u - q * 0.25;
    let t = r * std::f32::consts::TAU;
    let t2 = t * t;
    let sin = t + t * t2 * (((t2 * SIN[3] + SIN[2]) * t2 + SIN[1]) * t2 + SIN[0]);
    let cos = ((((t2 * COS[3] + COS[2]) * t2 + COS[1]) * t2 + COS[0]) * t2) + 1.0;
    // q mod 4 = 0, 1, 2, 3 gives (s, c), (c, −s), (−s, −c), (−c, s); q = 4
    // is a whole turn, q = 0 again.
    let (q1, q2, q3) = (q.eq(1.0), q.eq(2.0), q.eq(3.0));
    let swap = q1.or(q3);
    let (s, c) = (F32s::select(swap, cos, sin), F32s::select(swap, sin, cos));
    (
        F32s::select(q2.or(q3), -s, s),
        F32s::select(q1.or(q2), -c, c),
    )
}

/// An orthonormal basis (t, b) around the unit vectors n, per lane (Duff et
/// al. 2017; `brdf::basis` is its lane).
#[inline(always)]
pub fn basis<const N: usize>(n: V3s<N>) -> (V3s<N>, V3s<N>) {
    let sign = n.z.sign();
    let a = F32s::splat(-1.0) / (sign + n.z);
    let b = n.x * n.y * a;
    (
        V3s::new(
            F32s::splat(1.0) + sign * n.x * n.x * a,
            sign * b,
            -sign * n.x,
        ),
        V3s::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// The unit directions at polar angle acos(`cos`) and azimuth 2π·`u` about
/// the unit vectors `axis`, per lane (`brdf::direction_about` is its lane).
#[inline(always)]
pub fn direction_about<const N: usize>(axis: V3s<N>, cos: F32s<N>, u: F32s<N>) -> V3s<N> {
    let sin = (F32s::splat(1.0) - cos * cos).max(0.0).sqrt();
    let (t, b) = basis(axis);
    let (s, c) = sin_cos_turns(u);
    t.scale(c * sin)
        .plus(b.scale(s * sin))
        .plus(axis.scale(cos))
        .normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_at(u: f32) -> f64 {
        let (s, c) = sin_cos_turns(F32s([u]));
        let angle = std::f64::consts::TAU * u as f64;
        (s.0[0] as f64 - angle.sin())
            .abs()
            .max((c.0[0] as f64 - angle.cos()).abs())
    }

    /// The polynomial against f64's sin and cos: at most 2.5·10⁻⁷ over 2²⁰
    /// evenly spread turns, at the quadrant boundaries (where the rotation
    /// switches, u = k/8 and its neighbours) and at 0 and 1.
    #[test]
    fn sin_cos_turns_against_f64() {
        let mut worst: f64 = 0.0;
        for i in 0..=(1u32 << 20) {
            worst = worst.max(error_at(i as f32 / (1u32 << 20) as f32));
        }
        for k in 0..=8 {
            let u = k as f32 / 8.0;
            for v in [u, u.next_up(), u.next_down()] {
                if (0.0..=1.0).contains(&v) {
                    worst = worst.max(error_at(v));
                }
            }
        }
        assert!(worst < 2.5e-7, "worst error {worst:e}");
        // Exact where the answer is exact.
        assert_eq!(sin_cos_turns(F32s([0.0])), (F32s([0.0]), F32s([1.0])));
        assert_eq!(sin_cos_turns(F32s([0.25])), (F32s([1.0]), F32s([-0.0])));
    }

    /// `step_toward_sign_of` is `next_up` / `next_down` / nothing by the
    /// sign of n, bit for bit: at the special values, around them, and over
    /// a spread of bit patterns, each against n > 0, n < 0, ±0 and NaN.
    #[test]
    fn ulp_steps_per_lane_are_the_librarys() {
        let values = crate::float_error::ulp_test_values();
        let signs = [0.5f32, -2.0, 0.0, -0.0, f32::NAN, f32::INFINITY, -1e-40];
        for chunk in values.chunks(8) {
            let mut lanes = [0.0f32; 8];
            lanes[..chunk.len()].copy_from_slice(chunk);
            for n in signs {
                let got = F32s(lanes).step_toward_sign_of(F32s::splat(n));
                for (i, x) in lanes.iter().enumerate() {
                    let want = if n > 0.0 {
                        x.next_up()
                    } else if n < 0.0 {
                        x.next_down()
                    } else {
                        *x
                    };
                    assert_eq!(got.0[i].to_bits(), want.to_bits(), "{x:e} toward {n}");
                }
            }
        }
    }

    /// A lane of 16 is the kernel at width 1, bit for bit.
    #[test]
    fn every_lane_is_the_scalar_kernel() {
        let mut seed = 0x1234_5678u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for _ in 0..1000 {
            let axes: [Vec3; 16] = std::array::from_fn(|_| {
                Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize()
            });
            let cos = F32s(std::array::from_fn(|_| next()));
            let u = F32s(std::array::from_fn(|_| next()));
            let wide = direction_about(V3s::from_vec3s(&axes), cos, u);
            for (i, &axis) in axes.iter().enumerate() {
                let one =
                    direction_about(V3s::from_vec3s(&[axis]), F32s([cos.0[i]]), F32s([u.0[i]]));
                assert_eq!(
                    wide.lane(i).to_array().map(f32::to_bits),
                    one.lane(0).to_array().map(f32::to_bits)
                );
            }
        }
    }
}
