//! Packets: up to 8 rays traced through the tree together (issue #5: "for the
//! coherent rays of the local mode, packets of rays").
//!
//! One ray's traversal is a chain of dependent steps: load a node, test its
//! children, pick the next node, load it. On the kitchen's camera rays that
//! chain, not the arithmetic, sets the pace (counted once with an
//! instrumented build: ~7.5 nodes and ~2.3 triangle blocks a ray, in ~500
//! cycles). A packet walks the tree once for all its
//! rays, the rays one AVX2 lane each, so every node load and decision is
//! shared and the 8 rays' slab tests run side by side (Wald, Slusallek,
//! Benthin and Wagner, *"Interactive Rendering with Coherent Ray Tracing"*,
//! 2001; here over the 8-wide nodes, one child at a time against 8 rays).
//!
//! The rays of a packet must share their octant, which fixes each axis's near
//! and far planes and the children's near-to-far order; [`Bvh::closest_hits`]
//! and [`Bvh::occluded_each`] group each chunk of 8 rays by octant and trace a
//! ray that is alone in its octant on its own. Per ray, each slab test is the
//! single-ray AVX2 test's arithmetic, operation for operation (same fused
//! multiply-adds, same NaN rule, same conservative slack), so a ray finds a
//! box hit exactly when its own traversal would at the same `tmax`. In a
//! leaf, where the tree holds only triangles and the rays permute the axes
//! alike (`PacketTriangleRays`), each triangle is tested against the rays that
//! hit the leaf at once, one ray a lane (`triangle_against_packet`, the
//! watertight test's arithmetic per lane); otherwise ray by ray with the
//! single-ray block test (`Bvh::intersect_primitives`). The hits are the
//! single-ray hits: the nearest `t` with `0 < t < tmax`, with the same `t`,
//! barycentrics and primitive — except between two primitives hit at exactly
//! the same `t`, where "the first found wins" may pick the other one because
//! the packet visits the leaves in another order.
//!
//! The stack holds one entry per pushed child (node, the rays that hit its
//! box, and their entry distances); a popped entry keeps only the rays whose
//! entry distance is still below their closest hit. Without AVX2, or for a
//! tree deeper than the fixed stack allows, every ray is traced on its own.

use std::mem::MaybeUninit;

use super::{Bvh, FIXED_STACK_DEPTH, Hit, PreparedRay, Ray};

/// Rays per packet: one AVX2 lane each.
pub const PACKET_SIZE: usize = 8;

/// A ray's hit in slot terms: `(slot, t, b1, b2)`.
type SlotHit = Option<(u32, f32, f32, f32)>;

impl Bvh {
    /// `out[i] = self.closest_hit(&rays[i])` for every ray, traced 8 at a
    /// time (see the module documentation; ties at exactly equal `t` aside).
    ///
    /// # Panics
    /// If `out` is not as long as `rays`.
    pub fn closest_hits(&self, rays: &[Ray], out: &mut [Option<Hit>]) {
        assert_eq!(rays.len(), out.len(), "one hit per ray");
        for (rays, out) in rays.chunks(PACKET_SIZE).zip(out.chunks_mut(PACKET_SIZE)) {
            let hits = self.trace_chunk::<false>(rays);
            for (o, h) in out.iter_mut().zip(hits) {
                *o = h.map(|h| self.slot_hit(h));
            }
        }
    }

    /// `out[i] = self.occluded(&rays[i])` for every ray, traced 8 at a time.
    ///
    /// # Panics
    /// If `out` is not as long as `rays`.
    pub fn occluded_each(&self, rays: &[Ray], out: &mut [bool]) {
        assert_eq!(rays.len(), out.len(), "one answer per ray");
        for (rays, out) in rays.chunks(PACKET_SIZE).zip(out.chunks_mut(PACKET_SIZE)) {
            let hits = self.trace_chunk::<true>(rays);
            for (o, h) in out.iter_mut().zip(hits) {
                *o = h.is_some();
            }
        }
    }

