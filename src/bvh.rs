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
//! most 3 primitives per leaf). The build is deterministic: the same input
//! gives the same tree run after run, also with obvhs's `parallel` feature
//! (rayon) and for any number of threads (checked on the kitchen and the
//! dragon; the feature changes the tree slightly, and speeds up the dragon's
//! build by ~15% on 2 cores). Spheres and disks share the tree with the
//! triangles through their boxes ([`primitive_bounds`]).
//!
//! The primitives are then copied into *slot order* (the order of
//! `primitive_indices`, which is the order the leaves reference) in blocks of
//! 4 slots laid out SoA (`Block`), so the up to 3 primitives of a leaf, and the
//! leaves of one node, are contiguous and are tested 4 at a time;
//! `primitive_indices` is rewritten to map a slot to the caller's primitive
//! index, which is what [`Hit::prim`] reports.
//!
//! # Why not obvhs's traversal
//!
//! obvhs 0.4's `CwBvh::ray_traverse*` (the `traverse!` macro with
//! `CwBvhNode::intersect_ray_simd`) is not used because:
//! * its node test clamps the entry distance to an absolute `EPSILON = 1e-4`
//!   and ignores the ray's `tmin`, so every hit closer than 1e-4 is missed,
//!   whatever the scene's scale (the test `tiny_scene_hits_below_1e4` shows it);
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
//! first hit. The primitives of the group are tested per block of 4 slots with
//! the SIMD version of the watertight test (`triangles`), bit-identical to the
//! scalar one. Per ray, everything that does not depend on the node is
//! computed once ([`PreparedRay`]: inverse direction, octant, the watertight
//! test's axis permutation and shear; their broadcasts; the node test's slack
//! and near/far plane offsets); nothing is allocated.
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
//! The 8 child boxes are tested at once: with SSE2 on x86_64 (4 children a
//! vector), or, where the CPU has AVX2 and FMA and the process's width
//! (`cpu::Width::chosen`) allows it (see [`Bvh::set_width`]), with AVX2 (8 a vector, fused multiply-adds), or with
//! scalar code on other targets; all three are the same test. The quantised
//! planes are widened from bytes to floats, reading each axis's near planes
//! (the max planes for a negative direction component) and far planes at
//! per-ray offsets, and the slab distances are `q·(e·inv_d) + (p − o)·inv_d`
//! with `p` the node origin and `e` its power-of-two grid step. The entry
//! distance is clamped at **0** (not 1e-4) and the exit distance at the current
//! closest hit (`tmax`). The mask of children hit becomes obvhs's hit mask
//! (near-to-far bits for the inner children, primitive bits for the leaves).
//!
//! The test is conservative: the per-axis `(p − o)·inv_d` is moved out by
//! `32·u·D·|inv_d|` (`u` the unit roundoff) with `D` a bound on the distance
//! from the ray origin to the scene's boxes (`SLAB_SLACK`), which covers the
//! rounding of the slab arithmetic, of the build's quantisation and of the
//! watertight triangle test, so the box of a hit the triangle test reports is
//! never culled — without it, rays through shared vertices and edges that lie
//! on box faces fall through (the test `bvh_is_watertight`). Infinite inverse
//! directions (zero direction components) are allowed: the resulting
//! `0·∞ = NaN` slab distances are ignored by the order of the `min`/`max`
//! operands (`minps`/`maxps` return the second operand when either is NaN),
//! which makes a box closed for a ray that lies in its face.

use std::mem::MaybeUninit;

use crate::cpu::{Avx2, Width};

use glam::{Mat4, Vec3};
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::reinsertion::ReinsertionOptimizer,
    cwbvh::{CwBvh, bvh2_to_cwbvh::bvh2_to_cwbvh, node::CwBvhNode},
    ploc::PlocBuilder,
};

use crate::intersect::{
    Hit, PreparedRay, Primitive, Ray, disk, intersect_triangle, primitive_bounds, sphere,
};

mod packet;
pub use packet::PACKET_SIZE;

/// Trees at most this deep (node levels, root = 1) use the fixed stack.
const FIXED_STACK_DEPTH: usize = 64;

const KIND_TRIANGLE: u32 = 0;
const KIND_SPHERE: u32 = 1;
const KIND_DISK: u32 = 2;

/// Four consecutive BVH slots in SoA layout, `v[vertex][axis][lane]`, lane
/// `i` holding slot `4·block + i`, so the up to 3 primitives of a leaf (and
/// the leaves of one node) are tested together, 4 triangles an SSE vector. A
/// triangle fills its 9 floats; a sphere has its center in `v[0][..][i]` and
/// radius in `v[1][0][i]`; a disk its index in `Bvh::disks` (as a float) in
/// `v[1][0][i]`. Lanes past the last slot are NaN.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
struct Block {
    v: [[[f32; 4]; 3]; 3],
}

impl Block {
    const NAN: Block = Block {
        v: [[[f32::NAN; 4]; 3]; 3],
    };

    /// Lane `lane` of vertex `vertex` as `[x, y, z, 0]`.
    #[inline(always)]
    fn vertex(&self, vertex: usize, lane: usize) -> [f32; 4] {
        let v = &self.v[vertex];
        [v[0][lane], v[1][lane], v[2][lane], 0.0]
    }
}

/// A BVH over triangles, spheres and disks. See the module documentation.
#[derive(Clone)]
pub struct Bvh {
    /// `primitive_indices` maps a slot to the caller's primitive index.
    cwbvh: CwBvh,
    /// The primitives in slot order, 4 slots a block.
    blocks: Vec<Block>,
    /// Per block, 2 bits per lane: the kind (`KIND_*`) of each slot.
    kinds: Vec<u8>,
    /// Whether any slot is not a triangle (else `kinds` is never read).
    has_others: bool,
    disks: Vec<Mat4>,
    /// Node levels on the longest root-to-leaf path (root only = 1; empty = 0).
    depth: usize,
    /// Run the AVX2 + FMA traversal: the token that proves the CPU has
    /// what it is compiled for, or `None` for the SSE2 (or scalar) one.
    avx2: Option<Avx2>,
}

impl std::fmt::Debug for Bvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bvh")
            .field("primitives", &self.cwbvh.primitive_indices.len())
            .field("nodes", &self.cwbvh.nodes.len())
            .field("depth", &self.depth)
            .field("avx2", &self.avx2)
            .finish()
    }
}

impl Bvh {
    /// Build the BVH over `prims` (world space). Primitives without finite
    /// bounds ([`primitive_bounds`] is `None`) are left out and never hit. An
    /// empty list gives a BVH that hits nothing. Deterministic.
    ///
    /// # Panics
    /// With `u32::MAX` primitives or more, or 2²⁴ disks or more.
    pub fn build(prims: &[Primitive]) -> Bvh {
        assert!(
            prims.len() < u32::MAX as usize,
            "too many primitives for a BVH"
        );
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
                blocks: Vec::new(),
                kinds: Vec::new(),
                has_others: false,
                disks: Vec::new(),
                depth: 0,
                avx2: None,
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

        let n = cwbvh.primitive_indices.len();
        let mut blocks = vec![Block::NAN; n.div_ceil(4)];
        let mut kinds = vec![0u8; n.div_ceil(4)];
        let mut disks = Vec::new();
        for (slot, index) in cwbvh.primitive_indices.iter_mut().enumerate() {
            *index = ids[*index as usize];
            let (b, l) = (slot / 4, slot % 4);
            let v = &mut blocks[b].v;
            let kind = match prims[*index as usize] {
                Primitive::Triangle(t) => {
                    for (vertex, p) in t.iter().enumerate() {
                        for k in 0..3 {
                            v[vertex][k][l] = p[k];
                        }
                    }
                    KIND_TRIANGLE
                }
                Primitive::Sphere { center, radius } => {
                    for k in 0..3 {
                        v[0][k][l] = center[k];
                    }
                    v[1][0][l] = radius;
                    KIND_SPHERE
                }
                Primitive::Disk { to_local } => {
                    // As a float value, not bits: a denormal would slow the
                    // SIMD triangle test that also reads this lane.
                    assert!(disks.len() < 1 << 24, "too many disks for a BVH");
                    v[1][0][l] = disks.len() as f32;
                    disks.push(to_local);
                    KIND_DISK
                }
            };
            kinds[b] |= (kind as u8) << (2 * l);
        }
        let has_others = kinds.iter().any(|&k| k != 0);
        let depth = tree_depth(&cwbvh);
        Bvh {
            cwbvh,
            blocks,
            kinds,
            has_others,
            disks,
            depth,
            avx2: Avx2::chosen(),
        }
    }

