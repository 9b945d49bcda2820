//! UVC status packets: what the camera sends on the VideoControl interrupt endpoint (0x87 on
//! the D435, 64 bytes, bInterval 6).
//!
//! librealsense "powers up" a UVC function by claiming its VideoControl interface and keeping
//! one interrupt IN request pending on that endpoint; the events are only logged
//! (`../shared/d435-protocol.md` section 1.4). [`crate::stream::Streamer`] does the same with a
//! status reader thread and reports each packet as a
//! [`HealthEvent::Status`](crate::stream::HealthEvent::Status).
//!
//! Layout (UVC 1.5 section 2.4.2.2, "Status Interrupt Endpoint"):
//!
//! | byte | VideoControl (type 1) | VideoStreaming (type 2) |
//! |---|---|---|
//! | 0 | bStatusType: low nibble 1 | bStatusType: low nibble 2 |
//! | 1 | bOriginator: unit or terminal id | bOriginator: interface number |
//! | 2 | bEvent: 0 = control change | bEvent: 0 = button press, 1..=255 = stream error |
//! | 3 | bSelector: the control | bValue... (button state) |
//! | 4 | bAttribute: 0 value, 1 info, 2 failure, 3 minimum, 4 maximum | |
//! | 5.. | bValue: the new value, attribute, or failure code | |

use std::fmt;

use crate::error::{ParseError, ParseProblem, Reader};

/// What changed about a control (bAttribute).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlAttribute {
    /// The control's value (bValue: the new GET_CUR).
    Value,
    /// Its GET_INFO bitmap.
    Info,
    /// It failed (bValue: the GET_CUR of the request error code control).
    Failure,
    /// Its minimum.
    Min,
    /// Its maximum.
    Max,
}

impl ControlAttribute {
    fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0 => ControlAttribute::Value,
            1 => ControlAttribute::Info,
            2 => ControlAttribute::Failure,
            3 => ControlAttribute::Min,
            4 => ControlAttribute::Max,
            _ => return None,
        })
    }
}

/// One status packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StatusPacket {
    /// A control of a unit or terminal changed (bEvent 0, the only VideoControl event).
    Control {
        /// Unit or terminal id (the depth XU is 3 on the D435).
        originator: u8,
        /// Control selector.
        selector: u8,
        /// What changed.
        attribute: ControlAttribute,
        /// The new value, bitmap or failure code.
        value: Vec<u8>,
    },
    /// The still-image button of a streaming interface (bEvent 0).
    Button {
        /// VideoStreaming interface number.
        interface: u8,
        /// 0 released, 1 pressed (absent in a 3-byte packet).
        pressed: Option<bool>,
    },
    /// A streaming error (bEvent 1..=255, class-specific).
    StreamError {
        /// VideoStreaming interface number.
        interface: u8,
        /// bEvent.
        code: u8,
        /// Whatever followed.
        value: Vec<u8>,
    },
}

const WHAT: &str = "UVC status packet";

impl StatusPacket {
    /// Parse one interrupt transfer.
    pub fn parse(buf: &[u8]) -> Result<StatusPacket, ParseError> {
        let r = Reader::new(buf, WHAT, 0);
        r.need(3)?;
        let status_type = r.u8(0)?;
        let originator = r.u8(1)?;
        let event = r.u8(2)?;
        match status_type & 0x0F {
            1 => {
                if event != 0 {
                    return Err(r.err(
                        2,
                        ParseProblem::BadValue {
                            field: "bEvent",
                            value: event.into(),
                            reason: "0 (control change) is the only VideoControl event",
                        },
                    ));
                }
                r.need(5)?;
                let selector = r.u8(3)?;
                let attribute = ControlAttribute::from_byte(r.u8(4)?).ok_or_else(|| {
                    r.err(
                        4,
                        ParseProblem::BadValue {
                            field: "bAttribute",
                            value: buf[4].into(),
                            reason: "0..=4: value, info, failure, minimum, maximum",
                        },
                    )
                })?;
                if originator == 0 {
                    return Err(r.err(
                        1,
                        ParseProblem::BadValue {
                            field: "bOriginator",
                            value: 0,
                            reason: "unit and terminal ids start at 1",
                        },
                    ));
                }
                Ok(StatusPacket::Control { originator, selector, attribute, value: buf[5..].to_vec() })
            }
            2 => match event {
                0 => {
                    let pressed = match buf.get(3) {
                        None => None,
                        Some(0) => Some(false),
                        Some(1) => Some(true),
                        Some(&v) => {
                            return Err(r.err(
                                3,
                                ParseProblem::BadValue {
                                    field: "bValue",
                                    value: v.into(),
                                    reason: "a button is 0 (released) or 1 (pressed)",
                                },
                            ));
                        }
                    };
                    Ok(StatusPacket::Button { interface: originator, pressed })
                }
                code => {
                    Ok(StatusPacket::StreamError { interface: originator, code, value: buf[3..].to_vec() })
                }
            },
            other => Err(r.err(
                0,
                ParseProblem::BadType {
                    field: "bStatusType",
                    value: other.into(),
                    expected: "1 (VideoControl) or 2 (VideoStreaming)".into(),
                },
            )),
        }
    }

    /// The bytes of this packet, as the camera would send them.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            StatusPacket::Control { originator, selector, attribute, value } => {
                let mut out = vec![1, *originator, 0, *selector, *attribute as u8];
                out.extend(value);
                out
            }
            StatusPacket::Button { interface, pressed } => {
                let mut out = vec![2, *interface, 0];
                out.extend(pressed.map(u8::from));
                out
            }
            StatusPacket::StreamError { interface, code, value } => {
                let mut out = vec![2, *interface, *code];
                out.extend(value);
                out
            }
        }
    }
}

impl fmt::Display for StatusPacket {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StatusPacket::Control { originator, selector, attribute, value } => {
                write!(f, "control {selector} of unit {originator}: {attribute:?} changed to {value:02x?}")
            }
            StatusPacket::Button { interface, pressed } => {
                write!(f, "button on interface {interface}: {pressed:?}")
            }
            StatusPacket::StreamError { interface, code, value } => {
                write!(f, "stream error {code} on interface {interface} ({value:02x?})")
            }
        }
    }
}
