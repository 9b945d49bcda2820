//! Import of RealSense Viewer / SDK recordings (`.bag`, ROS1 bag format 2.0).
//!
//! # Why and how
//! A real D435 session recorded with the RealSense Viewer (or `rs2::recorder`) is a ROS1 bag v2
//! whose chunks are LZ4-frame compressed. The [`rosbag`] crate (0.6.3) walks the records and
//! decompresses the chunks; it decodes no message, so this module carries small pure parsers,
//! `fn(&[u8]) -> Result<T, BagError>`, for the ROS1 serialisations used by librealsense:
//! [`parse_image`] (sensor_msgs/Image), [`parse_camera_info`] (sensor_msgs/CameraInfo),
//! [`parse_transform`] (geometry_msgs/Transform), [`parse_float32`] (std_msgs/Float32),
//! [`parse_string`] (std_msgs/String), [`parse_key_value`] (diagnostic_msgs/KeyValue),
//! [`parse_stream_info`] (realsense_msgs/StreamInfo) and [`parse_uint32`] (std_msgs/UInt32).
//! ROS1 serialisation is little-endian, fields in declaration order, strings and variable arrays
//! prefixed by a `u32` element count, fixed arrays without prefix (ROS wiki "roscpp/Overview/
//! MessagesSerializationAndAdaptingTypes"; the message definitions are stored in the bag itself).
//!
//! # Topic map (librealsense `src/media/ros/ros_file_format.h`, `ros_topic`)
//! | topic | type | used for |
//! |---|---|---|
//! | `/file_version` | UInt32 | provenance (`bag.file_version`) |
//! | `/device_0/info` | KeyValue | model (`Name`), `Serial Number`, `Firmware Version`, `Usb Type Descriptor`, the rest to provenance |
//! | `/device_0/sensor_N/info` | KeyValue | sensor names, provenance |
//! | `/device_0/sensor_N/option/<name>/value` | Float32 | `Depth Units` (m per step), `Stereo Baseline` (mm), `Laser Power` (mW), `Visual Preset`; all to provenance |
//! | `/device_0/sensor_N/<Depth\|Color>_0/info` | StreamInfo | nominal fps, encoding |
//! | `.../<stream>_0/info/camera_info` | CameraInfo | intrinsics: K, D, `distortion_model` |
//! | `.../<stream>_0/image/data` | Image | the frames |
//! | `.../<stream>_0/image/metadata` | KeyValue | per-frame metadata ([`FramePairing`]) |
//! | `.../<stream>_0/tf/<ref>` | Transform | extrinsics from reference stream `<ref>` to this stream |
//!
//! Other topics (infrared, IMU, notifications, option descriptions) are skipped.
//!
//! # Extrinsics: which way the transform goes
//! librealsense's `ros_writer::write_extrinsics` writes, for each stream S, the pair returned by
//! `device::get_extrinsics(S)`: a reference-group id `ref` and the extrinsics fetched by
//! `try_fetch_extrinsics(pin_stream_of_ref, S)`, i.e. **from the reference stream to S**
//! (`p_S = R p_ref + t`, `rs2_transform_point_to_point` semantics). The quaternion comes from
//! `rot2quat` on librealsense's column-major rotation, which is the ordinary quaternion of the
//! matrix `M[row][col] = rotation[3*col + row]`, so the standard quaternion-to-matrix formula gives
//! the row-major rotation brickseg stores. With both `Depth_0/tf/r` and `Color_0/tf/r` read,
//! depth-to-colour is `T(ref->colour) * T(ref->depth)^-1`; in SDK recordings depth is the
//! reference (its tf is the identity), so depth-to-colour is the colour tf itself: about
//! +14.3 mm along x for a D435 (the colour imager sits beside the left IR imager, which is the
//! depth origin).
//!
//! # Frames and pairing
//! Every depth image becomes one [`Frame`]; its colour is the colour image whose header stamp is
//! nearest to the depth image's header stamp (ties go to the earlier colour image). A colour image
//! can therefore be used by several frames (the SDK's sample file has 2 depth and 1 colour image)
//! and a colour image nearest to no depth image is dropped. [`BagImport::pairing`] records, for
//! each frame, which images were used and how far apart they were, with their metadata.
//! Timestamps: `device_timestamp_us` is the depth image's header stamp (librealsense writes the
//! frame timestamp in ms there, in the domain named by the `timestamp_domain` metadata);
//! `host_timestamp_us` is the depth frame's `system_time` metadata (host ms since the Unix epoch),
//! 0 when absent; `counter` is the header `seq` (librealsense writes the frame number there).
//! Frames are returned in depth-timestamp order.
//!
//! # Colour
//! Colour is converted to RGB8: `rgb8` is copied, `bgr8`/`rgba8`/`bgra8` reordered, `YUYV`
//! (librealsense writes that format under its own name) and `yuv422` (ROS's name, which
//! librealsense uses for UYVY) through [`crate::pixel::yuyv_to_rgb`] (librealsense's
//! integer BT.601). Any other encoding is [`BagError::UnsupportedEncoding`].
//!
//! # Damage
//! The bag header's `index_pos` is checked against the file length before `rosbag` slices the
//! memory map (it would panic otherwise), the index section is walked too so a cut anywhere is
//! reported, and LZ4 frames carry a content checksum (the FLG byte of RealSense chunks sets it),
//! so a flipped byte in a chunk is reported by the decompressor. Errors name the chunk-section
//! record and its byte offset, or the topic and message index.
//!
//! # Memory
//! [`import_bag`] returns every frame in memory (about 1.5 MB per 640x480 frame pair). For real
//! sessions (minutes at 30 fps are gigabytes) use [`scan_bag`], which reads everything but the
//! pixels and builds the description and frame plan, then [`BagScan::for_each_frame`], which
//! decompresses the chunks a second time and hands out each frame as soon as its two images are
//! decoded, holding only images that wait for a partner.

mod convert;
mod precheck;
mod ros;
mod topics;

