//! Floating-point error bounds (PBRT 3rd ed. §3.9), a leaf module that the
//! ray casting (`intersect`, `bvh`), the surface points (`world`) and the
//! lights (`area_light`) share: γ(n), the rounding-error bounds of points on
//! triangles and spheres, and the spawned ray's origin, offset off its
//! surface by the point's error bound ([`spawn_origin`]), with the ulp steps
//! that keep it there.

use glam::Vec3;

/// γ(n) = n·u/(1 − n·u), u = 2⁻²⁴: the bound on the relative error of n
/// rounded f32 operations (Higham; PBRT 3rd ed. §3.9.1).
pub const fn gamma(n: i32) -> f32 {
    let u = f32::EPSILON * 0.5;
    (n as f32 * u) / (1.0 - n as f32 * u)
}

/// The rounding-error bound of `center + radius·n` (`n` unit to 3u, the
/// point re-projected onto the sphere), per coordinate: within
/// γ₆(|center| + radius) of the sphere.
#[inline]
pub fn sphere_point_error(center: Vec3, radius: f32) -> Vec3 {
    gamma(6) * (center.abs() + Vec3::splat(radius))
}

/// The rounding-error bound of a point `p` of a disk of centre `centre`,
/// projected onto the disk's plane in f64 and rounded (`World::surface_point`):
/// the error of the stored normal (a few u times |p − centre|) and the final
/// rounding, within γ₈(|p| + |centre| + |p − centre|) per coordinate.
#[inline]
pub fn disk_point_error(p: Vec3, centre: Vec3) -> Vec3 {
    gamma(8) * (p.abs() + centre.abs() + Vec3::splat((p - centre).length()))
}

/// The rounding-error bound of `b0·a + b1·b + b2·c` computed in f32 (PBRT
/// 3rd ed. §3.9.3: γ₇ covers the products, the sums and the error of b0 =
/// 1 − b1 − b2), per coordinate.
#[inline]
pub fn barycentric_error(a: Vec3, b: Vec3, c: Vec3, b0: f32, b1: f32, b2: f32) -> Vec3 {
    gamma(7) * (a.abs() * b0.abs() + b.abs() * b1.abs() + c.abs() * b2.abs())
}

/// The origin of a ray leaving the surface point `p`, whose coordinates are
/// each within `p_error` of the surface, into the side of the unit geometric
/// normal `n` (flip it for the other side): PBRT's `OffsetRayOrigin` (3rd ed.
/// §3.9.5). `p` is moved along `n` by d = |n|·p_error, the largest distance
/// from the surface that the error box around `p` reaches, so the origin is on
/// the right side of the surface in exact arithmetic; each coordinate is then
/// rounded one more ulp away from `p` so the addition's own rounding cannot
/// undo it. The ray/triangle test refuses hits within its own error bound on
/// t (`intersect.rs`), so a ray from there never hits its own surface.
///
/// This replaced the Wächter–Binder offset (Ray Tracing Gems ch. 6, 2019,
/// since removed), which moves every coordinate by a fixed 256 ulps of itself, or by 1/65536
/// near 0: 2 units at 10⁵ from the origin, which lifts the shadow rays of a
/// floor there over a box 1 unit tall (`tests/hard_cases.rs`, translated by
/// 10⁵), and 1.5·10⁻⁵ absolute near 0 whatever the scene's size. The bound
/// here scales with the primitive's own coordinates: a few ulps of them.
#[inline(always)]
pub fn spawn_origin(p: Vec3, p_error: Vec3, n: Vec3) -> Vec3 {
    let d = n.abs().dot(p_error);
    let mut o = p + n * d;
    for i in 0..3 {
        if n[i] > 0.0 {
            o[i] = next_up(o[i]);
        } else if n[i] < 0.0 {
            o[i] = next_down(o[i]);
        }
    }
    o
}

/// `f32::next_up`, bit for bit, with its common case first: a finite,
/// non-zero `x` is one step of its bit pattern away, up in magnitude where
/// `x` is positive and down where it is negative (a negative number's bit
/// pattern grows with its magnitude); 0, ±∞ and NaN take the library's rules.
#[inline(always)]
fn next_up(x: f32) -> f32 {
    let bits = x.to_bits();
    if is_finite_non_zero(bits) {
        f32::from_bits(if x > 0.0 { bits + 1 } else { bits - 1 })
    } else {
        x.next_up()
    }
}

/// `f32::next_down`, bit for bit (see [`next_up`]).
#[inline(always)]
fn next_down(x: f32) -> f32 {
    let bits = x.to_bits();
    if is_finite_non_zero(bits) {
        f32::from_bits(if x > 0.0 { bits - 1 } else { bits + 1 })
    } else {
        x.next_down()
    }
}

/// The f32 of bit pattern `bits` is finite and not ±0: its magnitude's bit
/// pattern lies in 1..=0x7f7f_ffff (`f32::MAX`).
#[inline(always)]
fn is_finite_non_zero(bits: u32) -> bool {
    (bits & 0x7fff_ffff).wrapping_sub(1) < 0x7f7f_ffff
}

/// The values the ulp-step tests try: the special ones, those next to them,
/// and a spread of 100,000 bit patterns.
#[cfg(test)]
pub(crate) fn ulp_test_values() -> Vec<f32> {
    let mut values = vec![
        0.0f32,
        -0.0,
        f32::from_bits(1),
        -f32::from_bits(1),
        f32::MIN_POSITIVE,
        -f32::MIN_POSITIVE,
        1.0,
        -1.0,
        f32::MAX,
        f32::MIN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        -f32::NAN,
    ];
    let mut bits = 0x9e37_79b9u32;
    for _ in 0..100_000 {
        bits = bits.wrapping_mul(0x0019_660d).wrapping_add(0x3c6e_f35f);
        values.push(f32::from_bits(bits));
    }
    values
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `next_up`/`next_down` are the library's, bit for bit: at the special
    /// values, around them, and over a spread of bit patterns.
    #[test]
    fn ulp_steps_are_the_librarys() {
        let values = ulp_test_values();
        for x in values {
            assert_eq!(next_up(x).to_bits(), x.next_up().to_bits(), "{x:e}");
            assert_eq!(next_down(x).to_bits(), x.next_down().to_bits(), "{x:e}");
        }
    }
}
