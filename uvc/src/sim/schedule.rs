//! Faults for the simulated D435 given on the command line (`--simulated-fault SPEC`), so the
//! daemon's recovery can be tried without a Rust test.
//!
//! `SPEC` is `NAME[:ARG...][@SECONDS]`, the fault injected that many seconds (default 1) after
//! the camera is opened. Streams are `depth` or `color`:
//!
//! | SPEC | fault |
//! |---|---|
//! | `stall:STREAM` | the endpoint halts until the host clears it |
//! | `short:STREAM[:BYTES]` | the next frame arrives cut short (default 1000 bytes) |
//! | `err:STREAM` | the next frame's header has the ERR bit |
//! | `timeout:STREAM` | the stream stops sending until a clear-halt (the watchdog's first stage) |
//! | `wedged:STREAM` | the stream stops until it is reopened (the watchdog's second stage) |
//! | `drop:STREAM:N` | the device skips N frames (the frame counter jumps) |
//! | `late:STREAM:MS` | the next frame is MS milliseconds late |
//! | `short-metadata:STREAM` | the next frame's metadata block is shorter than its layout |
//! | `disconnect` | the camera drops off the bus and comes back |
//! | `xu-stall:N`, `xu-timeout:N` | the next N extension-unit requests stall / time out |
//! | `status:HEX` | the camera sends these bytes on its status endpoint |

use std::time::Duration;

use super::Fault;

/// The simulated D435's depth streaming endpoint (its USB 3 descriptors).
pub const DEPTH_ENDPOINT: u8 = 0x82;
/// The simulated D435's colour streaming endpoint.
pub const COLOR_ENDPOINT: u8 = 0x84;

/// A fault and when to inject it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScheduledFault {
    /// The fault to inject.
    pub fault: Fault,
    /// After the camera is opened.
    pub at: Duration,
    /// The spec it was read from, for logs.
    pub spec: String,
}

impl std::str::FromStr for ScheduledFault {
    type Err = String;

