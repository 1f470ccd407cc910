//! Where the aligned appearance stands relative to the labelled reference point:
//! the parallax model's `offset`.
//!
//! A template aligns where the object's visible surface is. Off the optical axis a
//! surface standing above the reference point appears displaced outward by
//! (p − c)·z/(H − z), so a tall object (a mug: rim 5 cm above its mid-height under a
//! camera at 1.4 m) is found a few pixels too far from the image centre, and more
//! the farther out it lies. No unlabeled image tells that displacement from a real
//! shift, but two facts of the scene do: how far the object's top stands above the
//! reference point, and where the camera is. With them, the object's *relative*
//! height profile, which the unlabeled images do show, is anchored: the template is
//! cut into cells, each cell's height is fitted on its own over the unlabeled
//! images (how far its points move against the rest of the template as the object
//! moves across the view), and the cells are placed between the platform and the
//! object's top.
//!
//! Where the fitted cells stand at nearly one height (their heights span under a
//! quarter of the object's, platform to top), they are one textured face, and a
//! face that a camera above sees whole is the object's top: a mug's rim, a block's
//! upper face. Where they spread over more of the body (a rubber duck, a lumpy
//! solid), its top is most likely a small part of it (a crown, a horn tip) that is
//! plain or too small to fit, and all that is known is that every fitted cell lies
//! between the platform and the top: the offset is then the middle of the range
//! that allows, the choice whose worst case is least wrong. (Before issue #14 the
//! share of cells fitted chose between the two; it put a lumpy solid's body at its
//! top, 2.2 % of the distance from the image centre off, and a block's face at its
//! middle, 0.8 % off; the spread puts all five dev objects within 0.2 %, see
//! bench/RESULTS.md.)

use crate::pyramid::{resized, Pyramid};
use crate::template::{Silhouette, Template, TemplatePoint};
use image::RgbImage;
use pr3_types::ImagePose;
use serde::{Deserialize, Serialize};

/// Heights of the scene above the platform, metres, as the recipe's calibration
/// and the object's drawing give them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneHeights {
    /// The camera's centre of projection.
    pub camera_m: f64,
    /// The object's highest point.
    pub object_top_m: f64,
    /// The point whose projection the labels (u, v) are.
    pub reference_m: f64,
}

impl SceneHeights {
    /// The object's top as a parallax height above the reference point:
    /// (z_top − z_ref) / (H − z_top).
    pub fn top_parallax(&self) -> f64 {
        self.parallax_of(self.object_top_m)
    }

    /// A point z metres above the platform as a parallax height above the reference
    /// point: (z − z_ref) / (H − z).
    pub fn parallax_of(&self, z_m: f64) -> f64 {
        (z_m - self.reference_m) / (self.camera_m - z_m)
    }

    /// Why these heights describe no real scene, if they do not.
    pub fn check(&self) -> Result<(), String> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        if !(ok(self.camera_m) && ok(self.object_top_m) && ok(self.reference_m)) {
            return Err(format!("heights must be finite and not negative: {self:?}"));
        }
        if self.reference_m > self.object_top_m {
            return Err(format!(
                "the reference point ({} m) stands above the object's top ({} m)",
                self.reference_m, self.object_top_m
            ));
        }
        if self.object_top_m >= self.camera_m {
            return Err(format!(
                "the object's top ({} m) is not below the camera ({} m)",
                self.object_top_m, self.camera_m
            ));
        }
        Ok(())
    }

    /// The platform as a parallax height relative to the reference point:
    /// −z_ref / H.
    pub fn platform_parallax(&self) -> f64 {
        -self.reference_m / self.camera_m
    }
}

/// How [`fit_reference_offset`] placed the fitted cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchor {
    /// The fitted cells are one face: the highest at the object's top.
    Top,
    /// The fitted cells spread over the body: the middle of the offsets that keep
    /// every cell between platform and top.
    Middle,
}

