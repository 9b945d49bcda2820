//! The daemon's configuration (`config/brickseg.toml`), in two stages: [`RawConfig`] is what
//! the TOML says, with unknown keys refused; [`Config::from_raw`] checks every value and
//! resolves paths, so that a bad config fails at start-up (`brickseg run --check-config`, the
//! systemd unit's `ExecStartPre=`) with the key that is wrong, never at the first frame.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;
use thiserror::Error;

use crate::adaptive::AdaptiveConfig;
use crate::capture::{Pacing, ReplayOptions};
use crate::output::server::{Endpoint, ServerConfig};
use crate::pipeline::PipelineConfig;
use crate::postprocess::regularise::RectangleFill;
use crate::postprocess::step::PostprocessConfig;
use crate::preprocess::config::PreprocessConfig;
use crate::stages::StageSettings;
use crate::unet::stage::UnetConfig;

/// A config problem, naming the file and the key.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {key}: {message}")]
    Invalid { path: PathBuf, key: &'static str, message: String },
}

/// `[source]`: where frames come from.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSource {
    /// "capture": replay a capture file; "camera": the D435 over USB; "simulated": the
    /// simulated D435 of the `uvc` crate (the whole USB path, without hardware).
    pub kind: String,
    /// "camera": the serial of the camera to open (the first D435/D435i/D415 found if absent).
    pub serial: Option<String>,
    /// The capture, relative to the config file's folder.
    pub path: Option<PathBuf>,
    /// "recorded" (at the recorded rate) or "fast".
    #[serde(default = "default_pacing")]
    pub pacing: String,
    #[serde(default = "one")]
    pub speed: f64,
    #[serde(default)]
    pub looping: bool,
}

fn default_pacing() -> String {
    "recorded".into()
}

fn one() -> f64 {
    1.0
}

/// `[camera]`: the live (or simulated) camera's streams and depth table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCamera {
    #[serde(default = "default_width")]
    pub width: u16,
    #[serde(default = "default_height")]
    pub height: u16,
    /// The depth stream's rate.
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// The colour stream's rate (default: `fps`). The D435's colour stops at 60: with depth at
    /// 90 it is 30 or 60, and the pairs come at the slower rate.
    #[serde(default)]
    pub color_fps: Option<u32>,
    /// Bulk transfers kept in flight per stream (librealsense: 2).
    #[serde(default = "default_usb_transfers")]
    pub usb_transfers: usize,
    /// The depth table written, and read back, at start-up.
    #[serde(default)]
    pub depth: uvc::depth_config::DepthConfig,
}

fn default_width() -> u16 {
    848
}

fn default_height() -> u16 {
    480
}

fn default_fps() -> u32 {
    30
}

fn default_usb_transfers() -> usize {
    2
}

fn default_camera() -> RawCamera {
    RawCamera {
        width: default_width(),
        height: default_height(),
        fps: default_fps(),
        color_fps: None,
        usb_transfers: default_usb_transfers(),
        depth: Default::default(),
    }
}

/// `[pipeline]`: queue sizes and threads.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPipeline {
    #[serde(default = "two")]
    pub queue_capacity: usize,
    #[serde(default)]
    pub lossless: bool,
    /// Threads for the stages, 0 = one per stage (`pipeline::group_sizes`).
    #[serde(default)]
    pub workers: usize,
}

fn two() -> usize {
    2
}

/// `[fusion]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFusion {
    /// Fused score above which a pixel is brick, 0..255 (the paper: 140).
    #[serde(default = "default_threshold")]
    pub threshold: f64,
    /// Complete near-rectangular bricks after fusion.
    #[serde(default = "yes")]
    pub rectangle_fill: bool,
    /// `[fusion.plausibility]`: what a brick wall looks like; other results go out as the
    /// fail-safe.
    #[serde(default)]
    pub plausibility: crate::postprocess::PlausibilityConfig,
    /// Mortar within this many millimetres of brick goes out as brick (0: none).
    #[serde(default)]
    pub safety_margin_mm: f32,
    /// Softmax temperature of the fusion weights (the paper's eq. 5: 1).
    #[serde(default = "paper_temperature")]
    pub score_temperature: f64,
}

