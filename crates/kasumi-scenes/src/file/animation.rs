//! Animation in scene files: a frame range, and tracks that key the file's own fields.
//!
//! ```ron
//! animation: (
//!     frames: (1, 120),
//!     tracks: {
//!         "camera.position": [(1, (0.0, 2.0, 10.0)), (120, (10.0, 2.0, 0.0))],
//!         "lights[0].direction": [(1, (1.0, -1.0, 0.0)), (120, (-1.0, -1.0, 0.0))],
//!         "generators[0].time": [(1, 0.0), (120, 4.0)],
//!     },
//! ),
//! grids: [(name: "smoke", source: Vdb(path: "smoke_{frame:04}.vdb"))],
//! ```
//!
//! Frame `f` of a file ([`SceneFile::at_frame`]) is the same file with every tracked field set
//! to its track's value at `f`, and `{frame}` (or `{frame:04}`, zero-padded to four digits) in
//! grid paths replaced by `f`. A track's path names a field as the file writes it: struct
//! fields by name, list entries by `[index]`, and the fields of an enum's variant directly
//! (`lights[0].direction` for a `Directional(direction: …)` light). Between two keys numbers
//! and tuples of numbers interpolate linearly, component by component (integers round to the
//! nearest); anything else (names, flags, enum values) holds the earlier key's value; before
//! the first key and after the last the nearest key holds.
//!
//! Tracks address fields by path rather than by a list of animatable parameters so that
//! anything a file can state can be animated without code for each field, and frames are
//! independent: a process given one frame builds only that frame's scene, which is what a
//! render farm manager splitting a range across machines needs.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;

use kasumi_core::ModelError;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::SceneFile;

/// A scene file's frames and its keyed fields (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Animation {
    /// First and last frame, inclusive.
    pub frames: (u32, u32),
    /// Keys of each tracked field: `(frame, value)`, frames increasing.
    #[serde(default)]
    pub tracks: Tracks,
}

/// Most frames a sequence may have; far above any film, low enough that a typo is refused.
pub const MAX_FRAMES: u32 = 1_000_000;

impl SceneFile {
    /// The frames the file describes: its animation's, or frame 1 alone.
    #[must_use]
    pub fn frames(&self) -> RangeInclusive<u32> {
        self.animation.as_ref().map_or(1..=1, |a| a.frames.0..=a.frames.1)
    }

    /// The file at `frame`: tracked fields set, `{frame}` in grid paths replaced, and no
    /// animation left. A file without animation is its own frame 1.
    pub fn at_frame(&self, frame: u32) -> Result<SceneFile, ModelError> {
        let frames = self.frames();
        if let Some(a) = &self.animation
            && (a.frames.0 > a.frames.1 || a.frames.1 - a.frames.0 >= MAX_FRAMES)
        {
            return Err(ModelError::new(
                "animation.frames",
                format!(
                    "({}, {}) must be (first, last) with first ≤ last and at most {MAX_FRAMES} frames",
                    a.frames.0, a.frames.1
                ),
            ));
        }
        if !frames.contains(&frame) {
            let hint = if self.animation.is_some() {
                "render a frame inside it, or widen animation.frames".to_owned()
            } else {
                format!("add `animation: (frames: (1, {frame}))` to the scene to make it a sequence")
            };
            return Err(ModelError::new(
                "animation.frames",
                format!("frame {frame} is outside the scene's frames {}..={}: {hint}", frames.start(), frames.end()),
            ));
        }
        let mut file = SceneFile { animation: None, ..self.clone() };
        match &self.animation {
            Some(a) if !a.tracks.is_empty() => apply_tracks(&mut file, &a.tracks, frame)?,
            _ => {}
        }
        for (i, grid) in file.grids.iter_mut().enumerate() {
            if let Some(path) = grid.source.path_mut()
                && let Some(text) = path.to_str().filter(|t| has_frame(t))
            {
                let framed =
                    with_frame(text, frame).map_err(|why| ModelError::new(format!("grids[{i}].source.path"), why))?;
                *path = framed.into();
            }
        }
        Ok(file)
    }
}

