//! Typed errors for everything that talks to, or parses bytes from, the camera.
//!
//! Two layers, after nusb's `src/error.rs`:
//! - [`ParseError`] is what the pure byte parsers return: *what* was being parsed, *where* (byte
//!   offset into the buffer handed to the parser) and *why*. Parsers never touch USB.
//! - [`Error`] is what an operation on a device returns: an [`ErrorKind`] a caller can branch on
//!   (reconnect on `Disconnected`, retry on `Busy`/`Stall`, give up on `Access`), a human-readable
//!   context naming the operation, and the raw code the layer below reported (a libusb error
//!   number, or the hardware monitor's negative status), so a log line is enough to debug it.

use std::fmt;

/// What went wrong, coarse enough to decide what to do about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The device is gone (unplugged, reset, re-enumerating). Reopen it.
    Disconnected,
    /// The interface or device is held by someone else (another process, a kernel driver).
    Busy,
    /// The endpoint answered STALL (a control request the firmware refused, or a halted bulk
    /// endpoint: clear the halt).
    Stall,
    /// Nothing arrived within the timeout.
    Timeout,
    /// Permission denied (on Linux: no udev rule for the camera, see `firmware_notes/udev.md`).
    Access,
    /// No such device, interface or endpoint.
    NotFound,
    /// The device sent more data than the buffer holds.
    Overflow,
    /// The platform or the device does not support the request.
    Unsupported,
    /// The caller asked for something invalid (a value outside its range, a too-long command).
    InvalidArgument,
    /// Any other I/O failure from the USB stack.
    Io,
    /// The device answered, but the bytes do not follow the protocol (bad descriptor, short or
    /// malformed reply, opcode not echoed, CRC mismatch, read-back differs from what was written).
    Protocol,
    /// The hardware monitor answered with an error status (the code is in the variant).
    Device(HwmStatus),
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ErrorKind::Device(status) => write!(f, "device error {status}"),
            other => write!(f, "{}", format!("{other:?}").to_lowercase()),
        }
    }
}

/// An error from an operation on the camera.
#[derive(Debug, thiserror::Error)]
#[error("{context}: {kind}{}", raw.map(|r| format!(" (raw code {r})")).unwrap_or_default())]
pub struct Error {
    kind: ErrorKind,
    context: String,
    raw: Option<i64>,
    #[source]
    source: Option<Box<ParseError>>,
}

impl Error {
    /// A new error of `kind` while doing `context`.
    pub fn new(kind: ErrorKind, context: impl Into<String>) -> Self {
        Error { kind, context: context.into(), raw: None, source: None }
    }

    /// The same error with the raw code the lower layer reported.
    #[must_use]
    pub fn with_raw(mut self, raw: i64) -> Self {
        self.raw = Some(raw);
        self
    }

    /// A protocol error caused by a parse failure.
    pub fn parse(context: impl Into<String>, source: ParseError) -> Self {
        Error {
            kind: ErrorKind::Protocol,
            context: context.into(),
            raw: None,
            source: Some(Box::new(source)),
        }
    }

    /// A protocol error with a message and no parse error behind it.
    pub fn protocol(context: impl Into<String>) -> Self {
        Error::new(ErrorKind::Protocol, context)
    }

    /// An argument error.
    pub fn invalid(context: impl Into<String>) -> Self {
        Error::new(ErrorKind::InvalidArgument, context)
    }

    /// What kind of failure this is.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// The raw code from the layer below (libusb error number, HWM status), if any.
    pub fn raw(&self) -> Option<i64> {
        self.raw
    }

    /// The parse failure behind a `Protocol` error, if there was one.
    pub fn parse_error(&self) -> Option<&ParseError> {
        self.source.as_deref()
    }

    /// The operation that failed.
    pub fn context(&self) -> &str {
        &self.context
    }

    /// The same error with more context in front ("configure depth: " + "GET_ADV: ...").
    #[must_use]
    pub fn within(mut self, outer: &str) -> Self {
        self.context = format!("{outer}: {}", self.context);
        self
    }

    /// True for failures that a retry after a short wait may cure (transient STALL on an
    /// extension-unit request, a busy interface, a timeout).
    pub fn is_transient(&self) -> bool {
        matches!(
            self.kind,
            ErrorKind::Stall
                | ErrorKind::Busy
                | ErrorKind::Timeout
                | ErrorKind::Device(HwmStatus::HwNotReady)
                | ErrorKind::Device(HwmStatus::ResourceBusy)
        )
    }
}

impl From<ParseError> for Error {
    fn from(e: ParseError) -> Self {
        Error::parse(format!("parsing {}", e.what), e)
    }
}