    fn from_str(spec: &str) -> Result<Self, String> {
        let (body, at) = match spec.split_once('@') {
            Some((b, t)) => {
                let s: f64 =
                    t.parse().map_err(|_| format!("{spec:?}: {t:?} after @ is not a number of seconds"))?;
                if !(0.0..=3600.0).contains(&s) {
                    return Err(format!("{spec:?}: {s} s is not in 0..=3600"));
                }
                (b, Duration::from_secs_f64(s))
            }
            None => (spec, Duration::from_secs(1)),
        };
        let parts: Vec<&str> = body.split(':').collect();
        let bad = |why: &str| format!("{spec:?}: {why} (see `brickseg run --help`: NAME[:ARG...][@SECONDS])");
        let stream = |i: usize| match parts.get(i) {
            Some(&"depth") => Ok(DEPTH_ENDPOINT),
            Some(&"color") => Ok(COLOR_ENDPOINT),
            Some(other) => Err(bad(&format!("stream {other:?} is not depth or color"))),
            None => Err(bad("needs a stream, depth or color")),
        };
        let number = |i: usize, what: &str| -> Result<u64, String> {
            parts
                .get(i)
                .ok_or_else(|| bad(&format!("needs {what}")))?
                .parse()
                .map_err(|_| bad(&format!("{what} is not a whole number")))
        };
        let arity = |n: usize| {
            if parts.len() > n {
                Err(bad(&format!("{} takes {} argument(s)", parts[0], n - 1)))
            } else {
                Ok(())
            }
        };
        let fault = match parts[0] {
            "stall" => Fault::Stall(stream(1)?),
            "short" => {
                let bytes = if parts.len() > 2 { number(2, "a byte count")? } else { 1000 };
                arity(3)?;
                Fault::ShortTransfer(stream(1)?, bytes as usize)
            }
            "err" => Fault::ErrBit(stream(1)?),
            "timeout" => Fault::Stuck(stream(1)?),
            "wedged" => Fault::Wedged(stream(1)?),
            "drop" => {
                arity(3)?;
                Fault::DropFrames(
                    stream(1)?,
                    u32::try_from(number(2, "a frame count")?).map_err(|_| bad("too many frames"))?,
                )
            }
            "late" => {
                arity(3)?;
                Fault::Late(stream(1)?, Duration::from_millis(number(2, "milliseconds")?))
            }
            "short-metadata" => Fault::ShortMetadata(stream(1)?),
            "disconnect" => {
                arity(1)?;
                Fault::Disconnect
            }
            "xu-stall" | "xu-timeout" => {
                arity(2)?;
                let n = u32::try_from(number(1, "a request count")?).map_err(|_| bad("too many requests"))?;
                if parts[0] == "xu-stall" { Fault::XuStall(n) } else { Fault::XuTimeout(n) }
            }
            "status" => {
                arity(2)?;
                let hex = parts.get(1).ok_or_else(|| bad("needs the packet's bytes in hex"))?;
                if hex.is_empty() || hex.len() % 2 != 0 {
                    return Err(bad("the packet needs an even number of hex digits"));
                }
                let bytes = (0..hex.len())
                    .step_by(2)
                    .map(|i| u8::from_str_radix(&hex[i..i + 2], 16))
                    .collect::<Result<Vec<u8>, _>>()
                    .map_err(|_| bad("the packet is not hex"))?;
                Fault::Status(bytes)
            }
            other => return Err(bad(&format!("no fault called {other:?}"))),
        };
        if !matches!(
            parts[0],
            "short" | "drop" | "late" | "disconnect" | "xu-stall" | "xu-timeout" | "status"
        ) {
            arity(2)?;
        }
        Ok(ScheduledFault { fault, at, spec: spec.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_read_as_faults() {
        let f = |s: &str| s.parse::<ScheduledFault>().unwrap();
        assert_eq!(f("stall:depth").fault, Fault::Stall(DEPTH_ENDPOINT));
        assert_eq!(f("stall:depth").at, Duration::from_secs(1));
        assert_eq!(f("short:color@2.5").fault, Fault::ShortTransfer(COLOR_ENDPOINT, 1000));
        assert_eq!(f("short:color@2.5").at, Duration::from_millis(2500));
        assert_eq!(f("short:depth:16").fault, Fault::ShortTransfer(DEPTH_ENDPOINT, 16));
        assert_eq!(f("timeout:depth").fault, Fault::Stuck(DEPTH_ENDPOINT));
        assert_eq!(f("drop:depth:5@0").fault, Fault::DropFrames(DEPTH_ENDPOINT, 5));
        assert_eq!(f("late:color:300").fault, Fault::Late(COLOR_ENDPOINT, Duration::from_millis(300)));
        assert_eq!(f("disconnect@3").fault, Fault::Disconnect);
        assert_eq!(f("xu-timeout:4").fault, Fault::XuTimeout(4));
        assert_eq!(f("status:0101020000").fault, Fault::Status(vec![1, 1, 2, 0, 0]));
    }

    #[test]
    fn bad_specs_say_what_is_wrong() {
        for (spec, want) in [
            ("melt", "no fault called"),
            ("stall", "needs a stream"),
            ("stall:ir", "not depth or color"),
            ("stall:depth:3", "takes 1 argument"),
            ("drop:depth", "needs a frame count"),
            ("drop:depth:x", "not a whole number"),
            ("stall:depth@soon", "not a number of seconds"),
            ("stall:depth@-1", "not in 0..=3600"),
            ("status:123", "even number"),
            ("status:zz", "not hex"),
            ("disconnect:now", "takes 0 argument"),
        ] {
            let e = spec.parse::<ScheduledFault>().unwrap_err();
            assert!(e.contains(want) && e.contains(spec.split('@').next().unwrap()), "{spec}: {e}");
        }
    }
}
