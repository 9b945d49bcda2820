//! Feeds arbitrary bytes to both capture readers: they must return errors, never panic, hang or
//! allocate without bound.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    brickseg::capture::exercise_readers(data);
});