pub use convert::*;
use precheck::*;
pub use ros::*;
pub use topics::*;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use crate::frame::{
    CameraSettings, DepthTable, DeviceInfo, DistortionModel, Extrinsics, Frame, Intrinsics, MAX_DIMENSION,
    PixelFormat, StreamDescription, StreamInfo, UsbSpeed,
};
use crate::pixel::yuyv_to_rgb;

/// Everything imported from one `.bag`.
#[derive(Debug, Clone, PartialEq)]
pub struct BagImport {
    /// Device, streams, intrinsics, extrinsics, depth units, baseline, settings; provenance holds
    /// the source file name, every device-info entry and every sensor option as `bag.*` keys.
    pub description: StreamDescription,
    /// One frame per depth image, in timestamp order, colour RGB8 (see the module docs).
    pub frames: Vec<Frame>,
    /// For each entry of `frames`, how it was assembled.
    pub pairing: Vec<FramePairing>,
}

/// How one output frame was assembled from the bag's images.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePairing {
    /// Index of the depth image among the depth images, in file order.
    pub depth_index: usize,
    /// Index of the colour image used, among the colour images, in file order.
    pub color_index: usize,
    /// Header stamps, in microseconds.
    pub depth_timestamp_us: u64,
    pub color_timestamp_us: u64,
    /// `|depth - colour|` in microseconds.
    pub delta_us: u64,
    /// The depth image's `image/metadata` key/value pairs, in file order.
    pub depth_metadata: Vec<(String, String)>,
    /// The colour image's `image/metadata` key/value pairs, in file order.
    pub color_metadata: Vec<(String, String)>,
}

/// What went wrong while importing a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path} is not a ROS1 v2.0 bag: {reason}")]
    NotABag { path: PathBuf, reason: String },
    #[error("{path} is truncated: {reason}")]
    Truncated { path: PathBuf, reason: String },
    #[error("{path}: chunk-section record {record} (at byte {offset}) is damaged: {source}")]
    Chunk { path: PathBuf, record: usize, offset: u64, source: rosbag::Error },
    #[error("{path}: message record {message} of chunk-section record {record} is damaged: {source}")]
    ChunkMessage { path: PathBuf, record: usize, message: usize, source: rosbag::Error },
    #[error("{path}: index-section record {record} is damaged: {source}")]
    Index { path: PathBuf, record: usize, source: rosbag::Error },
    #[error("{path}: chunk-section record {record} (at byte {offset}) is damaged: {reason}")]
    ChunkSize { path: PathBuf, record: usize, offset: u64, reason: String },
    #[error(
        "message {message} of chunk-section record {record} refers to connection {conn}, which the bag never defined"
    )]
    UnknownConnection { record: usize, message: usize, conn: u32 },
    #[error("topic {topic} carries {found}, expected {expected}")]
    WrongType { topic: String, found: String, expected: &'static str },
    /// A pure parser's error: which message type, which field, at which byte of the message.
    #[error("{msg_type}.{field} at byte {offset}: {reason}")]
    Decode { msg_type: &'static str, field: &'static str, offset: usize, reason: String },
    /// A parser error placed in the bag: topic and 0-based message index on that topic.
    #[error("message {index} on topic {topic}: {source}")]
    InMessage { topic: String, index: usize, source: Box<BagError> },
    #[error("message {index} on topic {topic}: encoding {encoding:?} is not supported ({what})")]
    UnsupportedEncoding { topic: String, index: usize, encoding: String, what: &'static str },
    #[error("message {index} on topic {topic}: {reason}")]
    BadImage { topic: String, index: usize, reason: String },
    #[error("the bag has no {what} (topic {topic})")]
    Missing { what: &'static str, topic: String },
    #[error("the bag's values are inconsistent: {0}")]
    Inconsistent(String),
}

type Result<T> = std::result::Result<T, BagError>;

// ---------------------------------------------------------------------------------------------
// The importer: a scan (everything but pixels), then a decoding pass.
// ---------------------------------------------------------------------------------------------

/// One image as the scan sees it: where it sits and when it was taken, without its pixels.
struct ImageInfo {
    /// 0-based position among this stream's images, in file order.
    index: usize,
    stamp_ns: u64,
    seq: u32,
    bag_time: u64,
    width: u32,
    height: u32,
    depth_units: Option<f32>,
}

#[derive(Default)]
struct Collected {
    file_version: Option<u32>,
    device_info: Vec<(String, String)>,
    sensor_info: BTreeMap<u32, Vec<(String, String)>>,
    /// (sensor, option name) -> value.
    options: BTreeMap<(u32, String), f32>,
    stream_fps: BTreeMap<BagStream, u32>,
    camera_info: BTreeMap<BagStream, (String, Intrinsics)>,
    tf: BTreeMap<BagStream, (u32, RosTransform)>,
    images: BTreeMap<BagStream, Vec<ImageInfo>>,
    /// (stream, bag time of the message) -> metadata pairs.
    metadata: BTreeMap<(BagStream, u64), Vec<(String, String)>>,
    image_topic: BTreeMap<BagStream, String>,
}

fn in_msg(topic: &str, index: usize) -> impl Fn(BagError) -> BagError + '_ {
    move |e| BagError::InMessage { topic: topic.to_string(), index, source: Box::new(e) }
}

/// Parses an image message and checks its size against brickseg's limits.
fn checked_image<'a>(topic: &str, index: usize, data: &'a [u8]) -> Result<RosImage<'a>> {
    let img = parse_image(data).map_err(in_msg(topic, index))?;
    if img.width == 0 || img.height == 0 || img.width > MAX_DIMENSION || img.height > MAX_DIMENSION {
        return Err(BagError::BadImage {
            topic: topic.to_string(),
            index,
            reason: format!("{}x{} is outside 1..={MAX_DIMENSION} per side", img.width, img.height),
        });
    }
    Ok(img)
}

fn unsupported(topic: &str, index: usize, img: &RosImage<'_>) -> impl Fn(&'static str) -> BagError {
    let (topic, encoding) = (topic.to_string(), img.encoding.to_string());
    move |what| BagError::UnsupportedEncoding {
        topic: topic.clone(),
        index,
        encoding: encoding.clone(),
        what,
    }
}