    /// Up to 8 rays: closest hits, or (`ANY`) some hit.
    fn trace_chunk<const ANY: bool>(&self, rays: &[Ray]) -> [SlotHit; PACKET_SIZE] {
        debug_assert!(rays.len() <= PACKET_SIZE);
        let mut out = [None; PACKET_SIZE];
        if self.cwbvh.nodes.is_empty() {
            return out;
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2.is_some() && self.depth <= FIXED_STACK_DEPTH {
            // SAFETY: the `Avx2` token proves the CPU has every feature
            // `chunk_avx2` is compiled for.
            unsafe { self.chunk_avx2::<ANY>(rays, &mut out) };
            return out;
        }
        for (o, ray) in out.iter_mut().zip(rays) {
            *o = self.traverse::<ANY>(ray);
        }
        out
    }

    /// Groups the rays by octant; a group of one is traced on its own.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,popcnt,lzcnt,bmi1,bmi2")]
    unsafe fn chunk_avx2<const ANY: bool>(&self, rays: &[Ray], out: &mut [SlotHit; PACKET_SIZE]) {
        let mut prepared = [MaybeUninit::<PreparedRay>::uninit(); PACKET_SIZE];
        let mut todo = 0u32;
        for (i, ray) in rays.iter().enumerate() {
            if let Some(r) = PreparedRay::new(ray) {
                prepared[i].write(r);
                todo |= 1 << i;
            }
        }
        // SAFETY (for every `assume_init_ref` below): lane `i` was written
        // when bit `i` of `todo` was set, and only those lanes are read.
        let octant = |i: u32| octant_key(unsafe { prepared[i as usize].assume_init_ref() });
        while todo != 0 {
            let lead = todo.trailing_zeros();
            let key = octant(lead);
            let mut group = 0u32;
            let mut rest = todo;
            while rest != 0 {
                let i = rest.trailing_zeros();
                rest &= rest - 1;
                if octant(i) == key {
                    group |= 1 << i;
                }
            }
            todo &= !group;
            if group.count_ones() == 1 {
                let r = unsafe { prepared[lead as usize].assume_init_ref() };
                out[lead as usize] = self.traverse_stack::<ANY, true>(&rays[lead as usize], r);
            } else {
                // SAFETY: the features are this function's; the group's lanes
                // are initialised.
                unsafe { self.packet_avx2::<ANY>(rays, &prepared, group, out) };
            }
        }
    }

    /// Traces the rays `group` (at least two, one octant, all of them
    /// prepared in `prepared`) through the tree together.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; `prepared[i]` is initialised for every
    /// bit `i` of `group`; the tree is at most `FIXED_STACK_DEPTH` deep.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,popcnt,lzcnt,bmi1,bmi2")]
    unsafe fn packet_avx2<const ANY: bool>(
        &self,
        rays: &[Ray],
        prepared: &[MaybeUninit<PreparedRay>; PACKET_SIZE],
        group: u32,
        out: &mut [SlotHit; PACKET_SIZE],
    ) {
        use super::avx2::planes;
        use super::scalar;
        use super::sse::NodeRay;
        use super::sse::origin_and_step;
        use super::triangles::TriRay;
        use std::arch::x86_64::*;

        let nodes = &self.cwbvh.nodes[..];
        let prep = |i: usize| unsafe { prepared[i].assume_init_ref() };
        let lead = prep(group.trailing_zeros() as usize);

        // The per-ray constants of the node test, one lane a ray, computed as
        // `sse::NodeRay::new` does. Lanes outside the group get a `tmax` of
        // −1, below every entry distance (≥ 0): they never hit a box.
        let mut o = [[0.0f32; PACKET_SIZE]; 3];
        let mut inv = [[0.0f32; PACKET_SIZE]; 3];
        let mut err = [[0.0f32; PACKET_SIZE]; 3];
        let mut tmax = [-1.0f32; PACKET_SIZE];
        let mut bits = group;
        while bits != 0 {
            let i = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let r = prep(i);
            let ray = scalar::NodeRay::new(r, &nodes[0]);
            for k in 0..3 {
                o[k][i] = ray.o[k];
                inv[k][i] = ray.inv[k];
                err[k][i] = ray.err[k];
            }
            tmax[i] = r.tmax;
        }
        // The octant's near and far planes, as the single-ray test reads them.
        let NodeRay { near, far, .. } = NodeRay::new(lead, &nodes[0]);
        // Children in near-to-far order: priority `slot ^ oct`, highest first.
        let oct = lead.oct_inv4 & 7;
        // The rays' triangle-test constants, one lane a ray, where all of them
        // permute the axes alike (and the tree holds only triangles).
        let shared_axes = if self.has_others {
            None
        } else {
            PacketTriangleRays::new(prepared, group)
        };

        // SAFETY: all loads below are within a node (80 bytes, the layout
        // `sse` asserts) or within the local arrays.
        unsafe {
            let load = |a: &[f32; PACKET_SIZE]| _mm256_loadu_ps(a.as_ptr());
            let ov = o.each_ref().map(load);
            let iv = inv.each_ref().map(load);
            let ev_err = err.each_ref().map(load);
            let mut tmax_v = load(&tmax);
            let mut alive = group;

            let mut stack = [MaybeUninit::<Entry>::uninit(); STACK];
            let mut len = 0usize;
            let (mut node_index, mut mask) = (0u32, group);
            loop {
                let node = nodes.get_unchecked(node_index as usize);
                let base = (node as *const super::CwBvhNode).cast::<u8>();
                let (p, ext) = origin_and_step(base);
                let (p, ext) = (
                    std::mem::transmute::<__m128, [f32; 4]>(p),
                    std::mem::transmute::<__m128, [f32; 4]>(ext),
                );
                // a = (p − o)·inv, ev = e·inv, an/af = a ∓ err, per axis.
                let mut an = [_mm256_setzero_ps(); 3];
                let mut af = [_mm256_setzero_ps(); 3];
                let mut ev = [_mm256_setzero_ps(); 3];
                for k in 0..3 {
                    let a = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(p[k]), ov[k]), iv[k]);
                    ev[k] = _mm256_mul_ps(_mm256_set1_ps(ext[k]), iv[k]);
                    an[k] = _mm256_sub_ps(a, ev_err[k]);
                    af[k] = _mm256_add_ps(a, ev_err[k]);
                }
                // The children's planes as floats, [near x, y, z, far x, y, z][slot].
                let mut q = Planes([[0.0; PACKET_SIZE]; 6]);
                for k in 0..3 {
                    _mm256_store_ps(q.0[k].as_mut_ptr(), planes(base, near[k]));
                    _mm256_store_ps(q.0[3 + k].as_mut_ptr(), planes(base, far[k]));
                }
                let bc = |plane: usize, slot: usize| _mm256_broadcast_ss(&q.0[plane][slot]);

                let meta = node.child_meta;
                let mut prim_bits = [0u32; PACKET_SIZE];
                let mut leaf_rays = 0u32;
                let mut leaf_hits = [0u32; PACKET_SIZE];
                let mut inner_hits = [0u32; PACKET_SIZE];
                // The inner children hit, bit `slot ^ oct` (near-to-far priority).
                let mut inner_by_priority = 0u32;
                let mut inner_tn = [_mm256_setzero_ps(); PACKET_SIZE];
                // The non-empty slots (meta ≠ 0), lowest first.
                let mut slots = !(_mm_movemask_epi8(_mm_cmpeq_epi8(
                    _mm_loadl_epi64(meta.as_ptr().cast()),
                    _mm_setzero_si128(),
                )) as u32)
                    & 0xff;
                while slots != 0 {
                    let slot = slots.trailing_zeros() as usize;
                    slots &= slots - 1;
                    // The single-ray AVX2 test's operations in its order:
                    // max/min(slab, acc), so a NaN slab distance yields acc.
                    let tn = _mm256_max_ps(
                        _mm256_fmadd_ps(bc(2, slot), ev[2], an[2]),
                        _mm256_setzero_ps(),
                    );
                    let tn = _mm256_max_ps(_mm256_fmadd_ps(bc(1, slot), ev[1], an[1]), tn);
                    let tn = _mm256_max_ps(_mm256_fmadd_ps(bc(0, slot), ev[0], an[0]), tn);
                    let tf = _mm256_min_ps(_mm256_fmadd_ps(bc(5, slot), ev[2], af[2]), tmax_v);
                    let tf = _mm256_min_ps(_mm256_fmadd_ps(bc(4, slot), ev[1], af[1]), tf);
                    let tf = _mm256_min_ps(_mm256_fmadd_ps(bc(3, slot), ev[0], af[0]), tf);
                    let hit = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(tn, tf)) as u32 & mask;
                    if hit == 0 {
                        continue;
                    }
                    if node.imask & (1 << slot) != 0 {
                        inner_hits[slot] = hit;
                        inner_tn[slot] = tn;
                        inner_by_priority |= 1 << (slot as u32 ^ oct);
                    } else {
                        // A leaf: `count` primitives (unary in the top 3
                        // bits) from offset `meta & 31`.
                        let prims = ((meta[slot] >> 5) as u32) << (meta[slot] & 31);
                        leaf_rays |= hit;
                        leaf_hits[slot] = hit;
                        // Each ray's primitives, for the ray-by-ray test.
                        if shared_axes.is_none() {
                            let mut h = hit;
                            while h != 0 {
                                let i = h.trailing_zeros() as usize;
                                h &= h - 1;
                                prim_bits[i] |= prims;
                            }
                        }
                    }
                }

                // The leaves first, as the single-ray traversal tests a
                // node's primitives before its children: a triangle at a time
                // against the rays that hit its leaf where the packet allows
                // it, else ray by ray.
                if leaf_rays != 0
                    && let Some(tri) = &shared_axes
                {
                    for slot in 0..PACKET_SIZE {
                        let hit = leaf_hits[slot];
                        if hit == 0 {
                            continue;
                        }
                        let first = node.primitive_base_idx + (meta[slot] & 31) as u32;
                        for p in first..first + (meta[slot] >> 5).count_ones() {
                            let rays_left = hit & alive;
                            if rays_left == 0 {
                                break;
                            }
                            let found = self.triangle_against_packet(
                                p, tri, rays_left, prep, &mut tmax, tmax_v, out,
                            );
                            if found != 0 {
                                if ANY {
                                    alive &= !found;
                                } else {
                                    tmax_v = load(&tmax);
                                }
                            }
                        }
                    }
                    // (`alive` is never empty when a node is entered.)
                    if ANY && alive == 0 {
                        return;
                    }
                } else if leaf_rays != 0 {
                    let mut lr = leaf_rays;
                    while lr != 0 {
                        let i = lr.trailing_zeros() as usize;
                        lr &= lr - 1;
                        let r = prep(i);
                        let tr = TriRay::new(r);
                        let hit = self.intersect_primitives::<ANY, true>(
                            node.primitive_base_idx,
                            prim_bits[i],
                            &rays[i],
                            r,
                            &tr,
                            tmax[i],
                        );
                        if let Some(h) = hit {
                            out[i] = Some(h);
                            if ANY {
                                alive &= !(1 << i);
                            } else {
                                tmax[i] = h.1;
                            }
                        }
                    }
                    if ANY {
                        if alive == 0 {
                            return;
                        }
                    } else {
                        tmax_v = load(&tmax);
                    }
                }

                // Push the inner children hit, far to near, so the nearest
                // is on top.
                while inner_by_priority != 0 {
                    let priority = inner_by_priority.trailing_zeros();
                    inner_by_priority &= inner_by_priority - 1;
                    let slot = (priority ^ oct) as usize;
                    let hit = inner_hits[slot] & alive;
                    if hit != 0 {
                        let before = node.imask as u32 & !(u32::MAX << slot);
                        // Never full: each level pushes at most 8 entries.
                        assert!(len < STACK, "BVH packet stack overflow");
                        stack[len].write(Entry {
                            tn: inner_tn[slot],
                            node: node.child_base_idx + before.count_ones(),
                            rays: hit,
                        });
                        len += 1;
                    }
                }

                // The next node: the top entry with a ray that can still
                // find a nearer hit in it.
                loop {
                    if len == 0 {
                        return;
                    }
                    len -= 1;
                    let e = stack[len].assume_init_ref();
                    let mut m = e.rays & alive;
                    if !ANY {
                        m &= _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(e.tn, tmax_v)) as u32;
                    }
                    if m != 0 {
                        node_index = e.node;
                        mask = m;
                        break;
                    }
                }
            }
        }
    }
}

