//! The depth configuration brickseg writes to the camera at start-up and after every
//! reconnect (`[camera.depth]` of the daemon's config): an optional preset, an optional
//! advanced-mode JSON saved by the RealSense Viewer, then the depth table, which brickseg owns
//! (100 um units, clamps 100..246 mm, disparity shift 86). The groups, presets and the table
//! itself are in [`crate::advanced`], the JSON in [`crate::viewer_json`]; this module puts them
//! together, so neither of those two needs the other's caller.

use serde::{Deserialize, Serialize};

use crate::advanced::{DepthTable, Preset, Query, apply_preset, get, is_enabled, outside_device_range, set};
use crate::error::{Error, Result};
use crate::hwm::HwMonitor;

/// The depth-table fields brickseg owns, validated.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthConfig {
    /// Micrometres per Z16 step. brickseg: 100 (0.1 mm).
    pub depth_units_um: u32,
    /// Near clamp, in depth units. brickseg: 1000 (100 mm at 100 µm).
    pub clamp_min: i32,
    /// Far clamp, in depth units. brickseg: 2460 (246 mm).
    pub clamp_max: i32,
    /// Disparity shift, pixels. brickseg: 86.
    pub disparity_shift: i32,
    /// Preset written before the depth table, if any.
    #[serde(default)]
    pub preset: Option<Preset>,
    /// An advanced-mode JSON file (the RealSense Viewer's) written after the preset and before
    /// the depth table, as given (relative paths: see [`DepthConfig::load_preset_json`]).
    #[serde(default)]
    pub preset_json: Option<std::path::PathBuf>,
    /// That file, read ([`DepthConfig::load_preset_json`]).
    #[serde(skip)]
    pub viewer_json: Option<crate::viewer_json::ViewerJson>,
}

/// Errors in a depth configuration file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not valid TOML, or unknown/missing fields.
    #[error("depth config: {0}")]
    Toml(#[from] toml::de::Error),
    /// A value outside its range.
    #[error("depth config: {field} = {value}: {reason}")]
    Range {
        /// The field.
        field: &'static str,
        /// Its value.
        value: i64,
        /// Why it is rejected.
        reason: String,
    },
}

/// brickseg's depth unit: 100 um (0.1 mm) per Z16 step (paper-method.md "Camera").
pub const DEPTH_UNITS_UM: u32 = 100;
/// brickseg's depth clamp in depth units: 100..246 mm at [`DEPTH_UNITS_UM`], the range the
/// disparity shift ([`crate::DISPARITY_SHIFT`]) gives.
pub const CLAMP: (i32, i32) = (1000, 2460);

impl Default for DepthConfig {
    /// brickseg's working values (paper-method.md "Camera"; issue 8): [`DEPTH_UNITS_UM`],
    /// [`CLAMP`], [`crate::DISPARITY_SHIFT`]. `config/brickseg.toml` writes them out.
    fn default() -> Self {
        DepthConfig {
            depth_units_um: DEPTH_UNITS_UM,
            clamp_min: CLAMP.0,
            clamp_max: CLAMP.1,
            disparity_shift: crate::DISPARITY_SHIFT as i32,
            preset: None,
            preset_json: None,
            viewer_json: None,
        }
    }
}

/// Upper bound on depth units we accept before asking the device: 10 mm per step
/// (librealsense's DEPTH_UNITS option tops out at 0.01 m).
pub const MAX_DEPTH_UNITS_UM: u32 = 10_000;
/// Upper bound on the clamps: the firmware default clampMax is 65536 (presets.cpp).
pub const MAX_CLAMP: i32 = 65_536;