/// What [`fit_reference_offset`] found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceFit {
    /// The parallax model's offset.
    pub offset: f64,
    pub anchor: Anchor,
    /// The object's top and the platform as parallax heights relative to the
    /// reference point.
    pub top_parallax: f64,
    pub platform_parallax: f64,
    /// The highest and lowest fitted cell heights relative to the aligned
    /// appearance.
    pub highest_cell: f64,
    pub lowest_cell: f64,
    /// Clear cells ([`CellHeight::is_clear`]), of those with enough points.
    pub cells_used: usize,
    pub cells: usize,
}

/// Cells per side of the template's bounding box.
const GRID: usize = 6;
/// A cell with fewer points is not fitted.
const MIN_CELL_POINTS: usize = 24;
/// The heights tried per cell: ±STEPS × STEP, relative to the template's model.
const STEPS: i32 = 20;
const STEP: f64 = 0.004;
/// Fitted cells whose heights span less than this share of the object's height
/// range (platform to top) are taken for one face, at the top. A quarter: on the
/// dev objects' val splits the views that are one face span 4 % (mug) and 19 %
/// (block), the spread ones 43-63 % (bench/RESULTS.md); a boundary read off five
/// objects, not a law.
const MAX_FACE_SPREAD: f64 = 0.25;
/// A cell counts when its best mean correlation over the images reaches this and
/// stands this far above its worst: a cell without structure has a flat curve.
const MIN_PEAK: f64 = 0.5;
const MIN_PROMINENCE: f64 = 0.05;

/// Fits the offset for `template` (with its fitted γ, any offset ignored) from
/// `images` at the poses `template` aligned them to. `None` when no cell's height
/// could be fitted (too few images off the optical axis, or no structure).
/// Where the outline stands, for an offset fitted with `fit`: where the fitted
/// cells are one face at the object's top ([`Anchor::Top`]: a block's upper face,
/// a mug's rim), that face's edge is the outline on the side facing away from the
/// image centre, at the top; the rest of it stays at the appearance's height (the
/// foot, where an upright wall meets the platform and what the camera sees on the
/// side facing it, cost jenga's val split 0.46 → 0.57° of angle there). Where the
/// cells spread over the body (a duck, a lumpy solid), its widest contour, which is
/// the outline, lies somewhere on it: `None`, the outline at the appearance's height
/// (set at the duck's top it pulled its poses toward the centre by 0.6 % of their
/// distance: bench/RESULTS.md).
pub fn silhouette_for(fit: &ReferenceFit) -> Option<Silhouette> {
    (fit.anchor == Anchor::Top).then_some(Silhouette { outward: fit.top_parallax, inward: fit.offset })
}

pub fn fit_reference_offset(
    template: &Template,
    images: &[(&RgbImage, ImagePose)],
    heights: &SceneHeights,
) -> Option<ReferenceFit> {
    let (fitted, tried) = cell_heights(template, images);
    reference_offset_from_cells(&fitted, tried, heights)
}

/// [`fit_reference_offset`] from cell heights already measured
/// ([`cell_heights`]; `tried`: the cells that had points enough to be tried). Only
/// the clear cells count: the offset rests on the highest and lowest of them, and
/// a faint cell's height is noise there.
pub fn reference_offset_from_cells(
    fitted: &[CellHeight],
    tried: usize,
    heights: &SceneHeights,
) -> Option<ReferenceFit> {
    let fitted: Vec<f64> = fitted.iter().filter(|c| c.is_clear()).map(|c| c.height).collect();
    let highest_cell = fitted.iter().copied().reduce(f64::max)?;
    let lowest_cell = fitted.iter().copied().reduce(f64::min)?;
    let (top_parallax, platform_parallax) = (heights.top_parallax(), heights.platform_parallax());
    let spread = (highest_cell - lowest_cell) / (top_parallax - platform_parallax);
    let (anchor, offset) = if spread < MAX_FACE_SPREAD {
        (Anchor::Top, top_parallax - highest_cell)
    } else {
        (Anchor::Middle, 0.5 * ((top_parallax - highest_cell) + (platform_parallax - lowest_cell)))
    };
    Some(ReferenceFit {
        offset,
        anchor,
        top_parallax,
        platform_parallax,
        highest_cell,
        lowest_cell,
        cells_used: fitted.len(),
        cells: tried,
    })
}

