//! The labelling page's data: a photo folder whose masks a person draws (`brickseg label`).
//!
//! A [`LabelFolder`] is a photo folder in the format `train --images` and `eval --images` read
//! (`NAME.png` beside `NAME.mask.png`, [`crate::capture::images`]); a capture's frames are
//! exported into one first. What the page sends and receives is a mask in the file's viewable
//! values, one byte a pixel: 255 brick, 0 mortar, 128 ignore (unlabelled pixels are ignore, and
//! training leaves them out).
//!
//! Saving never loses a saved label:
//! - each load hands out a **version** of the mask file (a CRC-32 of its bytes, or `none`), and a
//!   save names the version it started from; when the file changed since (another tab, another
//!   labeller), the save is refused with [`LabelError::Conflict`] and the file is left alone;
//! - a mask is written to a hidden file beside it, then renamed over it, so a write that fails
//!   (disk full, a folder in the way) leaves the old file whole;
//! - a mask file that cannot be read as this photo's mask (wrong size, not a mask) is moved aside
//!   to `NAME.mask.png.rejected` before the new one is written, never overwritten.
//!
//! [`server`] serves the page ([`PAGE`]) and this data over HTTP on the loopback interface.

pub mod export;
pub mod predict;
pub mod proposal;
pub mod server;

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::capture::images::{
    ImageIoError, PHOTO_MASK_SUFFIX, list_photos, read_photo, read_photo_mask, write_mask_png,
};
use crate::pixel::{mask_to_png_value, png_value_to_mask};

/// The page: one self-contained HTML file (style and script inline, nothing fetched from
/// elsewhere).
pub const PAGE: &str = include_str!("page.html");

/// Suffix a mask file that could not be read is moved aside to before a save replaces it.
pub const REJECTED_SUFFIX: &str = ".rejected";

/// Errors of the label folder, each naming the frame or file.
#[derive(Debug, Error)]
pub enum LabelError {
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error(transparent)]
    Segment(#[from] crate::segment::SegmentError),
    #[error("{path}: {source}")]
    Capture {
        path: PathBuf,
        #[source]
        source: crate::capture::CaptureError,
    },
    #[error("frames to label: {0}")]
    Selection(String),
    #[error("{path}: preprocessing: {message}")]
    Preprocess { path: PathBuf, message: String },
    #[error("{dir} holds no photos (.png, .jpg, .jpeg) to label")]
    Empty { dir: PathBuf },
    #[error("no frame {index}: the folder has {len}")]
    NoFrame { index: usize, len: usize },
    #[error("{name}: the mask sent has {got} bytes, the photo needs {expected} ({width}x{height})")]
    WrongLength { name: String, got: usize, expected: usize, width: u32, height: u32 },
    #[error(
        "{name}: the mask sent has value {value} at ({x}, {y}); a label is 255 (brick), 0 (mortar) \
         or 128 (ignore)"
    )]
    BadValue { name: String, x: u32, y: u32, value: u8 },
    #[error(
        "{name}: {path} changed since this page loaded it (saved from another tab or labeller?): \
         not saved; reload the frame to see the saved labels"
    )]
    Conflict { name: String, path: PathBuf },
    #[error("{name}: cannot save {path}: {source}; the saved labels are unchanged")]
    Write {
        name: String,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{name}: cannot read {path}: {source}")]
    Read {
        name: String,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T> = std::result::Result<T, LabelError>;

/// One photo of the folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelFrame {
    /// The file stem, e.g. `frame-000030` or `wall-03`.
    pub name: String,
    pub photo: PathBuf,
    /// Where its mask is (or will be) saved: `<stem>.mask.png`.
    pub mask: PathBuf,
    pub width: u32,
    pub height: u32,
}

/// A frame's saved labels as the page gets them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Saved {
    /// No mask file yet.
    None,
    /// The mask in viewable values (255 brick, 0 mortar, 128 ignore).
    Mask(Vec<u8>),
    /// A file is there but is not this photo's mask: why, in words. The page starts empty, and a
    /// save moves the file aside.
    Unreadable(String),
}

/// The version of a frame's mask file: `none`, or the CRC-32 and length of its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Version(pub String);