impl Collected {
    fn take(
        &mut self,
        kind: &TopicKind,
        topic: &str,
        index: usize,
        bag_time: u64,
        data: &[u8],
    ) -> Result<()> {
        let wrap = in_msg(topic, index);
        match kind {
            TopicKind::FileVersion => self.file_version = Some(parse_uint32(data).map_err(wrap)?),
            TopicKind::DeviceInfo => {
                let (k, v) = parse_key_value(data).map_err(wrap)?;
                self.device_info.push((k.to_string(), v.to_string()));
            }
            TopicKind::SensorInfo { sensor } => {
                let (k, v) = parse_key_value(data).map_err(wrap)?;
                self.sensor_info.entry(*sensor).or_default().push((k.to_string(), v.to_string()));
            }
            TopicKind::OptionValue { sensor, name } => {
                let v = parse_float32(data).map_err(wrap)?;
                self.options.insert((*sensor, name.clone()), v);
            }
            TopicKind::StreamInfo { stream, .. } => {
                self.stream_fps.insert(*stream, parse_stream_info(data).map_err(wrap)?.fps);
            }
            TopicKind::CameraInfo { stream, .. } => {
                let ci = parse_camera_info(data).map_err(wrap)?;
                let intr = intrinsics_from_camera_info(&ci).map_err(|reason| BagError::InMessage {
                    topic: topic.to_string(),
                    index,
                    source: Box::new(BagError::Inconsistent(reason)),
                })?;
                self.camera_info.insert(*stream, (topic.to_string(), intr));
            }
            TopicKind::Extrinsics { stream, reference, .. } => {
                self.tf.insert(*stream, (*reference, parse_transform(data).map_err(wrap)?));
            }
            TopicKind::ImageMetadata { stream, .. } => {
                let (k, v) = parse_key_value(data).map_err(wrap)?;
                self.metadata.entry((*stream, bag_time)).or_default().push((k.to_string(), v.to_string()));
            }
            TopicKind::ImageData { stream, .. } => {
                let img = checked_image(topic, index, data)?;
                // Check the encoding now so a bad one is reported before any frame is produced.
                match stream {
                    BagStream::Depth => check_depth_encoding(&img),
                    BagStream::Color => check_color_encoding(&img).map(|_| ()),
                }
                .map_err(unsupported(topic, index, &img))?;
                self.image_topic.entry(*stream).or_insert_with(|| topic.to_string());
                let list = self.images.entry(*stream).or_default();
                list.push(ImageInfo {
                    index: list.len(),
                    stamp_ns: img.header.stamp_ns,
                    seq: img.header.seq,
                    bag_time,
                    width: img.width,
                    height: img.height,
                    depth_units: img.depth_units,
                });
            }
            TopicKind::Other => {}
        }
        Ok(())
    }
}

/// Opens a bag after [`precheck()`], and checks that its index section is complete: it must hold
/// the header's `conn_count` connection and `chunk_count` chunk-info records (the index is not
/// needed for reading, but walking it tells a cut or damaged tail).
fn open(path: &Path) -> Result<(Layout, RosBag)> {
    let layout = precheck(path)?;
    let bag = RosBag::new(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::InvalidData {
            BagError::NotABag { path: path.to_path_buf(), reason: e.to_string() }
        } else {
            BagError::Io { path: path.to_path_buf(), source: e }
        }
    })?;
    let (mut n_conn, mut n_chunk_info) = (0u32, 0u32);
    for (record, r) in bag.index_records().enumerate() {
        match r {
            Ok(IndexRecord::Connection(_)) => n_conn += 1,
            Ok(IndexRecord::ChunkInfo(_)) => n_chunk_info += 1,
            Ok(IndexRecord::IndexData(_)) => {}
            Err(source) => return Err(BagError::Index { path: path.to_path_buf(), record, source }),
        }
    }
    if (n_conn, n_chunk_info) != (bag.get_conn_count(), bag.get_chunk_count()) {
        return Err(BagError::Truncated {
            path: path.to_path_buf(),
            reason: format!(
                "the index section holds {n_conn} connections and {n_chunk_info} chunk infos, the header \
                 promises {} and {}",
                bag.get_conn_count(),
                bag.get_chunk_count()
            ),
        });
    }
    Ok((layout, bag))
}

/// Visits every message of the chunk section in file order with its topic's kind, the topic,
/// the message's 0-based index on that topic, its bag time and its bytes. Connection records
/// are checked against the message type each known topic must carry.
fn walk<E: From<BagError>>(
    path: &Path,
    layout: &Layout,
    bag: &RosBag,
    mut visit: impl FnMut(&TopicKind, &str, usize, u64, &[u8]) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    let mut conns: BTreeMap<u32, (String, TopicKind)> = BTreeMap::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for (record, rec) in bag.chunk_records().enumerate() {
        let offset = layout.record_offsets.get(record).copied().unwrap_or(layout.index_pos);
        let rec =
            rec.map_err(|source| BagError::Chunk { path: path.to_path_buf(), record, offset, source })?;
        let ChunkRecord::Chunk(chunk) = rec else { continue };
        for (message, m) in chunk.messages().enumerate() {
            let m = m.map_err(|source| BagError::ChunkMessage {
                path: path.to_path_buf(),
                record,
                message,
                source,
            })?;
            match m {
                MessageRecord::Connection(c) => {
                    let kind = classify_topic(c.topic);
                    if let Some(expected) = expected_type(&kind)
                        && c.tp != expected
                    {
                        return Err(BagError::WrongType {
                            topic: c.topic.to_string(),
                            found: c.tp.to_string(),
                            expected,
                        }
                        .into());
                    }
                    conns.insert(c.id, (c.topic.to_string(), kind));
                }
                MessageRecord::MessageData(md) => {
                    let Some((topic, kind)) = conns.get(&md.conn_id) else {
                        return Err(BagError::UnknownConnection { record, message, conn: md.conn_id }.into());
                    };
                    // Counted per topic: a bag may hold several connections for one topic.
                    let n = counts.entry(topic.clone()).or_default();
                    let index = *n;
                    *n += 1;
                    visit(kind, topic, index, md.time, md.data)?;
                }
            }
        }
    }
    Ok(())
}

