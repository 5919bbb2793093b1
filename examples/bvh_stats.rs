//! Where a closest hit spends its work: an offline re-traversal of a scene's
//! CWBVH that counts, per ray, what `Bvh::closest_hit` does (node tests,
//! child boxes hit, primitive blocks and triangles tested, stack pops, work
//! after the final hit), and how much of it the 8-bit quantised child boxes
//! cause (each hit child is also tested against its exact box, the union of
//! its primitives' boxes). Issue #13: the kitchen's closest hits run at half
//! of Embree's speed, the Cornell box's at Embree's.
//!
//! `cargo run --release --example bvh_stats -- SCENE.toml [--rays N] [--box LO,HI] [--leaf 1..3] [--search D] [--presplit | --split LOW,HIGH] [--reinsert R]`
//!
//! The rays are `examples/scene_rays.rs`'s (the same seed: from points uniform
//! in the box, directions uniform on the sphere, unbounded). With no build
//! option the tree is `World::build`'s (and each ray's hit is checked against
//! `Bvh::closest_hit`); the options rebuild it with other obvhs parameters,
//! for comparing builds by their counts. The traversal follows
//! `Bvh::traverse_with` (node groups, primitives before children, the child
//! with the highest octant-ordered bit first) with a plain `f64` slab test
//! (the renderer's adds a slack of a few ulps), so its counts are the
//! renderer's up to boxes grazed within rounding.

use glam::Vec3;
use illum::intersect::{PreparedRay, Primitive, Ray, intersect_triangle, primitive_bounds};
use illum::rng::Rng;
use illum::scene::load_scene;
use illum::world::{PrimRef, World};
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::reinsertion::ReinsertionOptimizer,
    cwbvh::{CwBvh, bvh2_to_cwbvh::bvh2_to_cwbvh, node::CwBvhNode},
    ploc::{PlocBuilder, PlocSearchDistance},
    triangle::Triangle,
};
use std::path::Path;

/// The build parameters that differ from `Bvh::build`'s.
#[derive(Clone, Debug)]
struct Options {
    leaf: u32,
    search: Option<PlocSearchDistance>,
    presplit: bool,
    /// `--split LOW,HIGH`: obvhs's `split_aabbs_precise` with these area
    /// thresholds (times the mean box half area) instead of the preset's.
    split: Option<(f32, f32)>,
    reinsert: Option<f32>,
}

impl Options {
    fn is_default(&self) -> bool {
        self.leaf == 3
            && self.search.is_none()
            && !self.presplit
            && self.split.is_none()
            && self.reinsert.is_none()
    }
}

/// A tree and its primitives in slot order.
struct Tree {
    cw: CwBvh,
    slots: Vec<Primitive>,
    /// Per node, per child slot, the exact box (union of its primitives').
    exact: Vec<[Aabb; 8]>,
    /// Per node, its exact box.
    exact_node: Vec<Aabb>,
}

