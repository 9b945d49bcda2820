//! Synthetic D435 brick-wall sessions: colour, depth and exact ground truth, from a seed.
//!
//! Why: there is no camera on the build machines and no public labelled close-range wall data,
//! so tests, training and benchmarks run on generated sessions. They are only useful if they
//! look like the camera's output, so the generator models the scene *and* the sensor:
//!
//! - **Scene** ([`wall`]): bricks 228 x 54 mm (paper), headers 102.5 mm, in running, stack,
//!   Flemish or English bond; joints 5-22 mm (8-14 on the paper's walls); mortar recessed 2-10 mm, raked or concave;
//!   rounded and chipped edges; bricks slightly proud, tilted and skewed.
//! - **Rig**: the depth camera (left IR imager) 100-250 mm from the wall, tilted up to 10 deg,
//!   moving along the wall a few mm per frame. The colour camera sits at the inverse of the
//!   depth-to-colour extrinsic (about 15 mm to the side, 0.3 deg rotated), so depth and colour
//!   see the wall from different points and aligning them is real work.
//! - **Colour** ([`render`], [`texture`]): every colour pixel is ray-cast through the colour
//!   intrinsics *including* the inverse Brown-Conrady distortion ([`camera`]) onto the height
//!   field, so colour and mask agree exactly. Lambert shading with ambient occlusion and
//!   self-shadowing in the joints, optional soft cast shadow, vignetting, slight optical blur,
//!   exposure and white-balance drift, signal-dependent sensor noise, sRGB encoding.
//! - **Depth** ([`depth`]): ray-cast from the depth camera's own viewpoint; the D435 error
//!   model: disparity `d = f b / z` (paper eq. 4), smoothed over the matching window,
//!   sub-pixel disparity noise (so depth noise grows with z^2), 1/32 px disparity steps,
//!   quantised to 100 um units; invalid where the right imager cannot see the point (the left
//!   band, paper eq. 3, and occlusion inside joints), at steep depth edges, on dark spots, and
//!   outside the disparity-shift-86 window and the depth clamp.
//! - **Ground truth**: the mask is the material where each colour pixel's ray meets the
//!   surface (1 brick, 0 mortar). Brick sides seen obliquely and chipped brick are brick.
//!
//! Determinism: a frame is a pure function of (scenario, seed, index). Everything is computed
//! with IEEE `+ - * / sqrt` ([`detmath`] replaces libm), hashes instead of stateful generators
//! ([`noise`]), and rows are split across threads without any cross-row reduction, so the
//! thread count cannot change a bit (tested). Rendering frame k never depends on earlier frames.
//!
//! Cost: about 2.4 G instructions per frame pair (valgrind/callgrind, red-clean), i.e. roughly
//! 0.4 s on one core and half that on two; `cargo bench --bench synth` prints the figures.
//! Most of it is the ray casts (two per pixel pair, ~4-5 surface probes each).

pub mod camera;
mod depth;
mod detmath;
mod noise;
pub mod photo;
mod render;
mod texture;
mod wall;

pub use wall::{JointTruth, TruthKind};

use thiserror::Error;

use crate::frame::{
    CameraSettings, DepthTable, DeviceInfo, DistortionModel, Extrinsics, Frame, Intrinsics, MASK_IGNORE,
    PixelFormat, StreamDescription, StreamInfo, UsbSpeed,
};

/// Version of the generator's model. Bump it whenever the same (scenario, seed) would render
/// different bytes, so captures carry which model made them (provenance key `synth_version`).
/// 2: nine more scenarios (other brick and mortar colours, painted walls, 6 and 20 mm joints)
/// and the corner grime of raked joints read from an exact distance (see `wall::E_OUT_EXACT_MM`).
pub const SYNTH_VERSION: u32 = 2;

/// Names of the built-in scenarios, for [`Scenario::by_name`].
pub const SCENARIOS: &[&str] = &[
    "red-clean",
    "shadow",
    "multicolor",
    "dirty-mortar",
    "near",
    "far",
    "tilted",
    "purple-brown",
    "yellow-stock",
    "dark-fired",
    "grey-brick",
    "tan-dark-mortar",
    "painted",
    "green-stained",
    "thin-joints",
    "wide-joints",
];

/// The scenarios of the first generator model, the ones the shipped depth bundle was trained on.
pub const PAPER_SCENARIOS: &[&str] =
    &["red-clean", "shadow", "multicolor", "dirty-mortar", "near", "far", "tilted"];

/// Stream size: the paper's 848x480 for both streams.
pub const WIDTH: u32 = 848;
pub const HEIGHT: u32 = 480;
/// Frame rate of the generated session (device timestamps are spaced by 1/30 s).
pub const FPS: u32 = 30;
/// Stereo baseline in mm (paper: b = 50.27 mm).
pub const BASELINE_MM: f64 = 50.27;
/// Depth units in micrometres per Z16 step: brickseg's depth table (the author's setting,
/// paper-method.md), as the camera layer configures it.
pub const DEPTH_UNITS_UM: u32 = uvc::depth_config::DEPTH_UNITS_UM;
/// Disparity shift (the author's setting; moves the valid range to about 100-246 mm).
pub const DISPARITY_SHIFT: u32 = uvc::DISPARITY_SHIFT;
/// Number of disparities the D4 ASIC searches (paper: MinZ = f b / (126 + shift)).
pub const DISPARITY_SEARCH: u32 = 126;
/// Depth clamp in Z16 units (the author's setting: 100..246 mm at 100 um).
pub const DEPTH_CLAMP: (i32, i32) = uvc::depth_config::CLAMP;

