//! The configured depth chain: builds each filter once, runs them in order on every frame.
//!
//! librealsense's recommended order (`src/sensor.cpp` `get_depth_recommended_proccesing_blocks`)
//! is decimation -> threshold -> depth->disparity -> spatial -> temporal -> (hole filling) ->
//! disparity->depth; the paper author fills holes after going back to depth, which is what
//! [`ChainConfig::author_default`] does and what `*_chain_author.npy` holds. The chain owns three
//! buffers (Z16, a second Z16 for decimation, DISPARITY32) sized on the first frame, and the
//! temporal filters' history, so the steady state allocates nothing.

use super::config::{ChainConfig, FilterStep};
use super::filters::{
    DecimationFilter, DisparityTransform, HoleFillingFilter, SpatialFilter, TemporalFilter, ThresholdFilter,
};
use super::{PreprocessError, Result, check_len};
use crate::frame::Intrinsics;

enum Stage {
    Threshold(ThresholdFilter),
    Decimation(DecimationFilter),
    ToDisparity(DisparityTransform),
    ToDepth(DisparityTransform),
    SpatialZ16(SpatialFilter),
    SpatialDisparity(SpatialFilter),
    TemporalZ16(TemporalFilter<u16>),
    TemporalDisparity(TemporalFilter<f32>),
    HoleZ16(HoleFillingFilter),
    HoleDisparity(HoleFillingFilter),
}

/// The output of one frame: Z16 depth with its size and intrinsics (changed by decimation).
#[derive(Debug)]
pub struct ChainOutput<'a> {
    pub depth: &'a [u16],
    pub width: usize,
    pub height: usize,
    pub intrinsics: &'a Intrinsics,
}

/// A running depth chain.
pub struct DepthChain {
    stages: Vec<Stage>,
    input: Intrinsics,
    output: Intrinsics,
    z16: Vec<u16>,
    z16_tmp: Vec<u16>,
    disparity: Vec<f32>,
}

impl std::fmt::Debug for DepthChain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthChain")
            .field("stages", &self.stages.len())
            .field("output", &self.output)
            .finish()
    }
}

fn check_intrinsics(i: &Intrinsics) -> Result<()> {
    if i.width == 0 || i.height == 0 {
        return Err(PreprocessError::BadCalibration {
            what: "depth intrinsics",
            reason: format!("size {}x{}", i.width, i.height),
        });
    }
    if !(i.fx.is_finite()
        && i.fy.is_finite()
        && i.fx > 0.0
        && i.fy > 0.0
        && i.ppx.is_finite()
        && i.ppy.is_finite())
    {
        return Err(PreprocessError::BadCalibration {
            what: "depth intrinsics",
            reason: format!(
                "fx {} fy {} ppx {} ppy {} must be finite with fx, fy > 0",
                i.fx, i.fy, i.ppx, i.ppy
            ),
        });
    }
    Ok(())
}

impl DepthChain {
    /// Builds the chain for depth frames of `depth` intrinsics, `depth_units_m` metres per step,
    /// and a stereo baseline of `baseline_mm` (used by the disparity transforms).
    pub fn new(
        config: &ChainConfig,
        depth: &Intrinsics,
        depth_units_m: f32,
        baseline_mm: f32,
    ) -> Result<Self> {
        config.validate()?;
        check_intrinsics(depth)?;
        let mut cur = *depth;
        let mut disparity: Option<DisparityTransform> = None;
        let mut stages = Vec::with_capacity(config.filters.len());
        for step in &config.filters {
            let in_disparity = disparity.is_some();
            stages.push(match *step {
                FilterStep::Threshold { min_m, max_m } => {
                    Stage::Threshold(ThresholdFilter::new(min_m, max_m, depth_units_m)?)
                }
                FilterStep::Decimation { magnitude } => {
                    let d = DecimationFilter::new(magnitude)?;
                    let (rw, rh, _, _) = d.output_size(cur.width as usize, cur.height as usize);
                    if rw == 0 || rh == 0 {
                        return Err(PreprocessError::Dimensions {
                            what: "decimation input",
                            width: cur.width as usize,
                            height: cur.height as usize,
                            reason: "smaller than one block",
                        });
                    }
                    cur = d.output_intrinsics(&cur);
                    Stage::Decimation(d)
                }
                FilterStep::DepthToDisparity => {
                    let t = DisparityTransform::new(baseline_mm, cur.fx, depth_units_m)?;
                    disparity = Some(t);
                    Stage::ToDisparity(t)
                }
                FilterStep::DisparityToDepth => {
                    let t =
                        disparity.take().ok_or_else(|| PreprocessError::Config("not in disparity".into()))?;
                    Stage::ToDepth(t)
                }
                FilterStep::Spatial(p) if in_disparity => Stage::SpatialDisparity(SpatialFilter::new(p)?),
                FilterStep::Spatial(p) => Stage::SpatialZ16(SpatialFilter::new(p)?),
                FilterStep::Temporal(p) if in_disparity => Stage::TemporalDisparity(TemporalFilter::new(p)?),
                FilterStep::Temporal(p) => Stage::TemporalZ16(TemporalFilter::new(p)?),
                FilterStep::HoleFilling { mode } if in_disparity => {
                    Stage::HoleDisparity(HoleFillingFilter::new(mode))
                }
                FilterStep::HoleFilling { mode } => Stage::HoleZ16(HoleFillingFilter::new(mode)),
            });
        }
        Ok(DepthChain {
            stages,
            input: *depth,
            output: cur,
            z16: Vec::new(),
            z16_tmp: Vec::new(),
            disparity: Vec::new(),
        })
    }