impl Version {
    pub fn none() -> Version {
        Version("none".to_string())
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A photo folder being labelled.
#[derive(Debug, Clone)]
pub struct LabelFolder {
    pub dir: PathBuf,
    pub frames: Vec<LabelFrame>,
}

impl LabelFolder {
    /// The photos of `dir` in file-name order, with their sizes.
    pub fn open(dir: &Path) -> Result<LabelFolder> {
        let photos = list_photos(dir)?;
        if photos.is_empty() {
            return Err(LabelError::Empty { dir: dir.to_path_buf() });
        }
        let mut frames = Vec::with_capacity(photos.len());
        for p in photos {
            let (width, height, _) = read_photo(&p.photo)?;
            let mask = dir.join(format!("{}{PHOTO_MASK_SUFFIX}", p.stem));
            frames.push(LabelFrame { name: p.stem, photo: p.photo, mask, width, height });
        }
        Ok(LabelFolder { dir: dir.to_path_buf(), frames })
    }

    pub fn frame(&self, index: usize) -> Result<&LabelFrame> {
        self.frames.get(index).ok_or(LabelError::NoFrame { index, len: self.frames.len() })
    }

    /// The frame's mask file as it is now, and its version.
    pub fn load(&self, index: usize) -> Result<(Saved, Version)> {
        let f = self.frame(index)?;
        let Some(version) = file_version(f)? else {
            return Ok((Saved::None, Version::none()));
        };
        let saved = match read_photo_mask(&f.mask, f.width, f.height) {
            Ok(mask) => Saved::Mask(
                mask.iter().map(|&m| mask_to_png_value(m).expect("read masks hold label values")).collect(),
            ),
            Err(err) => Saved::Unreadable(err.to_string()),
        };
        Ok((saved, version))
    }

    /// Saves `labels` (viewable values, one byte a pixel) as the frame's mask, if the file is
    /// still at version `base`; returns the new version and, when an unreadable file was moved
    /// aside, where to.
    pub fn save(&self, index: usize, labels: &[u8], base: &Version) -> Result<(Version, Option<PathBuf>)> {
        let f = self.frame(index)?;
        let expected = f.width as usize * f.height as usize;
        if labels.len() != expected {
            return Err(LabelError::WrongLength {
                name: f.name.clone(),
                got: labels.len(),
                expected,
                width: f.width,
                height: f.height,
            });
        }
        let mut mask = Vec::with_capacity(expected);
        for (i, &v) in labels.iter().enumerate() {
            mask.push(png_value_to_mask(v).ok_or(LabelError::BadValue {
                name: f.name.clone(),
                x: (i % f.width as usize) as u32,
                y: (i / f.width as usize) as u32,
                value: v,
            })?);
        }
        let current = file_version(f)?.unwrap_or_else(Version::none);
        if &current != base {
            return Err(LabelError::Conflict { name: f.name.clone(), path: f.mask.clone() });
        }
        let tmp = self.dir.join(format!(".{}{PHOTO_MASK_SUFFIX}.saving", f.name));
        let write_err =
            |source: std::io::Error| LabelError::Write { name: f.name.clone(), path: f.mask.clone(), source };
        if let Err(err) = write_mask_png(&tmp, &mask, f.width, f.height) {
            let _ = std::fs::remove_file(&tmp);
            return Err(match err {
                ImageIoError::Io { source, .. } => write_err(source),
                other => LabelError::Image(other),
            });
        }
        let mut moved = None;
        if current != Version::none()
            && read_photo_mask(&f.mask, f.width, f.height).is_err()
            && f.mask.is_file()
        {
            let aside = PathBuf::from(format!("{}{REJECTED_SUFFIX}", f.mask.display()));
            if let Err(source) = std::fs::rename(&f.mask, &aside) {
                let _ = std::fs::remove_file(&tmp);
                return Err(write_err(source));
            }
            moved = Some(aside);
        }
        if let Err(source) = std::fs::rename(&tmp, &f.mask) {
            let _ = std::fs::remove_file(&tmp);
            return Err(write_err(source));
        }
        let version = file_version(f)?.unwrap_or_else(Version::none);
        Ok((version, moved))
    }
}

/// The version of the frame's mask file, `None` when there is none.
fn file_version(f: &LabelFrame) -> Result<Option<Version>> {
    match std::fs::read(&f.mask) {
        Ok(bytes) => Ok(Some(Version(format!("{:08x}-{}", crc32fast::hash(&bytes), bytes.len())))),
        Err(err) if err.kind() == std::io::ErrorKind::NotFound => Ok(None),
        // A folder in the mask's place: a version of its own, so the page shows why and a save
        // fails naming it.
        Err(_) if f.mask.is_dir() => Ok(Some(Version("directory".to_string()))),
        Err(source) => Err(LabelError::Read { name: f.name.clone(), path: f.mask.clone(), source }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::images::write_rgb_png;

    fn folder(n: usize, w: u32, h: u32) -> (tempfile::TempDir, LabelFolder) {
        let dir = tempfile::tempdir().unwrap();
        for i in 0..n {
            write_rgb_png(&dir.path().join(format!("p{i}.png")), &vec![90u8; (w * h * 3) as usize], w, h)
                .unwrap();
        }
        let f = LabelFolder::open(dir.path()).unwrap();
        (dir, f)
    }

    #[test]
    fn a_save_reads_back_and_a_stale_version_is_refused() {
        let (_d, f) = folder(2, 6, 4);
        assert_eq!(f.frames.len(), 2);
        let (saved, v0) = f.load(0).unwrap();
        assert_eq!((saved, &v0), (Saved::None, &Version::none()));
        let mut labels = vec![128u8; 24];
        labels[0] = 0;
        labels[5] = 255;
        let (v1, moved) = f.save(0, &labels, &v0).unwrap();
        assert_eq!(moved, None);
        assert_ne!(v1, v0);
        assert_eq!(f.load(0).unwrap(), (Saved::Mask(labels.clone()), v1.clone()));
        // A second tab that loaded before the first save is refused, and the file kept.
        let err = f.save(0, &[0u8; 24], &v0).unwrap_err();
        assert!(matches!(err, LabelError::Conflict { .. }), "{err}");
        assert!(err.to_string().contains("another tab"), "{err}");
        assert_eq!(f.load(0).unwrap().0, Saved::Mask(labels));
        // Other frames are untouched.
        assert_eq!(f.load(1).unwrap().0, Saved::None);
    }

    #[test]
    fn bad_masks_are_named_and_nothing_is_written() {
        let (_d, f) = folder(1, 6, 4);
        let err = f.save(0, &[128u8; 23], &Version::none()).unwrap_err();
        assert!(err.to_string().contains("23 bytes") && err.to_string().contains("6x4"), "{err}");
        let mut labels = vec![128u8; 24];
        labels[7] = 77;
        let err = f.save(0, &labels, &Version::none()).unwrap_err();
        assert!(err.to_string().contains("value 77 at (1, 1)"), "{err}");
        assert!(!f.frames[0].mask.exists());
        assert!(matches!(
            f.save(3, &labels, &Version::none()),
            Err(LabelError::NoFrame { index: 3, len: 1 })
        ));
    }

    #[test]
    fn a_mask_of_the_wrong_size_is_reported_and_moved_aside_on_save() {
        let (d, f) = folder(1, 6, 4);
        write_mask_png(&f.frames[0].mask, &[0u8; 9], 3, 3).unwrap();
        let (saved, v) = f.load(0).unwrap();
        let Saved::Unreadable(why) = saved else { panic!("{saved:?}") };
        assert!(why.contains("3x3") || why.contains("3 x 3") || why.contains('3'), "{why}");
        let (_, moved) = f.save(0, &[255u8; 24], &v).unwrap();
        let aside = d.path().join("p0.mask.png.rejected");
        assert_eq!(moved.as_deref(), Some(aside.as_path()));
        assert!(aside.is_file());
        assert_eq!(f.load(0).unwrap().0, Saved::Mask(vec![255u8; 24]));
    }

    #[test]
    fn a_write_that_fails_leaves_the_saved_file_and_no_temporary() {
        let (d, f) = folder(1, 6, 4);
        let (v1, _) = f.save(0, &[0u8; 24], &Version::none()).unwrap();
        // A folder where the temporary file goes: the write fails.
        let tmp = d.path().join(".p0.mask.png.saving");
        std::fs::create_dir(&tmp).unwrap();
        let err = f.save(0, &[255u8; 24], &v1).unwrap_err();
        assert!(err.to_string().contains("cannot save") && err.to_string().contains("unchanged"), "{err}");
        assert_eq!(f.load(0).unwrap(), (Saved::Mask(vec![0u8; 24]), v1));
        std::fs::remove_dir(&tmp).unwrap();
        // A folder in the mask's place: named, not replaced.
        let (_d2, g) = folder(1, 6, 4);
        std::fs::create_dir(&g.frames[0].mask).unwrap();
        let (saved, v) = g.load(0).unwrap();
        assert!(matches!(saved, Saved::Unreadable(_)), "{saved:?}");
        let err = g.save(0, &[0u8; 24], &v).unwrap_err();
        assert!(matches!(err, LabelError::Write { .. }), "{err}");
        assert!(g.frames[0].mask.is_dir());
        assert!(!_d2.path().join(".p0.mask.png.saving").exists());
    }
}