/// Puts frames together during the decoding pass. Images arrive in file order per stream; a
/// frame is ready once its depth image and its colour image have both arrived, and frames leave
/// in plan order. A colour image is kept only until the last frame that uses it has left, so
/// memory holds just the images waiting for a partner.
struct Assembler {
    /// For each output position: (depth image index, colour image index).
    plan: Vec<(usize, usize)>,
    position_of_depth: Vec<usize>,
    last_use: Vec<Option<usize>>,
    depth_buf: BTreeMap<usize, Vec<u16>>,
    color_buf: BTreeMap<usize, Vec<u8>>,
    depth_seen: usize,
    color_seen: usize,
    next: usize,
}

impl Assembler {
    fn new(plan: Vec<(usize, usize)>, color_images: usize) -> Self {
        let mut position_of_depth = vec![usize::MAX; plan.len()];
        let mut last_use = vec![None; color_images];
        for (p, &(d, c)) in plan.iter().enumerate() {
            if let Some(slot) = position_of_depth.get_mut(d) {
                *slot = p;
            }
            if let Some(slot) = last_use.get_mut(c) {
                *slot = Some(p);
            }
        }
        Assembler {
            plan,
            position_of_depth,
            last_use,
            depth_buf: BTreeMap::new(),
            color_buf: BTreeMap::new(),
            depth_seen: 0,
            color_seen: 0,
            next: 0,
        }
    }

    /// The next depth image in file order.
    fn depth(&mut self, data: Vec<u16>) -> std::result::Result<(), String> {
        let p = *self
            .position_of_depth
            .get(self.depth_seen)
            .ok_or_else(|| format!("more than {} depth images", self.position_of_depth.len()))?;
        self.depth_seen += 1;
        self.depth_buf.insert(p, data);
        Ok(())
    }

    /// Whether any frame uses the next colour image (if not, it need not be decoded).
    fn color_needed(&self) -> bool {
        self.last_use.get(self.color_seen).copied().flatten().is_some()
    }

    /// The next colour image in file order: `Some` when [`Self::color_needed`], else `None`.
    fn color(&mut self, data: Option<Vec<u8>>) {
        if let Some(d) = data {
            self.color_buf.insert(self.color_seen, d);
        }
        self.color_seen += 1;
    }

    /// The next ready frame: (output position, depth, colour).
    fn pop(&mut self) -> Option<(usize, Vec<u16>, Vec<u8>)> {
        let &(_, c) = self.plan.get(self.next)?;
        if !self.depth_buf.contains_key(&self.next) || !self.color_buf.contains_key(&c) {
            return None;
        }
        let p = self.next;
        let depth = self.depth_buf.remove(&p)?;
        let color = if self.last_use[c] == Some(p) {
            self.color_buf.remove(&c)?
        } else {
            self.color_buf.get(&c)?.clone()
        };
        self.next += 1;
        Some((p, depth, color))
    }

    /// Checks every frame left and every image arrived.
    fn finish(&self) -> std::result::Result<(), String> {
        if self.next != self.plan.len() || self.color_seen != self.last_use.len() {
            return Err(format!(
                "{} of {} frames assembled, {} of {} colour images seen",
                self.next,
                self.plan.len(),
                self.color_seen,
                self.last_use.len()
            ));
        }
        Ok(())
    }
}

/// The frame plan: depth images in header-stamp order (stable), each with the colour image of
/// nearest stamp (ties to the earlier image). Returns (depth index, colour index) pairs;
/// empty when either list is.
pub fn plan_pairs(depth_stamps: &[u64], color_stamps: &[u64]) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (0..depth_stamps.len()).collect();
    order.sort_by_key(|&i| depth_stamps[i]);
    order.into_iter().filter_map(|d| Some((d, nearest(color_stamps, depth_stamps[d])?))).collect()
}

/// What the output frame at one position is made of, besides its pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Planned {
    counter: u64,
    device_timestamp_us: u64,
    host_timestamp_us: u64,
}

/// A scanned bag: its description and frame plan, read without keeping any pixels. Frames are
/// decoded by [`BagScan::for_each_frame`], a second pass that holds only the few images waiting
/// for their partner, so recordings far larger than memory can be converted.
#[derive(Debug, Clone)]
pub struct BagScan {
    path: PathBuf,
    /// As in [`BagImport::description`].
    pub description: StreamDescription,
    /// One entry per output frame, in output order (depth-timestamp order).
    pub pairing: Vec<FramePairing>,
    plan: Vec<Planned>,
    color_images: usize,
}

/// Scans a RealSense `.bag` (first pass): checks the file, reads every message except the
/// pixels, builds the description and pairs the images (module docs). Every image message is
/// parsed and its encoding checked, so [`BagScan::for_each_frame`] fails only if the file is
/// changed or damaged in between.
pub fn scan_bag(path: &Path) -> Result<BagScan> {
    let (layout, bag) = open(path)?;
    let mut got = Collected::default();
    walk(path, &layout, &bag, |kind, topic, index, t, data| got.take(kind, topic, index, t, data))?;
    assemble(path, got)
}

impl BagScan {
    /// Number of frames [`BagScan::for_each_frame`] delivers.
    pub fn len(&self) -> usize {
        self.pairing.len()
    }

    /// Whether there are no frames (never the case for a scan that succeeded).
    pub fn is_empty(&self) -> bool {
        self.pairing.is_empty()
    }

