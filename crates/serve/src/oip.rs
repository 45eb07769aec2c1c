//! The Open Inference Protocol v2 (KServe / Triton) over the core, REST and gRPC, so stock
//! clients (`tritonclient[http,grpc]`) complete clouds unchanged: the protocol's tensors and
//! parameters, shared by its REST half ([`crate::http::oip`]) and its gRPC half
//! ([`crate::grpc::oip`]).
//!
//! A model reads one tensor `points` (FP32, shape `[N, 3]` or `[1, N, 3]`, caller units) and
//! optionally `reference` (same form); request parameters `timeout_ms`, `sampling`, `seed` are
//! the completion options. It answers `completed` (FP32 `[K, 3]`, observed ∪ predicted),
//! `source` (UINT8 `[K]`: 0 observed, 1 predicted), `predicted` (FP32 `[P, 3]`) and `report`
//! (BYTES `[1]`: the JSON of the quality block, timings, batch size and sampling). REST takes
//! JSON tensors and the binary tensor extension (`Inference-Header-Content-Length`).

use std::collections::HashMap;
use std::sync::Arc;

use serde_json::{Value, json};

use crate::error::ServeError;
use crate::repository::ModelEntry;
use crate::service::Service;
use crate::stats::StatsSnapshot;
use crate::wire;
use aranet_core::pipeline::Sampling;
use aranet_core::{Completion, CompletionRequest, RequestOptions};
use aranet_geometry::cloud::Point;

/// The `platform` every model reports.
pub(crate) const PLATFORM: &str = "aranet_burn";

/// Element data of a tensor.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Data {
    F32(Vec<f32>),
    U8(Vec<u8>),
    Bytes(Vec<Vec<u8>>),
}

impl Data {
    pub(crate) fn datatype(&self) -> &'static str {
        match self {
            Data::F32(_) => "FP32",
            Data::U8(_) => "UINT8",
            Data::Bytes(_) => "BYTES",
        }
    }

    /// The raw little-endian form (BYTES elements are length-prefixed, as the protocol says).
    pub(crate) fn to_raw(&self) -> Vec<u8> {
        match self {
            Data::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::U8(v) => v.clone(),
            Data::Bytes(items) => items
                .iter()
                .flat_map(|b| (b.len() as u32).to_le_bytes().into_iter().chain(b.clone()))
                .collect(),
        }
    }

    /// The JSON `data` form.
    pub(crate) fn to_json(&self) -> Value {
        match self {
            Data::F32(v) => json!(v),
            Data::U8(v) => json!(v),
            Data::Bytes(items) => json!(
                items
                    .iter()
                    .map(|b| String::from_utf8_lossy(b).into_owned())
                    .collect::<Vec<_>>()
            ),
        }
    }
}

/// A named output tensor.
pub(crate) struct Output {
    pub(crate) name: &'static str,
    pub(crate) shape: Vec<i64>,
    pub(crate) data: Data,
}

/// A decoded input tensor.
pub(crate) struct InputTensor {
    pub(crate) name: String,
    pub(crate) datatype: String,
    pub(crate) shape: Vec<i64>,
    pub(crate) values: Vec<f32>,
}

/// Name, datatype and shape of a tensor in model metadata.
pub(crate) type TensorSpec = (&'static str, &'static str, Vec<i64>);

/// The input tensors a model reads: (name, required).
pub(crate) const INPUTS: [(&str, bool); 2] = [("points", true), ("reference", false)];
/// The output tensors a model answers, with their datatype.
pub(crate) const OUTPUTS: [(&str, &str); 4] = [
    ("completed", "FP32"),
    ("source", "UINT8"),
    ("predicted", "FP32"),
    ("report", "BYTES"),
];

pub(crate) fn invalid(message: impl Into<String>) -> ServeError {
    ServeError::InvalidArgument(message.into())
}