impl Bvh {
    /// The triangle in slot `slot` against the rays `rays` (lanes of
    /// `tri`): the watertight test (`triangles::watertight`) with the
    /// triangle's coordinates broadcast and one ray a lane, so each (ray,
    /// triangle) result is bit-identical to the single-ray test's; a ray
    /// with an edge function
    /// exactly 0 takes the scalar test (`intersect_triangle`, with its
    /// `f64` fallback), as the single-ray block test does. A ray whose hit
    /// is nearer than its `tmax[i]` gets it in `out[i]` and `tmax[i]`
    /// lowered (with `ANY` too). Returns the rays hit.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn triangle_against_packet<'a>(
        &self,
        slot: u32,
        tri: &PacketTriangleRays,
        rays: u32,
        prep: impl Fn(usize) -> &'a PreparedRay,
        tmax: &mut [f32; PACKET_SIZE],
        tmax_v: std::arch::x86_64::__m256,
        out: &mut [SlotHit; PACKET_SIZE],
    ) -> u32 {
        use super::triangles::{Lanes, watertight};
        use crate::intersect::intersect_triangle;
        use std::arch::x86_64::*;

        let blk = &self.blocks[slot as usize / 4];
        let lane = slot as usize % 4;
        // SAFETY: AVX2 is the caller's contract (it is inlined into
        // `packet_avx2`).
        unsafe {
            let k = [tri.kx, tri.ky, tri.kz];
            let at = |vertex: usize, k: usize| blk.v[vertex][k][lane];
            // (Written out: see `triangles::avx2::pair`.)
            let v = [
                [at(0, k[0]), at(0, k[1]), at(0, k[2])],
                [at(1, k[0]), at(1, k[1]), at(1, k[2])],
                [at(2, k[0]), at(2, k[1]), at(2, k[2])],
            ];
            let v = [
                [
                    _mm256_set1_ps(v[0][0]),
                    _mm256_set1_ps(v[0][1]),
                    _mm256_set1_ps(v[0][2]),
                ],
                [
                    _mm256_set1_ps(v[1][0]),
                    _mm256_set1_ps(v[1][1]),
                    _mm256_set1_ps(v[1][2]),
                ],
                [
                    _mm256_set1_ps(v[2][0]),
                    _mm256_set1_ps(v[2][1]),
                    _mm256_set1_ps(v[2][2]),
                ],
            ];
            let o = [tri.okx, tri.oky, tri.okz];
            let s = [tri.sx, tri.sy, tri.sz];
            let hit = watertight::<__m256, false>(v, o, s, tmax_v, rays);
            let exact_zero = hit.exact_zero;
            let mut found = 0u32;
            let mut m = hit.hits;
            if m != 0 {
                let (b1, b2) = (hit.w1.mul(hit.rcp), hit.w2.mul(hit.rcp));
                while m != 0 {
                    let i = m.trailing_zeros();
                    m &= m - 1;
                    let (t, b1, b2) = (hit.t.lane(i), b1.lane(i), b2.lane(i));
                    out[i as usize] = Some((slot, t, b1, b2));
                    tmax[i as usize] = t;
                    found |= 1 << i;
                }
            }
            let mut fallback = exact_zero;
            while fallback != 0 {
                let i = fallback.trailing_zeros() as usize;
                fallback &= fallback - 1;
                let vertex = |k| blk.vertex(k, lane);
                if let Some((t, b1, b2)) =
                    intersect_triangle(prep(i), &vertex(0), &vertex(1), &vertex(2), tmax[i])
                {
                    out[i] = Some((slot, t, b1, b2));
                    tmax[i] = t;
                    found |= 1 << i;
                }
            }
            found
        }
    }
}

