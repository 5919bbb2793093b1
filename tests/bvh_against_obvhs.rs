//! Our traversal of obvhs's CWBVH finds exactly the hits that obvhs's own
//! traversal finds on the same tree (issue #5: the baseline of the ray
//! benchmarks), on the benchmarks' camera, diffuse-bounce and shadow rays
//! over the Stanford bunny (`../shared/assets`). Both use the same
//! watertight triangle test, so the closest hit must agree in primitive and
//! in t to the bit; the one known difference is obvhs's node test, which
//! clamps entry distances at an absolute 1e-4 and so misses closer hits
//! (the bunny is 0.15 units across): rays whose hit is that close are left out.

use illum::bvh::Bvh;
use illum::ray_sets::{ObvhsBaseline, load_triangles, ray_sets};
use std::path::Path;

#[test]
fn closest_hits_and_shadow_answers_match_obvhs_on_the_bunny() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets/bunny.obj");
    let prims = load_triangles(&path).unwrap();
    let bvh = Bvh::build(&prims);
    let obvhs = ObvhsBaseline::new(&bvh, &prims);
    let sets = ray_sets(&prims, &bvh, 256);
    let near = 2e-4;
    let (mut compared, mut hits) = (0, 0);
    for r in sets.camera.iter().chain(&sets.diffuse) {
        let ours = bvh.closest_hit(r);
        if ours.is_some_and(|h| h.t < near) {
            continue;
        }
        compared += 1;
        hits += ours.is_some() as usize;
        let theirs = obvhs.closest_hit(r);
        assert_eq!(
            ours.map(|h| (h.prim, h.t.to_bits())),
            theirs.map(|(p, t)| (p, t.to_bits())),
            "ray {r:?}"
        );
    }
    assert!(
        compared >= sets.camera.len() && hits > 10_000,
        "{compared} rays compared, {hits} hits"
    );
    let mut blocked = 0;
    for r in &sets.shadow {
        if bvh.closest_hit(r).is_some_and(|h| h.t < near) {
            continue;
        }
        let ours = bvh.occluded(r);
        assert_eq!(ours, obvhs.occluded(r), "shadow ray {r:?}");
        blocked += ours as usize;
    }
    assert!(
        blocked > 100,
        "only {blocked} shadow rays blocked: the light sees everything?"
    );
}