/// Errors of the generator.
#[derive(Debug, Error, PartialEq)]
pub enum SynthError {
    #[error("unknown scenario {name:?}; known scenarios: {}", SCENARIOS.join(", "))]
    UnknownScenario { name: String },
    #[error("scenario {scenario:?}: parameter {parameter} = {value} is outside {range}")]
    OutOfRange { scenario: String, parameter: &'static str, value: f64, range: &'static str },
}

/// Brick bonds (laying patterns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bond {
    /// Stretchers only, each course offset by half a brick.
    Running,
    /// Stretchers only, joints aligned (stack bond).
    Stack,
    /// Stretcher and header alternating in each course.
    Flemish,
    /// Courses of stretchers and courses of headers alternating.
    English,
}

/// Finish of the mortar joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointProfile {
    /// Raked out: flat, recessed.
    Raked,
    /// Tooled concave ("bucket handle"): deepest in the middle.
    Concave,
}

/// Brick colour families (the sRGB values are in [`texture`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Palette {
    Red,
    Orange,
    Brown,
    /// Blended wall: reds, yellow stock, grey and dark-fired bricks.
    Multicolor,
    /// Purple-brown and plum (Staffordshire-like engineering bricks), often greyish.
    Purple,
    /// Dark-fired ("blue") bricks: near-black greys and browns.
    DarkFired,
    /// Buff and yellow stock bricks.
    Yellow,
    /// Tan and light brown.
    Tan,
    /// Grey bricks (concrete and grey-fired).
    Grey,
    /// Bricks and joints under one coat of off-white masonry paint (the mortar colour should be
    /// the paint's too: only shading and texture tell them apart).
    Painted,
}

/// A soft cast shadow over part of the frame (paper: recording b, shadow on the right).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CastShadow {
    /// Where the shadow edge crosses the colour image's centre row, as a fraction of the width
    /// from the left (the shadow lies to the right of the edge).
    pub edge_frac: f64,
    /// Slant of the edge: mm of x per mm of y.
    pub slope: f64,
    /// Width of the penumbra on the wall, mm.
    pub penumbra_mm: f64,
    /// Fraction of the direct light blocked (0..1).
    pub darkness: f64,
}

/// All parameters of a scenario. Units: mm and degrees. Seeds change the wall (layout jitter,
/// colours, texture) and the noise, not these parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Scenario name (recorded in the provenance).
    pub name: String,
    /// Laying pattern.
    pub bond: Bond,
    /// Mortar finish.
    pub joint_profile: JointProfile,
    /// Perpendicular distance from the depth camera to the wall face plane, mm (100..250).
    pub distance_mm: f64,
    /// Rig pitch (about the camera x axis, positive looks down), degrees (|.| <= 10).
    pub pitch_deg: f64,
    /// Rig yaw (about the camera y axis), degrees (|.| <= 10).
    pub yaw_deg: f64,
    /// Rig roll (about the optical axis), degrees (|.| <= 5).
    pub roll_deg: f64,
    /// Travel along the wall per frame, mm (0..10).
    pub speed_mm_per_frame: f64,
    /// Nominal joint width, mm (5..22). Jitter and skew must leave a brick inside its slot:
    /// `joint_jitter_mm + skew reach + 0.6 < joint_mm / 2` (see [`Scenario::validate`]).
    pub joint_mm: f64,
    /// Per-edge jitter of brick footprints, +- mm (0..2); joints vary by twice this.
    pub joint_jitter_mm: f64,
    /// Mortar recess behind the brick faces, (min, max) mm, within 1..12.
    pub recess_mm: (f64, f64),
    /// Largest amount a brick stands proud of the wall plane, mm (0..3).
    pub proud_mm: f64,
    /// Largest in-plane skew of a brick, degrees (0..1).
    pub skew_deg: f64,
    /// Edge rounding radius range, mm, within 0.3..4.
    pub edge_radius_mm: (f64, f64),
    /// How chipped the edges are, 0..1.
    pub chipping: f64,
    /// Brick colours.
    pub palette: Palette,
    /// Mortar colour (sRGB).
    pub mortar_srgb: [u8; 3],
    /// Dirt in the mortar, 0..1.
    pub mortar_dirt: f64,
    /// Wall-scale stains, 0..1.
    pub stains: f64,
    /// Efflorescence (white salt bloom), 0..1.
    pub efflorescence: f64,
    /// Soot deposits, 0..1.
    pub soot: f64,
    /// Angle between the direct light and the wall plane, degrees (5..90).
    pub sun_elevation_deg: f64,
    /// Direction towards the light within the wall plane, degrees: 0 = right, -90 = up.
    pub sun_azimuth_deg: f64,
    /// Direct light strength (relative).
    pub sun: f64,
    /// Ambient (sky, bounce) light strength (relative).
    pub ambient: f64,
    /// Optional soft cast shadow.
    pub cast_shadow: Option<CastShadow>,
    /// Exposure: 1 maps a flat, unshadowed face to its albedo.
    pub exposure: f64,
    /// Frame-to-frame auto-exposure drift, +- fraction.
    pub exposure_drift: f64,
    /// White-balance drift of the red and blue gains, +- fraction.
    pub white_balance_drift: f64,
    /// Sensor noise scale (1 = the D435 colour imager in daylight, by eye).
    pub sensor_noise: f64,
    /// Optical blur, Gaussian sigma in colour pixels (0..2).
    pub blur_px: f64,
    /// Sub-pixel disparity noise, sigma in pixels (0..0.5). 0.06 px gives 0.11 mm at 200 mm.
    pub depth_noise_px: f64,
}

