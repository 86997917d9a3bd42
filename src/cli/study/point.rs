//! The files of a study's points ([`kasumi_core::study::StudyPoint`]): `points.csv` and
//! `points.json`.

use std::path::Path;

use anyhow::{Context, Result};
use kasumi_core::io::image_io::write_atomic;
pub use kasumi_core::study::{StudyPoint as Point, mark_front};

/// Writes `points` as CSV (a header, then one row a point).
pub fn write_csv(path: &Path, points: &[Point]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for p in points {
        w.serialize(p).context("cannot serialise a study point")?;
    }
    let bytes = w.into_inner().context("cannot finish the CSV")?;
    write_atomic(path, |f| std::io::Write::write_all(f, &bytes))?;
    Ok(())
}

/// Reads a `points.csv` written by [`write_csv`].
#[cfg(test)]
pub fn read_csv(path: &Path) -> Result<Vec<Point>> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("cannot open {}", path.display()))?;
    r.deserialize().map(|p| p.with_context(|| format!("{}: a row does not parse", path.display()))).collect()
}

/// Writes `points` as a pretty JSON array.
pub fn write_json(path: &Path, points: &[Point]) -> Result<()> {
    let json = serde_json::to_string_pretty(points).context("cannot serialise the study points")?;
    write_atomic(path, |f| std::io::Write::write_all(f, format!("{json}\n").as_bytes()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(label: &str, seconds: f64, err: f64) -> Point {
        Point {
            scene: "core:hg_medium".into(),
            method: "splat".into(),
            label: label.into(),
            settings: r#"{"lod":{"bias":4.0},"note":"a, \"quoted\" value"}"#.into(),
            param: None,
            wall_seconds: seconds,
            cpu_seconds: Some(2.0 * seconds),
            rel_l2: err,
            rel_l2_blocks: 0.5 * err,
            flip: 0.01,
            peak_memory_bytes: Some(1 << 30),
            splats: Some(1234),
            faulty_pixels: 0,
            on_front: false,
            thumbnail: format!("points/{label}.png"),
            error_map: format!("points/{label}-error.png"),
        }
    }

    #[test]
    fn csv_and_json_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut points = vec![point("default", 0.5, 0.02), point("bias=4", 0.1, 0.05), point("bias=8", 0.2, 0.09)];
        points[2].param = Some(0.25);
        points[2].cpu_seconds = None;
        mark_front(&mut points);
        assert_eq!(points.iter().map(|p| p.on_front).collect::<Vec<_>>(), [true, true, false]);
        let csv = dir.path().join("points.csv");
        write_csv(&csv, &points).unwrap();
        assert_eq!(read_csv(&csv).unwrap(), points);
        let json = dir.path().join("points.json");
        write_json(&json, &points).unwrap();
        let back: Vec<Point> = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
        assert_eq!(back, points);
    }
}