fn paper_temperature() -> f64 {
    crate::postprocess::fusion::PAPER_TEMPERATURE
}

fn default_threshold() -> f64 {
    140.0
}

fn yes() -> bool {
    true
}

/// `[output]`: the result server.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    /// HOST:PORT, tcp://HOST:PORT or unix://PATH (a relative PATH is taken from the config's
    /// folder). Loopback by default.
    #[serde(default = "default_endpoint")]
    pub endpoint: String,
    #[serde(default = "four")]
    pub client_queue: usize,
    #[serde(default = "eight")]
    pub max_clients: usize,
    #[serde(default = "default_write_timeout")]
    pub write_timeout_ms: u64,
}

fn default_endpoint() -> String {
    "127.0.0.1:7878".into()
}

fn four() -> usize {
    4
}

fn eight() -> usize {
    8
}

fn default_write_timeout() -> u64 {
    2000
}

/// `[telemetry]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTelemetry {
    /// Seconds between health lines.
    #[serde(default = "default_health")]
    pub health_interval_s: f64,
    /// Fused confidence within this distance of the threshold counts as low confidence in the
    /// health line (0..255 scale).
    #[serde(default = "default_low_confidence")]
    pub low_confidence_band: u8,
}

fn default_low_confidence() -> u8 {
    40
}

fn default_health() -> f64 {
    5.0
}

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    pub source: RawSource,
    #[serde(default = "default_camera")]
    pub camera: RawCamera,
    #[serde(default = "default_pipeline")]
    pub pipeline: RawPipeline,
    /// The pre-processing config file (schema: `config/preprocess.toml`), relative to this one.
    pub preprocess: PathBuf,
    /// The model bundle (`brickseg train`), relative to this file. Without one the fuse stage
    /// sends its fail-safe (all brick, flagged degraded).
    pub models: Option<PathBuf>,
    /// The UNet, the eighth classifier; none: the seven of the bundle only.
    pub unet: Option<RawUnet>,
    /// The per-frame adaptive vote (`crate::adaptive`); none: not run.
    pub adaptive: Option<AdaptiveConfig>,
    #[serde(default)]
    pub postprocess: PostprocessConfig,
    #[serde(default = "default_fusion")]
    pub fusion: RawFusion,
    #[serde(default = "default_output")]
    pub output: RawOutput,
    #[serde(default = "default_telemetry")]
    pub telemetry: RawTelemetry,
}

/// `[unet]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawUnet {
    /// The ONNX model (`src/unet/train/train_unet.py`), relative to this file.
    pub model: PathBuf,
    /// The training log the script wrote with it, whose test scores weigh the UNet in fusion.
    pub training_log: PathBuf,
    /// Threads of tract's own pool for the UNet's matrix products (1: none).
    #[serde(default = "one_thread")]
    pub threads: usize,
    /// The UNet's share of the fusion weight, in 0..1; the bundle's models share the rest in
    /// the proportions of their softmax weights. Absent: the paper's softmax over all models.
    #[serde(default)]
    pub fusion_share: Option<f64>,
}

fn one_thread() -> usize {
    1
}

fn default_pipeline() -> RawPipeline {
    RawPipeline { queue_capacity: two(), lossless: false, workers: 0 }
}

fn default_fusion() -> RawFusion {
    RawFusion {
        threshold: default_threshold(),
        rectangle_fill: true,
        plausibility: crate::postprocess::PlausibilityConfig::default(),
        safety_margin_mm: 0.0,
        score_temperature: paper_temperature(),
    }
}

fn default_output() -> RawOutput {
    RawOutput {
        endpoint: default_endpoint(),
        client_queue: four(),
        max_clients: eight(),
        write_timeout_ms: default_write_timeout(),
    }
}

