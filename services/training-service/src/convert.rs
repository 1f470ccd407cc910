//! Between the wire (prost types) and the domain: the only module that touches both.

use crate::progress::{JobProgress, Validation};
use crate::request::Options;
use pr3_grpc::time::timestamp;
use pr3_proto::v1 as pb;
use pr3_store::{DatasetRevision, JobRecord, JobState};

pub fn revision(r: &DatasetRevision) -> pb::DatasetRevision {
    let c = &r.contents;
    pb::DatasetRevision {
        dataset: r.dataset.clone(),
        revision: r.revision,
        change: r.change.clone(),
        created_at: Some(timestamp(r.created_at_ms)),
        has_annotation: c.has_annotation,
        has_background: c.has_background,
        has_facts: c.has_facts,
        unlabeled_images: c.unlabeled_images,
        width: c.width,
        height: c.height,
        missing: c.missing().into_iter().map(String::from).collect(),
    }
}

pub fn options_from(o: Option<pb::TrainingOptions>) -> Options {
    let o = o.unwrap_or_default();
    Options {
        preset: o.preset,
        seed: o.seed,
        epochs: o.epochs,
        finetune_epochs: o.finetune_epochs,
        samples_per_epoch: o.samples_per_epoch,
        val_samples: o.val_samples,
        finetune_samples: o.finetune_samples,
        parallax_images: o.parallax_images,
        no_ssf: o.no_ssf,
        heading_steps: o.heading_steps,
        no_heading: o.no_heading,
    }
}

fn options_to(o: &Options) -> pb::TrainingOptions {
    pb::TrainingOptions {
        preset: o.preset.clone(),
        seed: o.seed,
        epochs: o.epochs,
        finetune_epochs: o.finetune_epochs,
        samples_per_epoch: o.samples_per_epoch,
        val_samples: o.val_samples,
        finetune_samples: o.finetune_samples,
        parallax_images: o.parallax_images,
        no_ssf: o.no_ssf,
        heading_steps: o.heading_steps,
        no_heading: o.no_heading,
    }
}

fn state(s: JobState) -> pb::JobState {
    match s {
        JobState::Queued => pb::JobState::Queued,
        JobState::Running => pb::JobState::Running,
        JobState::Succeeded => pb::JobState::Succeeded,
        JobState::Failed => pb::JobState::Failed,
        JobState::Cancelled => pb::JobState::Cancelled,
        JobState::Interrupted => pb::JobState::Interrupted,
    }
}

pub fn job(r: &JobRecord) -> pb::Job {
    // Both were written by this service; an unreadable one (an older version's)
    // shows as absent rather than failing the call.
    let options = crate::request::JobRequest::from_json(&r.request_json).map(|q| options_to(&q.options)).ok();
    let progress = serde_json::from_str::<JobProgress>(&r.progress_json).ok().map(|p| pb::JobProgress {
        stage: p.stage,
        epoch: p.epoch,
        epochs: p.epochs,
        step: p.step,
        steps: p.steps,
        mean_loss: p.mean_loss,
        epoch_losses: p.epoch_losses,
        elapsed_s: p.elapsed_s,
        eta_s: p.eta_s,
        note: p.note,
    });
    let validation = serde_json::from_str::<Validation>(&r.validation_json).ok().map(|v| pb::ValidationMetrics {
        ape_px: v.ape_px,
        aae_deg: v.aae_deg,
        sr_percent: v.sr_percent,
    });
    pb::Job {
        id: r.id.clone(),
        dataset: r.dataset.clone(),
        revision: r.revision,
        model_name: r.model_name.clone(),
        options,
        state: state(r.state) as i32,
        progress,
        validation,
        error: r.error.clone(),
        model: r.model.clone(),
        idempotency_key: r.idempotency_key.clone().unwrap_or_default(),
        created_at: Some(timestamp(r.created_at_ms)),
        started_at: r.started_at_ms.map(timestamp),
        finished_at: r.finished_at_ms.map(timestamp),
        attempts: r.attempts,
    }
}

/// google.protobuf.Struct as JSON.
pub fn struct_to_json(s: prost_types::Struct) -> serde_json::Value {
    serde_json::Value::Object(s.fields.into_iter().map(|(k, v)| (k, value_to_json(v))).collect())
}

fn value_to_json(v: prost_types::Value) -> serde_json::Value {
    use prost_types::value::Kind;
    match v.kind {
        None | Some(Kind::NullValue(_)) => serde_json::Value::Null,
        // Struct numbers are all doubles; dataset.json's counts (symmetry_order) must
        // read back as the integers they were.
        Some(Kind::NumberValue(n)) if n.fract() == 0.0 && n.abs() < 9.0e15 => (n as i64).into(),
        Some(Kind::NumberValue(n)) => serde_json::Number::from_f64(n).map_or(serde_json::Value::Null, Into::into),
        Some(Kind::StringValue(s)) => s.into(),
        Some(Kind::BoolValue(b)) => b.into(),
        Some(Kind::StructValue(s)) => struct_to_json(s),
        Some(Kind::ListValue(l)) => l.values.into_iter().map(value_to_json).collect(),
    }
}

/// A JSON object as a google.protobuf.Struct (what grpcurl builds from JSON text);
/// `None` when `json` is not an object.
pub fn json_to_struct(json: &serde_json::Value) -> Option<prost_types::Struct> {
    match json_to_value(json).kind {
        Some(prost_types::value::Kind::StructValue(s)) => Some(s),
        _ => None,
    }
}

fn json_to_value(j: &serde_json::Value) -> prost_types::Value {
    use prost_types::value::Kind;
    let kind = match j {
        serde_json::Value::Null => Kind::NullValue(0),
        serde_json::Value::Bool(b) => Kind::BoolValue(*b),
        serde_json::Value::Number(n) => Kind::NumberValue(n.as_f64().unwrap()),
        serde_json::Value::String(s) => Kind::StringValue(s.clone()),
        serde_json::Value::Array(a) => {
            Kind::ListValue(prost_types::ListValue { values: a.iter().map(json_to_value).collect() })
        }
        serde_json::Value::Object(o) => Kind::StructValue(prost_types::Struct {
            fields: o.iter().map(|(k, v)| (k.clone(), json_to_value(v))).collect(),
        }),
    };
    prost_types::Value { kind: Some(kind) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_struct_becomes_the_json_it_was_written_from() {
        let json = serde_json::json!({"symmetry_order": 2, "keypoints": [{"name": "tip", "object_frame_m": [0.1, 0, 0.02]}], "name": "jenga", "x": null, "ok": true});
        let wire = json_to_struct(&json).unwrap();
        let back = struct_to_json(wire);
        assert_eq!(back["keypoints"][0]["object_frame_m"][0], 0.1);
        assert_eq!(back["symmetry_order"].as_u64(), Some(2), "counts stay integers");
        assert_eq!(
            (back["name"].as_str(), back["ok"].as_bool(), back["x"].is_null()),
            (Some("jenga"), Some(true), true)
        );
    }
}
