//! The spatial light sampler: pbrt-v4's `BVHLightSampler` (Pharr, Jakob and
//! Humphreys, *Physically Based Rendering*, 4th ed., §12.6.3), which picks
//! the light for a shading point by walking a bounding volume hierarchy over
//! the lights, at each node choosing a child in proportion to an importance
//! that bounds what the child's lights can send to the point: their power,
//! over the squared distance, times the cosines that the emission cones and
//! the receiver's normal allow. Near lights and lights that face the point
//! are chosen more often; lights that cannot reach it (behind an area light,
//! outside a spot's cone) are never chosen. O(log n) a sample, and its pmf
//! O(log n) by following the light's path from the root.
//!
//! Directional lights have no position; as in pbrt-v4 they are chosen first,
//! uniformly, with probability n_dir/(n_dir + 1) (1 standing for the whole
//! BVH), the BVH otherwise.
//!
//! Each light's bounds ([`LightBounds`]), as pbrt-v4's `Light::Bounds`:
//! - point: its position, power Φ = 4π·max channel of I, emitting in every
//!   direction (θo = π, θe = π/2);
//! - spot: Φ = 4π·max I as pbrt-v4's `SpotLight::Bounds` (the intensity
//!   inside the cone, not the cone's small total power: the importance is
//!   about what reaches a point inside it), axis s, θo = 0 and θe = θc (the
//!   importance falls as cos of the angle off the axis and is 0 outside the
//!   cone; pbrt-v4 takes θo = the falloff start, θe = the rest, which gives a
//!   cone without falloff no importance anywhere);
//! - area: the shape's box, Φ = π·max Le·area, the cone of its normals (θo)
//!   and θe = π/2 (one-sided emission).
//!
//! The importance of bounds B at (p, n) (pbrt-v4's `LightBounds::Importance`):
//! with pc the centre of B, d² = max(|p − pc|², |diag B|/2), θw the angle
//! between the cone's axis and p − pc, θb the half-angle B subtends from p,
//! θ' = max(0, θw − θo − θb): 0 if θ' ≥ θe, else
//! Φ·cos θ'/d² · cos(max(0, θi − θb)), θi the angle between n and pc − p (|cos|).
//! It is zero only where no light in B can send light to p, so the
//! estimator stays unbiased.

use super::LightRef;
use crate::area_light::AreaLight;
use crate::lights::{DeltaLight, Emitter};
use glam::{Quat, Vec3};
use std::f32::consts::PI;

/// The largest f32 below 1: where a remapped uniform must stay.
const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON / 2.0;

/// Importances are clamped to this, so that a sum of two is finite.
const MAX_IMPORTANCE: f32 = 1e30;

/// A cone of directions: unit axis `w`, cosine of its half-angle (−1: every direction).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct DirectionCone {
    pub w: Vec3,
    pub cos_theta: f32,
}

impl DirectionCone {
    pub const ENTIRE_SPHERE: DirectionCone = DirectionCone {
        w: Vec3::Z,
        cos_theta: -1.0,
    };

    /// The smallest cone (pbrt-v4's `Union(DirectionCone, DirectionCone)`)
    /// that holds both.
    pub fn union(a: DirectionCone, b: DirectionCone) -> DirectionCone {
        let theta_a = a.cos_theta.clamp(-1.0, 1.0).acos();
        let theta_b = b.cos_theta.clamp(-1.0, 1.0).acos();
        let theta_d = angle_between(a.w, b.w);
        if (theta_d + theta_b).min(PI) <= theta_a {
            return a;
        }
        if (theta_d + theta_a).min(PI) <= theta_b {
            return b;
        }
        let theta_o = (theta_a + theta_d + theta_b) / 2.0;
        if theta_o >= PI {
            return DirectionCone::ENTIRE_SPHERE;
        }
        let theta_r = theta_o - theta_a;
        let wr = a.w.cross(b.w);
        if wr.length_squared() == 0.0 {
            return DirectionCone::ENTIRE_SPHERE;
        }
        let w = Quat::from_axis_angle(wr.normalize(), theta_r) * a.w;
        DirectionCone {
            w: w.normalize(),
            cos_theta: theta_o.cos(),
        }
    }
}