fn build(prims: &[Primitive], o: &Options) -> Tree {
    let params = BvhBuildParams::medium_build();
    let mut aabbs = Vec::new();
    let mut ids = Vec::new();
    for (i, p) in prims.iter().enumerate() {
        if let Some((lo, hi)) = primitive_bounds(p) {
            aabbs.push(Aabb::new(lo.into(), hi.into()));
            ids.push(i as u32);
        }
    }
    let mut indices: Vec<u32> = (0..aabbs.len() as u32).collect();
    if o.presplit || o.split.is_some() {
        let tris: Vec<Triangle> = ids
            .iter()
            .map(|&i| match prims[i as usize] {
                Primitive::Triangle([a, b, c]) => Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                },
                _ => panic!("--presplit: triangles only"),
            })
            .collect();
        let (mut sum, mut largest) = (0.0f32, 0.0f32);
        for a in &aabbs {
            sum += a.half_area();
            largest = largest.max(a.half_area());
        }
        let before = aabbs.len();
        let mean = sum / before as f32;
        if let Some((low, high)) = o.split {
            obvhs::splits::split_aabbs_precise(
                &mut aabbs,
                &mut indices,
                &tris,
                mean * low,
                mean * high,
                1.8,
                1.6,
                12,
                12,
            );
        } else {
            obvhs::splits::split_aabbs_preset(&mut aabbs, &mut indices, &tris, mean, largest);
        }
        println!(
            "presplit: {before} boxes -> {} ({} more)",
            aabbs.len(),
            aabbs.len() - before
        );
    }
    let mut bvh2 = PlocBuilder::with_capacity(aabbs.len()).build(
        o.search.unwrap_or(params.ploc_search_distance),
        &aabbs,
        indices,
        params.sort_precision,
        params.search_depth_threshold,
    );
    ReinsertionOptimizer::default().run(
        &mut bvh2,
        o.reinsert.unwrap_or(params.reinsertion_batch_ratio),
        None,
    );
    let mut cw = bvh2_to_cwbvh(&bvh2, o.leaf, true, false);
    for index in cw.primitive_indices.iter_mut() {
        *index = ids[*index as usize];
    }
    tree(cw, prims)
}

fn tree(cw: CwBvh, prims: &[Primitive]) -> Tree {
    let slots: Vec<Primitive> = cw
        .primitive_indices
        .iter()
        .map(|&i| prims[i as usize])
        .collect();
    let boxes: Vec<Aabb> = slots
        .iter()
        .map(|p| {
            let (lo, hi) = primitive_bounds(p).expect("finite");
            Aabb::new(lo.into(), hi.into())
        })
        .collect();
    let n = cw.nodes.len();
    let mut exact = vec![[Aabb::empty(); 8]; n];
    let mut exact_node = vec![Aabb::empty(); n];
    // Children have higher indices than their parent: fill from the back.
    for ni in (0..n).rev() {
        let node = &cw.nodes[ni];
        let mut all = Aabb::empty();
        for (c, exact_box) in exact[ni].iter_mut().enumerate() {
            if node.is_child_empty(c) {
                continue;
            }
            let b = if node.is_leaf(c) {
                let (start, count) = node.child_primitives(c);
                let mut b = Aabb::empty();
                for s in start..start + count {
                    b = b.union(&boxes[s as usize]);
                }
                b
            } else {
                let ci = node.child_node_index(c) as usize;
                assert!(ci > ni, "child index below its parent");
                exact_node[ci]
            };
            *exact_box = b;
            all = all.union(&b);
        }
        exact_node[ni] = all;
    }
    Tree {
        cw,
        slots,
        exact,
        exact_node,
    }
}

/// Entry distance of the ray into `b` within `[0, tmax]`, or `None`.
fn slab(o: Vec3, inv: Vec3, b: &Aabb, tmax: f32) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, tmax as f64);
    for k in 0..3 {
        let (lo, hi) = (b.min[k] as f64, b.max[k] as f64);
        let (ok, ik) = (o[k] as f64, inv[k] as f64);
        if ik.is_infinite() {
            if ok < lo || ok > hi {
                return None;
            }
            continue;
        }
        let (a, c) = ((lo - ok) * ik, (hi - ok) * ik);
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    (t0 <= t1).then_some(t0)
}

/// Counts summed over the rays.
#[derive(Default, Debug, Clone)]
struct Counts {
    rays: u64,
    hits: u64,
    nodes: u64,
    inner_hit: u64,
    inner_false: u64,
    leaf_hit: u64,
    leaf_false: u64,
    prims: u64,
    prims_false: u64,
    prims_hit_box: u64,
    blocks: u64,
    pops: u64,
    nodes_after_last: u64,
    nodes_beyond_t: u64,
    prims_beyond_t: u64,
    mismatches: u64,
}

