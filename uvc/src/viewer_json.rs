//! The advanced-mode JSON that the RealSense Viewer saves ("Save preset") and librealsense
//! loads (`rs2_load_json`): how integrators tune a D435 and how the paper's author kept his
//! camera settings.
//!
//! Keys, scales and conversions are librealsense's (`src/ds/advanced_mode/json_loader.hpp`):
//! every value is read as a number (a JSON number or a numeric string), integral fields get
//! `floor(scale * v + 0.5)`, `param-usersm` is the inverse of the RSM bypass, the region colour
//! thresholds are stored as raw / 1022 and the RSM remove threshold as raw / 168. A file is
//! either the flat object the Viewer writes or `{"device": ..., "parameters": {...}}` (the
//! newer `serialized-utilities` form). Applying a file reads each group it touches, changes
//! the fields the file sets, writes the group and reads it back (as the depth table is), in
//! librealsense's order (`advanced_mode.cpp` `set_all_depth`, `set_all_rgb`).
//!
//! What brickseg does not write: the colour sensor's UVC controls (`controls-color-*`) and the
//! depth sensor's UVC gain and white balance. They are known keys, listed as not applied, so a
//! complete Viewer file loads and says what it left alone. A key librealsense does not know,
//! and a value a field cannot hold, are errors that name the key.

use std::collections::BTreeMap;

use crate::advanced::{self, Group};
use crate::error::{Error, Result};
use crate::hwm::{Command, HwMonitor, opcode};
use crate::xu::DepthXu;

/// How a group field is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    U32,
    I32,
    F32,
    /// A u32 flag stored as the inverse of the JSON value (`param-usersm` = not bypass).
    Inverted,
}

/// One JSON key of an advanced-mode group field.
#[derive(Debug)]
struct FieldKey {
    key: &'static str,
    group: u32,
    /// Index of the 4-byte field in the group.
    field: usize,
    kind: Kind,
    /// The JSON value times this is the stored value.
    scale: f64,
}

const fn f(key: &'static str, group: u32, field: usize, kind: Kind) -> FieldKey {
    FieldKey { key, group, field, kind, scale: 1.0 }
}

const fn scaled(key: &'static str, group: u32, field: usize, kind: Kind, scale: f64) -> FieldKey {
    FieldKey { key, group, field, kind, scale }
}

use Kind::{F32, I32, Inverted, U32};

/// Group ids (`EtAdvancedModeRegGroup`; 12 is STAFactor, the depth linearity amplitude).
const DEPTH_CONTROL: u32 = 0;
const RSM: u32 = 1;
const RAU_SUPPORT_VECTOR: u32 = 2;
const COLOR_CONTROL: u32 = 3;
const RAU_COLOR_THRESHOLDS: u32 = 4;
const SLO_COLOR_THRESHOLDS: u32 = 5;
const SLO_PENALTY: u32 = 6;
const HDAD: u32 = 7;
const COLOR_CORRECTION: u32 = 8;
const DEPTH_TABLE: u32 = 9;
const AE: u32 = 10;
const CENSUS: u32 = 11;
const A_FACTOR: u32 = 12;

/// Bytes of group 12 (one f32).
const A_FACTOR_BYTES: usize = 4;

/// The order librealsense writes the groups in: the depth ones, then the colour-dependent.
const WRITE_ORDER: [u32; 13] = [
    DEPTH_CONTROL,
    RSM,
    RAU_SUPPORT_VECTOR,
    HDAD,
    COLOR_CORRECTION,
    DEPTH_TABLE,
    AE,
    CENSUS,
    A_FACTOR,
    COLOR_CONTROL,
    RAU_COLOR_THRESHOLDS,
    SLO_COLOR_THRESHOLDS,
    SLO_PENALTY,
];

