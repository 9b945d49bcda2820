//! Advanced mode: the D4xx stereo-matching and depth-table registers, read and written as
//! "groups" through the hardware monitor (`../shared/d435-protocol.md` sections 5 and 6;
//! librealsense `src/core/advanced_mode.h`, structs in `rs_advanced_mode_command.h`).
//!
//! - Query with UAMG; enable with EN_ADV then HWRST: the camera resets and re-enumerates, and
//!   the setting persists across power cycles (issues #1069, #3957). Group reads and writes
//!   need it enabled.
//! - GET_ADV (p1 group, p2 0 current / 1 min / 2 max) returns the group struct; SET_ADV writes
//!   the whole struct; librealsense waits 20 ms after each write.
//! - The depth table (group 9) is changed read-modify-write: read it, change the fields we own
//!   (depth units, clamps, disparity shift), write it, read it back and compare. brickseg runs
//!   with 100 µm units, clamps 1000..2460 units (100..246 mm) and disparity shift 86, which moves
//!   the D435's valid range to its 100..250 mm working distance.
//! - Presets ("Default", "High Accuracy", ...) are host-side: lists of group values written in
//!   librealsense's order (`apply_preset`).

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::error::{Error, ParseError, ParseProblem, Reader, Result};
use crate::hwm::{Command, HwMonitor, opcode};
use crate::transport::{Connector, Transport};

/// Pause after each SET_ADV (librealsense `advanced_mode.h`: 20 ms).
pub const SET_SETTLE: Duration = Duration::from_millis(20);

/// GET_ADV mode: current, min or max value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Query {
    /// Current value (p2 = 0).
    Current = 0,
    /// Minimum (p2 = 1).
    Min = 1,
    /// Maximum (p2 = 2).
    Max = 2,
}

/// An advanced-mode group: its id, wire size and codec. Every field is 4 bytes, LE.
pub trait Group: Sized + Clone + PartialEq + std::fmt::Debug {
    /// Group id (`EtAdvancedModeRegGroup`).
    const ID: u32;
    /// Struct size on the wire.
    const SIZE: usize;
    /// Name for messages.
    const NAME: &'static str;
    /// Encode to `SIZE` bytes.
    fn encode(&self) -> Vec<u8>;
    /// Decode; the reply must hold at least `SIZE` bytes (librealsense accepts longer).
    fn decode(buf: &[u8]) -> Result<Self, ParseError>;
}

macro_rules! field_get {
    ($r:ident, $off:expr, u32) => {
        $r.u32($off)?
    };
    ($r:ident, $off:expr, i32) => {
        $r.i32($off)?
    };
    ($r:ident, $off:expr, f32) => {
        $r.f32($off)?
    };
}