impl Scenario {
    /// The common base: a clean red running-bond wall 180 mm away in soft daylight.
    fn base(name: &str) -> Scenario {
        Scenario {
            name: name.to_string(),
            bond: Bond::Running,
            joint_profile: JointProfile::Raked,
            distance_mm: 180.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
            roll_deg: 0.0,
            speed_mm_per_frame: 2.0,
            joint_mm: 11.0,
            joint_jitter_mm: 1.5,
            recess_mm: (3.0, 7.0),
            proud_mm: 1.2,
            skew_deg: 0.4,
            edge_radius_mm: (0.8, 2.5),
            chipping: 0.4,
            palette: Palette::Red,
            mortar_srgb: [178, 172, 160],
            mortar_dirt: 0.05,
            stains: 0.2,
            efflorescence: 0.0,
            soot: 0.0,
            sun_elevation_deg: 40.0,
            sun_azimuth_deg: -115.0,
            sun: 0.8,
            ambient: 0.6,
            cast_shadow: None,
            exposure: 1.0,
            exposure_drift: 0.04,
            white_balance_drift: 0.02,
            sensor_noise: 1.0,
            blur_px: 0.6,
            depth_noise_px: 0.06,
        }
    }

    /// A built-in scenario by name (see [`SCENARIOS`]).
    pub fn by_name(name: &str) -> Result<Scenario, SynthError> {
        let mut s = Scenario::base(name);
        match name {
            "red-clean" => {}
            "shadow" => {
                s.distance_mm = 190.0;
                // Direct sun and a shadow over the right part, as in the paper's recording b:
                // about 4x less light in the shadow (linear).
                s.sun = 1.4;
                s.ambient = 0.2;
                s.sun_elevation_deg = 35.0;
                s.cast_shadow =
                    Some(CastShadow { edge_frac: 0.55, slope: 0.35, penumbra_mm: 22.0, darkness: 0.95 });
                s.exposure = 1.05;
            }
            "multicolor" => {
                s.bond = Bond::Flemish;
                s.palette = Palette::Multicolor;
                s.distance_mm = 200.0;
                s.joint_profile = JointProfile::Concave;
                s.mortar_srgb = [168, 164, 156];
                s.stains = 0.3;
                s.soot = 0.15;
            }
            "dirty-mortar" => {
                s.bond = Bond::English;
                s.palette = Palette::Brown;
                s.mortar_srgb = [150, 140, 124];
                s.mortar_dirt = 0.75;
                s.stains = 0.5;
                s.efflorescence = 0.35;
                s.soot = 0.3;
                s.chipping = 0.7;
                s.recess_mm = (2.0, 6.0);
                s.ambient = 0.75;
                s.sun = 0.5;
            }
            "near" => {
                s.distance_mm = 104.0;
                s.palette = Palette::Orange;
                s.speed_mm_per_frame = 1.0;
                s.mortar_srgb = [186, 180, 166];
            }
            "far" => {
                s.distance_mm = 238.0;
                s.bond = Bond::Stack;
                s.joint_profile = JointProfile::Concave;
                s.recess_mm = (3.0, 8.0);
                s.speed_mm_per_frame = 3.0;
            }
            "tilted" => {
                s.distance_mm = 170.0;
                s.pitch_deg = 8.0;
                s.yaw_deg = -6.0;
                s.roll_deg = 1.5;
                s.recess_mm = (4.0, 9.0);
            }
            "purple-brown" => {
                // Greyish purple-brown bricks beside grey mortar: close in hue, apart mostly in
                // lightness.
                s.palette = Palette::Purple;
                s.bond = Bond::English;
                s.mortar_srgb = [150, 148, 144];
                s.mortar_dirt = 0.25;
                s.stains = 0.35;
                s.distance_mm = 210.0;
            }
            "yellow-stock" => {
                // Buff bricks in cream mortar: the mortar is lighter, but both are yellow.
                s.palette = Palette::Yellow;
                s.bond = Bond::Flemish;
                s.mortar_srgb = [212, 200, 170];
                s.joint_mm = 9.0;
                s.soot = 0.2;
                s.stains = 0.3;
            }
            "dark-fired" => {
                // Near-black bricks in white mortar, in hard sun.
                s.palette = Palette::DarkFired;
                s.mortar_srgb = [216, 214, 206];
                s.sun = 1.3;
                s.ambient = 0.35;
                s.sun_elevation_deg = 25.0;
                s.distance_mm = 160.0;
            }
            "grey-brick" => {
                // Grey bricks in lighter, slightly warmer grey mortar; the joints' shade darkens
                // the mortar towards the bricks' grey.
                s.palette = Palette::Grey;
                s.bond = Bond::Stack;
                s.mortar_srgb = [196, 192, 184];
                s.mortar_dirt = 0.15;
                s.distance_mm = 200.0;
            }
            "tan-dark-mortar" => {
                // Tan bricks in dark (soot or black) mortar: mortar darker than brick.
                s.palette = Palette::Tan;
                s.mortar_srgb = [74, 70, 66];
                s.joint_mm = 8.0;
                s.joint_jitter_mm = 1.0;
                s.distance_mm = 230.0;
            }
            "painted" => {
                // One coat of off-white paint over bricks and joints: only shading, relief and
                // texture separate them. Low sun makes the joints' shadows.
                s.palette = Palette::Painted;
                s.mortar_srgb = [214, 212, 204];
                s.mortar_dirt = 0.1;
                s.stains = 0.15;
                s.sun_elevation_deg = 20.0;
                s.sun = 1.1;
                s.ambient = 0.4;
                s.exposure = 0.8;
            }
            "green-stained" => {
                // Red bricks, mortar stained green by algae on a damp wall, under a cast shadow.
                s.mortar_srgb = [118, 130, 100];
                s.mortar_dirt = 0.45;
                s.stains = 0.5;
                s.efflorescence = 0.15;
                s.cast_shadow =
                    Some(CastShadow { edge_frac: 0.35, slope: -0.5, penumbra_mm: 40.0, darkness: 0.7 });
                s.white_balance_drift = 0.08;
            }
            "thin-joints" => {
                // 6 mm joints seen from 240 mm: joints 12-16 colour pixels wide, blurred.
                s.palette = Palette::Orange;
                s.joint_mm = 6.0;
                s.joint_jitter_mm = 0.8;
                s.skew_deg = 0.3;
                s.edge_radius_mm = (0.5, 1.5);
                s.distance_mm = 240.0;
                s.blur_px = 1.2;
                s.mortar_srgb = [196, 190, 178];
            }
            "wide-joints" => {
                // 20 mm joints of dark, dirty mortar seen from 110 mm, slightly out of focus.
                s.palette = Palette::Brown;
                s.joint_mm = 20.0;
                s.distance_mm = 110.0;
                s.mortar_srgb = [128, 122, 112];
                s.mortar_dirt = 0.5;
                s.recess_mm = (3.0, 10.0);
                s.blur_px = 1.5;
                s.sensor_noise = 2.0;
            }
            _ => return Err(SynthError::UnknownScenario { name: name.to_string() }),
        }
        Ok(s)
    }

