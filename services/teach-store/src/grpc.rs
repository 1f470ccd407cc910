//! `pr3.v1.TeachStore`: decode the request, call the store, encode the answer.

use crate::convert;
use crate::error::TeachError;
use image::ImageFormat;
use pr3_proto::v1 as pb;
use pr3_proto::v1::teach_store_server::TeachStore;
use pr3_store::{ArtifactStore, Database, Recipe, RecipeStore};
use std::sync::Arc;
use tonic::{Request, Response, Status};

pub struct TeachApi {
    pub db: Database,
    pub artifacts: Arc<dyn ArtifactStore>,
}

impl TeachApi {
    /// Every image the recipe names must be stored already: a recipe never points
    /// at nothing.
    fn check_images(&self, recipe: &Recipe) -> Result<(), TeachError> {
        let reference = recipe.reference.iter().map(|r| ("recipe.reference.image_sha256".to_owned(), &r.image_sha256));
        let measurement = recipe
            .measurement
            .iter()
            .filter_map(|v| v.image_sha256.as_ref().map(|sha| ("recipe.measurement.image_sha256".to_owned(), sha)));
        let viewpoints = recipe.viewpoints.iter().enumerate().filter_map(|(i, v)| {
            v.image_sha256.as_ref().map(|sha| (format!("recipe.viewpoints[{i}].image_sha256"), sha))
        });
        for (field, sha256) in reference.chain(measurement).chain(viewpoints) {
            // A malformed hash is the recipe's validation's to name.
            if pr3_store::recipes::is_sha256(sha256) && !self.artifacts.has_blob(sha256) {
                return Err(TeachError::ImageNotStored { field, sha256: sha256.clone() });
            }
        }
        Ok(())
    }
}

fn recipe_of(recipe: &Option<pb::Recipe>) -> Result<Recipe, TeachError> {
    let recipe = recipe.as_ref().ok_or_else(|| TeachError::invalid("recipe", "missing"))?;
    convert::recipe_from(recipe, "recipe")
}

fn expected(revision: u32, field: &str) -> Result<u32, TeachError> {
    if revision == 0 {
        return Err(TeachError::invalid(field, "is 0: give the revision the change was made on (GetRecipe shows it)"));
    }
    Ok(revision)
}

async fn blocking<T: Send + 'static>(
    stage: &'static str,
    work: impl FnOnce() -> Result<T, TeachError> + Send + 'static,
) -> Result<T, TeachError> {
    tokio::task::spawn_blocking(work).await.map_err(|e| TeachError::Worker { stage, message: e.to_string() })?
}