/// Points from an FP32 tensor of shape `[N, 3]` or `[1, N, 3]`.
pub(crate) fn points_of(
    name: &str,
    datatype: &str,
    shape: &[i64],
    data: Vec<f32>,
) -> Result<Vec<Point>, ServeError> {
    if datatype != "FP32" {
        return Err(invalid(format!(
            "input `{name}` must be FP32, not {datatype}"
        )));
    }
    let n = match shape {
        [n, 3] | [1, n, 3] if *n >= 0 => *n as usize,
        [b, _, 3] if *b > 1 => {
            return Err(invalid(format!(
                "input `{name}`: send one scan per request (batch {b}); the server batches requests itself"
            )));
        }
        _ => {
            return Err(invalid(format!(
                "input `{name}` must have shape [N, 3] or [1, N, 3], not {shape:?}"
            )));
        }
    };
    if n.checked_mul(3) != Some(data.len()) {
        return Err(invalid(format!(
            "input `{name}`: shape {shape:?} needs {} values, got {}",
            n.saturating_mul(3),
            data.len()
        )));
    }
    Ok(data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// f32 values from raw little-endian bytes.
pub(crate) fn f32_of_raw(name: &str, raw: &[u8]) -> Result<Vec<f32>, ServeError> {
    if !raw.len().is_multiple_of(4) {
        return Err(invalid(format!(
            "input `{name}`: {} raw bytes is not a whole number of FP32",
            raw.len()
        )));
    }
    Ok(raw
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Completion options from the request parameters.
pub(crate) fn options_of(params: &HashMap<String, Param>) -> Result<RequestOptions, ServeError> {
    let mut options = RequestOptions::default();
    let (mut pose, mut up) = (None, None);
    for (key, value) in params {
        match (key.as_str(), value) {
            ("timeout_ms", Param::Int(v)) if *v >= 0 => options.timeout_ms = Some(*v as u64),
            ("seed", Param::Int(v)) if *v >= 0 => options.seed = Some(*v as u64),
            ("sampling", Param::Str(s)) => {
                options.sampling = Some(match s.as_str() {
                    "fps" => Sampling::Fps,
                    "random" => Sampling::Random,
                    other => {
                        return Err(invalid(format!(
                            "unknown sampling `{other}` (fps or random)"
                        )));
                    }
                })
            }
            ("surface_k", Param::Int(v)) => options.surface_k = Some(*v as f32),
            ("surface_k", Param::Float(v)) => options.surface_k = Some(*v as f32),
            ("stray_factor", Param::Int(v)) => options.stray_factor = Some(*v as f32),
            ("stray_factor", Param::Float(v)) => options.stray_factor = Some(*v as f32),
            ("hole_threshold", Param::Int(v)) => options.hole_threshold = Some(*v as f32),
            ("hole_threshold", Param::Float(v)) => options.hole_threshold = Some(*v as f32),
            ("priority", Param::Int(v)) if (0..=i64::from(u32::MAX)).contains(v) => {
                options.priority = Some(*v as u32)
            }
            ("remove_plane", Param::Bool(b)) => options.remove_plane = Some(*b),
            ("pose", Param::Str(s)) => pose = Some(wire::pose_name(s)?),
            ("up", Param::Str(s)) => up = Some(aranet_core::pipeline::up_of_text(s)?),
            (
                "timeout_ms" | "seed" | "sampling" | "surface_k" | "stray_factor"
                | "hole_threshold" | "priority" | "remove_plane" | "pose" | "up",
                _,
            ) => {
                return Err(invalid(format!("parameter `{key}` has the wrong type")));
            }
            // Client bookkeeping parameters (binary_data_output, …) are not ours.
            _ => {}
        }
    }
    options.pose_hint = wire::pose_hint(pose, up)?;
    Ok(options)
}

/// A request parameter value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Param {
    Bool(bool),
    Int(i64),
    Str(String),
    Float(f64),
}

impl Param {
    pub(crate) fn from_json(v: &Value) -> Option<Self> {
        match v {
            Value::Bool(b) => Some(Param::Bool(*b)),
            Value::Number(n) => n
                .as_i64()
                .map(Param::Int)
                .or_else(|| n.as_f64().map(Param::Float)),
            Value::String(s) => Some(Param::Str(s.clone())),
            _ => None,
        }
    }
}

/// A completion request from decoded input tensors: (name, datatype, shape, values).
pub(crate) fn request_of(
    inputs: Vec<InputTensor>,
    params: &HashMap<String, Param>,
) -> Result<CompletionRequest, ServeError> {
    let mut request = CompletionRequest {
        options: options_of(params)?,
        ..Default::default()
    };
    let mut seen_points = false;
    for InputTensor {
        name,
        datatype,
        shape,
        values,
    } in inputs
    {
        let points = points_of(&name, &datatype, &shape, values)?;
        match name.as_str() {
            "points" if !seen_points => {
                request.points = points;
                seen_points = true;
            }
            "reference" if request.reference.is_none() => request.reference = Some(points),
            "points" | "reference" => return Err(invalid(format!("input `{name}` given twice"))),
            other => {
                return Err(invalid(format!(
                    "unknown input `{other}` (points, reference)"
                )));
            }
        }
    }
    if !seen_points {
        return Err(invalid("input `points` is required"));
    }
    Ok(request)
}

/// The output tensors of a completion, in `OUTPUTS` order, limited to `requested` when given.
pub(crate) fn outputs_of(c: Completion, requested: &[String]) -> Result<Vec<Output>, ServeError> {
    for name in requested {
        if !OUTPUTS.iter().any(|(n, _)| n == name) {
            return Err(invalid(format!(
                "unknown output `{name}` (completed, source, predicted, report)"
            )));
        }
    }
    let flat = |p: &[Point]| Data::F32(p.iter().flatten().copied().collect());
    // Built through `Value` (sorted keys), as it always was.
    let report = json!({
        "model": c.model, "version": c.version, "request_id": c.request_id,
        "sampling": wire::SamplingReport::from(c.sampling),
        "timing_ms": wire::Timing::from(c.timing_ms), "batch_size": c.batch_size,
        "quality": wire::Quality::from(c.quality),
    });
    let all = [
        Output {
            name: "completed",
            shape: vec![c.points.len() as i64, 3],
            data: flat(&c.points),
        },
        Output {
            name: "source",
            shape: vec![c.source.len() as i64],
            data: Data::U8(c.source),
        },
        Output {
            name: "predicted",
            shape: vec![c.predicted.len() as i64, 3],
            data: flat(&c.predicted),
        },
        Output {
            name: "report",
            shape: vec![1],
            data: Data::Bytes(vec![report.to_string().into_bytes()]),
        },
    ];
    Ok(all
        .into_iter()
        .filter(|o| requested.is_empty() || requested.iter().any(|r| r == o.name))
        .collect())
}

/// Tensor metadata of a model, as (name, datatype, shape).
pub(crate) fn tensor_metadata() -> (Vec<TensorSpec>, Vec<TensorSpec>) {
    let inputs = INPUTS
        .iter()
        .map(|(n, _)| (*n, "FP32", vec![-1, 3]))
        .collect();
    let outputs = OUTPUTS
        .iter()
        .map(|(n, t)| {
            let shape = match *n {
                "source" => vec![-1],
                "report" => vec![1],
                _ => vec![-1, 3],
            };
            (*n, *t, shape)
        })
        .collect();
    (inputs, outputs)
}

/// What Triton's model configuration extension says of a served model (REST
/// `GET /v2/models/{m}/config`, gRPC `ModelConfig`), in Triton's terms: the tensors carry no
/// batch dimension, so `max_batch_size` is 0, while the server-side batcher, which batches
/// whole requests, is described by `dynamic_batching` (its queue delay, priority levels, queue
/// size and default deadline) and the `aranet_max_batch` parameter (D-serve-25).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ModelConfig {
    /// The model.
    pub name: String,
    /// How many versions of it are served.
    pub versions: usize,
    /// Inputs: name, Triton data type, dims, whether optional.
    pub inputs: Vec<(&'static str, &'static str, Vec<i64>, bool)>,
    /// Outputs: name, Triton data type, dims.
    pub outputs: Vec<(&'static str, &'static str, Vec<i64>)>,
    /// Inference threads (Triton's CPU instances).
    pub instances: usize,
    /// How long the first request of a batch waits for company, in µs.
    pub max_queue_delay_us: u64,
    /// Priority levels (1 the highest).
    pub priority_levels: usize,
    /// The level of a request that names none.
    pub default_priority_level: usize,
    /// Requests the queue holds now, every level together.
    pub max_queue_size: usize,
    /// Deadline of a request at the default level that names none, in µs (0: none).
    pub default_timeout_us: u64,
    /// What Triton's fields cannot say, as string parameters.
    pub parameters: Vec<(&'static str, String)>,
}

/// Triton's data type of an OIP tensor datatype.
fn triton_type(datatype: &str) -> &'static str {
    match datatype {
        "FP32" => "TYPE_FP32",
        "UINT8" => "TYPE_UINT8",
        "BYTES" => "TYPE_STRING",
        _ => "TYPE_INVALID",
    }
}

/// The model configuration of a served model (see [`ModelConfig`]).
pub(crate) fn model_config(service: &Service, entry: &ModelEntry) -> ModelConfig {
    let (inputs, outputs) = tensor_metadata();
    let policy = entry.batcher.policy();
    let priorities = entry.batcher.priorities();
    let micros = |d: std::time::Duration| u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
    let default_timeout = priorities
        .levels
        .get(priorities.default_level.saturating_sub(1))
        .and_then(|l| l.timeout);
    ModelConfig {
        name: entry.info.name.clone(),
        versions: service.repository().versions(&entry.info.name).len(),
        inputs: inputs
            .into_iter()
            .map(|(n, d, s)| (n, triton_type(d), s, n != "points"))
            .collect(),
        outputs: outputs
            .into_iter()
            .map(|(n, d, s)| (n, triton_type(d), s))
            .collect(),
        instances: policy.workers,
        max_queue_delay_us: micros(policy.max_queue_delay),
        priority_levels: priorities.levels.len(),
        default_priority_level: priorities.default_level,
        max_queue_size: entry.batcher.capacity(),
        default_timeout_us: default_timeout.map_or(0, micros),
        parameters: vec![
            ("aranet_max_batch", policy.max_batch.to_string()),
            ("aranet_version", entry.info.version.clone()),
            ("aranet_arch", entry.info.arch.name().to_string()),
            (
                "aranet_pose_frame",
                entry.info.pose_frame.name().to_string(),
            ),
        ],
    }
}

/// The statistics of the served versions a statistics call names: every version of every
/// model (no name), the latest of a model (a name), or one version; as (name, version, counts).
pub(crate) fn model_stats(
    service: &Service,
    name: Option<&str>,
    version: Option<&str>,
) -> Result<Vec<(String, String, StatsSnapshot)>, ServeError> {
    let entries = match name {
        Some(name) => vec![model_at(service, name, version)?],
        None => service
            .repository()
            .list()
            .iter()
            .map(|m| model_at(service, &m.name, Some(&m.version)))
            .collect::<Result<_, _>>()?,
    };
    Ok(entries
        .iter()
        .map(|e| {
            let stats = e.batcher.stats().snapshot();
            (e.info.name.clone(), e.info.version.clone(), stats)
        })
        .collect())
}

/// The model of an OIP path, at the version the path names (the latest when none).
pub(crate) fn model_at(
    service: &Service,
    name: &str,
    version: Option<&str>,
) -> Result<Arc<ModelEntry>, ServeError> {
    service.repository().get(Some(name), version)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remove_plane_is_a_bool_parameter() {
        let of = |v: Value| {
            let params =
                HashMap::from([("remove_plane".to_string(), Param::from_json(&v).unwrap())]);
            options_of(&params)
        };
        assert_eq!(of(json!(true)).unwrap().remove_plane, Some(true));
        assert_eq!(of(json!(false)).unwrap().remove_plane, Some(false));
        assert_eq!(options_of(&HashMap::new()).unwrap().remove_plane, None);
        for wrong in [json!(1), json!("true"), json!(0.5)] {
            let err = of(wrong.clone()).unwrap_err();
            assert!(
                matches!(&err, ServeError::InvalidArgument(m) if m == "parameter `remove_plane` has the wrong type"),
                "{wrong}: {err:?}"
            );
        }
    }

    /// `pose` and `up` (as `x,y,z`) are string parameters that make one hint.
    #[test]
    fn the_pose_hint_is_two_string_parameters() {
        use aranet_core::PoseHint;
        let of = |pairs: &[(&str, Value)]| {
            let params: HashMap<String, Param> = pairs
                .iter()
                .map(|(k, v)| (k.to_string(), Param::from_json(v).unwrap()))
                .collect();
            options_of(&params).map(|o| o.pose_hint)
        };
        assert_eq!(of(&[]).unwrap(), PoseHint::None);
        assert_eq!(
            of(&[("pose", json!("canonical"))]).unwrap(),
            PoseHint::Canonical
        );
        assert_eq!(
            of(&[("up", json!("0, 0, 2"))]).unwrap(),
            PoseHint::Up([0.0, 0.0, 2.0])
        );
        for wrong in [
            vec![("up", json!(1.5))],
            vec![("up", json!("0,0"))],
            vec![("pose", json!("sideways"))],
            vec![("pose", json!("canonical")), ("up", json!("0,0,1"))],
        ] {
            assert!(
                matches!(of(&wrong), Err(ServeError::InvalidArgument(_))),
                "{wrong:?}"
            );
        }
    }

    #[test]
    fn bytes_tensors_are_length_prefixed() {
        let raw = Data::Bytes(vec![b"ab".to_vec()]).to_raw();
        assert_eq!(raw, vec![2, 0, 0, 0, b'a', b'b']);
    }
}