/// The per-ray constants of the watertight triangle test for a packet whose
/// rays all permute the axes alike (`kx`, `ky`, `kz`), one lane a ray (the
/// broadcasts of `triangles::sse::TriRay`, side by side).
#[cfg(target_arch = "x86_64")]
struct PacketTriangleRays {
    kx: usize,
    ky: usize,
    kz: usize,
    okx: std::arch::x86_64::__m256,
    oky: std::arch::x86_64::__m256,
    okz: std::arch::x86_64::__m256,
    sx: std::arch::x86_64::__m256,
    sy: std::arch::x86_64::__m256,
    sz: std::arch::x86_64::__m256,
}

#[cfg(target_arch = "x86_64")]
impl PacketTriangleRays {
    /// `None` unless every ray of `group` (initialised in `prepared`) has
    /// the same axis permutation.
    #[inline(always)]
    fn new(prepared: &[MaybeUninit<PreparedRay>; PACKET_SIZE], group: u32) -> Option<Self> {
        // SAFETY: the lanes of `group` are initialised (the caller's contract).
        let prep = |i: usize| unsafe { prepared[i].assume_init_ref() };
        let lead = prep(group.trailing_zeros() as usize);
        let mut c = [[0.0f32; PACKET_SIZE]; 6];
        let mut bits = group;
        while bits != 0 {
            let i = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let r = prep(i);
            if (r.kx, r.ky, r.kz) != (lead.kx, lead.ky, lead.kz) {
                return None;
            }
            for (k, x) in [r.okx, r.oky, r.okz, r.sx, r.sy, r.sz]
                .into_iter()
                .enumerate()
            {
                c[k][i] = x;
            }
        }
        // SAFETY: unaligned loads of local arrays (SSE/AVX loads of `f32`s
        // are safe to express as `_mm256_loadu_ps` where AVX is enabled,
        // which holds inside `packet_avx2`, the only caller).
        let load =
            |a: &[f32; PACKET_SIZE]| unsafe { std::arch::x86_64::_mm256_loadu_ps(a.as_ptr()) };
        Some(PacketTriangleRays {
            kx: lead.kx.min(2),
            ky: lead.ky.min(2),
            kz: lead.kz.min(2),
            okx: load(&c[0]),
            oky: load(&c[1]),
            okz: load(&c[2]),
            sx: load(&c[3]),
            sy: load(&c[4]),
            sz: load(&c[5]),
        })
    }
}

