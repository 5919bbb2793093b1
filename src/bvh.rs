//! The bounding volume hierarchy: obvhs's compressed wide BVH (CWBVH) with our
//! own traversal.
//!
//! # Build
//!
//! The tree is built the way obvhs's author recommends (the body of
//! `obvhs::cwbvh::builder::build_cwbvh`): a BVH2 by PLOC (Meister and Bittner,
//! *"Parallel Locally-Ordered Clustering for Bounding Volume Hierarchy
//! Construction"*, 2018) over one [`obvhs::aabb::Aabb`] per primitive, improved
//! by parallel reinsertion (Meister and Bittner 2022), with
//! [`BvhBuildParams::medium_build`], then collapsed to the 8-wide compressed
//! nodes of Ylitie, Karras and Laine, *"Efficient Incoherent Ray Traversal on
//! GPUs Through Compressed Wide BVHs"*, HPG 2017 (80 bytes a node, child boxes
//! quantised to 8 bits on a power-of-two grid, children ordered by octant, at
//! most 3 primitives per leaf). obvhs's `parallel` feature is used: the tree is
//! identical from run to run and for any number of threads. Spheres and disks
//! share the tree with the triangles through their boxes
//! ([`primitive_bounds`]). The primitives are then copied into *slot order*
//! (the order of `primitive_indices`, which is the order the leaves reference),
//! so a leaf's primitives lie next to each other in memory; `primitive_indices`
//! is rewritten to map a slot to the caller's primitive index, which is what
//! [`Hit::prim`] reports.
//!
//! # Why not obvhs's traversal
//!
//! obvhs 0.4's `CwBvh::ray_traverse*` (the `traverse!` macro with
//! `CwBvhNode::intersect_ray_simd`) is not used because:
//! * its node test clamps the entry distance to an absolute `EPSILON = 1e-4`
//!   and ignores the ray's `tmin`, so every hit closer than 1e-4 is missed,
//!   whatever the scene's scale (see the test `obvhs_traversal_misses_tiny_t`);
//! * its traversal stack has 32 fixed entries and saturates silently on a
//!   deeper tree;
//! * its slab test is not conservative (rounding can drop a box the ray grazes,
//!   which breaks watertightness at box boundaries), and it avoids infinite
//!   inverse directions by clamping tiny direction components, which changes
//!   the ray;
//! * (its compressed triangles store edges as `f16` and its bundled
//!   Möller–Trumbore test is not watertight — we use neither.)
//!
//! # Traversal
//!
//! [`Bvh::closest_hit`] and [`Bvh::occluded`] run one loop over
//! `CwBvh::nodes` that follows the logic of obvhs's `traverse!` and of
//! Ylitie et al.: a *node group* is a node's `child_base_idx` plus a 32-bit mask
//! whose top byte holds the children still to visit, each at bit
//! `24 + (slot ^ octant)`, and whose low byte holds the node's `imask`; a
//! *primitive group* is the node's `primitive_base_idx` plus a 24-bit mask of
//! the primitives of the leaf children the ray hits. Intersecting a node yields
//! both groups; the primitives are tested first, then the child with the highest
//! bit is taken (children were ordered at build so that this is near to far for
//! the ray's octant), the rest of the group is pushed, and an empty group pops
//! the stack. Closest-hit traversal shrinks `tmax` at every hit (so later node
//! tests cull by the current closest hit); [`Bvh::occluded`] returns at the
//! first hit. Per ray, everything that does not depend on the node is computed
//! once ([`PreparedRay`] and the node test's broadcast vectors); nothing is
//! allocated.
//!
//! The stack holds at most one group per tree level below the root, so its
//! size is bounded by the depth, which is measured at build: trees up to
//! 64 levels (any sane tree; the dragon's is ~15) use a fixed 64-entry stack on
//! the call stack, and a pathological deeper tree falls back to a heap stack
//! sized from its depth (one allocation per ray). A push beyond the fixed
//! stack's capacity is impossible by construction and would panic, never
//! overwrite.
//!
//! # Node test
//!
//! The 8 child boxes are tested at once with SSE (x86_64; a scalar version
//! elsewhere), 4 children a vector: the quantised planes are widened from
//! bytes to floats (one 16-byte load per axis holds the 8 low and 8 high
//! planes; they are swapped for negative direction components so the first
//! half is always the near plane), and the slab distances are
//! `q·(e·inv_d) + (p − o)·inv_d` with `p` the node origin and `e` its
//! power-of-two grid step. The entry distance is clamped at **0** (not 1e-4)
//! and the exit distance at the current `tmax`. The test is conservative:
//! the per-axis `(p − o)·inv_d` is moved out by `32·u·D·|inv_d|`, with `u` the
//! unit roundoff and `D` a bound on the distance from the ray origin to the
//! node, which covers the rounding of the slab arithmetic and of the build's
//! quantisation and the rounding of the watertight triangle test, so a box that
//! a reported hit lies on is never culled. Infinite inverse directions (zero
//! direction components) are allowed: the resulting `0·∞ = NaN` slab distances
//! are ignored by the order of the `min`/`max` operands (SSE `minps`/`maxps`
//! return the second operand when either is NaN), which makes the box closed
//! for a ray lying in its face.

use std::mem::MaybeUninit;

use glam::{Mat4, Vec3};
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::reinsertion::ReinsertionOptimizer,
    cwbvh::{CwBvh, bvh2_to_cwbvh::bvh2_to_cwbvh, node::CwBvhNode},
    ploc::PlocBuilder,
};

use crate::intersect::{
    Hit, PreparedRay, Primitive, Ray, intersect_disk, intersect_sphere, intersect_triangle,
    primitive_bounds,
};

/// Trees at most this deep (node levels, root = 1) use the fixed stack.
const FIXED_STACK_DEPTH: usize = 64;

const KIND_TRIANGLE: u32 = 0;
const KIND_SPHERE: u32 = 1;
const KIND_DISK: u32 = 2;

/// One primitive in slot order, 48 bytes. Lane 3 of the first row holds the
/// kind. Triangle: the three vertices. Sphere: center, then radius in `v[1][0]`.
/// Disk: the index of its `to_local` in `Bvh::disks` in `v[1][0]` (as bits).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(16))]
struct SlotPrim {
    v: [[f32; 4]; 3],
}

