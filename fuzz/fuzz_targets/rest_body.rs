//! Fuzzes the REST completion body parser (the first byte picks the media type), then the
//! pre-processing a parsed request meets: any input must end in requests ready for a model or
//! client errors (never a panic, never an internal error).
#![no_main]

use aranet_serve::fuzzing::{assert_client_errors, rest_body};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| assert_client_errors(&rest_body(data)));
