//! Single depth images (16-bit grey PNG or `uint16` `.npy`) and float `.npy` arrays (the
//! reference sets').

use super::*;

/// One depth frame: `width * height` Z16 values, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u16>,
}

/// An N-dimensional float32 array read from `.npy`, C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyF32 {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

pub(super) enum Kind {
    Png,
    Npy,
}

pub(super) fn kind_of(path: &Path) -> Result<Kind> {
    match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
        Some("png") => Ok(Kind::Png),
        Some("npy") => Ok(Kind::Npy),
        _ => Err(ImageIoError::UnsupportedExtension { path: path.to_path_buf() }),
    }
}

/// Opens a `.npy`, checks the element type is `type_char` of `size` bytes, not pickled, C order,
/// with at most `MAX_DIMENSION^2 * 16` elements; returns the file and its shape.
pub(super) fn open_npy(
    path: &Path,
    type_char: npyz::TypeChar,
    size: u64,
    expected: &'static str,
) -> Result<(npyz::NpyFile<BufReader<File>>, Vec<usize>)> {
    let npy_err = |reason: String| ImageIoError::Npy { path: path.to_path_buf(), reason };
    let f = File::open(path).map_err(|source| ImageIoError::Io { path: path.to_path_buf(), source })?;
    let npy =
        npyz::NpyFile::new(BufReader::new(f)).map_err(|e| npy_err(format!("not a readable .npy: {e}")))?;
    match npy.dtype() {
        npyz::DType::Plain(ts) if ts.type_char() == type_char && ts.size_field() == size => {}
        other => {
            return Err(ImageIoError::WrongFormat {
                path: path.to_path_buf(),
                found: format!("dtype {}", other.descr()),
                expected,
            });
        }
    }
    if npy.order() != npyz::Order::C {
        return Err(npy_err("the array is in Fortran order; save it C-contiguous".to_string()));
    }
    let limit = (MAX_DIMENSION as u64).pow(2) * 16;
    let mut total: u64 = 1;
    for &d in npy.shape() {
        total = total.saturating_mul(d);
    }
    if total > limit {
        return Err(npy_err(format!("shape {:?} holds more than {limit} elements", npy.shape())));
    }
    let shape = npy.shape().iter().map(|&d| d as usize).collect();
    Ok((npy, shape))
}

/// Reads a depth image: a 16-bit grey PNG, or a `.npy` of `uint16` (either byte order) with
/// shape `(height, width)` in C order. The extension decides (`.png` / `.npy`).
pub fn read_depth_image(path: &Path) -> Result<DepthImage> {
    match kind_of(path)? {
        Kind::Png => {
            let (width, height, data) = read_png_u16(path)?;
            Ok(DepthImage { width, height, data })
        }
        Kind::Npy => {
            let (npy, shape) = open_npy(path, npyz::TypeChar::Uint, 2, "uint16 depth")?;
            let [h, w] = shape[..] else {
                return Err(ImageIoError::Npy {
                    path: path.to_path_buf(),
                    reason: format!("shape {shape:?}: a depth image is 2-D (height, width)"),
                });
            };
            if w == 0 || h == 0 || w > MAX_DIMENSION as usize || h > MAX_DIMENSION as usize {
                return Err(ImageIoError::Npy {
                    path: path.to_path_buf(),
                    reason: format!("shape {shape:?}: each side must be 1..={MAX_DIMENSION}"),
                });
            }
            let data: Vec<u16> = npy
                .into_vec()
                .map_err(|e| ImageIoError::Npy { path: path.to_path_buf(), reason: format!("data: {e}") })?;
            Ok(DepthImage { width: w as u32, height: h as u32, data })
        }
    }
}

/// Writes a depth image as a 16-bit grey PNG or a little-endian `uint16` `.npy` of shape
/// `(height, width)`, by extension.
pub fn write_depth_image(path: &Path, img: &DepthImage) -> Result<()> {
    let expected = img.width as usize * img.height as usize;
    if img.data.len() != expected || img.width == 0 || img.height == 0 {
        return Err(ImageIoError::BufferSize { what: "depth image", len: img.data.len(), expected });
    }
    match kind_of(path)? {
        Kind::Png => write_png_u16(path, &img.data, img.width, img.height),
        Kind::Npy => {
            use npyz::WriterBuilder;
            let io = |source| ImageIoError::Io { path: path.to_path_buf(), source };
            let dtype = npyz::DType::Plain("<u2".parse().map_err(|e| ImageIoError::Npy {
                path: path.to_path_buf(),
                reason: format!("dtype: {e}"),
            })?);
            let mut w = npyz::WriteOptions::new()
                .dtype(dtype)
                .shape(&[img.height as u64, img.width as u64])
                .writer(create(path)?)
                .begin_nd()
                .map_err(io)?;
            w.extend(img.data.iter().copied()).map_err(io)?;
            w.finish().map_err(io)
        }
    }
}

/// Reads a `float32` `.npy` (either byte order, C order, any shape), e.g. librealsense's
/// DISPARITY32 reference outputs.
pub fn read_npy_f32(path: &Path) -> Result<NpyF32> {
    if !matches!(kind_of(path)?, Kind::Npy) {
        return Err(ImageIoError::UnsupportedExtension { path: path.to_path_buf() });
    }
    let (npy, shape) = open_npy(path, npyz::TypeChar::Float, 4, "float32")?;
    let data: Vec<f32> = npy
        .into_vec()
        .map_err(|e| ImageIoError::Npy { path: path.to_path_buf(), reason: format!("data: {e}") })?;
    Ok(NpyF32 { shape, data })
}
