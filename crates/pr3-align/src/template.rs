//! The template: sample points of the annotated view at each pyramid level.

use crate::bare::{Background, Footprint};
use crate::pyramid::{Features, Plane, Pyramid};
use crate::{AlignConfig, AlignError};
use image::{GrayImage, RgbImage};
use pr3_types::ImagePose;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The coarsest level shows the object at least this many pixels across: fewer and
/// the correlation peak is too blunt to separate head from tail.
const MIN_COARSE_EXTENT_PX: f64 = 12.0;
const MAX_LEVEL: usize = 5;
/// The platform without the object, in a template's folder (optional).
pub const BACKGROUND_FILE: &str = "background.png";
/// Sample points per level at most for the search and its judgments: more only
/// cost time there (the finest level's last refinement takes every pixel; see
/// [`Template::dense_finest`]).
const MAX_POINTS: usize = 3000;
/// Coarsest angle step: even a tiny object is searched at 10° or finer.
const MAX_ANGLE_STEP_DEG: f64 = 10.0;
/// A level is split into sectors only when each gets at least this many points.
const MIN_SECTOR_POINTS: usize = 40;
/// Sectors per level at most (see `AlignConfig::sectors`).
const MAX_SECTORS: usize = 16;

/// One sample point: offset from the reference point in level pixels, at the
/// annotated angle, and the zero-mean, unit-norm value per colour channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TemplatePoint {
    pub dx: f32,
    pub dy: f32,
    /// Zero-mean, unit-norm under the weights, and multiplied by the weight; the
    /// fourth lane is 0, so that a point and a plane pixel (four channels) are
    /// correlated as one four-wide vector (the score reads channels 0-2 only).
    pub value: [f32; 4],
    /// The point's weight in the correlation.
    pub weight: f32,
    /// A point of the ring just outside the mask (the platform), not of the object.
    pub ring: bool,
    /// For a ring point, the silhouette's outward unit normal there (level frame,
    /// at the annotated angle); zero for the object's own points.
    pub normal: [f32; 2],
}

/// A pie slice of a level's points around the reference point, correlated on its
/// own (values zero-mean and unit-norm within the slice).
#[derive(Clone, Debug)]
pub struct Sector {
    /// The points `start..end` of the level.
    pub start: usize,
    pub end: usize,
    /// Sum of the points' weights.
    pub weight_sum: f32,
    /// Per channel: 1 (or the intensity weight) with contrast in the slice, 0 for a
    /// flat channel, whose correlation would be noise.
    pub channel_weights: [f32; 3],
    /// False for a slice without contrast in any channel or with too few points.
    pub usable: bool,
}

/// The points of one pyramid level.
#[derive(Clone, Debug)]
pub struct TemplateLevel {
    /// Ordered by sector.
    pub points: Vec<TemplatePoint>,
    pub sectors: Vec<Sector>,
    /// Largest point distance from the reference point, level pixels.
    pub radius: f32,
    /// The angle step that moves the farthest point by about one level pixel.
    pub angle_step_deg: f64,
}

/// The annotated view, ready to align.
#[derive(Clone, Debug)]
pub struct Template {
    /// The annotated pose, native pixels.
    pub pose: ImagePose,
    pub symmetry_order: u32,
    pub native_size: (u32, u32),
    /// The larger side of the mask's bounding box, native pixels.
    pub extent: f64,
    pub features: Features,
    /// See [`Template::with_parallax`].
    pub parallax: ParallaxModel,
    /// Levels searched: `coarsest` down to `finest` (scale 1/2^k).
    pub coarsest: usize,
    pub finest: usize,
    levels: Vec<TemplateLevel>,
    /// The same levels without the ring points and in one sector, normalised on
    /// their own.
    interior: Vec<TemplateLevel>,
    /// The finest level's asymmetric part (see [`asymmetric_points`]), if it has one.
    asymmetric: Option<TemplateLevel>,
    /// The finest level with every pixel of the object, where `levels` keeps a
    /// sub-grid of it (more than `MAX_POINTS` pixels).
    dense: Option<TemplateLevel>,
    /// That level (or the finest, where there is no denser one) in twice the
    /// sectors, for the last refinement where part of the object is hidden
    /// (`crate::scale`).
    split: Option<TemplateLevel>,
    /// The object's own pixels, for telling where it would lie on bare platform.
    pub(crate) footprint: Footprint,
    /// The platform without the object (see [`Template::with_background`]).
    pub(crate) background: Option<Background>,
}