#[tonic::async_trait]
impl TeachStore for TeachApi {
    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().name))]
    async fn create_recipe(
        &self,
        request: Request<pb::CreateRecipeRequest>,
    ) -> Result<Response<pb::CreateRecipeResponse>, Status> {
        let request = request.into_inner();
        let recipe = recipe_of(&request.recipe)?;
        recipe.validate().map_err(TeachError::in_recipe)?;
        self.check_images(&recipe)?;
        let created =
            self.db.create_recipe(&request.name, recipe, &request.change).await.map_err(TeachError::in_recipe)?;
        tracing::info!(revision = created.revision, "recipe created");
        Ok(Response::new(pb::CreateRecipeResponse { revision: Some(convert::revision_to(&created)) }))
    }

    async fn get_recipe(
        &self,
        request: Request<pb::GetRecipeRequest>,
    ) -> Result<Response<pb::GetRecipeResponse>, Status> {
        let request = request.into_inner();
        let revision = (request.revision != 0).then_some(request.revision);
        let found = self.db.recipe(&request.name, revision).await.map_err(TeachError::Store)?;
        tracing::debug!(recipe = %found.name, revision = found.revision, "recipe read");
        Ok(Response::new(pb::GetRecipeResponse { revision: Some(convert::revision_to(&found)) }))
    }

    async fn list_recipes(
        &self,
        _: Request<pb::ListRecipesRequest>,
    ) -> Result<Response<pb::ListRecipesResponse>, Status> {
        let recipes = self.db.list_recipes().await.map_err(TeachError::Store)?;
        Ok(Response::new(pb::ListRecipesResponse { recipes: recipes.iter().map(convert::revision_to).collect() }))
    }

    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().name))]
    async fn update_recipe(
        &self,
        request: Request<pb::UpdateRecipeRequest>,
    ) -> Result<Response<pb::UpdateRecipeResponse>, Status> {
        let request = request.into_inner();
        let expected = expected(request.expected_revision, "expected_revision")?;
        let new = recipe_of(&request.recipe)?;
        let paths = request.update_mask.map(|mask| mask.paths).unwrap_or_default();
        let latest = self.db.recipe(&request.name, None).await.map_err(TeachError::Store)?;
        let merged = convert::merge(latest.recipe, new, &paths)?;
        merged.validate().map_err(TeachError::in_recipe)?;
        self.check_images(&merged)?;
        // The store compares `expected` with the latest revision in the same
        // transaction as the write: a change made on an old revision is refused.
        let updated = self
            .db
            .update_recipe(&request.name, expected, merged, &request.change)
            .await
            .map_err(TeachError::in_recipe)?;
        tracing::info!(revision = updated.revision, fields = ?paths, "recipe updated");
        Ok(Response::new(pb::UpdateRecipeResponse { revision: Some(convert::revision_to(&updated)) }))
    }

    async fn list_recipe_revisions(
        &self,
        request: Request<pb::ListRecipeRevisionsRequest>,
    ) -> Result<Response<pb::ListRecipeRevisionsResponse>, Status> {
        let history = self.db.history(&request.get_ref().name).await.map_err(TeachError::Store)?;
        Ok(Response::new(pb::ListRecipeRevisionsResponse {
            revisions: history.iter().map(convert::revision_to).collect(),
        }))
    }

    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().name, to = request.get_ref().to_revision))]
    async fn rollback_recipe(
        &self,
        request: Request<pb::RollbackRecipeRequest>,
    ) -> Result<Response<pb::RollbackRecipeResponse>, Status> {
        let request = request.into_inner();
        let expected = expected(request.expected_revision, "expected_revision")?;
        let to = expected_to(request.to_revision)?;
        let rolled = self.db.rollback_recipe(&request.name, to, expected).await.map_err(TeachError::Store)?;
        tracing::info!(revision = rolled.revision, "recipe rolled back");
        Ok(Response::new(pb::RollbackRecipeResponse { revision: Some(convert::revision_to(&rolled)) }))
    }

    async fn put_image(&self, request: Request<pb::PutImageRequest>) -> Result<Response<pb::PutImageResponse>, Status> {
        let image = request.into_inner().image.ok_or_else(|| TeachError::invalid("image", "missing"))?;
        let (width, height) = image_size(&image.data)?;
        let artifacts = Arc::clone(&self.artifacts);
        let sha256 = blocking("storing an image", move || Ok(artifacts.put_blob(&image.data)?)).await?;
        Ok(Response::new(pb::PutImageResponse { sha256, width, height }))
    }

    async fn get_image(&self, request: Request<pb::GetImageRequest>) -> Result<Response<pb::GetImageResponse>, Status> {
        let sha256 = request.into_inner().sha256;
        let artifacts = Arc::clone(&self.artifacts);
        let data = blocking("reading an image", move || Ok(artifacts.blob(&sha256)?)).await?;
        let (width, height) = image_size(&data)?;
        let encoding = match image::guess_format(&data) {
            Ok(ImageFormat::Jpeg) => pb::ImageEncoding::Jpeg,
            _ => pb::ImageEncoding::Png,
        };
        Ok(Response::new(pb::GetImageResponse {
            image: Some(pb::Image { data, encoding: encoding as i32, width, height }),
        }))
    }
}

fn expected_to(revision: u32) -> Result<u32, TeachError> {
    if revision == 0 {
        return Err(TeachError::invalid("to_revision", "is 0: name the revision to roll back to"));
    }
    Ok(revision)
}

/// The size a PNG or JPEG's header gives; anything else is refused.
fn image_size(data: &[u8]) -> Result<(u32, u32), TeachError> {
    let invalid = |reason: String| TeachError::invalid("image.data", reason);
    if data.is_empty() {
        return Err(invalid("is empty".into()));
    }
    match image::guess_format(data) {
        Ok(ImageFormat::Png | ImageFormat::Jpeg) => {}
        _ => return Err(invalid("is not a PNG or JPEG image".into())),
    }
    image::ImageReader::new(std::io::Cursor::new(data))
        .with_guessed_format()
        .map_err(|e| invalid(e.to_string()))?
        .into_dimensions()
        .map_err(|e| invalid(format!("unreadable: {e}")))
}
