//! Mitsuba 3's canonical shapes as world-space triangle meshes: `rectangle`
//! (the square [-1, 1]² at z = 0, normal +z), `cube` ([-1, 1]³) and a
//! tessellated (UV) sphere for flat and Gouraud shading.
//!
//! Front side. For every mesh the geometric normal
//! `ng = normalize((p1 − p0) × (p2 − p0))` is the front (MODEL.md: area lights
//! emit from the front). The local winding is chosen so that `ng` is the local
//! outward normal (+z for the rectangle). A linear map M turns the cross
//! product of two edges into `det(M)·M⁻ᵀ(e1 × e2)`, so when `to_world` flips
//! orientation (det < 0, a mirror) the triangles are re-wound (two corners
//! swapped): the world `ng` then always equals the normal transformed by the
//! inverse transpose, which is what Mitsuba computes for its rectangle
//! (`normalize(to_world * Normal3f(0, 0, 1))`) and for mesh vertex normals. A
//! mirrored cube or sphere therefore still has its front outside.
//!
//! `to_world` must be an invertible affine map (the scene loader checks this);
//! a singular one gives zero-area triangles (and, for the sphere, zero
//! normals) but never a panic.

use crate::geometry::TriangleMesh;
use glam::{Mat3, Mat4, Vec3};

/// Whether `to_world` reverses orientation (det of its linear part < 0).
pub(crate) fn flips(to_world: &Mat4) -> bool {
    Mat3::from_mat4(*to_world).determinant() < 0.0
}

/// Swaps the last two corners of every triangle when `flip` is set.
fn wind(indices: &mut [[u32; 3]], flip: bool) {
    if flip {
        for t in indices {
            t.swap(1, 2);
        }
    }
}

/// Mitsuba 3's `rectangle`: the square [-1, 1]² in the local plane z = 0, normal
/// +z, mapped by `to_world`. 4 vertices, 2 triangles, face normals
/// (`normals: None`); the geometric normal of both triangles is the
/// inverse-transpose image of +z, also when `to_world` is a mirror. Its area is
/// 4·|to_world·x̂ × to_world·ŷ|.
pub fn rectangle(to_world: Mat4, material: u32, name: &str) -> TriangleMesh {
    let local = [
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(1.0, 1.0, 0.0),
        Vec3::new(-1.0, 1.0, 0.0),
    ];
    let mut indices = vec![[0, 1, 2], [0, 2, 3]];
    wind(&mut indices, flips(&to_world));
    TriangleMesh {
        name: name.to_string(),
        positions: local
            .iter()
            .map(|&p| to_world.transform_point3(p))
            .collect(),
        normals: None,
        indices,
        material,
    }
}

/// Mitsuba 3's `cube`: [-1, 1]³ mapped by `to_world`, with Mitsuba's layout
/// (`src/shapes/cube.cpp`): 24 vertices (4 per face, faces in the order −y, +y,
/// +x, +z, −x, −z), 12 triangles, face normals (`normals: None`), every
/// geometric normal pointing out of the cube (also under a mirror).
pub fn cube(to_world: Mat4, material: u32, name: &str) -> TriangleMesh {
    #[rustfmt::skip]
    const V: [[f32; 3]; 24] = [
        [ 1.0, -1.0, -1.0], [ 1.0, -1.0,  1.0], [-1.0, -1.0,  1.0], [-1.0, -1.0, -1.0],
        [ 1.0,  1.0, -1.0], [-1.0,  1.0, -1.0], [-1.0,  1.0,  1.0], [ 1.0,  1.0,  1.0],
        [ 1.0, -1.0, -1.0], [ 1.0,  1.0, -1.0], [ 1.0,  1.0,  1.0], [ 1.0, -1.0,  1.0],
        [ 1.0, -1.0,  1.0], [ 1.0,  1.0,  1.0], [-1.0,  1.0,  1.0], [-1.0, -1.0,  1.0],
        [-1.0, -1.0,  1.0], [-1.0,  1.0,  1.0], [-1.0,  1.0, -1.0], [-1.0, -1.0, -1.0],
        [ 1.0,  1.0, -1.0], [ 1.0, -1.0, -1.0], [-1.0, -1.0, -1.0], [-1.0,  1.0, -1.0],
    ];
    #[rustfmt::skip]
    let mut indices = vec![
        [0, 1, 2], [3, 0, 2], [4, 5, 6], [7, 4, 6],
        [8, 9, 10], [11, 8, 10], [12, 13, 14], [15, 12, 14],
        [16, 17, 18], [19, 16, 18], [20, 21, 22], [23, 20, 22],
    ];
    wind(&mut indices, flips(&to_world));
    TriangleMesh {
        name: name.to_string(),
        positions: V
            .iter()
            .map(|&p| to_world.transform_point3(Vec3::from_array(p)))
            .collect(),
        normals: None,
        indices,
        material,
    }
}