macro_rules! group {
    ($(#[$doc:meta])* $name:ident, $id:expr, { $($(#[$fdoc:meta])* $field:ident : $ty:ident),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
        #[allow(missing_docs)]
        pub struct $name { $($(#[$fdoc])* pub $field: $ty),* }

        impl Group for $name {
            const ID: u32 = $id;
            const SIZE: usize = 4 * [$(stringify!($field)),*].len();
            const NAME: &'static str = stringify!($name);
            fn encode(&self) -> Vec<u8> {
                let mut out = Vec::with_capacity(Self::SIZE);
                $(out.extend(self.$field.to_le_bytes());)*
                out
            }
            fn decode(buf: &[u8]) -> Result<Self, ParseError> {
                let r = Reader::new(buf, stringify!($name), 0);
                r.need(Self::SIZE)?;
                let mut _off = 0usize;
                $(let $field = field_get!(r, _off, $ty); _off += 4;)*
                Ok($name { $($field),* })
            }
        }
    };
}

group!(/// Group 0, STDepthControlGroup.
    DepthControl, 0, { plus_increment: u32, minus_decrement: u32, deep_sea_median_threshold: u32, score_thresh_a: u32, score_thresh_b: u32, texture_difference_threshold: u32, texture_count_threshold: u32, deep_sea_second_peak_threshold: u32, deep_sea_neighbor_threshold: u32, lr_agree_threshold: u32 });
group!(/// Group 1, STRsm.
    Rsm, 1, { rsm_bypass: u32, diff_thresh: f32, slo_rau_diff_thresh: f32, remove_thresh: u32 });
group!(/// Group 2, STRauSupportVectorControl.
    RauSupportVector, 2, { min_west: u32, min_east: u32, min_we_sum: u32, min_north: u32, min_south: u32, min_ns_sum: u32, u_shrink: u32, v_shrink: u32 });
group!(/// Group 3, STColorControl.
    ColorControl, 3, { disable_sad_color: u32, disable_rau_color: u32, disable_slo_right_color: u32, disable_slo_left_color: u32, disable_sad_normalize: u32 });
group!(/// Group 4, STRauColorThresholdsControl.
    RauColorThresholds, 4, { red: u32, green: u32, blue: u32 });
group!(/// Group 5, STSloColorThresholdsControl.
    SloColorThresholds, 5, { red: u32, green: u32, blue: u32 });
group!(/// Group 6, STSloPenaltyControl.
    SloPenalty, 6, { k1: u32, k2: u32, k1_mod1: u32, k2_mod1: u32, k1_mod2: u32, k2_mod2: u32 });
group!(/// Group 7, STHdad.
    Hdad, 7, { lambda_census: f32, lambda_ad: f32, ignore_sad: u32 });
group!(/// Group 8, STColorCorrection.
    ColorCorrection, 8, { c1: f32, c2: f32, c3: f32, c4: f32, c5: f32, c6: f32, c7: f32, c8: f32, c9: f32, c10: f32, c11: f32, c12: f32 });
group!(/// Group 9, STDepthTableControl (section 5.3).
DepthTable, 9, {
    /// Micrometres per Z16 step (default 1000).
    depth_units: u32,
    /// Depth below this (in depth units) is reported as 0.
    depth_clamp_min: i32,
    /// Depth above this (in depth units) is reported as 0.
    depth_clamp_max: i32,
    /// 0 depth, 1 the ASIC puts disparity in the Z16 stream.
    disparity_mode: u32,
    /// Disparity shift in pixels.
    disparity_shift: i32,
});
group!(/// Group 10, STAEControl.
    AeControl, 10, { mean_intensity_set_point: u32 });
group!(/// Group 11, STCensusRadius.
    Census, 11, { u_diameter: u32, v_diameter: u32 });

/// Is advanced mode on? (UAMG: first payload byte non-zero.)
pub fn is_enabled(hwm: &HwMonitor) -> Result<bool> {
    let p = hwm.execute(&Command::new(opcode::UAMG, [0; 4]))?;
    p.first().map(|&b| b != 0).ok_or_else(|| Error::protocol("UAMG reply has no payload"))
}

/// Enable advanced mode: EN_ADV 1, HWRST, then wait up to `wait` for the camera to come back
/// and return the new transport. The old transport is dead afterwards.
pub fn enable(hwm: &HwMonitor, connector: &dyn Connector, wait: Duration) -> Result<Box<dyn Transport>> {
    hwm.execute(&Command::new(opcode::EN_ADV, [1, 0, 0, 0]))?;
    tracing::info!("advanced mode enabled; resetting the camera");
    hwm.hardware_reset()?;
    wait_for_reenumeration(connector, wait)
}

/// Poll `connector` until the camera is back, backing off from 50 ms to 500 ms between tries
/// (users report a few seconds before a reset D435 streams again, issue #3957).
pub fn wait_for_reenumeration(connector: &dyn Connector, wait: Duration) -> Result<Box<dyn Transport>> {
    let start = Instant::now();
    let mut pause = Duration::from_millis(50);
    loop {
        match connector.open() {
            Ok(t) => return Ok(t),
            Err(e) if start.elapsed() >= wait => {
                return Err(e.within(&format!("camera did not re-enumerate within {wait:?}")));
            }
            Err(_) => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(500));
            }
        }
    }
}

/// Read a group.
pub fn get<G: Group>(hwm: &HwMonitor, query: Query) -> Result<G> {
    let p = hwm
        .execute(&Command::new(opcode::GET_ADV, [G::ID, query as u32, 0, 0]))
        .map_err(|e| e.within(&format!("GET_ADV {}", G::NAME)))?;
    G::decode(&p).map_err(|e| Error::parse(format!("GET_ADV {}", G::NAME), e))
}

/// Write a group, then wait [`SET_SETTLE`].
pub fn set<G: Group>(hwm: &HwMonitor, value: &G) -> Result<()> {
    let cmd = Command { opcode: opcode::SET_ADV, params: [G::ID, 0, 0, 0], data: value.encode() };
    hwm.execute(&cmd).map_err(|e| e.within(&format!("SET_ADV {}", G::NAME)))?;
    std::thread::sleep(SET_SETTLE);
    Ok(())
}

/// A field of [`DepthTable`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthTableField {
    /// `depthUnits`: micrometres per Z16 step.
    DepthUnits,
    /// `depthClampMin`: the nearest depth reported, in depth units.
    ClampMin,
    /// `depthClampMax`: the farthest depth reported, in depth units.
    ClampMax,
    /// `disparityMode`: 0 depth, 1 disparity in the Z16 stream.
    DisparityMode,
    /// `disparityShift`: pixels added to every disparity (moves the range nearer).
    DisparityShift,
}

impl DepthTableField {
    /// Every field, in the table's order.
    pub const ALL: [DepthTableField; 5] = [
        DepthTableField::DepthUnits,
        DepthTableField::ClampMin,
        DepthTableField::ClampMax,
        DepthTableField::DisparityMode,
        DepthTableField::DisparityShift,
    ];

    /// The name brickseg's messages use.
    pub fn name(self) -> &'static str {
        match self {
            DepthTableField::DepthUnits => "depth_units",
            DepthTableField::ClampMin => "clamp_min",
            DepthTableField::ClampMax => "clamp_max",
            DepthTableField::DisparityMode => "disparity_mode",
            DepthTableField::DisparityShift => "disparity_shift",
        }
    }

    /// The field's value in `t`.
    pub fn of(self, t: &DepthTable) -> i64 {
        match self {
            DepthTableField::DepthUnits => t.depth_units.into(),
            DepthTableField::ClampMin => t.depth_clamp_min.into(),
            DepthTableField::ClampMax => t.depth_clamp_max.into(),
            DepthTableField::DisparityMode => t.disparity_mode.into(),
            DepthTableField::DisparityShift => t.disparity_shift.into(),
        }
    }
}

