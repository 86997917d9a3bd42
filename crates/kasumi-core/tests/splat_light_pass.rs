//! The light pass against the model's shadow transmittance `T = exp(−∫σ't)`, integrated
//! finely along the exact shadow ray at every lit voxel centre.

use glam::{Quat, UVec3, Vec3};
use kasumi_core::light_pass::{self, LightPassMode, LightPassSettings};
use kasumi_core::lit::{LitScene, cell_coords};
use kasumi_core::scene::{Light, Scene, Transform, volume::cell_centre};
use kasumi_core::test_scenes;

/// `exp(−∫σ't)` from `x` towards `light`, midpoint rule with 2000 steps over the scene.
fn exact_transmittance(scene: &Scene, x: Vec3, light: &Light) -> f32 {
    let (dir, dist) = light.towards(x);
    let b = scene.bounds();
    let len = dist.min((b.max - b.min).length() + (b.centre() - x).length());
    let n = 2000;
    let dt = len / n as f32;
    let mut tau = 0.0f64;
    // Each volume's support (its box grown by a cell), to skip the volumes a sample misses.
    let supports: Vec<_> =
        scene.volumes.iter().map(|v| v.transform.world_bounds(scene.grid_of(v).dims().as_vec3().recip())).collect();
    for k in 0..n {
        let p = x + dir * ((k as f32 + 0.5) * dt);
        for (v, support) in scene.volumes.iter().zip(&supports) {
            let m = scene.material_of(v);
            if !m.absorbs() || p.cmplt(support.min).any() || p.cmpgt(support.max).any() {
                continue;
            }
            let u = v.transform.to_local(p);
            let rho = scene.grid_of(v).sample_mapped_density(u, |d| m.attenuate(v.density_scale * d));
            tau += f64::from(m.gamma * rho * dt);
        }
    }
    (-tau).exp() as f32
}

/// Mean and max |T − T_exact| over the lit voxels (every `stride`-th).
fn errors(scene: &Scene, settings: &LightPassSettings, stride: usize) -> (f32, f32) {
    let mut lit = LitScene::new(scene);
    light_pass::run(scene, settings, &mut lit).unwrap();
    let (mut sum, mut max, mut n) = (0.0f32, 0.0f32, 0);
    for (vi, v) in scene.volumes.iter().enumerate() {
        if !lit.is_lit(vi) {
            continue;
        }
        let dims = scene.grid_of(v).dims();
        for (rank, &cell) in lit.occupancy(v.grid).cells().iter().enumerate().step_by(stride) {
            let x = v.transform.to_world(cell_centre(dims, cell_coords(dims, cell)));
            for (l, light) in scene.lights.iter().enumerate() {
                let e = (lit.transmittance(vi, rank, l) - exact_transmittance(scene, x, light)).abs();
                sum += e;
                max = max.max(e);
                n += 1;
            }
        }
    }
    (sum / n as f32, max)
}

fn cube_lit_along(direction: Vec3) -> Scene {
    let mut s = test_scenes::homogeneous_cube(8, 8);
    s.lights[0] = Light::Directional { direction: direction.normalize(), irradiance: Vec3::ONE };
    s
}

#[test]
fn aligned_light_is_exact_inside_the_grid() {
    // Light along −y through an axis-aligned grid: the tent layers are symmetric about the cell
    // centres, so B + S/2 is exact wherever the buffer's linear interpolation is (away from
    // the two outermost columns, whose optical depth has a kink between texels).
    let s = cube_lit_along(Vec3::NEG_Y);
    let mut lit = LitScene::new(&s);
    light_pass::run(&s, &LightPassSettings::default(), &mut lit).unwrap();
    let v = &s.volumes[0];
    let dims = s.grid_of(v).dims();
    let mut worst = 0.0f32;
    for (rank, &cell) in lit.occupancy(0).cells().iter().enumerate().step_by(3) {
        let c = cell_coords(dims, cell);
        if c.x == 0 || c.z == 0 || c.x == dims.x - 1 || c.z == dims.z - 1 {
            continue;
        }
        let x = v.transform.to_world(cell_centre(dims, c));
        worst = worst.max((lit.transmittance(0, rank, 0) - exact_transmittance(&s, x, &s.lights[0])).abs());
    }
    println!("aligned cube interior: max |ΔT| = {worst:.2e}");
    assert!(worst < 2e-3, "{worst}");
}

#[test]
fn oblique_and_point_lights_match_the_model() {
    let far_point = {
        let mut s = test_scenes::homogeneous_cube(8, 8);
        s.lights[0] = Light::Point { position: Vec3::new(1.5, 2.5, 1.0), intensity: Vec3::ONE };
        s
    };
    for (name, s, bound) in [
        ("cube, oblique light", cube_lit_along(Vec3::new(0.4, -1.0, 0.3)), 0.01),
        ("cube, body-diagonal light", cube_lit_along(Vec3::new(-1.0, -1.0, -1.0)), 0.01),
        ("cube, point light (one perspective face)", far_point, 0.01),
        ("point_light scene (cube faces)", test_scenes::point_light(8, 8), 0.01),
        ("asymmetric, two lights", test_scenes::asymmetric_two_lights(8, 8), 0.01),
    ] {
        let (mean, max) = errors(&s, &LightPassSettings::default(), 5);
        println!("{name}: mean |ΔT| {mean:.4}, max {max:.4}");
        assert!(mean < bound, "{name}: mean {mean}");
    }
}