    /// Checks every parameter against the range the generator supports (see the field docs).
    pub fn validate(&self) -> Result<(), SynthError> {
        let checks: [(&'static str, f64, f64, f64, &'static str); 22] = [
            ("distance_mm", self.distance_mm, 100.0, 250.0, "100..=250"),
            ("pitch_deg", self.pitch_deg, -10.0, 10.0, "-10..=10"),
            ("yaw_deg", self.yaw_deg, -10.0, 10.0, "-10..=10"),
            ("roll_deg", self.roll_deg, -5.0, 5.0, "-5..=5"),
            ("speed_mm_per_frame", self.speed_mm_per_frame, 0.0, 10.0, "0..=10"),
            ("joint_mm", self.joint_mm, 5.0, 22.0, "5..=22"),
            ("joint_jitter_mm", self.joint_jitter_mm, 0.0, 2.0, "0..=2"),
            ("recess_mm.0", self.recess_mm.0, 1.0, 12.0, "1..=12"),
            ("recess_mm.1", self.recess_mm.1, self.recess_mm.0, 12.0, "recess_mm.0..=12"),
            ("proud_mm", self.proud_mm, 0.0, 3.0, "0..=3"),
            ("skew_deg", self.skew_deg, 0.0, 1.0, "0..=1"),
            ("edge_radius_mm.0", self.edge_radius_mm.0, 0.3, 4.0, "0.3..=4"),
            ("edge_radius_mm.1", self.edge_radius_mm.1, self.edge_radius_mm.0, 4.0, "edge_radius_mm.0..=4"),
            ("chipping", self.chipping, 0.0, 1.0, "0..=1"),
            ("mortar_dirt", self.mortar_dirt, 0.0, 1.0, "0..=1"),
            ("stains", self.stains, 0.0, 1.0, "0..=1"),
            ("efflorescence", self.efflorescence, 0.0, 1.0, "0..=1"),
            ("soot", self.soot, 0.0, 1.0, "0..=1"),
            ("sun_elevation_deg", self.sun_elevation_deg, 5.0, 90.0, "5..=90"),
            ("exposure", self.exposure, 0.1, 4.0, "0.1..=4"),
            ("blur_px", self.blur_px, 0.0, 2.0, "0..=2"),
            ("depth_noise_px", self.depth_noise_px, 0.0, 0.5, "0..=0.5"),
        ];
        for (parameter, value, lo, hi, range) in checks {
            if !(value.is_finite() && value >= lo && value <= hi) {
                return Err(SynthError::OutOfRange { scenario: self.name.clone(), parameter, value, range });
            }
        }
        let more: [(&'static str, f64, f64, f64, &'static str); 6] = [
            ("sun", self.sun, 0.0, 10.0, "0..=10"),
            ("ambient", self.ambient, 0.01, 10.0, "0.01..=10"),
            ("exposure_drift", self.exposure_drift, 0.0, 0.5, "0..=0.5"),
            ("white_balance_drift", self.white_balance_drift, 0.0, 0.3, "0..=0.3"),
            ("sensor_noise", self.sensor_noise, 0.0, 10.0, "0..=10"),
            ("sun_azimuth_deg", self.sun_azimuth_deg, -360.0, 360.0, "-360..=360"),
        ];
        for (parameter, value, lo, hi, range) in more {
            if !(value.is_finite() && value >= lo && value <= hi) {
                return Err(SynthError::OutOfRange { scenario: self.name.clone(), parameter, value, range });
            }
        }
        let room = self.joint_mm / 2.0 - joint_reach_mm(self.skew_deg) - SLOT_MARGIN_MM;
        if self.joint_jitter_mm >= room {
            return Err(SynthError::OutOfRange {
                scenario: self.name.clone(),
                parameter: "joint_jitter_mm",
                value: self.joint_jitter_mm,
                range: "below joint_mm / 2 - skew reach - 0.6 (bricks must stay in their slots)",
            });
        }
        if let Some(cs) = &self.cast_shadow {
            for (parameter, value, lo, hi, range) in [
                ("cast_shadow.edge_frac", cs.edge_frac, -1.0, 2.0, "-1..=2"),
                ("cast_shadow.slope", cs.slope, -5.0, 5.0, "-5..=5"),
                ("cast_shadow.penumbra_mm", cs.penumbra_mm, 0.5, 200.0, "0.5..=200"),
                ("cast_shadow.darkness", cs.darkness, 0.0, 1.0, "0..=1"),
            ] {
                if !(value.is_finite() && value >= lo && value <= hi) {
                    return Err(SynthError::OutOfRange {
                        scenario: self.name.clone(),
                        parameter,
                        value,
                        range,
                    });
                }
            }
        }
        Ok(())
    }
}

