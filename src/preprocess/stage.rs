//! The pre-processing step as a stage of the real-time pipeline: a frame in, a [`Preprocessed`]
//! out.
//!
//! It runs [`Preprocessor`] on the frame and writes the filtered depth aligned to colour, the
//! height above the fitted wall plane (when `[features] plane_height` is on; the plane-relative
//! depth models read it), the camera's perpendicular distance to that plane (`|d|` of the
//! plane, millimetres; 0 when no plane was found) and, for a YUYV stream, the colour as RGB8
//! (converted once here, read by every classifier). The stage does not compute the HSV and
//! texture planes, whatever `[features]` says: nothing downstream reads them (the classify
//! stage's lookup tables are indexed by RGB, of which HSV is a function), so computing them
//! would only cost time on every frame.

use super::config::PreprocessConfig;
use super::pipeline::Preprocessor;
use super::{PreprocessError, Result};
use crate::frame::{Frame, PixelFormat, StreamDescription};
use crate::pipeline::StageError;

/// Name in logs and statistics.
pub const NAME: &str = "preprocess";

/// What the preprocess stage makes of a frame, at colour resolution.
#[derive(Debug, Default)]
pub struct Preprocessed {
    /// Depth aligned to the colour frame (Z16 steps of the stream's depth unit; 0 = none).
    pub aligned_depth: Vec<u16>,
    /// Height above the fitted wall plane per colour pixel in mm (mortar negative; NaN where
    /// there is no depth or no plane) when the config asks for it; empty otherwise.
    pub height_mm: Vec<f32>,
    /// The wall distance measured on this frame, millimetres (0 when unknown).
    pub wall_distance_mm: f32,
    /// The colour frame as RGB8 for a YUYV stream; unused for RGB8 streams.
    rgb: Vec<u8>,
    /// Whether `rgb` holds this frame's conversion.
    rgb_ready: bool,
}

impl Preprocessed {
    /// Products with their buffers sized for `desc`.
    pub fn for_stream(desc: &StreamDescription) -> Preprocessed {
        let pixels = desc.color.pixels();
        Preprocessed {
            aligned_depth: Vec::with_capacity(pixels),
            height_mm: Vec::with_capacity(pixels),
            wall_distance_mm: 0.0,
            rgb: if desc.color.format == PixelFormat::Yuyv {
                Vec::with_capacity(pixels * 3)
            } else {
                Vec::new()
            },
            rgb_ready: false,
        }
    }

    /// Forgets the previous frame (the depth planes are overwritten by the stage).
    pub fn begin_frame(&mut self) {
        self.rgb_ready = false;
        self.wall_distance_mm = 0.0;
    }

    /// The colour of `frame` as RGB8: this frame's conversion for a YUYV stream, the frame's
    /// own bytes for an RGB8 one (a photo, which has no preprocess stage, included). The
    /// classifiers check its length, so a YUYV frame nobody converted is an error there, not a
    /// misread.
    pub fn rgb<'a>(&'a self, frame: &'a Frame) -> &'a [u8] {
        if self.rgb_ready { &self.rgb } else { &frame.color }
    }
}

/// The pipeline stage.
#[derive(Debug)]
pub struct PreprocessStage {
    pre: Preprocessor,
    /// Width and height of a YUYV colour stream to convert, None for RGB8.
    yuyv: Option<(usize, usize)>,
}

impl PreprocessStage {
    /// Builds the stage; alignment must be on (the depth planes are in the colour frame).
    pub fn new(config: &PreprocessConfig, desc: &StreamDescription) -> Result<Self> {
        if !config.align.enabled {
            return Err(PreprocessError::Config(
                "the pipeline stage writes depth aligned to colour: enable [align]".to_string(),
            ));
        }
        let mut config = config.clone();
        config.features.hsv = false;
        config.features.texture = false;
        let yuyv = (desc.color.format == PixelFormat::Yuyv)
            .then_some((desc.color.width as usize, desc.color.height as usize));
        Ok(PreprocessStage { pre: Preprocessor::new(&config, desc)?, yuyv })
    }

