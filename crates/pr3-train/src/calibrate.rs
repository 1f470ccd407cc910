//! Calibrating the template alignment on the unlabeled images: the parallax
//! gradient of the object (see `pr3_align::fit_parallax`), and the score it
//! typically reaches, below which the window is searched past
//! (`pr3_align::typical_score`).

use crate::progress::{Hooks, TrainEvent};
use crate::TrainError;
use pr3_align::{
    angle_from_asymmetry_for, angle_weight_for, asymmetric_part_height, fit_parallax, reference_offset_from_cells,
    rotation_ambiguity, silhouette_for, typical_score, whole_image_below, AlignConfig, Anchor, ParallaxFit,
    ParallaxModel, ReferenceFit, SceneHeights, Template,
};
use pr3_synth::dataset::read_image;
use pr3_synth::Dataset;
use std::time::Instant;

/// The data set's annotated view as a template; fails before any training when it
/// cannot be aligned (an object too small, say).
pub fn template_for(dataset: &Dataset, cfg: &AlignConfig) -> Result<Template, TrainError> {
    Template::new(&dataset.image.to_rgb8(), &dataset.mask, dataset.annotated_pose(), dataset.meta.symmetry_order, cfg)
        .map_err(|what| TrainError::Invalid(format!("{}: {what}", dataset.root.join("annotated/mask.png").display())))
}

/// `cfg` with what depends on how nearly the annotated view matches itself turned
/// (`pr3_align::rotation_ambiguity`): with `auto_weight` its angle weight
/// (`pr3_align::angle_weight_for`), and whether the asymmetric part decides the
/// angle (`pr3_align::angle_from_asymmetry_for`) unless `part` says; prints what it
/// found.
pub fn view_dependent_alignment(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    cfg: &AlignConfig,
    auto_weight: bool,
    part: Option<bool>,
) -> Result<AlignConfig, TrainError> {
    if let (false, Some(angle_from_asymmetry)) = (auto_weight, part) {
        return Ok(AlignConfig { angle_from_asymmetry, ..*cfg });
    }
    let plain =
        AlignConfig { angle_weight: 0.0, angle_from_asymmetry: false, parallax: ParallaxModel::default(), ..*cfg };
    let template = template_for(dataset, &plain)?;
    let ambiguity = rotation_ambiguity(&template, &dataset.image.to_rgb8(), &plain);
    let angle_weight = if auto_weight { angle_weight_for(&ambiguity) } else { cfg.angle_weight };
    let angle_from_asymmetry = part.unwrap_or_else(|| angle_from_asymmetry_for(&ambiguity));
    let has_part = template.asymmetric().is_some();
    hooks.note(format!(
        "alignment: the annotated view matches itself turned {:.0}° with ZNCC {:.3}: angle weight {angle_weight:.3}{}",
        ambiguity.angle_off_deg,
        ambiguity.score,
        match (angle_from_asymmetry, has_part) {
            (true, true) => ", the angle decided by the part that breaks its symmetry",
            (true, false) => ", but no part breaks its silhouette's symmetry: the angle from the whole view",
            (false, _) => "",
        }
    ));
    Ok(AlignConfig { angle_weight, angle_from_asymmetry, ..*cfg })
}

/// Fits the parallax on up to `max_images` unlabeled images, spread over the set,
/// and, with `offset` and where dataset.json gives the scene's heights, its offset
/// (`pr3_align::fit_reference_offset`); returns `cfg` with it, reporting its progress and findings to `hooks`.
/// Where the asymmetric part decides the angle, also that part's height (`part_height`);
/// and the score under which the whole image is searched, from the object's typical
/// score on the same images.
pub fn calibrate_parallax(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    template: &Template,
    cfg: &AlignConfig,
    max_images: usize,
    offset: bool,
) -> Result<(AlignConfig, Option<ParallaxFit>), TrainError> {
    let cfg = &AlignConfig {
        parallax: ParallaxModel { asymmetric_offset: part_height(hooks, dataset, template, cfg)?, ..cfg.parallax },
        ..*cfg
    };
    let paths = &dataset.unlabeled;
    if paths.is_empty() || max_images == 0 {
        return Ok((*cfg, None));
    }
    let stride = paths.len().div_ceil(max_images);
    let images =
        paths.iter().step_by(stride).map(|p| Ok(read_image(p)?.to_rgb8())).collect::<Result<Vec<_>, TrainError>>()?;
    let started = Instant::now();
    let fit = fit_parallax(template, &images, cfg, |done, total| {
        hooks.progress.report(TrainEvent::Calibrating { done, total })
    });
    hooks.cancel.check()?;
    let source = match &fit.plane {
        None => format!(
            "the score's peak: {} template cells with a height ({} clear), too few for a plane",
            fit.cells.len(),
            fit.cells.iter().filter(|c| c.is_clear()).count()
        ),
        Some(plane) => {
            let through = if plane.cells == plane.clear {
                format!("{} clear", plane.clear)
            } else {
                format!("{} ({} clear)", plane.cells, plane.clear)
            };
            format!(
                "the plane through {through} template cells, measured {} times; the score's peak ({:.2e}, {:.2e})",
                fit.rounds + 1,
                fit.score_peak[0],
                fit.score_peak[1]
            )
        }
    };
    hooks.note(format!(
        "parallax: gamma ({:.2e}, {:.2e}) per px from {}/{} images ({source}), \
         mean ZNCC of the object's pixels {:.4} -> {:.4}, {:.0} s",
        fit.model.gamma[0],
        fit.model.gamma[1],
        fit.used,
        fit.given,
        fit.score_flat,
        fit.score_fitted,
        started.elapsed().as_secs_f64()
    ));
    let reference = if offset {
        fit_offset(hooks, dataset, &fit)?
    } else {
        hooks.note("parallax: no offset (switched off)");
        None
    };
    let model = match &reference {
        Some((_, model)) => ParallaxModel { asymmetric_offset: cfg.parallax.asymmetric_offset, ..*model },
        None => ParallaxModel { asymmetric_offset: cfg.parallax.asymmetric_offset, ..fit.model },
    };
    let reference = reference.map(|(r, _)| r);
    let cfg = AlignConfig { parallax: model, ..*cfg };
    // What the object scores where it is seen, with the model just fitted: a window
    // whose best falls well short of it is searched past (`pr3_align::typical_score`).
    let started = Instant::now();
    let typical_score = typical_score(&template.clone().with_parallax(model), &images, &cfg);
    hooks.cancel.check()?;
    let cfg = match typical_score {
        Some(typical) => {
            let below = whole_image_below(typical, &cfg.accept);
            hooks.note(format!(
                "alignment: the object's median score over the whole of {} unlabeled images {typical:.3}: \
                 the whole image is searched where the window's best scores under {below:.3} ({:.0} s)",
                images.len(),
                started.elapsed().as_secs_f64()
            ));
            AlignConfig { global_below: Some(below), ..cfg }
        }
        None => cfg,
    };
    Ok((cfg, Some(ParallaxFit { model, reference, typical_score, ..fit })))
}