fn default_telemetry() -> RawTelemetry {
    RawTelemetry { health_interval_s: default_health(), low_confidence_band: default_low_confidence() }
}

/// Where frames come from, checked.
#[derive(Debug, Clone)]
pub enum SourceConfig {
    Capture { path: PathBuf, replay: ReplayOptions },
    Camera { serial: Option<String> },
    Simulated,
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Config {
    pub path: PathBuf,
    pub source: SourceConfig,
    /// For the camera and simulated sources.
    pub camera: crate::camera::CameraOptions,
    pub pipeline: PipelineConfig,
    pub preprocess: PreprocessConfig,
    pub models: Option<PathBuf>,
    pub unet: Option<UnetConfig>,
    /// `[adaptive]`: the per-frame adaptive vote, after the UNet.
    pub adaptive: Option<AdaptiveConfig>,
    pub postprocess: PostprocessConfig,
    pub threshold: f64,
    pub rectangles: RectangleFill,
    /// `[fusion.plausibility]`.
    pub plausibility: crate::postprocess::PlausibilityConfig,
    /// `[fusion] safety_margin_mm`.
    pub safety_margin_mm: f32,
    /// `[fusion] score_temperature`.
    pub score_temperature: f64,
    pub output: ServerConfig,
    pub health_interval: Duration,
    pub low_confidence_band: u8,
}

impl Config {
    /// What of this config the daemon's stages are built from.
    pub fn stage_settings(&self) -> StageSettings {
        StageSettings {
            preprocess: self.preprocess.clone(),
            postprocess: self.postprocess.clone(),
            threshold: self.threshold,
            rectangles: self.rectangles,
            plausibility: self.plausibility,
            unet: self.unet.clone(),
            adaptive: self.adaptive,
            safety_margin_mm: self.safety_margin_mm,
            score_temperature: self.score_temperature,
        }
    }

    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        let raw: RawConfig = toml::from_str(&text)
            .map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
        Config::from_raw(raw, path)
    }

