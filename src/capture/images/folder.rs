//! Image folders: the folder description (`description.toml`) and importing a folder of
//! exported frames back into frames.

use super::*;

/// The TOML description of an image folder. Unknown keys are errors.
///
/// ```toml
/// fps = 30                  # nominal frame rate (1..=1000); sets the frames' timestamps
/// depth_units_um = 100.0    # micrometres per Z16 step
/// baseline_mm = 50.0        # stereo baseline
///
/// [depth_intrinsics]        # also [color_intrinsics]; width/height are the image sizes
/// width = 848
/// height = 480
/// fx = 424.2
/// fy = 424.2
/// ppx = 422.8
/// ppy = 234.5
/// model = "brown_conrady"   # optional: none (default) | brown_conrady |
///                           #   modified_brown_conrady | inverse_brown_conrady
/// coeffs = [0.0, 0.0, 0.0, 0.0, 0.0]   # optional, k1 k2 p1 p2 k3, default zeros
///
/// [depth_to_color]          # p_colour = R p_depth + t
/// rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]   # row-major 3x3
/// translation = [0.015, 0.0, 0.0]                             # metres
///
/// [device]                  # optional; defaults "unknown", "", "", "unknown"
/// model = "Intel RealSense D435"
/// serial = "728612070259"
/// firmware = "05.09.14.00"
/// usb_speed = "super"       # unknown | high | super | super_plus
///
/// [settings]                # optional; defaults "unknown", 0, 65536, 0, none
/// preset = "High Accuracy"
/// depth_clamp_min = 0
/// depth_clamp_max = 65536
/// disparity_shift = 86
/// laser_power_mw = 150.0
///
/// [provenance]              # optional free-form string pairs
/// generator = "..."
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FolderDescription {
    pub fps: u32,
    pub depth_units_um: f64,
    pub baseline_mm: f64,
    pub depth_intrinsics: TomlIntrinsics,
    pub color_intrinsics: TomlIntrinsics,
    pub depth_to_color: TomlExtrinsics,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<TomlDevice>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<TomlSettings>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub provenance: BTreeMap<String, String>,
}

/// `[depth_intrinsics]` / `[color_intrinsics]` of [`FolderDescription`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlIntrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub ppx: f64,
    pub ppy: f64,
    #[serde(default = "no_distortion")]
    pub model: DistortionModel,
    #[serde(default)]
    pub coeffs: [f64; 5],
}

pub(super) fn no_distortion() -> DistortionModel {
    DistortionModel::None
}

/// `[depth_to_color]` of [`FolderDescription`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlExtrinsics {
    /// Row-major 3x3.
    pub rotation: [f64; 9],
    /// Metres.
    pub translation: [f64; 3],
}

/// `[device]` of [`FolderDescription`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlDevice {
    #[serde(default = "unknown")]
    pub model: String,
    #[serde(default)]
    pub serial: String,
    #[serde(default)]
    pub firmware: String,
    #[serde(default = "unknown_speed")]
    pub usb_speed: UsbSpeed,
}

pub(super) fn unknown() -> String {
    "unknown".to_string()
}

pub(super) fn unknown_speed() -> UsbSpeed {
    UsbSpeed::Unknown
}

/// `[settings]` of [`FolderDescription`]; defaults are the D435's depth-table defaults
/// (d435-protocol.md section 5.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlSettings {
    #[serde(default = "unknown")]
    pub preset: String,
    #[serde(default)]
    pub depth_clamp_min: i32,
    #[serde(default = "default_clamp_max")]
    pub depth_clamp_max: i32,
    #[serde(default)]
    pub disparity_shift: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub laser_power_mw: Option<f64>,
}

pub(super) fn default_clamp_max() -> i32 {
    65536
}

/// f32 -> f64 through the shortest decimal that names the f32, so the TOML reads `0.1`, not
/// `0.10000000149011612`; converting back with `as f32` gives the same f32.
pub(super) fn f32_for_toml(v: f32) -> f64 {
    v.to_string().parse::<f64>().unwrap_or(v as f64)
}

