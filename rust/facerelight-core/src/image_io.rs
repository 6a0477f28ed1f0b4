//! PNG (8-bit sRGB) and EXR (linear float) files.
//!
//! Images in memory are linear RGB(A) f32, rows top to bottom. Files are
//! written to a temporary name beside the target and renamed, so a failed
//! write never leaves half a file under the requested name.

use std::path::{Path, PathBuf};

use crate::error::{Error, InputError, IoError};

/// sRGB encoding of a linear value (IEC 61966-2-1), clamped to [0, 1].
pub fn linear_to_srgb(v: f32) -> f32 {
    let c = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// Decoding of an sRGB value in [0, 1] to linear.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.040_45 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn check_image(width: u32, height: u32, channels: u32, len: usize) -> Result<(), InputError> {
    if width == 0 || height == 0 {
        return Err(InputError::new(
            "image",
            format!("size must be positive, got {width}x{height}"),
        ));
    }
    if !(channels == 3 || channels == 4) {
        return Err(InputError::new(
            "image",
            format!("expected 3 or 4 channels, got {channels}"),
        ));
    }
    let expected = width as usize * height as usize * channels as usize;
    if len != expected {
        return Err(InputError::new(
            "image",
            format!("expected {width}x{height}x{channels} = {expected} values, got {len}"),
        ));
    }
    Ok(())
}

fn temp_beside(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    IoError::Io {
        path: path.display().to_string(),
        source,
    }
    .into()
}

fn commit(tmp: &Path, path: &Path) -> Result<(), Error> {
    std::fs::rename(tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        io_err(path, e)
    })
}

/// Writes linear RGB(A) as an 8-bit sRGB PNG; alpha is stored linearly.
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    channels: u32,
    data: &[f32],
) -> Result<(), Error> {
    check_image(width, height, channels, data.len())?;
    let bytes: Vec<u8> = data
        .chunks_exact(channels as usize)
        .flat_map(|px| {
            let mut out = [0u8; 4];
            for (i, v) in px.iter().enumerate() {
                let e = if i < 3 {
                    linear_to_srgb(*v)
                } else {
                    v.clamp(0.0, 1.0)
                };
                out[i] = (e * 255.0).round() as u8;
            }
            out.into_iter().take(channels as usize)
        })
        .collect();
    let color = if channels == 4 {
        image::ExtendedColorType::Rgba8
    } else {
        image::ExtendedColorType::Rgb8
    };
    let tmp = temp_beside(path);
    image::save_buffer_with_format(&tmp, &bytes, width, height, color, image::ImageFormat::Png)
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::from(IoError::Format {
                path: path.display().to_string(),
                message: format!("could not write PNG: {e}"),
            })
        })?;
    commit(&tmp, path)
}

/// Writes linear RGB(A) as a 32-bit float EXR.
pub fn write_exr(
    path: &Path,
    width: u32,
    height: u32,
    channels: u32,
    data: &[f32],
) -> Result<(), Error> {
    check_image(width, height, channels, data.len())?;
    let c = channels as usize;
    let w = width as usize;
    let at = |x: usize, y: usize, k: usize| data[(y * w + x) * c + k];
    let tmp = temp_beside(path);
    let result = if c == 4 {
        exr::prelude::write_rgba_file(&tmp, w, height as usize, |x, y| {
            (at(x, y, 0), at(x, y, 1), at(x, y, 2), at(x, y, 3))
        })
    } else {
        exr::prelude::write_rgb_file(&tmp, w, height as usize, |x, y| {
            (at(x, y, 0), at(x, y, 1), at(x, y, 2))
        })
    };
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::from(IoError::Format {
            path: path.display().to_string(),
            message: format!("could not write EXR: {e}"),
        })
    })?;
    commit(&tmp, path)
}

/// Largest EXR side read (the renderer's textures stop at 16384 too).
pub const MAX_EXR_SIDE: u64 = 1 << 14;
/// A generous bound on compression: more pixels per file byte than this
/// means a corrupt header.
const MAX_EXR_PIXELS_PER_BYTE: u64 = 4096;

/// `path` names a regular file (symbolic links followed). A missing path is
/// [`IoError::NotFound`]; one that cannot be followed (a loop of symbolic
/// links, a folder that cannot be entered) says why, as the system does.
pub(crate) fn require_file(path: &Path) -> Result<(), Error> {
    let shown = path.display().to_string();
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(IoError::Format {
            path: shown,
            message: "not a regular file".into(),
        }
        .into()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Err(IoError::NotFound { path: shown }.into())
        }
        Err(source) => Err(IoError::Io {
            path: shown,
            source,
        }
        .into()),
    }
}

