//! The local model under `phong` shading for 8 camera-ray hits at once
//! (AVX2), one hit a lane (`phong_radiance`): the surface points
//! (`surface`), Le and the ambient term, then each point, spot and
//! directional light's term (`lights::sample_light` then `brdf::reflected`,
//! as `local::delta_light_term` does one point at a time) and its shadow ray
//! (`world::shadow_ray`, `spawn_origin`'s ulp steps included) in the lanes,
//! the shadow rays traced as a packet; the area lights go one lane at a time
//! (`local::add_area_light_samples`).
//!
//! Every lane does the scalar code's `f32` operations in the scalar code's
//! order (no fused multiply-adds; glam's `dot` is `(x·x' + y·y') + z·z'`, its
//! `Vec3 / f32` three divisions), and the two transcendental steps, the spot
//! factor and cos^α φ, call the scalar functions lane by lane, so each lane's
//! term is the scalar term bit for bit (`tests` checks it on random points,
//! materials and lights). What the packet saves is the per-point overhead:
//! one light and one branch structure for 8 points.

use std::arch::x86_64::*;

use super::surface::SurfacePoints;
use super::{ShadingPoint, add_area_light_samples, unblocked_rays};
use crate::brdf::SurfaceMaterial;
use crate::bvh::PACKET_SIZE;
use crate::cpu::Avx2;
use crate::intersect::{Hit, Ray};
use crate::lights::{DeltaLight, Emitter, Falloff};
use crate::render::Settings;
use crate::sampler::Sampler;
use crate::scene::{Model, Rgb};
use crate::world::World;
use glam::Vec3;

/// `local::local_radiance_packet` under `phong` shading, with AVX2: the
/// surface points of the camera rays' `hits` (`SurfacePoints`), then each
/// point, spot and directional light's terms at the 8 points at once, whose
/// shadow rays are traced as a packet, summed in the lanes in the lights'
/// order; then the area lights one lane at a time, as the scalar packet path
/// does. Each pixel's radiance is `local_radiance`'s bit for bit. The
/// `Avx2` token is the proof that the CPU has the instructions: this safe
/// entry point is the way into the module's AVX2 code.
#[allow(clippy::too_many_arguments)]
pub(super) fn phong_radiance(
    _avx2: Avx2,
    world: &World,
    settings: &Settings,
    rays: &[Ray],
    hits: &[Option<Hit>],
    samplers: &mut [Sampler],
    count: &mut u64,
    out: &mut [Rgb],
) {
    // SAFETY: the token proves the CPU has AVX2.
    unsafe { phong_radiance_avx2(world, settings, rays, hits, samplers, count, out) }
}

/// [`phong_radiance`]'s body, compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
unsafe fn phong_radiance_avx2(
    world: &World,
    settings: &Settings,
    rays: &[Ray],
    hits: &[Option<Hit>],
    samplers: &mut [Sampler],
    count: &mut u64,
    out: &mut [Rgb],
) {
    // SAFETY (here and below): the caller guarantees AVX2.
    let surface = unsafe { SurfacePoints::new(world, rays, hits) };
    let mut d = [[0.0f32; PACKET_SIZE]; 3];
    for (i, ray) in rays.iter().enumerate() {
        (d[0][i], d[1][i], d[2][i]) = (ray.dir.x, ray.dir.y, ray.dir.z);
    }
    let dir = [load(&d[0]), load(&d[1]), load(&d[2])];
    let points = unsafe { Points::new(&surface, dir, world.materials()) };
    // Le leaves the front side only (Mitsuba's `area`): ng·dir < 0.
    let front = _mm256_cmp_ps::<_CMP_LT_OQ>(dot(surface.ng, dir), _mm256_setzero_ps());
    let front = _mm256_movemask_ps(front) as u32;

    // ka·Ia, then each light's term where its shadow ray is not blocked.
    let ambient = settings.ambient_of(world).to_array();
    let mut radiance = axes(|k| _mm256_mul_ps(points.ka[k], _mm256_set1_ps(ambient[k])));
    let classic = world.model() == Model::Classic;
    for light in world.lights() {
        let terms = unsafe { points.delta_terms(classic, light) };
        let seen = if settings.shadows {
            *count += u64::from(terms.lanes.count_ones());
            terms.unblocked(world)
        } else {
            terms.lanes
        };
        let seen = lane_mask(seen);
        radiance = axes(|k| {
            let with = _mm256_add_ps(radiance[k], terms.term[k]);
            _mm256_blendv_ps(radiance[k], with, seen)
        });
    }
    let radiance = radiance.map(lanes);
    let mut radiance: [Rgb; PACKET_SIZE] =
        std::array::from_fn(|i| Vec3::new(radiance[0][i], radiance[1][i], radiance[2][i]));
    if !world.area_lights().is_empty() {
        add_area_light_samples(
            world,
            settings,
            &points.shading_points(),
            samplers,
            count,
            &mut radiance,
        );
    }
    for (i, (out, radiance)) in out.iter_mut().zip(radiance).enumerate() {
        *out = Rgb::ZERO;
        let Some(material) = points.materials[i] else {
            continue; // no environment: black, as Mitsuba without an envmap
        };
        if front & (1 << i) != 0 {
            *out = material.emission;
        }
        *out += radiance;
    }
}