/// The angle between unit vectors, accurate near 0 and π (pbrt-v4's `AngleBetween`).
fn angle_between(a: Vec3, b: Vec3) -> f32 {
    if a.dot(b) < 0.0 {
        PI - 2.0 * ((a + b).length() / 2.0).clamp(-1.0, 1.0).asin()
    } else {
        2.0 * ((b - a).length() / 2.0).clamp(-1.0, 1.0).asin()
    }
}

/// What a light, or a node's lights, can emit (pbrt-v4's `LightBounds`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LightBounds {
    pub lo: Vec3,
    pub hi: Vec3,
    /// Power (see the module doc for each light).
    pub phi: f32,
    /// The cone of emission axes (θo its half-angle).
    pub cone: DirectionCone,
    /// cos θe: how far past the axes' cone light leaves.
    pub cos_theta_e: f32,
}

/// cos(max(0, a − b)) from the sines and cosines of a and b.
#[inline]
fn cos_sub_clamped(sin_a: f32, cos_a: f32, sin_b: f32, cos_b: f32) -> f32 {
    if cos_a > cos_b {
        1.0
    } else {
        cos_a * cos_b + sin_a * sin_b
    }
}

/// sin(max(0, a − b)) from the sines and cosines of a and b.
#[inline]
fn sin_sub_clamped(sin_a: f32, cos_a: f32, sin_b: f32, cos_b: f32) -> f32 {
    if cos_a > cos_b {
        0.0
    } else {
        sin_a * cos_b - cos_a * sin_b
    }
}

#[inline]
fn safe_sqrt(x: f32) -> f32 {
    x.max(0.0).sqrt()
}

impl LightBounds {
    fn union(a: &LightBounds, b: &LightBounds) -> LightBounds {
        if a.phi == 0.0 {
            return *b;
        }
        if b.phi == 0.0 {
            return *a;
        }
        LightBounds {
            lo: a.lo.min(b.lo),
            hi: a.hi.max(b.hi),
            phi: a.phi + b.phi,
            cone: DirectionCone::union(a.cone, b.cone),
            cos_theta_e: a.cos_theta_e.min(b.cos_theta_e),
        }
    }

    fn centroid(&self) -> Vec3 {
        0.5 * (self.lo + self.hi)
    }
}

/// A node's [`LightBounds`] in the form its importance is evaluated in,
/// computed once at build.
#[derive(Clone, Copy, Debug, PartialEq)]
struct NodeBounds {
    /// The box's centre pc.
    center: Vec3,
    /// |diag|/2: pbrt-v4's floor on d², so that a point inside the box
    /// does not see an unbounded importance.
    d2_floor: f32,
    /// The radius of the box's bounding sphere, and its square.
    radius: f32,
    radius_squared: f32,
    phi: f32,
    /// The axes' cone: axis, cos θo, sin θo; `omni` where θo = π, whose
    /// cone factor is 1 whatever the direction.
    w: Vec3,
    cos_theta_o: f32,
    sin_theta_o: f32,
    omni: bool,
    cos_theta_e: f32,
}

impl NodeBounds {
    fn new(b: &LightBounds) -> NodeBounds {
        let diagonal = (b.hi - b.lo).length();
        let cos_theta_o = b.cone.cos_theta.clamp(-1.0, 1.0);
        NodeBounds {
            center: b.centroid(),
            d2_floor: diagonal / 2.0,
            radius: diagonal / 2.0,
            radius_squared: diagonal * diagonal / 4.0,
            phi: b.phi,
            w: b.cone.w,
            cos_theta_o,
            sin_theta_o: safe_sqrt(1.0 - cos_theta_o * cos_theta_o),
            omni: cos_theta_o == -1.0,
            cos_theta_e: b.cos_theta_e,
        }
    }

