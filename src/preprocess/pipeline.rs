//! One frame through everything the configuration asks for: depth chain, alignment to colour,
//! HSV, texture features, wall-plane height.
//!
//! All buffers live in [`Preprocessor`] and are sized when it is built from the stream
//! description, so [`Preprocessor::process`] allocates nothing per frame.
//!
//! The plane fit runs on the depth as delivered (aligned to colour when alignment is on, so it
//! deprojects with the colour intrinsics). In library alignment mode the colour distortion is
//! ignored by the alignment itself, so the fit treats the colour stream as a pinhole too, to stay
//! consistent with where the depth was put.

use super::align::{AlignMode, Aligner};
use super::chain::DepthChain;
use super::color::rgb_to_hsv;
use super::config::PreprocessConfig;
use super::features::{N_PLANES, TextureFeatures};
use super::plane::{Plane, PlaneFitter};
use super::{PreprocessError, Result, check_len, depth_units_m_from_um};
use crate::frame::{DistortionModel, Intrinsics, PixelFormat, StreamDescription};
use crate::pixel::yuyv_to_rgb;

/// The result of one frame; buffers are reused from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct PreprocessOutput {
    /// Size of every plane below (the colour size when aligned, else the chain's output size).
    pub width: usize,
    pub height: usize,
    /// Filtered Z16 depth (aligned to colour when alignment is on), in the stream's units.
    pub depth: Vec<u16>,
    /// The colour frame as RGB8 (converted from YUYV when needed). Empty when not aligned.
    pub rgb: Vec<u8>,
    /// Interleaved HSV (OpenCV 8-bit scale), when asked for.
    pub hsv: Vec<u8>,
    /// Texture planes, plane-major ([`super::features`]), when asked for.
    pub texture: Vec<f32>,
    /// Height above the wall plane in mm (mortar negative, NaN where no depth), when asked for.
    pub height_mm: Vec<f32>,
    /// The fitted wall plane, when the fit succeeded.
    pub plane: Option<Plane>,
}

/// The configured per-frame pre-processing.
#[derive(Debug)]
pub struct Preprocessor {
    config: PreprocessConfig,
    chain: DepthChain,
    aligner: Option<Aligner>,
    texture: Option<TextureFeatures>,
    plane: Option<PlaneFitter>,
    color_format: PixelFormat,
    color_size: (usize, usize),
    out: PreprocessOutput,
}

impl Preprocessor {
    /// Builds every stage for the streams of `desc`.
    pub fn new(config: &PreprocessConfig, desc: &StreamDescription) -> Result<Self> {
        config.validate()?;
        desc.validate()
            .map_err(|reason| PreprocessError::BadCalibration { what: "stream description", reason })?;
        let units = depth_units_m_from_um(desc.depth_units_um);
        let chain = DepthChain::new(&config.chain, &desc.depth_intrinsics, units, desc.baseline_mm)?;
        let depth_i = *chain.output_intrinsics();
        let (aligner, plane_i) = if config.align.enabled {
            let a = Aligner::new(
                &depth_i,
                &desc.color_intrinsics,
                &desc.depth_to_color,
                units,
                config.align.mode,
            )?;
            let pi = match config.align.mode {
                AlignMode::Library => Intrinsics { model: DistortionModel::None, ..desc.color_intrinsics },
                AlignMode::Scalar => desc.color_intrinsics,
            };
            (Some(a), pi)
        } else {
            (None, depth_i)
        };
        let (w, h) = (plane_i.width as usize, plane_i.height as usize);
        let f = &config.features;
        let texture = if f.texture { Some(TextureFeatures::new(f.texture_radius)?) } else { None };
        let plane = if f.plane_height {
            Some(PlaneFitter::new(&plane_i, units, f.plane_inlier_mm, f.plane_seed)?)
        } else {
            None
        };
        let colour_used = config.align.enabled;
        if !colour_used && (f.hsv || f.texture) {
            return Err(PreprocessError::Config(
                "hsv and texture features are in the colour frame: enable [align]".to_string(),
            ));
        }
        let n = w * h;
        let out = PreprocessOutput {
            width: w,
            height: h,
            depth: vec![0; n],
            rgb: if colour_used { vec![0; 3 * n] } else { Vec::new() },
            hsv: if f.hsv || f.texture { vec![0; 3 * n] } else { Vec::new() },
            texture: if f.texture { vec![0.0; N_PLANES * n] } else { Vec::new() },
            height_mm: if f.plane_height { vec![0.0; n] } else { Vec::new() },
            plane: None,
        };
        Ok(Preprocessor {
            config: config.clone(),
            chain,
            aligner,
            texture,
            plane,
            color_format: desc.color.format,
            color_size: (desc.color.width as usize, desc.color.height as usize),
            out,
        })
    }

