//! `World::surface_point` for the camera-ray hits of a packet at once
//! (AVX2), one hit a lane: the triangle's point from its barycentrics, its
//! face normal, the interpolated shading normal and the bound on the point's
//! rounding error (MODEL.md, "Shading across a triangle").
//!
//! Each lane must be `World::surface_point` bit for bit, so every formula
//! here is that function's (and `float_error::barycentric_error`'s), the same
//! `f32` operations in the same order, no fused multiply-adds; `tests`
//! checks it on every hit of a real scene. What the packet saves is the
//! per-hit arithmetic: one instruction stream for 8 hits. The corners and
//! vertex normals are gathered lane by lane, and the face normals read from
//! the world's table, as the scalar function reads them. A sphere or a disk (rare in a
//! packet, and whose point depends on t) takes the scalar function.

use std::arch::x86_64::*;

use super::packet::{abs, axes, dot, lane_mask, load, load_u32};
use crate::bvh::PACKET_SIZE;
use crate::float_error::gamma;
use crate::geometry::TriangleMesh;
use crate::intersect::{Hit, Ray};
use crate::world::{PrimRef, World};
use glam::Vec3;

/// One coordinate of a vector, lane by lane.
type Column = [f32; PACKET_SIZE];

/// The surface points of a packet's hits, one lane each (unused lanes hold
/// meaningless values): `World::surface_point`'s `p`, `ng`, `ns`, `p_error`
/// and `material`.
pub(super) struct SurfacePoints {
    pub(super) p: [__m256; 3],
    /// Unit geometric normal (its side is the front).
    pub(super) ng: [__m256; 3],
    /// Unit shading normal, not flipped.
    pub(super) ns: [__m256; 3],
    /// The bound on the rounding error of each coordinate of `p`.
    pub(super) p_error: [__m256; 3],
    pub(super) material: [u32; PACKET_SIZE],
    /// The lanes with a hit.
    pub(super) lanes: u32,
}

/// What the lanes bring before the arithmetic: the corners and vertex
/// normals of the triangles hit, their barycentrics, and the scalar surface
/// points of the other primitives.
struct Gathered {
    /// Coordinate c of corner k at `corners[k][c]`.
    corners: [[__m256; 3]; 3],
    /// The corners' vertex normals, likewise (lanes in `interpolated`).
    normals: [[__m256; 3]; 3],
    /// The triangles' unit face normals (`World::face_normal_of`).
    ng: [Column; 3],
    b1: Column,
    b2: Column,
    /// `p`, `ng`, `ns` and `p_error` of the lanes that are not triangles.
    /// (`None` where every lane with a hit is a triangle: nothing to blend.)
    others: Option<[[Column; 3]; 4]>,
    material: [u32; PACKET_SIZE],
    lanes: u32,
    triangles: u32,
    /// The triangles of meshes with vertex normals.
    interpolated: u32,
}

/// Lane `i` of `column` set to `v`.
#[inline(always)]
fn set(column: &mut [Column; 3], i: usize, v: Vec3) {
    column[0][i] = v.x;
    column[1][i] = v.y;
    column[2][i] = v.z;
}