impl TomlIntrinsics {
    fn from_intrinsics(i: &Intrinsics) -> Self {
        TomlIntrinsics {
            width: i.width,
            height: i.height,
            fx: f32_for_toml(i.fx),
            fy: f32_for_toml(i.fy),
            ppx: f32_for_toml(i.ppx),
            ppy: f32_for_toml(i.ppy),
            model: i.model,
            coeffs: i.coeffs.map(f32_for_toml),
        }
    }

    fn to_intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx as f32,
            fy: self.fy as f32,
            ppx: self.ppx as f32,
            ppy: self.ppy as f32,
            model: self.model,
            coeffs: self.coeffs.map(|c| c as f32),
        }
    }
}

impl FolderDescription {
    /// The TOML form of a stream description (colour is described as RGB8, the form exported).
    pub fn from_description(desc: &StreamDescription) -> Self {
        let s = &desc.settings;
        FolderDescription {
            fps: desc.depth.fps,
            depth_units_um: f32_for_toml(desc.depth_units_um),
            baseline_mm: f32_for_toml(desc.baseline_mm),
            depth_intrinsics: TomlIntrinsics::from_intrinsics(&desc.depth_intrinsics),
            color_intrinsics: TomlIntrinsics::from_intrinsics(&desc.color_intrinsics),
            depth_to_color: TomlExtrinsics {
                rotation: desc.depth_to_color.rotation.map(f32_for_toml),
                translation: desc.depth_to_color.translation.map(f32_for_toml),
            },
            device: Some(TomlDevice {
                model: desc.device.model.clone(),
                serial: desc.device.serial.clone(),
                firmware: desc.device.firmware.clone(),
                usb_speed: desc.device.usb_speed,
            }),
            settings: Some(TomlSettings {
                preset: s.preset.clone(),
                depth_clamp_min: s.depth_table.depth_clamp_min,
                depth_clamp_max: s.depth_table.depth_clamp_max,
                disparity_shift: s.depth_table.disparity_shift,
                laser_power_mw: s.laser_power_mw.map(f32_for_toml),
            }),
            provenance: desc.provenance.iter().cloned().collect(),
        }
    }

    /// The stream description: both streams at `fps`, depth Z16, colour RGB8. Checked with
    /// [`StreamDescription::validate`] plus `1..=1000` fps and a whole-micrometre-representable
    /// depth unit for the depth table.
    pub fn to_description(&self) -> std::result::Result<StreamDescription, String> {
        if !(1..=1000).contains(&self.fps) {
            return Err(format!("fps = {} is outside 1..=1000", self.fps));
        }
        if !(self.depth_units_um.is_finite() && self.depth_units_um > 0.0 && self.depth_units_um <= 1e6) {
            return Err(format!("depth_units_um = {} is outside (0, 1e6]", self.depth_units_um));
        }
        if !(self.baseline_mm.is_finite() && self.baseline_mm > 0.0) {
            return Err(format!("baseline_mm = {} is not positive", self.baseline_mm));
        }
        let d = self.depth_intrinsics.to_intrinsics();
        let c = self.color_intrinsics.to_intrinsics();
        let dev = self.device.clone().unwrap_or(TomlDevice {
            model: unknown(),
            serial: String::new(),
            firmware: String::new(),
            usb_speed: UsbSpeed::Unknown,
        });
        let set = self.settings.clone().unwrap_or(TomlSettings {
            preset: unknown(),
            depth_clamp_min: 0,
            depth_clamp_max: default_clamp_max(),
            disparity_shift: 0,
            laser_power_mw: None,
        });
        let desc = StreamDescription {
            device: DeviceInfo {
                model: dev.model,
                serial: dev.serial,
                firmware: dev.firmware,
                usb_speed: dev.usb_speed,
            },
            depth: StreamInfo { width: d.width, height: d.height, format: PixelFormat::Z16, fps: self.fps },
            color: StreamInfo { width: c.width, height: c.height, format: PixelFormat::Rgb8, fps: self.fps },
            depth_units_um: self.depth_units_um as f32,
            depth_intrinsics: d,
            color_intrinsics: c,
            depth_to_color: Extrinsics {
                rotation: self.depth_to_color.rotation.map(|v| v as f32),
                translation: self.depth_to_color.translation.map(|v| v as f32),
            },
            baseline_mm: self.baseline_mm as f32,
            settings: CameraSettings {
                preset: set.preset,
                depth_table: DepthTable {
                    depth_units_um: self.depth_units_um.round().max(1.0) as u32,
                    depth_clamp_min: set.depth_clamp_min,
                    depth_clamp_max: set.depth_clamp_max,
                    disparity_shift: set.disparity_shift,
                },
                laser_power_mw: set.laser_power_mw.map(|v| v as f32),
            },
            provenance: self.provenance.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
        };
        desc.validate()?;
        Ok(desc)
    }
}