    /// The configuration it runs.
    pub fn config(&self) -> &PreprocessConfig {
        &self.config
    }

    /// Processes one frame: `depth` Z16 of the depth stream, `color` in the colour stream's format.
    /// A plane fit that finds too few points leaves `plane` `None` and the heights NaN.
    pub fn process(&mut self, depth: &[u16], color: &[u8]) -> Result<&PreprocessOutput> {
        let out = &mut self.out;
        // Check the colour frame first, so a bad frame leaves the temporal history untouched.
        let (cw, ch) = self.color_size;
        if self.aligner.is_some() {
            check_len("colour frame", color.len(), cw, ch, self.color_format.bytes_per_pixel())?;
        }
        let filtered = self.chain.process(depth)?;
        match &mut self.aligner {
            Some(a) => {
                match self.color_format {
                    PixelFormat::Rgb8 => out.rgb.copy_from_slice(color),
                    PixelFormat::Yuyv => yuyv_to_rgb(color, cw, ch, &mut out.rgb)?,
                    PixelFormat::Z16 => {
                        return Err(PreprocessError::Config("colour stream format is Z16".to_string()));
                    }
                }
                a.depth_to_color(filtered.depth, &mut out.depth)?;
            }
            None => out.depth.copy_from_slice(filtered.depth),
        }
        if !out.hsv.is_empty() {
            rgb_to_hsv(&out.rgb, &mut out.hsv)?;
        }
        if let Some(t) = &mut self.texture {
            t.compute(&out.hsv, out.width, out.height, &mut out.texture)?;
        }
        if let Some(p) = &mut self.plane {
            match p.fit(&out.depth) {
                Ok(plane) => {
                    p.heights(&plane, &out.depth, &mut out.height_mm)?;
                    out.plane = Some(plane);
                }
                Err(PreprocessError::TooFewPoints { .. }) => {
                    out.height_mm.fill(f32::NAN);
                    out.plane = None;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(&self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::*;

    fn desc(color: PixelFormat) -> StreamDescription {
        let i = Intrinsics::pinhole(16, 8, 20.0, 20.0, 8.0, 4.0);
        StreamDescription::bare(i, i, color, Extrinsics::IDENTITY, 100.0)
    }

    #[test]
    fn yuyv_colour_and_bad_inputs() {
        let cfg = PreprocessConfig::author_default();
        let mut p = Preprocessor::new(&cfg, &desc(PixelFormat::Yuyv)).unwrap();
        let depth = vec![1800u16; 128];
        let yuyv: Vec<u8> = (0..64).flat_map(|_| [81u8, 90, 81, 240]).collect();
        let out = p.process(&depth, &yuyv).unwrap();
        assert_eq!((out.width, out.height), (16, 8));
        assert!(out.rgb.chunks_exact(3).all(|c| c[0] > 240 && c[1] < 5), "BT.601 red");
        assert!(out.hsv.chunks_exact(3).all(|c| c[0] == 0 || c[0] == 179));
        // A flat wall: every height is ~0 (within the 0.1 mm depth step).
        assert!(out.height_mm.iter().all(|h| h.abs() < 0.1), "{:?}", &out.height_mm[..4]);
        assert!(matches!(p.process(&depth[1..], &yuyv), Err(PreprocessError::BufferSize { .. })));
        assert!(matches!(p.process(&depth, &yuyv[1..]), Err(PreprocessError::BufferSize { .. })));
        // No depth at all: no plane, NaN heights, no error.
        let out = p.process(&[0u16; 128], &yuyv).unwrap();
        assert!(out.plane.is_none() && out.height_mm.iter().all(|h| h.is_nan()));
        let mut no_align = cfg.clone();
        no_align.align.enabled = false;
        assert!(matches!(
            Preprocessor::new(&no_align, &desc(PixelFormat::Rgb8)),
            Err(PreprocessError::Config(_))
        ));
        let mut bad = desc(PixelFormat::Rgb8);
        bad.color_intrinsics.fx = f32::NAN;
        assert!(Preprocessor::new(&cfg, &bad).is_err());
    }
}
