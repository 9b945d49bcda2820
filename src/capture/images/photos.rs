//! Photos: plain PNG/JPG pictures with an optional mask and depth beside them (train, eval and
//! segment), and the mask PNG convention's reader and writers.

use super::*;

/// Suffix of a photo's mask file: `wall.jpg` is labelled by `wall.mask.png`.
pub const PHOTO_MASK_SUFFIX: &str = ".mask.png";
/// Suffix of a photo's optional depth file: `wall.depth.png`, 16-bit Z16 aligned to the photo.
pub const PHOTO_DEPTH_SUFFIX: &str = ".depth.png";

/// One photo of a folder and the files that go with it (same stem).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PhotoFiles {
    /// The file name without its extension, e.g. `wall-03`.
    pub stem: String,
    pub photo: PathBuf,
    pub mask: Option<PathBuf>,
    pub depth: Option<PathBuf>,
}

pub(super) fn is_photo_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    !lower.ends_with(PHOTO_MASK_SUFFIX)
        && !lower.ends_with(PHOTO_DEPTH_SUFFIX)
        && [".png", ".jpg", ".jpeg"].iter().any(|e| lower.ends_with(e))
}

/// Whether `path` names a photo (`.png`, `.jpg`, `.jpeg`, any case, not a mask or depth file).
pub fn is_photo(path: &Path) -> bool {
    path.file_name().and_then(|n| n.to_str()).is_some_and(is_photo_name)
}

/// The photos of a folder in file-name order, each with its `<stem>.mask.png` and
/// `<stem>.depth.png` when present. Two photos of one stem (`a.png` and `a.jpg`) and a mask or
/// depth file without its photo are errors; other files are ignored.
pub fn list_photos(dir: &Path) -> Result<Vec<PhotoFiles>> {
    let names = file_names(dir)?;
    let mut photos: BTreeMap<String, PhotoFiles> = BTreeMap::new();
    for n in names.iter().filter(|n| is_photo_name(n)) {
        let stem = n.rsplit_once('.').map_or(n.as_str(), |(s, _)| s).to_string();
        if let Some(p) = photos.get(&stem) {
            return Err(ImageIoError::DuplicateFile {
                dir: dir.to_path_buf(),
                stem,
                first: p.photo.file_name().unwrap_or_default().to_string_lossy().into_owned(),
                second: n.clone(),
            });
        }
        photos.insert(stem.clone(), PhotoFiles { stem, photo: dir.join(n), mask: None, depth: None });
    }
    for n in &names {
        for (suffix, what) in
            [(PHOTO_MASK_SUFFIX, "photo for its mask"), (PHOTO_DEPTH_SUFFIX, "photo for its depth")]
        {
            let Some(stem) = n.strip_suffix(suffix) else { continue };
            let p = photos.get_mut(stem).ok_or_else(|| ImageIoError::MissingFile {
                dir: dir.to_path_buf(),
                stem: stem.to_string(),
                what,
            })?;
            if suffix == PHOTO_MASK_SUFFIX {
                p.mask = Some(dir.join(n));
            } else {
                p.depth = Some(dir.join(n));
            }
        }
    }
    Ok(photos.into_values().collect())
}

/// Reads a photo as RGB8 (PNG or JPEG, RGB or RGBA): (width, height, pixels).
pub fn read_photo(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    read_rgb(path)
}

pub(super) fn check_size(
    path: &Path,
    what: &'static str,
    (w, h): (u32, u32),
    (ew, eh): (u32, u32),
) -> Result<()> {
    if (w, h) != (ew, eh) {
        return Err(ImageIoError::SizeMismatch {
            path: path.to_path_buf(),
            what,
            width: w,
            height: h,
            expected_width: ew,
            expected_height: eh,
        });
    }
    Ok(())
}

/// Reads a photo's mask, which must be `width` x `height` 8-bit grey, into brickseg's values
/// (1 brick, 0 mortar, 255 ignore), in either form [`read_mask_png`] accepts.
pub fn read_photo_mask(path: &Path, width: u32, height: u32) -> Result<Vec<u8>> {
    let img = decode(path)?;
    check_size(path, "mask of the photo", (img.width(), img.height()), (width, height))?;
    mask_values(path, img)
}