/// The paper's colour intrinsics at 848x480 (one unit's calibration, paper-method.md),
/// inverse Brown-Conrady as the D435 colour stream reports it.
pub fn color_intrinsics() -> Intrinsics {
    Intrinsics {
        width: WIDTH,
        height: HEIGHT,
        fx: 600.13,
        fy: 599.74,
        ppx: 421.09,
        ppy: 244.27,
        model: DistortionModel::InverseBrownConrady,
        coeffs: [0.10588, -0.03982, -0.00062, 0.00163, -0.58355],
    }
}

/// The paper's left-IR (depth) intrinsics at 848x480. The D435 depth stream reports
/// Brown-Conrady with zero coefficients (rectified images).
pub fn depth_intrinsics() -> Intrinsics {
    Intrinsics {
        width: WIDTH,
        height: HEIGHT,
        fx: 424.20,
        fy: 425.42,
        ppx: 422.82,
        ppy: 234.53,
        model: DistortionModel::BrownConrady,
        coeffs: [0.0; 5],
    }
}

/// Depth-to-colour extrinsics: 0.3 deg about y and 0.1 deg about x, translation
/// (15.0, 0.1, 0.3) mm, the size of a real D435's (and of `../shared/reference`'s align set).
pub fn depth_to_color() -> Extrinsics {
    let r = camera::mul(&camera::rot_y(detmath::rad(0.3)), &camera::rot_x(detmath::rad(0.1)));
    let mut rotation = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            rotation[3 * i + j] = r[i][j] as f32;
        }
    }
    Extrinsics { rotation, translation: [0.0150, 0.0001, 0.0003] }
}

/// Travel wraps after this many frames (200 m at 2 mm/frame) so wall coordinates stay small
/// enough for full f64 precision in the texture lattices.
const TRAVEL_WRAP: u32 = 100_000;

/// Pose of the rig for one frame: depth camera to wall rotation and origin (mm).
#[derive(Debug, Clone, Copy)]
pub(crate) struct RigPose {
    pub r_wd: camera::Mat3,
    pub o_d: [f64; 3],
}

/// The colour camera's pose from the rig's: `p_colour = R p_depth + t`, so colour-to-wall is
/// `R_wd R^T` and the colour centre is `o_d - R_wd R^T t` (t in mm).
pub(crate) fn colour_pose(pose: &RigPose, e: &Extrinsics) -> (camera::Mat3, [f64; 3]) {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = e.rotation[3 * i + j] as f64;
        }
    }
    let t = e.translation.map(|v| v as f64 * 1000.0);
    let r_wc = camera::mul(&pose.r_wd, &camera::transpose(&r));
    let off = camera::apply(&r_wc, t);
    (r_wc, [pose.o_d[0] - off[0], pose.o_d[1] - off[1], pose.o_d[2] - off[2]])
}

/// The generator of one scenario and seed.
pub struct Generator {
    scenario: Scenario,
    seed: u64,
    wall: wall::Wall,
    texture: texture::Texture,
    description: StreamDescription,
    /// Undistorted normalised ray of every colour pixel (fixed for the session).
    color_rays: Vec<[f64; 2]>,
    /// Colour pixels where the distortion polynomial folds over (see [`fold_mask`]).
    color_fold: Vec<bool>,
    color: render::ColorScratch,
    depth: depth::DepthScratch,
    threads: usize,
    start: [f64; 2],
}

