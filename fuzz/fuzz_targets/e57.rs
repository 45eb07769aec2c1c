//! Fuzzes the E57 reader (our header and XML check, then the `e57` crate): any input must give Ok
//! or a typed error, never a panic, an abort or an allocation beyond the limits.
#![no_main]

use aranet_geometry::io::{Format, ReadLimits, read_located};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = ReadLimits {
        max_points: 1 << 20,
        max_bytes: 1 << 24,
    };
    let _ = read_located(data, Format::E57, &limits);
});