    /// Runs the traversal at `width`, as far as the CPU allows: AVX2 (with
    /// FMA) for `Width::Avx2` and `Width::Avx512` (the BVH has no 16-lane
    /// kernel), the SSE2 one (the scalar one off x86_64) for
    /// `Width::Scalar`. Returns the width that now runs. Every width gives
    /// the same hits, bit for bit; this exists for comparing them. A BVH is
    /// built at [`Width::chosen`].
    pub fn set_width(&mut self, width: Width) -> Width {
        self.avx2 = if width >= Width::Avx2 {
            Avx2::detect()
        } else {
            None
        };
        self.width()
    }

    /// The width the traversal runs at (see [`Bvh::set_width`]).
    pub fn width(&self) -> Width {
        if self.avx2.is_some() {
            Width::Avx2
        } else {
            Width::Scalar
        }
    }

    /// The AVX2 token where the AVX2 traversal runs: the local mode's
    /// 8-point shading follows it, so that one switch selects all the SIMD
    /// paths.
    pub fn avx2(&self) -> Option<Avx2> {
        self.avx2
    }

    /// The nearest hit with `0 < t < ray.tmax`, or `None` (also for a ray with
    /// a NaN or infinite origin or direction, a zero direction, or `tmax ≤ 0`).
    /// Between hits at exactly the same `t` the one found first wins.
    // Never inlined (nor is `occluded`): benches/overhead.sh counts the
    // instructions inside these two, and with both traversals out of line
    // (`traverse_avx2`, `traverse_baseline`) LLVM inlined them into the
    // renderer.
    #[inline(never)]
    pub fn closest_hit(&self, ray: &Ray) -> Option<Hit> {
        self.traverse::<false>(ray).map(|h| self.slot_hit(h))
    }

    /// A traversal's `(slot, t, b1, b2)` as the caller's [`Hit`].
    #[inline(always)]
    fn slot_hit(&self, (slot, t, b1, b2): (u32, f32, f32, f32)) -> Hit {
        Hit {
            t,
            prim: self.cwbvh.primitive_indices[slot as usize],
            b1,
            b2,
        }
    }