/// Every advanced-mode key, with its field (field order as in `advanced`'s group structs).
const FIELDS: &[FieldKey] = &[
    f("param-robbinsmonroincrement", DEPTH_CONTROL, 0, U32),
    f("param-robbinsmonrodecrement", DEPTH_CONTROL, 1, U32),
    f("param-medianthreshold", DEPTH_CONTROL, 2, U32),
    f("param-minscorethresha", DEPTH_CONTROL, 3, U32),
    f("param-maxscorethreshb", DEPTH_CONTROL, 4, U32),
    f("param-texturedifferencethresh", DEPTH_CONTROL, 5, U32),
    f("param-texturecountthresh", DEPTH_CONTROL, 6, U32),
    f("param-secondpeakdelta", DEPTH_CONTROL, 7, U32),
    f("param-neighborthresh", DEPTH_CONTROL, 8, U32),
    f("param-leftrightthreshold", DEPTH_CONTROL, 9, U32),
    f("param-usersm", RSM, 0, Inverted),
    f("param-rsmdiffthreshold", RSM, 1, F32),
    f("param-rsmrauslodiffthreshold", RSM, 2, F32),
    scaled("param-rsmremovethreshold", RSM, 3, U32, 168.0),
    f("param-rauminw", RAU_SUPPORT_VECTOR, 0, U32),
    f("param-raumine", RAU_SUPPORT_VECTOR, 1, U32),
    f("param-rauminwesum", RAU_SUPPORT_VECTOR, 2, U32),
    f("param-rauminn", RAU_SUPPORT_VECTOR, 3, U32),
    f("param-raumins", RAU_SUPPORT_VECTOR, 4, U32),
    f("param-rauminnssum", RAU_SUPPORT_VECTOR, 5, U32),
    f("param-regionshrinku", RAU_SUPPORT_VECTOR, 6, U32),
    f("param-regionshrinkv", RAU_SUPPORT_VECTOR, 7, U32),
    f("param-disablesadcolor", COLOR_CONTROL, 0, U32),
    f("param-disableraucolor", COLOR_CONTROL, 1, U32),
    f("param-disableslorightcolor", COLOR_CONTROL, 2, U32),
    f("param-disablesloleftcolor", COLOR_CONTROL, 3, U32),
    f("param-disablesadnormalize", COLOR_CONTROL, 4, U32),
    scaled("param-regioncolorthresholdr", RAU_COLOR_THRESHOLDS, 0, U32, 1022.0),
    scaled("param-regioncolorthresholdg", RAU_COLOR_THRESHOLDS, 1, U32, 1022.0),
    scaled("param-regioncolorthresholdb", RAU_COLOR_THRESHOLDS, 2, U32, 1022.0),
    f("param-scanlineedgetaur", SLO_COLOR_THRESHOLDS, 0, U32),
    f("param-scanlineedgetaug", SLO_COLOR_THRESHOLDS, 1, U32),
    f("param-scanlineedgetaub", SLO_COLOR_THRESHOLDS, 2, U32),
    f("param-scanlinep1", SLO_PENALTY, 0, U32),
    f("param-scanlinep2", SLO_PENALTY, 1, U32),
    f("param-scanlinep1onediscon", SLO_PENALTY, 2, U32),
    f("param-scanlinep2onediscon", SLO_PENALTY, 3, U32),
    f("param-scanlinep1twodiscon", SLO_PENALTY, 4, U32),
    f("param-scanlinep2twodiscon", SLO_PENALTY, 5, U32),
    f("param-lambdacensus", HDAD, 0, F32),
    f("param-lambdaad", HDAD, 1, F32),
    f("ignoreSAD", HDAD, 2, U32),
    f("param-colorcorrection1", COLOR_CORRECTION, 0, F32),
    f("param-colorcorrection2", COLOR_CORRECTION, 1, F32),
    f("param-colorcorrection3", COLOR_CORRECTION, 2, F32),
    f("param-colorcorrection4", COLOR_CORRECTION, 3, F32),
    f("param-colorcorrection5", COLOR_CORRECTION, 4, F32),
    f("param-colorcorrection6", COLOR_CORRECTION, 5, F32),
    f("param-colorcorrection7", COLOR_CORRECTION, 6, F32),
    f("param-colorcorrection8", COLOR_CORRECTION, 7, F32),
    f("param-colorcorrection9", COLOR_CORRECTION, 8, F32),
    f("param-colorcorrection10", COLOR_CORRECTION, 9, F32),
    f("param-colorcorrection11", COLOR_CORRECTION, 10, F32),
    f("param-colorcorrection12", COLOR_CORRECTION, 11, F32),
    f("aux-param-colorcorrection1", COLOR_CORRECTION, 0, F32),
    f("aux-param-colorcorrection2", COLOR_CORRECTION, 1, F32),
    f("aux-param-colorcorrection3", COLOR_CORRECTION, 2, F32),
    f("aux-param-colorcorrection4", COLOR_CORRECTION, 3, F32),
    f("aux-param-colorcorrection5", COLOR_CORRECTION, 4, F32),
    f("aux-param-colorcorrection6", COLOR_CORRECTION, 5, F32),
    f("aux-param-colorcorrection7", COLOR_CORRECTION, 6, F32),
    f("aux-param-colorcorrection8", COLOR_CORRECTION, 7, F32),
    f("aux-param-colorcorrection9", COLOR_CORRECTION, 8, F32),
    f("aux-param-colorcorrection10", COLOR_CORRECTION, 9, F32),
    f("aux-param-colorcorrection11", COLOR_CORRECTION, 10, F32),
    f("aux-param-colorcorrection12", COLOR_CORRECTION, 11, F32),
    f("param-depthunits", DEPTH_TABLE, 0, U32),
    f("param-zunits", DEPTH_TABLE, 0, U32),
    f("param-depthclampmin", DEPTH_TABLE, 1, I32),
    f("aux-param-depthclampmin", DEPTH_TABLE, 1, I32),
    f("param-depthclampmax", DEPTH_TABLE, 2, I32),
    f("aux-param-depthclampmax", DEPTH_TABLE, 2, I32),
    f("param-disparitymode", DEPTH_TABLE, 3, U32),
    f("param-disparityshift", DEPTH_TABLE, 4, I32),
    f("aux-param-disparityshift", DEPTH_TABLE, 4, I32),
    f("param-autoexposure-setpoint", AE, 0, U32),
    f("aux-param-autoexposure-setpoint", AE, 0, U32),
    f("param-censusenablereg-udiameter", CENSUS, 0, U32),
    f("param-censusenablereg-vdiameter", CENSUS, 1, U32),
    f("param-censususize", CENSUS, 0, U32),
    f("param-censusvsize", CENSUS, 1, U32),
    f("param-amplitude-factor", A_FACTOR, 0, F32),
];

