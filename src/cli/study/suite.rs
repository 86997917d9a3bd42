//! The documented suite (`kasumi study --suite`): the built-in test scenes, the small cloud and
//! the paper's three scenes as trade-off studies, one stability map per failure class and one
//! orbit, with an `index.md` that gathers their fronts and crossings. docs/ACCURACY.md shows
//! its charts.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use kasumi_core::Scene;
use kasumi_core::test_scenes;
use kasumi_core::variation::Param;

use super::{Args, Options, Sweep, folder_name, load, orbit, stability, trade_off};
use kasumi_gpu::Compositor;

/// The built-in scenes `core:NAME` names: kasumi-core's test scenes at 128×128.
pub const CORE_SCENES: &[CoreScene] = &[
    CoreScene { name: "homogeneous_cube", build: || test_scenes::homogeneous_cube(128, 128) },
    CoreScene { name: "hg_medium", build: || test_scenes::hg_medium(128, 128) },
    CoreScene { name: "overlapping_spheres", build: || test_scenes::overlapping_spheres(128, 128) },
    CoreScene { name: "emissive_in_scattering", build: || test_scenes::emissive_in_scattering(128, 128) },
    CoreScene { name: "point_light", build: || test_scenes::point_light(128, 128) },
    CoreScene { name: "phong_sphere", build: || test_scenes::phong_sphere(128, 128) },
    CoreScene { name: "thin_voxels", build: || test_scenes::thin_voxels(128, 128) },
    CoreScene { name: "asymmetric_two_lights", build: || test_scenes::asymmetric_two_lights(128, 128) },
    CoreScene { name: "gaussian_blob", build: || test_scenes::gaussian_blob(128, 128) },
];

/// A built-in scene: its name after `core:` and how to build it.
pub struct CoreScene {
    /// The name.
    pub name: &'static str,
    /// Builds the scene.
    pub build: fn() -> Scene,
}

/// One stability map of the suite.
struct SuiteSweep {
    /// The failure class it charts.
    class: &'static str,
    /// The scene.
    scene: &'static str,
    /// Film size override.
    size: Option<[u32; 2]>,
    /// The parameter and its range.
    sweep: Sweep,
}

const fn sweep(class: &'static str, scene: &'static str, param: Param, from: f32, to: f32, steps: u32) -> SuiteSweep {
    SuiteSweep { class, scene, size: None, sweep: Sweep { param, from, to, steps } }
}

/// The trade-off studies of the suite: (scene, film size override).
const TRADE_OFFS: &[(&str, Option<[u32; 2]>)] = &[
    ("core:homogeneous_cube", None),
    ("core:hg_medium", None),
    ("core:overlapping_spheres", None),
    ("core:emissive_in_scattering", None),
    ("core:point_light", None),
    ("core:phong_sphere", None),
    ("core:thin_voxels", None),
    ("core:asymmetric_two_lights", None),
    ("assets/small-cloud.ron", Some([320, 240])), // on 4 × 4 reference tiles: see `tiles_for`
    ("assets/cloud.ron", Some([500, 424])),
    ("assets/lightning.ron", Some([500, 424])),
    ("assets/explosion.ron", Some([500, 424])),
];

/// Reference tiles per side for a trade-off study that compares on tiles though its scene is
/// below the automatic threshold: the small cloud's whole-film converged reference takes a
/// quarter of an hour, its 16 tiles seconds.
fn tiles_for(name: &str) -> Option<u32> {
    (name == "assets/small-cloud.ron").then_some(4)
}