/// The shading points of a packet, one lane each: position, shading normal
/// `n` on the side of `v`, direction `v` to the eye, and their materials.
pub(super) struct Points<'a> {
    p: [__m256; 3],
    /// The geometric normal and the bound on p's rounding error, for the
    /// shadow rays' origins.
    ng: [__m256; 3],
    p_error: [__m256; 3],
    n: [__m256; 3],
    v: [__m256; 3],
    /// v·n, for the physical reading's test.
    v_dot_n: __m256,
    kd: [__m256; 3],
    ks: [__m256; 3],
    /// kd/π.
    diffuse: [__m256; 3],
    ka: [__m256; 3],
    /// (α+2)/(2π) and the cosine below which cos^α is 0.
    normalisation: __m256,
    zero_below: __m256,
    /// The lanes with a specular term (ks ≠ 0).
    specular: u32,
    materials: [Option<&'a SurfaceMaterial>; PACKET_SIZE],
    /// The lanes in use.
    pub(super) lanes: u32,
}

/// One light's terms at the points: `lanes` holds those with a term (not
/// zero, finite), which need a shadow ray from `origin` toward `dir`, ending
/// at `tmax`.
pub(super) struct Terms {
    pub(super) lanes: u32,
    pub(super) term: [__m256; 3],
    pub(super) dir: [__m256; 3],
    /// The shadow rays' origins and ends: `world::shadow_ray`'s, bit for bit.
    pub(super) origin: [__m256; 3],
    pub(super) tmax: __m256,
}