/// Keys librealsense reads and drops.
const IGNORED: &[&str] = &[
    "param-regionspatialthresholdu",
    "param-regionspatialthresholdv",
    "result:",
    "result",
    "aux-param-disparitymultiplier",
    "stream-depth-format",
    "stream-ir-format",
    "stream-width",
    "stream-height",
    "stream-fps",
];

/// Known controls brickseg leaves as they are: UVC processing-unit controls of the depth and
/// colour sensors. The colour ones shape the image the classifiers see, and the daemon does
/// not manage them.
const NOT_APPLIED: &[&str] = &[
    "controls-depth-gain",
    "controls-depth-white-balance-auto",
    "controls-color-autoexposure-auto",
    "controls-color-autoexposure-manual",
    "controls-color-backlight-compensation",
    "controls-color-brightness",
    "controls-color-contrast",
    "controls-color-gain",
    "controls-color-gamma",
    "controls-color-hue",
    "controls-color-saturation",
    "controls-color-sharpness",
    "controls-color-power-line-frequency",
    "controls-color-white-balance-manual",
    "controls-color-white-balance-auto",
];

/// A depth-sensor control the file sets, written through the depth extension unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// `controls-laserstate`: off / on / auto (emitter 0 / 1 / 2).
    LaserState(u8),
    /// `controls-laserpower`, mW.
    LaserPower(u16),
    /// `controls-autoexposure-auto`.
    AutoExposure(bool),
    /// `controls-autoexposure-manual`, µs.
    Exposure(u32),
}

