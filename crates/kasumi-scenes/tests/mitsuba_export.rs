//! The Mitsuba exporter without Mitsuba: padding, warnings, baking and the phase chain.

use std::sync::Arc;

use glam::{Quat, UVec3, Vec3};
use kasumi_core::procedural;
use kasumi_core::scene::{AttenuationCurve, Material, MaterialKind, Phase, Transform, Volume};
use kasumi_core::test_scenes;
use kasumi_scenes::mitsuba::{self, ExportOptions, MitsubaError};

fn build(scene: &kasumi_core::Scene) -> mitsuba::Export {
    mitsuba::build(scene, "t", &ExportOptions::default()).expect("exportable")
}

#[test]
fn single_volume_is_padded_with_one_zero_cell() {
    let scene = test_scenes::homogeneous_cube(64, 48);
    let e = build(&scene);
    assert!(e.warnings.is_empty(), "{:?}", e.warnings);
    assert_eq!(e.grids.len(), 1);
    let (name, g) = &e.grids[0];
    assert_eq!(name, "t_grid0.vol");
    assert_eq!(g.dims, UVec3::splat(34));
    let at = |x: u32, y: u32, z: u32| g.data[((z * 34 + y) * 34 + x) as usize];
    assert_eq!((at(0, 5, 5), at(33, 5, 5), at(5, 0, 5), at(5, 5, 33)), (0.0, 0.0, 0.0, 0.0));
    assert_eq!((at(1, 1, 1), at(32, 32, 32), at(17, 3, 30)), (1.0, 1.0, 1.0));
    let sum: f32 = g.data.iter().sum();
    assert_eq!(sum, 32.0 * 32.0 * 32.0);
    for needle in [
        r#"<integer name="max_depth" value="2"/>"#,
        r#"<rfilter type="box"/>"#,
        r#"type="orthographic""#,
        r#"<bsdf type="null"/>"#,
        r#"<ref name="interior" id="medium0"/>"#,
        r#"<float name="scale" value="2"/>"#,
        r#"<rgb name="albedo" value="0.8, 0.8, 0.8"/>"#,
        r#"<phase type="isotropic"/>"#,
        r#"<vector name="direction" value="0, -1, 0"/>"#,
    ] {
        assert!(e.xml.contains(needle), "missing {needle} in\n{}", e.xml);
    }
    // The grid spans the box grown by one cell (1/32 each side) around the unit cube centred
    // at the origin: the matrix's diagonal is 1 + 2/32, its translation −0.5 − 1/32.
    assert!(e.xml.contains(r#"<matrix value="1.0625 0 0 -0.53125 0 1.0625 0 -0.53125"#), "{}", e.xml);
}

#[test]
fn perspective_uses_the_vertical_fov_and_the_cloud_blend_flips_its_weight() {
    let mut scene = test_scenes::overlapping_spheres(64, 48);
    scene.volumes.truncate(1);
    scene.materials[0].kind =
        MaterialKind::Phase { albedo: Vec3::ONE, phase: Phase::RayleighHg { rayleigh_weight: 0.25, g: 0.7 } };
    let e = build(&scene);
    assert!(e.xml.contains(r#"<float name="fov" value="35"/>"#) && e.xml.contains(r#"value="y""#), "{}", e.xml);
    let want = r#"<phase type="blendphase"><float name="weight" value="0.75"/><phase type="rayleigh" name="phase_0"/><phase type="hg" name="phase_1"><float name="g" value="0.7"/></phase></phase>"#;
    assert!(e.xml.contains(want), "{}", e.xml);
}

#[test]
fn what_mitsuba_cannot_express_is_named() {
    let mut scene = test_scenes::homogeneous_cube(32, 32);
    scene.ambient = Vec3::splat(0.1);
    scene.background = Vec3::new(0.1, 0.2, 0.3);
    scene.materials[0].emission = Vec3::splat(0.5);
    scene.materials[0].attenuation = Some(AttenuationCurve { points: vec![(0.0, 0.0), (1.0, 0.5)] });
    let far = |x: f32| Transform::centred(Vec3::new(x, 0.0, 0.0), Vec3::splat(0.5), Quat::IDENTITY);
    for (k, kind) in [MaterialKind::Phong { kd: Vec3::ONE, ks: Vec3::ZERO, shininess: 8.0 }, MaterialKind::Emissive]
        .into_iter()
        .enumerate()
    {
        scene.materials.push(Material {
            name: format!("m{k}"),
            gamma: 1.0,
            kind,
            emission: Vec3::ONE,
            attenuation: None,
        });
        scene.volumes.push(Volume {
            name: format!("v{k}"),
            grid: 0,
            material: k + 1,
            transform: far(3.0 * (k as f32 + 1.0)),
            density_scale: 1.0,
        });
    }
    let e = build(&scene);
    let all = e.warnings.join("\n");
    for needle in ["ambient", "background", "emission", "attenuation curve", "Phong", "non-absorbing volumes left out"]
    {
        assert!(all.contains(needle), "no warning about {needle}:\n{all}");
    }
    // The Phong volume still absorbs; the non-absorbing emissive one is gone.
    assert_eq!(e.xml.matches("<shape type=\"cube\">").count(), 2);
    assert!(e.xml.contains(r#"<rgb name="albedo" value="0, 0, 0"/>"#));
    assert!(e.xml.contains("<!-- warning: ambient"));
}

/// Two boxes of 8³ cells on one lattice, offset by 3 cells, overlapping.
fn aligned_pair(albedo_b: Vec3) -> kasumi_core::Scene {
    let mut scene = test_scenes::homogeneous_cube(32, 32);
    scene.grids = vec![Arc::new(procedural::gaussian_blob(UVec3::splat(8), 0.3, 1.0).expect("valid blob"))];
    scene.materials.push(Material {
        name: "b".into(),
        gamma: 3.0,
        kind: MaterialKind::Phase { albedo: albedo_b, phase: Phase::HenyeyGreenstein { g: 0.5 } },
        emission: Vec3::ZERO,
        attenuation: None,
    });
    let t =
        |x: f32| Transform { scale: Vec3::splat(0.8), rotation: Quat::IDENTITY, translation: Vec3::new(x, -0.4, -0.4) };
    scene.volumes = vec![
        Volume { name: "a".into(), grid: 0, material: 0, transform: t(-0.5), density_scale: 1.0 },
        Volume { name: "b".into(), grid: 0, material: 1, transform: t(-0.5 + 0.3), density_scale: 0.5 },
    ];
    scene
}

#[test]
fn overlapping_volumes_on_one_lattice_bake_exactly() {
    let e = build(&aligned_pair(Vec3::splat(0.8)));
    assert_eq!(e.bakes.len(), 1);
    let b = &e.bakes[0];
    assert!(b.lattice_exact, "{b}");
    // 8 + 3 cells along x, plus half a cell of support and one zero cell on each side.
    assert_eq!(b.dims, UVec3::new(15, 12, 12), "{b}");
    assert!(b.sigma_t_rel_l2 < 1e-5 && b.sigma_s_rel_l2 < 1e-5, "{b}");
    // Different phases need gridded blend weights; the albedo is uniform.
    assert!(e.xml.contains(r#"<volume type="gridvolume" name="weight">"#), "{}", e.xml);
    assert!(e.xml.contains(r#"<rgb name="albedo" value="0.8, 0.8, 0.8"/>"#), "{}", e.xml);
    assert!(e.warnings.iter().any(|w| w.contains("baked a, b")), "{:?}", e.warnings);
    let sigma_t = &e.grids.iter().find(|(n, _)| n.ends_with("sigma_t.vol")).expect("σt grid").1;
    let total: f32 = sigma_t.data.iter().sum();
    let per_volume: f32 = procedural::gaussian_blob(UVec3::splat(8), 0.3, 1.0).unwrap().density().iter().sum();
    assert!((total - per_volume * (2.0 + 3.0 * 0.5)).abs() < 1e-3 * total, "{total} vs {per_volume}");
}

#[test]
fn a_varying_albedo_is_gridded_and_its_error_stated() {
    let e = build(&aligned_pair(Vec3::new(0.2, 0.5, 1.0)));
    let b = &e.bakes[0];
    assert!(b.sigma_t_rel_l2 < 1e-5, "{b}");
    println!("{b}");
    assert!(b.sigma_s_rel_l2 > 1e-4 && b.sigma_s_rel_l2 < 0.1, "{b}");
    assert!(e.xml.contains(r#"<volume type="gridvolume" name="albedo">"#), "{}", e.xml);
    let albedo = &e.grids.iter().find(|(n, _)| n.ends_with("albedo.vol")).expect("albedo grid").1;
    assert_eq!(albedo.channels, 3);
    assert!(albedo.data.iter().all(|a| (0.0..=1.0 + 1e-6).contains(a)));
}

#[test]
fn rotated_overlaps_are_resampled_with_the_error_stated() {
    let mut scene = test_scenes::overlapping_spheres(64, 48);
    for m in &mut scene.materials {
        m.attenuation = None;
    }
    let e = build(&scene);
    assert_eq!(e.bakes.len(), 1, "{:?}", e.warnings);
    let b = &e.bakes[0];
    assert_eq!(b.volumes.len(), 5);
    println!("{b}");
    assert!(!b.lattice_exact);
    assert!(b.sigma_t_rel_l2 > 1e-4 && b.sigma_t_rel_l2 < 0.2, "{b}");
    assert_eq!(e.xml.matches("<shape type=\"cube\">").count(), 1);
}

#[test]
fn a_bake_too_large_is_refused_with_the_reason() {
    let options = ExportOptions { max_baked_cells: 1000, ..ExportOptions::default() };
    match mitsuba::build(&aligned_pair(Vec3::ONE), "t", &options) {
        Err(MitsubaError::Refused(why)) => assert!(why.contains("a, b") && why.contains("1000"), "{why}"),
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn files_are_written_beside_the_scene() {
    let dir = std::env::temp_dir().join(format!("kasumi-mitsuba-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let xml = dir.join("cube.xml");
    let e = mitsuba::export(&test_scenes::homogeneous_cube(16, 16), &xml, &ExportOptions::default()).expect("export");
    assert!(std::fs::read_to_string(&xml).expect("xml").contains("cube_grid0.vol"));
    let back = kasumi_core::io::vol::VolGrid::read(&dir.join("cube_grid0.vol")).expect("vol");
    assert_eq!(back, e.grids[0].1);
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn thousands_of_overlapping_particles_bake_with_a_short_message() {
    let scene = test_scenes::many_boxes(5000, 32, 32);
    let options = ExportOptions { max_baked_cells: 1 << 22, ..ExportOptions::default() };
    let message = match mitsuba::build(&scene, "t", &options) {
        Ok(e) => e.warnings.join("\n"),
        Err(e) => e.to_string(),
    };
    println!("{message}");
    assert!(message.contains("puff0, puff1") && message.contains("more"), "{message}");
    assert!(message.len() < 400, "{message}");
}