impl SlotPrim {
    fn new(prim: &Primitive, disks: &mut Vec<Mat4>) -> SlotPrim {
        let row = |p: Vec3, kind: u32| [p.x, p.y, p.z, f32::from_bits(kind)];
        match *prim {
            Primitive::Triangle([a, b, c]) => SlotPrim {
                v: [row(a, KIND_TRIANGLE), row(b, 0), row(c, 0)],
            },
            Primitive::Sphere { center, radius } => SlotPrim {
                v: [row(center, KIND_SPHERE), [radius, 0.0, 0.0, 0.0], [0.0; 4]],
            },
            Primitive::Disk { to_local } => {
                disks.push(to_local);
                let index = f32::from_bits((disks.len() - 1) as u32);
                SlotPrim {
                    v: [row(Vec3::ZERO, KIND_DISK), [index, 0.0, 0.0, 0.0], [0.0; 4]],
                }
            }
        }
    }

    #[inline(always)]
    fn kind(&self) -> u32 {
        self.v[0][3].to_bits()
    }
}

/// A BVH over triangles, spheres and disks. See the module documentation.
#[derive(Clone)]
pub struct Bvh {
    /// `primitive_indices` maps a slot to the caller's primitive index.
    cwbvh: CwBvh,
    /// The primitives in slot order.
    slots: Vec<SlotPrim>,
    disks: Vec<Mat4>,
    /// Node levels on the longest root-to-leaf path (root only = 1; empty = 0).
    depth: usize,
}

impl std::fmt::Debug for Bvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bvh")
            .field("primitives", &self.slots.len())
            .field("nodes", &self.cwbvh.nodes.len())
            .field("depth", &self.depth)
            .finish()
    }
}

impl Bvh {
    /// Build the BVH over `prims` (world space). Primitives without finite
    /// bounds ([`primitive_bounds`] is `None`) are left out and never hit. An
    /// empty list gives a BVH that hits nothing. Deterministic.
    ///
    /// # Panics
    /// With `u32::MAX` primitives or more.
    pub fn build(prims: &[Primitive]) -> Bvh {
        assert!(prims.len() < u32::MAX as usize, "too many primitives for a BVH");
        let mut aabbs = Vec::with_capacity(prims.len());
        let mut ids = Vec::with_capacity(prims.len());
        for (i, p) in prims.iter().enumerate() {
            if let Some((lo, hi)) = primitive_bounds(p) {
                aabbs.push(Aabb::new(lo.into(), hi.into()));
                ids.push(i as u32);
            }
        }
        if aabbs.is_empty() {
            return Bvh {
                cwbvh: CwBvh::default(),
                slots: Vec::new(),
                disks: Vec::new(),
                depth: 0,
            };
        }
        // = obvhs::cwbvh::builder::build_cwbvh, without its debug-build
        // validation (which asserts a depth below obvhs's own 32-entry stack).
        let params = BvhBuildParams::medium_build();
        let mut bvh2 = PlocBuilder::with_capacity(aabbs.len()).build(
            params.ploc_search_distance,
            &aabbs,
            (0..aabbs.len() as u32).collect(),
            params.sort_precision,
            params.search_depth_threshold,
        );
        ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None);
        let mut cwbvh = bvh2_to_cwbvh(&bvh2, params.max_prims_per_leaf.clamp(1, 3), true, false);
        drop(bvh2);

        let mut disks = Vec::new();
        let mut slots = Vec::with_capacity(cwbvh.primitive_indices.len());
        for index in cwbvh.primitive_indices.iter_mut() {
            *index = ids[*index as usize];
            slots.push(SlotPrim::new(&prims[*index as usize], &mut disks));
        }
        let depth = tree_depth(&cwbvh);
        Bvh { cwbvh, slots, disks, depth }
    }

    /// The nearest hit with `0 < t < ray.tmax`, or `None` (also for a ray with
    /// a NaN or infinite origin or direction, a zero direction, or `tmax ≤ 0`).
    /// Between hits at exactly the same `t` the one found first wins.
    pub fn closest_hit(&self, ray: &Ray) -> Option<Hit> {
        let r = PreparedRay::new(ray)?;
        let (slot, t, b1, b2) = self.traverse::<false>(&r)?;
        Some(Hit { t, prim: self.cwbvh.primitive_indices[slot as usize], b1, b2 })
    }

    /// Whether anything is hit with `0 < t < ray.tmax` (`tmax` excluded: a
    /// shadow ray to a light at distance `tmax` is not blocked by the light's
    /// own surface there). Stops at the first blocker found.
    pub fn occluded(&self, ray: &Ray) -> bool {
        match PreparedRay::new(ray) {
            Some(r) => self.traverse::<true>(&r).is_some(),
            None => false,
        }
    }

    /// The number of (8-wide) nodes.
    pub fn node_count(&self) -> usize {
        self.cwbvh.nodes.len()
    }

    /// The number of node levels on the longest path from the root (a tree of
    /// only the root has depth 1; an empty BVH 0).
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// The number of primitives in the tree (those with finite bounds).
    pub fn primitive_count(&self) -> usize {
        self.slots.len()
    }

    /// The underlying CWBVH. Its `primitive_indices[slot]` is the caller's
    /// primitive index of the primitive in BVH slot `slot` (the id obvhs's
    /// traversal hands its intersection closure).
    pub fn cwbvh(&self) -> &obvhs::cwbvh::CwBvh {
        &self.cwbvh
    }

    /// Intersect the primitive in BVH slot `slot` for `0 < t < tmax`:
    /// `(t, b1, b2)`. For running other traversals (e.g. obvhs's own, as a
    /// benchmark baseline) over [`Bvh::cwbvh`] with the same primitive tests.
    #[inline(always)]
    pub fn intersect_slot(&self, slot: usize, r: &PreparedRay, tmax: f32) -> Option<(f32, f32, f32)> {
        let sp = &self.slots[slot];
        if sp.kind() == KIND_TRIANGLE {
            intersect_triangle(r, &sp.v[0], &sp.v[1], &sp.v[2], tmax)
        } else {
            self.intersect_other(sp, r, tmax)
        }
    }

    #[inline(never)]
    fn intersect_other(&self, sp: &SlotPrim, r: &PreparedRay, tmax: f32) -> Option<(f32, f32, f32)> {
        let t = match sp.kind() {
            KIND_SPHERE => {
                let c = Vec3::new(sp.v[0][0], sp.v[0][1], sp.v[0][2]);
                intersect_sphere(r, c, sp.v[1][0], tmax)
            }
            KIND_DISK => intersect_disk(r, &self.disks[sp.v[1][0].to_bits() as usize], tmax),
            _ => unreachable!("bad primitive kind"),
        };
        t.map(|t| (t, 0.0, 0.0))
    }

    /// Closest hit (`ANY = false`) or first hit (`ANY = true`) in slot terms.
    #[inline(always)]
    fn traverse<const ANY: bool>(&self, r: &PreparedRay) -> Option<(u32, f32, f32, f32)> {
        if self.cwbvh.nodes.is_empty() {
            return None;
        }
        if self.depth <= FIXED_STACK_DEPTH {
            let mut stack = FixedStack { buf: [MaybeUninit::uninit(); FIXED_STACK_DEPTH], len: 0 };
            self.traverse_with::<ANY, _>(r, &mut stack)
        } else {
            self.traverse_deep::<ANY>(r)
        }
    }

    #[cold]
    #[inline(never)]
    fn traverse_deep<const ANY: bool>(&self, r: &PreparedRay) -> Option<(u32, f32, f32, f32)> {
        let mut stack: Vec<u64> = Vec::with_capacity(self.depth);
        self.traverse_with::<ANY, _>(r, &mut stack)
    }

    #[inline(always)]
    fn traverse_with<const ANY: bool, S: TraversalStack>(
        &self,
        r: &PreparedRay,
        stack: &mut S,
    ) -> Option<(u32, f32, f32, f32)> {
        let nodes = &self.cwbvh.nodes[..];
        let nr = node_test::NodeRay::new(r);
        let oct_inv4 = r.oct_inv4;
        let mut tmax = r.tmax;
        let mut best: Option<(u32, f32, f32, f32)> = None;

        // Node group: (child_base_idx, hits << 24 | imask); start at the root.
        let mut group_base = 0u32;
        let mut group_bits = 0x8000_0000u32;
        // Primitive group: (primitive_base_idx, 24-bit primitive mask).
        let mut prim_base = 0u32;
        let mut prim_bits = 0u32;
        loop {
            while prim_bits != 0 {
                let i = 31 - prim_bits.leading_zeros();
                prim_bits &= !(1u32 << i);
                let slot = prim_base + i;
                if let Some((t, b1, b2)) = self.intersect_slot(slot as usize, r, tmax) {
                    best = Some((slot, t, b1, b2));
                    if ANY {
                        return best;
                    }
                    tmax = t;
                }
            }
            if group_bits & 0xff00_0000 != 0 {
                let bits = group_bits;
                let child_bit = 31 - bits.leading_zeros();
                group_bits &= !(1u32 << child_bit);
                if group_bits & 0xff00_0000 != 0 {
                    stack.push((group_base as u64) << 32 | group_bits as u64);
                }
                // Undo the octant permutation to get the child slot, then count
                // the inner children before it (imask is in the low byte).
                let slot_index = (child_bit - 24) ^ (oct_inv4 & 0xff);
                let relative = (bits & !(u32::MAX << slot_index)).count_ones();
                let node = &nodes[(group_base + relative) as usize];
                let hits = node_test::hitmask(node, &nr, oct_inv4, tmax);
                group_base = node.child_base_idx;
                group_bits = (hits & 0xff00_0000) | node.imask as u32;
                prim_base = node.primitive_base_idx;
                prim_bits = hits & 0x00ff_ffff;
            } else {
                group_bits = 0;
            }
            if prim_bits == 0 && group_bits & 0xff00_0000 == 0 {
                match stack.pop() {
                    Some(e) => {
                        group_base = (e >> 32) as u32;
                        group_bits = e as u32;
                    }
                    None => break,
                }
            }
        }
        best
    }
}

