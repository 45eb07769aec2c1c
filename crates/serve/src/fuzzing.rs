//! Entry points of the fuzz targets (`fuzz/`): each transport's body parser called on raw
//! bytes as a request calls it, then the core's pre-processing a parsed request meets next
//! (validation, normalisation, the sampling pyramid), so any panic on the way from bytes to
//! model input is found. The unit tests run them on the fuzzers' seeds (`fuzz/seeds/`).

use prost::Message;

use super::error::{ErrorClass, ServeError};
use super::grpc::assembly::{Step, StreamAssembler};
use super::grpc::oip::parse_grpc_request;
use super::grpc::proto::aranet::ScanChunk;
use super::grpc::proto::inference::ModelInferRequest;
use super::http::oip::parse_rest_request;
use aranet_core::completion::prepare_request;
use aranet_core::pipeline::InputSpec;
use aranet_core::{CompletionRequest, InputMode, Limits, PoseFrame, RequestOptions};
use aranet_geometry::io::Format;

/// Limits small enough for a fuzzer's inputs to reach them.
const LIMITS: Limits = Limits {
    max_body_bytes: 1 << 20,
    max_points: 4096,
};

/// What a parser made of its input: requests ready for a model, or the error the client gets.
pub type Outcome = Vec<Result<(), ServeError>>;

/// Panics when an outcome is an internal error: a client's bytes must end in a request or a
/// client error (what every fuzz target asserts).
pub fn assert_client_errors(outcome: &Outcome) {
    for e in outcome.iter().filter_map(|r| r.as_ref().err()) {
        assert_ne!(e.class(), ErrorClass::Internal, "{e}");
    }
}

/// Runs a parsed request through the core's pre-processing for a small three-scale model.
fn prepare(request: Result<CompletionRequest, ServeError>) -> Result<(), ServeError> {
    let spec = InputSpec {
        scales: vec![64, 32, 16],
        input_mode: InputMode::Resample,
        pose_frame: PoseFrame::Scan,
    };
    prepare_request(request?, &spec, LIMITS)?;
    Ok(())
}

/// The media types the REST completion routes read (docs/api.md): JSON, then every cloud
/// format's.
fn media(i: usize) -> &'static str {
    const JSON: [&str; 2] = ["application/json", "application/json; charset=utf-8"];
    let n = JSON.len() + Format::MEDIA_TYPES.len();
    match i % n {
        j if j < JSON.len() => JSON[j],
        j => Format::MEDIA_TYPES[j - JSON.len()],
    }
}

/// The REST completion body (`POST /v1/models/{name}/complete`): the first byte picks the
/// media type (JSON or a cloud format, [`media`] cycled), the rest is the body.
pub fn rest_body(data: &[u8]) -> Outcome {
    let Some((&pick, body)) = data.split_first() else {
        return Vec::new();
    };
    let media = media(pick as usize);
    let request = super::http::rest::parse_body(body, media, RequestOptions::default(), LIMITS);
    vec![prepare(request.map(|(request, _)| request))]
}

/// The Open Inference Protocol's REST infer body: the first byte says whether an
/// `Inference-Header-Content-Length` is sent (0: no, JSON only) and where it cuts the body
/// (up to a little past its end); the rest is the body.
pub fn oip_rest(data: &[u8]) -> Outcome {
    let Some((&cut, body)) = data.split_first() else {
        return Vec::new();
    };
    let header_length = (cut != 0).then(|| cut as usize * (body.len() + 8) / 255);
    vec![prepare(
        parse_rest_request(body, header_length).map(|r| r.0),
    )]
}

/// The Open Inference Protocol's gRPC `ModelInfer` message, encoded.
pub fn oip_grpc(message: &[u8]) -> Outcome {
    let request = ModelInferRequest::decode(message)
        .map_err(|e| ServeError::InvalidArgument(format!("not a ModelInferRequest: {e}")))
        .and_then(|r| parse_grpc_request(r.inputs, r.raw_input_contents, &r.parameters));
    vec![prepare(request)]
}

/// A `CompleteStream`'s inbound side: length-delimited `ScanChunk` messages, assembled per
/// scan within the stream's limits; every whole scan parsed and pre-processed.
pub fn grpc_stream(mut bytes: &[u8]) -> Outcome {
    let mut scans = StreamAssembler::new(LIMITS.max_body_bytes);
    let mut outcome = Vec::new();
    while !bytes.is_empty() {
        let Ok(chunk) = ScanChunk::decode_length_delimited(&mut bytes) else {
            break;
        };
        match scans.push(chunk, 0) {
            Step::Pending => {}
            Step::Whole(_, scan) => outcome.push(prepare(scan.parse())),
            Step::Refused(_, e) => outcome.push(Err(e)),
        }
    }
    outcome.extend(scans.finish().map(|(_, e)| Err(e)));
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed inputs of `target` (written by `fuzz/seeds.py`).
    fn seeds(target: &str) -> Vec<(String, Vec<u8>)> {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fuzz/seeds/");
        let mut files: Vec<_> = std::fs::read_dir(format!("{dir}{target}"))
            .unwrap()
            .map(|e| {
                let path = e.unwrap().path();
                let name = path.file_name().unwrap().to_string_lossy().into_owned();
                (name, std::fs::read(&path).unwrap())
            })
            .collect();
        files.sort();
        assert!(!files.is_empty(), "no seeds for {target}");
        files
    }

    /// Every outcome of `run` on every seed of `target` is a request ready for a model, except
    /// the error outcomes named in `expected` (seed name, count).
    fn seeds_parse(target: &str, run: impl Fn(&[u8]) -> Outcome, expected: &[(&str, usize)]) {
        for (name, data) in seeds(target) {
            let outcome = run(&data);
            let errors: Vec<String> = outcome
                .iter()
                .filter_map(|r| r.as_ref().err().map(ToString::to_string))
                .collect();
            let want = expected.iter().find(|e| e.0 == name).map_or(0, |e| e.1);
            assert_eq!(errors.len(), want, "{target}/{name}: {errors:?}");
            assert!(outcome.len() > errors.len(), "{target}/{name}: no request");
        }
    }

    #[test]
    fn every_seed_is_a_valid_request() {
        seeds_parse("rest_body", rest_body, &[]);
        seeds_parse("oip_rest", oip_rest, &[]);
        seeds_parse("oip_grpc", oip_grpc, &[]);
        // Scan `c` of the stream seed never gets its `last` chunk.
        seeds_parse("grpc_stream", grpc_stream, &[("interleaved", 1)]);
    }

    #[test]
    fn empty_and_junk_inputs_are_client_errors() {
        let junk: &[&[u8]] = &[b"", b"\x00", b"\x00{", b"\x02ply\n", b"\xff\xff\xff\xff"];
        for data in junk {
            for run in [rest_body, oip_rest, oip_grpc, grpc_stream] {
                assert_client_errors(&run(data));
            }
        }
    }
}