impl<'a> Points<'a> {
    /// The shading points of the surface points `surface` of camera rays
    /// in directions `dir`, as `local_radiance` has them: v = −dir, the
    /// shading normal flipped to v's side (`geometry::facing`), and the
    /// lanes' materials from `materials`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn new(
        surface: &SurfacePoints,
        dir: [__m256; 3],
        materials: &'a [SurfaceMaterial],
    ) -> Points<'a> {
        // One round per material among the lanes: its constants splatted
        // into those lanes.
        let mut c = [_mm256_setzero_ps(); 14];
        let mut specular = 0u32;
        let mut lane_materials = [None; PACKET_SIZE];
        let ids = load_u32(&surface.material);
        let mut todo = surface.lanes;
        while todo != 0 {
            let id = surface.material[todo.trailing_zeros() as usize];
            let same = _mm256_cmpeq_epi32(ids, _mm256_set1_epi32(id as i32));
            let lanes = todo & _mm256_movemask_ps(_mm256_castsi256_ps(same)) as u32;
            todo &= !lanes;
            let material = &materials[id as usize];
            if material.specular {
                specular |= lanes;
            }
            let mut m = lanes;
            while m != 0 {
                lane_materials[m.trailing_zeros() as usize] = Some(material);
                m &= m - 1;
            }
            let values = [
                material.kd.x,
                material.kd.y,
                material.kd.z,
                material.ks.x,
                material.ks.y,
                material.ks.z,
                material.diffuse.x,
                material.diffuse.y,
                material.diffuse.z,
                material.ka.x,
                material.ka.y,
                material.ka.z,
                material.normalisation,
                material.zero_below,
            ];
            let mask = lane_mask(lanes);
            for (c, x) in c.iter_mut().zip(values) {
                *c = _mm256_blendv_ps(*c, _mm256_set1_ps(x), mask);
            }
        }
        let three = |k: usize| [c[k], c[k + 1], c[k + 2]];
        let v = axes(|k| neg(dir[k]));
        // facing(ns, v): ns where ns·v ≥ 0, else −ns (NaN: −ns).
        let toward = _mm256_cmp_ps::<_CMP_GE_OQ>(dot(surface.ns, v), _mm256_setzero_ps());
        let n = axes(|k| _mm256_blendv_ps(neg(surface.ns[k]), surface.ns[k], toward));
        Points {
            p: surface.p,
            ng: surface.ng,
            p_error: surface.p_error,
            n,
            v,
            v_dot_n: dot(v, n),
            kd: three(0),
            ks: three(3),
            diffuse: three(6),
            ka: three(9),
            normalisation: c[12],
            zero_below: c[13],
            specular,
            materials: lane_materials,
            lanes: surface.lanes,
        }
    }

    /// `delta_light_term` of `light` at every point.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn delta_terms(&self, classic: bool, light: &DeltaLight) -> Terms {
        let bits = |x: __m256| _mm256_movemask_ps(x) as u32;
        let (mul, add, sub, div) = (_mm256_mul_ps, _mm256_add_ps, _mm256_sub_ps, _mm256_div_ps);
        let zero = _mm256_setzero_ps();
        let one = _mm256_set1_ps(1.0);
        let infinity = _mm256_set1_ps(f32::INFINITY);
        let splat = |v: Vec3| axes(|k| _mm256_set1_ps(v[k]));

        // lights::sample_light: direction, distance, A·S.
        let mut valid = self.lanes;
        let (dir, distance, scale) = match light.emitter {
            Emitter::Positional {
                position,
                falloff,
                spot,
            } => {
                let pos = splat(position);
                let to_light = axes(|k| sub(pos[k], self.p[k]));
                let distance = _mm256_sqrt_ps(dot(to_light, to_light));
                // distance > 0 and finite (false for NaN).
                valid &= bits(_mm256_cmp_ps::<_CMP_GT_OQ>(distance, zero))
                    & bits(_mm256_cmp_ps::<_CMP_LT_OQ>(distance, infinity));
                let dir = axes(|k| div(to_light[k], distance));
                let fall = match falloff {
                    Falloff::InverseSquare => div(one, mul(distance, distance)),
                    Falloff::Attenuation([a, b, c]) => {
                        let (a, b, c) = (_mm256_set1_ps(a), _mm256_set1_ps(b), _mm256_set1_ps(c));
                        // 1/(a + b·d + c·d·d), evaluated as Rust does.
                        let denominator =
                            add(add(a, mul(b, distance)), mul(mul(c, distance), distance));
                        div(one, denominator)
                    }
                };
                let scale = match spot {
                    None => fall,
                    Some((axis, cone)) => {
                        // cone.factor(axis·(−dir)), lane by lane.
                        let cos = lanes(dot(splat(axis), axes(|k| neg(dir[k]))));
                        let mut factor = [0.0f32; PACKET_SIZE];
                        for (i, f) in factor.iter_mut().enumerate() {
                            if valid & (1 << i) != 0 {
                                *f = cone.factor(cos[i]);
                            }
                        }
                        mul(load(&factor), fall)
                    }
                };
                (dir, distance, scale)
            }
            Emitter::Directional { to_light } => (splat(to_light), infinity, one),
        };
        valid &= bits(_mm256_cmp_ps::<_CMP_GT_OQ>(scale, zero))
            & bits(_mm256_cmp_ps::<_CMP_LT_OQ>(scale, infinity));
        let scaled = |c: Rgb| axes(|k| mul(_mm256_set1_ps(c[k]), scale));
        let (i_d, i_s) = (scaled(light.diffuse), scaled(light.specular));

        // brdf::reflected with l = dir.
        let cos_theta = dot(dir, self.n);
        valid &= !bits(_mm256_cmp_ps::<_CMP_LE_OQ>(cos_theta, zero));
        if !classic {
            valid &= !bits(_mm256_cmp_ps::<_CMP_LE_OQ>(self.v_dot_n, zero));
        }
        // cos^α φ where a specular term is evaluated (0 elsewhere, unused).
        let mut lobe = [0.0f32; PACKET_SIZE];
        let with_lobe = valid & self.specular;
        if with_lobe != 0 {
            // reflect(l, n) = 2(l·n)n − l, then r·v.
            let twice = mul(_mm256_set1_ps(2.0), cos_theta);
            let r = axes(|k| sub(mul(twice, self.n[k]), dir[k]));
            let cos_phi = dot(r, self.v);
            let cos_phi_l = lanes(cos_phi);
            let below = bits(_mm256_cmp_ps::<_CMP_LT_OQ>(cos_phi, self.zero_below));
            let mut m = with_lobe & !below;
            while m != 0 {
                let i = m.trailing_zeros() as usize;
                m &= m - 1;
                let material = self.materials[i].expect("a lane in use");
                lobe[i] = crate::brdf::cos_pow(cos_phi_l[i], material.shininess);
            }
        }
        let lobe_v = load(&lobe);
        // The lanes whose specular term is added: ks ≠ 0 and cos^α φ ≠ 0.
        let spec = with_lobe & !bits(_mm256_cmp_ps::<_CMP_EQ_OQ>(lobe_v, zero));
        let spec_mask = lane_mask(spec);

        let term: [__m256; 3] = if classic {
            // kd·I_d·cos θ (+ 0), + ks·I_s·cos^α φ where there is one.
            axes(|k| {
                let lit = mul(mul(self.kd[k], i_d[k]), cos_theta);
                let with = add(lit, mul(mul(self.ks[k], i_s[k]), lobe_v));
                let without = add(lit, zero);
                _mm256_blendv_ps(without, with, spec_mask)
            })
        } else {
            // (kd/π [+ ks·(α+2)/(2π)·cos^α φ])·I·cos θ.
            axes(|k| {
                let with = add(
                    self.diffuse[k],
                    mul(self.ks[k], mul(self.normalisation, lobe_v)),
                );
                let brdf = _mm256_blendv_ps(self.diffuse[k], with, spec_mask);
                mul(mul(brdf, i_d[k]), cos_theta)
            })
        };
        // A term is kept where not all zero, and finite.
        let is_zero = |x| bits(_mm256_cmp_ps::<_CMP_EQ_OQ>(x, zero));
        let finite = |x| bits(_mm256_cmp_ps::<_CMP_LT_OQ>(abs(x), infinity));
        valid &= !(is_zero(term[0]) & is_zero(term[1]) & is_zero(term[2]));
        valid &= finite(term[0]) & finite(term[1]) & finite(term[2]);

        let (origin, tmax) = self.shadow_rays(dir, distance);
        Terms {
            lanes: valid,
            term,
            dir,
            origin,
            tmax,
        }
    }

    /// `world::shadow_ray` from each point toward `dir` over `distance`,
    /// leaving from the side of the geometric normal that faces `dir`: the
    /// origin `spawn_origin(p, p_error, ±ng)` and the `tmax` that ends the ray
    /// at the light.
    #[target_feature(enable = "avx2")]
    fn shadow_rays(&self, dir: [__m256; 3], distance: __m256) -> ([__m256; 3], __m256) {
        let (mul, add, sub) = (_mm256_mul_ps, _mm256_add_ps, _mm256_sub_ps);
        let zero = _mm256_setzero_ps();
        // facing(ng, dir): ng where ng·dir ≥ 0, else −ng (NaN: −ng).
        let toward = _mm256_cmp_ps::<_CMP_GE_OQ>(dot(self.ng, dir), zero);
        let n = axes(|k| _mm256_blendv_ps(neg(self.ng[k]), self.ng[k], toward));
        // spawn_origin: o = p + n·(|n|·p_error), each coordinate then moved
        // one ulp further along n.
        let d = dot(axes(|k| abs(n[k])), self.p_error);
        let origin: [__m256; 3] = axes(|k| {
            let o = add(self.p[k], mul(n[k], d));
            let up = _mm256_cmp_ps::<_CMP_GT_OQ>(n[k], zero);
            let down = _mm256_cmp_ps::<_CMP_LT_OQ>(n[k], zero);
            _mm256_blendv_ps(_mm256_blendv_ps(o, next_down(o), down), next_up(o), up)
        });
        // tmax = |p + dir·distance − origin| for a finite distance, else ∞.
        let end: [__m256; 3] = axes(|k| sub(add(self.p[k], mul(dir[k], distance)), origin[k]));
        let infinity = _mm256_set1_ps(f32::INFINITY);
        let finite = _mm256_cmp_ps::<_CMP_LT_OQ>(abs(distance), infinity);
        let tmax = _mm256_blendv_ps(infinity, _mm256_sqrt_ps(dot(end, end)), finite);
        (origin, tmax)
    }
}