/// Node levels on the longest path from the root (iterative: no recursion).
fn tree_depth(bvh: &CwBvh) -> usize {
    if bvh.nodes.is_empty() {
        return 0;
    }
    let mut max = 0;
    let mut todo = vec![(0u32, 1usize)];
    while let Some((index, level)) = todo.pop() {
        max = max.max(level);
        let node = &bvh.nodes[index as usize];
        for ch in 0..8 {
            if node.imask & (1 << ch) != 0 {
                todo.push((node.child_node_index(ch), level + 1));
            }
        }
    }
    max
}

trait TraversalStack {
    fn push(&mut self, entry: u64);
    fn pop(&mut self) -> Option<u64>;
}

/// The traversal stack for trees up to [`FIXED_STACK_DEPTH`] levels: one entry
/// per level below the root is enough, so it cannot overflow for them.
struct FixedStack {
    buf: [MaybeUninit<u64>; FIXED_STACK_DEPTH],
    len: usize,
}

impl TraversalStack for FixedStack {
    #[inline(always)]
    fn push(&mut self, entry: u64) {
        // Never taken (the depth was checked at build); a panic, not an overwrite.
        assert!(self.len < FIXED_STACK_DEPTH, "BVH traversal stack overflow");
        self.buf[self.len].write(entry);
        self.len += 1;
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<u64> {
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        // SAFETY: entries below `len` were written by `push`.
        Some(unsafe { self.buf[self.len].assume_init() })
    }
}

impl TraversalStack for Vec<u64> {
    #[inline(always)]
    fn push(&mut self, entry: u64) {
        Vec::push(self, entry);
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<u64> {
        Vec::pop(self)
    }
}

/// The conservative margin of the slab test: the per-axis slab offset is moved
/// out by `SLAB_SLACK · D · |inv_d|`, `D` bounding the origin–node distance.
/// The slab arithmetic errs by at most ~`8u·D·|inv_d|` (u = 2⁻²⁴) and the
/// quantisation by ~`u·D·|inv_d|`; the watertight triangle test's rounding moves
/// the ray by a few `u` times the origin–vertex distance. `32u` (≈1.9e-6 of the
/// distance) covers all of them with room to spare.
const SLAB_SLACK: f32 = 32.0 * f32::EPSILON * 0.5;

#[cfg(target_arch = "x86_64")]
use sse as node_test;

#[cfg(not(target_arch = "x86_64"))]
use scalar as node_test;

/// The scalar node test (the reference for the SSE one, and the fallback
/// on other targets). Same arithmetic, operation for operation.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
mod scalar {
    use super::{CwBvhNode, PreparedRay, SLAB_SLACK};

    pub(super) struct NodeRay {
        o: [f32; 3],
        inv: [f32; 3],
        /// `SLAB_SLACK · |inv_d|`, 0 for infinite components.
        slack: [f32; 3],
        neg: [bool; 3],
    }

    impl NodeRay {
        #[inline(always)]
        pub(super) fn new(r: &PreparedRay) -> NodeRay {
            let inv = r.inv_dir.to_array();
            NodeRay {
                o: r.origin.to_array(),
                inv,
                slack: inv.map(|i| if i.abs() < f32::INFINITY { i.abs() * SLAB_SLACK } else { 0.0 }),
                neg: inv.map(|i| i.is_sign_negative()),
            }
        }
    }