/// One stability map per failure class: (class, scene, film override, sweep).
const SWEEPS: &[SuiteSweep] = &[
    sweep("dense media", "core:hg_medium", Param::Tau, 0.01, 8.0, 8),
    sweep("point light near or inside the medium", "core:gaussian_blob", Param::PointLight, -4.0, 32.0, 7),
    sweep("sub-pixel and edge-on voxels", "core:thin_voxels", Param::Footprint, 0.1, 30.0, 7),
    sweep("light angle", "core:gaussian_blob", Param::LightAngle, 0.0, 180.0, 7),
    sweep("number of lights", "core:asymmetric_two_lights", Param::Lights, 1.0, 8.0, 4),
    sweep("interpenetrating boxes", "core:overlapping_spheres", Param::Overlap, 0.0, 1.0, 5),
    sweep("camera moving into the medium", "core:gaussian_blob", Param::CameraDistance, 1.0, 0.05, 6),
];

/// The orbit of the suite, at 64×64 so that its 60 converged references take minutes.
const ORBIT: (&str, u32, [u32; 2]) = ("core:asymmetric_two_lights", 60, [64, 64]);

fn scene_at(name: &str, size: Option<[u32; 2]>) -> Result<(String, Scene)> {
    let (label, mut scene) = load(name)?;
    if let Some([w, h]) = size {
        scene.film.width = w;
        scene.film.height = h;
    }
    Ok((label, scene))
}

/// Runs the suite into `args.out` and writes `index.md`.
pub fn run(args: &Args, compositor: &mut Compositor) -> Result<()> {
    let opts = Options { quick: args.quick, budget: args.budget, reference_tiles: args.reference_tiles };
    let mut index =
        String::from("# The study suite\n\nWritten by `kasumi study --suite`; docs/ACCURACY.md explains it.\n\n");
    let _ = writeln!(index, "## Fronts\n");
    for &(name, size) in TRADE_OFFS {
        if !name.starts_with("core:") && !Path::new(name).is_file() {
            let _ = writeln!(index, "- {name}: not found (run the suite from the repository's top folder)");
            continue;
        }
        let (label, scene) = scene_at(name, size)?;
        let dir = args.out.join(folder_name(&label));
        let opts = Options { reference_tiles: opts.reference_tiles.or(tiles_for(name)), ..opts };
        let points = trade_off(&label, &scene, &dir, &opts, compositor).with_context(|| format!("suite: {name}"))?;
        let front: Vec<String> = points
            .iter()
            .filter(|p| p.on_front)
            .map(|p| format!("{} {} ({:.3} s, {:.2}%)", p.method, p.label, p.wall_seconds, 100.0 * p.rel_l2))
            .collect();
        let _ = writeln!(index, "- [{label}]({}/report.md): {}", folder_name(&label), front.join(" → "));
    }
    let _ = writeln!(index, "\n## Stability\n");
    for SuiteSweep { class, scene: name, size, sweep } in SWEEPS {
        let (label, scene) = scene_at(name, *size)?;
        let param = sweep.param;
        let sub = format!("{}/sweep-{param}", folder_name(&label));
        let points = stability(&label, &scene, sweep, &args.out.join(&sub), &opts, compositor)
            .with_context(|| format!("suite: {class}"))?;
        let log_x = param.is_logarithmic();
        let curve: Vec<(f64, f64)> =
            points.iter().filter(|p| p.method == "splat").filter_map(|p| Some((p.param?, p.rel_l2))).collect();
        let at = super::crossing(&curve, 0.03, log_x).map_or_else(
            || "does not cross 3% in the range".to_owned(),
            |x| format!("crosses 3% at {param} = {}", super::chart_number(x)),
        );
        let _ = writeln!(index, "- {class} ([{label}, {param}]({sub}/report.md)): the splat {at}");
    }
    let (name, frames, size) = ORBIT;
    let (label, scene) = scene_at(name, Some(size))?;
    orbit(&label, &scene, frames, &args.out.join(folder_name(&label)).join("orbit"), &opts, compositor)?;
    let _ = writeln!(index, "\n## Popping\n\n- [{label}, {frames} frames]({}/orbit/report.md)", folder_name(&label));
    std::fs::write(args.out.join("index.md"), index).context("cannot write the suite's index.md")?;
    Ok(())
}