/// One template cell's parallax height, fitted on its own over unlabeled views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellHeight {
    /// The mean offset of its points from the reference point, native pixels, in
    /// the template's frame.
    pub centre: [f64; 2],
    /// How many points it has (at the finest level).
    pub points: usize,
    /// Its parallax height relative to the aligned appearance (offset excluded).
    pub height: f64,
    /// How sharply its mean correlation peaks at that height (minus the curve's
    /// second difference per height step there, ≥ 0).
    pub sharpness: f64,
    /// Its best mean correlation, and how far that stands above its worst.
    pub peak: f64,
    pub prominence: f64,
}

impl CellHeight {
    /// Whether the cell has structure enough for its height to be taken on its
    /// own (a flat curve has none).
    pub fn is_clear(&self) -> bool {
        self.peak >= MIN_PEAK && self.prominence >= MIN_PROMINENCE
    }
}

/// The heights of the template's cells (a GRID × GRID grid over its interior
/// points at the finest level), each the height at which that cell's points
/// correlate best with `images` at the poses `template` (its γ, offset ignored)
/// aligned them to: how far the cell moves against the rest as the object moves
/// across the view. Every cell whose mean correlation peaks inside the heights
/// tried is returned, clear or faint ([`CellHeight::is_clear`]); also returned:
/// how many cells had enough points to be tried.
pub fn cell_heights(template: &Template, images: &[(&RgbImage, ImagePose)]) -> (Vec<CellHeight>, usize) {
    let k = template.finest;
    let interior = template.interior_only();
    let level = interior.level(k);
    let cells = cells_of(&level.points);
    let scale = 0.5f64.powi(k as i32);
    let mut curves = vec![vec![0.0f64; (2 * STEPS + 1) as usize]; cells.len()];
    for (image, pose) in images {
        let pyramid = Pyramid::new(&resized(image, template.native_size), None, template.features, k, k);
        let plane = pyramid.level(k);
        let pose = pose.rescaled(image.dimensions(), template.native_size);
        let (u, v) = (pose.u * scale, pose.v * scale);
        let mut parallax = template.parallax_at(k, u, v);
        parallax.offset = 0.0;
        let (s, c) = (pose.theta_deg - template.pose.theta_deg).to_radians().sin_cos();
        let turn = (c as f32, s as f32);
        let lever = parallax.lever(turn);
        for (cell, curve) in cells.iter().zip(&mut curves) {
            for (j, value) in curve.iter_mut().enumerate() {
                let delta = f64::from(j as i32 - STEPS) * STEP;
                let samples = cell.iter().map(|&i| {
                    let p = &level.points[i];
                    let (px, py) = parallax.displacement(p, turn);
                    let (dx, dy) = (f64::from(p.dx), f64::from(p.dy));
                    let x = u + c * dx + s * dy + f64::from(px) + f64::from(lever.0) * delta;
                    let y = v - s * dx + c * dy + f64::from(py) + f64::from(lever.1) * delta;
                    (p, plane.bilinear(x as f32, y as f32))
                });
                *value += correlation(samples, &level.sectors[0].channel_weights);
            }
        }
    }
    let n = images.len().max(1) as f64;
    let fitted = cells
        .iter()
        .zip(&curves)
        .filter_map(|(cell, curve)| {
            let curve: Vec<f64> = curve.iter().map(|s| s / n).collect();
            let Peak { at, sharpness, top, prominence } = peak(&curve)?;
            let delta = at * STEP;
            let sum = cell.iter().fold([0.0, 0.0], |[x, y], &i| {
                [x + f64::from(level.points[i].dx) / scale, y + f64::from(level.points[i].dy) / scale]
            });
            let centre = sum.map(|t| t / cell.len() as f64);
            // The model's own height there (γ·o is linear: its mean over the
            // cell's points is its value at their mean), plus the fitted change.
            let g = template.parallax.gamma;
            Some(CellHeight {
                centre,
                points: cell.len(),
                height: g[0] * centre[0] + g[1] * centre[1] + delta,
                sharpness,
                peak: top,
                prominence,
            })
        })
        .collect();
    (fitted, cells.len())
}

