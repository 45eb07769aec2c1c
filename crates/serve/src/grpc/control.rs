//! Model control on gRPC: `RepositoryIndex`, `RepositoryModelLoad` and `RepositoryModelUnload`
//! of `inference.GRPCInferenceService`, behind the admin key (D-serve-15), as REST's
//! ([`crate::http::control`]).

use std::sync::Arc;

use tonic::Status;
use tonic::metadata::MetadataMap;

use super::oip::pb;
use crate::auth::Access;
use crate::error::NO_ADMIN_KEY;
use crate::service::Service;

/// The admin key check of the gRPC repository calls (the service's interceptor admits any
/// inference key).
fn authorize_grpc(access: &Access, metadata: &MetadataMap) -> Result<(), Status> {
    let presented = metadata.get("authorization").and_then(|v| v.to_str().ok());
    if access.admits_control(presented) {
        Ok(())
    } else {
        Err(NO_ADMIN_KEY.into())
    }
}

/// `RepositoryIndex`.
pub async fn grpc_index(
    service: &Arc<Service>,
    access: &Access,
    metadata: &MetadataMap,
    request: pb::RepositoryIndexRequest,
) -> Result<pb::RepositoryIndexResponse, Status> {
    authorize_grpc(access, metadata)?;
    let rows = service.index(request.ready).await?;
    Ok(pb::RepositoryIndexResponse {
        models: rows
            .into_iter()
            .map(|r| pb::repository_index_response::ModelIndex {
                name: r.name,
                version: r.version.unwrap_or_default(),
                state: r.state.as_str().into(),
                reason: r.reason.unwrap_or_default(),
            })
            .collect(),
    })
}

/// A load or unload request of gRPC: the model and the names of its parameters.
pub trait RepositoryChange {
    /// The model's name and the parameters' names.
    fn into_parts(self) -> (String, Vec<String>);
}

impl RepositoryChange for pb::RepositoryModelLoadRequest {
    fn into_parts(self) -> (String, Vec<String>) {
        (self.model_name, self.parameters.into_keys().collect())
    }
}

impl RepositoryChange for pb::RepositoryModelUnloadRequest {
    fn into_parts(self) -> (String, Vec<String>) {
        (self.model_name, self.parameters.into_keys().collect())
    }
}

/// `RepositoryModelLoad` (`load`) and `RepositoryModelUnload`.
pub async fn grpc_change(
    service: &Arc<Service>,
    access: &Access,
    request: tonic::Request<impl RepositoryChange>,
    load: bool,
) -> Result<(), Status> {
    authorize_grpc(access, request.metadata())?;
    let (name, parameters) = request.into_inner().into_parts();
    service.change_model(name, &parameters, load).await?;
    Ok(())
}