/// A point light inside a cloud of 400 spheres, in a gap 2 cells from the nearest density
/// (`test_scenes::cloud_lit_from_inside`): its texels must resolve the spheres across the whole
/// cloud, not only next to the light, or the shadows alias.
#[test]
fn a_point_light_inside_a_cloud_matches_the_model() {
    let s = test_scenes::cloud_lit_from_inside(false, 64, 48);
    let (mean, max) = errors(&s, &LightPassSettings::default(), 41);
    println!("cloud lit from inside: mean |ΔT| {mean:.4}, max {max:.4}");
    assert!(mean < 0.02, "mean {mean}");
}

#[test]
fn slabs_fix_what_per_box_buffers_get_wrong() {
    let s = test_scenes::overlapping_spheres(8, 8);
    let (slabs, slabs_max) = errors(&s, &LightPassSettings::default(), 3);
    let paper = LightPassSettings { mode: LightPassMode::PaperBoxes, ..Default::default() };
    let (boxes, boxes_max) = errors(&s, &paper, 3);
    println!(
        "overlapping spheres: slabs mean {slabs:.4} (max {slabs_max:.4}), per-box mean {boxes:.4} (max {boxes_max:.4})"
    );
    assert!(slabs < 0.01, "{slabs}");
    assert!(boxes > 3.0 * slabs && boxes_max > 0.2, "per-box {boxes} vs slabs {slabs}");
}

#[test]
fn transmittance_error_falls_with_resolution() {
    let scene = |n: u32| {
        let mut s = cube_lit_along(Vec3::new(0.4, -1.0, 0.3));
        s.grids[0] = std::sync::Arc::new(kasumi_core::procedural::asymmetric_field(UVec3::splat(n), 1.0).unwrap());
        s.materials[0].gamma = 6.0;
        s.volumes[0].transform = Transform::centred(Vec3::ZERO, Vec3::ONE, Quat::from_rotation_y(0.5));
        s
    };
    let e: Vec<f32> = [8, 16, 32].map(|n| errors(&scene(n), &LightPassSettings::default(), 7).0).to_vec();
    println!("mean |ΔT| at 8³, 16³, 32³: {e:?}");
    assert!(e[1] < 0.7 * e[0] && e[2] < 0.7 * e[1], "{e:?}");
}

#[test]
fn bad_settings_are_named() {
    let s = test_scenes::homogeneous_cube(8, 8);
    let mut lit = LitScene::new(&s);
    let bad = LightPassSettings { slab_cells: 0.0, ..Default::default() };
    let e = light_pass::run(&s, &bad, &mut lit).unwrap_err();
    assert_eq!(e.path, "light_pass.slab_cells");
    let mut two = s.clone();
    two.lights.push(two.lights[0]);
    let e = light_pass::run(&two, &LightPassSettings::default(), &mut lit).unwrap_err();
    assert!(e.reason.contains("LitScene::new"), "{e}");
}

#[test]
fn lit_records_are_sampled_by_position() {
    let s = test_scenes::asymmetric_two_lights(8, 8);
    let mut lit = LitScene::new(&s);
    light_pass::run(&s, &LightPassSettings::default(), &mut lit).unwrap();
    let dims = s.grid_of(&s.volumes[0]).dims();
    let cells = lit.occupancy(0).cells();
    // At a cell centre the sample is that cell's record.
    for (rank, &cell) in cells.iter().enumerate().step_by(97) {
        let u = cell_centre(dims, cell_coords(dims, cell));
        for l in 0..2 {
            let (a, b) = (lit.sample_transmittance(&s, 0, u, l), lit.transmittance(0, rank, l));
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
    // Between two non-empty neighbours it is their average.
    let rank = cells.len() / 2;
    let c = cell_coords(dims, cells[rank]);
    let next = lit.occupancy(0).rank_of(cells[rank] + 1).expect("a non-empty neighbour in the middle");
    let u = (c.as_vec3() + Vec3::new(1.0, 0.5, 0.5)) / dims.as_vec3();
    let mid = lit.sample_transmittance(&s, 0, u, 0);
    let avg = 0.5 * (lit.transmittance(0, rank, 0) + lit.transmittance(0, next, 0));
    assert!((mid - avg).abs() < 1e-6, "{mid} vs {avg}");
    // Two bytes per light per non-empty cell.
    assert_eq!(lit.record_bytes(), cells.len() * 2 * 2);
}
