//! Writing and reading rendered images: PNG and OpenEXR, chosen by the file extension.
//!
//! - **EXR** (`.exr`): what the renderers computed, untouched: premultiplied linear radiance
//!   *without* the background, 32-bit float RGBA, `alpha = 1 − T` (T the transmittance of the
//!   whole ray), row 0 at the top. [`read_image`] reads it back exactly.
//! - **PNG** (`.png`): 8-bit RGB of the image composited over the scene's background at the
//!   film's exposure, through the film's view transform ([`crate::image::tone_map`]: the
//!   standard clamp and sRGB transfer function, or AgX). Reading a PNG back inverts the sRGB
//!   encode and gives an opaque image (`alpha = 1`) whose radiance *includes* the background
//!   and is clamped: good for comparing screenshots of the standard view, not for accuracy
//!   numbers.
//!
//! Every file is written atomically: the bytes go to a temporary file in the same folder
//! (`.NAME.PID-N.tmp`), which is renamed over the destination only once complete. A failed
//! write removes the temporary file and leaves any existing file at the destination untouched;
//! a reader never sees half a file. Temporary files of writes in progress are registered
//! process-wide so that a binary's signal handler can remove them before it exits
//! ([`remove_temporary_files`]): an interrupted run leaves no `.tmp` file behind either.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};

#[cfg(feature = "image-files")]
use glam::{Vec3, Vec4};
use thiserror::Error;

#[cfg(feature = "image-files")]
use crate::image::Image;

/// An image file that could not be written or read.
#[derive(Debug, Error)]
pub enum ImageIoError {
    /// The extension names no format kasumi writes.
    #[error("{path}: unknown image format {extension:?}; use a .png or .exr file name")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// Its extension (empty when it has none).
        extension: String,
    },
    /// Creating, writing, renaming or reading the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The encoder or decoder failed or the file's contents are invalid.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// The image formats, chosen by extension (case-insensitive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// 8-bit sRGB PNG over the background.
    Png,
    /// 32-bit float RGBA OpenEXR, premultiplied, without the background.
    Exr,
}

impl ImageFormat {
    /// The format of `path` from its extension.
    pub fn from_path(path: &Path) -> Result<Self, ImageIoError> {
        let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        match extension.as_str() {
            "png" => Ok(Self::Png),
            "exr" => Ok(Self::Exr),
            _ => Err(ImageIoError::UnknownFormat { path: path.to_owned(), extension }),
        }
    }
}

pub use crate::image::ToneMap;

/// Writes `image` to `path` as PNG or EXR by its extension, atomically.
#[cfg(feature = "image-files")]
pub fn write_image(path: &Path, image: &Image, tone: ToneMap) -> Result<(), ImageIoError> {
    match ImageFormat::from_path(path)? {
        ImageFormat::Png => write_png(path, image, tone),
        ImageFormat::Exr => write_exr(path, image),
    }
}

/// Writes the tone-mapped 8-bit image over `tone.background` as a PNG, atomically.
#[cfg(feature = "image-files")]
pub fn write_png(path: &Path, image: &Image, tone: ToneMap) -> Result<(), ImageIoError> {
    use ::image::ImageEncoder;
    let rgb = image.to_display8(tone);
    write_atomic(path, |w| {
        ::image::codecs::png::PngEncoder::new(w)
            .write_image(&rgb, image.width(), image.height(), ::image::ExtendedColorType::Rgb8)
            .map_err(|e| e.to_string())
    })
}

/// Writes the premultiplied linear RGBA as a 32-bit float EXR, atomically.
#[cfg(feature = "image-files")]
pub fn write_exr(path: &Path, image: &Image) -> Result<(), ImageIoError> {
    write_exr_layers(path, image, &[], &[])
}