/// Parses a folder description from TOML text (`path` only names the source in errors).
pub fn parse_folder_description(text: &str, path: &Path) -> Result<StreamDescription> {
    let raw: FolderDescription =
        toml::from_str(text).map_err(|source| ImageIoError::Toml { path: path.to_path_buf(), source })?;
    raw.to_description().map_err(|reason| ImageIoError::Description { path: path.to_path_buf(), reason })
}

/// Writes `dir/capture.toml` describing `desc` in the [`FolderDescription`] schema; returns its
/// path. With [`export_frame`] this makes a folder that [`import_folder`] reads back.
pub fn write_folder_description(desc: &StreamDescription, dir: &Path) -> Result<PathBuf> {
    let text = toml::to_string(&FolderDescription::from_description(desc))?;
    let path = dir.join(DESCRIPTION_FILE);
    std::fs::write(&path, text).map_err(|source| ImageIoError::Io { path: path.clone(), source })?;
    Ok(path)
}

/// The description file [`import_folder`] looks for first.
pub const DESCRIPTION_FILE: &str = "capture.toml";

#[derive(Default)]
pub(super) struct StemFiles {
    color: Option<PathBuf>,
    depth: Option<PathBuf>,
    mask: Option<PathBuf>,
}

pub(super) fn find_description(dir: &Path, names: &[String]) -> Result<PathBuf> {
    if names.iter().any(|n| n == DESCRIPTION_FILE) {
        return Ok(dir.join(DESCRIPTION_FILE));
    }
    let tomls: Vec<&String> = names.iter().filter(|n| n.ends_with(".toml")).collect();
    match tomls.as_slice() {
        [one] => Ok(dir.join(one)),
        [] => Err(ImageIoError::NoDescription {
            dir: dir.to_path_buf(),
            reason: format!("no {DESCRIPTION_FILE} (or other single .toml) describing the frames"),
        }),
        many => Err(ImageIoError::NoDescription {
            dir: dir.to_path_buf(),
            reason: format!(
                "no {DESCRIPTION_FILE}, and {} .toml files to choose from: {}",
                many.len(),
                many.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
            ),
        }),
    }
}

/// The names of the plain files of `dir` (UTF-8 names only), sorted.
pub(super) fn file_names(dir: &Path) -> Result<Vec<String>> {
    let io = |source| ImageIoError::Io { path: dir.to_path_buf(), source };
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let kind = entry.file_type().map_err(io)?;
        // A symbolic link counts as what it points at (people link a dataset's photos into a
        // folder); a link that points nowhere is an error naming it, not a file that vanished.
        let is_file = if kind.is_symlink() {
            let path = entry.path();
            std::fs::metadata(&path).map_err(|source| ImageIoError::Io { path, source })?.is_file()
        } else {
            kind.is_file()
        };
        if is_file && let Some(n) = entry.file_name().to_str() {
            names.push(n.to_string());
        }
    }
    names.sort();
    Ok(names)
}