    /// Whether anything is hit with `0 < t < ray.tmax` (`tmax` excluded: a
    /// shadow ray to a light at distance `tmax` is not blocked by the light's
    /// own surface there). Stops at the first blocker found.
    #[inline(never)]
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.traverse::<true>(ray).is_some()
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
        self.cwbvh.primitive_indices.len()
    }

    /// The underlying CWBVH. Its `primitive_indices[slot]` is the caller's
    /// primitive index of the primitive in BVH slot `slot` (the id obvhs's
    /// traversal hands its intersection closure).
    pub fn cwbvh(&self) -> &obvhs::cwbvh::CwBvh {
        &self.cwbvh
    }

    /// Intersect the primitive in BVH slot `slot` for `0 < t < tmax`:
    /// `(t, b1, b2)`. For running other traversals (e.g. obvhs's own, as a
    /// benchmark baseline) over [`Bvh::cwbvh`] with the same primitive tests
    /// (scalar; the traversal tests a leaf's triangles 4 at a time, with the
    /// same arithmetic).
    #[inline(always)]
    pub fn intersect_slot(
        &self,
        slot: usize,
        r: &PreparedRay,
        tmax: f32,
    ) -> Option<(f32, f32, f32)> {
        let (b, l) = (slot / 4, slot % 4);
        let blk = &self.blocks[b];
        if !self.has_others || (self.kinds[b] >> (2 * l)) & 3 == KIND_TRIANGLE as u8 {
            intersect_triangle(
                r,
                &blk.vertex(0, l),
                &blk.vertex(1, l),
                &blk.vertex(2, l),
                tmax,
            )
        } else {
            self.intersect_other(b, l, &Ray::new(r.origin, r.dir, r.tmax), tmax)
        }
    }

    /// A sphere or disk slot (block `b`, lane `l`). Takes the plain ray (its
    /// origin and direction are all these tests read), so that the
    /// traversal's [`PreparedRay`] can stay in registers.
    #[inline(never)]
    fn intersect_other(&self, b: usize, l: usize, ray: &Ray, tmax: f32) -> Option<(f32, f32, f32)> {
        let v = &self.blocks[b].v;
        let (o, d) = (ray.origin, ray.dir);
        let t = match ((self.kinds[b] >> (2 * l)) & 3) as u32 {
            KIND_SPHERE => sphere(
                o,
                d,
                Vec3::new(v[0][0][l], v[0][1][l], v[0][2][l]),
                v[1][0][l],
                tmax,
            ),
            KIND_DISK => disk(o, d, &self.disks[v[1][0][l] as usize], tmax),
            _ => unreachable!("not a sphere or disk"),
        };
        t.map(|t| (t, 0.0, 0.0))
    }

    /// The closest hit `(lane, t, b1, b2)` with `t < tmax` among the `lanes`
    /// (4-bit mask) of block `b`.
    #[inline(always)]
    fn intersect_block(
        &self,
        b: usize,
        mut lanes: u32,
        ray: &Ray,
        r: &PreparedRay,
        tr: &triangles::TriRay,
        mut tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        let mut best = None;
        if self.has_others {
            let k = self.kinds[b] as u32;
            let others = (0..4)
                .filter(|l| (k >> (2 * l)) & 3 != 0)
                .fold(0, |m, l| m | 1 << l)
                & lanes;
            lanes &= !others;
            let mut o = others;
            while o != 0 {
                let l = o.trailing_zeros();
                o &= o - 1;
                if let Some((t, b1, b2)) = self.intersect_other(b, l as usize, ray, tmax) {
                    best = Some((l, t, b1, b2));
                    tmax = t;
                }
            }
        }
        if lanes != 0
            && let Some(h) = triangles::block(&self.blocks[b], lanes, ray, r, tr, tmax)
        {
            best = Some(h);
        }
        best
    }

    /// Whether the `n` blocks from block `b` hold only triangles.
    #[inline(always)]
    fn triangles_only(&self, b: usize, n: usize) -> bool {
        !self.has_others || self.kinds[b..b + n].iter().all(|&k| k == 0)
    }

    /// The closest hit `(lane, t, b1, b2)` with `t < tmax` among the `lanes`
    /// (8-bit mask: bits 0..4 block `b`, bits 4..8 block `b + 1`) of two
    /// blocks of triangles, tested in one 8-lane AVX2 vector. The same result
    /// as `intersect_block` on block `b`, then on block `b + 1` with `tmax`
    /// lowered to the first one's hit (the first one's hit wins ties).
    /// Only called from the AVX2 traversal.
    #[inline(always)]
    fn intersect_pair<const ANY: bool>(
        &self,
        b: usize,
        lanes: u32,
        ray: &Ray,
        r: &PreparedRay,
        tr: &triangles::TriRay,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        #[cfg(target_arch = "x86_64")]
        {
            let pair = &self.blocks[b..b + 2];
            // SAFETY: only reached from `traverse_avx2`, i.e. where the CPU
            // has AVX2 and FMA.
            unsafe { triangles::avx2::pair::<ANY>(&pair[0], &pair[1], lanes, ray, r, tr, tmax) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (b, lanes, ray, r, tr, tmax);
            unreachable!("no AVX2 traversal off x86_64")
        }
    }

    /// Closest hit (`ANY = false`) or first hit (`ANY = true`) in slot terms.
    #[inline(always)]
    fn traverse<const ANY: bool>(&self, ray: &Ray) -> Option<(u32, f32, f32, f32)> {
        if self.cwbvh.nodes.is_empty() {
            return None;
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2.is_some() {
            // SAFETY: the `Avx2` token proves the CPU has all the features
            // `traverse_avx2` is compiled for.
            return unsafe { self.traverse_avx2::<ANY>(ray) };
        }
        self.traverse_baseline::<ANY>(ray)
    }

    /// The traversal without AVX2 (SSE2 on x86_64). Out of line there, as
    /// `traverse_avx2` is: inlined, it gave `closest_hit` and `occluded`
    /// the stack frame and saved registers of a traversal, which every ray
    /// paid, those that take `traverse_avx2` too.
    #[cfg_attr(target_arch = "x86_64", inline(never))]
    #[cfg_attr(not(target_arch = "x86_64"), inline(always))]
    fn traverse_baseline<const ANY: bool>(&self, ray: &Ray) -> Option<(u32, f32, f32, f32)> {
        self.traverse_ray::<ANY, false>(ray)
    }

    /// The traversal compiled for AVX2 + FMA (everything inlined into it,
    /// the ray's preparation too: its constants stay in registers), and for
    /// the bit instructions every AVX2 CPU also has (POPCNT, LZCNT, BMI1/2:
    /// one instruction for the child index's popcount instead of five,
    /// shifts without moves).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,popcnt,lzcnt,bmi1,bmi2")]
    unsafe fn traverse_avx2<const ANY: bool>(&self, ray: &Ray) -> Option<(u32, f32, f32, f32)> {
        self.traverse_ray::<ANY, true>(ray)
    }

    #[inline(always)]
    fn traverse_ray<const ANY: bool, const AVX2: bool>(
        &self,
        ray: &Ray,
    ) -> Option<(u32, f32, f32, f32)> {
        let r = PreparedRay::new(ray)?;
        self.traverse_stack::<ANY, AVX2>(ray, &r)
    }

    /// `r` is `PreparedRay::new(ray)`. The rare paths (the deep-tree stack,
    /// spheres and disks, the exact-zero triangle fallback) take `ray`, which
    /// is in memory anyway, and prepare it again if they need to: were they
    /// handed `r`, it would have to be stored for every ray.
    #[inline(always)]
    fn traverse_stack<const ANY: bool, const AVX2: bool>(
        &self,
        ray: &Ray,
        r: &PreparedRay,
    ) -> Option<(u32, f32, f32, f32)> {
        if self.depth <= FIXED_STACK_DEPTH {
            let mut stack = FixedStack::new();
            self.traverse_with::<ANY, AVX2, _>(ray, r, &mut stack)
        } else {
            self.traverse_deep::<ANY, AVX2>(ray)
        }
    }

    #[cold]
    #[inline(never)]
    fn traverse_deep<const ANY: bool, const AVX2: bool>(
        &self,
        ray: &Ray,
    ) -> Option<(u32, f32, f32, f32)> {
        let r = PreparedRay::new(ray)?;
        let mut stack: Vec<Group> = Vec::with_capacity(self.depth);
        self.traverse_with::<ANY, AVX2, _>(ray, &r, &mut stack)
    }

    /// The closest hit `(slot, t, b1, b2)` with `t < tmax` (with `ANY`, the
    /// first found) among the primitives `prim_bits` (a 24-bit mask of slots
    /// from `prim_base`, as a node's hit mask gives them), block by block.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn intersect_primitives<const ANY: bool, const AVX2: bool>(
        &self,
        prim_base: u32,
        mut prim_bits: u32,
        ray: &Ray,
        r: &PreparedRay,
        tr: &triangles::TriRay,
        mut tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        let mut best = None;
        while prim_bits != 0 {
            // The block of the lowest primitive, and the lanes hit in it
            // and in the next block (bits 0..4 and 4..8 of `lanes`).
            let first = (prim_base + prim_bits.trailing_zeros()) & !3;
            let shift = first as i64 - prim_base as i64; // -3..=23
            // `clear1`, `clear2`: the bits of one block, of the two.
            let (lanes, clear1, clear2) = if shift >= 0 {
                (
                    (prim_bits >> shift) & 0xff,
                    0xfu32 << shift,
                    0xffu32 << shift,
                )
            } else {
                (
                    (prim_bits << -shift) & 0xff,
                    0xfu32 >> -shift,
                    0xffu32 >> -shift,
                )
            };
            let b = (first / 4) as usize;
            // With AVX2, two blocks of triangles that are both hit are
            // tested at once (8 lanes); otherwise one block (4 lanes).
            let hit = if AVX2 && lanes > 0xf && self.triangles_only(b, 2) {
                prim_bits &= !clear2;
                self.intersect_pair::<ANY>(b, lanes, ray, r, tr, tmax)
            } else {
                prim_bits &= !clear1;
                self.intersect_block(b, lanes & 0xf, ray, r, tr, tmax)
            };
            if let Some((l, t, b1, b2)) = hit {
                best = Some((first + l, t, b1, b2));
                if ANY {
                    return best;
                }
                tmax = t;
            }
        }
        best
    }

    #[inline(always)]
    fn traverse_with<const ANY: bool, const AVX2: bool, S: TraversalStack>(
        &self,
        ray: &Ray,
        r: &PreparedRay,
        stack: &mut S,
    ) -> Option<(u32, f32, f32, f32)> {
        let nodes = &self.cwbvh.nodes[..];
        let root = &nodes[0];
        let nr = node_test::NodeRay::new(r, root);
        let oct_inv4 = r.oct_inv4;
        let mut tmax = r.tmax;
        let mut best: Option<(u32, f32, f32, f32)> = None;

        // The root's test, before the loop (as the loop would test it from
        // the group (0, 0x8000_0000), without the child index arithmetic);
        // a ray that misses the root box is done here, before the loop's
        // constants (the triangle test's broadcasts) are set up.
        let hits = node_hits::<AVX2>(root, &nr, oct_inv4, tmax);
        // Node group: (child_base_idx, hits << 24 | imask).
        let mut group = Group {
            base: root.child_base_idx,
            bits: (hits & 0xff00_0000) | root.imask as u32,
        };
        // Primitive group: (primitive_base_idx, 24-bit primitive mask).
        let mut prim_base = root.primitive_base_idx;
        let mut prim_bits = hits & 0x00ff_ffff;
        if hits == 0 {
            return None;
        }
        loop {
            if prim_bits != 0 {
                // Built where it is used: LLVM still hoists the broadcasts out
                // of the loop, once per ray, but after the root test (11
                // instructions fewer a closest hit on the Cornell box than
                // building it beside `nr`).
                let tr = triangles::TriRay::new(r);
                if let Some((slot, t, b1, b2)) =
                    self.intersect_primitives::<ANY, AVX2>(prim_base, prim_bits, ray, r, &tr, tmax)
                {
                    best = Some((slot, t, b1, b2));
                    if ANY {
                        return best;
                    }
                    tmax = t;
                }
                prim_bits = 0;
            }
            if group.bits & 0xff00_0000 != 0 {
                let bits = group.bits;
                let child_bit = 31 - bits.leading_zeros();
                group.bits &= !(1u32 << child_bit);
                if group.bits & 0xff00_0000 != 0 {
                    stack.push(group);
                }
                // Undo the octant permutation to get the child slot, then count
                // the inner children before it (imask is in the low byte).
                let slot_index = (child_bit - 24) ^ (oct_inv4 & 0xff);
                let relative = (bits & !(u32::MAX << slot_index)).count_ones();
                // SAFETY: this is `child_node_index` of a child of a node
                // reached from the root, and `tree_depth` (run by `build`, the
                // tree is never changed after) indexed all of those, checked.
                let node = unsafe { nodes.get_unchecked((group.base + relative) as usize) };
                let hits = node_hits::<AVX2>(node, &nr, oct_inv4, tmax);
                group = Group {
                    base: node.child_base_idx,
                    bits: (hits & 0xff00_0000) | node.imask as u32,
                };
                prim_base = node.primitive_base_idx;
                prim_bits = hits & 0x00ff_ffff;
            } else {
                group.bits = 0;
            }
            if prim_bits == 0 && group.bits & 0xff00_0000 == 0 {
                match stack.pop() {
                    Some(g) => group = g,
                    None => break,
                }
            }
        }
        best
    }
}