    /// obvhs's hit mask: inner children at `24 + (slot ^ octant)`, leaf
    /// primitives at their offset from `primitive_base_idx`.
    #[inline(always)]
    pub(super) fn hitmask(node: &CwBvhNode, nr: &NodeRay, oct_inv4: u32, tmax: f32) -> u32 {
        let e = node.e.map(|e| f32::from_bits((e as u32) << 23));
        let p = node.p.to_array();
        let mut rel = [0.0f32; 3];
        let mut a = [0.0f32; 3];
        let mut ev = [0.0f32; 3];
        let mut dist = 0.0f32;
        for k in 0..3 {
            rel[k] = p[k] - nr.o[k];
            a[k] = rel[k] * nr.inv[k];
            ev[k] = e[k] * nr.inv[k];
            dist = dist.max(rel[k].abs() + e[k] * 256.0);
        }
        let mut an = [0.0f32; 3];
        let mut af = [0.0f32; 3];
        for k in 0..3 {
            let err = dist * nr.slack[k];
            an[k] = a[k] - err;
            af[k] = a[k] + err;
        }
        let planes = [
            (&node.child_min_x, &node.child_max_x),
            (&node.child_min_y, &node.child_max_y),
            (&node.child_min_z, &node.child_max_z),
        ];
        let mut mask = 0u32;
        for ch in 0..8 {
            // NaN slab distances (0·∞) are ignored: f32::max/min return the
            // other operand, as SSE maxps/minps do with the accumulator second.
            let mut tn = 0.0f32;
            let mut tf = tmax;
            for k in (0..3).rev() {
                let (lo, hi) = planes[k];
                let (qn, qf) = if nr.neg[k] { (hi[ch], lo[ch]) } else { (lo[ch], hi[ch]) };
                let t_near = qn as f32 * ev[k] + an[k];
                let t_far = qf as f32 * ev[k] + af[k];
                tn = if t_near.is_nan() { tn } else { t_near.max(tn) };
                tf = if t_far.is_nan() { tf } else { t_far.min(tf) };
            }
            if tn <= tf {
                mask |= 1 << ch;
            }
        }
        super::combine(node, mask, oct_inv4)
    }
}

/// Turn the 8-bit mask of children hit into obvhs's node hit mask.
#[inline(always)]
fn combine(node: &CwBvhNode, mut mask: u32, oct_inv4: u32) -> u32 {
    let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
    let mut hits = 0u32;
    while mask != 0 {
        let shift = mask.trailing_zeros() * 8;
        mask &= mask - 1;
        let child_bits = (child_bits8 >> shift) as u32 & 0xff;
        let bit_index = (bit_index8 >> shift) as u32 & 0xff;
        hits |= child_bits << bit_index;
    }
    hits
}

/// The SSE node test: 8 children in two vectors of 4.
#[cfg(target_arch = "x86_64")]
mod sse {
    use std::arch::x86_64::*;
    use std::mem::offset_of;

    use super::{CwBvhNode, PreparedRay, SLAB_SLACK};

    const E_OFFSET: usize = offset_of!(CwBvhNode, e);
    const QX_OFFSET: usize = offset_of!(CwBvhNode, child_min_x);
    const QY_OFFSET: usize = offset_of!(CwBvhNode, child_min_y);
    const QZ_OFFSET: usize = offset_of!(CwBvhNode, child_min_z);
    // The layout the loads rely on: p (12 bytes) then e; each axis's 8 min
    // planes directly followed by its 8 max planes.
    const _: () = {
        assert!(offset_of!(CwBvhNode, p) == 0 && E_OFFSET == 12);
        assert!(offset_of!(CwBvhNode, child_max_x) == QX_OFFSET + 8);
        assert!(offset_of!(CwBvhNode, child_max_y) == QY_OFFSET + 8);
        assert!(offset_of!(CwBvhNode, child_max_z) == QZ_OFFSET + 8);
        assert!(QZ_OFFSET + 16 <= size_of::<CwBvhNode>());
    };

    pub(super) struct NodeRay {
        o: __m128,
        inv: __m128,
        /// `SLAB_SLACK · |inv_d|` in lanes 0..3 (0 for infinite components), 0 in lane 3.
        slack: __m128,
        /// All ones where the direction component is negative (swap near/far).
        swap: [__m128i; 3],
    }

    impl NodeRay {
        #[inline(always)]
        pub(super) fn new(r: &PreparedRay) -> NodeRay {
            let inv = r.inv_dir;
            let s = |i: f32| if i.abs() < f32::INFINITY { i.abs() * SLAB_SLACK } else { 0.0 };
            let m = |i: f32| if i.is_sign_negative() { -1 } else { 0 };
            // SAFETY: SSE2 is part of the x86_64 baseline.
            unsafe {
                NodeRay {
                    o: _mm_setr_ps(r.origin.x, r.origin.y, r.origin.z, 0.0),
                    inv: _mm_setr_ps(inv.x, inv.y, inv.z, 0.0),
                    slack: _mm_setr_ps(s(inv.x), s(inv.y), s(inv.z), 0.0),
                    swap: [_mm_set1_epi32(m(inv.x)), _mm_set1_epi32(m(inv.y)), _mm_set1_epi32(m(inv.z))],
                }
            }
        }
    }

    /// Near planes of 8 children in bytes 0..8, far planes in 8..16.
    #[inline(always)]
    unsafe fn planes(base: *const u8, offset: usize, swap: __m128i) -> __m128i {
        unsafe {
            let q = _mm_loadu_si128(base.add(offset).cast());
            let swapped = _mm_shuffle_epi32::<0b01_00_11_10>(q);
            _mm_xor_si128(q, _mm_and_si128(_mm_xor_si128(q, swapped), swap))
        }
    }

    /// Bytes → 4 + 4 floats (children 0..4 and 4..8) of the near and far planes.
    #[inline(always)]
    unsafe fn widen(q: __m128i) -> [__m128; 4] {
        unsafe {
            let z = _mm_setzero_si128();
            let near = _mm_unpacklo_epi8(q, z);
            let far = _mm_unpackhi_epi8(q, z);
            [
                _mm_cvtepi32_ps(_mm_unpacklo_epi16(near, z)),
                _mm_cvtepi32_ps(_mm_unpackhi_epi16(near, z)),
                _mm_cvtepi32_ps(_mm_unpacklo_epi16(far, z)),
                _mm_cvtepi32_ps(_mm_unpackhi_epi16(far, z)),
            ]
        }
    }

