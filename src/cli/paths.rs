//! The checks every subcommand makes of its output paths before it does any work: a render can
//! take hours, and finding only at the end that its output cannot be written — or that it has
//! just overwritten its own scene file — loses all of it.

use std::fs::{File, Metadata};
use std::io::ErrorKind;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Result, bail};
use kasumi_scenes::file::SceneFile;

/// A path with what it is to the command (`-o`, `--stats`, `scene file`), for messages.
pub type Named<'a> = (&'a str, &'a Path);

/// Refuses, naming the file and the fix, any output that is an existing folder or special file,
/// whose folder does not exist or cannot be written, that is one of the `inputs` (the same
/// path, another spelling of it, a symlink or a hard link to it) or that another output also
/// names.
pub fn check_outputs(inputs: &[Named], outputs: &[Named]) -> Result<()> {
    for &(label, path) in outputs {
        check_writable(label, path)?;
    }
    let inputs: Vec<_> = inputs.iter().map(|&(label, path)| (label, path, Identity::of(path))).collect();
    let outputs: Vec<_> = outputs.iter().map(|&(label, path)| (label, path, Identity::of(path))).collect();
    for (k, (label, path, id)) in outputs.iter().enumerate() {
        if let Some((in_label, in_path, _)) = inputs.iter().find(|(_, _, i)| i.same_file(id)) {
            bail!(
                "{label} {}: that is the {in_label} {}{}; the command would overwrite its own input: choose another output path",
                path.display(),
                in_path.display(),
                spelling(path, in_path),
            );
        }
        if let Some((other, other_path, _)) = outputs[..k].iter().find(|(_, _, i)| i.same_file(id)) {
            bail!(
                "{other} {} and {label} {} are the same file{}; one would overwrite the other: give each output its own file",
                other_path.display(),
                path.display(),
                spelling(path, other_path),
            );
        }
    }
    Ok(())
}

/// The scene file and the grid files (`.vol`, `.vdb`, `.nvdb`) it reads, named, for
/// [`check_outputs`] (through [`named`]).
pub fn scene_inputs(scene: &Path, file: &SceneFile) -> Vec<(&'static str, PathBuf)> {
    let base = scene.parent().unwrap_or(Path::new(""));
    let grids = file.grids.iter().filter_map(|g| Some(("grid file", base.join(g.source.path()?))));
    std::iter::once(("scene file", scene.to_owned())).chain(grids).collect()
}

/// The grid files (`.vol`, `.vdb`, `.nvdb`) that `file` names by an absolute path or one that
/// leaves the scene's folder (`../`), each with its grid's name: such a scene does not travel
/// with its folder.
pub fn grids_outside_the_scene_folder(file: &SceneFile) -> Vec<(&str, &Path)> {
    file.grids
        .iter()
        .filter_map(|g| Some((g.name.as_str(), g.source.path()?)))
        .filter(|(_, path)| path.has_root() || leaves_its_folder(path))
        .collect()
}

/// True when the relative `path` climbs above its starting folder at some point
/// (`../g.vol`, `a/../../g.vol`; not `a/../g.vol`).
fn leaves_its_folder(path: &Path) -> bool {
    let mut depth = 0i64;
    path.components().any(|c| {
        match c {
            Component::ParentDir => depth -= 1,
            Component::Normal(_) => depth += 1,
            _ => {}
        }
        depth < 0
    })
}

