//! The pre-processing configuration (TOML): which depth filters in which order, alignment, and
//! which feature planes.
//!
//! Two stages, as the house style asks: the serde structs below reject unknown keys
//! (`deny_unknown_fields`) and [`PreprocessConfig::from_toml_str`] then validates every value
//! against librealsense's option ranges and the order of the chain (threshold and decimation
//! need Z16 depth; a depth->disparity step must be undone before the end), so a bad file fails at
//! start-up with an error that names the value and its range. `config/preprocess.toml` is the
//! example, checked by a test to parse into [`PreprocessConfig::author_default`].

use serde::{Deserialize, Serialize};

use super::align::AlignMode;
use super::filters::decimation::DecimationFilter;
use super::filters::threshold::THRESHOLD_RANGE_M;
use super::filters::{HoleFillMode, SpatialParams, TemporalParams};
use super::{PreprocessError, Result, check_range};

/// One step of the depth chain. `filter = "..."` names it in TOML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "filter", rename_all = "snake_case", deny_unknown_fields)]
pub enum FilterStep {
    /// Keep `min_m <= z <= max_m` (metres), zero the rest. Z16 only.
    Threshold { min_m: f32, max_m: f32 },
    /// Decimation by `magnitude` (1..=8). Z16 only; changes the frame size and intrinsics.
    Decimation { magnitude: u8 },
    /// Z16 -> DISPARITY32.
    DepthToDisparity,
    /// Spatial edge-preserving filter, in whichever domain the chain is in.
    Spatial(SpatialParams),
    /// Temporal filter, in whichever domain the chain is in.
    Temporal(TemporalParams),
    /// DISPARITY32 -> Z16.
    DisparityToDepth,
    /// Hole filling, in whichever domain the chain is in.
    HoleFilling { mode: HoleFillMode },
}

/// The ordered depth filters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainConfig {
    pub filters: Vec<FilterStep>,
}

impl ChainConfig {
    /// The paper author's chain (Kajatin's MortarMill settings, `paper-method.md`): threshold
    /// 0.100..0.246 m; depth->disparity; spatial 0.7/10/2; temporal 0.7/10/2; disparity->depth;
    /// hole filling from the left. No decimation.
    pub fn author_default() -> Self {
        ChainConfig {
            filters: vec![
                FilterStep::Threshold { min_m: 0.100, max_m: 0.246 },
                FilterStep::DepthToDisparity,
                FilterStep::Spatial(SpatialParams::AUTHOR),
                FilterStep::Temporal(TemporalParams::AUTHOR),
                FilterStep::DisparityToDepth,
                FilterStep::HoleFilling { mode: HoleFillMode::FillFromLeft },
            ],
        }
    }

    /// Checks every step's parameters and that the steps make sense in order.
    pub fn validate(&self) -> Result<()> {
        let mut disparity = false;
        for (i, step) in self.filters.iter().enumerate() {
            let at = |msg: &str| PreprocessError::Config(format!("filter {} ({step:?}): {msg}", i + 1));
            match *step {
                FilterStep::Threshold { min_m, max_m } => {
                    let (lo, hi) = THRESHOLD_RANGE_M;
                    check_range("threshold min_m", f64::from(min_m), f64::from(lo), f64::from(hi))?;
                    check_range("threshold max_m", f64::from(max_m), f64::from(min_m), f64::from(hi))?;
                    if disparity {
                        return Err(at("threshold needs Z16 depth, the chain is in disparity here"));
                    }
                }
                FilterStep::Decimation { magnitude } => {
                    DecimationFilter::new(magnitude)?;
                    if disparity {
                        return Err(at("decimation needs Z16 depth, the chain is in disparity here"));
                    }
                }
                FilterStep::DepthToDisparity => {
                    if disparity {
                        return Err(at("already in disparity"));
                    }
                    disparity = true;
                }
                FilterStep::DisparityToDepth => {
                    if !disparity {
                        return Err(at("not in disparity"));
                    }
                    disparity = false;
                }
                FilterStep::Spatial(p) => p.validate()?,
                FilterStep::Temporal(p) => p.validate()?,
                FilterStep::HoleFilling { .. } => {}
            }
        }
        if disparity {
            return Err(PreprocessError::Config(
                "the chain ends in disparity: add a disparity_to_depth step".to_string(),
            ));
        }
        Ok(())
    }
}

