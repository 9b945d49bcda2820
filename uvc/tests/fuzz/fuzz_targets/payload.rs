//! UVC payload header and RealSense metadata.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let frame = data.first().map_or(0, |&b| usize::from(b));
    let _ = uvc::payload::validate(data, frame);
    let _ = uvc::payload::parse_metadata(data, 0);
});
