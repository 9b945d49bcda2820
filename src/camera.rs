//! The live camera as a [`FrameSource`]: a D435 opened through the `uvc` crate (over rusb, or
//! the simulated D435), configured with brickseg's depth table (100 um units, clamps
//! 100..246 mm, disparity shift 86), streaming Z16 depth and YUYV colour, paired by timestamp.
//!
//! The stream description comes from the camera itself: intrinsics and depth-to-colour
//! extrinsics from its calibration tables (CRC-checked by `uvc`), serial and firmware from the
//! hardware monitor, the depth table as read back after writing it. Reconnects, the watchdog
//! and dropped transfers are `uvc`'s; they reach the logs through its health events.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use uvc::depth_config::DepthConfig;
use uvc::descriptors::Link;
use uvc::device::{Camera, HwmPipe};
use uvc::stream::{HealthEvent, Pairer, StreamKind, StreamOptions, StreamRequest, Streamer, VideoFrame};
use uvc::{Connector, Transport};

use crate::frame::{
    CameraSettings, DepthTable, DeviceInfo, Extrinsics, Frame, PixelFormat, StreamDescription, StreamInfo,
    UsbSpeed,
};
use crate::source::{CameraState, CameraStatus, FrameSource, SourceError};

/// What to stream.
#[derive(Debug, Clone)]
pub struct CameraOptions {
    pub width: u16,
    pub height: u16,
    /// Depth rate.
    pub fps: u32,
    /// Colour rate: the pairs come at the slower of the two.
    pub color_fps: u32,
    /// Bulk transfers in flight per stream (`uvc::stream::StreamOptions::transfers`).
    pub usb_transfers: usize,
    pub depth: DepthConfig,
    /// How depth and colour timestamps may differ and still pair ([`pair_tolerance_us`]).
    pub pair_tolerance_us: u32,
    /// How long `next_frame` waits for a pair before reporting the camera as silent. The
    /// `uvc` watchdog acts after 10 frame periods; this is longer, so it has had its chance.
    pub frame_timeout: Duration,
}

impl Default for CameraOptions {
    fn default() -> Self {
        CameraOptions {
            width: 848,
            height: 480,
            fps: 30,
            color_fps: 30,
            usb_transfers: StreamOptions::default().transfers,
            depth: DepthConfig::default(),
            pair_tolerance_us: pair_tolerance_us(30, 30),
            frame_timeout: Duration::from_secs(2),
        }
    }
}

/// Half a period of the faster stream: every frame of the slower one has exactly one frame of
/// the faster one that near (the pairer takes the first that comes), so at different rates the
/// partner is the closest frame, and the faster stream's other frames are let go.
pub fn pair_tolerance_us(depth_fps: u32, color_fps: u32) -> u32 {
    500_000 / depth_fps.max(color_fps).max(1)
}

fn camera_err(what: &str, e: impl std::fmt::Display) -> SourceError {
    SourceError::Camera(format!("{what}: {e}"))
}

/// A D435 streaming into the pipeline.
pub struct CameraSource {
    camera: Option<Camera>,
    connector: Arc<dyn Connector>,
    options: CameraOptions,
    desc: StreamDescription,
    streamer: Option<Streamer>,
    pairer: Pairer,
    status: Arc<CameraStatus>,
}

impl CameraSource {
    /// Opens and configures the camera behind `transport`; `connector` reopens it after a
    /// disconnect (the same device, found again by serial).
    pub fn open(
        transport: Box<dyn Transport>,
        connector: Arc<dyn Connector>,
        options: CameraOptions,
    ) -> Result<CameraSource, SourceError> {
        let camera = Camera::open(transport, HwmPipe::Xu).map_err(|e| camera_err("opening the camera", e))?;
        // Identity, calibration and the depth configuration with a status request pending, as
        // librealsense's invoke_powered keeps one around every command outside streaming.
        let powered =
            uvc::stream::Powered::up(&camera).map_err(|e| camera_err("powering the camera up", e))?;
        let info = camera.info().map_err(|e| camera_err("reading the camera's identity", e))?;
        if info.link == Link::Usb2 && options.width == 848 {
            return Err(SourceError::Camera(
                "the camera is on a USB 2 link, which offers no 848x480 depth: plug it into a USB 3 port"
                    .into(),
            ));
        }
        let (coeffs, rgb) =
            camera.calibration().map_err(|e| camera_err("reading the calibration tables", e))?;
        let table = camera.configure(&options.depth).map_err(|e| camera_err("writing the depth table", e))?;
        drop(powered);
        let (w, h) = (u32::from(options.width), u32::from(options.height));
        let e = rgb.depth_to_color();
        let desc = StreamDescription {
            device: DeviceInfo {
                model: info.model.to_string(),
                serial: info.serial.clone(),
                firmware: info.firmware.to_string(),
                usb_speed: match info.link {
                    Link::Usb3 => UsbSpeed::Super,
                    Link::Usb2 => UsbSpeed::High,
                },
            },
            depth: StreamInfo { width: w, height: h, format: PixelFormat::Z16, fps: options.fps },
            color: StreamInfo { width: w, height: h, format: PixelFormat::Yuyv, fps: options.color_fps },
            depth_units_um: table.depth_units as f32,
            depth_intrinsics: coeffs.depth_intrinsics(w, h),
            color_intrinsics: rgb.color_intrinsics(w, h),
            // uvc keeps librealsense's column-major rotation, a frame's is row-major.
            depth_to_color: Extrinsics::from_rs2_column_major(e.rotation, e.translation),
            baseline_mm: coeffs.baseline_mm.abs(),
            settings: CameraSettings {
                preset: preset_label(&options.depth),
                depth_table: DepthTable {
                    depth_units_um: table.depth_units,
                    depth_clamp_min: table.depth_clamp_min,
                    depth_clamp_max: table.depth_clamp_max,
                    disparity_shift: table.disparity_shift.max(0) as u32,
                },
                laser_power_mw: None,
            },
            provenance: vec![("source".into(), format!("live {} over {:?}", info.model, info.hwm_route))],
        };
        desc.validate().map_err(|e| camera_err("the camera's stream description", e))?;
        let pairer = Pairer::new(options.pair_tolerance_us);
        Ok(CameraSource {
            camera: Some(camera),
            connector,
            options,
            desc,
            streamer: None,
            pairer,
            status: Arc::new(CameraStatus::default()),
        })
    }