impl Terms {
    /// The lanes whose shadow ray reaches its light: ray `i` of a packet of
    /// 8 is lane `i`'s, traced as one packet; a lane without a term gets a
    /// `tmax` of 0, which the traversal skips (an any-hit answer does not
    /// depend on which rays share the packet).
    #[target_feature(enable = "avx2")]
    fn unblocked(&self, world: &World) -> u32 {
        if self.lanes == 0 {
            return 0;
        }
        let tmax = _mm256_blendv_ps(_mm256_setzero_ps(), self.tmax, lane_mask(self.lanes));
        let [ox, oy, oz] = self.origin;
        let [dx, dy, dz] = self.dir;
        // The 7 coordinate rows transposed into one row a ray:
        // (ox, oy, oz, dx, dy, dz, tmax, unused).
        let per_ray = transpose([ox, oy, oz, dx, dy, dz, tmax, tmax]).map(lanes);
        let mut rays = [Ray::infinite(Vec3::ZERO, Vec3::Z); PACKET_SIZE];
        for (ray, c) in rays.iter_mut().zip(&per_ray) {
            *ray = Ray::new(
                Vec3::new(c[0], c[1], c[2]),
                Vec3::new(c[3], c[4], c[5]),
                c[6],
            );
        }
        unblocked_rays(world, &rays) & self.lanes
    }
}

