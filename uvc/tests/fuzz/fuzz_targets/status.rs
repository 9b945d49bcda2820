//! UVC status packets from the VideoControl interrupt endpoint.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = uvc::status::StatusPacket::parse(data) {
        let again = uvc::status::StatusPacket::parse(&p.encode()).expect("an encoded packet parses");
        assert_eq!(again, p);
        let _ = p.to_string();
    }
});