/// Alignment of depth to the colour frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlignConfig {
    /// Align depth to colour (the paper does).
    pub enabled: bool,
    /// `library` (the librealsense 2.59 binary, bit-exact) or `scalar` (align.cpp's generic code).
    pub mode: AlignMode,
}

/// Which per-pixel feature planes to compute, in the colour frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureConfig {
    /// H, S, V planes (OpenCV 8-bit scale, see `color`).
    pub hsv: bool,
    /// Local colour + texture statistics (see `features`).
    pub texture: bool,
    /// Half-width of the texture window: 2 gives 5x5. 1..=7.
    pub texture_radius: u8,
    /// Height relative to the fitted wall plane, in millimetres (see `plane`).
    pub plane_height: bool,
    /// RANSAC inlier distance in millimetres for the wall plane, 0.1..=20.
    pub plane_inlier_mm: f32,
    /// RANSAC seed, so the fit is deterministic.
    pub plane_seed: u64,
}

impl FeatureConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        check_range("features texture_radius", f64::from(self.texture_radius), 1.0, 7.0)?;
        check_range("features plane_inlier_mm", f64::from(self.plane_inlier_mm), 0.1, 20.0)
    }
}

/// The whole pre-processing configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessConfig {
    pub chain: ChainConfig,
    pub align: AlignConfig,
    pub features: FeatureConfig,
}

impl PreprocessConfig {
    /// The author's chain, library alignment, HSV + texture + plane height.
    pub fn author_default() -> Self {
        PreprocessConfig {
            chain: ChainConfig::author_default(),
            align: AlignConfig { enabled: true, mode: AlignMode::Library },
            features: FeatureConfig {
                hsv: true,
                texture: true,
                texture_radius: 2,
                plane_height: true,
                plane_inlier_mm: 1.5,
                plane_seed: 0x6272_6963_6b73_6567,
            },
        }
    }

    /// Parses and validates a TOML document.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let cfg: PreprocessConfig =
            toml::from_str(text).map_err(|e| PreprocessError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Validates every section.
    pub fn validate(&self) -> Result<()> {
        self.chain.validate()?;
        self.features.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/config/preprocess.toml"));

    #[test]
    fn example_file_is_the_author_default() {
        let cfg = PreprocessConfig::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(cfg, PreprocessConfig::author_default());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_rejected() {
        let bad_key = EXAMPLE.replace("persistence = 2", "persistence = 2\nfoo = 1");
        assert!(matches!(PreprocessConfig::from_toml_str(&bad_key), Err(PreprocessError::Config(_))));
        let bad_alpha = EXAMPLE.replacen("alpha = 0.7", "alpha = 0.1", 1);
        let e = PreprocessConfig::from_toml_str(&bad_alpha).unwrap_err();
        assert!(
            matches!(e, PreprocessError::OutOfRange { what: "spatial alpha", min: 0.25, max: 1.0, .. }),
            "{e}"
        );
        let bad_persist = EXAMPLE.replace("persistence = 2", "persistence = 9");
        assert!(PreprocessConfig::from_toml_str(&bad_persist).is_err());
        let unknown_filter = EXAMPLE.replace("filter = \"threshold\"", "filter = \"blur\"");
        assert!(PreprocessConfig::from_toml_str(&unknown_filter).is_err());
    }

    #[test]
    fn order_is_checked() {
        let mut c = ChainConfig::author_default();
        c.filters.remove(4);
        assert!(c.validate().is_err(), "ends in disparity");
        let mut c = ChainConfig::author_default();
        c.filters.insert(2, FilterStep::Decimation { magnitude: 2 });
        assert!(c.validate().is_err(), "decimation in disparity");
        let c = ChainConfig { filters: vec![FilterStep::DisparityToDepth] };
        assert!(c.validate().is_err());
    }
}