/// The 8 × 8 transpose: lane `j` of row `i` goes to lane `i` of row `j`.
#[inline(always)]
fn transpose(r: [__m256; 8]) -> [__m256; 8] {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe {
        let (lo, hi) = (_mm256_unpacklo_ps, _mm256_unpackhi_ps);
        let t = [
            lo(r[0], r[1]),
            hi(r[0], r[1]),
            lo(r[2], r[3]),
            hi(r[2], r[3]),
            lo(r[4], r[5]),
            hi(r[4], r[5]),
            lo(r[6], r[7]),
            hi(r[6], r[7]),
        ];
        let u = [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xee>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xee>(t[1], t[3]),
            _mm256_shuffle_ps::<0x44>(t[4], t[6]),
            _mm256_shuffle_ps::<0xee>(t[4], t[6]),
            _mm256_shuffle_ps::<0x44>(t[5], t[7]),
            _mm256_shuffle_ps::<0xee>(t[5], t[7]),
        ];
        [
            _mm256_permute2f128_ps::<0x20>(u[0], u[4]),
            _mm256_permute2f128_ps::<0x20>(u[1], u[5]),
            _mm256_permute2f128_ps::<0x20>(u[2], u[6]),
            _mm256_permute2f128_ps::<0x20>(u[3], u[7]),
            _mm256_permute2f128_ps::<0x31>(u[0], u[4]),
            _mm256_permute2f128_ps::<0x31>(u[1], u[5]),
            _mm256_permute2f128_ps::<0x31>(u[2], u[6]),
            _mm256_permute2f128_ps::<0x31>(u[3], u[7]),
        ]
    }
}

impl Points<'_> {
    /// The lanes in use, one `ShadingPoint` each, for the scalar code.
    fn shading_points(&self) -> [Option<ShadingPoint<'_>>; PACKET_SIZE] {
        let [p, p_error, ng, n, v] =
            [self.p, self.p_error, self.ng, self.n, self.v].map(|x| x.map(lanes));
        let vector = |c: &[[f32; PACKET_SIZE]; 3], i: usize| Vec3::new(c[0][i], c[1][i], c[2][i]);
        std::array::from_fn(|i| {
            self.materials[i].map(|m| ShadingPoint {
                p: vector(&p, i),
                p_error: vector(&p_error, i),
                ng: vector(&ng, i),
                n: vector(&n, i),
                v: vector(&v, i),
                m,
            })
        })
    }
}

/// `[f(0), f(1), f(2)]`, one value per axis. Unlike `array::map`, which is
/// compiled without AVX2 and so calls an AVX2 closure out of line, this is
/// inlined into the AVX2 function that calls it, closure and all.
#[inline(always)]
pub(super) fn axes<T>(mut f: impl FnMut(usize) -> T) -> [T; 3] {
    [f(0), f(1), f(2)]
}

/// glam's `Vec3::dot`, lane by lane: (x·x' + y·y') + z·z'.
#[inline(always)]
pub(super) fn dot(a: [__m256; 3], b: [__m256; 3]) -> __m256 {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe {
        _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(a[0], b[0]), _mm256_mul_ps(a[1], b[1])),
            _mm256_mul_ps(a[2], b[2]),
        )
    }
}

