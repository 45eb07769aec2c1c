//! OIP's gRPC half: `inference.GRPCInferenceService` over the core (the tensors and parameters
//! are [`crate::oip`]'s).

use std::collections::HashMap;
use std::sync::Arc;

use tonic::{Request as GrpcRequest, Response as GrpcResponse, Status};

use super::control;
pub(crate) use super::proto::inference as pb;
use super::{call_of, charge_cloud, reservation_of};
use crate::auth::Access;
use crate::error::ServeError;
use crate::oip;
use crate::oip::{
    InputTensor, PLATFORM, Param, TensorSpec, f32_of_raw, invalid, model_at, outputs_of,
    request_of, tensor_metadata,
};
use crate::service::Service;
use aranet_core::CompletionRequest;

pub use pb::grpc_inference_service_server::GrpcInferenceServiceServer;

/// Triton's `ModelConfig` message of a model's configuration.
fn config_message(c: oip::ModelConfig) -> pb::ModelConfig {
    let data_type =
        |t: &str| pb::DataType::from_str_name(t).unwrap_or(pb::DataType::TypeInvalid) as i32;
    let count = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
    pb::ModelConfig {
        platform: PLATFORM.into(),
        backend: "aranet".into(),
        version_policy: Some(pb::ModelVersionPolicy {
            policy_choice: Some(pb::model_version_policy::PolicyChoice::Latest(
                pb::model_version_policy::Latest {
                    num_versions: count(c.versions),
                },
            )),
        }),
        max_batch_size: 0,
        input: c
            .inputs
            .iter()
            .map(|(name, t, dims, optional)| pb::ModelInput {
                name: (*name).into(),
                data_type: data_type(t),
                format: pb::model_input::Format::None as i32,
                dims: dims.clone(),
                optional: *optional,
            })
            .collect(),
        output: c
            .outputs
            .iter()
            .map(|(name, t, dims)| pb::ModelOutput {
                name: (*name).into(),
                data_type: data_type(t),
                dims: dims.clone(),
            })
            .collect(),
        scheduling_choice: Some(pb::model_config::SchedulingChoice::DynamicBatching(
            pb::ModelDynamicBatching {
                preferred_batch_size: vec![],
                max_queue_delay_microseconds: c.max_queue_delay_us,
                preserve_ordering: false,
                priority_levels: c.priority_levels as u64,
                default_priority_level: c.default_priority_level as u64,
                default_queue_policy: Some(pb::ModelQueuePolicy {
                    timeout_action: pb::model_queue_policy::TimeoutAction::Reject as i32,
                    default_timeout_microseconds: c.default_timeout_us,
                    allow_timeout_override: true,
                    max_queue_size: count(c.max_queue_size),
                }),
            },
        )),
        instance_group: vec![pb::ModelInstanceGroup {
            name: c.name.clone(),
            count: i32::try_from(c.instances).unwrap_or(i32::MAX),
            kind: pb::model_instance_group::Kind::Cpu as i32,
        }],
        parameters: c
            .parameters
            .into_iter()
            .map(|(k, v)| (k.to_string(), pb::ModelParameter { string_value: v }))
            .collect(),
        name: c.name,
    }
}

/// The gRPC body parser: the completion request of a `ModelInfer` message's inputs, raw
/// contents and parameters.
pub(crate) fn parse_grpc_request(
    inputs: Vec<pb::model_infer_request::InferInputTensor>,
    raw: Vec<Vec<u8>>,
    parameters: &HashMap<String, pb::InferParameter>,
) -> Result<CompletionRequest, ServeError> {
    let params: HashMap<String, Param> = parameters
        .iter()
        .filter_map(|(k, v)| param_of(v).map(|p| (k.clone(), p)))
        .collect();
    request_of(grpc_inputs(inputs, raw)?, &params)
}

/// A request parameter of a `ModelInfer` message (an unsigned value beyond i64 is left out).
fn param_of(p: &pb::InferParameter) -> Option<Param> {
    use pb::infer_parameter::ParameterChoice as C;
    Some(match p.parameter_choice.as_ref()? {
        C::BoolParam(b) => Param::Bool(*b),
        C::Int64Param(i) => Param::Int(*i),
        C::StringParam(s) => Param::Str(s.clone()),
        C::DoubleParam(d) => Param::Float(*d),
        C::Uint64Param(u) => Param::Int(i64::try_from(*u).ok()?),
    })
}

/// `inference.GRPCInferenceService` over the core.
#[derive(Clone)]
pub struct Inference {
    service: Arc<Service>,
    access: Arc<Access>,
}