/// The parallax offset for `fit` from the scene's heights, and with it where the
/// outline stands (`pr3_align::silhouette_for`), reported; `None`, and why, where
/// there is none to fit.
fn fit_offset(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    fit: &ParallaxFit,
) -> Result<Option<(ReferenceFit, ParallaxModel)>, TrainError> {
    let Some(heights) = scene_heights(dataset)? else {
        hooks.note(
            "parallax: no offset (dataset.json gives no camera height, object height and reference point height): \
             off the optical axis a tall object is found displaced outward",
        );
        return Ok(None);
    };
    let Some(r) = reference_offset_from_cells(&fit.cells, fit.cells_tried, &heights) else {
        hooks.note("parallax: no offset (no template cell's height could be fitted)");
        return Ok(None);
    };
    let anchor = match r.anchor {
        Anchor::Top => "the fitted cells one face, at the object's top",
        Anchor::Middle => "the fitted cells spread over the body, midway between platform and top",
    };
    hooks.note(format!(
        "parallax: offset {:.4}, {anchor} ({}/{} template cells fitted, {:.4} to {:.4}; \
         object top {:.4}, platform {:.4} from the reference point)",
        r.offset, r.cells_used, r.cells, r.lowest_cell, r.highest_cell, r.top_parallax, r.platform_parallax
    ));
    let silhouette = silhouette_for(&r);
    if let Some(s) = silhouette {
        hooks.note(format!(
            "parallax: the outline facing away from the image centre at the face's height, the object's top ({:.4})",
            s.outward
        ));
    }
    let model = ParallaxModel { offset: r.offset, silhouette, ..fit.model };
    Ok(Some((r, model)))
}

/// Where the alignment decides the angle from the template's asymmetric part: that
/// part's parallax height from the annotated keypoints on it and their heights in
/// dataset.json (`pr3_align::asymmetric_part_height`), reported; `None`, and why,
/// where there is none.
fn part_height(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    template: &Template,
    cfg: &AlignConfig,
) -> Result<Option<f64>, TrainError> {
    if !cfg.angle_from_asymmetry {
        return Ok(None);
    }
    let Some(heights) = scene_heights(dataset)? else {
        hooks.note("alignment: the asymmetric part follows the parallax model (dataset.json gives no scene heights)");
        return Ok(None);
    };
    let keypoints: Vec<([f64; 2], f64)> = dataset
        .label
        .keypoints
        .iter()
        .zip(&dataset.meta.keypoint_heights_m)
        .filter_map(|(&uv, z)| z.map(|z| (uv, z)))
        .collect();
    let height = asymmetric_part_height(template, &keypoints, &heights);
    match height {
        Some(h) => hooks.note(format!("alignment: the angle from the asymmetric part, its parallax height {h:.4} from the keypoints on it")),
        None => hooks.note("alignment: the angle from the asymmetric part, which follows the parallax model (no keypoint with a height in dataset.json lies on it)"),
    }
    Ok(height)
}

/// The scene's heights from the data set's `dataset.json`, when it gives all three.
fn scene_heights(dataset: &Dataset) -> Result<Option<SceneHeights>, TrainError> {
    let meta = &dataset.meta;
    let (Some(camera), Some(object_top_m), Some(reference_m)) =
        (meta.camera, meta.object_height_m, meta.reference_height_m)
    else {
        return Ok(None);
    };
    let heights = SceneHeights { camera_m: camera.height_m, object_top_m, reference_m };
    heights
        .check()
        .map_err(|what| TrainError::Invalid(format!("{}: {what}", dataset.root.join("dataset.json").display())))?;
    Ok(Some(heights))
}