/// The bits of an octant that the node test and the child order depend on:
/// the signs of the inverse direction (near and far planes) and `oct_inv4`.
#[inline(always)]
fn octant_key(r: &PreparedRay) -> u32 {
    let neg = r.inv_dir.to_array().map(|i| i.is_sign_negative() as u32);
    (r.oct_inv4 & 7) | neg[0] << 3 | neg[1] << 4 | neg[2] << 5
}

/// Stack capacity: at most 8 children pushed per level, one popped.
const STACK: usize = PACKET_SIZE * FIXED_STACK_DEPTH;

#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Entry {
    /// The rays' entry distances to the node's box.
    tn: std::arch::x86_64::__m256,
    node: u32,
    /// The rays that hit the box.
    rays: u32,
}

#[repr(C, align(32))]
struct Planes([[f32; PACKET_SIZE]; 6]);

#[cfg(test)]
mod tests {
    use super::super::tests::{assets, check, random_ray, random_scene};
    use super::*;
    use crate::intersect::Primitive;
    use crate::intersect::tests::Rng;
    use glam::{DVec3, Vec3};
    use proptest::prelude::*;

    /// The packet answers equal the single-ray ones: the same hit (primitive,
    /// t, barycentrics), or, between primitives hit at exactly the same t,
    /// possibly the other one; the same occlusion.
    fn check_packets(bvh: &Bvh, rays: &[Ray]) -> Result<(), String> {
        let mut hits = vec![None; rays.len()];
        let mut blocked = vec![false; rays.len()];
        bvh.closest_hits(rays, &mut hits);
        bvh.occluded_each(rays, &mut blocked);
        for ((ray, got), blocked) in rays.iter().zip(&hits).zip(&blocked) {
            let want = bvh.closest_hit(ray);
            let same = match (got, want) {
                (Some(g), Some(w)) => *g == w || (g.prim != w.prim && g.t == w.t),
                (g, w) => *g == w,
            };
            if !same {
                return Err(format!("ray {ray:?}: packet {got:?}, single {want:?}"));
            }
            if *blocked != bvh.occluded(ray) {
                return Err(format!("ray {ray:?}: packet occluded {blocked}"));
            }
        }
        Ok(())
    }