/// Reads a folder of frames (naming rule and TOML schema in the module docs and
/// [`FolderDescription`]) into a description and frames in stem order. Each image must have its
/// stream's size from the TOML; depth must be a 16-bit grey PNG; colour 8-bit RGB/RGBA PNG or
/// JPEG; masks 8-bit grey with only 0/128/255.
pub fn import_folder(dir: &Path) -> Result<(StreamDescription, Vec<Frame>)> {
    let names = file_names(dir)?;
    let toml_path = find_description(dir, &names)?;
    let text = std::fs::read_to_string(&toml_path)
        .map_err(|source| ImageIoError::Io { path: toml_path.clone(), source })?;
    let mut desc = parse_folder_description(&text, &toml_path)?;

    let mut stems: BTreeMap<String, StemFiles> = BTreeMap::new();
    for n in &names {
        let lower = n.to_ascii_lowercase();
        let (stem, slot) = if let Some(i) = [("_color.png", 10), ("_color.jpg", 10), ("_color.jpeg", 11)]
            .iter()
            .find_map(|(suffix, len)| lower.ends_with(suffix).then_some(n.len() - len))
        {
            (&n[..i], 0)
        } else if lower.ends_with("_depth.png") {
            (&n[..n.len() - 10], 1)
        } else if lower.ends_with("_mask.png") {
            (&n[..n.len() - 9], 2)
        } else {
            continue;
        };
        let files = stems.entry(stem.to_string()).or_default();
        let path = dir.join(n);
        let target = match slot {
            0 => &mut files.color,
            1 => &mut files.depth,
            _ => &mut files.mask,
        };
        if let Some(first) = target {
            return Err(ImageIoError::DuplicateFile {
                dir: dir.to_path_buf(),
                stem: stem.to_string(),
                first: first.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
                second: n.clone(),
            });
        }
        *target = Some(path);
    }
    if stems.is_empty() {
        return Err(ImageIoError::NoFrames { dir: dir.to_path_buf() });
    }

    let check = |path: &Path, what, w: u32, h: u32, s: &StreamInfo| {
        if (w, h) != (s.width, s.height) {
            Err(ImageIoError::SizeMismatch {
                path: path.to_path_buf(),
                what,
                width: w,
                height: h,
                expected_width: s.width,
                expected_height: s.height,
            })
        } else {
            Ok(())
        }
    };
    let mut frames = Vec::with_capacity(stems.len());
    for (i, (stem, files)) in stems.into_iter().enumerate() {
        let missing = |what| ImageIoError::MissingFile { dir: dir.to_path_buf(), stem: stem.clone(), what };
        let color_path = files.color.ok_or_else(|| missing("colour (<stem>_color.png/.jpg)"))?;
        let depth_path = files.depth.ok_or_else(|| missing("depth (<stem>_depth.png)"))?;
        let (w, h, color) = read_rgb(&color_path)?;
        check(&color_path, "the colour size in the TOML", w, h, &desc.color)?;
        let (w, h, depth) = read_png_u16(&depth_path)?;
        check(&depth_path, "the depth size in the TOML", w, h, &desc.depth)?;
        let mask = match files.mask {
            Some(p) => {
                let (w, h, m) = read_mask_png(&p)?;
                check(&p, "masks are in the colour frame", w, h, &desc.color)?;
                Some(m)
            }
            None => None,
        };
        frames.push(Frame {
            counter: i as u64,
            device_timestamp_us: ((i as f64) * 1e6 / desc.depth.fps as f64).round() as u64,
            host_timestamp_us: 0,
            depth,
            color,
            mask,
            metadata: None,
        });
    }
    desc.provenance.push(("imported_from".to_string(), format!("image folder {}", dir.display())));
    Ok((desc, frames))
}