    /// Decodes the frames (second pass) and hands each to `on_frame` in order, with its
    /// pairing. Stops at the first error, the callback's included; `E` is the caller's error
    /// type (`BagError` itself, or e.g. `anyhow::Error`).
    pub fn for_each_frame<E: From<BagError>>(
        &self,
        mut on_frame: impl FnMut(Frame, &FramePairing) -> std::result::Result<(), E>,
    ) -> std::result::Result<(), E> {
        let (layout, bag) = open(&self.path)?;
        let plan = self.pairing.iter().map(|p| (p.depth_index, p.color_index)).collect();
        let mut asm = Assembler::new(plan, self.color_images);
        let changed = |what: String| {
            BagError::Inconsistent(format!("{} changed since it was scanned: {what}", self.path.display()))
        };
        walk(&self.path, &layout, &bag, |kind, topic, index, _, data| -> std::result::Result<(), E> {
            let TopicKind::ImageData { stream, .. } = kind else { return Ok(()) };
            let img = checked_image(topic, index, data)?;
            match stream {
                BagStream::Depth => asm
                    .depth(depth_from_image(&img).map_err(unsupported(topic, index, &img))?)
                    .map_err(changed)?,
                BagStream::Color => {
                    let rgb = if asm.color_needed() {
                        Some(rgb_from_image(&img).map_err(unsupported(topic, index, &img))?)
                    } else {
                        None
                    };
                    asm.color(rgb);
                }
            }
            while let Some((p, depth, color)) = asm.pop() {
                let pl = self.plan[p];
                let frame = Frame {
                    counter: pl.counter,
                    device_timestamp_us: pl.device_timestamp_us,
                    host_timestamp_us: pl.host_timestamp_us,
                    depth,
                    color,
                    mask: None,
                    metadata: None,
                };
                on_frame(frame, &self.pairing[p])?;
            }
            Ok(())
        })?;
        asm.finish().map_err(|what| E::from(changed(what)))
    }
}

/// Imports a RealSense `.bag` into memory: [`scan_bag`] then [`BagScan::for_each_frame`]. See
/// the module docs for what is read from where, how depth and colour are paired, and which
/// errors can come back. The description passes [`StreamDescription::validate`]. For long
/// recordings use the two steps directly and write each frame out as it comes.
pub fn import_bag(path: &Path) -> Result<BagImport> {
    let scan = scan_bag(path)?;
    let mut frames = Vec::with_capacity(scan.len());
    scan.for_each_frame(|f, _| {
        frames.push(f);
        Ok::<(), BagError>(())
    })?;
    Ok(BagImport { description: scan.description, frames, pairing: scan.pairing })
}