/// How high the template's points stand above the reference point, as fractions of
/// their distance below the camera: `offset` + γ·o for a point of the object at
/// offset o (native pixels, at the annotated angle); the ring points just outside
/// the mask get the offset only.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParallaxModel {
    /// Per native pixel, in the template's frame (it turns with the object).
    pub gamma: [f64; 2],
    /// The height of the template's appearance as a whole above the reference
    /// point (see `crate::fit_reference_offset`). No unlabeled image can tell it
    /// from a shift of the object, so it comes from the scene's geometry; 0 = the
    /// appearance stands at the reference point's height.
    #[serde(default)]
    pub offset: f64,
    /// The height of the asymmetric part (`Template::asymmetric`) as a whole, in
    /// place of `offset` + γ·o when the angle is decided from that part alone
    /// (`AlignConfig::angle_from_asymmetry`); from the recipe's keypoints on it
    /// (`crate::asymmetric_part_height`). `None`: the part follows the model.
    #[serde(default)]
    pub asymmetric_offset: Option<f64>,
    /// Where the silhouette stands, for the ring points; `None`: at `offset`, like
    /// the appearance as a whole.
    #[serde(default)]
    pub silhouette: Option<Silhouette>,
}

/// The heights of an object's silhouette above the reference point (parallax
/// heights, like [`ParallaxModel::offset`]). Off the optical axis the camera sees
/// an object with upright walls displaced outward at its top and at its foot on
/// the side facing the image centre: its outline there is the foot's, on the side
/// facing away the top's, and it is wider than the annotated view's by the
/// difference. The ring just outside the mask follows the side its normal faces.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Silhouette {
    /// Where the outline's normal points away from the image centre.
    pub outward: f64,
    /// Where it points toward the image centre.
    pub inward: f64,
}

#[derive(Deserialize)]
struct Label {
    u: f64,
    v: f64,
    theta_deg: f64,
}

impl Template {
    /// Builds a template from the annotated image, its mask (≥ 128 = object) and
    /// pose, for the features, intensity weight and parallax of `cfg`. Points are the
    /// pixels inside the mask plus a one-pixel ring just outside it, so the object's
    /// outline against the platform contributes too.
    pub fn new(
        image: &RgbImage,
        mask: &GrayImage,
        pose: ImagePose,
        symmetry_order: u32,
        cfg: &AlignConfig,
    ) -> Result<Self, String> {
        let features = cfg.features;
        let intensity_weight = if features == Features::Opponent { cfg.intensity_weight as f32 } else { 1.0 };
        if image.dimensions() != mask.dimensions() {
            return Err(format!(
                "mask is {}x{} but the image is {}x{}",
                mask.width(),
                mask.height(),
                image.width(),
                image.height()
            ));
        }
        let extent = mask_extent(mask).ok_or("mask is empty (no pixel >= 128 marks the object)")?;
        let mut coarsest = 0;
        while coarsest < MAX_LEVEL && extent / f64::from(1u32 << (coarsest + 1)) >= MIN_COARSE_EXTENT_PX {
            coarsest += 1;
        }
        let finest = coarsest.min(1);
        let pyramid = Pyramid::new(image, Some(mask), features, 0, coarsest);
        let options = |with_ring: bool, sectors: usize, max_points: usize| PointOptions {
            with_ring,
            intensity_weight,
            sectors,
            centre_weight: cfg.centre_weight,
            angle_weight: cfg.angle_weight,
            max_points,
        };
        let reference_at = |k: usize| {
            let scale = 0.5f64.powi(k as i32);
            (pose.u * scale, pose.v * scale)
        };
        let build = |with_ring: bool, sectors: usize| {
            (0..=coarsest)
                .map(|k| level_points(pyramid.level(k), reference_at(k), options(with_ring, sectors, MAX_POINTS)))
                .collect::<Option<Vec<_>>>()
                .ok_or("the object leaves fewer than 8 sample points, or no contrast in any colour channel, at some pyramid level")
        };
        let levels = build(true, cfg.sectors)?;
        // For fitting the parallax: one plain correlation over the object's own
        // pixels measures how well its whole shape fits.
        let interior = build(false, 1)?;
        let asymmetric = asymmetric_points(pyramid.level(finest), reference_at(finest), intensity_weight);
        let dense = level_points(pyramid.level(finest), reference_at(finest), options(true, cfg.sectors, usize::MAX))
            .filter(|dense| dense.points.len() > levels[finest].points.len());
        let (max_points, sectors) = match &dense {
            Some(dense) => (usize::MAX, dense.sectors.len()),
            None => (MAX_POINTS, levels[finest].sectors.len()),
        };
        let split =
            level_points(pyramid.level(finest), reference_at(finest), options(true, 2 * cfg.sectors, max_points))
                .filter(|split| split.sectors.len() > sectors);
        Ok(Self {
            pose,
            symmetry_order: symmetry_order.max(1),
            native_size: image.dimensions(),
            extent,
            features,
            parallax: cfg.parallax,
            coarsest,
            finest,
            levels,
            interior,
            asymmetric,
            dense,
            split,
            footprint: Footprint::new(mask, (pose.u, pose.v)),
            background: None,
        })
    }

