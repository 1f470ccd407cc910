//! Learning the parallax gradient γ of [`Template::with_parallax`] from unlabeled
//! images.
//!
//! No labels are needed. Each image is aligned once without parallax (the whole
//! image searched), images where that fit is poor are dropped, and γ is first
//! moved to the peak of the mean ZNCC of a local re-alignment of every kept
//! image: a wrong γ bends the template against what the camera sees. From the
//! poses aligned with that γ, each cell of the template then gets its own height
//! ([`crate::cell_heights`]), and γ is the plane through them
//! ([`crate::plane_through_cells`]): the score's peak bends the whole interior at
//! once and overshoots the gradient that sets the angle right; the parts' own
//! heights less so, and less again when measured once more at poses aligned with
//! their own plane, for a few rounds.

use crate::search::{align, align_over_whole_image, AlignConfig, AngleSearch};
use crate::template::{ParallaxModel, Template};
use image::RgbImage;
use pr3_types::ImagePose;
use serde::{Deserialize, Serialize};

/// Images whose first alignment scores below this are not used: the object may be
/// hidden or the match wrong.
const MIN_SCORE: f64 = 0.5;
/// The γ grid: ±GRID steps on each axis, a step being a height change of
/// GRID_HEIGHT_STEP × the camera height across the object's extent (so ±9 %, more
/// than any object standing in the view of a top camera has).
const GRID: i32 = 3;
const GRID_HEIGHT_STEP: f64 = 0.03;
/// Rounds of aligning the images again with the cells' plane and measuring the
/// cells anew. A cell's height is measured at poses aligned with some γ, and where
/// the direction from the image centre runs across the object a small turn of the
/// pose takes up part of that γ's error, so the plane comes out between the truth
/// and the γ it was measured under (the score's peak, which overshoots): measured
/// again under its own plane it moves toward the gradient that needs no turn. On
/// the dev objects' val splits the plane moves < 1 % after the second round (the
/// duck's ±5 %, its 8 cells' noise); shape_a's correct angles 0.28 -> 0.22° with
/// the rounds (bench/RESULTS.md, session 23).
const PLANE_ROUNDS: usize = 4;

/// What [`fit_parallax`] found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParallaxFit {
    pub model: ParallaxModel,
    /// The γ at the peak of the interior's mean score, under which the cells'
    /// heights were first measured.
    #[serde(default)]
    pub score_peak: [f64; 2],
    /// Images used (first alignment score ≥ 0.5) of those given.
    pub used: usize,
    pub given: usize,
    /// Mean ZNCC of the object's own pixels (the interior template the fit
    /// maximises: no outline ring, one sector) over the used images, with a flat
    /// template and with the fitted model. The full template's score can fall
    /// while this rises: its ring of platform pixels stays flat.
    pub score_flat: f64,
    pub score_fitted: f64,
    /// The used images' indices and their poses aligned with the full template
    /// under the score's peak γ (`score_peak`), where the cells' heights were
    /// measured.
    #[serde(skip)]
    pub aligned: Vec<(usize, ImagePose)>,
    /// The template's cells' heights at those poses ([`crate::cell_heights`]),
    /// from which `model.gamma` was fitted, and how many cells were tried: the
    /// offset is anchored on them ([`crate::reference_offset_from_cells`]).
    #[serde(skip)]
    pub cells: Vec<crate::CellHeight>,
    #[serde(skip)]
    pub cells_tried: usize,
    /// The plane `model.gamma` is, measured `rounds` times more after the first
    /// measurement ([`PLANE_ROUNDS`]); `None`: too few cells with a height to span
    /// one, and `model.gamma` is `score_peak`.
    #[serde(default)]
    pub plane: Option<crate::CellPlane>,
    #[serde(default)]
    pub rounds: usize,
    /// How the model's offset was found, when it was (see
    /// [`crate::fit_reference_offset`]; this function leaves it `None`).
    #[serde(default)]
    pub reference: Option<crate::ReferenceFit>,
    /// The median score of the object aligned, with the fitted model, over the
    /// whole of each image given (see [`crate::typical_score`]; this function
    /// leaves it `None`).
    #[serde(default)]
    pub typical_score: Option<f64>,
}