fn trace(t: &Tree, ray: &Ray, c: &mut Counts) -> Option<f32> {
    c.rays += 1;
    let r = PreparedRay::new(ray)?;
    let oct = r.oct_inv4;
    let nodes = &t.cw.nodes;
    let mut tmax = ray.tmax;
    let mut best: Option<f32> = None;
    // (node index visited, its exact entry distance) for the late-hit counts.
    let mut visited: Vec<(u32, f64)> = Vec::new();
    let mut tested: Vec<(f64, u32)> = Vec::new();
    let mut last_hit_visit = 0usize;
    let mut stack: Vec<(u32, u32)> = Vec::new();

    let test_node = |ni: usize, tmax: f32, c: &mut Counts| -> u32 {
        let node: &CwBvhNode = &nodes[ni];
        c.nodes += 1;
        let (child_bits, bit_index) = node.get_child_and_index_bits(oct);
        let mut mask = 0u32;
        for k in 0..8 {
            if node.is_child_empty(k) {
                continue;
            }
            if slab(r.origin, r.inv_dir, &node.child_aabb(k), tmax).is_none() {
                continue;
            }
            let exact = slab(r.origin, r.inv_dir, &t.exact[ni][k], tmax).is_some();
            if node.is_leaf(k) {
                c.leaf_hit += 1;
                c.leaf_false += !exact as u64;
                if !exact {
                    c.prims_false += node.child_primitives(k).1 as u64;
                }
            } else {
                c.inner_hit += 1;
                c.inner_false += !exact as u64;
            }
            let bits = ((child_bits >> (8 * k)) & 0xff) as u32;
            let index = ((bit_index >> (8 * k)) & 0xff) as u32;
            mask |= bits << index;
        }
        mask
    };

    let root_hits = test_node(0, tmax, c);
    visited.push((
        0,
        slab(r.origin, r.inv_dir, &t.exact_node[0], tmax).unwrap_or(f64::INFINITY),
    ));
    let mut group = (
        nodes[0].child_base_idx,
        (root_hits & 0xff00_0000) | nodes[0].imask as u32,
    );
    let mut prim_base = nodes[0].primitive_base_idx;
    let mut prim_bits = root_hits & 0x00ff_ffff;
    if root_hits == 0 {
        return None;
    }
    loop {
        if prim_bits != 0 {
            let mut blocks = 0u32;
            let mut last_block = u32::MAX;
            let mut bits = prim_bits;
            while bits != 0 {
                let slot = prim_base + bits.trailing_zeros();
                bits &= bits - 1;
                if slot / 4 != last_block {
                    blocks += 1;
                    last_block = slot / 4;
                }
                c.prims += 1;
                let (lo, hi) = primitive_bounds(&t.slots[slot as usize]).expect("finite");
                let pb = Aabb::new(lo.into(), hi.into());
                if let Some(e) = slab(r.origin, r.inv_dir, &pb, tmax) {
                    c.prims_hit_box += 1;
                    tested.push((e, slot));
                } else {
                    tested.push((f64::INFINITY, slot));
                }
                if let Primitive::Triangle([a, b, cc]) = t.slots[slot as usize] {
                    let v = |p: Vec3| [p.x, p.y, p.z, 0.0];
                    if let Some((th, _, _)) = intersect_triangle(&r, &v(a), &v(b), &v(cc), tmax) {
                        best = Some(th);
                        tmax = th;
                        last_hit_visit = visited.len();
                    }
                } else {
                    panic!("triangles only");
                }
            }
            c.blocks += blocks as u64;
            prim_bits = 0;
        }
        if group.1 & 0xff00_0000 != 0 {
            let bits = group.1;
            let child_bit = 31 - bits.leading_zeros();
            group.1 &= !(1u32 << child_bit);
            if group.1 & 0xff00_0000 != 0 {
                stack.push(group);
            }
            let slot_index = (child_bit - 24) ^ (oct & 0xff);
            let relative = (bits & !(u32::MAX << slot_index)).count_ones();
            let ni = (group.0 + relative) as usize;
            let hits = test_node(ni, tmax, c);
            visited.push((
                ni as u32,
                slab(r.origin, r.inv_dir, &t.exact_node[ni], f32::INFINITY)
                    .unwrap_or(f64::INFINITY),
            ));
            group = (
                nodes[ni].child_base_idx,
                (hits & 0xff00_0000) | nodes[ni].imask as u32,
            );
            prim_base = nodes[ni].primitive_base_idx;
            prim_bits = hits & 0x00ff_ffff;
        } else {
            group.1 = 0;
        }
        if prim_bits == 0 && group.1 & 0xff00_0000 == 0 {
            match stack.pop() {
                Some(g) => {
                    c.pops += 1;
                    group = g
                }
                None => break,
            }
        }
    }
    let t_final = best.map_or(f64::INFINITY, |t| t as f64);
    c.hits += best.is_some() as u64;
    c.nodes_after_last += (visited.len() - last_hit_visit) as u64;
    c.nodes_beyond_t += visited.iter().filter(|v| v.1 > t_final).count() as u64;
    c.prims_beyond_t += tested.iter().filter(|v| v.0 > t_final).count() as u64;
    best
}