    #[inline(always)]
    pub(super) fn hitmask(node: &CwBvhNode, nr: &NodeRay, oct_inv4: u32, tmax: f32) -> u32 {
        // SAFETY: SSE2 is part of the x86_64 baseline; all loads are within the
        // 80-byte node (checked by the layout assertions above).
        let mask = unsafe {
            let base = (node as *const CwBvhNode).cast::<u8>();
            // Lane 3 of p and of the extent hold the bytes e[..] and imask;
            // they are masked out or never broadcast.
            let p = _mm_loadu_ps(base.cast::<f32>());
            let z = _mm_setzero_si128();
            let e8 = _mm_cvtsi32_si128(base.add(E_OFFSET).cast::<i32>().read_unaligned());
            let e32 = _mm_unpacklo_epi16(_mm_unpacklo_epi8(e8, z), z);
            let ext = _mm_castsi128_ps(_mm_slli_epi32::<23>(e32));
            let rel = _mm_sub_ps(p, nr.o);
            let a = _mm_mul_ps(rel, nr.inv);
            let ev = _mm_mul_ps(ext, nr.inv);
            // D = max_k |p_k − o_k| + 256·e_k, lanes 0..3 only.
            let xyz = _mm_castsi128_ps(_mm_setr_epi32(-1, -1, -1, 0));
            let abs = _mm_castsi128_ps(_mm_set1_epi32(0x7fff_ffff));
            let d = _mm_add_ps(_mm_and_ps(rel, abs), _mm_mul_ps(ext, _mm_set1_ps(256.0)));
            let d = _mm_and_ps(d, xyz);
            let d = _mm_max_ps(d, _mm_shuffle_ps::<0b01_00_11_10>(d, d));
            let d = _mm_max_ps(d, _mm_shuffle_ps::<0b10_11_00_01>(d, d));
            let err = _mm_mul_ps(d, nr.slack);
            let an = _mm_sub_ps(a, err);
            let af = _mm_add_ps(a, err);

            let [nx0, nx1, fx0, fx1] = widen(planes(base, QX_OFFSET, nr.swap[0]));
            let [ny0, ny1, fy0, fy1] = widen(planes(base, QY_OFFSET, nr.swap[1]));
            let [nz0, nz1, fz0, fz1] = widen(planes(base, QZ_OFFSET, nr.swap[2]));
            let (evx, evy, evz) = (
                _mm_shuffle_ps::<0x00>(ev, ev),
                _mm_shuffle_ps::<0x55>(ev, ev),
                _mm_shuffle_ps::<0xaa>(ev, ev),
            );
            let (anx, any, anz) = (
                _mm_shuffle_ps::<0x00>(an, an),
                _mm_shuffle_ps::<0x55>(an, an),
                _mm_shuffle_ps::<0xaa>(an, an),
            );
            let (afx, afy, afz) = (
                _mm_shuffle_ps::<0x00>(af, af),
                _mm_shuffle_ps::<0x55>(af, af),
                _mm_shuffle_ps::<0xaa>(af, af),
            );
            let t0 = _mm_setzero_ps();
            let t1 = _mm_set1_ps(tmax);
            // max/min(slab, acc): a NaN slab distance yields acc (ignored).
            let test = |nx, ny, nz, fx, fy, fz| {
                let tn = _mm_max_ps(_mm_add_ps(_mm_mul_ps(nz, evz), anz), t0);
                let tn = _mm_max_ps(_mm_add_ps(_mm_mul_ps(ny, evy), any), tn);
                let tn = _mm_max_ps(_mm_add_ps(_mm_mul_ps(nx, evx), anx), tn);
                let tf = _mm_min_ps(_mm_add_ps(_mm_mul_ps(fz, evz), afz), t1);
                let tf = _mm_min_ps(_mm_add_ps(_mm_mul_ps(fy, evy), afy), tf);
                let tf = _mm_min_ps(_mm_add_ps(_mm_mul_ps(fx, evx), afx), tf);
                _mm_movemask_ps(_mm_cmple_ps(tn, tf)) as u32
            };
            test(nx0, ny0, nz0, fx0, fy0, fz0) | test(nx1, ny1, nz1, fx1, fy1, fz1) << 4
        };
        super::combine(node, mask, oct_inv4)
    }
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersect::tests::Rng;
    use crate::intersect::{closest_hit_brute_force, occluded_brute_force, offset_ray_origin};
    use glam::{DMat4, DVec3, Quat};
    use proptest::prelude::*;

    fn tri(a: Vec3, b: Vec3, c: Vec3) -> Primitive {
        Primitive::Triangle([a, b, c])
    }

    /// Closest hit and occlusion agree with the brute force.
    fn check(bvh: &Bvh, prims: &[Primitive], ray: &Ray) -> Result<(), String> {
        let got = bvh.closest_hit(ray);
        let want = closest_hit_brute_force(prims, ray);
        match (got, want) {
            (None, None) => {}
            (Some(g), Some(w)) => {
                let close = (g.t - w.t).abs() <= 1e-5 * w.t;
                if g.prim != w.prim {
                    // Only an exact tie in t may pick another primitive.
                    if !close {
                        return Err(format!("ray {ray:?}: bvh {g:?} brute force {w:?}"));
                    }
                } else if !close || g.b1 != w.b1 || g.b2 != w.b2 {
                    return Err(format!("ray {ray:?}: bvh {g:?} brute force {w:?}"));
                }
            }
            (g, w) => return Err(format!("ray {ray:?}: bvh {g:?} brute force {w:?}")),
        }
        let (go, wo) = (bvh.occluded(ray), occluded_brute_force(prims, ray));
        if go != wo {
            return Err(format!("ray {ray:?}: occluded bvh {go} brute force {wo}"));
        }
        Ok(())
    }

    /// A random scene: triangles (some of them sharing edges), spheres, disks,
    /// in a box of size ~`scale` around `offset`.
    fn random_scene(rng: &mut Rng, n: usize, scale: f64, offset: DVec3) -> Vec<Primitive> {
        let mut prims = Vec::new();
        let p = |rng: &mut Rng| offset + DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)) * scale;
        while prims.len() < n {
            let c = p(rng);
            let s = scale * rng.log_range(1e-3, 0.5);
            match rng.u64() % 8 {
                0 => prims.push(Primitive::Sphere { center: c.as_vec3(), radius: s as f32 }),
                1 => {
                    let sc = DVec3::new(s, s * rng.range(0.1, 1.0), 1.0);
                    let to_world = DMat4::from_scale_rotation_translation(sc, rng.rotation(), c);
                    prims.push(Primitive::Disk { to_local: to_world.inverse().as_mat4() });
                }
                2 => {
                    // A quad: two triangles sharing a diagonal.
                    let (u, v) = (rng.unit() * s, rng.unit() * s);
                    let q = [c, c + u, c + u + v, c + v].map(|x| x.as_vec3());
                    prims.push(tri(q[0], q[1], q[2]));
                    prims.push(tri(q[0], q[2], q[3]));
                }
                _ => {
                    let v = [0, 1, 2].map(|_| (c + rng.unit() * s).as_vec3());
                    prims.push(tri(v[0], v[1], v[2]));
                }
            }
        }
        prims
    }

