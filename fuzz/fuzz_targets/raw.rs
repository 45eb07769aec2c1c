//! Fuzzes the raw reader: any input must give Ok or a typed error, never a panic or an
//! allocation beyond the limits.
#![no_main]

use aranet_geometry::io::{Format, ReadLimits, read};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = ReadLimits {
        max_points: 1 << 20,
        max_bytes: 1 << 24,
    };
    let _ = read(data, Format::RawF32, &limits);
});