/// Fits γ for `template` (whose own γ is ignored) on `images`; `progress` is called
/// with (work done, work total).
pub fn fit_parallax(
    template: &Template,
    images: &[RgbImage],
    cfg: &AlignConfig,
    mut progress: impl FnMut(usize, usize),
) -> ParallaxFit {
    let flat = template.clone().with_parallax(ParallaxModel::default());
    // The poses the heights are fitted at come from the rigid template: with its
    // magnification free as well, the fit took up part of what the heights explain
    // (the duck's γ 2.35e-4 -> 2.52e-4 per px along u, and one test image more
    // turned head to tail; bench/RESULTS.md, session 22).
    let cfg = &AlignConfig { refine_scale: false, ..*cfg };
    // Those that score under the least accepted score are searched once more with
    // more candidates, whatever the model's own `global_below`: that threshold is
    // set from the fit's images afterwards (`crate::typical_score`), and a model
    // calibrated again must fit what its training fitted.
    let first = AlignConfig { global_below: Some(cfg.accept.min_score), ..*cfg };
    let mut starts = Vec::new();
    for (i, image) in images.iter().enumerate() {
        let found = align_over_whole_image(&flat, image, &first);
        if found.score >= MIN_SCORE {
            starts.push((i, image, found.pose));
        }
        progress(i + 1, images.len());
    }
    let local = local_search(cfg);
    let mean_score = |t: &Template| {
        let total: f64 = starts.iter().map(|(_, image, pose)| align(t, image, pose, &local).score).sum();
        total / starts.len().max(1) as f64
    };
    if starts.is_empty() {
        let model = ParallaxModel::default();
        return ParallaxFit {
            model,
            score_peak: [0.0; 2],
            used: 0,
            given: images.len(),
            score_flat: 0.0,
            score_fitted: 0.0,
            aligned: Vec::new(),
            cells: Vec::new(),
            cells_tried: 0,
            plane: None,
            rounds: 0,
            reference: None,
            typical_score: None,
        };
    }
    // γ from the object's own points: the ring's pixels are platform, which only
    // follows the outline; with them the fit comes out at a fraction of the
    // object's real gradient (measured on the duck: 0.9e-4 against 2.5e-4 per px).
    let interior = flat.interior_only();
    let grid_step = GRID_HEIGHT_STEP / flat.extent;
    let score_flat = mean_score(&interior);
    let steps: Vec<f64> = (-GRID..=GRID).map(|i| f64::from(i) * grid_step).collect();
    let mut samples = Vec::with_capacity(steps.len() * steps.len());
    for &gy in &steps {
        for &gx in &steps {
            let model = ParallaxModel { gamma: [gx, gy], ..ParallaxModel::default() };
            samples.push(([gx, gy], mean_score(&interior.clone().with_parallax(model))));
        }
    }
    // The vertex of the least-squares quadratic through the grid: one image's score
    // jumps with its discrete search steps, the surface over all of them does not.
    let limit = f64::from(GRID) * grid_step;
    let best_sample = samples.iter().max_by(|a, b| a.1.total_cmp(&b.1)).expect("grid is not empty").0;
    let score_peak = quadratic_peak(&samples).filter(|g| g.iter().all(|x| x.abs() <= limit)).unwrap_or(best_sample);
    // Aligned once more with the full template, outline ring included, as
    // inference aligns it: the cells' heights, and with them γ and the offset
    // (`crate::reference_offset_from_cells`), are measured at these poses. (The interior
    // template's poses differ by enough to move the mug's offset 0.0362 -> 0.0368
    // and one test image.)
    //
    // The score's peak is not the gradient that turns the template right: it
    // bends the whole interior at once, and on the duck, shape_a and shape_b the
    // angle of the correct poses then follows where the object stands
    // (bench/RESULTS.md, sessions 14-17). The plane through the cells' own
    // heights, each fitted at these poses, is taken instead where there are
    // cells enough to span one.
    // The images aligned with `gamma`, and the cells' heights measured at those poses.
    let measure = |gamma: [f64; 2]| {
        let t = flat.clone().with_parallax(ParallaxModel { gamma, ..ParallaxModel::default() });
        let poses: Vec<(usize, ImagePose)> =
            starts.iter().map(|&(i, image, pose)| (i, align(&t, image, &pose, &local).pose)).collect();
        let pairs: Vec<(&RgbImage, ImagePose)> = poses.iter().map(|&(i, pose)| (&images[i], pose)).collect();
        let (cells, tried) = crate::reference::cell_heights(&t, &pairs);
        (poses, cells, tried)
    };
    let (aligned, cells, cells_tried) = measure(score_peak);
    let within = |p: &crate::CellPlane| p.gamma.iter().all(|x| x.abs() <= limit);
    // The offset is anchored on these cells' heights, measured at the score's
    // peak (aligning again with the plane's γ and measuring the cells anew moved
    // the duck's offset enough to push its radial bias on val from +0.14 to
    // +0.32 %). The plane is measured again in rounds (see PLANE_ROUNDS).
    let mut plane = crate::reference::plane_through_cells(&cells).filter(within);
    let mut rounds = 0;
    while let Some(last) = plane.filter(|_| rounds < PLANE_ROUNDS) {
        let (_, measured, _) = measure(last.gamma);
        match crate::reference::plane_through_cells(&measured).filter(within) {
            Some(next) => (plane, rounds) = (Some(next), rounds + 1),
            None => break,
        }
    }
    let gamma = plane.map_or(score_peak, |p| p.gamma);
    let model = ParallaxModel { gamma, ..ParallaxModel::default() };
    let score_fitted = mean_score(&interior.with_parallax(model));
    ParallaxFit {
        model,
        score_peak,
        used: starts.len(),
        given: images.len(),
        score_flat,
        score_fitted,
        aligned,
        cells,
        cells_tried,
        plane,
        rounds,
        reference: None,
        typical_score: None,
    }
}

/// The search that re-aligns an image whose pose is known to a few pixels and
/// degrees.
fn local_search(cfg: &AlignConfig) -> AlignConfig {
    AlignConfig {
        search_radius_px: 24.0,
        angles: AngleSearch::Around { half_range_deg: 8.0 },
        candidates: 3,
        global_below: None,
        ..*cfg
    }
}

/// The maximum of the least-squares quadratic a + b·x + c·y + d·x² + e·xy + f·y²
/// through `samples`, if it is concave.
fn quadratic_peak(samples: &[([f64; 2], f64)]) -> Option<[f64; 2]> {
    use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
    let rows: Vec<f64> = samples.iter().flat_map(|([x, y], _)| [1.0, *x, *y, x * x, x * y, y * y]).collect();
    let a = DMatrix::from_row_slice(samples.len(), 6, &rows);
    let b = DVector::from_iterator(samples.len(), samples.iter().map(|s| s.1));
    let coef = a.svd(true, true).solve(&b, 1e-12).ok()?;
    let hessian = Matrix2::new(2.0 * coef[3], coef[4], coef[4], 2.0 * coef[5]);
    // Concave: negative definite Hessian.
    if hessian[(0, 0)] >= 0.0 || hessian.determinant() <= 0.0 {
        return None;
    }
    let peak = hessian.lu().solve(&-Vector2::new(coef[1], coef[2]))?;
    Some([peak[0], peak[1]])
}