    /// Random rays: from anywhere, aimed at primitives, axis-aligned, with
    /// finite tmax.
    fn random_ray(rng: &mut Rng, prims: &[Primitive], scale: f64, offset: DVec3) -> Ray {
        let o = offset + rng.unit() * scale * rng.range(0.0, 2.0);
        let mut d = match (rng.u64() % 4, prims.is_empty()) {
            (0, _) | (_, true) => rng.unit(),
            _ => {
                let target = match prims[(rng.u64() % prims.len() as u64) as usize] {
                    Primitive::Triangle([a, b, c]) => {
                        let (u, v) = (rng.f64(), rng.f64());
                        let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
                        (1.0 - u - v) * a.as_dvec3() + u * b.as_dvec3() + v * c.as_dvec3()
                    }
                    Primitive::Sphere { center, radius } => center.as_dvec3() + rng.unit() * radius as f64,
                    Primitive::Disk { to_local } => to_local.as_dmat4().inverse().transform_point3(DVec3::new(rng.range(-0.7, 0.7), rng.range(-0.7, 0.7), 0.0)),
                };
                target - o
            }
        };
        if rng.u64() % 8 == 0 {
            // Zero direction components: infinite inverse direction.
            let k = (rng.u64() % 3) as usize;
            d[k] = 0.0;
            if rng.u64() % 2 == 0 {
                d[(k + 1) % 3] = 0.0;
            }
            if d == DVec3::ZERO {
                d.x = 1.0;
            }
        }
        let tmax = if rng.u64() % 3 == 0 { (rng.range(0.0, 3.0) * scale / d.length()) as f32 } else { f32::INFINITY };
        Ray::new(o.as_vec3(), d.as_vec3(), tmax)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        /// BVH closest hit == brute force (same primitive, same t) and
        /// occluded() == brute force, for random soups of triangles, spheres
        /// and disks at random scales, and random rays.
        #[test]
        fn bvh_matches_brute_force(seed in any::<u64>(), n in 0usize..120, log_scale in -4.0f64..4.0, far in any::<bool>()) {
            let mut rng = Rng(seed);
            let scale = 10f64.powf(log_scale);
            let offset = if far { rng.unit() * scale * rng.log_range(1.0, 1e3) } else { DVec3::ZERO };
            let prims = random_scene(&mut rng, n, scale, offset);
            let bvh = Bvh::build(&prims);
            for _ in 0..64 {
                let ray = random_ray(&mut rng, &prims, scale, offset);
                if let Err(e) = check(&bvh, &prims, &ray) {
                    return Err(TestCaseError::fail(e));
                }
            }
        }
    }

    #[test]
    fn bvh_matches_brute_force_on_a_larger_scene() {
        let mut rng = Rng(11);
        let prims = random_scene(&mut rng, 5000, 10.0, DVec3::ZERO);
        let bvh = Bvh::build(&prims);
        assert!(bvh.depth() > 2 && bvh.node_count() > 100, "{bvh:?}");
        for _ in 0..20000 {
            let ray = random_ray(&mut rng, &prims, 10.0, DVec3::ZERO);
            check(&bvh, &prims, &ray).unwrap();
        }
    }

    /// Geometry 1e-4 units across: hits at t < 1e-4 are found (obvhs's own
    /// traversal, which clamps the node entry distance at 1e-4, misses them).
    #[test]
    fn tiny_scene_hits_below_1e4() {
        let s = 1e-4f32;
        let prims = [
            tri(Vec3::new(-s, -s, 0.0), Vec3::new(s, -s, 0.0), Vec3::new(0.0, s, 0.0)),
            tri(Vec3::new(-s, -s, s), Vec3::new(s, -s, s), Vec3::new(0.0, s, s)),
            Primitive::Sphere { center: Vec3::new(3.0 * s, 0.0, 0.0), radius: 0.5 * s },
        ];
        let bvh = Bvh::build(&prims);
        // Between the two triangles, 0.3e-4 above the lower one.
        let o = Vec3::new(0.0, 0.0, 0.3 * s);
        let h = bvh.closest_hit(&Ray::infinite(o, -Vec3::Z)).unwrap();
        assert_eq!(h.prim, 0);
        assert!((h.t - 0.3 * s).abs() < 1e-3 * s);
        let h = bvh.closest_hit(&Ray::infinite(o, Vec3::Z)).unwrap();
        assert_eq!(h.prim, 1);
        assert!((h.t - 0.7 * s).abs() < 1e-3 * s);
        let h = bvh.closest_hit(&Ray::infinite(Vec3::new(3.0 * s, 0.0, 0.0), Vec3::X)).unwrap();
        assert_eq!(h.prim, 2);
        assert!((h.t - 0.5 * s).abs() < 1e-3 * s);
        assert!(bvh.occluded(&Ray::infinite(o, -Vec3::Z)));

        // obvhs 0.4's own traversal over the same tree misses the hit at 3e-5.
        let r = PreparedRay::new(&Ray::infinite(o, -Vec3::Z)).unwrap();
        let cw = bvh.cwbvh();
        let mut hit = obvhs::ray::RayHit::none();
        let ray = obvhs::ray::Ray::new_inf(o.into(), (-Vec3::Z).into());
        let found = cw.ray_traverse(ray, &mut hit, |ray, slot| {
            bvh.intersect_slot(slot, &r, ray.tmax).map_or(f32::INFINITY, |h| h.0)
        });
        assert!(!found, "obvhs's traversal now finds hits below its 1e-4 EPSILON");

        // And a random tiny scene agrees with the brute force.
        let mut rng = Rng(12);
        let prims = random_scene(&mut rng, 300, 1e-4, DVec3::ZERO);
        let bvh = Bvh::build(&prims);
        for _ in 0..5000 {
            check(&bvh, &prims, &random_ray(&mut rng, &prims, 1e-4, DVec3::ZERO)).unwrap();
        }
    }

