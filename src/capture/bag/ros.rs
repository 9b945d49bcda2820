//! Pure parsers of the ROS1 messages a RealSense `.bag` holds (sensor_msgs/Image and
//! CameraInfo, geometry_msgs/Transform, std_msgs, realsense_msgs/StreamInfo): bytes in,
//! borrowed views out, every length checked.

use super::*;

/// std_msgs/Header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosHeader<'a> {
    pub seq: u32,
    /// Stamp in nanoseconds (`secs * 1e9 + nsecs`).
    pub stamp_ns: u64,
    pub frame_id: &'a str,
}

/// sensor_msgs/Image, borrowing the pixel bytes from the message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RosImage<'a> {
    pub header: RosHeader<'a>,
    pub height: u32,
    pub width: u32,
    pub encoding: &'a str,
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes.
    pub data: &'a [u8],
    /// librealsense's extension: newer recorders append a float32 `depth_units` (metres) after
    /// `data` (third-party/realsense-file/rosbag/msgs/sensor_msgs/Image.h).
    pub depth_units: Option<f32>,
}

/// sensor_msgs/CameraInfo (the fields brickseg uses, plus R and P for completeness).
#[derive(Debug, Clone, PartialEq)]
pub struct RosCameraInfo<'a> {
    pub header: RosHeader<'a>,
    pub height: u32,
    pub width: u32,
    pub distortion_model: &'a str,
    pub d: Vec<f64>,
    /// Row-major 3x3 camera matrix `[fx 0 cx; 0 fy cy; 0 0 1]`.
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
}

/// geometry_msgs/Transform: translation (m) and unit quaternion `(x, y, z, w)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RosTransform {
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

/// realsense_msgs/StreamInfo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosStreamInfo<'a> {
    pub fps: u32,
    pub encoding: &'a str,
    pub is_recommended: bool,
}

pub(super) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    msg_type: &'static str,
}

impl<'a> Reader<'a> {
    pub(super) fn new(buf: &'a [u8], msg_type: &'static str) -> Self {
        Reader { buf, pos: 0, msg_type }
    }

    pub(super) fn err(&self, field: &'static str, reason: String) -> BagError {
        BagError::Decode { msg_type: self.msg_type, field, offset: self.pos, reason }
    }

