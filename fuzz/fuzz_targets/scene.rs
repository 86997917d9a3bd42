//! Scene files (RON) through `kasumi_scenes::file::parse` and `SceneFile::build` (which
//! validates the scene), as `file::load` runs them for the CLI, plus the `to_ron` writer.
#![no_main]

use std::path::Path;

use kasumi_scenes::file::{GridSource, SceneFile, parse};
use kasumi_scenes::generator::Generator;
use libfuzzer_sys::fuzz_target;

/// The scene's path in errors. Its folder does not exist, so relative `.vol` / `.vdb` paths
/// in a fuzzed scene never reach a real file (the readers have their own targets).
const ORIGIN: &str = "/nonexistent-kasumi-fuzz/scene.ron";

/// Work a fuzzed scene may ask of `build`: cells of grids, generator particles and
/// simulation steps. The model's own limits (512³ cells a grid, 10⁷ particles) are
/// legitimate but cost seconds and gigabytes per input, and a small budget keeps thousands
/// of runs a second; scenes above it are only parsed.
const BUDGET: u64 = 1 << 16;

fn cells(dims: glam::UVec3) -> u64 {
    dims.as_u64vec3().element_product()
}

/// An estimate of what `build` will allocate and compute, in cells or steps.
fn cost(file: &SceneFile) -> u64 {
    let mut total = 0u64;
    for g in &file.grids {
        total = total.saturating_add(match &g.source {
            // Raw grids are as large as the text that holds them.
            GridSource::Raw { .. } => 0,
            GridSource::Constant { dims, .. }
            | GridSource::Sphere { dims, .. }
            | GridSource::Gaussian { dims, .. }
            | GridSource::Analytic { dims, .. } => cells(*dims),
            // Files: refused for a bad path unless the path is absolute (see `file_free`).
            GridSource::Vol { .. } | GridSource::Vdb { .. } => 0,
        });
    }
    for g in &file.generators {
        let c = |n: u32| u64::from(n);
        total = total.saturating_add(match g {
            Generator::Cloud(p) => c(p.particles) + c(p.templates).saturating_mul(c(p.template_resolution).pow(3)),
            Generator::Lightning(p) => c(p.segments) + c(p.template_resolution).pow(3),
            Generator::Explosion(p) => {
                let steps = if p.step > 0.0 { (p.time / p.step).clamp(1.0, 1e9) as u64 } else { 1 };
                c(p.particles).saturating_mul(steps)
                    + c(p.temperature_levels).saturating_mul(c(p.template_resolution).pow(3))
            }
        });
    }
    total
}

/// Whether every file the scene names is relative (so it resolves under `ORIGIN`'s missing
/// folder) rather than an absolute path to some file of the machine.
fn file_free(file: &SceneFile) -> bool {
    file.grids.iter().all(|g| match &g.source {
        GridSource::Vol { path, .. } | GridSource::Vdb { path, .. } => path.is_relative(),
        _ => true,
    })
}

fuzz_target!(|data: &[u8]| {
    // `file::read` refuses non-UTF-8 bytes before parsing, as here.
    let Ok(text) = std::str::from_utf8(data) else { return };
    let origin = Path::new(ORIGIN);
    let Ok(file) = parse(text, origin) else { return };
    // The writer's output is meant to parse back; a failure there is an error, not a crash.
    let _ = parse(&file.to_ron(), origin);
    if file_free(&file) && cost(&file) <= BUDGET {
        let _ = file.build(origin);
    }
});