    #[test]
    fn shadow_rays_exclude_tmax() {
        let quad = |z: f32| {
            let q = [Vec3::new(-1.0, -1.0, z), Vec3::new(1.0, -1.0, z), Vec3::new(1.0, 1.0, z), Vec3::new(-1.0, 1.0, z)];
            [tri(q[0], q[1], q[2]), tri(q[0], q[2], q[3])]
        };
        let mut prims = quad(0.0).to_vec();
        prims.extend(quad(2.0));
        let bvh = Bvh::build(&prims);
        let o = Vec3::new(0.3, 0.2, 1.0);
        // The "light" is the quad at z = 2, distance 1: not a blocker at tmax.
        assert!(!bvh.occluded(&Ray::new(o, Vec3::Z, 1.0)));
        assert!(bvh.occluded(&Ray::new(o, Vec3::Z, 1.0f32.next_up())));
        assert!(bvh.closest_hit(&Ray::new(o, Vec3::Z, 1.0)).is_none());
        assert!(bvh.occluded(&Ray::new(o, Vec3::Z * 0.5, 3.0)));
        // From a point on the lower quad, offset, towards the upper: blocked only by it.
        let p = Vec3::new(0.3, 0.2, 0.0);
        let o = offset_ray_origin(p, Vec3::Z);
        assert!(!bvh.occluded(&Ray::new(o, Vec3::new(0.0, 0.0, 2.0) - o, 1.0)));
        let h = bvh.closest_hit(&Ray::infinite(o, Vec3::Z)).unwrap();
        assert!(h.prim >= 2 && (h.t - 2.0).abs() < 1e-4, "{h:?}");
    }

    #[test]
    fn misses_empty_and_invalid() {
        let empty = Bvh::build(&[]);
        assert_eq!((empty.node_count(), empty.depth(), empty.primitive_count()), (0, 0, 0));
        let ray = Ray::infinite(Vec3::ZERO, Vec3::X);
        assert!(empty.closest_hit(&ray).is_none() && !empty.occluded(&ray));

        // Only non-finite primitives: also empty.
        let bad = [tri(Vec3::ZERO, Vec3::X, Vec3::splat(f32::NAN)), Primitive::Sphere { center: Vec3::ZERO, radius: f32::INFINITY }];
        let b = Bvh::build(&bad);
        assert_eq!(b.node_count(), 0);
        assert!(b.closest_hit(&ray).is_none());

        // One primitive; a ray that misses everything.
        let one = [Primitive::Sphere { center: Vec3::new(5.0, 0.0, 0.0), radius: 1.0 }];
        let b = Bvh::build(&one);
        assert!(b.node_count() >= 1 && b.depth() >= 1);
        assert_eq!(b.closest_hit(&ray).unwrap().prim, 0);
        assert!(b.closest_hit(&Ray::infinite(Vec3::ZERO, -Vec3::X)).is_none());
        assert!(b.closest_hit(&Ray::infinite(Vec3::new(0.0, 2.0, 0.0), Vec3::X)).is_none());

        // NaN/infinite rays against a real tree: no hit, no panic, no loop.
        let mut rng = Rng(13);
        let prims = random_scene(&mut rng, 500, 1.0, DVec3::ZERO);
        let b = Bvh::build(&prims);
        let (nan, inf) = (f32::NAN, f32::INFINITY);
        for ray in [
            Ray::infinite(Vec3::new(nan, 0.0, 0.0), Vec3::X),
            Ray::infinite(Vec3::ZERO, Vec3::new(nan, nan, nan)),
            Ray::infinite(Vec3::ZERO, Vec3::new(1.0, nan, 0.0)),
            Ray::infinite(Vec3::new(0.0, inf, 0.0), Vec3::X),
            Ray::infinite(Vec3::ZERO, Vec3::new(inf, 0.0, 0.0)),
            Ray::infinite(Vec3::ZERO, Vec3::ZERO),
            Ray::new(Vec3::ZERO, Vec3::X, nan),
            Ray::new(Vec3::ZERO, Vec3::X, -1.0),
        ] {
            assert!(b.closest_hit(&ray).is_none(), "{ray:?}");
            assert!(!b.occluded(&ray), "{ray:?}");
        }
    }

    /// Every slot maps back to its primitive, and the build is deterministic.
    #[test]
    fn slots_map_back_and_build_is_deterministic() {
        let mut rng = Rng(14);
        let mut prims = random_scene(&mut rng, 3000, 1.0, DVec3::ZERO);
        prims.insert(17, tri(Vec3::ZERO, Vec3::X, Vec3::splat(f32::NAN))); // left out
        let a = Bvh::build(&prims);
        let b = Bvh::build(&prims);
        assert!(a.cwbvh() == b.cwbvh());
        assert_eq!(a.primitive_count(), prims.len() - 1);
        let mut seen = vec![false; prims.len()];
        for (slot, &p) in a.cwbvh().primitive_indices.iter().enumerate() {
            assert!(!seen[p as usize]);
            seen[p as usize] = true;
            let mut disks = Vec::new();
            let expect = SlotPrim::new(&prims[p as usize], &mut disks);
            if a.slots[slot].kind() != KIND_DISK {
                assert_eq!(a.slots[slot].v.map(|r| r.map(f32::to_bits)), expect.v.map(|r| r.map(f32::to_bits)));
            } else {
                let Primitive::Disk { to_local } = prims[p as usize] else { panic!() };
                assert_eq!(a.disks[a.slots[slot].v[1][0].to_bits() as usize], to_local);
            }
        }
        assert!(!seen[17]);
        a.cwbvh().validate(&a.cwbvh().primitive_indices.iter().map(|&p| {
            let (lo, hi) = primitive_bounds(&prims[p as usize]).unwrap();
            Aabb::new(lo.into(), hi.into())
        }).collect::<Vec<_>>(), true);
    }

    /// The SSE node test equals the scalar one, child for child.
    #[test]
    fn sse_node_test_matches_scalar() {
        let mut rng = Rng(15);
        let prims = random_scene(&mut rng, 2000, 1.0, DVec3::new(3.0, -2.0, 1.0));
        let bvh = Bvh::build(&prims);
        for i in 0..3000 {
            let ray = random_ray(&mut rng, &prims, 1.0, DVec3::new(3.0, -2.0, 1.0));
            let r = PreparedRay::new(&ray).unwrap();
            let tmax = if i % 2 == 0 { r.tmax } else { rng.range(0.0, 2.0) as f32 };
            let s = scalar::NodeRay::new(&r);
            let v = node_test::NodeRay::new(&r);
            for node in &bvh.cwbvh().nodes {
                assert_eq!(scalar::hitmask(node, &s, r.oct_inv4, tmax), node_test::hitmask(node, &v, r.oct_inv4, tmax), "{ray:?}");
            }
        }
    }