impl Gathered {
    /// Reads what each hit needs from the world (`hits[i]` of `rays[i]`):
    /// the triangles' corners and normals with one masked gather per
    /// coordinate for all the lanes that hit the same mesh.
    #[target_feature(enable = "avx2")]
    fn new(world: &World, rays: &[Ray], hits: &[Option<Hit>]) -> Gathered {
        let zero = _mm256_setzero_ps();
        let mut g = Gathered {
            corners: [[zero; 3]; 3],
            normals: [[zero; 3]; 3],
            ng: [[0.0; PACKET_SIZE]; 3],
            b1: [0.0; PACKET_SIZE],
            b2: [0.0; PACKET_SIZE],
            others: None,
            material: [0; PACKET_SIZE],
            lanes: 0,
            triangles: 0,
            interpolated: 0,
        };
        let mut mesh_of = [0u32; PACKET_SIZE];
        let mut tri_of = [0u32; PACKET_SIZE];
        for (i, hit) in hits.iter().enumerate() {
            let Some(hit) = hit else { continue };
            g.lanes |= 1 << i;
            if let PrimRef::Triangle { mesh, tri } = world.prims()[hit.prim as usize] {
                g.triangles |= 1 << i;
                (mesh_of[i], tri_of[i]) = (mesh, tri);
                (g.b1[i], g.b2[i]) = (hit.b1, hit.b2);
                set(&mut g.ng, i, world.face_normal_of(hit.prim));
            }
        }
        let mesh_ids = load_u32(&mesh_of);
        let tris = load_u32(&tri_of);
        let mut todo = g.triangles;
        while todo != 0 {
            let mesh = mesh_of[todo.trailing_zeros() as usize];
            let same = _mm256_cmpeq_epi32(mesh_ids, _mm256_set1_epi32(mesh as i32));
            let lanes = todo & _mm256_movemask_ps(_mm256_castsi256_ps(same)) as u32;
            todo &= !lanes;
            let mesh = &world.meshes()[mesh as usize];
            g.material = blend_u32(g.material, mesh.material, lanes);
            if !g.gather_triangles(mesh, lanes, tris) {
                // Indices out of range: the scalar function (which panics).
                g.triangles &= !lanes;
            }
        }
        // Spheres, disks (and what could not be gathered): one at a time.
        let mut m = g.lanes & !g.triangles;
        while m != 0 {
            let i = m.trailing_zeros() as usize;
            m &= m - 1;
            let sp = world.surface_point(&rays[i], hits[i].as_ref().expect("a lane with a hit"));
            g.material[i] = sp.material;
            let others = g.others.get_or_insert([[[0.0; PACKET_SIZE]; 3]; 4]);
            for (column, v) in others.iter_mut().zip([sp.p, sp.ng, sp.ns, sp.p_error]) {
                set(column, i, v);
            }
        }
        g
    }

    /// Gathers the corners (and vertex normals) of triangles `tris` of
    /// `mesh` into `lanes`; false, with nothing gathered, where an index
    /// would be out of range (the arrays are read only within their bounds).
    #[target_feature(enable = "avx2")]
    fn gather_triangles(&mut self, mesh: &TriangleMesh, lanes: u32, tris: __m256i) -> bool {
        // Every index times 3 (plus 2) must fit in an i32 lane.
        let limit = (i32::MAX / 3) as usize;
        let normals = mesh.normals.as_deref();
        let vertex_count = mesh
            .positions
            .len()
            .min(normals.map_or(usize::MAX, <[Vec3]>::len));
        if mesh.indices.len() > limit || vertex_count > limit {
            return false;
        }
        let mask = _mm256_castps_si256(lane_mask(lanes));
        if !in_range(tris, mesh.indices.len(), mask) {
            return false;
        }
        // SAFETY: every lane in `mask` reads `indices[tri]` (three u32 in a
        // row, `[u32; 3]`), tri < indices.len(); the other lanes read nothing.
        let vertices: [__m256i; 3] = axes(|k| unsafe {
            let offset = _mm256_add_epi32(times_3(tris), _mm256_set1_epi32(k as i32));
            let base = mesh.indices.as_ptr().cast::<i32>();
            _mm256_mask_i32gather_epi32::<4>(_mm256_setzero_si256(), base, offset, mask)
        });
        if !vertices.iter().all(|&v| in_range(v, vertex_count, mask)) {
            return false;
        }
        let gather = |columns: &mut [[__m256; 3]; 3], from: &[Vec3]| {
            for (corner, &v) in columns.iter_mut().zip(&vertices) {
                for (c, column) in corner.iter_mut().enumerate() {
                    let offset = _mm256_add_epi32(times_3(v), _mm256_set1_epi32(c as i32));
                    // SAFETY: every lane in `mask` reads coordinate c of
                    // `from[v]` (`Vec3` is three f32, `repr(C)`), with
                    // v < vertex_count ≤ from.len(); the others keep theirs.
                    *column = unsafe {
                        _mm256_mask_i32gather_ps::<4>(
                            *column,
                            from.as_ptr().cast::<f32>(),
                            offset,
                            _mm256_castsi256_ps(mask),
                        )
                    };
                }
            }
        };
        gather(&mut self.corners, &mesh.positions);
        if let Some(normals) = normals {
            gather(&mut self.normals, normals);
            self.interpolated |= lanes;
        }
        true
    }
}