impl Generator {
    /// A generator for `scenario` (parameters outside [`Scenario::validate`]'s ranges are
    /// clamped into them) and `seed`.
    pub fn new(scenario: &Scenario, seed: u64) -> Generator {
        let scenario = clamp_scenario(scenario);
        let wall = wall::Wall::new(&scenario, seed);
        let texture = texture::Texture::new(&scenario, seed);
        let ci = color_intrinsics();
        let mut color_rays = Vec::with_capacity((WIDTH * HEIGHT) as usize);
        for v in 0..HEIGHT {
            for u in 0..WIDTH {
                color_rays.push(camera::deproject(&ci, [u as f64, v as f64]));
            }
        }
        let color_fold = fold_mask(&ci);
        let description = describe(&scenario, seed);
        let h = noise::derive(seed, "start");
        // Start somewhere on a 2 m x 1 m patch of wall, so seeds see different bricks.
        let start = [2000.0 * noise::byte(h, 0) + 8.0 * noise::byte(h, 1), 1000.0 * noise::byte(h, 2)];
        let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).min(8);
        Generator {
            scenario,
            seed,
            wall,
            texture,
            description,
            color_rays,
            color_fold,
            color: render::ColorScratch::default(),
            depth: depth::DepthScratch::default(),
            threads,
            start,
        }
    }

    /// The stream description of the session (identical for every frame).
    pub fn description(&self) -> StreamDescription {
        self.description.clone()
    }

    /// The scenario in force (after clamping).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Sets the number of worker threads (1 = the plain single-threaded path). The output does
    /// not depend on it.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.clamp(1, 64);
    }

    /// Perpendicular distance of the depth camera from the wall plane in frame `index` (mm).
    pub fn camera_distance_mm(&self, index: u32) -> f64 {
        -self.pose(index).o_d[2]
    }

    pub(crate) fn pose(&self, index: u32) -> RigPose {
        let sc = &self.scenario;
        let k = (index % TRAVEL_WRAP) as f64;
        let s = noise::derive(self.seed, "wobble");
        // Hand-held-like wobble would be wrong for a rail-mounted robot: slow drifts of
        // +-1.5 mm across, +-1 mm in distance and +-0.3 deg, over about 2 s (60 frames).
        let w = |lane: u64, amp: f64| amp * (2.0 * noise::value1(s ^ lane, k / 60.0) - 1.0);
        let rx = detmath::rad(sc.pitch_deg + w(1, 0.3));
        let ry = detmath::rad(sc.yaw_deg + w(2, 0.3));
        let rz = detmath::rad(sc.roll_deg + w(3, 0.2));
        let r_wd = camera::mul(&camera::rot_y(ry), &camera::mul(&camera::rot_x(-rx), &camera::rot_z(rz)));
        let o_d = [
            self.start[0] + sc.speed_mm_per_frame * k,
            self.start[1] + w(4, 1.5),
            -(sc.distance_mm + w(5, 1.0)),
        ];
        RigPose { r_wd, o_d }
    }

    /// Frame `index`'s colour camera pose: a point `p` in the colour camera's frame (mm) is
    /// at wall point `o + R p`.
    pub fn colour_to_wall(&self, index: u32) -> (camera::Mat3, [f64; 3]) {
        colour_pose(&self.pose(index), &self.description.depth_to_color)
    }

    /// A point of frame `index`'s colour camera frame (mm) in wall coordinates.
    pub fn wall_point(&self, index: u32, p: [f64; 3]) -> [f64; 3] {
        let (r, o) = self.colour_to_wall(index);
        let q = camera::apply(&r, p);
        [o[0] + q[0], o[1] + q[1], o[2] + q[2]]
    }

    /// The true joint of `kind` nearest `p`, a point of frame `index`'s colour camera frame (mm),
    /// taken straight onto the wall plane.
    pub fn joint_truth(&self, index: u32, kind: TruthKind, p: [f64; 3]) -> JointTruth {
        let q = self.wall_point(index, p);
        self.wall.joint_truth(kind, q[0], q[1])
    }

    /// Whether the wall at `p` (frame `index`'s colour camera frame, mm, taken straight onto the
    /// wall plane) is brick, as the ground-truth mask says: `Some` with the distance inside the
    /// brick's footprint (mm), `None` for mortar.
    pub fn brick_at(&self, index: u32, p: [f64; 3]) -> Option<f64> {
        let q = self.wall_point(index, p);
        let s = self.wall.surface(q[0], q[1]);
        s.is_brick.then_some(s.d_in.max(0.0))
    }

    /// Renders frame `index` into `frame`: depth (Z16), colour (RGB8), mask (in the colour
    /// frame), counter and timestamps. The same (scenario, seed, index) always gives the same
    /// bytes, whatever was rendered before.
    pub fn render(&mut self, index: u32, frame: &mut Frame) {
        let pose = self.pose(index);
        // Cache the bricks both cameras can see: the depth camera's field of view is 90 x 59 deg
        // (fx 424 at 848x480), plus up to 10 deg of tilt and the wobble: tan(55 deg) = 1.43 and
        // tan(40 deg) = 0.84 of the distance, with margin.
        let dist = -pose.o_d[2];
        let (hx, hy) = (1.6 * dist + 60.0, 1.0 * dist + 60.0);
        self.wall.prepare(pose.o_d[0] - hx, pose.o_d[0] + hx, pose.o_d[1] - hy, pose.o_d[1] + hy);
        let n = (WIDTH * HEIGHT) as usize;
        frame.counter = index as u64;
        // 30 fps: frame k at k/30 s, in whole microseconds.
        frame.device_timestamp_us = index as u64 * 1_000_000 / FPS as u64;
        // No host clock in a generated session (Frame's convention: 0 = unknown).
        frame.host_timestamp_us = 0;
        frame.metadata = None;
        frame.color.resize(n * 3, 0);
        let mask = frame.mask.get_or_insert_with(Vec::new);
        mask.resize(n, 0);
        frame.depth.resize(n, 0);
        let ctx = render::ColorContext {
            scenario: &self.scenario,
            wall: &self.wall,
            texture: &self.texture,
            rays: &self.color_rays,
            pose,
            extrinsics: &self.description.depth_to_color,
            seed: self.seed,
            index,
            threads: self.threads,
        };
        render::render_color(&ctx, &mut self.color, &mut frame.color, mask);
        for (m, &fold) in mask.iter_mut().zip(self.color_fold.iter()) {
            if fold {
                *m = MASK_IGNORE;
            }
        }
        let dctx = depth::DepthContext {
            scenario: &self.scenario,
            wall: &self.wall,
            texture: &self.texture,
            intr: &self.description.depth_intrinsics,
            pose,
            seed: self.seed,
            index,
            threads: self.threads,
        };
        depth::render_depth(&dctx, &mut self.depth, &mut frame.depth);
    }
}

