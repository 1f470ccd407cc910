//! [`DatasetStore`] on a [`Database`]: the same statements on Postgres and SQLite.

use crate::datasets::{DatasetContents, DatasetRevision, DatasetStore, NewRevision};
use crate::registry::validate_name;
use crate::sql_registry::now_ms;
use crate::{Database, StoreError};
use sqlx::any::AnyRow;
use sqlx::Row;

const COLUMNS: &str = "dataset, revision, change, has_annotation, has_background, has_facts, unlabeled_images, \
                       width, height, created_at_ms";

fn revision_from_row(row: &AnyRow) -> Result<DatasetRevision, sqlx::Error> {
    let flag = |column: &str| row.try_get::<i64, _>(column).map(|v| v != 0);
    Ok(DatasetRevision {
        dataset: row.try_get("dataset")?,
        revision: row.try_get::<i64, _>("revision")? as u32,
        change: row.try_get("change")?,
        contents: DatasetContents {
            has_annotation: flag("has_annotation")?,
            has_background: flag("has_background")?,
            has_facts: flag("has_facts")?,
            unlabeled_images: row.try_get::<i64, _>("unlabeled_images")? as u32,
            width: row.try_get::<i64, _>("width")? as u32,
            height: row.try_get::<i64, _>("height")? as u32,
        },
        created_at_ms: row.try_get("created_at_ms")?,
    })
}

fn not_found(dataset: &str, revision: Option<u32>) -> StoreError {
    match revision {
        Some(r) => StoreError::NotFound { kind: "data set revision", name: format!("{dataset}@{r}") },
        None => StoreError::NotFound { kind: "data set", name: dataset.into() },
    }
}

impl Database {
    async fn insert_revision<'c>(
        &self,
        tx: &mut sqlx::Transaction<'c, sqlx::Any>,
        revision: &DatasetRevision,
    ) -> Result<(), sqlx::Error> {
        let c = &revision.contents;
        sqlx::query(&self.sql(&format!(
            "INSERT INTO dataset_revisions ({COLUMNS}) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)"
        )))
        .bind(&revision.dataset)
        .bind(revision.revision as i64)
        .bind(&revision.change)
        .bind(c.has_annotation as i64)
        .bind(c.has_background as i64)
        .bind(c.has_facts as i64)
        .bind(c.unlabeled_images as i64)
        .bind(c.width as i64)
        .bind(c.height as i64)
        .bind(revision.created_at_ms)
        .execute(&mut **tx)
        .await
        .map(drop)
    }
}

#[async_trait::async_trait]
impl DatasetStore for Database {
    async fn create_dataset(&self, name: &str) -> Result<DatasetRevision, StoreError> {
        validate_name("name", name)?;
        let sql_error = |e| StoreError::from_sqlx("creating a data set", e);
        let now = now_ms();
        let mut tx = self.pool().begin().await.map_err(sql_error)?;
        let created = self.create_versioned(&mut tx, "datasets", name, now).await.map_err(sql_error)?;
        if !created {
            return Err(StoreError::AlreadyExists {
                kind: "data set",
                name: name.into(),
                detail: "change it with SetAnnotation, SetBackground, SetFacts or AddUnlabeledImages".into(),
            });
        }
        let revision = DatasetRevision {
            dataset: name.into(),
            revision: 1,
            change: "created".into(),
            contents: DatasetContents::default(),
            created_at_ms: now,
        };
        self.insert_revision(&mut tx, &revision).await.map_err(sql_error)?;
        tx.commit().await.map_err(sql_error)?;
        Ok(revision)
    }

    async fn revision(&self, dataset: &str, revision: Option<u32>) -> Result<DatasetRevision, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("reading a data set revision", e);
        let row = self
            .revision_row(COLUMNS, "dataset_revisions", "dataset", "datasets", dataset, revision)
            .await
            .map_err(sql_error)?
            .ok_or_else(|| not_found(dataset, revision))?;
        revision_from_row(&row).map_err(sql_error)
    }

    async fn list_datasets(&self) -> Result<Vec<DatasetRevision>, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("listing data sets", e);
        let rows = sqlx::query(&format!(
            "SELECT {COLUMNS} FROM dataset_revisions \
             WHERE (dataset, revision) IN (SELECT name, latest_revision FROM datasets) ORDER BY dataset"
        ))
        .fetch_all(self.pool())
        .await
        .map_err(sql_error)?;
        rows.iter().map(|row| revision_from_row(row).map_err(sql_error)).collect()
    }

    async fn add_revision(&self, new: NewRevision) -> Result<DatasetRevision, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("adding a data set revision", e);
        let mut tx = self.pool().begin().await.map_err(sql_error)?;
        let moved = self.advance_revision(&mut tx, "datasets", &new.dataset, new.parent).await.map_err(sql_error)?;
        if !moved {
            drop(tx);
            let latest = self.revision(&new.dataset, None).await?;
            return Err(StoreError::Conflict(format!(
                "data set {} changed while this change was made (now at revision {}, the change was made on {}): \
                 send it again",
                new.dataset, latest.revision, new.parent
            )));
        }
        let revision = DatasetRevision {
            dataset: new.dataset,
            revision: new.parent + 1,
            change: new.change,
            contents: new.contents,
            created_at_ms: now_ms(),
        };
        self.insert_revision(&mut tx, &revision).await.map_err(sql_error)?;
        tx.commit().await.map_err(sql_error)?;
        Ok(revision)
    }
}