/// Tree shape: nodes, leaves, primitives per leaf, children per node, SAH
/// terms (relative to the root's area), and the quantised/exact box area
/// ratio per level.
fn shape(t: &Tree) {
    let nodes = &t.cw.nodes;
    let sa = |b: &Aabb| b.surface_area() as f64;
    let root_sa = sa(&t.exact_node[0]);
    let (mut leaves, mut leaf_prims, mut children) = (0u64, 0u64, 0u64);
    let (mut node_sah_q, mut node_sah_x, mut prim_sah_q, mut prim_sah_x) = (0.0, 0.0, 0.0, 0.0);
    let mut level = vec![0usize; nodes.len()];
    // per level: (children, sum of ratios, sum q area, sum exact area)
    let mut per_level: Vec<(u64, f64, f64, f64)> = Vec::new();
    for ni in 0..nodes.len() {
        let node = &nodes[ni];
        for k in 0..8 {
            if node.is_child_empty(k) {
                continue;
            }
            children += 1;
            let q = sa(&node.child_aabb(k));
            let x = sa(&t.exact[ni][k]);
            let l = level[ni];
            if per_level.len() <= l {
                per_level.resize(l + 1, (0, 0.0, 0.0, 0.0));
            }
            let e = &mut per_level[l];
            e.0 += 1;
            e.1 += if x > 0.0 { q / x } else { 1.0 };
            e.2 += q;
            e.3 += x;
            if node.is_leaf(k) {
                let n = node.child_primitives(k).1 as f64;
                leaves += 1;
                leaf_prims += n as u64;
                prim_sah_q += q / root_sa * n;
                prim_sah_x += x / root_sa * n;
            } else {
                let ci = node.child_node_index(k) as usize;
                level[ci] = l + 1;
                node_sah_q += q / root_sa;
                node_sah_x += x / root_sa;
            }
        }
    }
    println!(
        "tree: {} nodes, {} leaves, {:.2} prims/leaf, {:.2} children/node, {} slots",
        nodes.len(),
        leaves,
        leaf_prims as f64 / leaves as f64,
        children as f64 / nodes.len() as f64,
        t.slots.len()
    );
    println!(
        "SAH (per random ray through the root box): node tests {:.2} (exact boxes {:.2}), triangle tests {:.2} (exact {:.2})",
        1.0 + node_sah_q,
        1.0 + node_sah_x,
        prim_sah_q,
        prim_sah_x
    );
    for (l, e) in per_level.iter().enumerate() {
        println!(
            "  level {l:2}: {:6} children, mean area q/exact {:.3}, total {:.3}",
            e.0,
            e.1 / e.0 as f64,
            e.2 / e.3
        );
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = None;
    let (mut n, mut lo, mut hi) = (200_000usize, -0.8f32, 0.8f32);
    let mut o = Options {
        leaf: 3,
        search: None,
        presplit: false,
        split: None,
        reinsert: None,
    };
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--rays" => n = value().parse().expect("--rays N"),
            "--leaf" => o.leaf = value().parse().expect("--leaf 1..3"),
            "--reinsert" => o.reinsert = Some(value().parse().expect("--reinsert R")),
            "--presplit" => o.presplit = true,
            "--split" => {
                let v = value();
                let (a, b) = v.split_once(',').expect("--split LOW,HIGH");
                o.split = Some((a.parse().expect("LOW"), b.parse().expect("HIGH")));
            }
            "--search" => {
                o.search = Some(match value().as_str() {
                    "1" => PlocSearchDistance::Minimum,
                    "2" => PlocSearchDistance::VeryLow,
                    "6" => PlocSearchDistance::Low,
                    "14" => PlocSearchDistance::Medium,
                    "24" => PlocSearchDistance::High,
                    "32" => PlocSearchDistance::VeryHigh,
                    s => panic!("--search 1|2|6|14|24|32, not {s}"),
                })
            }
            "--box" => {
                let v = value();
                let (a, b) = v.split_once(',').expect("--box LO,HI");
                (lo, hi) = (a.parse().expect("LO"), b.parse().expect("HI"));
            }
            _ => scene = Some(a),
        }
    }
    let scene = scene.expect("usage: bvh_stats SCENE.toml [--rays N] [--box LO,HI] ...");
    let world = World::build(&load_scene(Path::new(&scene)).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let prims: Vec<Primitive> = world
        .prims()
        .iter()
        .map(|p| match *p {
            PrimRef::Triangle { mesh, tri } => {
                Primitive::Triangle(world.meshes()[mesh as usize].corners(tri as usize))
            }
            _ => panic!("bvh_stats: triangle scenes only"),
        })
        .collect();
    let bvh = world.bvh();
    let t = if o.is_default() {
        tree(bvh.cwbvh().clone(), &prims)
    } else {
        build(&prims, &o)
    };
    println!("{scene}: {o:?}");
    shape(&t);

    let mut rng = Rng::new(1, 2, 3);
    let mut uniform = |a: f32, b: f32| a + (b - a) * rng.next_f32();
    let mut c = Counts::default();
    for _ in 0..n {
        let origin = Vec3::new(uniform(lo, hi), uniform(lo, hi), uniform(lo, hi));
        let z = uniform(-1.0, 1.0);
        let phi = uniform(0.0, std::f32::consts::TAU);
        let rr = (1.0 - z * z).max(0.0).sqrt();
        let ray = Ray::infinite(origin, Vec3::new(rr * phi.cos(), rr * phi.sin(), z));
        let hit = trace(&t, &ray, &mut c);
        if o.is_default() && hit != bvh.closest_hit(&ray).map(|h| h.t) {
            c.mismatches += 1;
        }
    }
    let per = |x: u64| x as f64 / c.rays as f64;
    println!(
        "{} rays from [{lo}, {hi}]^3, {:.1} % hit; per ray:",
        c.rays,
        100.0 * per(c.hits)
    );
    println!(
        "  node tests {:.2}, stack pops {:.2}, inner children hit {:.2} (exact box missed: {:.2}), leaves hit {:.2} (exact missed: {:.2})",
        per(c.nodes),
        per(c.pops),
        per(c.inner_hit),
        per(c.inner_false),
        per(c.leaf_hit),
        per(c.leaf_false)
    );
    println!(
        "  blocks tested {:.2}, triangles tested {:.2} (from leaves whose exact box is missed: {:.2}; triangle box hit: {:.2})",
        per(c.blocks),
        per(c.prims),
        per(c.prims_false),
        per(c.prims_hit_box)
    );
    println!(
        "  node tests after the final hit was found {:.2}; nodes entered beyond the final t {:.2}, triangles whose box is entered beyond it {:.2}",
        per(c.nodes_after_last),
        per(c.nodes_beyond_t),
        per(c.prims_beyond_t)
    );
    if o.is_default() {
        println!(
            "  hits differing from Bvh::closest_hit: {} of {}",
            c.mismatches, c.rays
        );
    }
}