    pub(super) fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8]> {
        let left = self.buf.len() - self.pos;
        if n > left {
            return Err(self.err(field, format!("needs {n} bytes, the message has {left} left")));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub(super) fn u8(&mut self, field: &'static str) -> Result<u8> {
        Ok(self.take(1, field)?[0])
    }

    pub(super) fn u32(&mut self, field: &'static str) -> Result<u32> {
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub(super) fn f32(&mut self, field: &'static str) -> Result<f32> {
        Ok(f32::from_bits(self.u32(field)?))
    }

    pub(super) fn f64(&mut self, field: &'static str) -> Result<f64> {
        let b = self.take(8, field)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }

    pub(super) fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    /// A `u32`-count-prefixed byte sequence (`uint8[]`).
    pub(super) fn bytes(&mut self, field: &'static str) -> Result<&'a [u8]> {
        let n = self.u32(field)? as usize;
        self.take(n, field)
    }

    pub(super) fn string(&mut self, field: &'static str) -> Result<&'a str> {
        let start = self.pos;
        let b = self.bytes(field)?;
        std::str::from_utf8(b).map_err(|e| BagError::Decode {
            msg_type: self.msg_type,
            field,
            offset: start,
            reason: format!("not UTF-8: {e}"),
        })
    }

    pub(super) fn header(&mut self) -> Result<RosHeader<'a>> {
        let seq = self.u32("header.seq")?;
        let secs = self.u32("header.stamp")? as u64;
        let nsecs = self.u32("header.stamp")? as u64;
        let frame_id = self.string("header.frame_id")?;
        Ok(RosHeader { seq, stamp_ns: secs * 1_000_000_000 + nsecs, frame_id })
    }

    pub(super) fn finish(self) -> Result<()> {
        let left = self.buf.len() - self.pos;
        if left != 0 {
            return Err(self.err("(end)", format!("{left} bytes left over after the last field")));
        }
        Ok(())
    }
}

/// Parses a sensor_msgs/Image. `data` must hold exactly `step * height` bytes; 4 further bytes
/// are librealsense's `depth_units` extension, any other trailing length is an error.
pub fn parse_image(msg: &[u8]) -> Result<RosImage<'_>> {
    let mut r = Reader::new(msg, "sensor_msgs/Image");
    let header = r.header()?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string("encoding")?;
    let is_bigendian = r.u8("is_bigendian")? != 0;
    let step = r.u32("step")?;
    let data_at = r.pos;
    let data = r.bytes("data")?;
    let want = step as u64 * height as u64;
    if data.len() as u64 != want {
        return Err(BagError::Decode {
            msg_type: "sensor_msgs/Image",
            field: "data",
            offset: data_at,
            reason: format!("holds {} bytes, step {step} x height {height} = {want}", data.len()),
        });
    }
    let depth_units = if r.pos + 4 == msg.len() { Some(r.f32("depth_units")?) } else { None };
    r.finish()?;
    Ok(RosImage { header, height, width, encoding, is_bigendian, step, data, depth_units })
}

/// Parses a sensor_msgs/CameraInfo (binning and ROI are read and checked for length only).
pub fn parse_camera_info(msg: &[u8]) -> Result<RosCameraInfo<'_>> {
    let mut r = Reader::new(msg, "sensor_msgs/CameraInfo");
    let header = r.header()?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let distortion_model = r.string("distortion_model")?;
    let n = r.u32("D")? as usize;
    // Each coefficient is 8 bytes: refuse a count the message cannot hold before allocating.
    if n > (msg.len() - r.pos) / 8 {
        return Err(r.err("D", format!("claims {n} coefficients, more than the message holds")));
    }
    let mut d = Vec::with_capacity(n);
    for _ in 0..n {
        d.push(r.f64("D")?);
    }
    let k = r.f64_array::<9>("K")?;
    let rm = r.f64_array::<9>("R")?;
    let p = r.f64_array::<12>("P")?;
    r.u32("binning_x")?;
    r.u32("binning_y")?;
    r.take(4 * 4 + 1, "roi")?;
    r.finish()?;
    Ok(RosCameraInfo { header, height, width, distortion_model, d, k, r: rm, p })
}

/// Parses a geometry_msgs/Transform (7 float64: translation x y z, rotation x y z w).
pub fn parse_transform(msg: &[u8]) -> Result<RosTransform> {
    let mut r = Reader::new(msg, "geometry_msgs/Transform");
    let translation = r.f64_array::<3>("translation")?;
    let rotation = r.f64_array::<4>("rotation")?;
    r.finish()?;
    Ok(RosTransform { translation, rotation })
}

/// Parses a std_msgs/Float32.
pub fn parse_float32(msg: &[u8]) -> Result<f32> {
    let mut r = Reader::new(msg, "std_msgs/Float32");
    let v = r.f32("data")?;
    r.finish()?;
    Ok(v)
}

/// Parses a std_msgs/UInt32.
pub fn parse_uint32(msg: &[u8]) -> Result<u32> {
    let mut r = Reader::new(msg, "std_msgs/UInt32");
    let v = r.u32("data")?;
    r.finish()?;
    Ok(v)
}

/// Parses a std_msgs/String.
pub fn parse_string(msg: &[u8]) -> Result<&str> {
    let mut r = Reader::new(msg, "std_msgs/String");
    let v = r.string("data")?;
    r.finish()?;
    Ok(v)
}

/// Parses a diagnostic_msgs/KeyValue into `(key, value)`.
pub fn parse_key_value(msg: &[u8]) -> Result<(&str, &str)> {
    let mut r = Reader::new(msg, "diagnostic_msgs/KeyValue");
    let k = r.string("key")?;
    let v = r.string("value")?;
    r.finish()?;
    Ok((k, v))
}

/// Parses a realsense_msgs/StreamInfo.
pub fn parse_stream_info(msg: &[u8]) -> Result<RosStreamInfo<'_>> {
    let mut r = Reader::new(msg, "realsense_msgs/StreamInfo");
    let fps = r.u32("fps")?;
    let encoding = r.string("encoding")?;
    let is_recommended = r.u8("is_recommended")? != 0;
    r.finish()?;
    Ok(RosStreamInfo { fps, encoding, is_recommended })
}