/// A file that could not be read: which key (when one is to blame) and why.
#[derive(Debug, thiserror::Error)]
#[error("advanced-mode JSON{}: {reason}", key.as_ref().map(|k| format!(" key {k:?}")).unwrap_or_default())]
pub struct JsonError {
    /// The key at fault.
    pub key: Option<String>,
    /// What is wrong.
    pub reason: String,
}

fn bad(key: &str, reason: impl Into<String>) -> JsonError {
    JsonError { key: Some(key.to_string()), reason: reason.into() }
}

/// A parsed advanced-mode file: the group fields and controls it sets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewerJson {
    /// (group, field, 4 stored bytes, key), in the file's key order (sorted, as librealsense's
    /// map reads it: where two keys set one field, the later one wins).
    fields: Vec<(u32, usize, [u8; 4], &'static str)>,
    /// Depth-sensor controls, in the file's key order.
    pub controls: Vec<Control>,
    /// Known keys brickseg does not write.
    pub not_applied: Vec<String>,
}

/// A JSON value as librealsense reads it: a number, or a string holding one.
fn number(key: &str, value: &serde_json::Value) -> Result<f64, JsonError> {
    let v = match value {
        serde_json::Value::Number(n) => n.as_f64(),
        serde_json::Value::String(s) => s.trim().parse::<f64>().ok(),
        _ => None,
    };
    match v {
        Some(v) if v.is_finite() => Ok(v),
        _ => Err(bad(key, format!("{value} is not a number"))),
    }
}

fn text<'a>(key: &str, value: &'a serde_json::Value) -> Result<&'a str, JsonError> {
    value.as_str().ok_or_else(|| bad(key, format!("{value} is not a string")))
}

/// The stored bytes of `v` for a field of `kind`: librealsense's rounding, refused when the
/// field cannot hold it.
fn stored(key: &str, kind: Kind, scale: f64, v: f64) -> Result<[u8; 4], JsonError> {
    let x = scale * v;
    let out_of = |range: &str| bad(key, format!("{v} (stored {x}) does not fit a {range}"));
    Ok(match kind {
        U32 => {
            let r = (x + 0.5).floor();
            if !(0.0..=f64::from(u32::MAX)).contains(&r) {
                return Err(out_of("u32"));
            }
            (r as u32).to_le_bytes()
        }
        I32 => {
            let r = (x + 0.5).floor();
            if !(f64::from(i32::MIN)..=f64::from(i32::MAX)).contains(&r) {
                return Err(out_of("i32"));
            }
            (r as i32).to_le_bytes()
        }
        F32 => {
            if x.abs() > f64::from(f32::MAX) {
                return Err(out_of("f32"));
            }
            (x as f32).to_le_bytes()
        }
        Inverted => u32::from(v <= 0.0).to_le_bytes(),
    })
}

