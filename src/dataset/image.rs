//! Images of a frame (colour, labels) and PNG decoding for the dataset readers.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::DepthImage;

/// A problem reading an image file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImageError {
    /// The file could not be opened.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The PNG data is corrupt or truncated.
    #[error("{path}: not a readable PNG: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The image has the wrong pixel format or size.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width × height × 3` bytes.
    pub rgb: Vec<u8>,
}

/// A per-pixel label image (e.g. YCB-Video's class index per pixel, 0 = background).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width × height` labels.
    pub labels: Vec<u16>,
}

impl LabelImage {
    /// The label at `(x, y)`, `None` outside the image.
    pub fn at(&self, x: u32, y: u32) -> Option<u16> {
        (x < self.width && y < self.height)
            .then(|| self.labels[y as usize * self.width as usize + x as usize])
    }
}

/// An image as its file stores it: the PNG's bytes, kept beside the decoded pixels so that
/// a recording can log the file as it is instead of compressing the pixels again.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedPng {
    /// The file's bytes.
    pub bytes: Arc<[u8]>,
    /// Width, pixels (the header's).
    pub width: u32,
    /// Height, pixels (the header's).
    pub height: u32,
}

/// A 16-bit depth PNG as its file stores it, with the units its values are in.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedDepth {
    /// The file.
    pub png: EncodedPng,
    /// Stored units per metre: metres are `value / units_per_m` (YCB-Video's
    /// `factor_depth`, 1000 for millimetres).
    pub units_per_m: f32,
}

/// The files a frame's images were decoded from, where the reader kept them (YCB-Video,
/// BOP and the LUMBER layout). They hold exactly the frame's `rgb` and `depth`:
/// whatever changes those images must clear the matching entry.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SourceImages {
    /// The colour image's PNG (kept only for 8-bit RGB files: an alpha channel, which the
    /// decoded image drops, would show in a viewer).
    pub rgb: Option<EncodedPng>,
    /// The depth image's PNG.
    pub depth: Option<EncodedDepth>,
}

struct Decoded {
    width: u32,
    height: u32,
    channels: usize,
    bit_depth: u8,
    bytes: Vec<u8>,
    /// The file as read.
    file: Vec<u8>,
}

impl EncodedPng {
    /// A file's bytes, moved into shared storage (only the readers that keep the file pay
    /// for that), with the image's size.
    fn from_file(file: Vec<u8>, width: u32, height: u32) -> Self {
        Self {
            bytes: Arc::from(file),
            width,
            height,
        }
    }
}