/// Borrows owned named paths as [`Named`]s.
pub fn named<'a>(paths: &'a [(&'a str, PathBuf)]) -> Vec<Named<'a>> {
    paths.iter().map(|(label, path)| (*label, path.as_path())).collect()
}

/// Says why two different-looking paths were found to be the same file.
fn spelling(a: &Path, b: &Path) -> &'static str {
    if a == b { "" } else { " (the same file through a link or another spelling of its path)" }
}

/// Refuses an output that cannot be written where it is: checked by creating (and removing) a
/// file beside it, because permission bits do not tell (root, ACLs, read-only mounts).
fn check_writable(label: &str, path: &Path) -> Result<()> {
    let Some(name) = path.file_name() else {
        bail!("{label} {}: the path names no file: give a file name such as out.png", path.display());
    };
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => {
            let example = path.join("out").with_extension(Path::new(name).extension().unwrap_or_default());
            bail!("{label} {}: that is a folder: give a file inside it, e.g. {}", path.display(), example.display())
        }
        // Writing replaces the file by a rename, which would replace a device or FIFO too.
        Ok(m) if !m.is_file() => {
            bail!("{label} {}: that is not a regular file: write {label} to a regular file", path.display())
        }
        _ => {}
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => {
            bail!("{label} {}: {} is a file, not a folder: write {label} into a folder", path.display(), dir.display())
        }
        Err(_) => bail!(
            "{label} {}: the folder {} does not exist: create it first or write {label} elsewhere",
            path.display(),
            dir.display()
        ),
    }
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let error = loop {
        let probe =
            dir.join(format!(".kasumi-probe.{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
        match File::create_new(&probe) {
            Ok(_) => {
                // The probe is empty and ours; failing to remove it is not worth failing for.
                let _ = std::fs::remove_file(&probe);
                return Ok(());
            }
            // A leftover of a killed run with the same process id: try the next name.
            Err(e) if e.kind() == ErrorKind::AlreadyExists => continue,
            Err(e) => break e,
        }
    };
    bail!(
        "{label} {}: cannot write in the folder {}: {error}: write {label} into a writable folder",
        path.display(),
        dir.display()
    )
}

/// What makes two paths the same file: the canonical path, and on unix the device and inode
/// of an existing file (a hard link has its own canonical path).
struct Identity {
    path: PathBuf,
    file: Option<(u64, u64)>,
}

impl Identity {
    fn of(path: &Path) -> Self {
        let file = std::fs::metadata(path).ok().and_then(|m| file_id(&m));
        let path = std::fs::canonicalize(path).unwrap_or_else(|_| normalised(path));
        Self { path, file }
    }

    fn same_file(&self, other: &Self) -> bool {
        self.path == other.path || (self.file.is_some() && self.file == other.file)
    }
}

#[cfg(unix)]
fn file_id(m: &Metadata) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    Some((m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn file_id(_: &Metadata) -> Option<(u64, u64)> {
    None
}

/// The absolute form of a path that does not exist (yet): its folder canonicalised when that
/// exists, so that `dir/../x` and a symlinked folder compare equal; else `.` and `..` resolved
/// lexically.
fn normalised(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
    if let (Some(dir), Some(name)) = (absolute.parent(), absolute.file_name())
        && let Ok(dir) = std::fs::canonicalize(dir)
    {
        return dir.join(name);
    }
    let mut out = PathBuf::new();
    for c in absolute.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_and_spellings_of_an_input_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("s.ron");
        std::fs::write(&input, "x").unwrap();
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let other = sub.join("../s.ron");
        assert!(check_outputs(&[("scene file", &input)], &[("-o", &other)]).is_err());
        let hard = dir.path().join("hard.png");
        std::fs::hard_link(&input, &hard).unwrap();
        let e = check_outputs(&[("scene file", &input)], &[("-o", &hard)]).unwrap_err().to_string();
        assert!(e.contains("hard.png") && e.contains("s.ron") && e.contains("another output path"), "{e}");
        let fresh = dir.path().join("new.png");
        let e = check_outputs(&[], &[("-o", &fresh), ("--stats", &sub.join("../new.png"))]).unwrap_err();
        assert!(e.to_string().contains("give each output its own file"), "{e}");
        #[cfg(unix)]
        {
            let link = dir.path().join("link.png");
            std::os::unix::fs::symlink(&input, &link).unwrap();
            assert!(check_outputs(&[("scene file", &input)], &[("-o", &link)]).is_err());
            std::fs::remove_file(&link).unwrap();
        }
        check_outputs(&[("scene file", &input)], &[("-o", &fresh)]).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3, "the probe is removed");
    }

    #[test]
    fn grid_files_outside_the_scene_folder_are_found() {
        assert!(leaves_its_folder(Path::new("../g.vol")));
        assert!(leaves_its_folder(Path::new("a/../../g.vol")));
        assert!(!leaves_its_folder(Path::new("a/../g.vol")));
        assert!(!leaves_its_folder(Path::new("./data/g.vol")));
    }
}
