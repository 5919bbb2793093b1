//! The BRDF sampling of a batch whose materials are all diffuse
//! (`SurfaceMaterial::is_diffuse_only`), in lanes of the chosen width: for
//! each path, the cosine-weighted direction l about n, its density
//! (1 − p_s)·cos θ/π and the throughput times the weight kd/π·cos θ/pdf
//! (MODEL.md, "Local and global modes"; `brdf::sample_toward` for such a
//! material, operation for operation, so bit for bit on every width).
//!
//! The inputs and outputs are structure-of-arrays scratch vectors, padded to
//! a multiple of 16 lanes; the kernel ([`bounce`]) is written once over
//! `lanes::F32s<N>` and instantiated at 16 lanes in an AVX-512 function, at 8
//! in an AVX2 one, and at 1 in portable code.

use crate::cpu::Width;
use crate::lanes::{self, F32s, V3s};
use std::f32::consts::FRAC_1_PI;

/// Lanes the scratch vectors are padded to (the widest width).
pub const PAD: usize = 16;

/// One batch's inputs and outputs, one entry per path.
#[derive(Default)]
pub struct Scratch {
    pub len: usize,
    // Inputs: the shading normal, the two sample numbers, 1 − p_s, kd/π,
    // the throughput.
    pub n: [Vec<f32>; 3],
    pub u1: Vec<f32>,
    pub u2: Vec<f32>,
    pub pdf_scale: Vec<f32>,
    pub diffuse: [Vec<f32>; 3],
    pub throughput: [Vec<f32>; 3],
    // Outputs: the direction, its density, the new throughput, and whether
    // the sample stands (cos θ > 0 and pdf > 0).
    pub l: [Vec<f32>; 3],
    pub pdf: Vec<f32>,
    pub beta: [Vec<f32>; 3],
    pub valid: Vec<bool>,
}

impl Scratch {
    /// Room for `len` paths (padded), contents unspecified until written.
    pub fn resize(&mut self, len: usize) {
        self.len = len;
        let padded = len.div_ceil(PAD) * PAD;
        let fields = self
            .n
            .iter_mut()
            .chain(self.diffuse.iter_mut())
            .chain(self.throughput.iter_mut())
            .chain(self.l.iter_mut())
            .chain(self.beta.iter_mut())
            .chain([
                &mut self.u1,
                &mut self.u2,
                &mut self.pdf_scale,
                &mut self.pdf,
            ]);
        for field in fields {
            // Padding lanes: a valid unit normal (0, 0, 1), u = ½.
            field.resize(padded, 0.5);
        }
        self.valid.resize(padded, false);
        for i in len..padded {
            self.n[0][i] = 0.0;
            self.n[1][i] = 0.0;
            self.n[2][i] = 1.0;
        }
    }

    /// Runs [`bounce`] over every path, at `width` (narrowed to what the CPU
    /// has).
    pub fn run(&mut self, width: Width) {
        crate::cpu::run_kernel_at!(width, run_lanes, Scratch, self)
    }
}

#[inline(always)]
fn load<const N: usize>(v: &[f32], i: usize) -> F32s<N> {
    F32s(v[i..i + N].try_into().expect("N lanes"))
}

#[inline(always)]
fn store<const N: usize>(v: &mut [f32], i: usize, x: F32s<N>) {
    v[i..i + N].copy_from_slice(&x.0);
}

#[inline(always)]
fn load3<const N: usize>(v: &[Vec<f32>; 3], i: usize) -> V3s<N> {
    V3s::new(load(&v[0], i), load(&v[1], i), load(&v[2], i))
}

#[inline(always)]
fn store3<const N: usize>(v: &mut [Vec<f32>; 3], i: usize, x: V3s<N>) {
    store(&mut v[0], i, x.x);
    store(&mut v[1], i, x.y);
    store(&mut v[2], i, x.z);
}

/// [`bounce`] over the scratch vectors, N paths at a time.
#[inline(always)]
fn run_lanes<const N: usize>(s: &mut Scratch) {
    let padded = s.len.div_ceil(PAD) * PAD;
    for i in (0..padded).step_by(N) {
        let (l, pdf, beta, valid) = bounce::<N>(
            load3(&s.n, i),
            load(&s.u1, i),
            load(&s.u2, i),
            load(&s.pdf_scale, i),
            load3(&s.diffuse, i),
            load3(&s.throughput, i),
        );
        store3(&mut s.l, i, l);
        store(&mut s.pdf, i, pdf);
        store3(&mut s.beta, i, beta);
        s.valid[i..i + N].copy_from_slice(&valid);
    }
}

/// One diffuse BRDF sample per lane: l about n with cos θ = sqrt(1 − u1)
/// and azimuth 2π·u2 (`brdf::sample_phong`'s diffuse branch), its density
/// pdf = (1 − p_s)·cos θ/π with cos θ = l·n (`brdf::phong_pdf`), and the
/// throughput times kd/π·(cos θ/pdf); valid where cos θ > 0 and pdf > 0.
#[inline(always)]
fn bounce<const N: usize>(
    n: V3s<N>,
    u1: F32s<N>,
    u2: F32s<N>,
    pdf_scale: F32s<N>,
    diffuse: V3s<N>,
    throughput: V3s<N>,
) -> (V3s<N>, F32s<N>, V3s<N>, [bool; N]) {
    let l = lanes::direction_about(n, (F32s::splat(1.0) - u1).sqrt(), u2);
    let cos_theta = l.dot(n);
    let pdf = pdf_scale * cos_theta * FRAC_1_PI;
    let ratio = cos_theta / pdf;
    let weight = V3s::new(diffuse.x * ratio, diffuse.y * ratio, diffuse.z * ratio);
    let beta = V3s::new(
        throughput.x * weight.x,
        throughput.y * weight.y,
        throughput.z * weight.z,
    );
    let (above, positive) = (cos_theta.gt(0.0), pdf.gt(0.0));
    let valid = std::array::from_fn(|i| above.0[i] && positive.0[i]);
    (l, pdf, beta, valid)
}
