//! Opening and saving scenes from the viewer, through the scene-file format of
//! `kasumi_scenes::file`.
//!
//! A scene file can hold procedural generators that expand to thousands of volumes, so the
//! viewer keeps the parsed [`SceneFile`] next to the built scene and saves by writing the
//! edits back into it: camera, film (the view's size, so that `kasumi render` of the saved file
//! renders what the window shows), ambient, background, lights, and the materials. A
//! generator appends exactly one material after the file's own; edits of a cloud's material go
//! back into the generator's parameters. Materials of other generators cannot be written back
//! and are reported.

use std::path::{Path, PathBuf};

use kasumi_core::Scene;
use kasumi_core::scene::{Material, MaterialKind, Phase};
use kasumi_scenes::cloud;
use kasumi_scenes::file::{self, LightEntry, SceneFile, SceneFileError};
use kasumi_scenes::generator::Generator;

use crate::ViewerError;

/// A scene and the file it was built from.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    /// The parsed file.
    pub file: SceneFile,
    /// The built scene.
    pub scene: Scene,
    /// Where it came from; `None` for the embedded default.
    pub path: Option<PathBuf>,
}

/// Loads the scene at `path`, or the embedded default scene.
pub fn load(path: Option<&Path>) -> Result<LoadedScene, ViewerError> {
    let (file, origin) = match path {
        Some(p) => (file::read(p).map_err(ViewerError::Scene)?, p.to_owned()),
        None => (file::default_scene_file().map_err(ViewerError::Scene)?, PathBuf::from(file::DEFAULT_SCENE_NAME)),
    };
    let scene = file.build_within(&origin, file::default_memory_limit()).map_err(ViewerError::Scene)?;
    Ok(LoadedScene { file, scene, path: path.map(Path::to_owned) })
}

/// Frame `frame` of `file` (read from `path`; `None` for the embedded default), built.
pub fn frame(file: &SceneFile, path: Option<&Path>, frame: u32) -> Result<Scene, ViewerError> {
    let origin = path.map_or_else(|| PathBuf::from(file::DEFAULT_SCENE_NAME), Path::to_owned);
    let framed = file
        .at_frame(frame)
        .map_err(|error| ViewerError::Scene(SceneFileError::Model { path: origin.clone(), error }))?;
    framed.build_within(&origin, file::default_memory_limit()).map_err(ViewerError::Scene)
}

/// Writes `edited` (built from `file`, read from `origin`) back into a copy of `file`, seen at
/// `size`. Returns the file and the names of material edits that could not be kept.
pub fn edited_file(file: &SceneFile, origin: &Path, edited: &Scene, size: [u32; 2]) -> (SceneFile, Vec<String>) {
    let mut out = file.clone();
    out.camera = edited.camera;
    out.film = kasumi_core::scene::Film { width: size[0], height: size[1], ..edited.film };
    out.ambient = edited.ambient;
    out.background = edited.background;
    // The file's own lights stay as written (a sky stays a sky, generators' lights stay the
    // generators') unless an edit changed them; then the edited lights are written one by one.
    let own = file.core_lights(&edited.materials, origin.parent().unwrap_or(Path::new(""))).ok();
    if own.as_ref().is_none_or(|own| !edited.lights.starts_with(own)) {
        out.lights = edited.lights.iter().map(|l| LightEntry::from(*l)).collect();
    }
    let own = out.materials.len().min(edited.materials.len());
    out.materials.clone_from_slice(&edited.materials[..own]);
    let mut lost = Vec::new();
    for (generator, material) in out.generators.iter_mut().zip(edited.materials.iter().skip(own)) {
        if !write_back(generator, material) {
            lost.push(material.name.clone());
        }
    }
    (out, lost)
}

/// Puts `m` into the generator's parameters; false when the generator cannot express it.
fn write_back(generator: &mut Generator, m: &Material) -> bool {
    match generator {
        Generator::Cloud(p) => {
            if p.material() == *m {
                return true;
            }
            let MaterialKind::Phase { albedo, phase: Phase::RayleighHg { rayleigh_weight, g } } = m.kind else {
                return false;
            };
            if m.emission != glam::Vec3::ZERO {
                return false;
            }
            *p = cloud::Params {
                gamma: m.gamma,
                albedo,
                rayleigh_weight,
                hg_g: g,
                attenuation: m.attenuation.clone(),
                ..p.clone()
            };
            true
        }
        Generator::Lightning(p) => p.material() == *m,
        Generator::Explosion(p) => p.material() == *m,
    }
}

/// Saves the edited scene (built from `file`, read from `origin`) to `path` as RON; the
/// message lists material edits it cannot keep.
pub fn save(
    path: &Path,
    file: &SceneFile,
    origin: &Path,
    edited: &Scene,
    size: [u32; 2],
) -> Result<Vec<String>, ViewerError> {
    let (out, lost) = edited_file(file, origin, edited, size);
    let text = out.to_ron();
    // Parse it back before writing, so a file the viewer cannot read is never written.
    file::parse(&text, path).map_err(ViewerError::Scene)?;
    kasumi_core::io::image_io::write_atomic(path, |w| std::io::Write::write_all(w, text.as_bytes()))
        .map_err(|e| ViewerError::Save(e.to_string()))?;
    Ok(lost)
}

impl From<SceneFileError> for ViewerError {
    fn from(e: SceneFileError) -> Self {
        Self::Scene(e)
    }
}
