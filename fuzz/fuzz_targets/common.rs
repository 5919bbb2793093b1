//! Shared by the fuzz targets: build the scene and render it tiny, in both
//! modes. Every input must give an image or a clear error; a panic, a hang or
//! an allocation beyond libFuzzer's RSS limit is a finding.

use illum::render::{Mode, Settings, render};
use illum::scene::Scene;
use illum::world::World;

pub fn build_and_render(mut scene: Scene) {
    // The harness's time budget: a tessellation the parser allows (up to 2^24
    // quads) takes seconds to build; the limit itself is tested in tests/.
    let quads: u64 = scene
        .objects
        .iter()
        .map(|o| match o.shape {
            illum::scene::Shape::Sphere { tessellate: Some((r, s)), .. } => u64::from(r) * u64::from(s),
            _ => 0,
        })
        .sum();
    if quads > 1 << 16 {
        return;
    }
    // The harness's own budget, not the renderer's limits: a tiny image.
    let r = &mut scene.render;
    r.width = r.width.min(4);
    r.height = r.height.min(4);
    r.spp = 1;
    r.light_samples = r.light_samples.min(2);
    if r.max_depth < 0 || r.max_depth > 4 {
        r.max_depth = 4;
    }
    let Ok(world) = World::build(&scene) else { return };
    for mode in [Mode::Local, Mode::Global] {
        let out = render(&world, &Settings::of(&scene.render), mode, &|| {});
        assert!(out.image.is_finite(), "non-finite pixel");
    }
}