impl ViewerJson {
    /// Reads a file's text. Unknown keys and values a field cannot hold are errors naming the
    /// key.
    pub fn parse(text_in: &str) -> Result<ViewerJson, JsonError> {
        let root: serde_json::Value = serde_json::from_str(text_in)
            .map_err(|e| JsonError { key: None, reason: format!("not JSON: {e}") })?;
        let object =
            root.as_object().ok_or_else(|| JsonError { key: None, reason: "not a JSON object".into() })?;
        // The newer form nests the keys under "parameters" beside a "device" description.
        let params = match object.get("parameters") {
            Some(p) => p.as_object().ok_or_else(|| bad("parameters", "not an object"))?,
            None => object,
        };
        let sorted: BTreeMap<&String, &serde_json::Value> = params.iter().collect();
        let mut out = ViewerJson { fields: Vec::new(), controls: Vec::new(), not_applied: Vec::new() };
        for (key, value) in sorted {
            let key = key.as_str();
            if let Some(fk) = FIELDS.iter().find(|fk| fk.key == key) {
                let v = number(key, value)?;
                out.fields.push((fk.group, fk.field, stored(key, fk.kind, fk.scale, v)?, fk.key));
            } else if IGNORED.contains(&key) {
            } else if NOT_APPLIED.contains(&key) {
                out.not_applied.push(key.to_string());
            } else {
                out.controls.push(match key {
                    "controls-laserstate" => Control::LaserState(match text(key, value)? {
                        "off" => 0,
                        "on" => 1,
                        "auto" => 2,
                        other => return Err(bad(key, format!("{other:?} is not off, on or auto"))),
                    }),
                    "controls-laserpower" => {
                        let v = (number(key, value)? + 0.5).floor();
                        if !(0.0..=f64::from(u16::MAX)).contains(&v) {
                            return Err(bad(key, format!("{v} mW does not fit the control's u16")));
                        }
                        Control::LaserPower(v as u16)
                    }
                    "controls-autoexposure-auto" => Control::AutoExposure(match text(key, value)? {
                        "True" => true,
                        "False" => false,
                        other => return Err(bad(key, format!("{other:?} is not True or False"))),
                    }),
                    "controls-autoexposure-manual" => {
                        let v = (number(key, value)? + 0.5).floor();
                        if !(0.0..=f64::from(u32::MAX)).contains(&v) {
                            return Err(bad(key, format!("{v} us does not fit the control's u32")));
                        }
                        Control::Exposure(v as u32)
                    }
                    _ => return Err(bad(key, "not a key librealsense's advanced-mode JSON has")),
                });
            }
        }
        Ok(out)
    }

    /// The groups the file touches, in the order they are written.
    pub fn groups(&self) -> Vec<u32> {
        WRITE_ORDER.into_iter().filter(|g| self.fields.iter().any(|f| f.0 == *g)).collect()
    }

    /// Writes the file's fields into `bytes`, the encoded group `group`.
    fn patch(&self, group: u32, bytes: &mut [u8]) {
        for &(_, field, value, _) in self.fields.iter().filter(|f| f.0 == group) {
            bytes[4 * field..4 * field + 4].copy_from_slice(&value);
        }
    }

    /// The depth table the file would leave, over `current`.
    pub fn depth_table(&self, current: &advanced::DepthTable) -> advanced::DepthTable {
        let mut bytes = current.encode();
        self.patch(DEPTH_TABLE, &mut bytes);
        advanced::DepthTable::decode(&bytes).expect("a group's own size")
    }

    /// The keys that set depth-table fields.
    pub fn depth_table_keys(&self) -> Vec<&'static str> {
        self.fields.iter().filter(|f| f.0 == DEPTH_TABLE).map(|f| f.3).collect()
    }
}

fn group_bytes(group: u32) -> usize {
    match group {
        DEPTH_CONTROL => advanced::DepthControl::SIZE,
        RSM => advanced::Rsm::SIZE,
        RAU_SUPPORT_VECTOR => advanced::RauSupportVector::SIZE,
        COLOR_CONTROL => advanced::ColorControl::SIZE,
        RAU_COLOR_THRESHOLDS => advanced::RauColorThresholds::SIZE,
        SLO_COLOR_THRESHOLDS => advanced::SloColorThresholds::SIZE,
        SLO_PENALTY => advanced::SloPenalty::SIZE,
        HDAD => advanced::Hdad::SIZE,
        COLOR_CORRECTION => advanced::ColorCorrection::SIZE,
        DEPTH_TABLE => advanced::DepthTable::SIZE,
        AE => advanced::AeControl::SIZE,
        CENSUS => advanced::Census::SIZE,
        _ => A_FACTOR_BYTES,
    }
}