fn decode_png(path: &Path) -> Result<Decoded, ImageError> {
    let file = std::fs::read(path).map_err(|source| ImageError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let decode_error = |e: png::DecodingError| ImageError::Decode {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let file_len = file.len() as u64;
    let mut decoder = png::Decoder::new(std::io::Cursor::new(file.as_slice()));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(decode_error)?;
    // Deflate expands at most 1032:1, so a header that claims more image data than the
    // file can hold is corrupt: an error before the decoded image is allocated.
    let info = reader.info();
    let bits_per_row = u128::from(info.width)
        * info.color_type.samples() as u128
        * u128::from(info.bit_depth as u8);
    let raw_bytes = u128::from(info.height) * (bits_per_row.div_ceil(8) + 1);
    if raw_bytes > 1032 * u128::from(file_len) {
        return Err(ImageError::Format {
            path: path.to_path_buf(),
            message: format!(
                "the header claims {}×{} pixels ({raw_bytes} bytes of image data), more than \
                 a file of {file_len} bytes can hold",
                info.width, info.height
            ),
        });
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ImageError::Format {
            path: path.to_path_buf(),
            message: "image too large".into(),
        })?;
    let mut bytes = vec![0u8; size];
    let info = reader.next_frame(&mut bytes).map_err(decode_error)?;
    bytes.truncate(info.buffer_size());
    Ok(Decoded {
        width: info.width,
        height: info.height,
        channels: info.color_type.samples(),
        bit_depth: info.bit_depth as u8,
        bytes,
        file,
    })
}

fn check_size(path: &Path, d: &Decoded, expected: Option<(u32, u32)>) -> Result<(), ImageError> {
    match expected {
        Some((w, h)) if (d.width, d.height) != (w, h) => Err(ImageError::Format {
            path: path.to_path_buf(),
            message: format!("image is {}×{}, expected {w}×{h}", d.width, d.height),
        }),
        _ => Ok(()),
    }
}

/// Reads an 8-bit RGB (or RGBA, alpha dropped) PNG.
pub fn load_rgb_png(path: &Path, expected: Option<(u32, u32)>) -> Result<RgbImage, ImageError> {
    load_rgb(path, expected).map(|(image, _)| image)
}

/// [`load_rgb_png`], keeping the file too when it is plain RGB (see [`SourceImages`]).
pub fn load_rgb_png_with_source(
    path: &Path,
    expected: Option<(u32, u32)>,
) -> Result<(RgbImage, Option<EncodedPng>), ImageError> {
    let (image, file) = load_rgb(path, expected)?;
    let encoded = file.map(|f| EncodedPng::from_file(f, image.width, image.height));
    Ok((image, encoded))
}

/// The image, and its file when it is plain RGB.
fn load_rgb(
    path: &Path,
    expected: Option<(u32, u32)>,
) -> Result<(RgbImage, Option<Vec<u8>>), ImageError> {
    rgb_from(path, decode_png(path)?, expected)
}

/// [`load_rgb`] of a decoded file.
fn rgb_from(
    path: &Path,
    d: Decoded,
    expected: Option<(u32, u32)>,
) -> Result<(RgbImage, Option<Vec<u8>>), ImageError> {
    check_size(path, &d, expected)?;
    if d.bit_depth != 8 || !(d.channels == 3 || d.channels == 4) {
        return Err(ImageError::Format {
            path: path.to_path_buf(),
            message: format!(
                "expected 8-bit RGB, got {} channel(s) of {} bits",
                d.channels, d.bit_depth
            ),
        });
    }
    let file = (d.channels == 3).then_some(d.file);
    let rgb = if d.channels == 3 {
        d.bytes
    } else {
        d.bytes
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect()
    };
    let image = RgbImage {
        width: d.width,
        height: d.height,
        rgb,
    };
    Ok((image, file))
}

/// Reads a 16-bit single-channel depth PNG; metres are `value / factor` (0 = missing).
pub fn load_depth_png(
    path: &Path,
    factor: f32,
    expected: Option<(u32, u32)>,
) -> Result<DepthImage, ImageError> {
    load_depth(path, factor, expected).map(|(image, _)| image)
}

/// [`load_depth_png`], keeping the file too (see [`SourceImages`]).
pub fn load_depth_png_with_source(
    path: &Path,
    factor: f32,
    expected: Option<(u32, u32)>,
) -> Result<(DepthImage, EncodedDepth), ImageError> {
    let (image, file) = load_depth(path, factor, expected)?;
    let encoded = EncodedDepth::of_file(file, &image, factor);
    Ok((image, encoded))
}

impl EncodedDepth {
    /// The file of `image`, whose values are `factor` units per metre.
    fn of_file(file: Vec<u8>, image: &DepthImage, factor: f32) -> Self {
        Self {
            png: EncodedPng::from_file(file, image.width(), image.height()),
            units_per_m: factor,
        }
    }
}

/// The image and its file.
fn load_depth(
    path: &Path,
    factor: f32,
    expected: Option<(u32, u32)>,
) -> Result<(DepthImage, Vec<u8>), ImageError> {
    depth_from(path, decode_png(path)?, factor, expected)
}

/// [`load_depth`] of a decoded file.
fn depth_from(
    path: &Path,
    d: Decoded,
    factor: f32,
    expected: Option<(u32, u32)>,
) -> Result<(DepthImage, Vec<u8>), ImageError> {
    check_size(path, &d, expected)?;
    if d.bit_depth != 16 || d.channels != 1 {
        return Err(ImageError::Format {
            path: path.to_path_buf(),
            message: format!(
                "expected a 16-bit single-channel depth image, got {} channel(s) of {} bits",
                d.channels, d.bit_depth
            ),
        });
    }
    if !(factor.is_finite() && factor > 0.0) {
        return Err(ImageError::Format {
            path: path.to_path_buf(),
            message: format!("depth factor {factor} is not a positive number"),
        });
    }
    let inv = 1.0 / factor;
    let depth_m = d
        .bytes
        .chunks_exact(2)
        .map(|b| f32::from(u16::from_be_bytes([b[0], b[1]])) * inv)
        .collect();
    let image = DepthImage::new(d.width, d.height, depth_m).map_err(|e| ImageError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok((image, d.file))
}

/// A frame's three images, read as [`load_rgb_png_with_source`], [`load_depth_png_with_source`]
/// (metres are `value / depth_factor`) and [`load_label_png`] read them, the depth and
/// the labels checked against the RGB image's size, with the files decoded in parallel.
/// Of several errors, the first in that order is returned, as reading them one after the
/// other would.
pub fn load_frame_pngs(
    rgb: &Path,
    depth: &Path,
    depth_factor: f32,
    labels: &Path,
) -> Result<FramePngs, ImageError> {
    let (rgb_file, (depth_file, labels_file)) = rayon::join(
        || decode_png(rgb),
        || rayon::join(|| decode_png(depth), || decode_png(labels)),
    );
    let (rgb_image, rgb_file) = rgb_from(rgb, rgb_file?, None)?;
    let rgb_png = rgb_file.map(|f| EncodedPng::from_file(f, rgb_image.width, rgb_image.height));
    let size = Some((rgb_image.width, rgb_image.height));
    let (depth_image, depth_file) = depth_from(depth, depth_file?, depth_factor, size)?;
    let depth_png = EncodedDepth::of_file(depth_file, &depth_image, depth_factor);
    let labels = labels_from(labels, labels_file?, size)?;
    Ok(FramePngs {
        rgb: (rgb_image, rgb_png),
        depth: (depth_image, depth_png),
        labels,
    })
}

/// What [`load_frame_pngs`] reads.
#[derive(Debug)]
pub struct FramePngs {
    /// The RGB image, and its file when it is plain RGB.
    pub rgb: (RgbImage, Option<EncodedPng>),
    /// The depth image and its file.
    pub depth: (DepthImage, EncodedDepth),
    /// The labels.
    pub labels: LabelImage,
}

/// Reads an 8- or 16-bit single-channel label PNG.
pub fn load_label_png(path: &Path, expected: Option<(u32, u32)>) -> Result<LabelImage, ImageError> {
    labels_from(path, decode_png(path)?, expected)
}

/// [`load_label_png`] of a decoded file.
fn labels_from(
    path: &Path,
    d: Decoded,
    expected: Option<(u32, u32)>,
) -> Result<LabelImage, ImageError> {
    check_size(path, &d, expected)?;
    if d.channels != 1 {
        return Err(ImageError::Format {
            path: path.to_path_buf(),
            message: format!(
                "expected a single-channel label image, got {} channels",
                d.channels
            ),
        });
    }
    let labels = match d.bit_depth {
        8 => d.bytes.iter().map(|&v| u16::from(v)).collect(),
        16 => d
            .bytes
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect(),
        other => {
            return Err(ImageError::Format {
                path: path.to_path_buf(),
                message: format!("labels of {other} bits are not supported"),
            });
        }
    };
    Ok(LabelImage {
        width: d.width,
        height: d.height,
        labels,
    })
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), ImageError> {
    let write_error = |message: String| ImageError::Format {
        path: path.to_path_buf(),
        message,
    };
    let file = std::fs::File::create(path).map_err(|source| ImageError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    let mut writer = encoder
        .write_header()
        .map_err(|e| write_error(format!("cannot write PNG: {e}")))?;
    writer
        .write_image_data(data)
        .map_err(|e| write_error(format!("cannot write PNG: {e}")))?;
    writer
        .finish()
        .map_err(|e| write_error(format!("cannot write PNG: {e}")))
}

/// Depths in metres as 16-bit sensor units (`units_per_m` per metre, rounded, saturating;
/// 0 stays 0 = missing), as depth PNGs store them.
pub fn depth_to_units(depth_m: &[f32], units_per_m: f32) -> Vec<u16> {
    depth_m
        .iter()
        .map(|&d| {
            if d > 0.0 {
                (d * units_per_m).round().min(65_535.0) as u16
            } else {
                0
            }
        })
        .collect()
}

/// Writes an 8-bit RGB PNG.
pub fn write_rgb_png(path: &Path, image: &RgbImage) -> Result<(), ImageError> {
    write_png(
        path,
        image.width,
        image.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &image.rgb,
    )
}

/// Writes a 16-bit single-channel PNG (depth in sensor units, or labels).
pub fn write_u16_png(
    path: &Path,
    width: u32,
    height: u32,
    values: &[u16],
) -> Result<(), ImageError> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

/// Writes an 8-bit single-channel PNG (masks, labels).
pub fn write_u8_png(path: &Path, width: u32, height: u32, values: &[u8]) -> Result<(), ImageError> {
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        values,
    )
}
