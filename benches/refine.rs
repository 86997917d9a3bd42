//! What refinement below level 0 (`kasumi_core::refine`) costs: the core test scenes it refines
//! at 128×128 (the reference table's size) and the 1,000-particle `assets/small-cloud.ron` at
//! 320×240, each rendered end to end on the CPU with refinement (the default) and without, in
//! one run so that the ratio means something on a shared machine. docs/lod.md §6 has the
//! errors beside these times.
//!
//! ```text
//! cargo bench --bench refine
//! ```

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::{Scene, test_scenes};

fn scenes() -> Vec<(&'static str, Scene)> {
    let n = 128;
    let mut small = kasumi_scenes::file::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/small-cloud.ron"))
        .expect("assets/small-cloud.ron builds");
    (small.film.width, small.film.height) = (320, 240);
    vec![
        ("homogeneous_cube", test_scenes::homogeneous_cube(n, n)),
        ("hg_medium", test_scenes::hg_medium(n, n)),
        ("point_light", test_scenes::point_light(n, n)),
        ("phong_sphere", test_scenes::phong_sphere(n, n)),
        ("thin_voxels", test_scenes::thin_voxels(n, n)),
        ("small_cloud", small),
    ]
}

fn refine(c: &mut Criterion) {
    let mut group = c.benchmark_group("refine");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    let on = SplatSettings::default();
    let off = SplatSettings { refine: None, ..on };
    for (name, scene) in scenes() {
        for (label, settings) in [("refined", &on), ("own_cells", &off)] {
            group.bench_function(format!("{name}/{label}"), |b| {
                b.iter(|| black_box(render_splat(&scene, settings).expect("renders")));
            });
        }
    }
    group.finish();
}

criterion_group!(benches, refine);
criterion_main!(benches);
