//! `pr3.v1.ModelRegistry`: decode the request, call the registry-backed models,
//! encode the answer.

use crate::error::PoseError;
use crate::models::ModelSelector;
use crate::serving::Models;
use pr3_proto::v1 as proto;
use pr3_proto::v1::model_registry_server::ModelRegistry as RegistryApi;
use pr3_store::ModelRegistry;
use std::path::Path;
use std::sync::Arc;
use tonic::{Request, Response, Status};

pub struct Registry {
    models: Arc<Models>,
}

impl Registry {
    pub fn new(models: Arc<Models>) -> Self {
        Self { models }
    }

    fn version_to_proto(&self, version: pr3_store::ModelVersion) -> proto::ModelVersion {
        let served = self.models.table.contains(&version.name, version.version);
        crate::convert::model_version_to_proto(version, served)
    }
}

fn required<'a>(field: &'static str, value: &'a str) -> Result<&'a str, PoseError> {
    if value.is_empty() {
        return Err(PoseError::InvalidField { field, reason: "is empty".into() });
    }
    Ok(value)
}

fn optional(name: &str) -> Option<&str> {
    (!name.is_empty()).then_some(name)
}

#[tonic::async_trait]
impl RegistryApi for Registry {
    async fn list_models(
        &self,
        request: Request<proto::ListModelsRequest>,
    ) -> Result<Response<proto::ListModelsResponse>, Status> {
        let name = request.into_inner().name;
        let versions = self.models.registry().list(optional(&name)).await.map_err(PoseError::from)?;
        let models = versions.into_iter().map(|v| self.version_to_proto(v)).collect();
        Ok(Response::new(proto::ListModelsResponse { models }))
    }

    async fn get_model(
        &self,
        request: Request<proto::GetModelRequest>,
    ) -> Result<Response<proto::GetModelResponse>, Status> {
        let asked = request.into_inner().model;
        let registry = self.models.registry();
        let (name, version) = match ModelSelector::parse(required("model", &asked)?)? {
            ModelSelector::Version(name, version) => (name, version),
            ModelSelector::Alias(name, alias) => {
                let version = registry.get_alias(&name, &alias).await.map_err(PoseError::from)?.version;
                (name, version)
            }
            ModelSelector::Newest(_) => {
                return Err(PoseError::InvalidField {
                    field: "model",
                    reason: format!("{asked:?}: name a version or an alias, NAME@VERSION or NAME@ALIAS"),
                }
                .into())
            }
        };
        let version = registry.get(&name, version).await.map_err(PoseError::from)?;
        Ok(Response::new(proto::GetModelResponse { model: Some(self.version_to_proto(version)) }))
    }

    async fn register_model(
        &self,
        request: Request<proto::RegisterModelRequest>,
    ) -> Result<Response<proto::RegisterModelResponse>, Status> {
        let request = request.into_inner();
        let folder = required("folder", &request.folder)?;
        let registered = self.models.register_folder(required("name", &request.name)?, Path::new(folder)).await?;
        Ok(Response::new(proto::RegisterModelResponse {
            model: Some(self.version_to_proto(registered.version)),
            created: registered.created,
        }))
    }

    async fn delete_model(
        &self,
        request: Request<proto::DeleteModelRequest>,
    ) -> Result<Response<proto::DeleteModelResponse>, Status> {
        let request = request.into_inner();
        self.models.delete(required("name", &request.name)?, request.version).await?;
        Ok(Response::new(proto::DeleteModelResponse {}))
    }

    async fn set_alias(
        &self,
        request: Request<proto::SetAliasRequest>,
    ) -> Result<Response<proto::SetAliasResponse>, Status> {
        let request = request.into_inner();
        let alias = self
            .models
            .set_alias(required("name", &request.name)?, required("alias", &request.alias)?, request.version)
            .await?;
        Ok(Response::new(proto::SetAliasResponse { alias: Some(crate::convert::alias_to_proto(alias)) }))
    }

    async fn get_alias(
        &self,
        request: Request<proto::GetAliasRequest>,
    ) -> Result<Response<proto::GetAliasResponse>, Status> {
        let request = request.into_inner();
        let alias = self
            .models
            .registry()
            .get_alias(required("name", &request.name)?, required("alias", &request.alias)?)
            .await
            .map_err(PoseError::from)?;
        Ok(Response::new(proto::GetAliasResponse { alias: Some(crate::convert::alias_to_proto(alias)) }))
    }

    async fn list_aliases(
        &self,
        request: Request<proto::ListAliasesRequest>,
    ) -> Result<Response<proto::ListAliasesResponse>, Status> {
        let name = request.into_inner().name;
        let aliases = self.models.registry().list_aliases(optional(&name)).await.map_err(PoseError::from)?;
        Ok(Response::new(proto::ListAliasesResponse {
            aliases: aliases.into_iter().map(crate::convert::alias_to_proto).collect(),
        }))
    }

    async fn delete_alias(
        &self,
        request: Request<proto::DeleteAliasRequest>,
    ) -> Result<Response<proto::DeleteAliasResponse>, Status> {
        let request = request.into_inner();
        self.models.delete_alias(required("name", &request.name)?, required("alias", &request.alias)?).await?;
        Ok(Response::new(proto::DeleteAliasResponse {}))
    }
}