/// A depth-table field outside the range the device reports (GET_ADV modes 1 and 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutOfRange {
    /// Which field.
    pub field: DepthTableField,
    /// The value asked for.
    pub value: i64,
    /// The device's minimum for the field (GET_ADV mode 1).
    pub min: i64,
    /// The device's maximum for the field (GET_ADV mode 2).
    pub max: i64,
}

/// The first field of `t` outside the device's range, asking the device for its minimum and
/// maximum tables; `None` when every field fits.
pub fn outside_device_range(hwm: &HwMonitor, t: &DepthTable) -> Result<Option<OutOfRange>> {
    let min: DepthTable = get(hwm, Query::Min)?;
    let max: DepthTable = get(hwm, Query::Max)?;
    Ok(DepthTableField::ALL.into_iter().find_map(|field| {
        let (value, min, max) = (field.of(t), field.of(&min), field.of(&max));
        (!(min..=max).contains(&value)).then_some(OutOfRange { field, value, min, max })
    }))
}

/// The visual presets brickseg can write (`rs2_rs400_visual_preset`; values from librealsense
/// `src/ds/advanced_mode/presets.cpp`, `../shared/d435-protocol.md` section 6.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// `default_430`: the D435 default.
    Default,
    /// `high_accuracy`: fewer, more confident depth pixels.
    HighAccuracy,
}

/// One group's value in a preset.
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)]
pub enum GroupValue {
    DepthControl(DepthControl),
    Rsm(Rsm),
    RauSupportVector(RauSupportVector),
    ColorControl(ColorControl),
    RauColorThresholds(RauColorThresholds),
    SloColorThresholds(SloColorThresholds),
    SloPenalty(SloPenalty),
    Hdad(Hdad),
    ColorCorrection(ColorCorrection),
    AeControl(AeControl),
    Census(Census),
}

impl GroupValue {
    fn write(&self, hwm: &HwMonitor) -> Result<()> {
        match self {
            GroupValue::DepthControl(g) => set(hwm, g),
            GroupValue::Rsm(g) => set(hwm, g),
            GroupValue::RauSupportVector(g) => set(hwm, g),
            GroupValue::ColorControl(g) => set(hwm, g),
            GroupValue::RauColorThresholds(g) => set(hwm, g),
            GroupValue::SloColorThresholds(g) => set(hwm, g),
            GroupValue::SloPenalty(g) => set(hwm, g),
            GroupValue::Hdad(g) => set(hwm, g),
            GroupValue::ColorCorrection(g) => set(hwm, g),
            GroupValue::AeControl(g) => set(hwm, g),
            GroupValue::Census(g) => set(hwm, g),
        }
    }
}

