//! Device and configuration descriptor parsers (and every UVC class parser below them).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = uvc::descriptors::DeviceDescriptor::parse(data);
    if let Ok(c) = uvc::descriptors::Configuration::parse(data) {
        // Lookups on whatever parsed must not panic either.
        let _ = c.hwm_bulk_interface();
        let _ = c.find_extension_unit(&uvc::descriptors::Guid::DEPTH_XU);
        for (_, vs) in c.video_streams() {
            for f in &vs.formats {
                for fr in &f.frames {
                    let _ = fr.fps_list();
                    let _ = f.frame_bytes(fr);
                }
            }
        }
    }
    let _ = uvc::descriptors::ExtensionUnit::parse(data);
    let _ = uvc::descriptors::VsInputHeader::parse(data);
});