impl Inference {
    /// The service over `service`; `access` decides the repository calls.
    pub fn new(service: Arc<Service>, access: Arc<Access>) -> Self {
        Self { service, access }
    }
}

/// Decodes the input tensors of a gRPC request (typed contents or raw).
fn grpc_inputs(
    inputs: Vec<pb::model_infer_request::InferInputTensor>,
    raw: Vec<Vec<u8>>,
) -> Result<Vec<InputTensor>, ServeError> {
    if !raw.is_empty() && raw.len() != inputs.len() {
        return Err(invalid(format!(
            "{} raw_input_contents for {} inputs",
            raw.len(),
            inputs.len()
        )));
    }
    let mut raw = raw.into_iter();
    inputs
        .into_iter()
        .map(|t| {
            let values = match raw.next() {
                Some(bytes) => f32_of_raw(&t.name, &bytes)?,
                None => t.contents.map(|c| c.fp32_contents).unwrap_or_default(),
            };
            Ok(InputTensor {
                name: t.name,
                datatype: t.datatype,
                shape: t.shape,
                values,
            })
        })
        .collect()
}

#[tonic::async_trait]
impl pb::grpc_inference_service_server::GrpcInferenceService for Inference {
    async fn server_live(
        &self,
        _: GrpcRequest<pb::ServerLiveRequest>,
    ) -> Result<GrpcResponse<pb::ServerLiveResponse>, Status> {
        Ok(GrpcResponse::new(pb::ServerLiveResponse { live: true }))
    }

    async fn server_ready(
        &self,
        _: GrpcRequest<pb::ServerReadyRequest>,
    ) -> Result<GrpcResponse<pb::ServerReadyResponse>, Status> {
        Ok(GrpcResponse::new(pb::ServerReadyResponse {
            ready: self.service.ready(),
        }))
    }

    async fn model_ready(
        &self,
        request: GrpcRequest<pb::ModelReadyRequest>,
    ) -> Result<GrpcResponse<pb::ModelReadyResponse>, Status> {
        let r = request.into_inner();
        let ready =
            model_at(&self.service, &r.name, Some(&r.version)).is_ok() && self.service.ready();
        Ok(GrpcResponse::new(pb::ModelReadyResponse { ready }))
    }

    async fn server_metadata(
        &self,
        _: GrpcRequest<pb::ServerMetadataRequest>,
    ) -> Result<GrpcResponse<pb::ServerMetadataResponse>, Status> {
        Ok(GrpcResponse::new(pb::ServerMetadataResponse {
            name: "aranet".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            extensions: vec!["binary_tensor_data".into()],
        }))
    }

    async fn model_metadata(
        &self,
        request: GrpcRequest<pb::ModelMetadataRequest>,
    ) -> Result<GrpcResponse<pb::ModelMetadataResponse>, Status> {
        use pb::model_metadata_response::TensorMetadata;
        let r = request.into_inner();
        let entry = model_at(&self.service, &r.name, Some(&r.version))?;
        let (inputs, outputs) = tensor_metadata();
        let t = |v: Vec<TensorSpec>| -> Vec<TensorMetadata> {
            v.into_iter()
                .map(|(n, d, s)| TensorMetadata {
                    name: n.into(),
                    datatype: d.into(),
                    shape: s,
                })
                .collect()
        };
        Ok(GrpcResponse::new(pb::ModelMetadataResponse {
            name: entry.info.name.clone(),
            versions: self.service.repository().versions(&entry.info.name),
            platform: PLATFORM.into(),
            inputs: t(inputs),
            outputs: t(outputs),
        }))
    }

    async fn model_config(
        &self,
        request: GrpcRequest<pb::ModelConfigRequest>,
    ) -> Result<GrpcResponse<pb::ModelConfigResponse>, Status> {
        let r = request.into_inner();
        let entry = model_at(&self.service, &r.name, Some(&r.version))?;
        Ok(GrpcResponse::new(pb::ModelConfigResponse {
            config: Some(config_message(oip::model_config(&self.service, &entry))),
        }))
    }