impl Preset {
    /// The groups this preset writes, in librealsense's order (depth groups first: DepthControl,
    /// Rsm, RauSupportVector, Hdad, ColorCorrection, AE, Census; then ColorControl,
    /// RauColorThresholds, SloColorThresholds, SloPenalty). High Accuracy leaves colour
    /// correction and AE as they are. The depth table is not part of any preset here: it is
    /// [`DepthConfig`](crate::depth_config::DepthConfig)'s, written afterwards.
    pub fn groups(self) -> Vec<GroupValue> {
        use GroupValue as G;
        match self {
            Preset::Default => vec![
                G::DepthControl(DepthControl {
                    plus_increment: 10,
                    minus_decrement: 10,
                    deep_sea_median_threshold: 500,
                    score_thresh_a: 1,
                    score_thresh_b: 2047,
                    texture_difference_threshold: 0,
                    texture_count_threshold: 0,
                    deep_sea_second_peak_threshold: 325,
                    deep_sea_neighbor_threshold: 7,
                    lr_agree_threshold: 24,
                }),
                G::Rsm(Rsm { rsm_bypass: 0, diff_thresh: 4.0, slo_rau_diff_thresh: 1.0, remove_thresh: 63 }),
                G::RauSupportVector(RauSupportVector {
                    min_west: 1,
                    min_east: 1,
                    min_we_sum: 3,
                    min_north: 1,
                    min_south: 1,
                    min_ns_sum: 3,
                    u_shrink: 3,
                    v_shrink: 1,
                }),
                G::Hdad(Hdad { lambda_census: 26.0, lambda_ad: 800.0, ignore_sad: 0 }),
                G::ColorCorrection(ColorCorrection {
                    c1: 0.298828,
                    c2: 0.293945,
                    c3: 0.293945,
                    c4: 0.114258,
                    ..Default::default()
                }),
                G::AeControl(AeControl { mean_intensity_set_point: 1536 }),
                G::Census(Census { u_diameter: 9, v_diameter: 9 }),
                G::ColorControl(ColorControl::default()),
                G::RauColorThresholds(RauColorThresholds { red: 51, green: 51, blue: 51 }),
                G::SloColorThresholds(SloColorThresholds { red: 72, green: 72, blue: 72 }),
                G::SloPenalty(SloPenalty {
                    k1: 60,
                    k2: 342,
                    k1_mod1: 105,
                    k2_mod1: 190,
                    k1_mod2: 70,
                    k2_mod2: 130,
                }),
            ],
            Preset::HighAccuracy => vec![
                G::DepthControl(DepthControl {
                    plus_increment: 2,
                    minus_decrement: 25,
                    deep_sea_median_threshold: 796,
                    score_thresh_a: 4,
                    score_thresh_b: 2893,
                    texture_difference_threshold: 1722,
                    texture_count_threshold: 0,
                    deep_sea_second_peak_threshold: 647,
                    deep_sea_neighbor_threshold: 108,
                    lr_agree_threshold: 10,
                }),
                G::Rsm(Rsm {
                    rsm_bypass: 0,
                    diff_thresh: 1.65625,
                    slo_rau_diff_thresh: 0.785714,
                    remove_thresh: 136,
                }),
                G::RauSupportVector(RauSupportVector {
                    min_west: 2,
                    min_east: 6,
                    min_we_sum: 12,
                    min_north: 3,
                    min_south: 2,
                    min_ns_sum: 7,
                    u_shrink: 3,
                    v_shrink: 0,
                }),
                G::Hdad(Hdad { lambda_census: 6.0, lambda_ad: 751.0, ignore_sad: 0 }),
                G::Census(Census { u_diameter: 9, v_diameter: 9 }),
                G::ColorControl(ColorControl { disable_slo_right_color: 1, ..Default::default() }),
                G::RauColorThresholds(RauColorThresholds { red: 1007, green: 578, blue: 803 }),
                G::SloColorThresholds(SloColorThresholds { red: 30, green: 15, blue: 13 }),
                G::SloPenalty(SloPenalty {
                    k1: 155,
                    k2: 190,
                    k1_mod1: 160,
                    k2_mod1: 507,
                    k1_mod2: 59,
                    k2_mod2: 493,
                }),
            ],
        }
    }
}

/// Write a preset's groups.
pub fn apply_preset(hwm: &HwMonitor, preset: Preset) -> Result<()> {
    for g in preset.groups() {
        g.write(hwm).map_err(|e| e.within(&format!("preset {preset:?}")))?;
    }
    Ok(())
}

/// Check an encoded group's length (firmware side, for the simulator).
pub fn check_group_len(id: u32, len: usize) -> Result<(), ParseError> {
    let size = match id {
        0 => DepthControl::SIZE,
        1 => Rsm::SIZE,
        2 => RauSupportVector::SIZE,
        3 => ColorControl::SIZE,
        4 => RauColorThresholds::SIZE,
        5 => SloColorThresholds::SIZE,
        6 => SloPenalty::SIZE,
        7 => Hdad::SIZE,
        8 => ColorCorrection::SIZE,
        9 => DepthTable::SIZE,
        10 => AeControl::SIZE,
        11 => Census::SIZE,
        12 => 4,
        _ => {
            return Err(ParseError::new(
                "advanced-mode group",
                0,
                ParseProblem::BadValue { field: "group id", value: id.into(), reason: "no such group" },
            ));
        }
    };
    if len != size {
        return Err(ParseError::new(
            "advanced-mode group",
            0,
            ParseProblem::BadLength { field: "data", value: len, expected: size.to_string() },
        ));
    }
    Ok(())
}