    /// The importance of the node's lights for the point `p` with shading
    /// normal `n` (zero `n`: no receiver term), pbrt-v4's
    /// `LightBounds::Importance` (see the module doc): with θb the
    /// half-angle of the bounding sphere seen from p (π inside it) and θw
    /// the angle between the axis and p − pc, θ' = max(0, θw − θo − θb);
    /// 0 if cos θ' ≤ cos θe, else Φ·cos θ'/d² · cos(max(0, θi − θb)).
    #[inline(always)]
    fn importance(&self, p: Vec3, n: Vec3) -> f32 {
        let to_p = p - self.center;
        let dist_squared = to_p.length_squared();
        let d2 = dist_squared.max(self.d2_floor);
        if !(d2 > 0.0) {
            // p at a point light's own position: it sends nothing there.
            return 0.0;
        }
        if dist_squared < self.radius_squared {
            // Inside the bounding sphere: θb = π, so cos θ' = 1 and the
            // receiver's cosine factor is 1.
            return if 1.0 > self.cos_theta_e {
                (self.phi / d2).min(MAX_IMPORTANCE)
            } else {
                0.0
            };
        }
        let inv_dist = 1.0 / dist_squared.sqrt();
        let wi = to_p * inv_dist;
        let sin_theta_b = (self.radius * inv_dist).min(1.0);
        let cos_theta_b = safe_sqrt(1.0 - sin_theta_b * sin_theta_b);
        let cos_theta_p = if self.omni {
            1.0
        } else {
            let cos_theta_w = self.w.dot(wi);
            let sin_theta_w = safe_sqrt(1.0 - cos_theta_w * cos_theta_w);
            let (sin_o, cos_o) = (self.sin_theta_o, self.cos_theta_o);
            let cos_theta_x = cos_sub_clamped(sin_theta_w, cos_theta_w, sin_o, cos_o);
            let sin_theta_x = sin_sub_clamped(sin_theta_w, cos_theta_w, sin_o, cos_o);
            cos_sub_clamped(sin_theta_x, cos_theta_x, sin_theta_b, cos_theta_b)
        };
        if cos_theta_p <= self.cos_theta_e {
            return 0.0;
        }
        let mut importance = self.phi * cos_theta_p / d2;
        if n != Vec3::ZERO {
            let cos_theta_i = wi.dot(n).abs();
            let sin_theta_i = safe_sqrt(1.0 - cos_theta_i * cos_theta_i);
            importance *= cos_sub_clamped(sin_theta_i, cos_theta_i, sin_theta_b, cos_theta_b);
        }
        if importance > 0.0 {
            importance.min(MAX_IMPORTANCE)
        } else {
            0.0 // also NaN
        }
    }
}

fn max_channel(c: Vec3) -> f32 {
    c.max_element().max(0.0)
}

/// The bounds of a positional delta light; `None` for a directional one.
fn delta_bounds(light: &DeltaLight) -> Option<LightBounds> {
    let Emitter::Positional { position, spot, .. } = light.emitter else {
        return None;
    };
    let phi = 4.0 * PI * max_channel(light.intensity);
    let (cone, cos_theta_e) = match spot {
        None => (DirectionCone::ENTIRE_SPHERE, 0.0),
        Some((axis, cone)) => (
            DirectionCone {
                w: axis,
                cos_theta: 1.0,
            },
            // Below 1, so that a very narrow cone keeps an importance.
            cone.cos_cutoff().min(1.0 - f32::EPSILON),
        ),
    };
    Some(LightBounds {
        lo: position,
        hi: position,
        phi,
        cone,
        cos_theta_e,
    })
}

fn area_bounds(light: &AreaLight) -> LightBounds {
    let (lo, hi) = light.bounds();
    let (w, cos_theta) = light.normal_cone();
    LightBounds {
        lo,
        hi,
        phi: PI * max_channel(light.emission) * light.area,
        cone: DirectionCone { w, cos_theta },
        cos_theta_e: 0.0,
    }
}

/// Where a light is in the sampler.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    /// Never chosen: no power, or bounds that are not finite.
    Unused,
    /// A directional light, chosen uniformly among them.
    Directional,
    /// In a leaf of the BVH: its path from the root (bit k set: the second
    /// child at depth k) and its depth.
    Leaf { trail: u64, depth: u32 },
}

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: NodeBounds,
    /// A leaf's light (index into `BvhLightSampler::lights`), or an
    /// interior node's second child (the first is the next node).
    index: u32,
    leaf: bool,
}

