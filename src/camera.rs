//! The pinhole camera of MODEL.md ("Camera and image"), as Mitsuba 3's
//! `perspective` sensor: the camera looks down its local +z, local +y is up
//! and local +x points to the image's *left*; `fov` is the full angle along
//! `fov_axis`. Pixel (0, 0) is the top-left; a pixel is the mean radiance over
//! its square (a 1-pixel box filter, Mitsuba's `rfilter = box`), so a sample
//! is a uniformly random point in the pixel.

use crate::scene::{self, FovAxis};
use glam::{Mat4, Vec3, Vec4};

#[derive(Clone, Debug)]
pub struct Camera {
    to_world: Mat4,
    /// World-space position of the pinhole.
    pub eye: Vec3,
    width: f32,
    height: f32,
    /// tan of the half field of view along the image's x and y.
    tan_half_x: f32,
    tan_half_y: f32,
}

impl Camera {
    pub fn new(desc: &scene::Camera, width: u32, height: u32) -> Camera {
        let aspect = width as f32 / height as f32;
        let tan_half = (desc.fov.to_radians() * 0.5).tan();
        // Mitsuba's `fov_axis`: which image axis the angle is measured along.
        let along_x = match desc.fov_axis {
            FovAxis::X => true,
            FovAxis::Y => false,
            FovAxis::Smaller => aspect <= 1.0,
            FovAxis::Larger => aspect > 1.0,
        };
        let (tan_half_x, tan_half_y) = if along_x {
            (tan_half, tan_half / aspect)
        } else {
            (tan_half * aspect, tan_half)
        };
        Camera {
            to_world: desc.to_world,
            eye: desc.to_world.transform_point3(Vec3::ZERO),
            width: width as f32,
            height: height as f32,
            tan_half_x,
            tan_half_y,
        }
    }

    /// The unit world-space direction through film position (`fx`, `fy`), in
    /// pixels from the top-left corner (pixel (x, y) covers [x, x+1) × [y, y+1)).
    pub fn direction(&self, fx: f32, fy: f32) -> Vec3 {
        // Film to camera space on the plane z = 1: image right is local −x,
        // image up is local +y.
        let x = (1.0 - 2.0 * fx / self.width) * self.tan_half_x;
        let y = (1.0 - 2.0 * fy / self.height) * self.tan_half_y;
        self.to_world
            .transform_vector3(Vec3::new(x, y, 1.0))
            .normalize()
    }

    /// [`Camera::direction`] for 8 film positions at once, as coordinate
    /// columns, 4 lanes a `Vec4` (SSE on x86_64): the same `f32` operations
    /// lane by lane, in the order glam's `Mat4::transform_vector3` and
    /// `Vec3::normalize` do them (no fused multiply-adds), so each lane is
    /// [`Camera::direction`] bit for bit.
    #[inline]
    pub fn directions(&self, fx: [f32; 8], fy: [f32; 8]) -> [[f32; 8]; 3] {
        let (ax, ay, az) = (
            self.to_world.x_axis,
            self.to_world.y_axis,
            self.to_world.z_axis,
        );
        let mut out = [[0.0; 8]; 3];
        for half in [0, 4] {
            let (fx, fy) = (Vec4::from_slice(&fx[half..]), Vec4::from_slice(&fy[half..]));
            let x = (Vec4::ONE - 2.0 * fx / self.width) * self.tan_half_x;
            let y = (Vec4::ONE - 2.0 * fy / self.height) * self.tan_half_y;
            let vx = az.x + (ay.x * y + ax.x * x);
            let vy = az.y + (ay.y * y + ax.y * x);
            let vz = az.z + (ay.z * y + ax.z * x);
            let length_recip = Vec4::ONE / (vx * vx + vy * vy + vz * vz).sqrt();
            (vx * length_recip).write_to_slice(&mut out[0][half..]);
            (vy * length_recip).write_to_slice(&mut out[1][half..]);
            (vz * length_recip).write_to_slice(&mut out[2][half..]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look_down_minus_z() -> scene::Camera {
        // Mitsuba's look_at(origin [0,0,3.9], target 0, up +y): columns (left, up, dir, origin).
        scene::Camera {
            to_world: Mat4::from_cols_array_2d(&[
                [-1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, -1.0, 0.0],
                [0.0, 0.0, 3.9, 1.0],
            ]),
            fov: 90.0,
            fov_axis: FovAxis::X,
        }
    }

    #[test]
    fn centre_and_corners_of_the_film() {
        let cam = Camera::new(&look_down_minus_z(), 200, 100);
        assert_eq!(cam.eye, Vec3::new(0.0, 0.0, 3.9));
        assert!((cam.direction(100.0, 50.0) - Vec3::NEG_Z).length() < 1e-6);
        // fov 90° along x: the right edge of the film is 45° to the right (+x in world).
        let right = cam.direction(200.0, 50.0);
        assert!((right - Vec3::new(1.0, 0.0, -1.0).normalize()).length() < 1e-6);
        // Aspect 2: the top edge is at tan = 0.5, upwards (+y).
        let top = cam.direction(100.0, 0.0);
        assert!((top - Vec3::new(0.0, 0.5, -1.0).normalize()).length() < 1e-6);
    }

    #[test]
    fn directions_in_lanes_equal_single_directions_bit_for_bit() {
        let mut desc = look_down_minus_z();
        desc.to_world = Mat4::from_translation(Vec3::new(2.9, 1.6, 1.9))
            * Mat4::from_axis_angle(Vec3::new(0.3, 1.0, 0.2).normalize(), 2.2);
        let cam = Camera::new(&desc, 480, 270);
        let mut rng = crate::rng::Rng::new(3, 0, 0);
        for _ in 0..1000 {
            let fx: [f32; 8] = std::array::from_fn(|_| rng.next_f32() * 480.0);
            let fy = [rng.next_f32() * 270.0; 8];
            let columns = cam.directions(fx, fy);
            for i in 0..8 {
                let lane = Vec3::new(columns[0][i], columns[1][i], columns[2][i]);
                let single = cam.direction(fx[i], fy[i]);
                assert_eq!(
                    lane.to_array().map(f32::to_bits),
                    single.to_array().map(f32::to_bits)
                );
            }
        }
    }

    #[test]
    fn fov_axis_choices() {
        let mut desc = look_down_minus_z();
        for (axis, expect_x, expect_y) in [
            (FovAxis::X, 1.0, 0.5),
            (FovAxis::Y, 2.0, 1.0),
            (FovAxis::Smaller, 2.0, 1.0), // the smaller axis of a 200×100 film is y
            (FovAxis::Larger, 1.0, 0.5),
        ] {
            desc.fov_axis = axis;
            let cam = Camera::new(&desc, 200, 100);
            assert!((cam.tan_half_x - expect_x).abs() < 1e-6, "{axis:?}");
            assert!((cam.tan_half_y - expect_y).abs() < 1e-6, "{axis:?}");
        }
    }
}
