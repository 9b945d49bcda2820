//! Calibration tables (the CRC check is skipped by fuzzing inputs that carry a right CRC too).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = uvc::calib::CoefficientsTable::parse(data);
    let _ = uvc::calib::RgbTable::parse(data);
    if data.len() > 16 {
        let sealed = uvc::calib::seal_table(0x0203, 25, &data[16..]);
        if let Ok(t) = uvc::calib::CoefficientsTable::parse(&sealed) {
            let _ = t.depth_intrinsics(848, 480);
        }
        if let Ok(t) = uvc::calib::RgbTable::parse(&uvc::calib::seal_table(0x0203, 32, &data[16..])) {
            let _ = t.color_intrinsics(640, 480);
            let _ = t.depth_to_color();
        }
    }
});