    /// Reads `image.png`, `mask.png` and `label.json` (`{u, v, theta_deg}`) of `dir`,
    /// the layout of a data set's `annotated/` folder, and `background.png` (the
    /// platform without the object, the image's size) where `dir` has one.
    pub fn load(dir: &Path, symmetry_order: u32, cfg: &AlignConfig) -> Result<Self, AlignError> {
        let read = |name: &str| {
            let path = dir.join(name);
            image::open(&path).map_err(|e| AlignError::Unreadable { path, what: format!("not a readable image ({e})") })
        };
        let image = read("image.png")?.to_rgb8();
        let mask = read("mask.png")?.to_luma8();
        let label_path = dir.join("label.json");
        let text = std::fs::read_to_string(&label_path)
            .map_err(|e| AlignError::Unreadable { path: label_path.clone(), what: e.to_string() })?;
        let label: Label = serde_json::from_str(&text).map_err(|e| AlignError::Invalid {
            path: label_path.clone(),
            what: format!("label does not parse as {{u, v, theta_deg}} ({e})"),
        })?;
        let pose = ImagePose::new(label.u, label.v, label.theta_deg);
        let template = Self::new(&image, &mask, pose, symmetry_order, cfg)
            .map_err(|what| AlignError::Invalid { path: dir.join("mask.png"), what })?;
        let path = dir.join(BACKGROUND_FILE);
        if !path.exists() {
            return Ok(template);
        }
        let background = read(BACKGROUND_FILE)?.to_rgb8();
        template.with_background(&background).map_err(|what| AlignError::Invalid { path, what })
    }

    /// The template with the platform without the object, as the camera sees it from
    /// where it sees the object (the annotated image's size): the alignment then also
    /// tells where a pose would leave part of the object on bare platform
    /// ([`crate::Alignment::bare_share`]).
    pub fn with_background(self, background: &RgbImage) -> Result<Self, String> {
        if background.dimensions() != self.native_size {
            return Err(format!(
                "the background is {}x{} but the annotated image is {}x{}",
                background.width(),
                background.height(),
                self.native_size.0,
                self.native_size.1
            ));
        }
        Ok(Self { background: Some(Background::new(background)), ..self })
    }

    /// The template with a parallax model: a point standing h × the camera height
    /// above the reference point appears displaced by (p − c)·h off the optical
    /// axis, away from the principal point c (taken as the image centre). Learnt
    /// from unlabeled images by [`crate::fit_parallax`]; zero = a flat object.
    pub fn with_parallax(self, parallax: ParallaxModel) -> Self {
        Self { parallax, ..self }
    }

    /// The template without its ring points (the object's own pixels only), in one
    /// sector.
    pub fn interior_only(&self) -> Self {
        Self { levels: self.interior.clone(), dense: None, split: None, ..self.clone() }
    }

    /// The parallax at level `k` for the reference point at level coordinates (u, v).
    pub(crate) fn parallax_at(&self, k: usize, u: f64, v: f64) -> crate::score::Parallax {
        let scale = 0.5f64.powi(k as i32);
        let centre = (0.5 * f64::from(self.native_size.0) * scale, 0.5 * f64::from(self.native_size.1) * scale);
        crate::score::Parallax {
            from_centre: ((u - centre.0) as f32, (v - centre.1) as f32),
            annotated_from_centre: ((self.pose.u * scale - centre.0) as f32, (self.pose.v * scale - centre.1) as f32),
            gamma: self.parallax.gamma.map(|g| (g / scale) as f32),
            offset: self.parallax.offset as f32,
            silhouette: self.parallax.silhouette.map(|s| (s.outward as f32, s.inward as f32)),
        }
    }

    /// The finest level's points that break the silhouette's rotational symmetry (a
    /// mug's handle), one sector, if the object has such a part.
    pub fn asymmetric(&self) -> Option<&TemplateLevel> {
        self.asymmetric.as_ref()
    }