/// Sets every tracked field of `file` to its value at `frame`, through the file's serialised
/// form. Grids stay out of it unless a track names them: a `Raw` grid's values would make the
/// round trip as large as the grid.
fn apply_tracks(file: &mut SceneFile, tracks: &Tracks, frame: u32) -> Result<(), ModelError> {
    let named = |path: &str| format!("animation.tracks[{path:?}]");
    let grids =
        if tracks.keys().any(|p| p.starts_with("grids")) { Vec::new() } else { std::mem::take(&mut file.grids) };
    let json_error = |field: &str, e: serde_json::Error| ModelError::new(field, e.to_string());
    let mut tree = serde_json::to_value(&*file).map_err(|e| json_error("animation", e))?;
    let mut values = Vec::with_capacity(tracks.len());
    for (path, keys) in tracks {
        let value = value_at(keys, frame).map_err(|why| ModelError::new(named(path), why))?;
        *field_mut(&mut tree, path, true).map_err(|why| ModelError::new(named(path), why))? = value.clone();
        values.push((path, value));
    }
    let wrong_type = |path: &str, e: serde_json::Error| {
        ModelError::new(named(path), format!("frame {frame}: {e}; give values of the field's own type"))
    };
    let mut framed: SceneFile = match serde_json::from_value(tree) {
        Ok(f) => f,
        Err(e) => {
            // Name the first track whose value alone breaks the file (`file` is still unchanged).
            let original = serde_json::to_value(&*file).map_err(|e| json_error("animation", e))?;
            for (path, value) in &values {
                let mut alone = original.clone();
                *field_mut(&mut alone, path, true).map_err(|why| ModelError::new(named(path), why))? = value.clone();
                if let Err(e) = serde_json::from_value::<SceneFile>(alone) {
                    return Err(wrong_type(path, e));
                }
            }
            return Err(ModelError::new("animation.tracks", format!("frame {frame}: {e}")));
        }
    };
    // A type that ignores unknown fields drops a misspelt one: every path must survive.
    let mut back = serde_json::to_value(&framed).map_err(|e| json_error("animation", e))?;
    for (path, _) in &values {
        field_mut(&mut back, path, false).map_err(|why| ModelError::new(named(path), why))?;
    }
    if !grids.is_empty() {
        framed.grids = grids;
    }
    *file = framed;
    Ok(())
}

/// A file's tracks: each field's path and its keys.
type Tracks = BTreeMap<String, Vec<(u32, ron::Value)>>;