/// `f32::next_up` lane by lane: the next float toward +∞ (NaN and +∞
/// unchanged, ±0 to the smallest subnormal).
#[inline(always)]
fn next_up(x: __m256) -> __m256 {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe { step(x, f32::INFINITY, 1, 1) }
}

/// `f32::next_down` lane by lane: the next float toward −∞ (NaN and −∞
/// unchanged, ±0 to minus the smallest subnormal).
#[inline(always)]
fn next_down(x: __m256) -> __m256 {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe { step(x, f32::NEG_INFINITY, -1, 0x8000_0001u32 as i32) }
}

/// One ulp from `x` in the direction `toward` (+1: up, −1: down) on the
/// number line, as `f32::next_up`/`next_down` do on the bits: away from 0
/// where x has the direction's sign, toward it otherwise; ±0 becomes
/// `from_zero`; NaN and the infinity `limit` stay.
#[inline(always)]
unsafe fn step(x: __m256, limit: f32, toward: i32, from_zero: i32) -> __m256 {
    unsafe {
        let bits = _mm256_castps_si256(x);
        let magnitude = _mm256_and_si256(bits, _mm256_set1_epi32(0x7fff_ffff));
        let positive = _mm256_cmpeq_epi32(bits, magnitude);
        let plus = _mm256_add_epi32(bits, _mm256_set1_epi32(toward));
        let minus = _mm256_sub_epi32(bits, _mm256_set1_epi32(toward));
        // Up: a positive x grows its bits, a negative one shrinks them; down
        // the other way round.
        let moved = _mm256_blendv_epi8(minus, plus, positive);
        let zero = _mm256_cmpeq_epi32(magnitude, _mm256_setzero_si256());
        let moved = _mm256_blendv_epi8(moved, _mm256_set1_epi32(from_zero), zero);
        let stays = _mm256_castps_si256(_mm256_or_ps(
            _mm256_cmp_ps::<_CMP_UNORD_Q>(x, x),
            _mm256_cmp_ps::<_CMP_EQ_OQ>(x, _mm256_set1_ps(limit)),
        ));
        _mm256_castsi256_ps(_mm256_blendv_epi8(moved, bits, stays))
    }
}

/// −x as glam's `Neg` computes it: the sign bit flipped.
#[inline(always)]
fn neg(x: __m256) -> __m256 {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe { _mm256_xor_ps(x, _mm256_set1_ps(-0.0)) }
}

#[inline(always)]
pub(super) fn abs(x: __m256) -> __m256 {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), x) }
}

#[inline(always)]
pub(super) fn load(a: &[f32; PACKET_SIZE]) -> __m256 {
    // SAFETY: an unaligned load of 8 floats from an array of 8; only
    // inlined into the AVX2 functions above.
    unsafe { _mm256_loadu_ps(a.as_ptr()) }
}

#[inline(always)]
pub(super) fn load_u32(a: &[u32; PACKET_SIZE]) -> __m256i {
    // SAFETY: an unaligned load of 8 u32 from an array of 8; only inlined
    // into the AVX2 functions above.
    unsafe { _mm256_loadu_si256(a.as_ptr().cast()) }
}

#[inline(always)]
pub(super) fn lanes(x: __m256) -> [f32; PACKET_SIZE] {
    // SAFETY: same size, any bits are valid floats.
    unsafe { std::mem::transmute::<__m256, [f32; PACKET_SIZE]>(x) }
}

