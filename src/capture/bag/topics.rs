//! Which stream and which kind of record a `.bag` topic carries (librealsense's topic names).

/// The two streams brickseg imports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum BagStream {
    Depth,
    Color,
}

impl BagStream {
    pub(super) fn name(self) -> &'static str {
        match self {
            BagStream::Depth => "depth",
            BagStream::Color => "colour",
        }
    }
}

/// What a RealSense topic carries, from its name alone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TopicKind {
    FileVersion,
    DeviceInfo,
    SensorInfo {
        sensor: u32,
    },
    OptionValue {
        sensor: u32,
        name: String,
    },
    StreamInfo {
        sensor: u32,
        stream: BagStream,
    },
    CameraInfo {
        sensor: u32,
        stream: BagStream,
    },
    ImageData {
        sensor: u32,
        stream: BagStream,
    },
    ImageMetadata {
        sensor: u32,
        stream: BagStream,
    },
    Extrinsics {
        sensor: u32,
        stream: BagStream,
        reference: u32,
    },
    /// Anything brickseg does not use (other devices, infrared, IMU, option descriptions...).
    Other,
}

/// Classifies a topic name written by librealsense's `ros_topic` (device 0 only; stream index 0
/// of the `Depth` and `Color` streams only).
pub fn classify_topic(topic: &str) -> TopicKind {
    if topic == "/file_version" {
        return TopicKind::FileVersion;
    }
    let Some(rest) = topic.strip_prefix("/device_0/") else { return TopicKind::Other };
    if rest == "info" {
        return TopicKind::DeviceInfo;
    }
    let parts: Vec<&str> = rest.split('/').collect();
    let Some(sensor) = parts[0].strip_prefix("sensor_").and_then(|s| s.parse::<u32>().ok()) else {
        return TopicKind::Other;
    };
    match parts[1..] {
        ["info"] => TopicKind::SensorInfo { sensor },
        ["option", name, "value"] => TopicKind::OptionValue { sensor, name: name.to_string() },
        [stream, ref tail @ ..] => {
            let stream = match stream {
                "Depth_0" => BagStream::Depth,
                "Color_0" => BagStream::Color,
                _ => return TopicKind::Other,
            };
            match tail {
                ["info"] => TopicKind::StreamInfo { sensor, stream },
                ["info", "camera_info"] => TopicKind::CameraInfo { sensor, stream },
                ["image", "data"] => TopicKind::ImageData { sensor, stream },
                ["image", "metadata"] => TopicKind::ImageMetadata { sensor, stream },
                ["tf", r] => match r.parse::<u32>() {
                    Ok(reference) => TopicKind::Extrinsics { sensor, stream, reference },
                    Err(_) => TopicKind::Other,
                },
                _ => TopicKind::Other,
            }
        }
        _ => TopicKind::Other,
    }
}

pub(super) fn expected_type(kind: &TopicKind) -> Option<&'static str> {
    Some(match kind {
        TopicKind::FileVersion => "std_msgs/UInt32",
        TopicKind::DeviceInfo | TopicKind::SensorInfo { .. } | TopicKind::ImageMetadata { .. } => {
            "diagnostic_msgs/KeyValue"
        }
        TopicKind::OptionValue { .. } => "std_msgs/Float32",
        TopicKind::StreamInfo { .. } => "realsense_msgs/StreamInfo",
        TopicKind::CameraInfo { .. } => "sensor_msgs/CameraInfo",
        TopicKind::ImageData { .. } => "sensor_msgs/Image",
        TopicKind::Extrinsics { .. } => "geometry_msgs/Transform",
        TopicKind::Other => return None,
    })
}