impl DepthConfig {
    /// Parse and validate TOML (a `[depth]` table's contents).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: DepthConfig = toml::from_str(text)?;
        c.validate()?;
        Ok(c)
    }

    /// Check ranges that do not need the device.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let range = |field, value: i64, reason: String| Err(ConfigError::Range { field, value, reason });
        if self.depth_units_um == 0 || self.depth_units_um > MAX_DEPTH_UNITS_UM {
            return range(
                "depth_units_um",
                self.depth_units_um.into(),
                format!("must be 1..={MAX_DEPTH_UNITS_UM}"),
            );
        }
        if !(0..=MAX_CLAMP).contains(&self.clamp_min) {
            return range("clamp_min", self.clamp_min.into(), format!("must be 0..={MAX_CLAMP}"));
        }
        if !(0..=MAX_CLAMP).contains(&self.clamp_max) || self.clamp_max <= self.clamp_min {
            return range(
                "clamp_max",
                self.clamp_max.into(),
                format!("must be above clamp_min ({}) and at most {MAX_CLAMP}", self.clamp_min),
            );
        }
        if self.disparity_shift < 0 {
            return range("disparity_shift", self.disparity_shift.into(), "must not be negative".into());
        }
        Ok(())
    }

    /// Reads `preset_json` (a relative path from `base`) into `viewer_json`; the error names
    /// the file and, where one is to blame, the key.
    pub fn load_preset_json(&mut self, base: &std::path::Path) -> Result<(), String> {
        let Some(path) = &self.preset_json else { return Ok(()) };
        let path = base.join(path);
        let text = std::fs::read_to_string(&path).map_err(|e| format!("reading {}: {e}", path.display()))?;
        let json =
            crate::viewer_json::ViewerJson::parse(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        self.preset_json = Some(path);
        self.viewer_json = Some(json);
        Ok(())
    }

    /// The clamps in millimetres.
    pub fn clamp_mm(&self) -> (f64, f64) {
        let u = f64::from(self.depth_units_um) / 1000.0;
        (f64::from(self.clamp_min) * u, f64::from(self.clamp_max) * u)
    }
}

/// Read-modify-write the depth table: read current, min and max; check our fields against the
/// device's range; write; read back and verify. Returns the table now in force.
pub fn write_depth_table(hwm: &HwMonitor, cfg: &DepthConfig) -> Result<DepthTable> {
    cfg.validate().map_err(|e| Error::invalid(e.to_string()))?;
    let current: DepthTable = get(hwm, Query::Current)?;
    let wanted = DepthTable {
        depth_units: cfg.depth_units_um,
        depth_clamp_min: cfg.clamp_min,
        depth_clamp_max: cfg.clamp_max,
        disparity_shift: cfg.disparity_shift,
        ..current
    };
    if let Some(f) = outside_device_range(hwm, &wanted)? {
        return Err(Error::invalid(format!(
            "depth table {} = {} outside the device range {}..={}",
            f.field.name(),
            f.value,
            f.min,
            f.max
        )));
    }
    set(hwm, &wanted)?;
    let back: DepthTable = get(hwm, Query::Current)?;
    if back != wanted {
        return Err(Error::protocol(format!("depth table read back {back:?}, wrote {wanted:?}")));
    }
    tracing::info!(
        units_um = back.depth_units,
        clamp_min = back.depth_clamp_min,
        clamp_max = back.depth_clamp_max,
        shift = back.disparity_shift,
        "depth table written"
    );
    Ok(back)
}

/// Apply a depth configuration: preset (if any), the advanced-mode JSON (if any, through the
/// depth extension unit `xu` for its controls), then the depth table, which brickseg owns:
/// where the JSON sets the table too, the config's values are the ones left (a warning names
/// the JSON keys that differ). Advanced mode must be on.
pub fn configure(hwm: &HwMonitor, xu: &crate::xu::DepthXu, cfg: &DepthConfig) -> Result<DepthTable> {
    if !is_enabled(hwm)? {
        return Err(Error::invalid(
            "advanced mode is off: enable it first (the camera resets and re-enumerates)",
        ));
    }
    if let Some(p) = cfg.preset {
        apply_preset(hwm, p)?;
    }
    if let Some(json) = &cfg.viewer_json {
        let file =
            cfg.preset_json.as_ref().map_or_else(|| "advanced-mode JSON".into(), |p| p.display().to_string());
        crate::viewer_json::apply(hwm, xu, json).map_err(|e| e.within(&file))?;
        for n in &json.not_applied {
            tracing::debug!(file, key = %n, "advanced-mode JSON key not applied (a UVC control brickseg leaves as it is)");
        }
        if !json.not_applied.is_empty() {
            tracing::info!(
                file,
                keys = json.not_applied.len(),
                "advanced-mode JSON written; its colour-sensor and depth gain controls are left as they are"
            );
        }
        let current: DepthTable = get(hwm, Query::Current)?;
        let table = json.depth_table(&current);
        let ours = (cfg.depth_units_um, cfg.clamp_min, cfg.clamp_max, cfg.disparity_shift);
        if !json.depth_table_keys().is_empty()
            && (table.depth_units, table.depth_clamp_min, table.depth_clamp_max, table.disparity_shift)
                != ours
        {
            tracing::warn!(
                file,
                keys = ?json.depth_table_keys(),
                "the JSON's depth table differs from [camera.depth]'s, which is written after it and stays"
            );
        }
    }
    write_depth_table(hwm, cfg)
}