/// A layer of a layered EXR besides the image: channels `NAME.C` for each channel `C`.
#[cfg(feature = "image-files")]
#[derive(Clone, Debug, PartialEq)]
pub struct ExrLayer {
    /// The layer's name, the channels' prefix.
    pub name: String,
    /// Channel names (`R`, `G`, `B`, `Z`, …) and their values, row-major.
    pub channels: Vec<(&'static str, Vec<f32>)>,
}

#[cfg(feature = "image-files")]
impl ExrLayer {
    /// The RGB of `image` as layer `name` (its alpha is the image's, so it is left out).
    #[must_use]
    pub fn rgb(name: impl Into<String>, image: &Image) -> Self {
        let channel = |c: usize| image.pixels().iter().map(|p| p[c]).collect();
        Self { name: name.into(), channels: vec![("R", channel(0)), ("G", channel(1)), ("B", channel(2))] }
    }
}

/// The chromaticities of kasumi's linear RGB: the Rec. 709 / sRGB primaries and D65 white.
#[cfg(feature = "image-files")]
const REC709: exr::meta::attribute::Chromaticities = exr::meta::attribute::Chromaticities {
    red: exr::math::Vec2(0.64, 0.33),
    green: exr::math::Vec2(0.30, 0.60),
    blue: exr::math::Vec2(0.15, 0.06),
    white: exr::math::Vec2(0.3127, 0.3290),
};

/// Writes the image as a 32-bit float EXR with `layers` as further channels of the same part
/// (`light0.R`, `depth.Z`: the channel-name layers every compositor reads), the Rec. 709
/// chromaticities, `software` naming this kasumi, and each `(key, value)` of `metadata` as a
/// text attribute `kasumi:key` (characters outside Latin-1 become `?`). Atomically.
#[cfg(feature = "image-files")]
pub fn write_exr_layers(
    path: &Path,
    image: &Image,
    layers: &[ExrLayer],
    metadata: &[(&str, String)],
) -> Result<(), ImageIoError> {
    use exr::prelude::{AnyChannel, AnyChannels, Encoding, FlatSamples, Layer, LayerAttributes, Text, WritableImage};
    let (w, h) = (image.width() as usize, image.height() as usize);
    let text = |s: &str| {
        let latin1: String = s.chars().map(|c| if u32::from(c) < 256 { c } else { '?' }).collect();
        Text::new_or_none(latin1).unwrap_or_default()
    };
    let mut channels: Vec<AnyChannel<FlatSamples>> = ["R", "G", "B", "A"]
        .iter()
        .enumerate()
        .map(|(c, name)| AnyChannel::new(*name, FlatSamples::F32(image.pixels().iter().map(|p| p[c]).collect())))
        .collect();
    for layer in layers {
        for (name, values) in &layer.channels {
            if values.len() != w * h {
                return Err(ImageIoError::Format {
                    path: path.to_owned(),
                    reason: format!(
                        "layer {} channel {name} has {} values for {w}×{h} pixels",
                        layer.name,
                        values.len()
                    ),
                });
            }
            channels.push(AnyChannel::new(text(&format!("{}.{name}", layer.name)), FlatSamples::F32(values.clone())));
        }
    }
    let mut attributes = LayerAttributes {
        software_name: Some(text(&format!("kasumi {}", env!("CARGO_PKG_VERSION")))),
        ..LayerAttributes::default()
    };
    for (key, value) in metadata {
        let value = exr::meta::attribute::AttributeValue::Text(text(value));
        attributes.other.insert(text(&format!("kasumi:{key}")), value);
    }
    let mut exr_image = exr::prelude::Image::from_layer(Layer::new(
        (w, h),
        attributes,
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(channels.into()),
    ));
    exr_image.attributes.chromaticities = Some(REC709);
    write_atomic(path, |out| exr_image.write().to_buffered(out).map_err(|e| e.to_string()))
}

/// The layers and text attributes of an EXR that [`write_exr_layers`] wrote: per layer name
/// (`""` for the image's own `R`, `G`, `B`, `A`) its channels, and the `kasumi:` attributes.
#[cfg(feature = "image-files")]
pub type ExrContents = (Vec<ExrLayer>, Vec<(String, String)>);

/// Reads every channel of an EXR grouped by layer (the prefix before the last `.`), and its
/// `kasumi:` text attributes: for checking layered output.
#[cfg(feature = "image-files")]
pub fn read_exr_layers(path: &Path) -> Result<ExrContents, ImageIoError> {
    use exr::prelude::{FlatSamples, ReadChannels, ReadLayers};
    let format_err = |reason: String| ImageIoError::Format { path: path.to_owned(), reason };
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| match e {
            exr::error::Error::Io(source) => ImageIoError::Io { path: path.to_owned(), source },
            e => format_err(e.to_string()),
        })?;
    let mut layers: Vec<ExrLayer> = Vec::new();
    for channel in &image.layer_data.channel_data.list {
        let full = channel.name.to_string();
        let (layer, name) =
            full.rsplit_once('.').map_or((String::new(), full.clone()), |(l, n)| (l.to_owned(), n.to_owned()));
        let values = match &channel.sample_data {
            FlatSamples::F32(v) => v.clone(),
            FlatSamples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
            FlatSamples::U32(v) => v.iter().map(|&x| x as f32).collect(),
        };
        let name: &'static str = match name.as_str() {
            "R" => "R",
            "G" => "G",
            "B" => "B",
            "A" => "A",
            "Z" => "Z",
            other => return Err(format_err(format!("channel {other:?} is not one kasumi writes"))),
        };
        match layers.iter_mut().find(|l| l.name == layer) {
            Some(l) => l.channels.push((name, values)),
            None => layers.push(ExrLayer { name: layer, channels: vec![(name, values)] }),
        }
    }
    let attributes = image
        .layer_data
        .attributes
        .other
        .iter()
        .filter_map(|(k, v)| {
            let key = k.to_string().strip_prefix("kasumi:")?.to_owned();
            match v {
                exr::meta::attribute::AttributeValue::Text(t) => Some((key, t.to_string())),
                _ => None,
            }
        })
        .collect();
    Ok((layers, attributes))
}