    /// The intrinsics of the chain's output.
    pub fn output_intrinsics(&self) -> &Intrinsics {
        &self.output
    }

    /// Runs every stage on one Z16 frame of the input size.
    pub fn process(&mut self, input: &[u16]) -> Result<ChainOutput<'_>> {
        let (mut w, mut h) = (self.input.width as usize, self.input.height as usize);
        check_len("depth chain input", input.len(), w, h, 1)?;
        self.z16.clear();
        self.z16.extend_from_slice(input);
        for stage in &mut self.stages {
            match stage {
                Stage::Threshold(t) => t.apply(&mut self.z16),
                Stage::Decimation(d) => {
                    let (_, _, pw, ph) = d.output_size(w, h);
                    self.z16_tmp.resize(pw * ph, 0);
                    d.process(&self.z16, w, h, &mut self.z16_tmp)?;
                    std::mem::swap(&mut self.z16, &mut self.z16_tmp);
                    (w, h) = (pw, ph);
                }
                Stage::ToDisparity(t) => {
                    self.disparity.resize(w * h, 0.0);
                    t.depth_to_disparity(&self.z16, &mut self.disparity)?;
                }
                Stage::ToDepth(t) => t.disparity_to_depth(&self.disparity, &mut self.z16)?,
                Stage::SpatialZ16(f) => f.process_z16(&mut self.z16, w, h)?,
                Stage::SpatialDisparity(f) => f.process_disparity(&mut self.disparity, w, h)?,
                Stage::TemporalZ16(f) => f.process(&mut self.z16, w, h)?,
                Stage::TemporalDisparity(f) => f.process(&mut self.disparity, w, h)?,
                Stage::HoleZ16(f) => f.process(&mut self.z16, w, h)?,
                Stage::HoleDisparity(f) => f.process(&mut self.disparity, w, h)?,
            }
        }
        Ok(ChainOutput { depth: &self.z16, width: w, height: h, intrinsics: &self.output })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preprocess::config::ChainConfig;

    #[test]
    fn rejects_bad_sizes_and_intrinsics() {
        let i = Intrinsics::pinhole(8, 4, 424.2, 424.2, 4.0, 2.0);
        let mut c = DepthChain::new(&ChainConfig::author_default(), &i, 0.0001, 50.0).unwrap();
        assert!(c.process(&[0u16; 31]).is_err());
        let out = c.process(&[1800u16; 32]).unwrap();
        assert_eq!((out.width, out.height), (8, 4));
        let bad = Intrinsics { fx: f32::NAN, ..i };
        assert!(DepthChain::new(&ChainConfig::author_default(), &bad, 0.0001, 50.0).is_err());
        assert!(DepthChain::new(&ChainConfig::author_default(), &i, 0.0001, 0.0).is_err());
    }

    #[test]
    fn decimation_changes_size_and_fx() {
        let cfg = ChainConfig {
            filters: vec![
                FilterStep::Decimation { magnitude: 2 },
                FilterStep::DepthToDisparity,
                FilterStep::DisparityToDepth,
            ],
        };
        let i = Intrinsics::pinhole(16, 8, 424.2, 424.2, 8.0, 4.0);
        let mut c = DepthChain::new(&cfg, &i, 0.001, 50.0).unwrap();
        let out = c.process(&[200u16; 128]).unwrap();
        assert_eq!((out.width, out.height, out.intrinsics.fx), (8, 4, 212.1));
        assert!(out.depth.iter().all(|&v| v == 200));
    }
}