/// The parallax gradient γ of the plane through `cells` (weighted least squares):
/// the object's height profile as its parts' own heights give it. Each cell
/// weighs its points × its curve's sharpness, what it tells the alignment: the
/// angle a template with this plane finds is then free of the first-order turn
/// the residual heights would give it (with the points alone, shape_a's correct
/// angles on val 0.33°, with the sharpness 0.22°). `None` with fewer than three
/// cells or cells on one line.
pub fn gamma_from_cells(cells: &[CellHeight]) -> Option<[f64; 2]> {
    use nalgebra::{DMatrix, DVector};
    if cells.len() < 3 {
        return None;
    }
    let w: Vec<f64> = cells.iter().map(|c| (c.points as f64 * c.sharpness).sqrt()).collect();
    let rows: Vec<f64> = cells.iter().zip(&w).flat_map(|(c, w)| [*w, w * c.centre[0], w * c.centre[1]]).collect();
    let a = DMatrix::from_row_slice(cells.len(), 3, &rows);
    let b = DVector::from_iterator(cells.len(), cells.iter().zip(&w).map(|(c, w)| w * c.height));
    let svd = a.svd(true, true);
    // Cells on (nearly) one line leave the gradient across it undetermined.
    let (max, min) = (svd.singular_values.max(), svd.singular_values.min());
    if min <= 1e-9 * max {
        return None;
    }
    let coef = svd.solve(&b, 1e-12).ok()?;
    Some([coef[1], coef[2]])
}

/// A plane through template cells' heights ([`plane_through_cells`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellPlane {
    /// Its parallax gradient, per native pixel in the template's frame.
    pub gamma: [f64; 2],
    /// The cells it was fitted through, and how many of them are clear.
    pub cells: usize,
    pub clear: usize,
}

/// The plane [`gamma_from_cells`] through the clear cells ([`CellHeight::is_clear`])
/// where they span one, else through every cell with a height: a face with
/// little structure (a lacquered block's grain: two clear cells of fourteen) has
/// no clear plane, but its many faint cells, weighted by their sharpness, still
/// give one (jenga's val angle 1.69 -> 0.91°, against the score's peak). The
/// clear cells first: where they span a plane the faint ones only add noise (the
/// mug's val angle 1.20 -> 1.28° with them).
pub fn plane_through_cells(cells: &[CellHeight]) -> Option<CellPlane> {
    let clear: Vec<CellHeight> = cells.iter().filter(|c| c.is_clear()).copied().collect();
    let plane = |through: &[CellHeight]| {
        gamma_from_cells(through).map(|gamma| CellPlane { gamma, cells: through.len(), clear: clear.len() })
    };
    plane(&clear).or_else(|| plane(cells))
}

/// The points' indices grouped by a GRID × GRID grid over their bounding box; cells
/// with too few points are left out.
fn cells_of(points: &[TemplatePoint]) -> Vec<Vec<usize>> {
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for p in points {
        (x0, y0, x1, y1) = (x0.min(p.dx), y0.min(p.dy), x1.max(p.dx), y1.max(p.dy));
    }
    let size = ((x1 - x0).max(y1 - y0) / GRID as f32).max(1.0);
    let mut cells = vec![Vec::new(); GRID * GRID];
    for (i, p) in points.iter().enumerate() {
        let cx = (((p.dx - x0) / size) as usize).min(GRID - 1);
        let cy = (((p.dy - y0) / size) as usize).min(GRID - 1);
        cells[cy * GRID + cx].push(i);
    }
    cells.retain(|c| c.len() >= MIN_CELL_POINTS);
    cells
}

