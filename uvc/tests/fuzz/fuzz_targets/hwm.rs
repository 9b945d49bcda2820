//! Hardware-monitor request and reply parsers, GVD, temperatures.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = uvc::hwm::Command::parse(data);
    let _ = uvc::hwm::parse_reply(0x10, data);
    let _ = uvc::hwm::xu_reply(data);
    let _ = uvc::hwm::Gvd::parse(data);
    let _ = uvc::xu::Temperatures::parse(data);
});