/// `text` with `{frame}` and `{frame:0N}` replaced by `frame`.
pub fn with_frame(text: &str, frame: u32) -> Result<String, String> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(at) = rest.find("{frame") {
        out.push_str(&rest[..at]);
        let tail = &rest[at + "{frame".len()..];
        let end = tail.find('}').ok_or_else(|| format!("{text:?}: `{{frame` is not closed by `}}`"))?;
        let spec = &tail[..end];
        let width = match spec.strip_prefix(":0") {
            None if spec.is_empty() => 0,
            Some(digits) if !digits.is_empty() && digits.len() <= 2 && digits.bytes().all(|b| b.is_ascii_digit()) => {
                digits.parse::<usize>().unwrap_or(0)
            }
            _ => {
                return Err(format!(
                    "{text:?}: write `{{frame}}` or `{{frame:04}}` (zero-padded), not `{{frame{spec}}}`"
                ));
            }
        };
        out.push_str(&format!("{frame:0width$}"));
        rest = &tail[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// True when `text` holds a `{frame…}` placeholder.
#[must_use]
pub fn has_frame(text: &str) -> bool {
    text.contains("{frame")
}

/// The track's value at `frame`, as JSON of the field's serialised form.
fn value_at(keys: &[(u32, ron::Value)], frame: u32) -> Result<Value, String> {
    if keys.is_empty() {
        return Err("has no keys: give at least one (frame, value)".into());
    }
    if let Some(w) = keys.windows(2).find(|w| w[0].0 >= w[1].0) {
        return Err(format!("keys at frames {} and {} are out of order: frames must increase", w[0].0, w[1].0));
    }
    let json = |v: &ron::Value| serde_json::to_value(v).map_err(|e| format!("a key's value cannot be used: {e}"));
    let after = keys.partition_point(|(f, _)| *f <= frame);
    if after == 0 {
        return json(&keys[0].1);
    }
    if after == keys.len() {
        return json(&keys[after - 1].1);
    }
    let ((f0, v0), (f1, v1)) = (&keys[after - 1], &keys[after]);
    let t = f64::from(frame - f0) / f64::from(f1 - f0);
    let (a, b) = (json(v0)?, json(v1)?);
    Ok(lerp(&a, &b, t).unwrap_or(a))
}

/// Linear interpolation of numbers and equally shaped lists of numbers; `None` for anything
/// else (the caller holds the earlier key).
fn lerp(a: &Value, b: &Value, t: f64) -> Option<Value> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let v = x.as_f64()? + (y.as_f64()? - x.as_f64()?) * t;
            if x.is_f64() || y.is_f64() {
                serde_json::Number::from_f64(v).map(Value::Number)
            } else if x.is_u64() && y.is_u64() {
                Some(Value::from(v.round() as u64))
            } else {
                Some(Value::from(v.round() as i64))
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            x.iter().zip(y).map(|(p, q)| lerp(p, q, t)).collect::<Option<Vec<_>>>().map(Value::Array)
        }
        _ => None,
    }
}

/// The field a track's path names inside the serialised file.
/// With `insert`, a missing last field is added (the file may have left it at its default).
fn field_mut<'a>(tree: &'a mut Value, path: &str, insert: bool) -> Result<&'a mut Value, String> {
    let mut node = tree;
    let mut rest = path;
    while !rest.is_empty() {
        if let Some(after) = rest.strip_prefix('[') {
            let close = after.find(']').ok_or_else(|| format!("{path:?}: `[` is not closed by `]`"))?;
            let index: usize =
                after[..close].parse().map_err(|_| format!("{path:?}: [{}] is not a list index", &after[..close]))?;
            rest = after[close + 1..].strip_prefix('.').unwrap_or(&after[close + 1..]);
            let list =
                node.as_array_mut().ok_or_else(|| format!("{path:?}: [{index}] indexes something not a list"))?;
            let len = list.len();
            node = list
                .get_mut(index)
                .ok_or_else(|| format!("{path:?}: index {index} is past the end of a list of {len}"))?;
            continue;
        }
        let end = rest.find(['.', '[']).unwrap_or(rest.len());
        let name = &rest[..end];
        if name.is_empty() {
            return Err(format!("{path:?}: an empty field name"));
        }
        rest = rest[end..].strip_prefix('.').unwrap_or(&rest[end..]);
        node = enter_field(node, name, insert && rest.is_empty())
            .ok_or_else(|| format!("{path:?}: there is no field {name:?}"))?;
    }
    Ok(node)
}

/// The field `name` of a struct, looking through an enum variant's single-key wrapper; added
/// when missing with `insert`.
fn enter_field<'a>(node: &'a mut Value, name: &str, insert: bool) -> Option<&'a mut Value> {
    let object = node.as_object_mut()?;
    if object.contains_key(name) {
        return object.get_mut(name);
    }
    if object.len() == 1 && object.values().next().is_some_and(Value::is_object) {
        return enter_field(object.values_mut().next()?, name, insert);
    }
    // Left out where the type's serialisation skips defaults; deserialising checks the name.
    insert.then(|| object.entry(name.to_owned()).or_insert(Value::Null))
}