    /// The points of level `k`.
    pub fn level(&self, k: usize) -> &TemplateLevel {
        &self.levels[k]
    }

    /// The finest level with every pixel of the object, for the last refinement,
    /// where the search's finest level is a sub-grid of it (`None` elsewhere): the
    /// sub-grid leaves three in four of a large object's pixels out (jenga's, the
    /// duck's), and with them their edges' share of the angle's precision.
    pub fn dense_finest(&self) -> Option<&TemplateLevel> {
        self.dense.as_ref()
    }

    /// The level the last refinement runs on: every pixel of the finest level
    /// (`dense_finest`), else the finest level itself.
    pub(crate) fn last_refinement_level(&self) -> &TemplateLevel {
        self.dense.as_ref().unwrap_or(&self.levels[self.finest])
    }

    /// [`Template::last_refinement_level`] in twice the sectors, if it has enough
    /// points for them.
    pub(crate) fn split_finest(&self) -> Option<&TemplateLevel> {
        self.split.as_ref()
    }
}

impl TemplateLevel {
    /// The level with the sectors where `hidden` is true left out of its score.
    pub(crate) fn without_sectors(&self, hidden: &[bool]) -> Self {
        let mut level = self.clone();
        for (sector, _) in level.sectors.iter_mut().zip(hidden).filter(|(_, &h)| h) {
            sector.usable = false;
        }
        level
    }
}

