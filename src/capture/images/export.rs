//! Export: a frame as `<stem>_color.png`, `_depth.png`, `_depth_view.png`, `_mask.png`, and
//! the quick-look preview JPEG.

use super::*;

/// The stem [`export_frame`] callers should use for frame `index`: `frame_000042`, zero-padded so
/// byte order is frame order on import.
pub fn frame_stem(index: u64) -> String {
    format!("frame_{index:06}")
}

/// Checks a frame's buffers against the description.
pub(super) fn check_frame(desc: &StreamDescription, frame: &Frame) -> Result<()> {
    let need = [
        ("depth", frame.depth.len(), desc.depth.pixels()),
        ("colour", frame.color.len(), desc.color.frame_bytes()),
    ];
    for (what, len, expected) in need {
        if len != expected {
            return Err(ImageIoError::BufferSize { what, len, expected });
        }
    }
    if let Some(m) = &frame.mask
        && m.len() != desc.color.pixels()
    {
        return Err(ImageIoError::BufferSize { what: "mask", len: m.len(), expected: desc.color.pixels() });
    }
    Ok(())
}

/// The frame's colour as tightly packed RGB8 (converting YUYV).
pub fn color_as_rgb(desc: &StreamDescription, frame: &Frame) -> Result<Vec<u8>> {
    match desc.color.format {
        PixelFormat::Rgb8 => Ok(frame.color.clone()),
        PixelFormat::Yuyv => {
            if !desc.color.width.is_multiple_of(2) {
                return Err(ImageIoError::BadArgument(format!("YUYV width {} is odd", desc.color.width)));
            }
            let mut rgb = vec![0u8; desc.color.pixels() * 3];
            yuyv_to_rgb(&frame.color, desc.color.width as usize, desc.color.height as usize, &mut rgb)
                .map_err(|e| ImageIoError::BadArgument(e.to_string()))?;
            Ok(rgb)
        }
        PixelFormat::Z16 => Err(ImageIoError::BadArgument("the colour stream is Z16".to_string())),
    }
}

/// Writes `<stem>_preview.jpg` into `dir`: colour, false-colour depth view and mask (brick
/// white, mortar black, ignore grey; all grey without a mask) side by side, each scaled down
/// by `shrink` (1 = full size), JPEG quality 85. For documentation and quick looks: the PNG
/// files of [`export_frame`] are the lossless record.
pub fn write_preview(
    desc: &StreamDescription,
    frame: &Frame,
    dir: &Path,
    stem: &str,
    view: ViewRange,
    shrink: u32,
) -> Result<PathBuf> {
    check_frame(desc, frame)?;
    if shrink == 0 || shrink > 16 {
        return Err(ImageIoError::BadArgument(format!("preview shrink {shrink} is not in 1..=16")));
    }
    let (cw, ch) = (desc.color.width, desc.color.height);
    let (dw, dh) = (desc.depth.width, desc.depth.height);
    let to_image = |w: u32, h: u32, rgb: Vec<u8>| {
        image::RgbImage::from_raw(w, h, rgb).ok_or(ImageIoError::BufferSize {
            what: "preview",
            len: 0,
            expected: (w * h * 3) as usize,
        })
    };
    let color = to_image(cw, ch, color_as_rgb(desc, frame)?)?;
    let depth = to_image(dw, dh, depth_view_rgb(&frame.depth, desc.depth_units_um, view))?;
    let mask_rgb: Vec<u8> = match &frame.mask {
        Some(m) => m
            .iter()
            .flat_map(|&v| {
                let g = match v {
                    MASK_BRICK => 255,
                    MASK_MORTAR => 0,
                    _ => 128,
                };
                [g, g, g]
            })
            .collect(),
        None => vec![128; desc.color.pixels() * 3],
    };
    let mask = to_image(cw, ch, mask_rgb)?;
    let (tw, th) = (cw.div_ceil(shrink), ch.div_ceil(shrink));
    let mut strip = image::RgbImage::new(3 * tw, th);
    for (k, img) in [color, depth, mask].into_iter().enumerate() {
        let small = image::imageops::resize(&img, tw, th, image::imageops::FilterType::Triangle);
        image::imageops::replace(&mut strip, &small, i64::from(k as u32 * tw), 0);
    }
    let path = dir.join(format!("{stem}_preview.jpg"));
    let file = File::create(&path).map_err(|source| ImageIoError::Io { path: path.clone(), source })?;
    let mut out = BufWriter::new(file);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85)
        .encode_image(&strip)
        .map_err(|source| ImageIoError::Image { path: path.clone(), source })?;
    Ok(path)
}

/// Writes `<stem>_color.png`, `<stem>_depth.png`, `<stem>_depth_view.png` (default
/// [`ViewRange`]) and, if the frame has a mask, `<stem>_mask.png` into `dir` (which must exist);
/// returns the paths written, in that order. See the module docs for the content of each.
pub fn export_frame(desc: &StreamDescription, frame: &Frame, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    export_frame_with_view(desc, frame, dir, stem, ViewRange::default())
}

/// [`export_frame`] with a chosen depth-view range.
pub fn export_frame_with_view(
    desc: &StreamDescription,
    frame: &Frame,
    dir: &Path,
    stem: &str,
    view: ViewRange,
) -> Result<Vec<PathBuf>> {
    check_frame(desc, frame)?;
    if stem.is_empty() || stem.contains(['/', '\\']) {
        return Err(ImageIoError::BadArgument(format!("stem {stem:?} must be a plain, non-empty file name")));
    }
    let (cw, ch) = (desc.color.width, desc.color.height);
    let (dw, dh) = (desc.depth.width, desc.depth.height);
    let mut written = Vec::with_capacity(4);

    let path = dir.join(format!("{stem}_color.png"));
    write_png(&path, &color_as_rgb(desc, frame)?, cw, ch, image::ExtendedColorType::Rgb8)?;
    written.push(path);

    let path = dir.join(format!("{stem}_depth.png"));
    write_png_u16(&path, &frame.depth, dw, dh)?;
    written.push(path);

    let path = dir.join(format!("{stem}_depth_view.png"));
    let view_rgb = depth_view_rgb(&frame.depth, desc.depth_units_um, view);
    write_png(&path, &view_rgb, dw, dh, image::ExtendedColorType::Rgb8)?;
    written.push(path);

    if let Some(mask) = &frame.mask {
        let mut grey = Vec::with_capacity(mask.len());
        for (i, &m) in mask.iter().enumerate() {
            grey.push(mask_to_png_value(m).ok_or_else(|| ImageIoError::MaskValue {
                source_name: format!("frame {} mask", frame.counter),
                x: (i % cw as usize) as u32,
                y: (i / cw as usize) as u32,
                value: m,
                allowed: "masks hold only 1 (brick), 0 (mortar) and 255 (ignore)",
            })?);
        }
        let path = dir.join(format!("{stem}_mask.png"));
        write_png(&path, &grey, cw, ch, image::ExtendedColorType::L8)?;
        written.push(path);
    }
    Ok(written)
}
