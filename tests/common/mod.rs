//! Helpers shared by the CLI tests: running the binary and writing small scenes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use glam::{UVec3, Vec3};
use kasumi::core::io::vol::VolGrid;

/// What a `kasumi` run printed and how it ended.
pub struct Output {
    /// Exit status.
    pub status: std::process::ExitStatus,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

/// Runs the `kasumi` binary built for these tests.
pub fn kasumi(args: &[&str]) -> Output {
    kasumi_env(args, &[])
}

/// Runs the `kasumi` binary with its environment changed: `(name, Some(value))` sets a
/// variable, `(name, None)` removes it.
#[allow(dead_code, reason = "used by some test files only; each compiles its own copy")]
pub fn kasumi_env(args: &[&str], env: &[(&str, Option<&str>)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_kasumi"));
    command.args(args);
    for &(name, value) in env {
        match value {
            Some(v) => command.env(name, v),
            None => command.env_remove(name),
        };
    }
    let out = command.output().expect("the kasumi binary runs");
    Output {
        status: out.status,
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Writes `box.vol` (4³ cells of density 1) and `box.ron` into `dir`: a 2-unit cube at the
/// origin, γ = 0.5, lit from above, seen by a 24×16 orthographic camera down −z whose image is
/// 4 units high, over the background (0.1, 0.2, 0.3). `extra` is spliced into the top level.
pub fn write_box_scene(dir: &Path, extra: &str) -> PathBuf {
    let vol = VolGrid { dims: UVec3::splat(4), channels: 1, bbox: (Vec3::ZERO, Vec3::ONE), data: vec![1.0; 64] };
    std::fs::write(dir.join("box.vol"), vol.to_bytes()).unwrap();
    let text = format!(
        r#"(
    version: 1,
    film: (width: 24, height: 16),
    camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Orthographic(height: 4)),
    background: (0.1, 0.2, 0.3),
    lights: [Directional(direction: (0, -1, 0), irradiance: (2, 2, 2))],
    materials: [(name: "m", gamma: 0.5, kind: Phase(albedo: (0.8, 0.8, 0.8), phase: Isotropic))],
    grids: [(name: "box", source: Vol(path: "box.vol"))],
    volumes: [(grid: "box", material: "m", transform: (size: (2, 2, 2)))],
    {extra}
)"#
    );
    let path = dir.join("box.ron");
    std::fs::write(&path, text).unwrap();
    path
}

/// Every entry of `dir` (not recursive) with its file's bytes (`None` for a folder or another
/// kind of entry): equal before and after a command, it shows that the command changed no file
/// there and left nothing new behind (no output, temporary or probe file).
#[allow(dead_code, reason = "used by some test files only; each compiles its own copy")]
pub fn snapshot(dir: &Path) -> BTreeMap<String, Option<Vec<u8>>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let bytes = e.file_type().unwrap().is_file().then(|| std::fs::read(e.path()).unwrap());
            (e.file_name().to_string_lossy().into_owned(), bytes)
        })
        .collect()
}