/// Result alias for device operations.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Why a byte buffer was rejected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParseProblem {
    /// The buffer ends before the structure does.
    Truncated {
        /// Bytes the structure needs, from the start of the buffer.
        needed: usize,
        /// Bytes the buffer has.
        available: usize,
    },
    /// A length field disagrees with the structure or the buffer.
    BadLength {
        /// The length field, by its protocol name.
        field: &'static str,
        /// What it holds.
        value: usize,
        /// What it should hold, in words (`"24"`, `">= 9"`).
        expected: String,
    },
    /// A type/subtype/magic field holds the wrong value.
    BadType {
        /// The field, by its protocol name.
        field: &'static str,
        /// What it holds.
        value: u32,
        /// What it should hold, in words.
        expected: String,
    },
    /// A field holds a value outside what the protocol allows.
    BadValue {
        /// The field, by its protocol name.
        field: &'static str,
        /// What it holds.
        value: i64,
        /// Why that is refused.
        reason: &'static str,
    },
    /// The CRC stored in the structure does not match its contents.
    BadCrc {
        /// The CRC the structure carries.
        stored: u32,
        /// The CRC of its contents.
        computed: u32,
    },
    /// A structure refers to something that is not there (a frame index past the list, ...).
    Missing {
        /// What is missing, in words.
        what: String,
    },
}

impl fmt::Display for ParseProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseProblem::Truncated { needed, available } => {
                write!(f, "truncated: needs {needed} bytes, {available} available")
            }
            ParseProblem::BadLength { field, value, expected } => {
                write!(f, "{field} = {value}, expected {expected}")
            }
            ParseProblem::BadType { field, value, expected } => {
                write!(f, "{field} = {value:#x}, expected {expected}")
            }
            ParseProblem::BadValue { field, value, reason } => write!(f, "{field} = {value}: {reason}"),
            ParseProblem::BadCrc { stored, computed } => {
                write!(f, "CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")
            }
            ParseProblem::Missing { what } => write!(f, "missing {what}"),
        }
    }
}

/// A parse failure: what structure, at which byte offset of the parser's input, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} at byte {offset}: {problem}")]
pub struct ParseError {
    /// The structure being parsed ("extension unit descriptor", "HWM reply", ...).
    pub what: &'static str,
    /// Byte offset into the buffer given to the top-level parser.
    pub offset: usize,
    /// Why it was rejected.
    pub problem: ParseProblem,
}

impl ParseError {
    pub(crate) fn new(what: &'static str, offset: usize, problem: ParseProblem) -> Self {
        ParseError { what, offset, problem }
    }

    pub(crate) fn truncated(what: &'static str, offset: usize, needed: usize, available: usize) -> Self {
        ParseError::new(what, offset, ParseProblem::Truncated { needed, available })
    }
}

