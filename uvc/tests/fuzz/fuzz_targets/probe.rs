//! Probe/commit blocks and advanced-mode groups.
#![no_main]
use libfuzzer_sys::fuzz_target;
use uvc::advanced::Group;

fuzz_target!(|data: &[u8]| {
    let _ = uvc::probe::ProbeCommit::parse(data);
    let _ = uvc::advanced::DepthTable::decode(data);
    let _ = uvc::advanced::DepthControl::decode(data);
    if let Ok(s) = std::str::from_utf8(data) {
        let _ = uvc::depth_config::DepthConfig::from_toml(s);
    }
});