    async fn model_statistics(
        &self,
        request: GrpcRequest<pb::ModelStatisticsRequest>,
    ) -> Result<GrpcResponse<pb::ModelStatisticsResponse>, Status> {
        let r = request.into_inner();
        let name = Some(r.name.as_str()).filter(|n| !n.is_empty());
        let stats = oip::model_stats(&self.service, name, Some(&r.version))?;
        let duration = |d: crate::stats::Duration64| {
            Some(pb::StatisticDuration {
                count: d.count,
                ns: d.ns,
            })
        };
        Ok(GrpcResponse::new(pb::ModelStatisticsResponse {
            model_stats: stats
                .into_iter()
                .map(|(name, version, s)| pb::ModelStatistics {
                    name,
                    version,
                    last_inference: s.last_inference_ms,
                    inference_count: s.inferences,
                    execution_count: s.executions,
                    inference_stats: Some(pb::InferStatistics {
                        success: duration(s.success),
                        fail: duration(s.fail),
                        queue: duration(s.queue),
                        compute_input: duration(s.compute_input),
                        compute_infer: duration(s.compute_infer),
                        compute_output: duration(s.compute_output),
                        cache_hit: duration(Default::default()),
                        cache_miss: duration(Default::default()),
                    }),
                })
                .collect(),
        }))
    }

    async fn repository_index(
        &self,
        request: GrpcRequest<pb::RepositoryIndexRequest>,
    ) -> Result<GrpcResponse<pb::RepositoryIndexResponse>, Status> {
        let (metadata, _, r) = request.into_parts();
        let index = control::grpc_index(&self.service, &self.access, &metadata, r).await?;
        Ok(GrpcResponse::new(index))
    }

    async fn repository_model_load(
        &self,
        request: GrpcRequest<pb::RepositoryModelLoadRequest>,
    ) -> Result<GrpcResponse<pb::RepositoryModelLoadResponse>, Status> {
        control::grpc_change(&self.service, &self.access, request, true).await?;
        Ok(GrpcResponse::new(pb::RepositoryModelLoadResponse {}))
    }

    async fn repository_model_unload(
        &self,
        request: GrpcRequest<pb::RepositoryModelUnloadRequest>,
    ) -> Result<GrpcResponse<pb::RepositoryModelUnloadResponse>, Status> {
        control::grpc_change(&self.service, &self.access, request, false).await?;
        Ok(GrpcResponse::new(pb::RepositoryModelUnloadResponse {}))
    }

    async fn model_infer(
        &self,
        request: GrpcRequest<pb::ModelInferRequest>,
    ) -> Result<GrpcResponse<pb::ModelInferResponse>, Status> {
        let (metadata, extensions, r) = request.into_parts();
        model_at(&self.service, &r.model_name, Some(&r.model_version))?;
        let packed = r.raw_input_contents.iter().map(Vec::len).sum::<usize>()
            + r.inputs
                .iter()
                .filter_map(|i| i.contents.as_ref())
                .map(|c| 4 * c.fp32_contents.len())
                .sum::<usize>();
        let memory = reservation_of(&extensions);
        charge_cloud(memory.as_ref(), packed).await?;
        let call = call_of(&metadata, &r.model_name, &r.model_version);
        let requested: Vec<String> = r.outputs.iter().map(|o| o.name.clone()).collect();
        let id = r.id.clone();
        let (inputs, raw, parameters) = (r.inputs, r.raw_input_contents, r.parameters);
        let (completion, ()) = self
            .service
            .complete(call, move |_| {
                Ok((parse_grpc_request(inputs, raw, &parameters)?, ()))
            })
            .await?;
        let (model_name, model_version) = (completion.model.clone(), completion.version.clone());
        let outputs = outputs_of(completion, &requested)?;
        let mut response = pb::ModelInferResponse {
            model_name,
            model_version,
            id,
            ..Default::default()
        };
        for o in outputs {
            response.raw_output_contents.push(o.data.to_raw());
            response
                .outputs
                .push(pb::model_infer_response::InferOutputTensor {
                    name: o.name.into(),
                    datatype: o.data.datatype().into(),
                    shape: o.shape,
                    ..Default::default()
                });
        }
        Ok(GrpcResponse::new(response))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelControl;
    use crate::testing::{keyed_access, line_scan, text_service, write_model};
    use pb::grpc_inference_service_server::GrpcInferenceService;
    use tonic::Code;

    fn infer(
        model: &str,
        points: &[[f32; 3]],
        shape: Vec<i64>,
    ) -> GrpcRequest<pb::ModelInferRequest> {
        GrpcRequest::new(pb::ModelInferRequest {
            model_name: model.into(),
            id: "req-7".into(),
            inputs: vec![pb::model_infer_request::InferInputTensor {
                name: "points".into(),
                datatype: "FP32".into(),
                shape,
                contents: Some(pb::InferTensorContents {
                    fp32_contents: points.iter().flatten().copied().collect(),
                    ..Default::default()
                }),
                ..Default::default()
            }],
            ..Default::default()
        })
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_inference_service_answers_in_process() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "echo", "echo 1");
        let inference = Inference::new(
            text_service(root.path(), ModelControl::None),
            Arc::new(Access::default()),
        );
        let ready = |name: &str| {
            GrpcRequest::new(pb::ModelReadyRequest {
                name: name.into(),
                version: String::new(),
            })
        };
        assert!(
            inference
                .model_ready(ready("echo"))
                .await
                .unwrap()
                .into_inner()
                .ready
        );
        assert!(
            !inference
                .model_ready(ready("other"))
                .await
                .unwrap()
                .into_inner()
                .ready
        );

        let scan = line_scan();
        let answer = inference
            .model_infer(infer("echo", &scan, vec![100, 3]))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            (answer.model_name.as_str(), answer.id.as_str()),
            ("echo", "req-7")
        );
        let names: Vec<&str> = answer.outputs.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(names, ["completed", "source", "predicted", "report"]);
        // Every point sent comes back first in `completed`, in the raw contents' order.
        let completed: Vec<f32> = answer.raw_output_contents[0]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        let sent: Vec<f32> = scan.iter().flatten().copied().collect();
        assert_eq!(&completed[..sent.len()], &sent[..]);
        assert_eq!(answer.outputs[0].shape[0] as usize * 3, completed.len());