/// Little-endian field readers that turn a short buffer into a [`ParseError`].
#[derive(Clone, Copy)]
pub(crate) struct Reader<'a> {
    pub(crate) buf: &'a [u8],
    pub(crate) what: &'static str,
    /// Offset of `buf[0]` in the top-level input, for error messages.
    pub(crate) base: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8], what: &'static str, base: usize) -> Self {
        Reader { buf, what, base }
    }

    pub(crate) fn need(&self, len: usize) -> Result<(), ParseError> {
        if self.buf.len() < len {
            Err(ParseError::truncated(self.what, self.base, len, self.buf.len()))
        } else {
            Ok(())
        }
    }

    pub(crate) fn bytes(&self, off: usize, len: usize) -> Result<&'a [u8], ParseError> {
        let end =
            off.checked_add(len).ok_or_else(|| ParseError::truncated(self.what, self.base, usize::MAX, 0))?;
        self.buf.get(off..end).ok_or_else(|| {
            ParseError::truncated(self.what, self.base + off, len, self.buf.len().saturating_sub(off))
        })
    }

    pub(crate) fn u8(&self, off: usize) -> Result<u8, ParseError> {
        Ok(self.bytes(off, 1)?[0])
    }

    pub(crate) fn u16(&self, off: usize) -> Result<u16, ParseError> {
        let b = self.bytes(off, 2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    pub(crate) fn u32(&self, off: usize) -> Result<u32, ParseError> {
        let b = self.bytes(off, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub(crate) fn i32(&self, off: usize) -> Result<i32, ParseError> {
        Ok(self.u32(off)? as i32)
    }

    pub(crate) fn f32(&self, off: usize) -> Result<f32, ParseError> {
        Ok(f32::from_bits(self.u32(off)?))
    }

    pub(crate) fn array<const N: usize>(&self, off: usize) -> Result<[u8; N], ParseError> {
        let b = self.bytes(off, N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }

    pub(crate) fn err(&self, off: usize, problem: ParseProblem) -> ParseError {
        ParseError::new(self.what, self.base + off, problem)
    }
}

macro_rules! statuses {
    ($($name:ident = $code:expr, $text:expr;)*) => {
        /// A hardware-monitor status code (librealsense `src/ds/d400/d400-private.h`
        /// `d400_hwmon_response_names`; `../shared/d435-protocol.md` section 4.2).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum HwmStatus {
            $(#[doc = $text] $name,)*
            /// A code outside the known table.
            Other(i32),
        }

        impl HwmStatus {
            /// The status for a raw code.
            pub fn from_code(code: i32) -> HwmStatus {
                match code {
                    $($code => HwmStatus::$name,)*
                    other => HwmStatus::Other(other),
                }
            }

            /// The raw code.
            pub fn code(self) -> i32 {
                match self {
                    $(HwmStatus::$name => $code,)*
                    HwmStatus::Other(c) => c,
                }
            }

            /// What the code means.
            pub fn text(self) -> &'static str {
                match self {
                    $(HwmStatus::$name => $text,)*
                    HwmStatus::Other(_) => "unknown status",
                }
            }
        }
    };
}

statuses! {
    Success = 0, "success";
    WrongCommand = -1, "invalid command";
    StartNgEndAddr = -2, "start NG end address";
    AddressSpaceNotAligned = -3, "address space not aligned";
    AddressSpaceTooSmall = -4, "address space too small";
    ReadOnly = -5, "read-only";
    WrongParameter = -6, "invalid parameter";
    HwNotReady = -7, "hardware not ready";
    I2cAccessFailed = -8, "I2C access failed";
    NoExpectedUserAction = -9, "no expected user action";
    IntegrityError = -10, "integrity error";
    NullOrZeroSizeString = -11, "null or zero-size string";
    GpioPinNumberInvalid = -12, "GPIO pin number invalid";
    GpioPinDirectionInvalid = -13, "GPIO pin direction invalid";
    IllegalAddress = -14, "illegal address";
    IllegalSize = -15, "illegal size";
    ParamsTableNotValid = -16, "params table not valid";
    ParamsTableIdNotValid = -17, "params table id not valid";
    ParamsTableWrongExistingSize = -18, "params table wrong existing size";
    WrongCrc = -19, "invalid CRC";
    NotAuthorisedFlashWrite = -20, "flash write not authorised";
    NoDataToReturn = -21, "no data to return";
    SpiReadFailed = -22, "SPI read failed";
    SpiWriteFailed = -23, "SPI write failed";
    SpiEraseSectorFailed = -24, "SPI erase sector failed";
    TableIsEmpty = -25, "table is empty";
    I2cSeqDelay = -26, "I2C sequence delay";
    CommandIsLocked = -27, "command is locked";
    CalibrationWrongTableId = -28, "calibration: invalid table id";
    ValueOutOfRange = -29, "value out of range";
    InvalidDepthFormat = -30, "invalid depth format";
    DepthFlowError = -31, "depth flow error";
    Timeout = -32, "timeout";
    NotSafeCheckFailed = -33, "not-safe check failed";
    FlashRegionIsLocked = -34, "flash region is locked";
    SummingEventTimeout = -35, "summing event timeout";
    SdsCorrupted = -36, "SDS corrupted";
    SdsVerifyFailed = -37, "SDS verification failed";
    IllegalHwState = -38, "illegal hardware state";
    RealtekNotLoaded = -39, "Realtek not loaded";
    WakeUpDeviceNotSupported = -40, "wake-up device not supported";
    ResourceBusy = -41, "resource busy";
    MaxErrorValue = -42, "max error value";
    PwmNotSupported = -43, "PWM not supported";
    PwmStereoModuleNotConnected = -44, "PWM stereo module not connected";
    UvcStreamInvalidStreamRequest = -45, "UVC stream: invalid stream request";
    UvcControlManualExposureInvalid = -46, "UVC control: manual exposure invalid";
    UvcControlManualGainInvalid = -47, "UVC control: manual gain invalid";
    EyesafetyPayloadFailure = -48, "eye-safety payload failure";
    ProjectorTestFailed = -49, "projector test failed";
    ThreadModifyFailed = -50, "thread modify failed";
    HotLaserPwrReduce = -51, "hot laser: power reduced";
    HotLaserDisable = -52, "hot laser: disabled";
    FlagBLaserDisable = -53, "flag B: laser disabled";
    NoStateChange = -54, "no state change";
    EepromIsLocked = -55, "EEPROM is locked";
    OemIdWrong = -56, "OEM id invalid";
    RealtekNotUpdated = -57, "Realtek not updated";
    FunctionNotSupported = -58, "function not supported";
    IspNotImplemented = -59, "ISP not implemented";
    IspNotSupported = -60, "ISP not supported";
    IspNotPermitted = -61, "ISP not permitted";
    IspNotExists = -62, "ISP not present";
    IspFail = -63, "ISP failure";
    Unknown = -64, "unresolved error";
}

impl fmt::Display for HwmStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.code(), self.text())
    }
}