/// Reads a mask PNG (8-bit grey) into brickseg's values (1 brick, 0 mortar, 255 ignore):
/// `(width, height, mask)`. The one mask-PNG convention of brickseg, in two forms told apart by
/// whether any pixel is 1: with a 1 anywhere the file holds brickseg's own values (0 mortar, 1
/// brick, 255 ignore, the form of a mask written as raw bytes); otherwise it is the viewable
/// form of [`png_value_to_mask`] (0 mortar, 255 brick, 128 ignore; [`write_mask_png`]). Any
/// other value is an error naming the pixel.
pub fn read_mask_png(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    Ok((w, h, mask_values(path, img)?))
}

pub(super) fn mask_values(path: &Path, img: DynamicImage) -> Result<Vec<u8>> {
    let width = img.width();
    let DynamicImage::ImageLuma8(buf) = img else {
        return Err(ImageIoError::WrongFormat {
            path: path.to_path_buf(),
            found: color_name(img.color()),
            expected: "8-bit grey mask (0 mortar, 1 or 255 brick)",
        });
    };
    let mut raw = buf.into_raw();
    let native = raw.contains(&MASK_BRICK);
    for (i, g) in raw.iter_mut().enumerate() {
        let v = if native {
            matches!(*g, MASK_BRICK | MASK_MORTAR | MASK_IGNORE).then_some(*g)
        } else {
            png_value_to_mask(*g)
        };
        *g = v.ok_or_else(|| ImageIoError::MaskValue {
            source_name: path.display().to_string(),
            x: (i % width as usize) as u32,
            y: (i / width as usize) as u32,
            value: *g,
            allowed: if native {
                "a mask with 1s holds only 0 (mortar), 1 (brick) and 255 (ignore)"
            } else {
                "a mask without 1s holds only 0 (mortar), 255 (brick) and 128 (ignore)"
            },
        })?;
    }
    Ok(raw)
}

/// Reads a photo's depth: a 16-bit grey PNG of raw Z16 values aligned to the photo.
pub fn read_photo_depth(path: &Path, width: u32, height: u32) -> Result<Vec<u16>> {
    let (w, h, d) = read_png_u16(path)?;
    check_size(path, "depth of the photo", (w, h), (width, height))?;
    Ok(d)
}

pub(super) fn check_len(what: &'static str, len: usize, expected: usize) -> Result<()> {
    if len != expected {
        return Err(ImageIoError::BufferSize { what, len, expected });
    }
    Ok(())
}

/// Writes a mask (1 brick, 0 mortar, 255 ignore) as the viewable grey PNG of
/// [`mask_to_png_value`]: brick 255, mortar 0, ignore 128.
pub fn write_mask_png(path: &Path, mask: &[u8], width: u32, height: u32) -> Result<()> {
    check_len("mask", mask.len(), width as usize * height as usize)?;
    let mut grey = Vec::with_capacity(mask.len());
    for (i, &m) in mask.iter().enumerate() {
        grey.push(mask_to_png_value(m).ok_or_else(|| ImageIoError::MaskValue {
            source_name: path.display().to_string(),
            x: (i % width as usize) as u32,
            y: (i / width as usize) as u32,
            value: m,
            allowed: "masks hold only 1 (brick), 0 (mortar) and 255 (ignore)",
        })?);
    }
    write_png(path, &grey, width, height, image::ExtendedColorType::L8)
}

/// Writes an 8-bit grey PNG (e.g. a confidence map).
pub fn write_grey_png(path: &Path, grey: &[u8], width: u32, height: u32) -> Result<()> {
    check_len("grey image", grey.len(), width as usize * height as usize)?;
    write_png(path, grey, width, height, image::ExtendedColorType::L8)
}

/// Writes an RGB8 PNG.
pub fn write_rgb_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<()> {
    check_len("RGB image", rgb.len(), width as usize * height as usize * 3)?;
    write_png(path, rgb, width, height, image::ExtendedColorType::Rgb8)
}