/// pbrt-v4's BVH light sampler over one world's lights (see the module doc).
#[derive(Clone, Debug)]
pub struct BvhLightSampler {
    nodes: Vec<Node>,
    /// The lights of the BVH's leaves.
    lights: Vec<LightRef>,
    /// The directional lights, chosen uniformly before the BVH.
    directional: Vec<u32>,
    /// For each delta light, then each area light, where it is.
    slots: Vec<Slot>,
    delta_count: u32,
}

impl BvhLightSampler {
    pub fn new(delta: &[DeltaLight], area: &[AreaLight]) -> BvhLightSampler {
        let mut leaves: Vec<(LightRef, LightBounds)> = Vec::new();
        let mut directional = Vec::new();
        for (i, light) in delta.iter().enumerate() {
            match delta_bounds(light) {
                None => directional.push(i as u32),
                Some(b) if b.phi > 0.0 && b.phi.is_finite() => {
                    leaves.push((LightRef::Delta(i as u32), b))
                }
                Some(_) => {}
            }
        }
        for (i, light) in area.iter().enumerate() {
            let b = area_bounds(light);
            if b.phi > 0.0 && b.phi.is_finite() && b.lo.is_finite() && b.hi.is_finite() {
                leaves.push((LightRef::Area(i as u32), b));
            }
        }
        let mut sampler = BvhLightSampler {
            nodes: Vec::with_capacity(2 * leaves.len()),
            lights: Vec::with_capacity(leaves.len()),
            directional,
            slots: vec![Slot::Unused; delta.len() + area.len()],
            delta_count: delta.len() as u32,
        };
        for &i in &sampler.directional {
            sampler.slots[i as usize] = Slot::Directional;
        }
        if !leaves.is_empty() {
            sampler.build(&mut leaves, 0, 0);
        }
        sampler
    }

    fn slot(&self, light: LightRef) -> usize {
        match light {
            LightRef::Delta(i) => i as usize,
            LightRef::Area(i) => (self.delta_count + i) as usize,
        }
    }