fn get_raw(hwm: &HwMonitor, group: u32, query: advanced::Query) -> Result<Vec<u8>> {
    let p = hwm
        .execute(&Command::new(opcode::GET_ADV, [group, query as u32, 0, 0]))
        .map_err(|e| e.within(&format!("GET_ADV group {group}")))?;
    let want = group_bytes(group);
    if p.len() < want {
        return Err(Error::protocol(format!("GET_ADV group {group}: {} bytes, expected {want}", p.len())));
    }
    Ok(p[..want].to_vec())
}

/// Writes `json` to the camera (advanced mode on). First every value with a device range is
/// checked against it (the depth table's fields against GET_ADV min/max, laser power and
/// exposure against the extension unit's GET_MIN/GET_MAX), so a file with one bad value
/// changes nothing. Then each group the file touches is read, changed in the fields the file
/// sets, written and read back, and the depth-sensor controls are set and read back.
pub fn apply(hwm: &HwMonitor, xu: &DepthXu, json: &ViewerJson) -> Result<()> {
    if !advanced::is_enabled(hwm)? {
        return Err(Error::invalid(
            "advanced mode is off: enable it first (the camera resets and re-enumerates)",
        ));
    }
    check_ranges(hwm, xu, json)?;
    for group in json.groups() {
        let mut bytes = get_raw(hwm, group, advanced::Query::Current)?;
        json.patch(group, &mut bytes);
        let cmd = Command { opcode: opcode::SET_ADV, params: [group, 0, 0, 0], data: bytes.clone() };
        hwm.execute(&cmd).map_err(|e| e.within(&format!("SET_ADV group {group}")))?;
        std::thread::sleep(advanced::SET_SETTLE);
        let back = get_raw(hwm, group, advanced::Query::Current)?;
        if back != bytes {
            return Err(Error::protocol(format!(
                "advanced-mode group {group} read back {back:02x?}, wrote {bytes:02x?}"
            )));
        }
    }
    for control in &json.controls {
        let key = control.key();
        let written = match *control {
            Control::LaserState(mode) => xu.set_emitter(mode).and_then(|()| verify(key, xu.emitter()?, mode)),
            Control::LaserPower(mw) => {
                xu.set_laser_power(mw).and_then(|()| verify(key, xu.laser_power()?, mw))
            }
            Control::AutoExposure(on) => {
                xu.set_auto_exposure(on).and_then(|()| verify(key, xu.auto_exposure()?, on))
            }
            Control::Exposure(us) => xu.set_exposure_us(us).and_then(|()| verify(key, xu.exposure_us()?, us)),
        };
        written.map_err(|e| e.within(&format!("advanced-mode JSON key {key:?}")))?;
    }
    Ok(())
}

/// The device-range checks of [`apply`], before anything is written.
fn check_ranges(hwm: &HwMonitor, xu: &DepthXu, json: &ViewerJson) -> Result<()> {
    let outside = |key: &str, v: i64, lo: i64, hi: i64| {
        if (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(Error::invalid(format!(
                "advanced-mode JSON key {key:?}: {v} outside the device range {lo}..={hi}"
            )))
        }
    };
    if json.groups().contains(&DEPTH_TABLE) {
        let current: advanced::DepthTable = advanced::get(hwm, advanced::Query::Current)?;
        let t = json.depth_table(&current);
        if let Some(f) = advanced::outside_device_range(hwm, &t)? {
            use advanced::DepthTableField as F;
            let key = match f.field {
                F::DepthUnits => "param-depthunits",
                F::ClampMin => "param-depthclampmin",
                F::ClampMax => "param-depthclampmax",
                F::DisparityMode => "param-disparitymode",
                F::DisparityShift => "param-disparityshift",
            };
            outside(key, f.value, f.min, f.max)?;
        }
    }
    for control in &json.controls {
        match *control {
            Control::LaserPower(mw) => {
                let lo = u16::from_le_bytes(xu.get::<2>(crate::xu::LASER_POWER, crate::xu::GET_MIN)?);
                let hi = u16::from_le_bytes(xu.get::<2>(crate::xu::LASER_POWER, crate::xu::GET_MAX)?);
                outside(control.key(), mw.into(), lo.into(), hi.into())?;
            }
            Control::Exposure(us) => {
                let lo = u32::from_le_bytes(xu.get::<4>(crate::xu::EXPOSURE, crate::xu::GET_MIN)?);
                let hi = u32::from_le_bytes(xu.get::<4>(crate::xu::EXPOSURE, crate::xu::GET_MAX)?);
                outside(control.key(), us.into(), lo.into(), hi.into())?;
            }
            Control::LaserState(_) | Control::AutoExposure(_) => {}
        }
    }
    Ok(())
}