/// Reads an EXR (exactly what [`write_exr`] wrote; a missing alpha channel reads as 1) or a PNG
/// (sRGB decoded to linear, opaque), by extension.
#[cfg(feature = "image-files")]
pub fn read_image(path: &Path) -> Result<Image, ImageIoError> {
    let format_err = |reason: String| ImageIoError::Format { path: path.to_owned(), reason };
    match ImageFormat::from_path(path)? {
        ImageFormat::Exr => {
            let exr_image = exr::prelude::read_first_rgba_layer_from_file(
                path,
                |size, _| (size.width(), vec![Vec4::ZERO; size.width() * size.height()]),
                |(w, px): &mut (usize, Vec<Vec4>), pos, (r, g, b, a): (f32, f32, f32, f32)| {
                    px[pos.y() * *w + pos.x()] = Vec4::new(r, g, b, a);
                },
            )
            .map_err(|e| match e {
                exr::error::Error::Io(source) => ImageIoError::Io { path: path.to_owned(), source },
                e => format_err(e.to_string()),
            })?;
            let size = exr_image.layer_data.size;
            let (_, pixels) = exr_image.layer_data.channel_data.pixels;
            Image::from_pixels(size.width() as u32, size.height() as u32, pixels)
                .ok_or_else(|| format_err("pixel count does not match the image size".into()))
        }
        ImageFormat::Png => {
            let bytes = std::fs::read(path).map_err(|source| ImageIoError::Io { path: path.to_owned(), source })?;
            let rgb = ::image::load_from_memory_with_format(&bytes, ::image::ImageFormat::Png)
                .map_err(|e| format_err(e.to_string()))?
                .into_rgb8();
            let pixels = rgb.pixels().map(|p| Vec3::from_array(p.0.map(srgb8_to_linear)).extend(1.0)).collect();
            Image::from_pixels(rgb.width(), rgb.height(), pixels)
                .ok_or_else(|| format_err("pixel count does not match the image size".into()))
        }
    }
}