/// A node group on the traversal stack: the children of one node still to
/// visit (`child_base_idx`, and the hit bits over `imask`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Group {
    base: u32,
    bits: u32,
}

/// The node test of the traversal (`AVX2` only ever true on x86_64 CPUs that
/// have AVX2 and FMA, see [`Bvh::set_width`]).
#[inline(always)]
fn node_hits<const AVX2: bool>(
    node: &CwBvhNode,
    nr: &node_test::NodeRay,
    oct_inv4: u32,
    tmax: f32,
) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: AVX2 = true is only instantiated behind `Bvh::avx2`.
        return unsafe { avx2::hitmask(node, nr, oct_inv4, tmax) };
    }
    node_test::hitmask(node, nr, oct_inv4, tmax)
}

/// Node levels on the longest path from the root (iterative: no recursion).
/// Indexes (with bounds checks) every child of every node reached from the
/// root: the traversal relies on it to skip its own.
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
    fn push(&mut self, entry: Group);
    fn pop(&mut self) -> Option<Group>;
}

/// The traversal stack for trees up to [`FIXED_STACK_DEPTH`] levels: one entry
/// per level below the root is enough, so it cannot overflow for them.
struct FixedStack {
    buf: [MaybeUninit<Group>; FIXED_STACK_DEPTH],
    len: usize,
}

impl FixedStack {
    #[inline(always)]
    fn new() -> FixedStack {
        FixedStack {
            buf: [const { MaybeUninit::uninit() }; FIXED_STACK_DEPTH],
            len: 0,
        }
    }
}

impl TraversalStack for FixedStack {
    #[inline(always)]
    fn push(&mut self, entry: Group) {
        // Never taken (the depth was checked at build); a panic, not an overwrite.
        assert!(self.len < FIXED_STACK_DEPTH, "BVH traversal stack overflow");
        self.buf[self.len].write(entry);
        self.len += 1;
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<Group> {
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        // SAFETY: entries below `len` were written by `push`.
        Some(unsafe { self.buf[self.len].assume_init() })
    }
}

impl TraversalStack for Vec<Group> {
    #[inline(always)]
    fn push(&mut self, entry: Group) {
        Vec::push(self, entry);
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<Group> {
        Vec::pop(self)
    }
}

/// The conservative margin of the slab test: the per-axis slab offset
/// `(p − o)·inv_d` is moved out by `SLAB_SLACK · D · |inv_d|`, i.e. every box
/// is widened by `SLAB_SLACK · D` in world units, where
/// `D = max_k (|p_k − o_k| + 256·e_k)` for the *root* node (`p`, `e`: its
/// origin and grid step) bounds the distance (max norm) from the ray origin to
/// every box of the tree. It is computed once per ray, which keeps it off the
/// node test's latency-critical path. The slab arithmetic errs by at most
/// ~`8u·D·|inv_d|` (u = 2⁻²⁴), the build's quantisation by ~`u·D·|inv_d|`, and
/// the watertight triangle test's rounding moves the ray by a few `u` times the
/// origin–vertex distance; `32u` covers them all with room to spare. The
/// widening is ≈1.9e-6 of the distance to the far end of the scene: it costs no
/// measurable culling unless the scene is some 10⁵ times larger than its
/// detail.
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
        pub(super) o: [f32; 3],
        pub(super) inv: [f32; 3],
        /// `SLAB_SLACK · D · |inv_d|`, 0 for infinite components.
        pub(super) err: [f32; 3],
        neg: [bool; 3],
    }

    impl NodeRay {
        #[inline(always)]
        pub(super) fn new(r: &PreparedRay, root: &CwBvhNode) -> NodeRay {
            let inv = r.inv_dir.to_array();
            let o = r.origin.to_array();
            let d = distance_bound(root, o);
            NodeRay {
                o,
                inv,
                err: inv.map(|i| {
                    if i.abs() < f32::INFINITY {
                        d * (i.abs() * SLAB_SLACK)
                    } else {
                        0.0
                    }
                }),
                neg: inv.map(|i| i.is_sign_negative()),
            }
        }
    }

    /// `max_k (|p_k − o_k| + 256·e_k)` of a node.
    #[inline(always)]
    pub(super) fn distance_bound(node: &CwBvhNode, o: [f32; 3]) -> f32 {
        let p = node.p.to_array();
        let e = node.e.map(|e| f32::from_bits((e as u32) << 23));
        let d = [0, 1, 2].map(|k| (p[k] - o[k]).abs() + e[k] * 256.0);
        // Not NaN (finite `o` and `p`), so a plain `maxss` will do: the
        // NaN-aware `f32::max` costs two more instructions per operand.
        let max = |a: f32, b: f32| if a > b { a } else { b };
        max(max(d[0], d[1]), d[2])
    }

    /// obvhs's hit mask: inner children at `24 + (slot ^ octant)`, leaf
    /// primitives at their offset from `primitive_base_idx`.
    #[inline(always)]
    pub(super) fn hitmask(node: &CwBvhNode, nr: &NodeRay, oct_inv4: u32, tmax: f32) -> u32 {
        hitmask_fma::<false>(node, nr, oct_inv4, tmax)
    }