impl Control {
    /// The JSON key that sets it.
    pub fn key(&self) -> &'static str {
        match self {
            Control::LaserState(_) => "controls-laserstate",
            Control::LaserPower(_) => "controls-laserpower",
            Control::AutoExposure(_) => "controls-autoexposure-auto",
            Control::Exposure(_) => "controls-autoexposure-manual",
        }
    }
}

fn verify<T: PartialEq + std::fmt::Debug>(key: &str, back: T, wrote: T) -> Result<()> {
    if back == wrote {
        Ok(())
    } else {
        Err(Error::protocol(format!("{key}: read back {back:?}, wrote {wrote:?}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_key_is_inside_its_group() {
        for fk in FIELDS {
            assert!(4 * fk.field + 4 <= group_bytes(fk.group), "{}", fk.key);
        }
        assert!(WRITE_ORDER.iter().all(|g| FIELDS.iter().any(|fk| fk.group == *g)));
    }

    #[test]
    fn values_are_converted_as_librealsense_does() {
        let j = ViewerJson::parse(
            r#"{"param-regioncolorthresholdb": "0.785714", "param-rsmremovethreshold": 0.809524,
                "param-usersm": "1", "param-lambdacensus": "6", "param-disparityshift": "86",
                "aux-param-disparityshift": "40"}"#,
        )
        .unwrap();
        let get =
            |g: u32, i: usize| j.fields.iter().rev().find(|f| f.0 == g && f.1 == i).map(|f| f.2).unwrap();
        assert_eq!(get(RAU_COLOR_THRESHOLDS, 2), 803u32.to_le_bytes());
        assert_eq!(get(RSM, 3), 136u32.to_le_bytes());
        assert_eq!(get(RSM, 0), 0u32.to_le_bytes(), "use RSM = not bypassed");
        assert_eq!(get(HDAD, 0), 6f32.to_le_bytes());
        // Keys are read in sorted order: "param-..." after "aux-param-...", so it wins.
        assert_eq!(get(DEPTH_TABLE, 4), 86i32.to_le_bytes());
    }

    #[test]
    fn unknown_keys_and_values_that_do_not_fit_name_the_key() {
        for (text, key) in [
            (r#"{"param-bogus": "1"}"#, "param-bogus"),
            (r#"{"param-medianthreshold": "-3"}"#, "param-medianthreshold"),
            (r#"{"param-medianthreshold": "many"}"#, "param-medianthreshold"),
            (r#"{"param-depthclampmax": 1e12}"#, "param-depthclampmax"),
            (r#"{"controls-laserstate": "bright"}"#, "controls-laserstate"),
            (r#"{"controls-laserpower": "70000"}"#, "controls-laserpower"),
            (r#"{"controls-autoexposure-auto": "yes"}"#, "controls-autoexposure-auto"),
            (r#"{"parameters": 3}"#, "parameters"),
        ] {
            let e = ViewerJson::parse(text).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{text}: {e}");
            assert!(e.to_string().contains(key), "{e}");
        }
        assert!(ViewerJson::parse("[1, 2]").unwrap_err().to_string().contains("not a JSON object"));
        assert!(ViewerJson::parse("{").unwrap_err().to_string().contains("not JSON"));
    }
}