/// An all-ones lane for each bit of `m`.
#[inline(always)]
pub(super) fn lane_mask(m: u32) -> __m256 {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe {
        let bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
        let set = _mm256_and_si256(_mm256_set1_epi32(m as i32), bit);
        _mm256_castsi256_ps(_mm256_cmpeq_epi32(set, bit))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersect::tests::Rng;
    use crate::scene::{Light, Material};
    use crate::world::SurfacePoint;

    /// The token of the tests that need AVX2: each is ignored where the
    /// build machine lacks it (`build.rs`), and fails, never passes, where
    /// a test binary built on one that has it runs on one that does not.
    fn avx2() -> crate::cpu::Avx2 {
        crate::cpu::Avx2::detect()
            .expect("the build machine has AVX2, this one must too (build.rs)")
    }

    #[test]
    #[cfg_attr(not(host_avx2), ignore = "needs a CPU with AVX2")]
    fn transpose_moves_lane_j_of_row_i_to_lane_i_of_row_j() {
        avx2();
        let rows: [[f32; PACKET_SIZE]; 8] =
            std::array::from_fn(|i| std::array::from_fn(|j| (10 * i + j) as f32));
        // SAFETY: AVX2 was detected.
        let out = unsafe { transpose_rows(rows) };
        for (j, row) in out.iter().enumerate() {
            assert_eq!(
                *row,
                std::array::from_fn(|i| (10 * i + j) as f32),
                "row {j}"
            );
        }
    }

    #[target_feature(enable = "avx2")]
    fn transpose_rows(rows: [[f32; PACKET_SIZE]; 8]) -> [[f32; PACKET_SIZE]; 8] {
        transpose(rows.each_ref().map(load)).map(lanes)
    }

    /// A packet's lanes as the test draws them: surface point, material, n, v.
    type Lane<'a> = Option<(SurfacePoint, &'a SurfaceMaterial, Vec3, Vec3)>;

    /// The `Points` of `lanes` (lane i's material is `materials[i]`), built
    /// as the renderer builds them: from surface points whose shading normal
    /// is the lane's n, and camera rays along −v.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    unsafe fn points<'a>(
        lanes: &[Lane; PACKET_SIZE],
        materials: &'a [SurfaceMaterial],
    ) -> Points<'a> {
        let mut c = [[[0.0f32; PACKET_SIZE]; 3]; 5];
        let mut used = 0;
        for (i, lane) in lanes.iter().enumerate() {
            let Some((sp, _, n, v)) = lane else { continue };
            used |= 1 << i;
            for (column, x) in c.iter_mut().zip([sp.p, sp.ng, *n, sp.p_error, -*v]) {
                (column[0][i], column[1][i], column[2][i]) = (x.x, x.y, x.z);
            }
        }
        let three = |c: &[[f32; PACKET_SIZE]; 3]| [load(&c[0]), load(&c[1]), load(&c[2])];
        let surface = SurfacePoints {
            p: three(&c[0]),
            ng: three(&c[1]),
            ns: three(&c[2]),
            p_error: three(&c[3]),
            material: std::array::from_fn(|i| i as u32),
            lanes: used,
        };
        // SAFETY: the caller guarantees AVX2.
        unsafe { Points::new(&surface, three(&c[4]), materials) }
    }

    fn unit(rng: &mut Rng) -> Vec3 {
        rng.unit().as_vec3()
    }

    fn colour(rng: &mut Rng) -> Rgb {
        // Zero channels now and then.
        Vec3::new(rng.f64() as f32, rng.f64() as f32, rng.f64() as f32)
            * if rng.u64().is_multiple_of(5) {
                0.0
            } else {
                1.0
            }
    }

    fn material(rng: &mut Rng) -> SurfaceMaterial {
        let shininess = [0.0, 1.0, 10.0, 90.0, 250.0, 1e4][(rng.u64() % 6) as usize];
        SurfaceMaterial::new(&Material {
            name: "m".into(),
            ka: colour(rng),
            kd: colour(rng),
            ks: colour(rng),
            shininess,
            emission: Rgb::ZERO,
        })
    }

    fn light(rng: &mut Rng) -> Light {
        let position = unit(rng) * rng.range(0.01, 3.0) as f32;
        let attenuation = [
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            [0.5, 0.3, 0.2],
            [0.0, 1.0, 0.0],
        ][(rng.u64() % 4) as usize];
        let (diffuse, specular) = if rng.u64().is_multiple_of(2) {
            (Some(colour(rng) * 4.0), Some(colour(rng) * 4.0))
        } else {
            (None, None)
        };
        let intensity = colour(rng) * 10.0;
        match rng.u64() % 4 {
            0 | 1 => Light::Point {
                position,
                intensity,
                attenuation,
                diffuse,
                specular,
            },
            2 => Light::Spot {
                position,
                direction: unit(rng),
                intensity,
                attenuation,
                cutoff: rng.range(5.0, 90.0) as f32,
                exponent: [0.0, 10.0, 50.0][(rng.u64() % 3) as usize],
                beam_width: (rng.u64().is_multiple_of(2)).then_some(3.0),
                diffuse,
                specular,
            },
            _ => Light::Directional {
                direction: unit(rng),
                irradiance: intensity,
                diffuse,
                specular,
            },
        }
    }

    /// Every lane's term and shadow ray (direction, origin, tmax) are the
    /// scalar `delta_light_term`'s and `world::shadow_ray`'s, bit for bit,
    /// and a lane has a term exactly where
    /// the scalar one gives `Some`: random points, normals, eyes, materials
    /// and lights of every kind, both readings, lanes left empty.
    #[test]
    #[cfg_attr(not(host_avx2), ignore = "needs a CPU with AVX2")]
    fn the_packet_terms_are_the_scalar_terms_bit_for_bit() {
        avx2();
        let mut rng = Rng(99);
        let (mut with_term, mut without) = (0, 0);
        for round in 0..4000 {
            let materials: Vec<SurfaceMaterial> =
                (0..PACKET_SIZE).map(|_| material(&mut rng)).collect();
            let mut lanes: [Lane; PACKET_SIZE] = [None; PACKET_SIZE];
            for (i, lane) in lanes.iter_mut().enumerate() {
                if rng.u64().is_multiple_of(6) {
                    continue;
                }
                let p = unit(&mut rng) * rng.range(0.0, 2.0) as f32;
                let v = unit(&mut rng);
                let n = crate::geometry::facing(unit(&mut rng), v);
                // The geometric normal near the shading one, either side.
                let ng = (n + unit(&mut rng) * 0.3).normalize();
                let ng = if rng.u64().is_multiple_of(3) { -ng } else { ng };
                let sp = SurfacePoint {
                    p,
                    ng,
                    ns: n,
                    material: 0,
                    prim: crate::world::PrimRef::Sphere(0),
                    b1: 0.0,
                    b2: 0.0,
                    p_error: p.abs() * 1e-6 * rng.range(0.0, 4.0) as f32,
                };
                // Now and then exact points (no error) on a coordinate plane
                // and axis-aligned normals: the offset steps from ±0, or not
                // at all along an axis the normal lacks.
                let mut sp = sp;
                if rng.u64().is_multiple_of(4) {
                    let k = (rng.u64() % 3) as usize;
                    sp.p[k] = if rng.u64().is_multiple_of(2) {
                        0.0
                    } else {
                        -0.0
                    };
                    sp.p_error = Vec3::ZERO;
                    if rng.u64().is_multiple_of(2) {
                        sp.ng = Vec3::ZERO;
                        sp.ng[k] = if rng.u64().is_multiple_of(2) {
                            1.0
                        } else {
                            -1.0
                        };
                    }
                }
                *lane = Some((sp, &materials[i], n, v));
            }
            let light = DeltaLight::new(&light(&mut rng)).unwrap();
            let classic = round % 2 == 0;
            // SAFETY: the CPU has AVX2 (checked above).
            let terms = unsafe { points(&lanes, &materials).delta_terms(classic, &light) };
            let vectors = |x: [__m256; 3]| {
                let l = x.map(super::lanes);
                std::array::from_fn::<Vec3, PACKET_SIZE, _>(|i| {
                    Vec3::new(l[0][i], l[1][i], l[2][i])
                })
            };
            let (packet_term, dir, origin) = (
                vectors(terms.term),
                vectors(terms.dir),
                vectors(terms.origin),
            );
            let tmax = super::lanes(terms.tmax);
            for (i, lane) in lanes.iter().enumerate() {
                let scalar = lane.and_then(|(sp, m, n, v)| {
                    let (term, ls) =
                        super::super::delta_light_term(classic, m, &light, sp.p, n, v)?;
                    let side = crate::world::SpawnSide::TowardRay;
                    let ray = crate::world::shadow_ray(
                        sp.p,
                        sp.p_error,
                        sp.ng,
                        side,
                        ls.dir,
                        ls.distance,
                    );
                    Some((term, ray))
                });
                match scalar {
                    Some((term, ray)) => {
                        with_term += 1;
                        assert!(terms.lanes & (1 << i) != 0, "lane {i} lost its term {term}");
                        let bits = |v: Vec3| v.to_array().map(f32::to_bits);
                        assert_eq!(bits(packet_term[i]), bits(term), "term, lane {i}");
                        assert_eq!(bits(dir[i]), bits(ray.dir), "direction, lane {i}");
                        assert_eq!(bits(origin[i]), bits(ray.origin), "origin, lane {i}");
                        assert_eq!(tmax[i].to_bits(), ray.tmax.to_bits(), "tmax, lane {i}");
                    }
                    None => {
                        without += 1;
                        assert!(
                            terms.lanes & (1 << i) == 0,
                            "lane {i} has a term the scalar lacks"
                        );
                    }
                }
            }
        }
        // Both outcomes are common, so both were tested.
        assert!(with_term > 5000 && without > 5000, "{with_term} {without}");
    }
}