/// Colour pixels whose ray is not a faithful image of the scene: where the area scale of the
/// pixel-to-ray map (the Jacobian determinant of [`camera::deproject`]) falls below a quarter
/// of its value at the principal point. With the paper's coefficients (k3 = -0.58) the
/// polynomial stops growing at r^2 ~ 0.64, so the outermost ~15 px of each corner fold back
/// onto the scene: a real lens cannot do that, the polynomial is only fitted inside. These
/// pixels are marked [`MASK_IGNORE`] in the ground truth (the colour there is still rendered
/// through the same rays, so it is consistent, just not physical).
pub fn fold_mask(intr: &Intrinsics) -> Vec<bool> {
    let jac = |u: f64, v: f64| {
        let h = 0.5;
        let a = camera::deproject(intr, [u + h, v]);
        let b = camera::deproject(intr, [u - h, v]);
        let c = camera::deproject(intr, [u, v + h]);
        let d = camera::deproject(intr, [u, v - h]);
        let (jxx, jyx) = ((a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h));
        let (jxy, jyy) = ((c[0] - d[0]) / (2.0 * h), (c[1] - d[1]) / (2.0 * h));
        jxx * jyy - jxy * jyx
    };
    let j0 = jac(intr.ppx as f64, intr.ppy as f64);
    let mut out = Vec::with_capacity((intr.width * intr.height) as usize);
    for v in 0..intr.height {
        for u in 0..intr.width {
            out.push(jac(u as f64, v as f64) < 0.25 * j0);
        }
    }
    out
}

/// How far a brick outline wanders past its footprint rectangle (the wall's edge relief), mm.
const SLOT_MARGIN_MM: f64 = 0.6;

/// How far skew can swing a brick's corner towards a joint, mm (the wall's own bound).
fn joint_reach_mm(skew_deg: f64) -> f64 {
    (0.5 * (wall::STRETCHER_MM + wall::BRICK_HEIGHT_MM) + 4.0) * detmath::rad(skew_deg)
}

/// Clamps every parameter into the supported range (see [`Scenario::validate`]).
fn clamp_scenario(s: &Scenario) -> Scenario {
    let c = |v: f64, lo: f64, hi: f64| if v.is_finite() { v.clamp(lo, hi) } else { lo };
    let mut o = s.clone();
    o.distance_mm = c(s.distance_mm, 100.0, 250.0);
    o.pitch_deg = c(s.pitch_deg, -10.0, 10.0);
    o.yaw_deg = c(s.yaw_deg, -10.0, 10.0);
    o.roll_deg = c(s.roll_deg, -5.0, 5.0);
    o.speed_mm_per_frame = c(s.speed_mm_per_frame, 0.0, 10.0);
    o.joint_mm = c(s.joint_mm, 5.0, 22.0);
    o.joint_jitter_mm = c(s.joint_jitter_mm, 0.0, 2.0);
    o.recess_mm.0 = c(s.recess_mm.0, 1.0, 12.0);
    o.recess_mm.1 = c(s.recess_mm.1, o.recess_mm.0, 12.0);
    o.proud_mm = c(s.proud_mm, 0.0, 3.0);
    o.skew_deg = c(s.skew_deg, 0.0, 1.0);
    // What is left of half a joint for the jitter (validate's rule), less 0.05 mm.
    let room = o.joint_mm / 2.0 - joint_reach_mm(o.skew_deg) - SLOT_MARGIN_MM - 0.05;
    o.joint_jitter_mm = o.joint_jitter_mm.min(room.max(0.0));
    o.edge_radius_mm.0 = c(s.edge_radius_mm.0, 0.3, 4.0);
    o.edge_radius_mm.1 = c(s.edge_radius_mm.1, o.edge_radius_mm.0, 4.0);
    for v in [&mut o.chipping, &mut o.mortar_dirt, &mut o.stains, &mut o.efflorescence, &mut o.soot] {
        *v = c(*v, 0.0, 1.0);
    }
    o.sun_elevation_deg = c(s.sun_elevation_deg, 5.0, 90.0);
    o.sun_azimuth_deg = c(s.sun_azimuth_deg, -360.0, 360.0);
    o.sun = c(s.sun, 0.0, 10.0);
    o.ambient = c(s.ambient, 0.01, 10.0);
    o.exposure = c(s.exposure, 0.1, 4.0);
    o.exposure_drift = c(s.exposure_drift, 0.0, 0.5);
    o.white_balance_drift = c(s.white_balance_drift, 0.0, 0.3);
    o.sensor_noise = c(s.sensor_noise, 0.0, 10.0);
    o.blur_px = c(s.blur_px, 0.0, 2.0);
    o.depth_noise_px = c(s.depth_noise_px, 0.0, 0.5);
    if let Some(cs) = &mut o.cast_shadow {
        cs.edge_frac = c(cs.edge_frac, -1.0, 2.0);
        cs.slope = c(cs.slope, -5.0, 5.0);
        cs.penumbra_mm = c(cs.penumbra_mm, 0.5, 200.0);
        cs.darkness = c(cs.darkness, 0.0, 1.0);
    }
    o
}

