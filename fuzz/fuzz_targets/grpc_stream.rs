//! Fuzzes the `CompleteStream` assembler (a run of length-delimited `ScanChunk`s), then the
//! pre-processing a parsed request meets: any input must end in requests ready for a model or
//! client errors (never a panic, never an internal error).
#![no_main]

use aranet_serve::fuzzing::{assert_client_errors, grpc_stream};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| assert_client_errors(&grpc_stream(data)));