/// 3·x, lane by lane.
#[inline(always)]
fn times_3(x: __m256i) -> __m256i {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe { _mm256_add_epi32(_mm256_add_epi32(x, x), x) }
}

/// Whether 0 ≤ x < len in every lane of `mask` (len ≤ i32::MAX).
#[inline(always)]
fn in_range(x: __m256i, len: usize, mask: __m256i) -> bool {
    // SAFETY: only inlined into the AVX2 functions above.
    unsafe {
        let below = _mm256_cmpgt_epi32(_mm256_set1_epi32(len as i32), x);
        let non_negative = _mm256_cmpgt_epi32(x, _mm256_set1_epi32(-1));
        let ok = _mm256_and_si256(below, non_negative);
        // Lanes in the mask but not ok.
        _mm256_testc_si256(ok, mask) != 0
    }
}

/// `a` with `value` in `lanes`.
#[inline(always)]
fn blend_u32(mut a: [u32; PACKET_SIZE], value: u32, lanes: u32) -> [u32; PACKET_SIZE] {
    for (i, x) in a.iter_mut().enumerate() {
        if lanes & (1 << i) != 0 {
            *x = value;
        }
    }
    a
}

impl SurfacePoints {
    /// `World::surface_point(&rays[i], hits[i])` in lane i, for the lanes
    /// with a hit.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn new(world: &World, rays: &[Ray], hits: &[Option<Hit>]) -> SurfacePoints {
        let (mul, add, sub) = (_mm256_mul_ps, _mm256_add_ps, _mm256_sub_ps);
        let g = Gathered::new(world, rays, hits);
        let three = |c: &[Column; 3]| [load(&c[0]), load(&c[1]), load(&c[2])];
        let [a, b, c] = g.corners;
        let (b1, b2) = (load(&g.b1), load(&g.b2));
        // b0 = 1 − b1 − b2, and a·b0 + b·b1 + c·b2 for p and the normal.
        let b0 = sub(sub(_mm256_set1_ps(1.0), b1), b2);
        let weigh = |a: [__m256; 3], b: [__m256; 3], c: [__m256; 3]| {
            axes(|k| add(add(mul(a[k], b0), mul(b[k], b1)), mul(c[k], b2)))
        };
        let p = weigh(a, b, c);
        let ng = three(&g.ng);
        let ns = shading_normal(weigh, g.normals, ng, g.interpolated);
        // float_error::barycentric_error: γ₇·(|a|·|b0| + |b|·|b1| + |c|·|b2|).
        let gamma7 = _mm256_set1_ps(gamma(7));
        let (b0, b1, b2) = (abs(b0), abs(b1), abs(b2));
        let p_error = axes(|k| {
            let sum = add(
                add(mul(abs(a[k]), b0), mul(abs(b[k]), b1)),
                mul(abs(c[k]), b2),
            );
            mul(gamma7, sum)
        });
        // The other primitives' lanes take their scalar surface points.
        let [p, ng, ns, p_error] = match &g.others {
            None => [p, ng, ns, p_error],
            Some(others) => {
                let triangle = lane_mask(g.triangles);
                [(p, 0), (ng, 1), (ns, 2), (p_error, 3)].map(|(v, o)| {
                    let other = three(&others[o]);
                    axes(|k| _mm256_blendv_ps(other[k], v[k], triangle))
                })
            }
        };
        SurfacePoints {
            p,
            ng,
            ns,
            p_error,
            material: g.material,
            lanes: g.lanes,
        }
    }
}