    /// `FMA`: the slab distances with a fused multiply-add, as the AVX2 test.
    #[inline(always)]
    pub(super) fn hitmask_fma<const FMA: bool>(
        node: &CwBvhNode,
        nr: &NodeRay,
        oct_inv4: u32,
        tmax: f32,
    ) -> u32 {
        let e = node.e.map(|e| f32::from_bits((e as u32) << 23));
        let p = node.p.to_array();
        let mut an = [0.0f32; 3];
        let mut af = [0.0f32; 3];
        let mut ev = [0.0f32; 3];
        for k in 0..3 {
            let a = (p[k] - nr.o[k]) * nr.inv[k];
            an[k] = a - nr.err[k];
            af[k] = a + nr.err[k];
            ev[k] = e[k] * nr.inv[k];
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
                let (qn, qf) = if nr.neg[k] {
                    (hi[ch], lo[ch])
                } else {
                    (lo[ch], hi[ch])
                };
                let (t_near, t_far) = if FMA {
                    (
                        (qn as f32).mul_add(ev[k], an[k]),
                        (qf as f32).mul_add(ev[k], af[k]),
                    )
                } else {
                    (qn as f32 * ev[k] + an[k], qf as f32 * ev[k] + af[k])
                };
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

/// Turn the 8-bit mask of children hit into obvhs's node hit mask. Unrolled
/// over the 8 children (a loop over the set bits, with its unpredictable trip
/// count, is ~10% slower overall).
#[inline(always)]
fn combine(node: &CwBvhNode, mask: u32, oct_inv4: u32) -> u32 {
    let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
    let mut hits = 0u32;
    for ch in 0..8 {
        if mask & (1 << ch) != 0 {
            let child_bits = (child_bits8 >> (8 * ch)) as u32 & 0xff;
            let bit_index = (bit_index8 >> (8 * ch)) as u32 & 0xff;
            hits |= child_bits << bit_index;
        }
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
    pub(super) const Q_OFFSETS: [usize; 3] = [
        offset_of!(CwBvhNode, child_min_x),
        offset_of!(CwBvhNode, child_min_y),
        offset_of!(CwBvhNode, child_min_z),
    ];
    // The layout the loads rely on: p (12 bytes) then e; each axis's 8 min
    // planes directly followed by its 8 max planes.
    const _: () = {
        assert!(offset_of!(CwBvhNode, p) == 0 && E_OFFSET == 12);
        assert!(offset_of!(CwBvhNode, child_max_x) == Q_OFFSETS[0] + 8);
        assert!(offset_of!(CwBvhNode, child_max_y) == Q_OFFSETS[1] + 8);
        assert!(offset_of!(CwBvhNode, child_max_z) == Q_OFFSETS[2] + 8);
        assert!(Q_OFFSETS[2] + 16 <= size_of::<CwBvhNode>());
    };

    pub(super) struct NodeRay {
        pub(super) o: __m128,
        pub(super) inv: __m128,
        /// `SLAB_SLACK · D · |inv_d|` in lanes 0..3 (0 for infinite components);
        /// lane 3 of the three vectors is not used.
        pub(super) err: __m128,
        /// Byte offsets of the near and far planes of each axis in the node:
        /// the max planes are the near ones for a negative direction (lane 3
        /// unused: the lanes of one vector).
        pub(super) near: [u32; 4],
        pub(super) far: [u32; 4],
    }

    impl NodeRay {
        /// As `scalar::NodeRay::new`, in vectors: the distance bound from the
        /// root's `p` and `e` as the node test loads them (`origin_and_step`),
        /// and the plane offsets from the sign bits of `inv_d`, all three axes
        /// at once (the scalar version, run per ray, cost ~20 instructions
        /// more: `e` unpacked byte by byte, six offsets one by one).
        #[inline(always)]
        pub(super) fn new(r: &PreparedRay, root: &CwBvhNode) -> NodeRay {
            // SAFETY: SSE2 is part of the x86_64 baseline; the loads are
            // within the root node (the layout assertions above).
            unsafe {
                // Lane 3 repeats lane 2 (it is never read): a 0 there made
                // LLVM zero it with a `vmovq`, which valgrind 3.19 cannot run.
                let o = _mm_setr_ps(r.origin.x, r.origin.y, r.origin.z, r.origin.z);
                let inv4 = _mm_setr_ps(r.inv_dir.x, r.inv_dir.y, r.inv_dir.z, r.inv_dir.z);
                let abs_mask = _mm_castsi128_ps(_mm_set1_epi32(0x7fff_ffff));
                // `scalar::distance_bound`: |p_k − o_k| + 256·e_k (the same
                // operations), then the maximum of lanes 0..3 with `maxss`,
                // in the same order (lane 3 holds bytes of `e`: ignored).
                let (p, ext) = origin_and_step((root as *const CwBvhNode).cast());
                let dk = _mm_add_ps(
                    _mm_and_ps(_mm_sub_ps(p, o), abs_mask),
                    _mm_mul_ps(ext, _mm_set1_ps(256.0)),
                );
                let d = _mm_max_ss(
                    _mm_max_ss(dk, _mm_shuffle_ps::<0x55>(dk, dk)),
                    _mm_shuffle_ps::<0xaa>(dk, dk),
                );
                let d = _mm_shuffle_ps::<0x00>(d, d);
                // d·(|inv_d|·SLAB_SLACK) per lane, 0 where inv_d is infinite.
                let abs = _mm_and_ps(inv4, abs_mask);
                let finite = _mm_cmplt_ps(abs, _mm_set1_ps(f32::INFINITY));
                let slack = _mm_mul_ps(d, _mm_mul_ps(abs, _mm_set1_ps(SLAB_SLACK)));
                // 8 where inv_d's sign bit is set (`is_sign_negative`: also
                // for 1/−0 = −∞).
                let neg8 = _mm_and_si128(
                    _mm_srai_epi32::<31>(_mm_castps_si128(inv4)),
                    _mm_set1_epi32(8),
                );
                let q = _mm_setr_epi32(
                    Q_OFFSETS[0] as i32,
                    Q_OFFSETS[1] as i32,
                    Q_OFFSETS[2] as i32,
                    0,
                );
                let near = _mm_add_epi32(q, neg8);
                let far = _mm_add_epi32(q, _mm_xor_si128(neg8, _mm_set1_epi32(8)));
                NodeRay {
                    o,
                    inv: inv4,
                    err: _mm_and_ps(finite, slack),
                    near: std::mem::transmute::<__m128i, [u32; 4]>(near),
                    far: std::mem::transmute::<__m128i, [u32; 4]>(far),
                }
            }
        }
    }

    /// 8 plane bytes at `base + offset` → children 0..4 and 4..8 as floats.
    #[inline(always)]
    unsafe fn planes(base: *const u8, offset: u32) -> [__m128; 2] {
        unsafe {
            let z = _mm_setzero_si128();
            let q = _mm_unpacklo_epi8(_mm_loadl_epi64(base.add(offset as usize).cast()), z);
            [
                _mm_cvtepi32_ps(_mm_unpacklo_epi16(q, z)),
                _mm_cvtepi32_ps(_mm_unpackhi_epi16(q, z)),
            ]
        }
    }

    /// `p` (lanes 0..3) and the grid step `e` (lanes 0..3) of a node; lane 3
    /// holds the bytes of `e` and `imask` and is never used.
    #[inline(always)]
    pub(super) unsafe fn origin_and_step(base: *const u8) -> (__m128, __m128) {
        unsafe {
            let z = _mm_setzero_si128();
            let p = _mm_loadu_ps(base.cast::<f32>());
            let e8 = _mm_cvtsi32_si128(base.add(E_OFFSET).cast::<i32>().read_unaligned());
            let e32 = _mm_unpacklo_epi16(_mm_unpacklo_epi8(e8, z), z);
            (p, _mm_castsi128_ps(_mm_slli_epi32::<23>(e32)))
        }
    }

    /// See `scalar::hitmask`, which it equals.
    #[inline(always)]
    pub(super) fn hitmask(node: &CwBvhNode, nr: &NodeRay, oct_inv4: u32, tmax: f32) -> u32 {
        // SAFETY: SSE2 is part of the x86_64 baseline; all loads are within the
        // 80-byte node (checked by the layout assertions above).
        let mask = unsafe {
            let base = (node as *const CwBvhNode).cast::<u8>();
            let (p, ext) = origin_and_step(base);
            let a = _mm_mul_ps(_mm_sub_ps(p, nr.o), nr.inv);
            let ev = _mm_mul_ps(ext, nr.inv);
            let an = _mm_sub_ps(a, nr.err);
            let af = _mm_add_ps(a, nr.err);

            let [nx0, nx1] = planes(base, nr.near[0]);
            let [fx0, fx1] = planes(base, nr.far[0]);
            let [ny0, ny1] = planes(base, nr.near[1]);
            let [fy0, fy1] = planes(base, nr.far[1]);
            let [nz0, nz1] = planes(base, nr.near[2]);
            let [fz0, fz1] = planes(base, nr.far[2]);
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

/// The AVX2 + FMA node test: the same test as `sse::hitmask`, 8 children
/// in one vector, bytes widened by `vpmovzxbd`, slab distances by FMA.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::CwBvhNode;
    use super::sse::{NodeRay, origin_and_step};

    const META_OFFSET: usize = std::mem::offset_of!(CwBvhNode, child_meta);

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn planes(base: *const u8, offset: u32) -> __m256 {
        // SAFETY: within the node (the caller's contract).
        unsafe {
            _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(
                base.add(offset as usize).cast(),
            )))
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn lane(v: __m128, k: i32) -> __m256 {
        _mm256_permutevar8x32_ps(_mm256_castps128_ps256(v), _mm256_set1_epi32(k))
    }

    /// See `scalar::hitmask_fma::<true>`, which it equals.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn hitmask(node: &CwBvhNode, nr: &NodeRay, oct_inv4: u32, tmax: f32) -> u32 {
        // SAFETY: all loads are within the 80-byte node (see `sse`).
        unsafe {
            let base = (node as *const CwBvhNode).cast::<u8>();
            let (p, ext) = origin_and_step(base);
            let a = _mm_mul_ps(_mm_sub_ps(p, nr.o), nr.inv);
            let ev = _mm_mul_ps(ext, nr.inv);
            let an = _mm_sub_ps(a, nr.err);
            let af = _mm_add_ps(a, nr.err);
            let tn = _mm256_setzero_ps();
            let tf = _mm256_set1_ps(tmax);
            // max/min(slab, acc): a NaN slab distance yields acc (ignored).
            let tn = _mm256_max_ps(
                _mm256_fmadd_ps(planes(base, nr.near[2]), lane(ev, 2), lane(an, 2)),
                tn,
            );
            let tf = _mm256_min_ps(
                _mm256_fmadd_ps(planes(base, nr.far[2]), lane(ev, 2), lane(af, 2)),
                tf,
            );
            let tn = _mm256_max_ps(
                _mm256_fmadd_ps(planes(base, nr.near[1]), lane(ev, 1), lane(an, 1)),
                tn,
            );
            let tf = _mm256_min_ps(
                _mm256_fmadd_ps(planes(base, nr.far[1]), lane(ev, 1), lane(af, 1)),
                tf,
            );
            let tn = _mm256_max_ps(
                _mm256_fmadd_ps(planes(base, nr.near[0]), lane(ev, 0), lane(an, 0)),
                tn,
            );
            let tf = _mm256_min_ps(
                _mm256_fmadd_ps(planes(base, nr.far[0]), lane(ev, 0), lane(af, 0)),
                tf,
            );
            let hit = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LE_OQ>(tn, tf));
            combine(base, hit, oct_inv4)
        }
    }

    /// obvhs's hit mask from the lanes of the children hit, without a loop:
    /// each child contributes `child_bits << bit_index` (see
    /// `CwBvhNode::get_child_and_index_bits`), all 8 at once with `vpsllvd`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn combine(base: *const u8, hit: __m256i, oct_inv4: u32) -> u32 {
        // SAFETY: within the node (the caller's contract).
        unsafe {
            let m = _mm256_cvtepu8_epi32(_mm_loadl_epi64(base.add(META_OFFSET).cast()));
            // Inner children have 24..32 in the low 5 bits, i.e. bits 3 and 4 set.
            let inner = _mm256_cmpeq_epi32(
                _mm256_and_si256(m, _mm256_set1_epi32(0x18)),
                _mm256_set1_epi32(0x18),
            );
            let oct = _mm256_and_si256(_mm256_set1_epi32((oct_inv4 & 0xff) as i32), inner);
            let index = _mm256_and_si256(_mm256_xor_si256(m, oct), _mm256_set1_epi32(0x1f));
            let bits = _mm256_and_si256(_mm256_srli_epi32::<5>(m), _mm256_set1_epi32(7));
            let v = _mm256_and_si256(_mm256_sllv_epi32(bits, index), hit);
            let v = _mm_or_si128(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
            let v = _mm_or_si128(v, _mm_shuffle_epi32::<0b01_00_11_10>(v));
            let v = _mm_or_si128(v, _mm_shuffle_epi32::<0b10_11_00_01>(v));
            _mm_cvtsi128_si32(v) as u32
        }
    }
}

mod triangles;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::float_error::{barycentric_error, spawn_origin};
    use crate::intersect::tests::Rng;
    use crate::intersect::{closest_hit_brute_force, occluded_brute_force};
    use glam::{DMat4, DVec3, Quat};
    use proptest::prelude::*;

    fn tri(a: Vec3, b: Vec3, c: Vec3) -> Primitive {
        Primitive::Triangle([a, b, c])
    }

    /// The SSE2 traversal, whatever the CPU (`closest_hit` runs AVX2 where it can).
    fn closest_hit_sse(bvh: &Bvh, ray: &Ray) -> Option<Hit> {
        let r = PreparedRay::new(ray)?;
        if bvh.cwbvh.nodes.is_empty() {
            return None;
        }
        bvh.traverse_stack::<false, false>(ray, &r)
            .map(|h| bvh.slot_hit(h))
    }

    fn occluded_sse(bvh: &Bvh, ray: &Ray) -> bool {
        PreparedRay::new(ray).is_some_and(|r| {
            !bvh.cwbvh.nodes.is_empty() && bvh.traverse_stack::<true, false>(ray, &r).is_some()
        })
    }

    /// Closest hit and occlusion agree with the brute force, with both node
    /// tests (SSE2 and, where the CPU has it, AVX2).
    pub(super) fn check(bvh: &Bvh, prims: &[Primitive], ray: &Ray) -> Result<(), String> {
        check_one(bvh.closest_hit(ray), bvh.occluded(ray), prims, ray)?;
        check_one(
            closest_hit_sse(bvh, ray),
            occluded_sse(bvh, ray),
            prims,
            ray,
        )
        .map_err(|e| format!("SSE2: {e}"))
    }

    fn check_one(
        got: Option<Hit>,
        got_occluded: bool,
        prims: &[Primitive],
        ray: &Ray,
    ) -> Result<(), String> {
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
        let (go, wo) = (got_occluded, occluded_brute_force(prims, ray));
        if go != wo {
            return Err(format!("ray {ray:?}: occluded bvh {go} brute force {wo}"));
        }
        Ok(())
    }

    /// A random scene: triangles (some of them sharing edges), spheres, disks,
    /// in a box of size ~`scale` around `offset`.
    pub(super) fn random_scene(
        rng: &mut Rng,
        n: usize,
        scale: f64,
        offset: DVec3,
    ) -> Vec<Primitive> {
        let mut prims = Vec::new();
        let p = |rng: &mut Rng| {
            offset
                + DVec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ) * scale
        };
        while prims.len() < n {
            let c = p(rng);
            let s = scale * rng.log_range(1e-3, 0.5);
            match rng.u64() % 8 {
                0 => prims.push(Primitive::Sphere {
                    center: c.as_vec3(),
                    radius: s as f32,
                }),
                1 => {
                    let sc = DVec3::new(s, s * rng.range(0.1, 1.0), 1.0);
                    let to_world = DMat4::from_scale_rotation_translation(sc, rng.rotation(), c);
                    prims.push(Primitive::Disk {
                        to_local: to_world.inverse().as_mat4(),
                    });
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
    pub(super) fn random_ray(rng: &mut Rng, prims: &[Primitive], scale: f64, offset: DVec3) -> Ray {
        let o = offset + rng.unit() * scale * rng.range(0.0, 2.0);
        let mut d = match (rng.u64() % 4, prims.is_empty()) {
            (0, _) | (_, true) => rng.unit(),
            _ => {
                let target = match prims[(rng.u64() % prims.len() as u64) as usize] {
                    Primitive::Triangle([a, b, c]) => {
                        let (u, v) = (rng.f64(), rng.f64());
                        let (u, v) = if u + v > 1.0 {
                            (1.0 - u, 1.0 - v)
                        } else {
                            (u, v)
                        };
                        (1.0 - u - v) * a.as_dvec3() + u * b.as_dvec3() + v * c.as_dvec3()
                    }
                    Primitive::Sphere { center, radius } => {
                        center.as_dvec3() + rng.unit() * radius as f64
                    }
                    Primitive::Disk { to_local } => to_local.as_dmat4().inverse().transform_point3(
                        DVec3::new(rng.range(-0.7, 0.7), rng.range(-0.7, 0.7), 0.0),
                    ),
                };
                target - o
            }
        };
        if rng.u64().is_multiple_of(8) {
            // Zero direction components: infinite inverse direction.
            let k = (rng.u64() % 3) as usize;
            d[k] = 0.0;
            if rng.u64().is_multiple_of(2) {
                d[(k + 1) % 3] = 0.0;
            }
            if d == DVec3::ZERO {
                d.x = 1.0;
            }
        }
        let tmax = if rng.u64().is_multiple_of(3) {
            (rng.range(0.0, 3.0) * scale / d.length()) as f32
        } else {
            f32::INFINITY
        };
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
            tri(
                Vec3::new(-s, -s, 0.0),
                Vec3::new(s, -s, 0.0),
                Vec3::new(0.0, s, 0.0),
            ),
            tri(
                Vec3::new(-s, -s, s),
                Vec3::new(s, -s, s),
                Vec3::new(0.0, s, s),
            ),
            Primitive::Sphere {
                center: Vec3::new(3.0 * s, 0.0, 0.0),
                radius: 0.5 * s,
            },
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
        let h = bvh
            .closest_hit(&Ray::infinite(Vec3::new(3.0 * s, 0.0, 0.0), Vec3::X))
            .unwrap();
        assert_eq!(h.prim, 2);
        assert!((h.t - 0.5 * s).abs() < 1e-3 * s);
        assert!(bvh.occluded(&Ray::infinite(o, -Vec3::Z)));

        // obvhs 0.4's own traversal over the same tree misses the hit at 3e-5.
        let r = PreparedRay::new(&Ray::infinite(o, -Vec3::Z)).unwrap();
        let cw = bvh.cwbvh();
        let mut hit = obvhs::ray::RayHit::none();
        let ray = obvhs::ray::Ray::new_inf(o.into(), (-Vec3::Z).into());
        let found = cw.ray_traverse(ray, &mut hit, |ray, slot| {
            bvh.intersect_slot(slot, &r, ray.tmax)
                .map_or(f32::INFINITY, |h| h.0)
        });
        assert!(
            !found,
            "obvhs's traversal now finds hits below its 1e-4 EPSILON"
        );

        // And a random tiny scene agrees with the brute force.
        let mut rng = Rng(12);
        let prims = random_scene(&mut rng, 300, 1e-4, DVec3::ZERO);
        let bvh = Bvh::build(&prims);
        for _ in 0..5000 {
            check(
                &bvh,
                &prims,
                &random_ray(&mut rng, &prims, 1e-4, DVec3::ZERO),
            )
            .unwrap();
        }
    }

    #[test]
    fn shadow_rays_exclude_tmax() {
        let quad = |z: f32| {
            let q = [
                Vec3::new(-1.0, -1.0, z),
                Vec3::new(1.0, -1.0, z),
                Vec3::new(1.0, 1.0, z),
                Vec3::new(-1.0, 1.0, z),
            ];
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
        // From a point on the lower quad (exactly: no error to step over),
        // spawned, towards the upper: blocked only by it.
        let p = Vec3::new(0.3, 0.2, 0.0);
        let o = spawn_origin(p, Vec3::ZERO, Vec3::Z);
        assert!(!bvh.occluded(&Ray::new(o, Vec3::new(0.0, 0.0, 2.0) - o, 1.0)));
        let h = bvh.closest_hit(&Ray::infinite(o, Vec3::Z)).unwrap();
        assert!(h.prim >= 2 && (h.t - 2.0).abs() < 1e-4, "{h:?}");
    }

    #[test]
    fn misses_empty_and_invalid() {
        let empty = Bvh::build(&[]);
        assert_eq!(
            (empty.node_count(), empty.depth(), empty.primitive_count()),
            (0, 0, 0)
        );
        let ray = Ray::infinite(Vec3::ZERO, Vec3::X);
        assert!(empty.closest_hit(&ray).is_none() && !empty.occluded(&ray));

        // Only non-finite primitives: also empty.
        let bad = [
            tri(Vec3::ZERO, Vec3::X, Vec3::splat(f32::NAN)),
            Primitive::Sphere {
                center: Vec3::ZERO,
                radius: f32::INFINITY,
            },
        ];
        let b = Bvh::build(&bad);
        assert_eq!(b.node_count(), 0);
        assert!(b.closest_hit(&ray).is_none());

        // One primitive; a ray that misses everything.
        let one = [Primitive::Sphere {
            center: Vec3::new(5.0, 0.0, 0.0),
            radius: 1.0,
        }];
        let b = Bvh::build(&one);
        assert!(b.node_count() >= 1 && b.depth() >= 1);
        assert_eq!(b.closest_hit(&ray).unwrap().prim, 0);
        assert!(
            b.closest_hit(&Ray::infinite(Vec3::ZERO, -Vec3::X))
                .is_none()
        );
        assert!(
            b.closest_hit(&Ray::infinite(Vec3::new(0.0, 2.0, 0.0), Vec3::X))
                .is_none()
        );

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
        let mut rng2 = Rng(99);
        for (slot, &p) in a.cwbvh().primitive_indices.iter().enumerate() {
            assert!(!seen[p as usize]);
            seen[p as usize] = true;
            // The slot's data is the primitive's: same answers for random rays.
            for _ in 0..4 {
                let ray = random_ray(
                    &mut rng2,
                    &prims[p as usize..p as usize + 1],
                    1.0,
                    DVec3::ZERO,
                );
                let r = PreparedRay::new(&ray).unwrap();
                assert_eq!(
                    a.intersect_slot(slot, &r, r.tmax),
                    crate::intersect::intersect_primitive(&prims[p as usize], &r, r.tmax)
                );
            }
        }
        assert!(!seen[17]);
        a.cwbvh().validate(
            &a.cwbvh()
                .primitive_indices
                .iter()
                .map(|&p| {
                    let (lo, hi) = primitive_bounds(&prims[p as usize]).unwrap();
                    Aabb::new(lo.into(), hi.into())
                })
                .collect::<Vec<_>>(),
            true,
        );
    }

    /// The SSE node test equals the scalar one, child for child (elsewhere
    /// the "SSE" test is the scalar one, and there is nothing to compare).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn sse_node_test_matches_scalar() {
        let mut rng = Rng(15);
        let prims = random_scene(&mut rng, 2000, 1.0, DVec3::new(3.0, -2.0, 1.0));
        let bvh = Bvh::build(&prims);
        for i in 0..3000 {
            let ray = random_ray(&mut rng, &prims, 1.0, DVec3::new(3.0, -2.0, 1.0));
            let r = PreparedRay::new(&ray).unwrap();
            let tmax = if i % 2 == 0 {
                r.tmax
            } else {
                rng.range(0.0, 2.0) as f32
            };
            let root = &bvh.cwbvh().nodes[0];
            let s = scalar::NodeRay::new(&r, root);
            let v = node_test::NodeRay::new(&r, root);
            for node in &bvh.cwbvh().nodes {
                assert_eq!(
                    scalar::hitmask(node, &s, r.oct_inv4, tmax),
                    node_test::hitmask(node, &v, r.oct_inv4, tmax),
                    "{ray:?}"
                );
                #[cfg(target_arch = "x86_64")]
                if Avx2::detect().is_some() {
                    // SAFETY: checked just above.
                    let h = unsafe { avx2::hitmask(node, &v, r.oct_inv4, tmax) };
                    assert_eq!(
                        scalar::hitmask_fma::<true>(node, &s, r.oct_inv4, tmax),
                        h,
                        "{ray:?}"
                    );
                }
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
            prims.push(Primitive::Sphere {
                center: Vec3::ZERO,
                radius: 1.01f32.powi(i) * 1e-3,
            });
            prims.push(tri(
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(1.0, 0.0, 1.0),
            ));
        }
        let bvh = Bvh::build(&prims);
        eprintln!("degenerate: {bvh:?}");
        // The point of this input: deeper than the fixed stack, so that the
        // heap-stack traversal is the one under test.
        assert!(bvh.depth() > FIXED_STACK_DEPTH, "{bvh:?}");
        let mut rng = Rng(16);
        for _ in 0..2000 {
            let ray = random_ray(&mut rng, &prims, 1.0, DVec3::ZERO);
            check(&bvh, &prims, &ray).unwrap();
            if let Some(r) = PreparedRay::new(&ray) {
                // The scalar node test on a growable stack against what
                // `closest_hit` runs here (the heap-stack traversal, with
                // the AVX2 node test where the CPU has it).
                let mut heap: Vec<Group> = Vec::new();
                let dispatched = bvh.traverse::<false>(&ray);
                assert_eq!(
                    bvh.traverse_with::<false, false, _>(&ray, &r, &mut heap),
                    dispatched
                );
                assert!(
                    heap.capacity() <= bvh.depth().max(4),
                    "stack grew beyond the depth"
                );
            }
        }
    }

    /// The AVX2 traversal (8-lane tests of two blocks at once) and the SSE2
    /// one (one block at a time) give the same hits to the bit: same
    /// primitive, t and barycentrics, and the same occlusion answers, on a
    /// dense mesh (many leaves over two blocks), with rays through its
    /// vertices and edges (the exact-zero edge fallback) and random rays,
    /// and on a soup of triangles, spheres and disks.
    #[test]
    #[cfg_attr(not(host_avx2), ignore = "needs a CPU with AVX2")]
    fn avx2_and_sse2_hits_are_bit_identical() {
        // Else this would compare the SSE2 traversal with itself.
        Avx2::detect().expect("the build machine has AVX2, this one must too (build.rs)");
        let bits =
            |h: Option<Hit>| h.map(|h| (h.prim, h.t.to_bits(), h.b1.to_bits(), h.b2.to_bits()));
        let mut rng = Rng(23);
        let n = 48;
        let rot = rng.rotation();
        let mut verts = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let z = rng.range(-0.3, 0.3);
                verts.push((rot * DVec3::new(i as f64, j as f64, z)).as_vec3());
            }
        }
        let v = |i: usize, j: usize| verts[j * (n + 1) + i];
        let mut mesh = Vec::new();
        for j in 0..n {
            for i in 0..n {
                mesh.push(tri(v(i, j), v(i + 1, j), v(i + 1, j + 1)));
                mesh.push(tri(v(i, j), v(i + 1, j + 1), v(i, j + 1)));
            }
        }
        let soup = random_scene(&mut rng, 3000, 10.0, DVec3::ZERO);
        for prims in [&mesh, &soup] {
            let mut bvh = Bvh::build(prims);
            // Whatever ILLUM_SIMD says: this test compares the two.
            assert_eq!(bvh.set_width(Width::Avx2), Width::Avx2);
            for k in 0..30000 {
                let ray = if std::ptr::eq(prims, &mesh) && k % 2 == 0 {
                    let (i, j) = (
                        (rng.u64() % n as u64) as usize,
                        (rng.u64() % n as u64) as usize,
                    );
                    let target = match k % 3 {
                        0 => v(i, j),
                        1 => 0.5 * (v(i, j) + v(i + 1, j)),
                        _ => 0.5 * (v(i, j) + v(i + 1, j + 1)),
                    };
                    let o = (target.as_dvec3() + rng.unit() * rng.log_range(0.5, 100.0)).as_vec3();
                    Ray::infinite(o, target - o)
                } else {
                    random_ray(&mut rng, prims, 10.0, DVec3::ZERO)
                };
                assert_eq!(
                    bits(bvh.closest_hit(&ray)),
                    bits(closest_hit_sse(&bvh, &ray)),
                    "ray {ray:?}"
                );
                assert_eq!(bvh.occluded(&ray), occluded_sse(&bvh, &ray), "ray {ray:?}");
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
            let normal = if axis_aligned {
                DVec3::Z
            } else {
                rot * DVec3::Z
            };
            for k in 0..20000 {
                let (i, j) = (
                    1 + (rng.u64() % (n as u64 - 2)) as usize,
                    1 + (rng.u64() % (n as u64 - 2)) as usize,
                );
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
                assert!(
                    bvh.closest_hit(&ray).is_some(),
                    "crack: case {case} {ray:?}"
                );
                assert!(bvh.occluded(&ray), "crack: case {case} {ray:?}");
                assert!(
                    closest_hit_sse(&bvh, &ray).is_some(),
                    "SSE2 crack: case {case} {ray:?}"
                );
            }
        }
    }

    pub(super) fn assets() -> std::path::PathBuf {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        [
            root.join("../shared/assets"),
            root.join("../../shared/assets"),
        ]
        .into_iter()
        .find(|p| p.join("bunny.obj").exists())
        .expect("shared/assets with bunny.obj not found beside the project")
    }

    /// The bunny with a sphere and a disk: BVH == brute force, and shadow rays
    /// from offset hit points agree too.
    #[test]
    fn bunny_matches_brute_force() {
        let mut prims = crate::ray_sets::load_triangles(&assets().join("bunny.obj")).unwrap();
        assert_eq!(prims.len(), 3674);
        prims.push(Primitive::Sphere {
            center: Vec3::new(6.0, 2.0, 0.0),
            radius: 1.5,
        });
        prims.push(Primitive::Disk {
            to_local: Mat4::from_scale_rotation_translation(
                Vec3::splat(20.0),
                Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2),
                Vec3::ZERO,
            )
            .inverse(),
        });
        let bvh = Bvh::build(&prims);
        let mut rng = Rng(17);
        let center = DVec3::new(0.0, 5.0, 0.0);
        for _ in 0..3000 {
            let ray = random_ray(&mut rng, &prims, 8.0, center);
            check(&bvh, &prims, &ray).unwrap();
            if let Some(h) = bvh.closest_hit(&ray)
                && let Primitive::Triangle([a, b, c]) = prims[h.prim as usize]
            {
                let p = (1.0 - h.b1 - h.b2) * a + h.b1 * b + h.b2 * c;
                let mut ng = (b - a).cross(c - a).normalize();
                if ng.dot(ray.dir) > 0.0 {
                    ng = -ng;
                }
                let p_error = barycentric_error(a, b, c, 1.0 - h.b1 - h.b2, h.b1, h.b2);
                let o = spawn_origin(p, p_error, ng);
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
