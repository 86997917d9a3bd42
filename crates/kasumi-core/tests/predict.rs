//! The error predicted from the scene alone (`kasumi_core::predict`) against the error the
//! splat method measures on every built-in scene: it may over-estimate (it is conservative by
//! construction) but must never under-estimate by more than 1.5×.

use kasumi_core::NoProgress;
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::predict::predict;
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::variation::Param;
use kasumi_core::{Scene, test_scenes};

fn measured(s: &Scene) -> f64 {
    let r = reference::render(s, &ReferenceSettings::default(), &NoProgress).unwrap();
    let (a, _) = render_splat(s, &SplatSettings::default()).unwrap();
    rel_l2(&a, &r).unwrap()
}

#[test]
fn the_prediction_never_under_estimates_by_more_than_one_and_a_half() {
    let n = 64;
    let mut scenes: Vec<(String, Scene)> =
        test_scenes::core(n, n).into_iter().map(|(k, s)| (k.to_owned(), s)).collect();
    scenes.extend([
        ("gaussian_blob".to_owned(), test_scenes::gaussian_blob(n, n)),
        ("dense hg_medium (τ 2)".to_owned(), Param::Tau.apply(&test_scenes::hg_medium(n, n), 2.0).unwrap()),
        // Dense and smooth: its edges are soft, the cells at its peak 2 optical depths thick.
        ("dense gaussian_blob (τ 2)".to_owned(), Param::Tau.apply(&test_scenes::gaussian_blob(n, n), 2.0).unwrap()),
        (
            "point light in the box".to_owned(),
            Param::PointLight.apply(&test_scenes::gaussian_blob(n, n), -2.0).unwrap(),
        ),
        ("camera in the blob".to_owned(), Param::CameraDistance.apply(&test_scenes::gaussian_blob(n, n), 0.1).unwrap()),
    ]);
    // A cloud of 400 spheres lit by a point light inside its bounds, in the gaps 2 and 8 cells
    // from the nearest dense cell. Its spheres are a pixel or two across here, so most of its
    // error is sub-pixel (under its directional light it is 24% off at 64×48);
    // `splat_reference.rs` holds it at a film that resolves them.
    for (far, cells) in [(false, 2), (true, 8)] {
        let s = test_scenes::cloud_lit_from_inside(far, n, 3 * n / 4);
        scenes.push((format!("cloud lit from inside, {cells} cells from its density"), s));
    }
    // At 64² the refined cells of these would be sub-pixel; at 96² refinement below level 0
    // draws them on half cells, and the prediction reads the refined maps.
    let refined = ["homogeneous_cube", "hg_medium", "point_light", "phong_sphere", "thin_voxels"];
    scenes.extend(
        test_scenes::core(96, 96)
            .into_iter()
            .filter(|(k, _)| refined.contains(k))
            .map(|(k, s)| (format!("{k} at 96²"), s)),
    );
    let mut worst: f64 = 0.0;
    for (name, s) in &scenes {
        let m = measured(s);
        let p = predict(s, SplatSettings::default().refine.as_ref());
        let ratio = m / p.rel_l2;
        worst = worst.max(ratio);
        let why: Vec<String> =
            p.terms.iter().map(|t| format!("{} {:.3} → {:.1}%", t.what, t.value, 100.0 * t.rel_l2)).collect();
        println!("{name}: measured {:.2}%, predicted {:.2}% ({})", 100.0 * m, 100.0 * p.rel_l2, why.join("; "));
        assert!(
            ratio <= 1.5,
            "{name}: measured {:.2}% is {ratio:.2}× the predicted {:.2}%",
            100.0 * m,
            100.0 * p.rel_l2
        );
    }
    println!("largest measured / predicted: {worst:.2}");
}
