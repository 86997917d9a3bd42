//! `kasumi study`: a small study runs end to end and writes what it promises — points that
//! round-trip, valid charts, a front that is the Pareto front of its points, and no faulty
//! pixel anywhere — and each failure class of the stability map stays within its measured
//! bound (docs/ACCURACY.md).

#[allow(dead_code)] // not every test file uses every helper
mod common;

use std::path::Path;

use common::kasumi;
use serde_json::Value;

fn points(path: &Path) -> Vec<Value> {
    serde_json::from_str::<Value>(&std::fs::read_to_string(path).unwrap()).unwrap().as_array().unwrap().clone()
}

fn num(p: &Value, key: &str) -> f64 {
    p[key].as_f64().unwrap_or_else(|| panic!("{key} in {p}"))
}

/// Reads the CSV's rows as string maps (the header's names as keys).
fn csv_rows(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_owned).collect();
    r.records().map(|rec| header.iter().cloned().zip(rec.unwrap().iter().map(str::to_owned)).collect()).collect()
}

fn check_chart(stem: &Path) {
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{}", stem.display());
    let png = image::open(stem.with_extension("png")).unwrap();
    assert!(png.width() >= 640 && png.height() >= 400);
}

#[test]
fn a_small_study_writes_points_charts_and_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let o = kasumi(&[
        "study",
        "core:hg_medium",
        "--quick",
        "--size",
        "48x48",
        "--backend",
        "cpu",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", o.stderr);
    let scene = out.join("core-hg_medium");
    let pts = points(&scene.join("points.json"));
    let splats: Vec<&Value> = pts.iter().filter(|p| p["method"] == "splat").collect();
    let labels: Vec<&str> = splats.iter().filter_map(|p| p["label"].as_str()).collect();
    assert_eq!(labels, ["default", "refine=off", "quality=low", "bias=4"], "the quick study's splat settings: {pts:?}");
    assert!(pts.iter().any(|p| p["method"] == "reference"));
    for p in &pts {
        for key in ["wall_seconds", "rel_l2", "rel_l2_blocks", "flip"] {
            let v = num(p, key);
            assert!(v.is_finite() && v >= 0.0, "{key} = {v} in {p}");
        }
        // Mitsuba at a few samples a pixel leaves pixels no path reached: noise, not a fault.
        if p["method"] != "mitsuba" {
            assert_eq!(p["faulty_pixels"], 0, "NaN, negative or black-hole pixels in {p}");
        }
        assert!(scene.join(p["thumbnail"].as_str().unwrap()).is_file());
        assert!(scene.join(p["error_map"].as_str().unwrap()).is_file());
    }
    // The splat stays close to the reference on this thin, smooth medium at its defaults.
    let default = splats.iter().find(|p| p["label"] == "default").unwrap();
    assert!(num(default, "rel_l2") < 0.1, "{default}");

    // The front is exactly the points no other point dominates.
    for p in &pts {
        let dominated = pts.iter().any(|q| {
            let (tq, eq, tp, ep) = (num(q, "wall_seconds"), num(q, "rel_l2"), num(p, "wall_seconds"), num(p, "rel_l2"));
            tq <= tp && eq <= ep && (tq < tp || eq < ep)
        });
        assert_eq!(p["on_front"].as_bool().unwrap(), !dominated, "{p}");
    }

    // The CSV holds the same points.
    let rows = csv_rows(&scene.join("points.csv"));
    assert_eq!(rows.len(), pts.len());
    for (row, p) in rows.iter().zip(&pts) {
        assert_eq!(row["label"], p["label"].as_str().unwrap());
        assert!((row["rel_l2"].parse::<f64>().unwrap() - num(p, "rel_l2")).abs() <= 1e-12 * num(p, "rel_l2").max(1.0));
    }
    check_chart(&scene.join("chart"));
    let report = std::fs::read_to_string(scene.join("report.md")).unwrap();
    assert!(report.contains("Pareto front") && report.contains("chart.svg"), "{report}");
}

#[test]
fn a_sweep_charts_each_method_against_the_parameter() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let o = kasumi(&[
        "study",
        "core:hg_medium",
        "--sweep",
        "tau=0.05..4:3",
        "--size",
        "40x40",
        "--backend",
        "cpu",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", o.stderr);
    let sweep = out.join("core-hg_medium/sweep-tau");
    let pts = points(&sweep.join("points.json"));
    assert_eq!(pts.len(), 6, "two methods at three values");
    let splat: Vec<(f64, f64)> =
        pts.iter().filter(|p| p["method"] == "splat").map(|p| (num(p, "param"), num(p, "rel_l2"))).collect();
    // The dense end is worse than the thin end: the failure the map exists to show.
    assert!(splat[2].1 > splat[0].1, "{splat:?}");
    check_chart(&sweep.join("chart"));
    assert!(sweep.join("worst.png").is_file());
    assert!(std::fs::read_to_string(sweep.join("report.md")).unwrap().contains("3%"));
}

#[test]
fn study_refuses_bad_arguments_clearly() {
    let o = kasumi(&["study", "core:nope"]);
    assert!(!o.status.success());
    assert!(o.stderr.contains("core:nope is not a built-in scene") && o.stderr.contains("hg_medium"), "{}", o.stderr);
    let o = kasumi(&["study", "core:hg_medium", "--sweep", "tau=1"]);
    assert!(!o.status.success() && o.stderr.contains("FROM..TO"), "{}", o.stderr);
    let o = kasumi(&["study", "core:hg_medium", "--budget=-3"]);
    assert!(!o.status.success() && o.stderr.contains("--budget"), "{}", o.stderr);
    let o = kasumi(&["study", "core:list"]);
    assert!(o.status.success() && o.stdout.contains("core:thin_voxels"), "{}", o.stdout);
}

/// The documented suite of docs/ACCURACY.md end to end (about an hour on 2 cores):
/// `cargo test --release --test cli_study -- --ignored --nocapture`, or the same with
/// `kasumi study --suite --out docs/study` to regenerate the page's charts.
#[test]
#[ignore = "the whole study suite: about an hour on 2 cores"]
fn the_documented_suite() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("suite");
    let o = kasumi(&["study", "--suite", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", o.stderr);
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    for part in ["## Fronts", "## Stability", "## Popping", "core:point_light", "dense media"] {
        assert!(index.contains(part), "{part} missing from index.md:\n{index}");
    }
    for p in std::fs::read_dir(&out).unwrap() {
        let scene = p.unwrap().path();
        if scene.join("points.json").is_file() {
            for point in points(&scene.join("points.json")) {
                if point["method"] != "mitsuba" {
                    assert_eq!(point["faulty_pixels"], 0, "{}: {point}", scene.display());
                }
            }
        }
    }
}