    /// `n` rays from near `origin` toward near `target`: the coherent rays of
    /// a packet (one octant, mostly), with `tmax` bounded now and then.
    fn coherent_rays(
        rng: &mut Rng,
        origin: DVec3,
        target: DVec3,
        spread: f64,
        n: usize,
    ) -> Vec<Ray> {
        (0..n)
            .map(|i| {
                let o = origin + rng.unit() * spread * 0.1;
                let d = target + rng.unit() * spread - o;
                let tmax = if i % 3 == 0 {
                    (rng.range(0.2, 1.5) * d.length()) as f32
                } else {
                    f32::INFINITY
                };
                Ray::new(o.as_vec3(), d.as_vec3(), tmax)
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        /// Random scenes (triangles, spheres, disks, at any scale): coherent
        /// packets, incoherent ones (mixed octants, zero direction
        /// components, rays that hit nothing), chunks shorter than 8.
        #[test]
        fn packets_match_single_rays(seed in any::<u64>(), n in 0usize..150, log_scale in -4.0f64..4.0, len in 1usize..40) {
            let mut rng = Rng(seed);
            let scale = 10f64.powf(log_scale);
            let prims = random_scene(&mut rng, n, scale, DVec3::ZERO);
            // With spheres and disks (leaves ray by ray), and triangles
            // only (leaves a triangle at a time against the packet).
            let triangles: Vec<Primitive> =
                prims.iter().filter(|p| matches!(p, Primitive::Triangle(_))).copied().collect();
            let (bvh, bvh_triangles) = (Bvh::build(&prims), Bvh::build(&triangles));
            let origin = rng.unit() * scale * rng.range(0.5, 3.0);
            let target = rng.unit() * scale * 0.5;
            let spread = scale * rng.log_range(1e-3, 0.5);
            let coherent = coherent_rays(&mut rng, origin, target, spread, len);
            let incoherent: Vec<Ray> =
                (0..len).map(|_| random_ray(&mut rng, &prims, scale, DVec3::ZERO)).collect();
            for rays in [&coherent, &incoherent] {
                for bvh in [&bvh, &bvh_triangles] {
                    if let Err(e) = check_packets(bvh, rays) {
                        return Err(TestCaseError::fail(e));
                    }
                }
            }
        }
    }

    /// The bunny's camera rays, 8 neighbouring pixels a packet, and shadow
    /// rays from their hits toward a point light: identical to single rays,
    /// hit for hit (there are no exact ties on a closed mesh).
    #[test]
    fn bunny_camera_and_shadow_packets_match_single_rays() {
        let prims = crate::ray_sets::load_triangles(&assets().join("bunny.obj")).unwrap();
        let bvh = Bvh::build(&prims);
        let sets = crate::ray_sets::ray_sets(&prims, &bvh, 96);
        for rays in [&sets.camera, &sets.shadow, &sets.diffuse] {
            let mut hits = vec![None; rays.len()];
            bvh.closest_hits(rays, &mut hits);
            let mut blocked = vec![false; rays.len()];
            bvh.occluded_each(rays, &mut blocked);
            let mut found = 0;
            for ((ray, hit), blocked) in rays.iter().zip(&hits).zip(&blocked) {
                assert_eq!(*hit, bvh.closest_hit(ray), "{ray:?}");
                assert_eq!(*blocked, bvh.occluded(ray), "{ray:?}");
                found += hit.is_some() as usize;
            }
            // Not trivial: some rays hit the model, some do not.
            assert!(found > 0 && found < rays.len(), "{found} of {}", rays.len());
        }
    }

    /// Rays through the vertices and edge midpoints of a triangulated grid:
    /// with a power-of-two `dz` and integer coordinates, the watertight test's
    /// edge functions come out exactly 0 there, which sends the packet's
    /// triangle test to its scalar fallback (`exact_zero`; checked when the
    /// test was written, by making the fallback panic). Every ray hits
    /// the grid (no crack at a shared vertex or edge), as the single ray does.
    #[test]
    fn packets_through_vertices_and_edges_match_single_rays() {
        let mut prims = Vec::new();
        for i in -3..3 {
            for j in -3..3 {
                let corner = |di: i32, dj: i32| Vec3::new((i + di) as f32, (j + dj) as f32, 0.0);
                prims.push(Primitive::Triangle([
                    corner(0, 0),
                    corner(1, 0),
                    corner(1, 1),
                ]));
                prims.push(Primitive::Triangle([
                    corner(0, 0),
                    corner(1, 1),
                    corner(0, 1),
                ]));
            }
        }
        let bvh = Bvh::build(&prims);
        let origin = Vec3::new(0.0, 0.0, 4.0);
        // Interior vertices, and midpoints of horizontal, vertical and
        // diagonal edges, in half units; |x|, |y| < 3 keeps dz the dominant axis.
        let rays: Vec<Ray> = (-5..=5)
            .flat_map(|x| (-5..=5).map(move |y| Vec3::new(x as f32 * 0.5, y as f32 * 0.5, 0.0)))
            .map(|target| Ray::infinite(origin, target - origin))
            .collect();
        check_packets(&bvh, &rays).unwrap();
        let mut hits = vec![None; rays.len()];
        bvh.closest_hits(&rays, &mut hits);
        for (ray, hit) in rays.iter().zip(&hits) {
            let hit = hit.unwrap_or_else(|| panic!("{ray:?} fell through the grid"));
            assert_eq!(hit.t, 1.0, "{ray:?}");
        }
    }

    /// Without AVX2 (or on another CPU) the packets are single rays: the
    /// same answers as one ray at a time, which are brute force's.
    #[test]
    fn packets_without_avx2_are_single_rays() {
        let mut rng = Rng(5);
        let prims: Vec<Primitive> = random_scene(&mut rng, 200, 1.0, DVec3::ZERO);
        let mut bvh = Bvh::build(&prims);
        bvh.set_width(crate::cpu::Width::Scalar);
        let rays = coherent_rays(&mut rng, DVec3::new(3.0, 0.5, 0.2), DVec3::ZERO, 0.3, 37);
        check_packets(&bvh, &rays).unwrap();
        for ray in &rays {
            check(&bvh, &prims, ray).unwrap();
        }
    }
}