/// The larger side of the mask's bounding box, native pixels.
fn mask_extent(mask: &GrayImage) -> Option<f64> {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for (x, y, p) in mask.enumerate_pixels() {
        if p.0[0] >= 128 {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
    }
    (x0 != u32::MAX).then(|| f64::from((x1 - x0 + 1).max(y1 - y0 + 1)))
}

/// What shapes a level's points besides the image.
#[derive(Clone, Copy)]
struct PointOptions {
    with_ring: bool,
    intensity_weight: f32,
    sectors: usize,
    centre_weight: f64,
    angle_weight: f64,
    /// More pixels than this are thinned to a regular sub-grid.
    max_points: usize,
}

/// How much the features at (x, y) change when the object turns about `reference`
/// by one pixel of arc either way (zero at the reference point itself).
fn angular_change(plane: &Plane, reference: (f64, f64), (x, y): (usize, usize), intensity_weight: f32) -> f64 {
    let (dx, dy) = (x as f64 + 0.5 - reference.0, y as f64 + 0.5 - reference.1);
    let r = dx.hypot(dy);
    if r < 1.0 {
        return 0.0;
    }
    let at = |angle: f64| {
        let (c, s) = (angle.cos(), angle.sin());
        plane.bilinear((reference.0 + c * dx - s * dy) as f32, (reference.1 + s * dx + c * dy) as f32)
    };
    let (plus, minus) = (at(1.0 / r), at(-1.0 / r));
    let channel = [1.0, 1.0, intensity_weight];
    (0..3).map(|c| f64::from(channel[c] * (plus[c] - minus[c]).abs())).sum()
}

/// The unit vector from the mask's covered neighbours of (x, y) toward (x, y):
/// the silhouette's outward normal at a ring pixel.
fn outward_normal(plane: &Plane, x: usize, y: usize) -> [f32; 2] {
    let (mut gx, mut gy) = (0.0f32, 0.0f32);
    for dy in -1isize..=1 {
        for dx in -1isize..=1 {
            let (nx, ny) = (x as isize + dx, y as isize + dy);
            if nx >= 0 && ny >= 0 && (nx as usize) < plane.width && (ny as usize) < plane.height {
                let coverage = plane.data[ny as usize * plane.width + nx as usize][3];
                gx -= coverage * dx as f32;
                gy -= coverage * dy as f32;
            }
        }
    }
    let norm = gx.hypot(gy);
    if norm > 0.0 {
        [gx / norm, gy / norm]
    } else {
        [0.0; 2]
    }
}

/// The pixels of `plane` inside the template's mask (coverage ≥ 0.95) and, with
/// `with_ring`, those of the one-pixel ring just outside it (flagged true).
fn object_and_ring(plane: &Plane, with_ring: bool) -> Vec<(usize, usize, bool)> {
    let (w, h) = (plane.width, plane.height);
    let coverage = |x: usize, y: usize| plane.data[y * w + x][3];
    let in_ring = |x: usize, y: usize| {
        coverage(x, y) <= 0.05
            && (-1isize..=1).any(|dy| {
                (-1isize..=1).any(|dx| {
                    let (nx, ny) = (x as isize + dx, y as isize + dy);
                    nx >= 0
                        && ny >= 0
                        && (nx as usize) < w
                        && (ny as usize) < h
                        && coverage(nx as usize, ny as usize) >= 0.5
                })
            })
    };
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter_map(|(x, y)| {
            if coverage(x, y) >= 0.95 {
                Some((x, y, false))
            } else if with_ring && in_ring(x, y) {
                Some((x, y, true))
            } else {
                None
            }
        })
        .collect()
}

fn level_points(plane: &Plane, reference: (f64, f64), options: PointOptions) -> Option<TemplateLevel> {
    let PointOptions { with_ring, intensity_weight, sectors, centre_weight, angle_weight, max_points } = options;
    let selected = object_and_ring(plane, with_ring);
    if selected.len() < 8 {
        return None;
    }
    // A regular sub-grid keeps the points spread over the whole object.
    let stride = ((selected.len() as f64 / max_points as f64).sqrt().ceil() as usize).max(1);
    let kept: Vec<_> = selected.into_iter().filter(|&(x, y, _)| x % stride == 0 && y % stride == 0).collect();
    // Pie slices only where each still gets enough points for a stable correlation.
    let count = if kept.len() >= MIN_SECTOR_POINTS * sectors { sectors.clamp(1, MAX_SECTORS) } else { 1 };
    let sector_of = |x: usize, y: usize| {
        let a = (y as f64 + 0.5 - reference.1).atan2(x as f64 + 0.5 - reference.0) + std::f64::consts::PI;
        ((a / std::f64::consts::TAU * count as f64) as usize).min(count - 1)
    };
    let mut kept = kept;
    kept.sort_by_key(|&(x, y, _)| sector_of(x, y));
    let radius = kept
        .iter()
        .map(|&(x, y, _)| (x as f64 + 0.5 - reference.0).hypot(y as f64 + 0.5 - reference.1))
        .fold(1.0, f64::max);
    // Rotation moves a point by r·dθ: the outer points tell the angle, so they
    // weigh more; the centre still counts for the position. With an angle weight, a
    // point also weighs by how strongly its appearance turns with the object,
    // relative to the template's mean.
    let turning: Vec<f64> = if angle_weight > 0.0 {
        let change: Vec<f64> =
            kept.iter().map(|&(x, y, _)| angular_change(plane, reference, (x, y), intensity_weight)).collect();
        let mean = (change.iter().sum::<f64>() / change.len() as f64).max(1e-9);
        change.iter().map(|g| 1.0 - angle_weight + angle_weight * (g / mean)).collect()
    } else {
        vec![1.0; kept.len()]
    };
    let weighted: Vec<(usize, usize, bool, f32)> = kept
        .iter()
        .zip(&turning)
        .map(|(&(x, y, ring), turn)| {
            let r = (x as f64 + 0.5 - reference.0).hypot(y as f64 + 0.5 - reference.1);
            (x, y, ring, ((centre_weight + (1.0 - centre_weight) * r / radius) * turn) as f32)
        })
        .collect();
    normalised_level(plane, reference, &weighted, count, sector_of, intensity_weight, radius)
}

/// Radii where the silhouette covers at most this share of the circle belong to
/// the asymmetric part (see [`asymmetric_points`]).
const ASYMMETRIC_MAX_COVERAGE: f64 = 0.45;

/// The points of `plane` that break the silhouette's rotational symmetry: object
/// and ring points at radii from the reference point where the mask covers only
/// part of the circle (a mug's handle, beyond its round body), each weighted by
/// (1 − coverage)²: the emptier its circle, the more a point there tells the angle.
/// Pure geometry of the mask, so the light's patterns on the body (a highlight in a
/// mug) take no part. One sector; `None` for a shape that fills every circle it
/// reaches (a disc: then only platform ring points, under 8 of the object's own, are
/// at such radii) or leaves fewer than `MIN_SECTOR_POINTS` such points.
fn asymmetric_points(plane: &Plane, reference: (f64, f64), intensity_weight: f32) -> Option<TemplateLevel> {
    let radius_of = |x: usize, y: usize| (x as f64 + 0.5 - reference.0).hypot(y as f64 + 0.5 - reference.1);
    let selected = object_and_ring(plane, true);
    let reach = selected.iter().map(|&(x, y, _)| radius_of(x, y)).fold(0.0, f64::max) as usize + 1;
    // Share of each one-pixel annulus that the mask covers.
    let (mut inside, mut all) = (vec![0u32; reach + 1], vec![0u32; reach + 1]);
    for y in 0..plane.height {
        for x in 0..plane.width {
            let r = radius_of(x, y) as usize;
            if r <= reach {
                all[r] += 1;
                inside[r] += u32::from(plane.data[y * plane.width + x][3] >= 0.5);
            }
        }
    }
    let coverage = |r: f64| {
        let r = r as usize;
        f64::from(inside[r]) / f64::from(all[r].max(1))
    };
    let stride = ((selected.len() as f64 / MAX_POINTS as f64).sqrt().ceil() as usize).max(1);
    let weighted: Vec<(usize, usize, bool, f32)> = selected
        .into_iter()
        .filter(|&(x, y, _)| x % stride == 0 && y % stride == 0)
        .filter_map(|(x, y, ring)| {
            let c = coverage(radius_of(x, y));
            (c <= ASYMMETRIC_MAX_COVERAGE).then_some((x, y, ring, ((1.0 - c) * (1.0 - c)) as f32))
        })
        .collect();
    // The ring points there include the platform around a round body, the same at
    // every angle: they steady the part's normalisation (without them, measured on
    // the mug, an occluder's edge passed for the thin handle in 2 more images), but
    // a part needs points of the object itself.
    let object = weighted.iter().filter(|p| !p.2).count();
    if object < 8 || weighted.len() < MIN_SECTOR_POINTS {
        return None;
    }
    let radius = weighted.iter().map(|&(x, y, _, _)| radius_of(x, y)).fold(1.0, f64::max);
    normalised_level(plane, reference, &weighted, 1, |_, _| 0, intensity_weight, radius)
}

/// A level from weighted points (x, y, ring, weight) of `plane`: split into `count`
/// sectors by `sector_of`, each sector's values made zero-mean and unit-norm under
/// the weights. `None` when no sector has contrast.
fn normalised_level(
    plane: &Plane,
    reference: (f64, f64),
    weighted: &[(usize, usize, bool, f32)],
    count: usize,
    sector_of: impl Fn(usize, usize) -> usize,
    intensity_weight: f32,
    radius: f64,
) -> Option<TemplateLevel> {
    let w = plane.width;
    let mut points = Vec::with_capacity(weighted.len());
    let mut slices = Vec::with_capacity(count);
    for s in 0..count {
        let members: Vec<_> = weighted.iter().filter(|&&(x, y, _, _)| sector_of(x, y) == s).copied().collect();
        let start = points.len();
        let n: f32 = members.iter().map(|&(_, _, _, wt)| wt).sum::<f32>().max(1e-6);
        let mut mean = [0.0f32; 3];
        for &(x, y, _, wt) in &members {
            for (c, m) in mean.iter_mut().enumerate() {
                *m += wt * plane.data[y * w + x][c] / n;
            }
        }
        let mut norm = [0.0f32; 3];
        for &(x, y, _, wt) in &members {
            for c in 0..3 {
                norm[c] += wt * (plane.data[y * w + x][c] - mean[c]).powi(2);
            }
        }
        // A channel whose standard deviation is under 1/500 of full scale is flat.
        let mut channel_weights = norm.map(|s| if (s / n).sqrt() > 2e-3 { 1.0 } else { 0.0 });
        channel_weights[2] *= intensity_weight;
        for &(x, y, ring, wt) in &members {
            let p = plane.data[y * w + x];
            let normal = if ring { outward_normal(plane, x, y) } else { [0.0; 2] };
            let value =
                std::array::from_fn(
                    |c| if c < 3 && norm[c] > 0.0 { wt * (p[c] - mean[c]) / norm[c].sqrt() } else { 0.0 },
                );
            points.push(TemplatePoint {
                dx: (x as f64 + 0.5 - reference.0) as f32,
                dy: (y as f64 + 0.5 - reference.1) as f32,
                value,
                weight: wt,
                ring,
                normal,
            });
        }
        let usable = members.len() >= 4 && channel_weights.iter().any(|&c| c > 0.0);
        slices.push(Sector { start, end: points.len(), weight_sum: n, channel_weights, usable });
    }
    if !slices.iter().any(|s| s.usable) {
        return None;
    }
    let angle_step_deg = (1.0 / radius).to_degrees().min(MAX_ANGLE_STEP_DEG);
    Some(TemplateLevel { points, sectors: slices, radius: radius as f32, angle_step_deg })
}