        // A shape that does not match the contents, and an unknown model, are refused.
        let status = inference
            .model_infer(infer("echo", &scan, vec![99, 3]))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{status}");
        let status = inference
            .model_infer(infer("other", &scan, vec![100, 3]))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::NotFound, "{status}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_model_configuration_comes_back_in_tritons_message() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "echo", "echo 1");
        let inference = Inference::new(
            text_service(root.path(), ModelControl::None),
            Arc::new(Access::default()),
        );
        let request = |name: &str| {
            GrpcRequest::new(pb::ModelConfigRequest {
                name: name.into(),
                version: String::new(),
            })
        };
        let config = inference
            .model_config(request("echo"))
            .await
            .unwrap()
            .into_inner()
            .config
            .unwrap();
        assert_eq!((config.name.as_str(), config.max_batch_size), ("echo", 0));
        assert_eq!(config.input[0].data_type, pb::DataType::TypeFp32 as i32);
        assert_eq!(config.input[0].dims, [-1, 3]);
        assert!(config.input[1].optional);
        assert_eq!(config.output[3].data_type, pb::DataType::TypeString as i32);
        assert_eq!(config.instance_group[0].count, 1);
        let Some(pb::model_config::SchedulingChoice::DynamicBatching(batching)) =
            config.scheduling_choice
        else {
            panic!("no dynamic batching")
        };
        assert_eq!(batching.default_queue_policy.unwrap().max_queue_size, 4);
        assert_eq!(config.parameters["aranet_max_batch"].string_value, "1");
        let missing = inference.model_config(request("absent")).await.unwrap_err();
        assert_eq!(missing.code(), Code::NotFound);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn repository_calls_unload_and_load_in_process_and_need_the_admin_key() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "echo", "echo 1");
        let inference = Inference::new(
            text_service(root.path(), ModelControl::Explicit),
            Arc::new(keyed_access()),
        );
        fn keyed<T>(key: &str, r: T) -> GrpcRequest<T> {
            let mut r = GrpcRequest::new(r);
            r.metadata_mut()
                .insert("authorization", format!("Bearer {key}").parse().unwrap());
            r
        }
        let unload = |key: &str| {
            keyed(
                key,
                pb::RepositoryModelUnloadRequest {
                    model_name: "echo".into(),
                    ..Default::default()
                },
            )
        };
        let status = inference
            .repository_model_unload(unload("infer"))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::Unauthenticated, "{status}");
        let index = inference
            .repository_index(keyed("admin", pb::RepositoryIndexRequest::default()))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(index.models[0].name, "echo");
        assert_eq!(index.models[0].state, "READY");
        inference
            .repository_model_unload(unload("admin"))
            .await
            .unwrap();
        let status = inference
            .model_infer(infer("echo", &[[0.0; 3]; 8], vec![8, 3]))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::NotFound, "unloaded: {status}");
        let load = pb::RepositoryModelLoadRequest {
            model_name: "echo".into(),
            ..Default::default()
        };
        inference
            .repository_model_load(keyed("admin", load))
            .await
            .unwrap();
        let ready = pb::ModelReadyRequest {
            name: "echo".into(),
            version: String::new(),
        };
        let ready = inference
            .model_ready(GrpcRequest::new(ready))
            .await
            .unwrap();
        assert!(ready.into_inner().ready);
    }
}