    /// The per-frame pre-processor (its last output holds the depth planes).
    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }

    /// Filters and aligns `frame`'s depth into `out`, and converts its colour when YUYV.
    pub fn run(&mut self, frame: &Frame, out: &mut Preprocessed) -> std::result::Result<(), StageError> {
        let err = |message: String| StageError { stage: NAME, message };
        let result = self.pre.process(&frame.depth, &frame.color).map_err(|e| err(e.to_string()))?;
        out.aligned_depth.clear();
        out.aligned_depth.extend_from_slice(&result.depth);
        out.height_mm.clear();
        out.height_mm.extend_from_slice(&result.height_mm);
        out.wall_distance_mm = result.plane.map_or(0.0, |p| p.d.abs() as f32);
        if let Some((w, h)) = self.yuyv {
            out.rgb.resize(w * h * 3, 0);
            crate::pixel::yuyv_to_rgb(&frame.color, w, h, &mut out.rgb).map_err(|e| err(e.to_string()))?;
            out.rgb_ready = true;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::*;

    #[test]
    fn writes_aligned_depth_and_wall_distance() {
        let i = Intrinsics::pinhole(16, 8, 20.0, 20.0, 8.0, 4.0);
        let desc = StreamDescription::bare(i, i, PixelFormat::Rgb8, Extrinsics::IDENTITY, 100.0);
        let mut stage = PreprocessStage::new(&PreprocessConfig::author_default(), &desc).unwrap();
        let mut out = Preprocessed::for_stream(&desc);
        let mut frame = Frame { depth: vec![1800; 128], color: vec![100; 16 * 8 * 3], ..Frame::default() };
        stage.run(&frame, &mut out).unwrap();
        assert_eq!(out.aligned_depth, vec![1800u16; 128]);
        // A flat wall: every pixel on the plane.
        assert_eq!(out.height_mm.len(), 128);
        assert!(out.height_mm.iter().all(|h| h.abs() < 1e-3), "{:?}", out.height_mm);
        assert!((out.wall_distance_mm - 180.0).abs() < 0.01, "{}", out.wall_distance_mm);
        assert_eq!(out.rgb(&frame), &frame.color[..], "an RGB8 frame's colour is its own");
        frame.depth.pop();
        let e = stage.run(&frame, &mut out).unwrap_err();
        assert_eq!(e.stage, "preprocess");
        let mut cfg = PreprocessConfig::author_default();
        cfg.align.enabled = false;
        assert!(PreprocessStage::new(&cfg, &desc).is_err());
    }

    #[test]
    fn a_yuyv_frame_is_converted_on_every_frame_and_a_short_one_refused() {
        let i = Intrinsics::pinhole(4, 2, 20.0, 20.0, 2.0, 1.0);
        let desc = StreamDescription::bare(i, i, PixelFormat::Yuyv, Extrinsics::IDENTITY, 100.0);
        let mut stage = PreprocessStage::new(&PreprocessConfig::author_default(), &desc).unwrap();
        let mut out = Preprocessed::for_stream(&desc);
        let mut frame = Frame {
            depth: vec![1800; 8],
            color: (0..16).map(|i| (i * 13) as u8).collect(),
            ..Frame::default()
        };
        let mut expected = vec![0u8; 24];
        for k in 0..2u8 {
            frame.color.iter_mut().for_each(|v| *v = v.wrapping_add(k * 40));
            crate::pixel::yuyv_to_rgb(&frame.color, 4, 2, &mut expected).unwrap();
            out.begin_frame();
            stage.run(&frame, &mut out).unwrap();
            assert_eq!(out.rgb(&frame), &expected[..], "frame {k}");
        }
        frame.color.truncate(10);
        out.begin_frame();
        let e = stage.run(&frame, &mut out).unwrap_err();
        assert_eq!(e.stage, "preprocess");
        // Nothing converted this frame: the classifiers see the short frame and refuse it.
        assert_eq!(out.rgb(&frame).len(), 10);
    }
}