/// The part of a file that [`read_exr`] decodes: the first that holds flat
/// (not deep) samples and channels named `R`, `G` and `B`, as the exr
/// crate's first valid RGBA layer is chosen. The other parts are never
/// decoded.
pub fn decoded_part(headers: &[exr::meta::header::Header]) -> Option<usize> {
    headers.iter().position(|header| {
        !header.deep
            && ["R", "G", "B"]
                .iter()
                .all(|name| header.channels.list.iter().any(|c| c.name.eq(name)))
    })
}

/// Reads the first RGB(A) part of an EXR file ([`decoded_part`]) as linear
/// f32 RGBA (alpha = 1 where the file has none).
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<f32>), Error> {
    read_exr_checked(path, |_, _| Ok(()))
}

/// [`read_exr`], with `check` given the width and height of the part that
/// will be decoded before any memory is taken for its pixels: a file whose
/// first part is small can hold a huge one after it.
pub fn read_exr_checked(
    path: &Path,
    check: impl FnOnce(u32, u32) -> Result<(), Error>,
) -> Result<(u32, u32, Vec<f32>), Error> {
    let shown = path.display().to_string();
    require_file(path)?;
    let format_err = |message: String| -> Error {
        IoError::Format {
            path: shown.clone(),
            message,
        }
        .into()
    };
    // The header is read and its size checked first: the pixel buffer is
    // allocated from it, and a corrupt header can claim billions of pixels.
    let meta = exr::meta::MetaData::read_from_file(path, false)
        .map_err(|e| format_err(format!("not a readable EXR file: {e}")))?;
    let file_len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    for header in meta.headers.iter() {
        let (w, h) = (header.layer_size.0 as u64, header.layer_size.1 as u64);
        if w == 0 || h == 0 || w > MAX_EXR_SIDE || h > MAX_EXR_SIDE {
            return Err(format_err(format!(
                "EXR layer of {w}x{h} pixels: each side must be within 1..={MAX_EXR_SIDE}"
            )));
        }
        // No compression packs a float pixel into less than this many bytes.
        if w * h > file_len.saturating_mul(MAX_EXR_PIXELS_PER_BYTE) {
            return Err(format_err(format!(
                "EXR header claims {w}x{h} pixels, too many for a {file_len}-byte file"
            )));
        }
    }
    let part = decoded_part(&meta.headers).ok_or_else(|| {
        format_err("not a readable EXR file: no part has channels named R, G and B".into())
    })?;
    // Within MAX_EXR_SIDE, checked above.
    let size = meta.headers[part].layer_size;
    check(size.0 as u32, size.1 as u32)?;
    struct Pixels {
        width: usize,
        data: Vec<f32>,
    }
    let checked = (size.0, size.1);
    let image = exr::prelude::read_first_rgba_layer_from_file(
        path,
        // Only the part checked gets memory: were the reader to choose
        // another, its pixels would be dropped and the read refused below.
        move |size, _| {
            let data = if (size.0, size.1) == checked {
                vec![0.0; size.0 * size.1 * 4]
            } else {
                Vec::new()
            };
            Pixels {
                width: size.0,
                data,
            }
        },
        |px: &mut Pixels, pos, (r, g, b, a): (f32, f32, f32, f32)| {
            let i = (pos.1 * px.width + pos.0) * 4;
            if let Some(out) = px.data.get_mut(i..i + 4) {
                out.copy_from_slice(&[r, g, b, a]);
            }
        },
    )
    .map_err(|e| format_err(format!("not a readable EXR file: {e}")))?;
    let size = image.layer_data.size;
    if (size.0, size.1) != checked {
        return Err(format_err(format!(
            "the part decoded ({}x{}) is not the part checked ({}x{})",
            size.0, size.1, checked.0, checked.1
        )));
    }
    let pixels = image.layer_data.channel_data.pixels;
    Ok((size.0 as u32, size.1 as u32, pixels.data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trip() {
        for i in 0..=100 {
            let v = i as f32 / 100.0;
            assert!((srgb_to_linear(linear_to_srgb(v)) - v).abs() < 1e-5);
        }
        assert_eq!(linear_to_srgb(f32::NAN), 0.0);
    }

    #[test]
    fn exr_round_trip_and_bad_sizes() {
        let dir = std::env::temp_dir().join(format!("facerelight-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let data: Vec<f32> = (0..2 * 3 * 4).map(|i| i as f32 * 0.25).collect();
        let path = dir.join("a.exr");
        write_exr(&path, 2, 3, 4, &data).expect("write");
        let (w, h, back) = read_exr(&path).expect("read");
        assert_eq!((w, h), (2, 3));
        assert_eq!(back, data);
        assert!(write_exr(&path, 0, 3, 4, &[]).is_err());
        assert!(write_png(&dir.join("b.png"), 2, 2, 4, &data).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