    /// Checks every value of `raw`; relative paths are taken from `path`'s folder.
    pub fn from_raw(raw: RawConfig, path: &Path) -> Result<Config, ConfigError> {
        let invalid = |key: &'static str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            key,
            message,
        };
        let base = path.parent().unwrap_or(Path::new("."));
        let source = match raw.source.kind.as_str() {
            "capture" => {
                let rel = raw
                    .source
                    .path
                    .ok_or_else(|| invalid("source.path", "a capture source needs a path".into()))?;
                let file = base.join(rel);
                if !file.is_file() {
                    return Err(invalid("source.path", format!("{} is not a file", file.display())));
                }
                let pacing = match raw.source.pacing.as_str() {
                    "fast" => Pacing::AsFastAsPossible,
                    "recorded" => {
                        if !(raw.source.speed.is_finite()
                            && raw.source.speed > 0.0
                            && raw.source.speed <= 100.0)
                        {
                            return Err(invalid(
                                "source.speed",
                                format!("{} is not in (0, 100]", raw.source.speed),
                            ));
                        }
                        Pacing::Recorded { speed: raw.source.speed }
                    }
                    other => {
                        return Err(invalid(
                            "source.pacing",
                            format!("{other:?} is not \"recorded\" or \"fast\""),
                        ));
                    }
                };
                SourceConfig::Capture {
                    path: file,
                    replay: ReplayOptions { pacing, looping: raw.source.looping },
                }
            }
            "camera" => SourceConfig::Camera { serial: raw.source.serial.clone() },
            "simulated" => SourceConfig::Simulated,
            other => {
                return Err(invalid(
                    "source.kind",
                    format!("{other:?} is not \"capture\", \"camera\" or \"simulated\""),
                ));
            }
        };
        raw.camera.depth.validate().map_err(|e| invalid("camera.depth", e.to_string()))?;
        if ![6, 15, 30, 60, 90].contains(&raw.camera.fps) {
            return Err(invalid(
                "camera.fps",
                format!("{} is not one of the D435's depth rates 6, 15, 30, 60, 90", raw.camera.fps),
            ));
        }
        let color_fps = raw.camera.color_fps.unwrap_or(raw.camera.fps);
        if ![6, 15, 30, 60].contains(&color_fps) {
            let (key, hint) = match raw.camera.color_fps {
                Some(_) => ("camera.color_fps", ""),
                None => ("camera.fps", ": set camera.color_fps to 30 or 60 for the colour stream"),
            };
            return Err(invalid(
                key,
                format!("colour at {color_fps} fps: the D435's colour rates are 6, 15, 30, 60{hint}"),
            ));
        }
        if raw.camera.width == 0
            || raw.camera.height == 0
            || raw.camera.width > 1280
            || raw.camera.height > 720
        {
            return Err(invalid(
                "camera",
                format!("{}x{} is not a D435 depth size", raw.camera.width, raw.camera.height),
            ));
        }
        if !(1..=uvc::transport::MAX_IN_FLIGHT).contains(&raw.camera.usb_transfers) {
            return Err(invalid(
                "camera.usb_transfers",
                format!(
                    "{} is not in 1..={} (bulk transfers in flight per stream)",
                    raw.camera.usb_transfers,
                    uvc::transport::MAX_IN_FLIGHT
                ),
            ));
        }
        let mut depth = raw.camera.depth;
        depth.load_preset_json(base).map_err(|e| invalid("camera.depth.preset_json", e))?;
        let camera = crate::camera::CameraOptions {
            width: raw.camera.width,
            usb_transfers: raw.camera.usb_transfers,
            height: raw.camera.height,
            fps: raw.camera.fps,
            color_fps,
            depth,
            // Half a frame period: depth and colour of one exposure are closer than that.
            pair_tolerance_us: crate::camera::pair_tolerance_us(raw.camera.fps, color_fps),
            ..crate::camera::CameraOptions::default()
        };
        if raw.pipeline.workers > 16 {
            return Err(invalid(
                "pipeline.workers",
                format!("{} is not in 0..=16 (0: one thread per stage)", raw.pipeline.workers),
            ));
        }
        if !(1..=16).contains(&raw.pipeline.queue_capacity) {
            return Err(invalid(
                "pipeline.queue_capacity",
                format!("{} is not in 1..=16", raw.pipeline.queue_capacity),
            ));
        }
        let pre_path = base.join(&raw.preprocess);
        let pre_text = std::fs::read_to_string(&pre_path)
            .map_err(|source| ConfigError::Read { path: pre_path.clone(), source })?;
        let preprocess = PreprocessConfig::from_toml_str(&pre_text)
            .map_err(|e| ConfigError::Parse { path: pre_path.clone(), message: e.to_string() })?;
        let models = match raw.models {
            Some(rel) => {
                let file = base.join(rel);
                if !file.is_file() {
                    return Err(invalid("models", format!("{} is not a file", file.display())));
                }
                Some(file)
            }
            None => None,
        };
        let unet = match raw.unet {
            Some(u) => {
                let (model, training_log) = (base.join(&u.model), base.join(&u.training_log));
                for (key, file) in [("unet.model", &model), ("unet.training_log", &training_log)] {
                    if !file.is_file() {
                        return Err(invalid(key, format!("{} is not a file", file.display())));
                    }
                }
                if !(1..=16).contains(&u.threads) {
                    return Err(invalid("unet.threads", format!("{} is not in 1..=16", u.threads)));
                }
                if let Some(share) = u.fusion_share
                    && !(share > 0.0 && share < 1.0)
                {
                    return Err(invalid(
                        "unet.fusion_share",
                        format!(
                            "{share} is not in 0..1 (both ends excluded: leave [unet] out to fuse without it)"
                        ),
                    ));
                }
                Some(UnetConfig { model, training_log, threads: u.threads, fusion_share: u.fusion_share })
            }
            None => None,
        };
        if let Some(a) = &raw.adaptive {
            a.validate().map_err(|e| invalid("adaptive", e.to_string()))?;
        }
        raw.postprocess.validate().map_err(|e| invalid("postprocess", e.to_string()))?;
        if !(0.0..255.0).contains(&raw.fusion.threshold) {
            return Err(invalid("fusion.threshold", format!("{} is not in 0..255", raw.fusion.threshold)));
        }
        let rectangles = RectangleFill { enabled: raw.fusion.rectangle_fill, ..RectangleFill::default() };
        raw.fusion.plausibility.validate().map_err(|e| invalid("fusion.plausibility", e.to_string()))?;
        let margin = raw.fusion.safety_margin_mm;
        let max_margin = crate::postprocess::margin::MAX_MARGIN_MM;
        if !(margin.is_finite() && (0.0..=max_margin).contains(&margin)) {
            return Err(invalid(
                "fusion.safety_margin_mm",
                format!("{margin} is not in 0..={max_margin} mm"),
            ));
        }
        let temperature = raw.fusion.score_temperature;
        let min_temperature = crate::postprocess::fusion::MIN_TEMPERATURE;
        if !(temperature.is_finite() && (min_temperature..=100.0).contains(&temperature)) {
            return Err(invalid(
                "fusion.score_temperature",
                format!("{temperature} is not in {min_temperature}..=100"),
            ));
        }
        let endpoint = match raw.output.endpoint.parse().map_err(|e: String| invalid("output.endpoint", e))? {
            // Like every other path here, a relative socket path is taken from the config's
            // folder, not from wherever the daemon was started.
            Endpoint::Unix(p) if p.is_relative() => Endpoint::Unix(base.join(p)),
            e => e,
        };
        if let Endpoint::Tcp(addr) = &endpoint
            && !is_loopback(addr)
        {
            tracing::warn!(%addr, "the result server listens beyond loopback: the controller's network must be trusted");
        }
        if !(1..=64).contains(&raw.output.client_queue) {
            return Err(invalid(
                "output.client_queue",
                format!("{} is not in 1..=64", raw.output.client_queue),
            ));
        }
        if !(1..=64).contains(&raw.output.max_clients) {
            return Err(invalid(
                "output.max_clients",
                format!("{} is not in 1..=64", raw.output.max_clients),
            ));
        }
        if !(10..=60_000).contains(&raw.output.write_timeout_ms) {
            return Err(invalid(
                "output.write_timeout_ms",
                format!("{} is not in 10..=60000", raw.output.write_timeout_ms),
            ));
        }
        let h = raw.telemetry.health_interval_s;
        if !(h.is_finite() && (0.1..=3600.0).contains(&h)) {
            return Err(invalid("telemetry.health_interval_s", format!("{h} is not in 0.1..=3600")));
        }
        Ok(Config {
            path: path.to_path_buf(),
            source,
            camera,
            pipeline: PipelineConfig {
                queue_capacity: raw.pipeline.queue_capacity,
                lossless: raw.pipeline.lossless,
                workers: raw.pipeline.workers,
            },
            preprocess,
            models,
            unet,
            adaptive: raw.adaptive,
            postprocess: raw.postprocess,
            threshold: raw.fusion.threshold,
            rectangles,
            plausibility: raw.fusion.plausibility,
            safety_margin_mm: margin,
            score_temperature: temperature,
            output: ServerConfig {
                endpoint,
                client_queue: raw.output.client_queue,
                max_clients: raw.output.max_clients,
                write_timeout: Duration::from_millis(raw.output.write_timeout_ms),
            },
            health_interval: Duration::from_secs_f64(h),
            low_confidence_band: raw.telemetry.low_confidence_band,
        })
    }
}

fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}