fn describe(sc: &Scenario, seed: u64) -> StreamDescription {
    let stream = |format| StreamInfo { width: WIDTH, height: HEIGHT, format, fps: FPS };
    StreamDescription {
        device: DeviceInfo {
            model: "brickseg synth".to_string(),
            serial: format!("synth-{seed:016x}"),
            firmware: format!("synth-model-{SYNTH_VERSION}"),
            usb_speed: UsbSpeed::Super,
        },
        depth: stream(PixelFormat::Z16),
        color: stream(PixelFormat::Rgb8),
        depth_units_um: DEPTH_UNITS_UM as f32,
        depth_intrinsics: depth_intrinsics(),
        color_intrinsics: color_intrinsics(),
        depth_to_color: depth_to_color(),
        baseline_mm: BASELINE_MM as f32,
        settings: CameraSettings {
            preset: "synthetic".to_string(),
            depth_table: DepthTable {
                depth_units_um: DEPTH_UNITS_UM,
                depth_clamp_min: DEPTH_CLAMP.0,
                depth_clamp_max: DEPTH_CLAMP.1,
                disparity_shift: DISPARITY_SHIFT,
            },
            // The author's laser power (paper-method.md); the generator does not model it.
            laser_power_mw: Some(150.0),
        },
        provenance: vec![
            ("generator".to_string(), "brickseg synth".to_string()),
            ("scenario".to_string(), sc.name.clone()),
            ("seed".to_string(), seed.to_string()),
            ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ("synth_version".to_string(), SYNTH_VERSION.to_string()),
            ("depth_noise_px".to_string(), format!("{}", sc.depth_noise_px)),
        ],
    }
}

/// Splits `buf` (rows of `row_len` items) over `threads` scoped threads in contiguous row
/// blocks and calls `f(row, row_slice)` for every row. Rows are independent, so the result
/// does not depend on `threads`.
pub(crate) fn par_rows<T: Send>(
    buf: &mut [T],
    row_len: usize,
    threads: usize,
    f: impl Fn(usize, &mut [T]) + Sync,
) {
    let rows = buf.len() / row_len.max(1);
    if threads <= 1 || rows < 2 {
        for (r, row) in buf.chunks_mut(row_len).enumerate() {
            f(r, row);
        }
        return;
    }
    let per = rows.div_ceil(threads);
    std::thread::scope(|scope| {
        for (b, block) in buf.chunks_mut(per * row_len).enumerate() {
            let f = &f;
            scope.spawn(move || {
                for (r, row) in block.chunks_mut(row_len).enumerate() {
                    f(b * per + r, row);
                }
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_scenario_is_valid() {
        for name in SCENARIOS {
            let s = Scenario::by_name(name).unwrap();
            s.validate().unwrap();
            assert_eq!(clamp_scenario(&s), s, "{name} changes when clamped");
        }
    }

    #[test]
    fn unknown_scenario_lists_the_known_ones() {
        let e = Scenario::by_name("brick-moon").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("brick-moon"));
        for name in SCENARIOS {
            assert!(msg.contains(name), "{msg}");
        }
    }

    #[test]
    fn validate_names_the_bad_parameter() {
        let mut s = Scenario::by_name("near").unwrap();
        s.distance_mm = 40.0;
        match s.validate() {
            Err(SynthError::OutOfRange { parameter: "distance_mm", value, .. }) => assert_eq!(value, 40.0),
            other => panic!("unexpected {other:?}"),
        }
        s.distance_mm = f64::NAN;
        assert!(s.validate().is_err());
    }

    #[test]
    fn description_is_valid_and_carries_the_settings() {
        let g = Generator::new(&Scenario::by_name("red-clean").unwrap(), 9);
        let d = g.description();
        d.validate().unwrap();
        assert_eq!(d.device.model, "brickseg synth");
        assert_eq!(d.settings.depth_table.disparity_shift, 86);
        assert_eq!(d.provenance_value("scenario"), Some("red-clean"));
        assert_eq!(d.provenance_value("seed"), Some("9"));
        let t = d.depth_to_color.translation;
        assert!((t[0] - 0.015).abs() < 1e-6);
    }

    #[test]
    fn only_the_folded_corners_are_ignored() {
        let fold = fold_mask(&color_intrinsics());
        let n = fold.iter().filter(|&&f| f).count();
        // A few corner pixels, nothing in the middle or along the edge centres.
        assert!(n > 0 && n < 848 * 480 / 100, "{n} folded pixels");
        let at = |u: usize, v: usize| fold[v * 848 + u];
        assert!(at(0, 0) && at(847, 479));
        assert!(!at(424, 0) && !at(0, 240) && !at(424, 240));
        // The pinhole depth stream has no fold.
        assert!(fold_mask(&depth_intrinsics()).iter().all(|&f| !f));
    }

    #[test]
    fn par_rows_covers_every_row_once() {
        for threads in [1, 2, 3, 7] {
            let mut buf = vec![0usize; 13 * 5];
            par_rows(&mut buf, 5, threads, |r, row| row.iter_mut().for_each(|v| *v += r + 1));
            for (i, v) in buf.iter().enumerate() {
                assert_eq!(*v, i / 5 + 1);
            }
        }
    }
}