fn assemble(path: &Path, mut got: Collected) -> Result<BagScan> {
    let depth_topic = "/device_0/sensor_0/Depth_0/image/data";
    let color_topic = "/device_0/sensor_1/Color_0/image/data";
    let missing = |what, topic: &str| BagError::Missing { what, topic: topic.to_string() };
    let depth_imgs =
        got.images.remove(&BagStream::Depth).ok_or_else(|| missing("depth image", depth_topic))?;
    let color_imgs =
        got.images.remove(&BagStream::Color).ok_or_else(|| missing("colour image", color_topic))?;
    let (_, depth_intr) = got
        .camera_info
        .remove(&BagStream::Depth)
        .ok_or_else(|| missing("depth intrinsics", "/device_0/sensor_0/Depth_0/info/camera_info"))?;
    let (_, color_intr) = got
        .camera_info
        .remove(&BagStream::Color)
        .ok_or_else(|| missing("colour intrinsics", "/device_0/sensor_1/Color_0/info/camera_info"))?;

    // Every image of a stream must match that stream's CameraInfo.
    for (stream, imgs, intr) in
        [(BagStream::Depth, &depth_imgs, &depth_intr), (BagStream::Color, &color_imgs, &color_intr)]
    {
        let topic = got.image_topic.get(&stream).cloned().unwrap_or_default();
        for (index, im) in imgs.iter().enumerate() {
            if (im.width, im.height) != (intr.width, intr.height) {
                return Err(BagError::BadImage {
                    topic,
                    index,
                    reason: format!(
                        "{} image is {}x{} but its camera_info says {}x{}",
                        stream.name(),
                        im.width,
                        im.height,
                        intr.width,
                        intr.height
                    ),
                });
            }
        }
    }

    let (depth_ref, depth_tf) = got
        .tf
        .remove(&BagStream::Depth)
        .ok_or_else(|| missing("depth extrinsics", "/device_0/sensor_0/Depth_0/tf/0"))?;
    let (color_ref, color_tf) = got
        .tf
        .remove(&BagStream::Color)
        .ok_or_else(|| missing("colour extrinsics", "/device_0/sensor_1/Color_0/tf/0"))?;
    if depth_ref != color_ref {
        return Err(BagError::Inconsistent(format!(
            "depth extrinsics are relative to reference {depth_ref}, colour ones to {color_ref}"
        )));
    }
    let depth_to_color = depth_to_color_from_tf(&depth_tf, &color_tf).map_err(BagError::Inconsistent)?;

    // Depth units: the option is in metres per step; the D4 depth table holds whole micrometres
    // (d435-protocol.md section 5.3), so the float32 value is rounded to the nearest micrometre.
    let option = |name: &str| got.options.iter().find(|((_, n), _)| n == name).map(|(_, v)| *v);
    // Newer recorders also append the units to each depth image; the option wins when both exist.
    let depth_units_m = option("Depth Units")
        .or_else(|| depth_imgs.iter().find_map(|d| d.depth_units))
        .ok_or_else(|| missing("depth units", "/device_0/sensor_0/option/Depth Units/value"))?;
    let depth_units_um = (depth_units_m as f64 * 1e6).round();
    if !(depth_units_um >= 1.0 && depth_units_um <= u32::MAX as f64) {
        return Err(BagError::Inconsistent(format!("depth units {depth_units_m} m are not positive")));
    }
    let baseline_mm = option("Stereo Baseline")
        .ok_or_else(|| missing("stereo baseline", "/device_0/sensor_0/option/Stereo Baseline/value"))?
        .abs(); // librealsense takes fabs() of the calibration's baseline (d435-protocol.md 4.5)

    let info = |key: &str| got.device_info.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str());
    let device = DeviceInfo {
        model: info("Name").unwrap_or("").to_string(),
        serial: info("Serial Number").unwrap_or("").to_string(),
        firmware: info("Firmware Version").unwrap_or("").to_string(),
        usb_speed: usb_speed(info("Usb Type Descriptor")),
    };

    let depth_stamps: Vec<u64> = depth_imgs.iter().map(|d| d.stamp_ns).collect();
    let color_stamps: Vec<u64> = color_imgs.iter().map(|c| c.stamp_ns).collect();
    let mut plan = Vec::with_capacity(depth_imgs.len());
    let mut pairing = Vec::with_capacity(depth_imgs.len());
    for (di, ci) in plan_pairs(&depth_stamps, &color_stamps) {
        let (d, c) = (&depth_imgs[di], &color_imgs[ci]);
        let depth_metadata = got.metadata.get(&(BagStream::Depth, d.bag_time)).cloned().unwrap_or_default();
        let color_metadata = got.metadata.get(&(BagStream::Color, c.bag_time)).cloned().unwrap_or_default();
        let host_timestamp_us = depth_metadata
            .iter()
            .find(|(k, _)| k == "system_time")
            .and_then(|(_, v)| v.parse::<f64>().ok())
            .filter(|v| v.is_finite() && *v >= 0.0)
            .map(|ms| (ms * 1000.0).round() as u64)
            .unwrap_or(0);
        plan.push(Planned {
            counter: d.seq as u64,
            device_timestamp_us: ns_to_us(d.stamp_ns),
            host_timestamp_us,
        });
        pairing.push(FramePairing {
            depth_index: d.index,
            color_index: ci,
            depth_timestamp_us: ns_to_us(d.stamp_ns),
            color_timestamp_us: ns_to_us(c.stamp_ns),
            delta_us: ns_to_us(d.stamp_ns.abs_diff(c.stamp_ns)),
            depth_metadata,
            color_metadata,
        });
    }

    // Nominal rate from the stream's StreamInfo; failing that, the first image's "Actual Fps"
    // metadata (librealsense writes both); a rate is needed to replay at the recorded pace.
    let actual_fps = |s: BagStream, first_bag_time: Option<u64>| {
        let md = got.metadata.get(&(s, first_bag_time?))?;
        md.iter().find(|(k, _)| k == "Actual Fps")?.1.parse::<u32>().ok()
    };
    let mut rates = [0u32; 2];
    for (slot, s, first) in [
        (0, BagStream::Depth, depth_imgs.first().map(|d| d.bag_time)),
        (1, BagStream::Color, color_imgs.first().map(|c| c.bag_time)),
    ] {
        rates[slot] = got
            .stream_fps
            .get(&s)
            .copied()
            .filter(|&f| f > 0)
            .or_else(|| actual_fps(s, first))
            .filter(|&f| f > 0)
            .ok_or_else(|| {
                BagError::Inconsistent(format!("the {} stream's frame rate is recorded nowhere", s.name()))
            })?;
    }
    let fps = |s| if s == BagStream::Depth { rates[0] } else { rates[1] };
    let mut provenance = vec![(
        "source".to_string(),
        format!("RealSense bag {}", path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()),
    )];
    if let Some(v) = got.file_version {
        provenance.push(("bag.file_version".to_string(), v.to_string()));
    }
    for (k, v) in &got.device_info {
        provenance.push((format!("bag.device.{k}"), v.clone()));
    }
    for (s, kv) in &got.sensor_info {
        for (k, v) in kv {
            provenance.push((format!("bag.sensor_{s}.{k}"), v.clone()));
        }
    }
    for ((s, name), v) in &got.options {
        provenance.push((format!("bag.sensor_{s}.option.{name}"), v.to_string()));
    }
    if let Some((_, v)) =
        pairing.first().and_then(|p| p.depth_metadata.iter().find(|(k, _)| k == "timestamp_domain"))
    {
        provenance.push(("bag.timestamp_domain".to_string(), v.clone()));
    }
    provenance.push((
        "bag.pairing".to_string(),
        "each depth image with the colour image of nearest header stamp".to_string(),
    ));
    provenance.push((
        "bag.depth_table".to_string(),
        "clamps and disparity shift are not recorded in a .bag; the D435 defaults (0, 65536, 0) are assumed"
            .to_string(),
    ));

    let description = StreamDescription {
        device,
        depth: StreamInfo {
            width: depth_intr.width,
            height: depth_intr.height,
            format: PixelFormat::Z16,
            fps: fps(BagStream::Depth),
        },
        color: StreamInfo {
            width: color_intr.width,
            height: color_intr.height,
            format: PixelFormat::Rgb8,
            fps: fps(BagStream::Color),
        },
        depth_units_um: depth_units_um as f32,
        depth_intrinsics: depth_intr,
        color_intrinsics: color_intr,
        depth_to_color,
        baseline_mm,
        settings: CameraSettings {
            preset: option("Visual Preset").map(preset_name).unwrap_or_else(|| "unknown".to_string()),
            // D435 defaults from d435-protocol.md section 5.3 (STDepthTableControl).
            depth_table: DepthTable {
                depth_units_um: depth_units_um as u32,
                depth_clamp_min: 0,
                depth_clamp_max: 65536,
                disparity_shift: 0,
            },
            laser_power_mw: option("Laser Power"),
        },
        provenance,
    };
    description.validate().map_err(BagError::Inconsistent)?;
    Ok(BagScan { path: path.to_path_buf(), description, pairing, plan, color_images: color_imgs.len() })
}