/// A UV sphere: the sphere of `center` and `radius` in the local frame (as
/// Mitsuba's `sphere`, whose world map is `to_world · translate(center) ·
/// scale(radius)`), poles on the local z axis, `rings` latitude bands (≥ 2)
/// and `segments` longitude slices (≥ 3); smaller values are raised to these
/// minima.
///
/// Layout: vertex 0 is the north pole (local +z), then `rings − 1` rings of
/// `segments` vertices each, from north to south, starting at longitude 0
/// (local +x) and turning towards +y; the last vertex is the south pole. That
/// is `2 + (rings − 1)·segments` vertices and `2·segments·(rings − 1)`
/// triangles: fans at the poles (no degenerate triangles), two triangles per
/// quad between rings. Shading normals are the exact sphere normals at the
/// vertices (through the inverse transpose, renormalised); the winding puts
/// the front outside.
pub fn tessellated_sphere(
    center: Vec3,
    radius: f32,
    rings: u32,
    segments: u32,
    to_world: Mat4,
    material: u32,
    name: &str,
) -> TriangleMesh {
    let rings = rings.max(2);
    let segments = segments.max(3);
    let object = to_world * Mat4::from_translation(center) * Mat4::from_scale(Vec3::splat(radius));
    let normal_matrix = Mat3::from_mat4(object).inverse().transpose();

    let n_vertices = 2 + (rings as usize - 1) * segments as usize;
    let mut dirs = Vec::with_capacity(n_vertices);
    dirs.push(Vec3::Z);
    for i in 1..rings {
        let theta = std::f64::consts::PI * f64::from(i) / f64::from(rings);
        let (st, ct) = theta.sin_cos();
        for j in 0..segments {
            let phi = std::f64::consts::TAU * f64::from(j) / f64::from(segments);
            let (sp, cp) = phi.sin_cos();
            dirs.push(Vec3::new((st * cp) as f32, (st * sp) as f32, ct as f32));
        }
    }
    dirs.push(-Vec3::Z);

    let positions = dirs.iter().map(|&d| object.transform_point3(d)).collect();
    let normals = dirs
        .iter()
        .map(|&d| (normal_matrix * d).normalize_or_zero())
        .collect();

    let ring = |i: u32, j: u32| 1 + (i - 1) * segments + j % segments;
    let south = n_vertices as u32 - 1;
    let mut indices = Vec::with_capacity(2 * segments as usize * (rings as usize - 1));
    for j in 0..segments {
        indices.push([0, ring(1, j), ring(1, j + 1)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segments {
            let (a0, a1) = (ring(i, j), ring(i, j + 1));
            let (b0, b1) = (ring(i + 1, j), ring(i + 1, j + 1));
            indices.push([a0, b0, b1]);
            indices.push([a0, b1, a1]);
        }
    }
    for j in 0..segments {
        indices.push([south, ring(rings - 1, j + 1), ring(rings - 1, j)]);
    }
    wind(&mut indices, flips(&object));

    TriangleMesh {
        name: name.to_string(),
        positions,
        normals: Some(normals),
        indices,
        material,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;

    fn face_normal(m: &TriangleMesh, t: usize) -> Vec3 {
        let [a, b, c] = m.corners(t);
        (b - a).cross(c - a)
    }

    fn area(m: &TriangleMesh) -> f64 {
        (0..m.indices.len())
            .map(|t| 0.5 * f64::from(face_normal(m, t).length()))
            .sum()
    }

    fn some_transforms() -> Vec<Mat4> {
        vec![
            Mat4::IDENTITY,
            Mat4::from_scale_rotation_translation(
                Vec3::new(0.3, 0.6, 0.3),
                Quat::from_axis_angle(Vec3::Y, 18f32.to_radians()),
                Vec3::new(-0.33, -0.4, -0.28),
            ),
            // Mirror (det < 0) with a rotation and translation.
            Mat4::from_translation(Vec3::new(1.0, 2.0, 3.0))
                * Mat4::from_quat(Quat::from_axis_angle(
                    Vec3::new(1.0, 1.0, 0.0).normalize(),
                    0.7,
                ))
                * Mat4::from_scale(Vec3::new(-2.0, 1.0, 0.5)),
            // Shear.
            Mat4::from_cols_array_2d(&[
                [1.0, 0.0, 0.0, 0.0],
                [0.5, 1.0, 0.0, 0.0],
                [0.2, -0.3, 1.5, 0.0],
                [0.0, 0.0, 1.0, 1.0],
            ]),
            // Scene-file floor: rotate the square into y = -1, normal +y.
            Mat4::from_cols_array_2d(&[
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, -1.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0, 1.0],
            ]),
        ]
    }

    #[test]
    fn rectangle_counts_normal_area() {
        for m in some_transforms() {
            let r = rectangle(m, 7, "floor");
            assert_eq!(r.positions.len(), 4);
            assert_eq!(r.indices.len(), 2);
            assert!(r.normals.is_none());
            assert_eq!(r.material, 7);
            assert_eq!(r.name, "floor");
            let expected_n = Mat3::from_mat4(m).inverse().transpose() * Vec3::Z;
            let expected_n = expected_n.normalize();
            for t in 0..2 {
                let n = face_normal(&r, t).normalize();
                assert!(
                    (n - expected_n).length() < 1e-5,
                    "{m:?}: {n} vs {expected_n}"
                );
            }
            let ex = m.transform_vector3(Vec3::X);
            let ey = m.transform_vector3(Vec3::Y);
            let expected_area = 4.0 * f64::from(ex.cross(ey).length());
            assert!((area(&r) - expected_area).abs() < 1e-5 * expected_area);
        }
        // The floor transform of SCENE_FORMAT.md puts the square at y = -1, facing +y.
        let floor = rectangle(some_transforms()[4], 0, "floor");
        assert!(floor.positions.iter().all(|p| (p.y + 1.0).abs() < 1e-6));
        assert!(
            face_normal(&floor, 0)
                .normalize()
                .abs_diff_eq(Vec3::Y, 1e-6)
        );
    }

    #[test]
    fn rectangle_area_is_four_times_det_of_2x2_part() {
        let m = Mat4::from_cols_array_2d(&[
            [2.0, 1.0, 0.0, 0.0],
            [0.5, 3.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]);
        let r = rectangle(m, 0, "r");
        assert!((area(&r) - 4.0 * (2.0 * 3.0 - 0.5 * 1.0)).abs() < 1e-5);
    }

    #[test]
    fn cube_counts_outward_normals_area() {
        let c = cube(Mat4::IDENTITY, 0, "cube");
        assert_eq!(c.positions.len(), 24);
        assert_eq!(c.indices.len(), 12);
        assert!(c.normals.is_none());
        assert!((area(&c) - 24.0).abs() < 1e-5);
        // Each face normal is one of ±x̂, ±ŷ, ±ẑ and points away from the centre.
        let mut seen = Vec::new();
        for t in 0..12 {
            let n = face_normal(&c, t).normalize();
            let [a, b, cc] = c.corners(t);
            let centroid = (a + b + cc) / 3.0;
            assert!(n.dot(centroid) > 0.9, "triangle {t}: {n}");
            assert!((n.abs().max_element() - 1.0).abs() < 1e-6);
            seen.push(n);
        }
        for axis in [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z] {
            assert_eq!(seen.iter().filter(|n| n.abs_diff_eq(axis, 1e-6)).count(), 2);
        }
        for m in some_transforms() {
            let c = cube(m, 0, "cube");
            let centre = m.transform_point3(Vec3::ZERO);
            let det = f64::from(Mat3::from_mat4(m).determinant()).abs();
            for t in 0..12 {
                let [a, b, cc] = c.corners(t);
                let centroid = (a + b + cc) / 3.0;
                assert!(
                    face_normal(&c, t).dot(centroid - centre) > 0.0,
                    "{m:?} triangle {t}"
                );
            }
            // Volume from the divergence theorem = 8·|det|, positive with outward winding.
            let volume: f64 = (0..12)
                .map(|t| {
                    let [a, b, cc] = c.corners(t);
                    f64::from((a - centre).dot((b - centre).cross(cc - centre))) / 6.0
                })
                .sum();
            assert!(
                (volume - 8.0 * det).abs() < 1e-4 * (1.0 + 8.0 * det),
                "{volume} vs {}",
                8.0 * det
            );
        }
    }

    #[test]
    fn sphere_counts_and_poles() {
        let s = tessellated_sphere(Vec3::ZERO, 1.0, 4, 6, Mat4::IDENTITY, 3, "ball");
        assert_eq!(s.positions.len(), 2 + 3 * 6);
        assert_eq!(s.indices.len(), 2 * 6 * 3);
        assert_eq!(s.normals.as_ref().unwrap().len(), s.positions.len());
        assert_eq!(s.positions[0], Vec3::Z);
        assert_eq!(*s.positions.last().unwrap(), -Vec3::Z);
        for t in 0..s.indices.len() {
            let [a, b, c] = s.indices[t];
            assert!(a != b && b != c && a != c);
            assert!(
                face_normal(&s, t).length() > 1e-3,
                "degenerate triangle {t}"
            );
        }
        // Minima are enforced.
        let tiny = tessellated_sphere(Vec3::ZERO, 1.0, 0, 0, Mat4::IDENTITY, 0, "t");
        assert_eq!(tiny.positions.len(), 2 + 3);
        assert_eq!(tiny.indices.len(), 6);
    }

    #[test]
    fn sphere_normals_exact_outward_and_winding() {
        let transforms = [
            Mat4::IDENTITY,
            Mat4::from_scale_rotation_translation(
                Vec3::splat(2.0),
                Quat::from_axis_angle(Vec3::new(0.3, 1.0, -0.2).normalize(), 1.1),
                Vec3::new(3.0, -1.0, 0.5),
            ),
            Mat4::from_translation(Vec3::new(0.0, 1.0, 0.0))
                * Mat4::from_scale(Vec3::new(-1.5, 1.5, 1.5)),
        ];
        for m in transforms {
            let center = Vec3::new(0.1, -0.6, 0.3);
            let radius = 0.4;
            let s = tessellated_sphere(center, radius, 8, 16, m, 0, "ball");
            let world_center = m.transform_point3(center);
            let normals = s.normals.as_ref().unwrap();
            for (p, n) in s.positions.iter().zip(normals) {
                assert!((n.length() - 1.0).abs() < 1e-5);
                let exact = (*p - world_center).normalize();
                assert!((*n - exact).length() < 1e-5, "{n} vs {exact}");
            }
            for t in 0..s.indices.len() {
                let ng = face_normal(&s, t);
                let [a, b, c] = s.indices[t];
                let avg = normals[a as usize] + normals[b as usize] + normals[c as usize];
                assert!(ng.dot(avg) > 0.0, "{m:?}: triangle {t} wound inwards");
            }
        }
    }

    #[test]
    fn sphere_area_converges() {
        let r = 0.7f64;
        let exact = 4.0 * std::f64::consts::PI * r * r;
        let mut last_err = f64::INFINITY;
        for (rings, segments) in [(4, 8), (8, 16), (16, 32), (64, 128), (256, 512)] {
            let s =
                tessellated_sphere(Vec3::ONE, r as f32, rings, segments, Mat4::IDENTITY, 0, "s");
            let err = (area(&s) - exact).abs() / exact;
            assert!(err < last_err, "{rings}x{segments}: {err} ≥ {last_err}");
            assert!(area(&s) < exact * (1.0 + 1e-5)); // inscribed
            last_err = err;
        }
        assert!(last_err < 1e-4, "{last_err}");
    }

    #[test]
    fn singular_transform_does_not_panic() {
        let flat = Mat4::from_scale(Vec3::new(1.0, 1.0, 0.0));
        let _ = rectangle(flat, 0, "r");
        let _ = cube(flat, 0, "c");
        let s = tessellated_sphere(Vec3::ZERO, 1.0, 3, 4, flat, 0, "s");
        assert!(s.normals.unwrap().iter().all(|n| n.is_finite()));
        let s = tessellated_sphere(Vec3::ZERO, 0.0, 3, 4, Mat4::IDENTITY, 0, "s");
        assert!(s.normals.unwrap().iter().all(|n| n.is_finite()));
    }
}
