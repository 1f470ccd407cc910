//! [`RecipeStore`] on a [`Database`]: the same statements on Postgres and SQLite.

use crate::recipes::{Recipe, RecipeRevision, RecipeStore};
use crate::registry::validate_name;
use crate::sql_registry::now_ms;
use crate::{Database, StoreError};
use sqlx::any::AnyRow;
use sqlx::Row;

const COLUMNS: &str = "recipe, revision, change, content_json, created_at_ms";

fn revision_from_row(row: &AnyRow) -> Result<RecipeRevision, StoreError> {
    let sql_error = |e| StoreError::from_sqlx("reading a recipe revision", e);
    let name: String = row.try_get("recipe").map_err(sql_error)?;
    let revision = row.try_get::<i64, _>("revision").map_err(sql_error)? as u32;
    let content: String = row.try_get("content_json").map_err(sql_error)?;
    // Written by this code from a validated recipe: a row that does not parse is
    // damage (or a newer schema), not a caller's mistake.
    let recipe = serde_json::from_str(&content).map_err(|e| StoreError::Internal {
        context: format!("recipe {name}@{revision} in the database is not a recipe this version reads"),
        source: Box::new(e),
    })?;
    Ok(RecipeRevision {
        name,
        revision,
        change: row.try_get("change").map_err(sql_error)?,
        recipe,
        created_at_ms: row.try_get("created_at_ms").map_err(sql_error)?,
    })
}

fn not_found(name: &str, revision: Option<u32>) -> StoreError {
    match revision {
        Some(r) => StoreError::NotFound { kind: "recipe revision", name: format!("{name}@{r}") },
        None => StoreError::NotFound { kind: "recipe", name: name.into() },
    }
}

/// The change text, checked: it is what an operator reads in the history.
fn validate_change(change: &str) -> Result<(), StoreError> {
    if change.len() > 1000 {
        return Err(StoreError::Invalid { field: "change", reason: format!("{} bytes: at most 1000", change.len()) });
    }
    Ok(())
}

impl Database {
    async fn insert_recipe_revision<'c>(
        &self,
        tx: &mut sqlx::Transaction<'c, sqlx::Any>,
        revision: &RecipeRevision,
    ) -> Result<(), StoreError> {
        let content = serde_json::to_string(&revision.recipe)
            .map_err(|e| StoreError::Internal { context: "encoding a recipe".into(), source: Box::new(e) })?;
        sqlx::query(&self.sql(&format!("INSERT INTO recipe_revisions ({COLUMNS}) VALUES ($1, $2, $3, $4, $5)")))
            .bind(&revision.name)
            .bind(revision.revision as i64)
            .bind(&revision.change)
            .bind(content)
            .bind(revision.created_at_ms)
            .execute(&mut **tx)
            .await
            .map_err(|e| StoreError::from_sqlx("writing a recipe revision", e))
            .map(drop)
    }
}

#[async_trait::async_trait]
impl RecipeStore for Database {
    async fn create_recipe(&self, name: &str, recipe: Recipe, change: &str) -> Result<RecipeRevision, StoreError> {
        validate_name("name", name)?;
        validate_change(change)?;
        recipe.validate()?;
        let sql_error = |e| StoreError::from_sqlx("creating a recipe", e);
        let now = now_ms();
        let mut tx = self.pool().begin().await.map_err(sql_error)?;
        let created = self.create_versioned(&mut tx, "recipes", name, now).await.map_err(sql_error)?;
        if !created {
            return Err(StoreError::AlreadyExists {
                kind: "recipe",
                name: name.into(),
                detail: "change it with UpdateRecipe, giving the revision it is made on".into(),
            });
        }
        let revision = RecipeRevision {
            name: name.into(),
            revision: 1,
            change: if change.is_empty() { "created".into() } else { change.into() },
            recipe,
            created_at_ms: now,
        };
        self.insert_recipe_revision(&mut tx, &revision).await?;
        tx.commit().await.map_err(sql_error)?;
        Ok(revision)
    }

    async fn recipe(&self, name: &str, revision: Option<u32>) -> Result<RecipeRevision, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("reading a recipe", e);
        let row = self
            .revision_row(COLUMNS, "recipe_revisions", "recipe", "recipes", name, revision)
            .await
            .map_err(sql_error)?
            .ok_or_else(|| not_found(name, revision))?;
        revision_from_row(&row)
    }

    async fn list_recipes(&self) -> Result<Vec<RecipeRevision>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {COLUMNS} FROM recipe_revisions \
             WHERE (recipe, revision) IN (SELECT name, latest_revision FROM recipes) ORDER BY recipe"
        ))
        .fetch_all(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("listing recipes", e))?;
        rows.iter().map(revision_from_row).collect()
    }

    async fn history(&self, name: &str) -> Result<Vec<RecipeRevision>, StoreError> {
        let rows = sqlx::query(
            &self.sql(&format!("SELECT {COLUMNS} FROM recipe_revisions WHERE recipe = $1 ORDER BY revision")),
        )
        .bind(name)
        .fetch_all(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("reading a recipe's history", e))?;
        if rows.is_empty() {
            return Err(not_found(name, None));
        }
        rows.iter().map(revision_from_row).collect()
    }

    async fn update_recipe(
        &self,
        name: &str,
        expected: u32,
        recipe: Recipe,
        change: &str,
    ) -> Result<RecipeRevision, StoreError> {
        validate_change(change)?;
        recipe.validate()?;
        let sql_error = |e| StoreError::from_sqlx("updating a recipe", e);
        let mut tx = self.pool().begin().await.map_err(sql_error)?;
        let moved = self.advance_revision(&mut tx, "recipes", name, expected).await.map_err(sql_error)?;
        if !moved {
            drop(tx);
            let latest = self.recipe(name, None).await?;
            return Err(StoreError::Conflict(format!(
                "recipe {name} is at revision {}, the change was made on revision {expected}: \
                 read it again and send the change on the latest revision",
                latest.revision
            )));
        }
        let revision = RecipeRevision {
            name: name.into(),
            revision: expected + 1,
            change: if change.is_empty() { "updated".into() } else { change.into() },
            recipe,
            created_at_ms: now_ms(),
        };
        self.insert_recipe_revision(&mut tx, &revision).await?;
        tx.commit().await.map_err(sql_error)?;
        Ok(revision)
    }
}