/// The inverse of the sRGB encode of [`crate::image::tone_map`] for one 8-bit value.
#[must_use]
pub fn srgb8_to_linear(v: u8) -> f32 {
    let e = v as f32 / 255.0;
    if e <= 0.040_45 { e / 12.92 } else { ((e + 0.055) / 1.055).powf(2.4) }
}

/// Temporary files of the writes in progress. The rename that completes a write happens under
/// this lock, so a file is either renamed into place or removed by [`remove_temporary_files`],
/// never both.
static LIVE_TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn live_temporaries() -> MutexGuard<'static, Vec<PathBuf>> {
    // A panic elsewhere while holding the lock leaves the list valid (pushes and removals are
    // single steps), so a poisoned lock is still usable.
    LIVE_TEMPORARIES.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Removes the temporary file of every [`write_atomic`] in progress (they then fail instead of
/// renaming it into place) and returns how many there were. For a signal handler, just before
/// the process exits: destinations keep their old contents, and no `.tmp` file is left.
pub fn remove_temporary_files() -> usize {
    remove_registered(|_| true)
}

/// Removes and unregisters the live temporary files that `which` selects.
fn remove_registered(which: impl Fn(&Path) -> bool) -> usize {
    let mut live = live_temporaries();
    let before = live.len();
    live.retain(|temp| {
        if which(temp) {
            // It may not exist yet (registered before creation) or be gone already.
            let _ = std::fs::remove_file(temp);
            false
        } else {
            true
        }
    });
    before - live.len()
}

/// Writes a file atomically: `write` fills a buffered temporary file in the destination's
/// folder, which is then flushed, synced and renamed over `path`. When `write` or any step
/// fails, the temporary file is removed and `path` is left as it was.
///
/// Use it for every output file (images, statistics, exported scenes) so a failed or
/// interrupted run never leaves a truncated file behind.
pub fn write_atomic<E: ToString>(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<(), E>,
) -> Result<(), ImageIoError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let io_err = |source| ImageIoError::Io { path: path.to_owned(), source };
    let name = path.file_name().ok_or_else(|| ImageIoError::Format {
        path: path.to_owned(),
        reason: "the output path names no file".into(),
    })?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let temp = path.with_file_name(format!(".{}.{}-{n}.tmp", name.to_string_lossy(), std::process::id()));
    // Registered before it exists, so a signal between creating and registering cannot miss it.
    live_temporaries().push(temp.clone());
    let result = (|| {
        let mut out = BufWriter::new(File::create(&temp).map_err(io_err)?);
        write(&mut out).map_err(|e| ImageIoError::Format { path: path.to_owned(), reason: e.to_string() })?;
        let file = out.into_inner().map_err(|e| io_err(e.into_error()))?;
        file.sync_all().map_err(io_err)?;
        Ok(())
    })();
    let mut live = live_temporaries();
    let Some(k) = live.iter().position(|t| *t == temp) else {
        // remove_temporary_files took it: the process is being interrupted.
        return Err(ImageIoError::Format { path: path.to_owned(), reason: "the write was interrupted".into() });
    };
    live.swap_remove(k);
    let result = result.and_then(|()| std::fs::rename(&temp, path).map_err(io_err));
    if result.is_err() {
        // The temporary file may not exist (creation failed); nothing else to clean up then.
        let _ = std::fs::remove_file(&temp);
    }
    result
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::*;

    #[cfg(feature = "image-files")]
    fn gradient(w: u32, h: u32) -> Image {
        let px = (0..h)
            .flat_map(|y| (0..w).map(move |x| Vec4::new(x as f32 * 0.25, y as f32 * 3.0, 0.125, 0.5 + 0.1 * x as f32)))
            .collect();
        Image::from_pixels(w, h, px).unwrap()
    }

    #[cfg(feature = "image-files")]
    #[test]
    fn exr_round_trips_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.EXR");
        let img = gradient(5, 3);
        write_image(&p, &img, ToneMap::default()).unwrap();
        assert_eq!(read_image(&p).unwrap(), img);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file is left");
    }

    #[cfg(feature = "image-files")]
    #[test]
    fn exrs_carry_their_primaries_software_and_layers() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("l.exr");
        let img = gradient(4, 3);
        let depth = ExrLayer { name: "depth".into(), channels: vec![("Z", vec![2.0; 12])] };
        write_exr_layers(&p, &img, &[ExrLayer::rgb("light0", &img), depth], &[("scene", "s.ron".into())]).unwrap();
        assert_eq!(read_image(&p).unwrap(), img, "the image's own channels read as before");
        let meta = exr::meta::MetaData::read_from_file(&p, false).unwrap();
        let header = &meta.headers[0];
        assert_eq!(header.shared_attributes.chromaticities, Some(REC709));
        let software = header.own_attributes.software_name.as_ref().map(ToString::to_string).unwrap_or_default();
        assert!(software.starts_with("kasumi "), "{software}");
        let (layers, attributes) = read_exr_layers(&p).unwrap();
        assert_eq!(layers.len(), 3);
        assert_eq!(layers.iter().find(|l| l.name == "depth").unwrap().channels, vec![("Z", vec![2.0; 12])]);
        assert_eq!(attributes, vec![("scene".to_string(), "s.ron".to_string())]);
        let short = ExrLayer { name: "bad".into(), channels: vec![("Z", vec![0.0; 5])] };
        let e = write_exr_layers(&p, &img, &[short], &[]).unwrap_err().to_string();
        assert!(e.contains("bad") && e.contains("5 values"), "{e}");
    }

    #[cfg(feature = "image-files")]
    #[test]
    fn png_is_the_tone_map_over_the_background() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        let img = Image::from_pixels(2, 1, vec![Vec4::new(0.0, 0.0, 0.0, 0.0), Vec4::new(0.2, 0.0, 0.0, 1.0)]).unwrap();
        let tone = ToneMap { background: Vec3::new(0.0, 0.0, 0.5), exposure: 1.0, ..ToneMap::default() };
        write_image(&p, &img, tone).unwrap();
        let back = read_image(&p).unwrap();
        // Pixel 0: the background × 2 = 1.0 in blue; pixel 1: 0.4 in red, no background.
        assert!((back.get(0, 0) - Vec4::new(0.0, 0.0, 1.0, 1.0)).abs().max_element() < 1e-6);
        assert!((back.get(1, 0).x - 0.4).abs() < 0.005 && back.get(1, 0).z == 0.0);
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.exr");
        std::fs::write(&p, b"old").unwrap();
        let e = write_atomic(&p, |w| {
            w.write_all(b"partial").map_err(|e| e.to_string())?;
            Err("encoder failed".to_string())
        })
        .unwrap_err();
        assert!(e.to_string().contains("out.exr") && e.to_string().contains("encoder failed"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_interrupted_write_removes_its_temporary_and_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.exr");
        std::fs::write(&p, b"old").unwrap();
        // Only this test's files: other tests of this binary write in parallel.
        let ours = |t: &Path| t.starts_with(dir.path());
        let e = write_atomic(&p, |w| {
            w.write_all(b"partial").and_then(|()| w.flush()).map_err(|e| e.to_string())?;
            assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2, "the temporary file exists");
            // What the binary's signal handler does.
            assert_eq!(remove_registered(ours), 1);
            Ok::<(), String>(())
        })
        .unwrap_err();
        assert!(e.to_string().contains("interrupted"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file is left");
        assert_eq!(remove_registered(ours), 0, "a finished write is unregistered");
    }

    #[cfg(feature = "image-files")]
    #[test]
    fn unknown_extensions_are_refused() {
        let e = write_image(Path::new("x.jpg"), &gradient(1, 1), ToneMap::default()).unwrap_err();
        assert!(e.to_string().contains("use a .png or .exr"), "{e}");
        assert!(read_image(Path::new("missing.exr")).unwrap_err().to_string().contains("missing.exr"));
    }
}