/// Index of the value in `stamps` nearest to `t` (ties go to the earlier index); `None` if empty.
pub fn nearest(stamps: &[u64], t: u64) -> Option<usize> {
    let mut best: Option<(u64, usize)> = None;
    for (i, &s) in stamps.iter().enumerate() {
        let d = s.abs_diff(t);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, i));
        }
    }
    best.map(|(_, i)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ros_string(out: &mut Vec<u8>, s: &str) {
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    }

    fn header_bytes(seq: u32, secs: u32, nsecs: u32) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&secs.to_le_bytes());
        b.extend_from_slice(&nsecs.to_le_bytes());
        ros_string(&mut b, "");
        b
    }

    fn image_bytes(w: u32, h: u32, enc: &str, step: u32, data: &[u8]) -> Vec<u8> {
        let mut b = header_bytes(7, 360, 814_040_424);
        b.extend_from_slice(&h.to_le_bytes());
        b.extend_from_slice(&w.to_le_bytes());
        ros_string(&mut b, enc);
        b.push(0);
        b.extend_from_slice(&step.to_le_bytes());
        b.extend_from_slice(&(data.len() as u32).to_le_bytes());
        b.extend_from_slice(data);
        b
    }

    #[test]
    fn image_parses_and_rejects_mutations() {
        let data: Vec<u8> = (0..2 * 3 * 2).map(|i| i as u8).collect();
        let msg = image_bytes(3, 2, "mono16", 6, &data);
        let img = parse_image(&msg).unwrap();
        assert_eq!((img.width, img.height, img.step, img.encoding), (3, 2, 6, "mono16"));
        assert_eq!(img.header.seq, 7);
        assert_eq!(img.header.stamp_ns, 360_814_040_424);
        assert_eq!(img.data, &data[..]);
        assert_eq!(img.depth_units, None);
        assert_eq!(depth_from_image(&img).unwrap(), vec![0x0100, 0x0302, 0x0504, 0x0706, 0x0908, 0x0b0a]);

        // librealsense's trailing depth_units.
        let mut ext = msg.clone();
        ext.extend_from_slice(&0.001f32.to_le_bytes());
        assert_eq!(parse_image(&ext).unwrap().depth_units, Some(0.001));
        // Odd trailing bytes, any truncation, and a data length that disagrees with step*height.
        let mut junk = msg.clone();
        junk.push(1);
        assert!(parse_image(&junk).is_err());
        for cut in 0..msg.len() {
            assert!(parse_image(&msg[..cut]).is_err(), "cut at {cut}");
        }
        let wrong = image_bytes(3, 2, "mono16", 8, &data);
        let e = parse_image(&wrong).unwrap_err().to_string();
        assert!(e.contains("data") && e.contains("16"), "{e}");
    }

    #[test]
    fn colour_conversions() {
        // 2x1 BGR8 with step padding of 2 bytes.
        let bgr = [1u8, 2, 3, 4, 5, 6, 99, 99];
        let msg = image_bytes(2, 1, "bgr8", 8, &bgr);
        assert_eq!(rgb_from_image(&parse_image(&msg).unwrap()).unwrap(), vec![3, 2, 1, 6, 5, 4]);
        let rgba = [1u8, 2, 3, 255, 4, 5, 6, 255];
        let msg = image_bytes(2, 1, "rgba8", 8, &rgba);
        assert_eq!(rgb_from_image(&parse_image(&msg).unwrap()).unwrap(), vec![1, 2, 3, 4, 5, 6]);
        // YUYV and UYVY of the same pixels agree.
        let yuyv = [100u8, 90, 150, 200];
        let uyvy = [90u8, 100, 200, 150];
        let a = rgb_from_image(&parse_image(&image_bytes(2, 1, "YUYV", 4, &yuyv)).unwrap()).unwrap();
        let b = rgb_from_image(&parse_image(&image_bytes(2, 1, "yuv422", 4, &uyvy)).unwrap()).unwrap();
        assert_eq!(a, b);
        assert!(rgb_from_image(&parse_image(&image_bytes(2, 1, "mono8", 2, &[0, 0])).unwrap()).is_err());
    }

    #[test]
    fn small_messages() {
        assert_eq!(parse_float32(&0.001f32.to_le_bytes()).unwrap(), 0.001);
        assert!(parse_float32(&[0, 0, 0]).is_err());
        assert!(parse_float32(&[0, 0, 0, 0, 0]).is_err());
        let mut kv = Vec::new();
        ros_string(&mut kv, "Serial Number");
        ros_string(&mut kv, "728612070259");
        assert_eq!(parse_key_value(&kv).unwrap(), ("Serial Number", "728612070259"));
        kv[0] = 200; // key length beyond the message
        assert!(parse_key_value(&kv).is_err());
        let mut s = Vec::new();
        ros_string(&mut s, "\u{00e9}");
        assert_eq!(parse_string(&s).unwrap(), "\u{00e9}");
        s[4] = 0xff;
        assert!(parse_string(&s).is_err());
        let mut si = 6u32.to_le_bytes().to_vec();
        ros_string(&mut si, "mono16");
        si.push(0);
        assert_eq!(
            parse_stream_info(&si).unwrap(),
            RosStreamInfo { fps: 6, encoding: "mono16", is_recommended: false }
        );
        assert!(parse_transform(&[0u8; 55]).is_err());
        let mut tf = Vec::new();
        for v in [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0f64] {
            tf.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(parse_transform(&tf).unwrap().translation, [0.01, 0.0, 0.0]);
    }

    #[test]
    fn camera_info_rejects_huge_d() {
        let mut b = header_bytes(0, 0, 0);
        b.extend_from_slice(&480u32.to_le_bytes());
        b.extend_from_slice(&640u32.to_le_bytes());
        ros_string(&mut b, "Brown Conrady");
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        let e = parse_camera_info(&b).unwrap_err().to_string();
        assert!(e.contains("sensor_msgs/CameraInfo.D"), "{e}");
    }

    #[test]
    fn topics() {
        assert_eq!(classify_topic("/file_version"), TopicKind::FileVersion);
        assert_eq!(classify_topic("/device_0/info"), TopicKind::DeviceInfo);
        assert_eq!(
            classify_topic("/device_0/sensor_0/option/Depth Units/value"),
            TopicKind::OptionValue { sensor: 0, name: "Depth Units".to_string() }
        );
        assert_eq!(classify_topic("/device_0/sensor_0/option/Depth Units/description"), TopicKind::Other);
        assert_eq!(
            classify_topic("/device_0/sensor_1/Color_0/tf/0"),
            TopicKind::Extrinsics { sensor: 1, stream: BagStream::Color, reference: 0 }
        );
        assert_eq!(
            classify_topic("/device_0/sensor_0/Depth_0/image/data"),
            TopicKind::ImageData { sensor: 0, stream: BagStream::Depth }
        );
        assert_eq!(classify_topic("/device_0/sensor_0/Infrared_1/image/data"), TopicKind::Other);
        assert_eq!(classify_topic("/device_1/info"), TopicKind::Other);
        assert_eq!(classify_topic("/device_0/sensor_x/info"), TopicKind::Other);
    }

    #[test]
    fn transforms_compose() {
        // A 90-degree rotation about z plus a translation; composing with its inverse is identity.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let a = RosTransform { translation: [0.01, 0.02, 0.03], rotation: [0.0, 0.0, h, h] };
        let e = depth_to_color_from_tf(&a, &a).unwrap();
        for (v, w) in e.rotation.iter().zip(Extrinsics::IDENTITY.rotation) {
            assert!((v - w).abs() < 1e-6);
        }
        assert!(e.translation.iter().all(|t| t.abs() < 1e-7));
        // Identity depth tf: depth-to-colour is the colour tf; rotation by +90 deg about z maps
        // x to y.
        let id = RosTransform { translation: [0.0; 3], rotation: [0.0, 0.0, 0.0, 1.0] };
        let e = depth_to_color_from_tf(&id, &a).unwrap();
        let p = e.transform([1.0, 0.0, 0.0]);
        assert!((p[0] - 0.01).abs() < 1e-6 && (p[1] - 1.02).abs() < 1e-6 && (p[2] - 0.03).abs() < 1e-6);
        let bad = RosTransform { translation: [0.0; 3], rotation: [0.0, 0.0, 0.0, 2.0] };
        assert!(depth_to_color_from_tf(&id, &bad).is_err());
    }

    #[test]
    fn nearest_rule() {
        assert_eq!(nearest(&[], 5), None);
        assert_eq!(nearest(&[10, 20, 30], 24), Some(1));
        assert_eq!(nearest(&[10, 20, 30], 25), Some(1)); // tie: earlier
        assert_eq!(nearest(&[10, 20, 30], 26), Some(2));
        assert_eq!(nearest(&[10, 20, 30], 0), Some(0));
    }

    proptest::proptest! {
        /// Whatever the bytes, the parsers return (an error or a value) and never panic.
        #[test]
        fn parsers_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..400)) {
            let _ = parse_image(&bytes);
            let _ = parse_camera_info(&bytes);
            let _ = parse_transform(&bytes);
            let _ = parse_float32(&bytes);
            let _ = parse_uint32(&bytes);
            let _ = parse_string(&bytes);
            let _ = parse_key_value(&bytes);
            let _ = parse_stream_info(&bytes);
            let _ = claimed_chunk_size(&bytes);
        }

        /// A valid image message with one byte changed either parses to an image whose data
        /// length still equals step * height, or is an error.
        #[test]
        fn mutated_images_stay_consistent(pos in 0usize..200, val in proptest::num::u8::ANY) {
            let data: Vec<u8> = (0..2 * 4 * 3).map(|i| i as u8).collect();
            let mut msg = image_bytes(4, 3, "mono16", 8, &data);
            let pos = pos % msg.len();
            msg[pos] = val;
            if let Ok(img) = parse_image(&msg) {
                proptest::prop_assert_eq!(img.data.len() as u64, img.step as u64 * img.height as u64);
            }
        }
    }

    proptest::proptest! {
        /// The streaming assembler, fed the images in any interleaving of the two streams (each
        /// in file order), gives exactly the frames the in-memory pairing would; and the plan
        /// has every depth image once, in stamp order, each with a nearest colour image.
        #[test]
        fn assembler_matches_the_in_memory_pairing(
            depth_stamps in proptest::collection::vec(0u64..1000, 1..12),
            color_stamps in proptest::collection::vec(0u64..1000, 1..12),
            interleave in proptest::collection::vec(proptest::bool::ANY, 0..30),
        ) {
            let plan = plan_pairs(&depth_stamps, &color_stamps);
            let depth_data = |i: usize| vec![i as u16; 3];
            let color_data = |i: usize| vec![i as u8; 2];
            let mut asm = Assembler::new(plan.clone(), color_stamps.len());
            let mut out = Vec::new();
            let (mut di, mut ci, mut k) = (0, 0, 0);
            while di < depth_stamps.len() || ci < color_stamps.len() {
                let depth_next = ci == color_stamps.len()
                    || (di < depth_stamps.len() && interleave.get(k).copied().unwrap_or(true));
                k += 1;
                if depth_next {
                    asm.depth(depth_data(di)).unwrap();
                    di += 1;
                } else {
                    let d = asm.color_needed().then(|| color_data(ci));
                    asm.color(d);
                    ci += 1;
                }
                while let Some(f) = asm.pop() {
                    out.push(f);
                }
            }
            asm.finish().unwrap();
            let want: Vec<_> =
                plan.iter().enumerate().map(|(p, &(d, c))| (p, depth_data(d), color_data(c))).collect();
            proptest::prop_assert_eq!(out, want);
            proptest::prop_assert_eq!(plan.len(), depth_stamps.len());
            for w in plan.windows(2) {
                proptest::prop_assert!(depth_stamps[w[0].0] <= depth_stamps[w[1].0]);
            }
            for &(d, c) in &plan {
                let best = color_stamps.iter().map(|cs| cs.abs_diff(depth_stamps[d])).min().unwrap();
                proptest::prop_assert_eq!(color_stamps[c].abs_diff(depth_stamps[d]), best);
            }
        }
    }

    #[test]
    fn assembler_reports_extra_and_missing_images() {
        let mut asm = Assembler::new(vec![(0, 0)], 1);
        asm.depth(vec![1]).unwrap();
        assert!(asm.depth(vec![2]).is_err());
        assert!(asm.finish().is_err()); // the colour image never came
    }

    #[test]
    fn chunk_size_cap() {
        assert!(check_chunk_size(1_500_000, 750_000).is_ok());
        assert!(check_chunk_size(200 << 20, 1 << 20).is_ok());
        assert!(check_chunk_size(300 << 20, 1 << 20).is_err());
        assert!(check_chunk_size(u32::MAX as u64, u32::MAX as u64).is_err());
    }

    #[test]
    fn names() {
        assert_eq!(
            parse_distortion_model("Inverse Brown Conrady"),
            Some(DistortionModel::InverseBrownConrady)
        );
        assert_eq!(parse_distortion_model("Kannala Brandt4"), None);
        assert_eq!(preset_name(3.0), "High Accuracy");
        assert_eq!(preset_name(9.0), "preset 9");
        assert_eq!(usb_speed(Some("3.2")), UsbSpeed::Super);
        assert_eq!(usb_speed(Some("2.1")), UsbSpeed::High);
        assert_eq!(usb_speed(None), UsbSpeed::Unknown);
    }
}