/// Weighted Pearson correlation between the template's values and the samples, per
/// channel, averaged with the channel weights. The points' values are zero-mean over
/// the whole template, not over a cell, so the cell's own means are taken out here.
fn correlation<'a>(samples: impl Iterator<Item = (&'a TemplatePoint, [f32; 4])>, channels: &[f32; 3]) -> f64 {
    let mut sums = [[0.0f64; 6]; 3]; // w, wa, wx, waa, wxx, wax
    for (p, x) in samples {
        let w = f64::from(p.weight);
        for c in 0..3 {
            let a = f64::from(p.value[c]) / w.max(1e-12);
            let xc = f64::from(x[c]);
            let s = &mut sums[c];
            s[0] += w;
            s[1] += w * a;
            s[2] += w * xc;
            s[3] += w * a * a;
            s[4] += w * xc * xc;
            s[5] += w * a * xc;
        }
    }
    let (mut total, mut weight) = (0.0, 0.0);
    for c in 0..3 {
        let [w, wa, wx, waa, wxx, wax] = sums[c];
        if channels[c] == 0.0 || w <= 0.0 {
            continue;
        }
        let var_a = waa - wa * wa / w;
        let var_x = wxx - wx * wx / w;
        let cov = wax - wa * wx / w;
        let r = if var_a > 1e-12 && var_x > 1e-12 { cov / (var_a * var_x).sqrt() } else { 0.0 };
        total += f64::from(channels[c]) * r;
        weight += f64::from(channels[c]);
    }
    if weight > 0.0 {
        total / weight
    } else {
        0.0
    }
}

/// Where a cell's mean correlation curve peaks ([`peak`]).
struct Peak {
    /// The vertex, in height steps from the curve's middle.
    at: f64,
    /// Minus the curve's second difference at its best sample, ≥ 0.
    sharpness: f64,
    /// The best sample, and how far it stands above the worst.
    top: f64,
    prominence: f64,
}

/// The vertex of the parabola through the best sample and its neighbours; `None`
/// where the best sample is at either end of the curve (no interior peak).
fn peak(curve: &[f64]) -> Option<Peak> {
    let (best, &top) = curve.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let bottom = curve.iter().copied().fold(f64::MAX, f64::min);
    if best == 0 || best + 1 == curve.len() {
        return None;
    }
    let (l, r) = (curve[best - 1], curve[best + 1]);
    let curvature = l - 2.0 * top + r;
    let shift = if curvature < 0.0 { (0.5 * (l - r) / curvature).clamp(-0.5, 0.5) } else { 0.0 };
    Some(Peak {
        at: best as f64 + shift - f64::from(STEPS),
        sharpness: (-curvature).max(0.0),
        top,
        prominence: top - bottom,
    })
}

/// How close (level pixels) a keypoint must come to a point of the asymmetric part
/// to count as lying on it: about one point spacing.
const ON_PART_PX: f64 = 1.5;

/// The parallax height of the template's asymmetric part (`Template::asymmetric`,
/// a mug's handle), from the recipe's keypoints that lie on it: the mean of their
/// [`SceneHeights::parallax_of`]. `keypoints` are (native pixel position in the
/// annotated view, height above the platform in metres). The unlabeled images
/// cannot give it: with the angle free, the score of that small part rises with
/// its height past the drawing's (measured on the mug, bench/RESULTS.md). `None`
/// when the template has no such part or no keypoint lies on it.
pub fn asymmetric_part_height(
    template: &Template,
    keypoints: &[([f64; 2], f64)],
    heights: &SceneHeights,
) -> Option<f64> {
    let part = template.asymmetric()?;
    let scale = 0.5f64.powi(template.finest as i32);
    let on_part: Vec<f64> = keypoints
        .iter()
        .filter(|([u, v], _)| {
            let (dx, dy) = ((u - template.pose.u) * scale, (v - template.pose.v) * scale);
            part.points.iter().any(|p| (f64::from(p.dx) - dx).hypot(f64::from(p.dy) - dy) <= ON_PART_PX)
        })
        .map(|&(_, z)| heights.parallax_of(z))
        .collect();
    (!on_part.is_empty()).then(|| on_part.iter().sum::<f64>() / on_part.len() as f64)
}