    /// Builds the subtree of `leaves` (depth-first, the first child next),
    /// splitting at the median of the centroids along their widest axis;
    /// returns the node's bounds.
    fn build(
        &mut self,
        leaves: &mut [(LightRef, LightBounds)],
        trail: u64,
        depth: u32,
    ) -> LightBounds {
        let at = self.nodes.len();
        if let [(light, bounds)] = leaves {
            self.nodes.push(Node {
                bounds: NodeBounds::new(bounds),
                index: self.lights.len() as u32,
                leaf: true,
            });
            let slot = self.slot(*light);
            self.slots[slot] = Slot::Leaf { trail, depth };
            self.lights.push(*light);
            return *bounds;
        }
        let (lo, hi) = leaves.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), (_, b)| (lo.min(b.centroid()), hi.max(b.centroid())),
        );
        let extent = hi - lo;
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        // A stable sort: the same lights give the same tree.
        leaves.sort_by(|a, b| a.1.centroid()[axis].total_cmp(&b.1.centroid()[axis]));
        let mid = leaves.len() / 2;
        let (first, second) = leaves.split_at_mut(mid);
        self.nodes.push(Node {
            bounds: NodeBounds::new(&first[0].1),
            index: 0,
            leaf: false,
        });
        let a = self.build(first, trail, depth + 1);
        let second_index = self.nodes.len() as u32;
        let b = self.build(second, trail | (1u64 << depth), depth + 1);
        let union = LightBounds::union(&a, &b);
        self.nodes[at] = Node {
            bounds: NodeBounds::new(&union),
            index: second_index,
            leaf: false,
        };
        union
    }

    /// The probability of choosing a directional light at all.
    fn p_directional(&self) -> f32 {
        let n = self.directional.len() as f32;
        if n == 0.0 {
            0.0
        } else {
            n / (n + if self.nodes.is_empty() { 0.0 } else { 1.0 })
        }
    }

    /// The probabilities of a node's two children at (p, n); `None` if
    /// neither can send light there.
    #[inline]
    fn child_probability(&self, node: usize, p: Vec3, n: Vec3) -> Option<f32> {
        let first = self.nodes[node + 1].bounds.importance(p, n);
        let second = self.nodes[self.nodes[node].index as usize]
            .bounds
            .importance(p, n);
        let total = first + second;
        (total > 0.0).then(|| first / total)
    }

    /// One light for (p, n) from `u` in [0, 1), with its probability.
    pub fn sample(&self, p: Vec3, n: Vec3, u: f32) -> Option<(LightRef, f32)> {
        let p_dir = self.p_directional();
        let mut u = u;
        if u < p_dir {
            let count = self.directional.len();
            let i = ((u / p_dir * count as f32) as usize).min(count - 1);
            return Some((LightRef::Delta(self.directional[i]), p_dir / count as f32));
        }
        if self.nodes.is_empty() {
            return None;
        }
        u = ((u - p_dir) / (1.0 - p_dir)).min(ONE_MINUS_EPSILON);
        let mut pmf = 1.0 - p_dir;
        let root = &self.nodes[0];
        if root.leaf {
            // One light in the tree: it is chosen wherever it can send light.
            return (root.bounds.importance(p, n) > 0.0)
                .then(|| (self.lights[root.index as usize], pmf));
        }
        let mut node = 0usize;
        loop {
            let nd = &self.nodes[node];
            if nd.leaf {
                // A child is only entered with a probability > 0, so its
                // importance, computed by `child_probability`, was > 0: a
                // child with importance 0 has probability exactly 0 (its
                // sibling's first / (first + 0) is exactly 1, and u < 1).
                return Some((self.lights[nd.index as usize], pmf));
            }
            let p_first = self.child_probability(node, p, n)?;
            if u < p_first {
                u = (u / p_first).min(ONE_MINUS_EPSILON);
                pmf *= p_first;
                node += 1;
            } else {
                u = ((u - p_first) / (1.0 - p_first)).min(ONE_MINUS_EPSILON);
                pmf *= 1.0 - p_first;
                node = nd.index as usize;
            }
        }
    }

    /// The probability that [`BvhLightSampler::sample`] picks `light` at (p, n).
    pub fn pmf(&self, p: Vec3, n: Vec3, light: LightRef) -> f32 {
        let p_dir = self.p_directional();
        let (trail, depth) = match self.slots.get(self.slot(light)) {
            Some(Slot::Directional) => return p_dir / self.directional.len() as f32,
            Some(Slot::Leaf { trail, depth }) => (*trail, *depth),
            Some(Slot::Unused) | None => return 0.0,
        };
        let mut pmf = 1.0 - p_dir;
        let mut node = 0usize;
        for level in 0..depth {
            let Some(p_first) = self.child_probability(node, p, n) else {
                return 0.0;
            };
            if trail >> level & 1 == 0 {
                pmf *= p_first;
                node += 1;
            } else {
                pmf *= 1.0 - p_first;
                node = self.nodes[node].index as usize;
            }
        }
        if depth > 0 {
            // The leaf's importance is > 0 wherever its probability along
            // the trail is (see `sample`), and where that is 0, pmf is 0.
            pmf
        } else if self.nodes[node].bounds.importance(p, n) > 0.0 {
            pmf
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Light;

    fn point(position: Vec3, intensity: f32) -> DeltaLight {
        DeltaLight::new(&Light::Point {
            position,
            intensity: Vec3::splat(intensity),
            attenuation: [0.0, 0.0, 1.0],
            diffuse: None,
            specular: None,
        })
        .unwrap()
    }

    fn spot_down(position: Vec3, cutoff: f32) -> DeltaLight {
        DeltaLight::new(&Light::Spot {
            position,
            direction: Vec3::NEG_Y,
            intensity: Vec3::ONE,
            attenuation: [0.0, 0.0, 1.0],
            cutoff,
            exponent: 0.0,
            beam_width: None,
            diffuse: None,
            specular: None,
        })
        .unwrap()
    }

    fn directional() -> DeltaLight {
        DeltaLight::new(&Light::Directional {
            direction: Vec3::NEG_Y,
            irradiance: Vec3::ONE,
            diffuse: None,
            specular: None,
        })
        .unwrap()
    }

    /// A unit square at height `y` facing down (−y), emitting 1.
    fn ceiling_square(x: f32, y: f32) -> AreaLight {
        let (a, b, c, d) = (
            Vec3::new(x, y, 0.0),
            Vec3::new(x + 1.0, y, 0.0),
            Vec3::new(x + 1.0, y, 1.0),
            Vec3::new(x, y, 1.0),
        );
        // (b − a) × (c − a) = x̂ × (x̂ + ẑ) = −ŷ: facing down.
        AreaLight::from_triangles("sq".into(), Vec3::ONE, vec![[a, b, c], [a, c, d]]).unwrap()
    }

    fn all_refs(delta: usize, area: usize) -> Vec<LightRef> {
        (0..delta as u32)
            .map(LightRef::Delta)
            .chain((0..area as u32).map(LightRef::Area))
            .collect()
    }

    /// A mixed set: a 4 × 4 grid of point lights of varied intensity, two
    /// spots, a directional light and two area lights.
    fn mixed() -> (Vec<DeltaLight>, Vec<AreaLight>) {
        let mut delta: Vec<DeltaLight> = (0..16)
            .map(|i| {
                point(
                    Vec3::new((i % 4) as f32 - 1.5, 2.0, (i / 4) as f32 - 1.5),
                    1.0 + (i % 3) as f32,
                )
            })
            .collect();
        delta.push(spot_down(Vec3::new(3.0, 3.0, 0.0), 20.0));
        delta.push(spot_down(Vec3::new(-3.0, 3.0, 0.0), 45.0));
        delta.push(directional());
        let area = vec![ceiling_square(-0.5, 3.0), ceiling_square(2.0, 3.0)];
        (delta, area)
    }

    const POINTS: [(Vec3, Vec3); 4] = [
        (Vec3::new(0.0, 0.0, 0.0), Vec3::Y),
        (Vec3::new(2.9, 0.1, 0.2), Vec3::Y),
        (Vec3::new(-1.0, 1.0, 3.0), Vec3::X),
        (Vec3::new(0.3, 2.5, -0.2), Vec3::NEG_Y),
    ];

    #[test]
    fn pmf_sums_to_one_and_sampling_follows_it() {
        let (delta, area) = mixed();
        let s = BvhLightSampler::new(&delta, &area);
        let refs = all_refs(delta.len(), area.len());
        for (p, n) in POINTS {
            let sum: f32 = refs.iter().map(|l| s.pmf(p, n, *l)).sum();
            assert!((sum - 1.0).abs() < 1e-5, "at {p}: Σ pmf = {sum}");
            // Stratified u: each light is chosen about N·pmf times, and
            // `sample` returns the pmf that `pmf` computes.
            const N: usize = 20_000;
            let mut counts = vec![0usize; refs.len()];
            for k in 0..N {
                let (light, pmf) = s.sample(p, n, (k as f32 + 0.5) / N as f32).unwrap();
                assert_eq!(pmf, s.pmf(p, n, light), "at {p}: {light:?}");
                counts[refs.iter().position(|l| *l == light).unwrap()] += 1;
            }
            for (light, count) in refs.iter().zip(counts) {
                let expect = N as f32 * s.pmf(p, n, *light);
                assert!(
                    (count as f32 - expect).abs() <= 2.0 + 1e-3 * expect,
                    "at {p}: {light:?} chosen {count} times, expected {expect}"
                );
            }
        }
    }

    #[test]
    fn lights_that_cannot_reach_the_point_are_never_chosen() {
        let (delta, area) = mixed();
        let s = BvhLightSampler::new(&delta, &area);
        // Above the ceiling squares (they emit downwards only; pbrt-v4's
        // bound is conservative within a box's bounding sphere, so 2 above) and outside
        // both spots' cones (20° and 45° about −y from height 3).
        let (p, n) = (Vec3::new(0.0, 5.0, 0.5), Vec3::Y);
        assert_eq!(s.pmf(p, n, LightRef::Area(0)), 0.0);
        assert_eq!(s.pmf(p, n, LightRef::Area(1)), 0.0);
        assert_eq!(s.pmf(p, n, LightRef::Delta(16)), 0.0);
        assert_eq!(s.pmf(p, n, LightRef::Delta(17)), 0.0);
        // Right under the 20° spot: inside its cone.
        assert!(s.pmf(Vec3::new(3.0, 0.0, 0.0), Vec3::Y, LightRef::Delta(16)) > 0.0);
    }

    #[test]
    fn directional_lights_share_n_over_n_plus_one() {
        let (delta, area) = mixed();
        let s = BvhLightSampler::new(&delta, &area);
        // One directional light beside the BVH: 1/2.
        for (p, n) in POINTS {
            assert_eq!(s.pmf(p, n, LightRef::Delta(18)), 0.5);
        }
        let only = BvhLightSampler::new(&[directional(), directional()], &[]);
        assert_eq!(only.pmf(Vec3::ZERO, Vec3::Y, LightRef::Delta(1)), 0.5);
        assert_eq!(
            only.sample(Vec3::ZERO, Vec3::Y, 0.75),
            Some((LightRef::Delta(1), 0.5))
        );
    }

    #[test]
    fn the_nearer_of_two_equal_lights_is_chosen_more_often() {
        let delta = [
            point(Vec3::new(-2.0, 1.0, 0.0), 1.0),
            point(Vec3::new(5.0, 1.0, 0.0), 1.0),
        ];
        let s = BvhLightSampler::new(&delta, &[]);
        let (p, n) = (Vec3::new(-2.0, 0.0, 0.0), Vec3::Y);
        // Importances Φ·cos/d²: 4π/1 · 1 and 4π/50 · (1/√50).
        let near = 1.0;
        let far = (1.0 / 50.0) * (1.0 / 50f32.sqrt());
        let expect = near / (near + far);
        let got = s.pmf(p, n, LightRef::Delta(0));
        assert!((got - expect).abs() < 1e-6, "{got} != {expect}");
        assert_eq!(s.pmf(Vec3::new(-2.0, 1.0, 0.0), n, LightRef::Delta(0)), 0.0);
    }

    #[test]
    fn direction_cone_union() {
        let z = DirectionCone {
            w: Vec3::Z,
            cos_theta: 1.0,
        };
        let x = DirectionCone {
            w: Vec3::X,
            cos_theta: 1.0,
        };
        assert_eq!(DirectionCone::union(z, z), z);
        // Two axes 90° apart: the cone of half-angle 45° about their bisector.
        let u = DirectionCone::union(z, x);
        assert!(
            (u.w - Vec3::new(1.0, 0.0, 1.0).normalize()).length() < 1e-6,
            "{u:?}"
        );
        assert!((u.cos_theta - std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        // Opposite axes: every direction.
        let minus_z = DirectionCone {
            w: Vec3::NEG_Z,
            cos_theta: 1.0,
        };
        assert_eq!(DirectionCone::union(z, minus_z).cos_theta, -1.0);
        // A cone inside another is absorbed: 30° about an axis 45° from
        // the wide cone's, inside its 90°.
        let wide = DirectionCone {
            w: Vec3::Z,
            cos_theta: 0.0,
        };
        let inside = DirectionCone {
            w: Vec3::new(1.0, 0.0, 1.0).normalize(),
            cos_theta: (30f32).to_radians().cos(),
        };
        assert_eq!(DirectionCone::union(wide, inside), wide);
        assert_eq!(DirectionCone::union(inside, wide), wide);
    }

    #[test]
    fn no_lights_and_dark_lights() {
        let s = BvhLightSampler::new(&[], &[]);
        assert_eq!(s.sample(Vec3::ZERO, Vec3::Y, 0.5), None);
        let s = BvhLightSampler::new(&[point(Vec3::Y, 0.0), point(Vec3::Y, 2.0)], &[]);
        assert_eq!(s.pmf(Vec3::ZERO, Vec3::Y, LightRef::Delta(0)), 0.0);
        assert_eq!(
            s.sample(Vec3::ZERO, Vec3::Y, 0.3),
            Some((LightRef::Delta(1), 1.0))
        );
    }
}