    /// Folds `uvc`'s health events into the shared status (they are logged where they
    /// happen). Drained on every frame, so the event channel never grows.
    fn drain_health(&self) {
        let Some(streamer) = &self.streamer else { return };
        for event in streamer.health.try_iter() {
            let st = &self.status;
            match event {
                HealthEvent::Started(_) | HealthEvent::Reconnected { .. } => {
                    st.set_state(CameraState::Streaming)
                }
                HealthEvent::Reconnecting { .. } => st.set_state(CameraState::Reconnecting),
                HealthEvent::Disconnected { .. } => {
                    st.set_state(CameraState::Disconnected);
                    st.reconnects.fetch_add(1, Ordering::Relaxed);
                }
                HealthEvent::FrameDropped { .. } => {
                    st.dropped_transfers.fetch_add(1, Ordering::Relaxed);
                }
                HealthEvent::FramesLost { count, .. } => {
                    st.lost_frames.fetch_add(u64::from(count), Ordering::Relaxed);
                }
                HealthEvent::Temperatures(t) => {
                    st.set_temperatures_c(t.projector_c.map(i32::from), t.asic_c.map(i32::from))
                }
                // Logged by uvc as they happen; nothing to count for the health line.
                HealthEvent::Stall { .. }
                | HealthEvent::MetadataShort { .. }
                | HealthEvent::WatchdogClearHalt { .. }
                | HealthEvent::WatchdogReopen { .. }
                | HealthEvent::Status(_)
                | HealthEvent::StatusMalformed { .. } => {}
            }
        }
    }

    fn fill(&self, depth: &VideoFrame, color: &VideoFrame, frame: &mut Frame) {
        frame.counter = u64::from(depth.metadata.frame_counter.unwrap_or(0));
        frame.device_timestamp_us = u64::from(depth.pts_us);
        frame.host_timestamp_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        frame.depth.clear();
        frame.depth.extend(depth.data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])));
        frame.color.clear();
        frame.color.extend_from_slice(&color.data);
        frame.mask = None;
    }
}

impl FrameSource for CameraSource {
    fn description(&self) -> &StreamDescription {
        &self.desc
    }

    fn start(&mut self) -> Result<(), SourceError> {
        let camera =
            self.camera.take().ok_or_else(|| SourceError::Camera("the camera was already started".into()))?;
        let requests = [(StreamKind::Depth, self.options.fps), (StreamKind::Color, self.options.color_fps)]
            .map(|(kind, fps)| StreamRequest {
                kind,
                width: self.options.width,
                height: self.options.height,
                fps,
            });
        let streamer = Streamer::start(
            camera,
            self.connector.clone(),
            requests.to_vec(),
            Some(self.options.depth.clone()),
            StreamOptions { transfers: self.options.usb_transfers, ..StreamOptions::default() },
        )
        .map_err(|e| camera_err("starting the streams", e))?;
        self.streamer = Some(streamer);
        self.status.set_state(CameraState::Streaming);
        Ok(())
    }

    fn camera_status(&self) -> Option<Arc<CameraStatus>> {
        Some(self.status.clone())
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        self.drain_health();
        let deadline = std::time::Instant::now() + self.options.frame_timeout;
        loop {
            let streamer = self.streamer.as_ref().ok_or(SourceError::NotStarted)?;
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let Ok(video) = streamer.frames.recv_timeout(left) else {
                return Err(SourceError::Camera(format!(
                    "no depth/colour pair for {:?} (the camera's watchdog and reconnects are in the log)",
                    self.options.frame_timeout
                )));
            };
            if let Some((depth, color)) = self.pairer.push(video) {
                self.fill(&depth, &color, frame);
                return Ok(true);
            }
        }
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        match self.streamer.take() {
            Some(s) => s.stop().map_err(|e| camera_err("stopping the streams", e)),
            None => Ok(()),
        }
    }
}

/// What the capture header records as the preset: the named preset and the advanced-mode
/// JSON written over it, or "unchanged".
fn preset_label(depth: &uvc::depth_config::DepthConfig) -> String {
    let named = depth.preset.map(|p| format!("{p:?}"));
    let json = depth.preset_json.as_ref().map(|p| format!("JSON {}", p.display()));
    match (named, json) {
        (None, None) => "unchanged".to_string(),
        (Some(n), None) => n,
        (None, Some(j)) => j,
        (Some(n), Some(j)) => format!("{n} then {j}"),
    }
}