    /// The heap stack (for trees deeper than the fixed stack) gives the same
    /// answers; and a degenerate input (many identical and nested primitives)
    /// builds, reports its depth, and traverses correctly.
    #[test]
    fn deep_and_degenerate_trees() {
        let mut prims = Vec::new();
        for i in 0..2000 {
            // Nested spheres growing geometrically, and identical triangles.
            prims.push(Primitive::Sphere { center: Vec3::ZERO, radius: 1.01f32.powi(i) * 1e-3 });
            prims.push(tri(Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0), Vec3::new(1.0, 0.0, 1.0)));
        }
        let bvh = Bvh::build(&prims);
        eprintln!("degenerate: {bvh:?}");
        let mut rng = Rng(16);
        for _ in 0..2000 {
            let ray = random_ray(&mut rng, &prims, 1.0, DVec3::ZERO);
            check(&bvh, &prims, &ray).unwrap();
            if let Some(r) = PreparedRay::new(&ray) {
                let mut heap: Vec<u64> = Vec::new();
                let fixed = bvh.traverse::<false>(&r);
                assert_eq!(bvh.traverse_with::<false, _>(&r, &mut heap), fixed);
                assert!(heap.capacity() <= bvh.depth().max(4), "stack grew beyond the depth");
            }
        }
    }

    /// No cracks through the tree either: rays aimed exactly at the shared
    /// vertices and edges of a fine triangulated grid (where the leaf boxes
    /// touch) always hit, from any direction within 80° of the normal.
    #[test]
    fn bvh_is_watertight() {
        let mut rng = Rng(18);
        for case in 0..6 {
            let n = 64;
            let rot = rng.rotation();
            let s = rng.log_range(1e-3, 1e3);
            let off = rng.unit() * s * rng.log_range(1.0, 1e3);
            let axis_aligned = case < 2;
            let m = |x: f64, y: f64| {
                let p = DVec3::new(x, y, 0.0) * s;
                (if axis_aligned { p } else { rot * p + off }).as_vec3()
            };
            let mut verts = Vec::new();
            for j in 0..=n {
                for i in 0..=n {
                    verts.push(m(i as f64, j as f64));
                }
            }
            let v = |i: usize, j: usize| verts[j * (n + 1) + i];
            let mut prims = Vec::new();
            for j in 0..n {
                for i in 0..n {
                    prims.push(tri(v(i, j), v(i + 1, j), v(i + 1, j + 1)));
                    prims.push(tri(v(i, j), v(i + 1, j + 1), v(i, j + 1)));
                }
            }
            let bvh = Bvh::build(&prims);
            let normal = if axis_aligned { DVec3::Z } else { rot * DVec3::Z };
            for k in 0..20000 {
                let (i, j) = (1 + (rng.u64() % (n as u64 - 2)) as usize, 1 + (rng.u64() % (n as u64 - 2)) as usize);
                let target = match k % 3 {
                    0 => v(i, j),
                    1 => 0.5 * (v(i, j) + v(i + 1, j)),
                    _ => 0.5 * (v(i, j) + v(i + 1, j + 1)),
                };
                let dir = rng.hemisphere(normal, 0.17) * if k % 2 == 0 { 1.0 } else { -1.0 };
                let (o, d) = if axis_aligned && k % 4 < 2 {
                    // Exactly along an axis through an exact vertex/edge point.
                    let sign = if k % 8 < 4 { 1.0 } else { -1.0 };
                    (target + Vec3::Z * sign * (s as f32), -Vec3::Z * sign)
                } else {
                    let o = (target.as_dvec3() + dir * s * rng.log_range(0.1, 100.0)).as_vec3();
                    (o, target - o)
                };
                let ray = Ray::infinite(o, d);
                assert!(bvh.closest_hit(&ray).is_some(), "crack: case {case} {ray:?}");
                assert!(bvh.occluded(&ray), "crack: case {case} {ray:?}");
            }
        }
    }

    fn assets() -> std::path::PathBuf {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        [root.join("../shared/assets"), root.join("../../shared/assets")]
            .into_iter()
            .find(|p| p.join("bunny.obj").exists())
            .expect("shared/assets with bunny.obj not found beside the project")
    }

    fn load_obj(path: &std::path::Path) -> Vec<Primitive> {
        let (models, _) = tobj::load_obj(path, &tobj::LoadOptions { triangulate: true, ..Default::default() }).unwrap();
        let mut prims = Vec::new();
        for m in &models {
            let p = &m.mesh.positions;
            let v = |i: u32| Vec3::new(p[3 * i as usize], p[3 * i as usize + 1], p[3 * i as usize + 2]);
            prims.extend(m.mesh.indices.chunks_exact(3).map(|t| tri(v(t[0]), v(t[1]), v(t[2]))));
        }
        prims
    }

    /// The bunny with a sphere and a disk: BVH == brute force, and shadow rays
    /// from offset hit points agree too.
    #[test]
    fn bunny_matches_brute_force() {
        let mut prims = load_obj(&assets().join("bunny.obj"));
        assert_eq!(prims.len(), 3674);
        prims.push(Primitive::Sphere { center: Vec3::new(6.0, 2.0, 0.0), radius: 1.5 });
        prims.push(Primitive::Disk { to_local: Mat4::from_scale_rotation_translation(Vec3::splat(20.0), Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2), Vec3::ZERO).inverse() });
        let bvh = Bvh::build(&prims);
        let mut rng = Rng(17);
        let center = DVec3::new(0.0, 5.0, 0.0);
        for _ in 0..3000 {
            let ray = random_ray(&mut rng, &prims, 8.0, center);
            check(&bvh, &prims, &ray).unwrap();
            if let Some(h) = bvh.closest_hit(&ray) {
                if let Primitive::Triangle([a, b, c]) = prims[h.prim as usize] {
                    let p = (1.0 - h.b1 - h.b2) * a + h.b1 * b + h.b2 * c;
                    let mut ng = (b - a).cross(c - a).normalize();
                    if ng.dot(ray.dir) > 0.0 {
                        ng = -ng;
                    }
                    let o = offset_ray_origin(p, ng);
                    let light = Vec3::new(3.0, 20.0, 5.0);
                    let shadow = Ray::new(o, light - o, 1.0);
                    assert_eq!(bvh.occluded(&shadow), occluded_brute_force(&prims, &shadow));
                    let bounce = Ray::infinite(o, (ng.as_dvec3() + rng.unit()).as_vec3());
                    check(&bvh, &prims, &bounce).unwrap();
                    if let Some(h2) = bvh.closest_hit(&bounce) {
                        assert!(h2.prim != h.prim, "self-intersection {h:?} {h2:?}");
                    }
                }
            }
        }
    }
}