/// `World::surface_point`'s shading normal: the vertex normals weighed by
/// the barycentrics (`weigh`) and divided by their length where that is
/// positive and finite, else `ng`; `ng` also where the mesh has no vertex
/// normals (lanes not in `interpolated`).
#[target_feature(enable = "avx2")]
fn shading_normal(
    weigh: impl Fn([__m256; 3], [__m256; 3], [__m256; 3]) -> [__m256; 3],
    [na, nb, nc]: [[__m256; 3]; 3],
    ng: [__m256; 3],
    interpolated: u32,
) -> [__m256; 3] {
    let n = weigh(na, nb, nc);
    let length = _mm256_sqrt_ps(dot(n, n));
    let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(length, _mm256_setzero_ps());
    let finite = _mm256_cmp_ps::<_CMP_LT_OQ>(length, _mm256_set1_ps(f32::INFINITY));
    let usable = _mm256_and_ps(_mm256_and_ps(positive, finite), lane_mask(interpolated));
    axes(|k| _mm256_blendv_ps(ng[k], _mm256_div_ps(n[k], length), usable))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersect::tests::Rng;
    use crate::scene::parse_scene;
    use std::path::Path;

    /// Every lane of every packet of camera-like rays through a scene of
    /// flat (rectangle, cube) and smooth (tessellated sphere) meshes, an
    /// analytic sphere and a disk is `World::surface_point` bit for bit,
    /// with lanes missed or left out now and then.
    #[test]
    #[cfg_attr(not(host_avx2), ignore = "needs a CPU with AVX2")]
    fn the_packet_surface_points_are_the_scalar_ones_bit_for_bit() {
        crate::cpu::Avx2::detect()
            .expect("the build machine has AVX2, this one must too (build.rs)");
        let scene = parse_scene(
            r#"
            [camera]
            eye = [0, 0, 6]
            target = [0, 0, 0]
            [[objects]]
            shape = "rectangle"
            transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
            [[objects]]
            shape = "sphere"
            tessellate = [12, 24]
            transform = { translate = [-1.2, 0, 0] }
            [[objects]]
            shape = "sphere"
            transform = { scale = 0.5, translate = [1.2, 0.3, 0] }
            [[objects]]
            shape = "cube"
            transform = { scale = 0.3, translate = [0.3, -0.7, 1] }
            [[objects]]
            shape = "disk"
            transform = { scale = 0.4, translate = [0, 1.2, -1] }
            "#,
            Path::new("test.toml"),
        )
        .expect("scene parses");
        let world = World::build(&scene).expect("scene builds");
        let mut rng = Rng(7);
        let (mut triangles, mut others) = (0, 0);
        for _ in 0..4000 {
            let eye = Vec3::new(0.0, 0.0, 6.0);
            let rays: Vec<Ray> = (0..PACKET_SIZE)
                .map(|_| {
                    let target = Vec3::new(
                        rng.range(-2.5, 2.5) as f32,
                        rng.range(-1.5, 1.5) as f32,
                        rng.range(-1.0, 1.0) as f32,
                    );
                    Ray::infinite(eye, (target - eye).normalize())
                })
                .collect();
            let n = 1 + (rng.u64() % PACKET_SIZE as u64) as usize;
            let mut hits = [None; PACKET_SIZE];
            world.bvh().closest_hits(&rays[..n], &mut hits[..n]);
            // SAFETY: the CPU has AVX2 (checked above).
            let points = unsafe { SurfacePoints::new(&world, &rays[..n], &hits[..n]) };
            let lanes = |x: [__m256; 3]| x.map(super::super::packet::lanes);
            let (p, ng, ns, e) = (
                lanes(points.p),
                lanes(points.ng),
                lanes(points.ns),
                lanes(points.p_error),
            );
            for (i, hit) in hits[..n].iter().enumerate() {
                let Some(hit) = hit else {
                    assert_eq!(points.lanes & (1 << i), 0, "lane {i} has no hit");
                    continue;
                };
                assert_ne!(points.lanes & (1 << i), 0, "lane {i} has a hit");
                let sp = world.surface_point(&rays[i], hit);
                match sp.prim {
                    PrimRef::Triangle { .. } => triangles += 1,
                    _ => others += 1,
                }
                let bits = |v: Vec3| v.to_array().map(f32::to_bits);
                let lane = |c: [Column; 3]| Vec3::new(c[0][i], c[1][i], c[2][i]);
                assert_eq!(bits(lane(p)), bits(sp.p), "p, lane {i}, {sp:?}");
                assert_eq!(bits(lane(ng)), bits(sp.ng), "ng, lane {i}, {sp:?}");
                assert_eq!(bits(lane(ns)), bits(sp.ns), "ns, lane {i}, {sp:?}");
                assert_eq!(bits(lane(e)), bits(sp.p_error), "p_error, lane {i}, {sp:?}");
                assert_eq!(points.material[i], sp.material, "material, lane {i}");
            }
        }
        assert!(triangles > 5000 && others > 1000, "{triangles} {others}");
    }
}
