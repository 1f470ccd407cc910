//! Coarse-to-fine pose search.

use crate::bare::BareMap;
use crate::part::angle_from_part;
use crate::pyramid::{resized, Features, Plane, Pyramid};
use crate::scale::refine_scale;
use crate::score::{score_continuous, score_lattice_row, LatticeOffsets};
use crate::slide::{slide, take_if_better};
use crate::template::{ParallaxModel, Template};
use crate::turn::turn_within_band;
use image::RgbImage;
use pr3_types::{angle_error_deg, ImagePose, METRIC_SCALE, SUCCESS_THRESHOLD};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which angles the coarsest level tries.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum AngleSearch {
    /// All angles of one symmetry period: the prior's angle is ignored.
    Full,
    /// The prior's angle ± `half_range_deg`.
    Around { half_range_deg: f64 },
}

/// How [`align`] searches.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignConfig {
    /// Half-width of the square position window around the prior, native pixels.
    pub search_radius_px: f64,
    pub angles: AngleSearch,
    /// Distinct coarse candidates refined further (three times as many in the
    /// whole-image search, see `global_below`).
    pub candidates: usize,
    /// The channels compared.
    #[serde(default)]
    pub features: Features,
    /// Weight of the intensity channel against the two chromaticities (opponent
    /// features only). Intensity localises edges well but carries the shading and
    /// highlights that change with the light; on a white mug interior they outvote
    /// the small handle that alone tells the angle.
    #[serde(default = "default_intensity_weight")]
    pub intensity_weight: f64,
    /// Pie slices around the reference point correlated separately, the score
    /// being their mean (1 = one plain ZNCC). Levels with too few points for that
    /// many slices use one.
    #[serde(default = "default_sectors")]
    pub sectors: usize,
    /// Weight of a point at the reference point relative to one at the template's
    /// rim (linear in between): the outer points tell the angle.
    #[serde(default = "default_centre_weight")]
    pub centre_weight: f64,
    /// How much a point's weight follows how strongly its appearance changes when
    /// the object turns (the angular derivative of its features, relative to the
    /// template's mean): 0 = not at all, 1 = entirely. A near-symmetric object (a
    /// mug) has most of its pixels on a body that looks the same at every angle,
    /// where only the handle tells the angle.
    #[serde(default)]
    pub angle_weight: f64,
    /// Decide the angle, once the position is found, from the template's asymmetric
    /// part alone (`Template::asymmetric`: the points where the silhouette leaves
    /// its circle partly empty, a mug's handle): every angle of the symmetry period
    /// at the found position, the best refined, then the position refined at that
    /// angle with the whole template. For a near-symmetric object, whose whole-
    /// template score is mostly body and the light on it; the angle margin is then
    /// the part's. An object without such a part is aligned as without it.
    #[serde(default)]
    pub angle_from_asymmetry: bool,
    /// Refine the found pose once more with the view's magnification free (the
    /// camera's height changes it by a few per cent from image to image; see
    /// `scale.rs`). The score the acceptance judges stays the unmagnified one's.
    #[serde(default = "default_refine_scale")]
    pub refine_scale: bool,
    /// When the best pose in the window scores below this, the whole image
    /// is searched as well and the better scoring result kept: the network then most
    /// likely looked at something else (a distractor, a shadow). `None`: the window
    /// only. Training sets it from the score the object typically reaches
    /// ([`crate::whole_image_below`]); the default is the acceptance's least score.
    #[serde(default = "default_global_below")]
    pub global_below: Option<f64>,
    /// The template's parallax (see `Template::with_parallax`), learnt from the
    /// unlabeled images when the model is trained.
    #[serde(default)]
    pub parallax: ParallaxModel,
    /// When a pose found is too doubtful to act on (see [`Alignment::doubt`]).
    #[serde(default)]
    pub accept: Acceptance,
}

/// The least an alignment must show for its pose to be acted on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Acceptance {
    /// The least score: a pose scoring below it after the window and the
    /// whole-image search has most likely not found the object (also
    /// `AlignConfig::global_below`'s default and its floor).
    pub min_score: f64,
    /// The least [`Alignment::angle_margin`]: below it the image hardly tells the
    /// angle found from another (a mug with its handle under an occluder). Set
    /// above the largest margin among the wrong angles of half the mug's test split
    /// and checked on the other half (bench/RESULTS.md), before the val splits
    /// existed; checked on them since (session 25): their one wrong angle (the mug's
    /// 000047) lies at 0.006, the lowest correct margin at 0.016 (a mug), every other
    /// object's correct ones at 0.054 and up.
    pub min_angle_margin: f64,
    /// The least [`Alignment::part_score`] where the asymmetric part decided the
    /// angle: below it that part (a mug's handle) is not in view, whatever angle
    /// scored best. Set between the wrong angles' highest part score (0.06) and the
    /// right ones' lowest (0.18) on half of the mug's test split (bench/RESULTS.md);
    /// on the mug's val split since: the wrong one at 0.015, the right ones at 0.079
    /// (000048, flagged: 1 %) and 0.172 up.
    #[serde(default = "default_min_part_score")]
    pub min_part_score: f64,
    /// The least [`Alignment::twin_margin`]: below it the object turned a half turn,
    /// at the place that fits that turn best, explains the image about as well (a
    /// head-to-tail flip of an elongated object, or its visible half matched the wrong
    /// way round). Chosen on the dev objects' val splits: it flags the duck's flip at
    /// 0.008 and one of its 96 correct poses (0.012); the next correct one the score
    /// does not already flag is at 0.050, and no other object's correct pose comes
    /// under 0.10 (bench/RESULTS.md). Raised from 0.03 in session 32, where the
    /// duck's model trained on another CPU type flipped its val 000023 (an image at
    /// the frame's edge, motion-blurred) at 0.038, its nearest correct pose at 0.049:
    /// the round value between them, below the 0.050 seen before.
    #[serde(default = "default_min_twin_margin")]
    pub min_twin_margin: f64,
    /// The least [`Alignment::position_margin`]: below it the template slid along the
    /// object as far as a failure's distance explains the image about as well (a
    /// block with an end under a bar, or a bar's straight edges taken for the
    /// block's). Chosen on the dev objects' val splits: jenga's two slid poses that
    /// the score does not flag lie at −0.018 and 0.008, its correct poses at 0.039
    /// and up (bench/RESULTS.md); since the slide weighs the bare platform (session
    /// 30), jenga's correct ones lie at 0.094 and up, its two poses on a bar's edges
    /// at 0.002 and 0.013.
    #[serde(default = "default_min_position_margin")]
    pub min_position_margin: f64,
    /// The largest [`Alignment::bare_share`] accepted. Chosen on the dev objects' val
    /// splits, halfway between the highest share of a correct pose (jenga's 000095,
    /// 0.056: 6.8° off, its far end under a plate) and the lowest of a failure that
    /// shows any (jenga's 000089, slid 20 px along the block, 0.147); every other
    /// object's correct poses lie at 0.009 and under (bench/RESULTS.md).
    #[serde(default = "default_max_bare_share")]
    pub max_bare_share: f64,
    /// What a whole bare share costs a pose against its rivals: the angle margin
    /// compares the pose's score less this × its bare share with each rival angle's
    /// score less this × the rival's (see `Doubt::AmbiguousAngle`), and the slide
    /// along the object chooses, and measures the position margin, the same way
    /// (0: the scores alone). A pose turned onto an occluder's straight edge can
    /// outscore the true angle, but leaves a corner of the object on bare platform,
    /// too little of it for `max_bare_share`; a block slid out from under a plate,
    /// an end on the felt, can outscore the true pose, whose end the plate's colours
    /// cost more than the felt does. Chosen on the dev objects' val splits for the
    /// angle margin: half the weight (7.7) at which the first correct pose of any
    /// of them would fall under `min_angle_margin` (the duck's 000008, 9.0° off,
    /// already doubtful by its score); jenga's 000095 (6.8° off, 5.6 % bare) would at
    /// 11.5. The same weight in the slide mends jenga's val 000089 (slid 20 px) and
    /// moves no other val pose of the five (bench/RESULTS.md, session 30).
    #[serde(default = "default_bare_weight")]
    pub bare_weight: f64,
}

fn default_min_part_score() -> f64 {
    0.12
}

fn default_min_twin_margin() -> f64 {
    0.04
}

fn default_min_position_margin() -> f64 {
    0.025
}

fn default_max_bare_share() -> f64 {
    0.1
}

fn default_bare_weight() -> f64 {
    3.8
}

impl Default for Acceptance {
    fn default() -> Self {
        Self {
            min_score: 0.45,
            min_angle_margin: 0.02,
            min_part_score: default_min_part_score(),
            min_twin_margin: default_min_twin_margin(),
            min_position_margin: default_min_position_margin(),
            max_bare_share: default_max_bare_share(),
            bare_weight: default_bare_weight(),
        }
    }
}

/// Why a pose is too doubtful to act on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Doubt {
    /// The template matched nowhere well: the object is probably not in view, or
    /// mostly hidden.
    LowScore,
    /// The part that tells the angle (`AlignConfig::angle_from_asymmetry`: a mug's
    /// handle) is not seen where the body is: hidden under something, most likely.
    AnglePartUnseen,
    /// Another angle at the same place matches nearly as well.
    AmbiguousAngle,
    /// The object turned a half turn, wherever that fits best, matches nearly as
    /// well: head and tail are not told apart.
    HalfTurnTwin,
    /// The object slid along itself, as far as a failure's distance or farther,
    /// matches nearly as well: the image hardly tells where along it the object is.
    AmbiguousPosition,
    /// Part of the object, as placed, lies on bare platform: the pose is off the
    /// object (slid along it, or turned onto an occluder's edge).
    BarePlatform,
}

impl Doubt {
    /// A snake-case name for reports and CSV columns.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::LowScore => "low_score",
            Self::AnglePartUnseen => "angle_part_unseen",
            Self::AmbiguousAngle => "ambiguous_angle",
            Self::HalfTurnTwin => "half_turn_twin",
            Self::AmbiguousPosition => "ambiguous_position",
            Self::BarePlatform => "bare_platform",
        }
    }

    /// Why `found` is doubtful, in words, with the figures that made it so: what
    /// `pr3 predict` prints and the pose service answers, so both say the same.
    pub fn explain(self, found: &Alignment, accept: &Acceptance) -> String {
        match self {
            Self::LowScore => format!(
                "doubtful pose: alignment score {:.3} (at least {:.3} accepted), the object may be out of view or mostly hidden",
                found.score, accept.min_score
            ),
            Self::AnglePartUnseen => format!(
                "doubtful angle: the part that tells the angle scores {:.3} (at least {:.3} accepted); it is most likely hidden",
                found.part_score.unwrap_or_default(),
                accept.min_part_score
            ),
            Self::AmbiguousAngle => {
                // Say so where the bare platform weighed in (not for a part-decided angle).
                let weighed = match found.bare_share.filter(|_| found.part_score.is_none() && accept.bare_weight > 0.0) {
                    Some(share) => format!(
                        ", each counted less {} × its share on bare platform ({:.1} % for this angle)",
                        accept.bare_weight,
                        100.0 * share
                    ),
                    None => String::new(),
                };
                format!(
                    "doubtful angle: its score is {:+.3} against the best angle {MARGIN_TURN_DEG}° or more away \
                     (at least {:+.3} accepted){weighed}; the image hardly tells this angle from another",
                    found.angle_margin.unwrap_or_default(),
                    accept.min_angle_margin
                )
            }
            Self::HalfTurnTwin => format!(
                "doubtful angle: the object turned a half turn, placed where that fits best, scores {:+.3} against it \
                 (at least {:+.3} accepted); head and tail are not told apart",
                found.twin_margin.unwrap_or_default(),
                accept.min_twin_margin
            ),
            Self::AmbiguousPosition => format!(
                "doubtful position: the object slid along itself scores {:+.3} against it (at least {:+.3} accepted); \
                 the image hardly tells where along the object it stands (an end hidden, most likely)",
                found.position_margin.unwrap_or_default(),
                accept.min_position_margin
            ),
            Self::BarePlatform => format!(
                "doubtful pose: {:.1} % of the object, as placed, lies on bare platform (at most {:.1} % accepted); \
                 the pose is most likely slid off the object or turned onto an occluder's edge",
                100.0 * found.bare_share.unwrap_or_default(),
                100.0 * accept.max_bare_share
            ),
        }
    }
}

fn default_centre_weight() -> f64 {
    0.5
}

fn default_sectors() -> usize {
    4
}

fn default_intensity_weight() -> f64 {
    0.25
}

fn default_global_below() -> Option<f64> {
    Some(0.45)
}

fn default_refine_scale() -> bool {
    true
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            search_radius_px: 128.0,
            angles: AngleSearch::Full,
            candidates: 8,
            features: Features::default(),
            intensity_weight: default_intensity_weight(),
            sectors: default_sectors(),
            centre_weight: default_centre_weight(),
            angle_weight: 0.0,
            angle_from_asymmetry: false,
            refine_scale: default_refine_scale(),
            global_below: default_global_below(),
            parallax: ParallaxModel::default(),
            accept: Acceptance::default(),
        }
    }
}

/// The aligned pose and its ZNCC score in [-1, 1] (1 = the image is the template
/// up to per-channel gain and offset).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Alignment {
    pub pose: ImagePose,
    pub score: f64,
    /// `score` less the best score at the same position with the template turned at
    /// least `MARGIN_TURN_DEG` away: how clearly the image tells this angle from every
    /// other one (near 0 or below: it hardly does, as for a mug whose handle is hidden).
    /// Where the image has a bare platform map, each score less
    /// `Acceptance::bare_weight` × that angle's bare share. Measured by
    /// [`align_judged`] only; [`align`] leaves it `None`.
    pub angle_margin: Option<f64>,
    /// `score` less the best score of the template turned a half turn (±15°) with
    /// its position searched anew within the object's radius: how clearly the image
    /// tells head from tail even where the flipped object would stand elsewhere (its
    /// visible half matched the wrong way round). Measured by [`align_judged`] for
    /// objects whose half turn is not a symmetry, and where the whole view decides the
    /// angle (where the asymmetric part does, its margin covers the half turn).
    pub twin_margin: Option<f64>,
    /// The asymmetric part's own score at the pose, in [0, 1], where it decided the
    /// angle (`AlignConfig::angle_from_asymmetry`; measured by [`align_judged`]).
    pub part_score: Option<f64>,
    /// `score` less the best score of the template at the same angle slid, along the
    /// direction in which the score falls slowest, as far as a failure's distance
    /// (the success threshold) or farther, up to the object's radius, each less
    /// `Acceptance::bare_weight` × its bare share where the template has a
    /// background: how clearly the image tells this position from one slid along
    /// the object (a block whose end is hidden). Measured by [`align_judged`].
    pub position_margin: Option<f64>,
    /// The view's magnification relative to the annotated one's, as the last
    /// refinement found it; `None` without `AlignConfig::refine_scale` (not measured).
    pub scale: Option<f64>,
    /// The share of the object, as placed, that lies on bare platform (see
    /// `bare.rs`): near 0 where the pose is right, however much of the object is
    /// hidden, since what hides it is not the platform. Measured by [`align_judged`]
    /// for a template with a background ([`Template::with_background`]).
    pub bare_share: Option<f64>,
}

impl Alignment {
    /// Why the pose should not be acted on, if it should not (without an angle
    /// margin, by its score alone).
    pub fn doubt(&self, accept: &Acceptance) -> Option<Doubt> {
        if self.score < accept.min_score {
            Some(Doubt::LowScore)
        } else if self.part_score.is_some_and(|s| s < accept.min_part_score) {
            Some(Doubt::AnglePartUnseen)
        } else if self.angle_margin.is_some_and(|m| m < accept.min_angle_margin) {
            Some(Doubt::AmbiguousAngle)
        } else if self.twin_margin.is_some_and(|m| m < accept.min_twin_margin) {
            Some(Doubt::HalfTurnTwin)
        } else if self.position_margin.is_some_and(|m| m < accept.min_position_margin) {
            Some(Doubt::AmbiguousPosition)
        } else if self.bare_share.is_some_and(|b| b > accept.max_bare_share) {
            Some(Doubt::BarePlatform)
        } else {
            None
        }
    }
}

/// Angles this close to the one found belong to its own peak, not to a rival. A
/// rival angle is one that would be a failure were it the truth (the success
/// threshold), as a rival position is for the slide: with rivals 15° away or more, a
/// pose held 10-15° from a better angle was accepted unjudged (bench/RESULTS.md).
pub(crate) const MARGIN_TURN_DEG: f64 = SUCCESS_THRESHOLD;

/// A pose in the coordinates of one pyramid level.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Candidate {
    pub(crate) u: f64,
    pub(crate) v: f64,
    pub(crate) theta: f64,
    pub(crate) score: f32,
}

/// [`align`] over the whole of `image`, from its centre: where nothing tells
/// where the object is (an unlabeled image).
pub(crate) fn align_over_whole_image(template: &Template, image: &RgbImage, cfg: &AlignConfig) -> Alignment {
    let (w, h) = template.native_size;
    let centre = ImagePose::new(0.5 * f64::from(w), 0.5 * f64::from(h), 0.0);
    align(template, image, &centre, &cfg.over_whole_image(template.native_size))
}

impl AlignConfig {
    /// This search with a window that holds every position of an image of
    /// `native` size.
    fn over_whole_image(&self, native: (u32, u32)) -> Self {
        AlignConfig { search_radius_px: f64::from(native.0.max(native.1)), ..*self }
    }
}

/// Aligns `template` in `image` near `prior` (native pixels of `image`). An image of
/// another size than the template's is resized to it first (the same camera at
/// another resolution setting), and the result is scaled back.
pub fn align(template: &Template, image: &RgbImage, prior: &ImagePose, cfg: &AlignConfig) -> Alignment {
    align_with(template, image, prior, cfg, false)
}

/// [`align`], and the pose's angle margin measured, so that [`Alignment::doubt`] can
/// judge its angle too: what inference uses. (The calibrations align many times and
/// need no margin: it costs a sweep over every angle, 4-7 ms an image.)
pub fn align_judged(template: &Template, image: &RgbImage, prior: &ImagePose, cfg: &AlignConfig) -> Alignment {
    align_with(template, image, prior, cfg, true)
}

/// [`align_judged`] on an image prepared beforehand (see [`PreparedImage`]): the same
/// alignment, bit for bit.
pub fn align_judged_prepared(
    template: &Template,
    image: &PreparedImage,
    prior: &ImagePose,
    cfg: &AlignConfig,
) -> Alignment {
    align_prepared(template, image, prior, cfg, true)
}

/// An image made ready to align: resized to the template's native size and its
/// pyramid built. None of it needs the prior, so a caller can build it while the
/// network finds the prior (5-6 % of an evaluation's time).
pub struct PreparedImage {
    /// The image's own size, which the pose found is scaled back to.
    own: (u32, u32),
    /// What the pyramid was built for: the template's native size, features and levels.
    built_for: ((u32, u32), Features, usize, usize),
    pyramid: Pyramid,
    /// Where it shows the bare platform, for a template with a background.
    bare: Option<BareMap>,
}

impl PreparedImage {
    /// `image` prepared for aligning `template` in it and judging the pose found
    /// ([`align_judged_prepared`]).
    pub fn new(template: &Template, image: &RgbImage) -> Self {
        Self::build(template, image, true)
    }

    /// With `judge`, also the bare platform map that only judging reads.
    fn build(template: &Template, image: &RgbImage, judge: bool) -> Self {
        let built_for = (template.native_size, template.features, template.finest, template.coarsest);
        let native = resized(image, template.native_size);
        // One after the other, on the caller's thread: inference prepares the image
        // beside the network on a second thread, and the two halves handed to rayon's
        // pool from there made three busy threads on two cores (measured on the duck's
        // and shape_b's test splits: the preparation 6.4-7.6 ms joined, 4.4-7.5 ms
        // in turn; the network beside it 9.0-12.5 ms and 8.0-13.2 ms).
        let pyramid = Pyramid::new(&native, None, template.features, template.finest, template.coarsest);
        let bare = template.background.as_ref().filter(|_| judge).map(|b| b.compare(&native));
        Self { own: image.dimensions(), built_for, pyramid, bare }
    }
}

fn align_with(template: &Template, image: &RgbImage, prior: &ImagePose, cfg: &AlignConfig, judge: bool) -> Alignment {
    align_prepared(template, &PreparedImage::build(template, image, judge), prior, cfg, judge)
}

fn align_prepared(
    template: &Template,
    image: &PreparedImage,
    prior: &ImagePose,
    cfg: &AlignConfig,
    judge: bool,
) -> Alignment {
    let native = template.native_size;
    // A programming error, not bad input: the levels would not match.
    assert_eq!(
        image.built_for,
        (native, template.features, template.finest, template.coarsest),
        "an image prepared for another template"
    );
    let own = image.own;
    let prior = prior.rescaled(own, native);
    let pyramid = &image.pyramid;
    let mut best = search(template, pyramid, &prior, cfg);
    if cfg.global_below.is_some_and(|threshold| f64::from(best.score) < threshold) {
        // The whole image holds many more look-alikes than the window (occluder
        // edges, shadows, distractors), and an object hidden enough to fail the
        // window ranks lower at the coarsest level: three times the candidates (of
        // the two mugs and two ducks it put at a wrong place with 8, 16 found one
        // of each, 24 all four; it runs on few images, so at no measurable fps;
        // bench/RESULTS.md).
        let whole = AlignConfig { candidates: 3 * cfg.candidates, ..cfg.over_whole_image(native) };
        let wide = search(template, pyramid, &prior, &whole);
        if wide.score > best.score {
            best = wide;
        }
    }
    let plane = pyramid.level(template.finest);
    // Native pixels per finest-level pixel.
    let level_px = f64::from(1u32 << template.finest);
    // A rival must stand where it would be a failure, were it the truth.
    let slide_min_px = SUCCESS_THRESHOLD * f64::from(native.0) / f64::from(METRIC_SCALE.0);
    // Slid along the object, a pose counts less what it leaves on bare platform, as
    // the angle margin's rivals do: a slid pose with an end out on the felt can
    // outscore the true one whose end is under a plate, whose colours cost more than
    // the felt does (an image not judged has no bare platform map: no cost).
    let bare = |c: &Candidate| bare_cost(template, image, cfg, c);
    let slid_from = best;
    let slid = slide(template, pyramid, &slid_from, slide_min_px, bare);
    let best = take_if_better(template, plane, &best, &slid, bare);
    let part = template.asymmetric().filter(|_| cfg.angle_from_asymmetry);
    // The angle: from the asymmetric part where there is one, otherwise the higher
    // peak of the pose's own band (an occluder's edge can hold the search a few
    // degrees off).
    let (best, part_judged) = match part {
        Some(part) => {
            let (best, judged) = angle_from_part(template, part, plane, &best, cfg.accept.min_part_score as f32);
            (best, Some(judged))
        }
        None => (turn_within_band(template, plane, &best, bare), None),
    };
    // The angle margin (or the part's judgement) with the half-turn twin, the
    // position margin, and the magnified refinement all start from this pose and
    // need nothing of each other: on rayon's threads together, so that the
    // refinement's one-thread steps fill the core the margins leave idle.
    let margins = || match part_judged {
        Some(judged) => {
            let judged = judge.then_some(judged);
            (judged.map(|j| f64::from(j.margin)), judged.map(|j| f64::from(j.score)), None)
        }
        None => {
            let (margin, twin) = rayon::join(
                || {
                    judge.then(|| {
                        let cost = |theta: f64| bare(&Candidate { theta, ..best });
                        f64::from(best.score - cost(best.theta) - best_rival(template, plane, &best, cost))
                    })
                },
                || {
                    (judge && template.symmetry_order % 2 == 1)
                        .then(|| f64::from(best.score - half_turn_twin(template, pyramid, &best, cfg)))
                },
            );
            (margin, None, twin)
        }
    };
    // The slide's margin holds where neither it nor the angle moved the pose.
    let unmoved = (best.u, best.v, best.theta) == (slid_from.u, slid_from.v, slid_from.theta);
    let position_margin = || {
        judge.then(|| {
            let slid = if unmoved { slid } else { slide(template, pyramid, &best, slide_min_px, bare) };
            f64::from(slid.margin())
        })
    };
    // The pose from the magnified template; the score, which the acceptance and the
    // margins judge, stays the unmagnified one's, which their thresholds were set on.
    let magnified = || {
        if cfg.refine_scale {
            let scaled = refine_scale(template, plane, &best, part.is_some());
            (scaled.candidate, Some(scaled.scale))
        } else {
            (best, None)
        }
    };
    let ((angle_margin, part_score, twin_margin), (position_margin, (found, scale))) =
        rayon::join(margins, || rayon::join(position_margin, magnified));
    let pose = ImagePose::new(found.u * level_px, found.v * level_px, found.theta).rescaled(native, own);
    let bare_share = judge.then(|| bare_share_of(template, image, &found, scale.unwrap_or(1.0))).flatten();
    Alignment {
        pose,
        score: f64::from(best.score),
        angle_margin,
        part_score,
        twin_margin,
        position_margin,
        scale,
        bare_share,
    }
}

/// How far the half-turn twin's angle may lie from exactly half a turn, degrees
/// either way: the flipped appearance need not be the same view turned exactly.
const TWIN_HALF_RANGE_DEG: f64 = 15.0;

/// The best score of the template turned half a turn from `best` (finest level
/// coordinates), its position searched anew, coarse to fine, within the object's
/// radius: a flipped object matched on its visible half stands elsewhere.
fn half_turn_twin(template: &Template, pyramid: &Pyramid, best: &Candidate, cfg: &AlignConfig) -> f32 {
    // Native pixels per finest-level pixel.
    let level_px = f64::from(1u32 << template.finest);
    let radius = f64::from(template.level(template.finest).radius) * level_px;
    let prior = ImagePose::new(best.u * level_px, best.v * level_px, best.theta + 180.0);
    let twin = AlignConfig {
        search_radius_px: radius,
        angles: AngleSearch::Around { half_range_deg: TWIN_HALF_RANGE_DEG },
        global_below: None,
        ..*cfg
    };
    search(template, pyramid, &prior, &twin).score
}

/// What a pose (finest-level coordinates) loses against its rivals (in the angle
/// margin and along the slide) for the object, as placed, lying on bare platform:
/// `Acceptance::bare_weight` × its bare share (unmagnified); 0 without a bare
/// platform map.
fn bare_cost(template: &Template, image: &PreparedImage, cfg: &AlignConfig, pose: &Candidate) -> f32 {
    let share = (cfg.accept.bare_weight > 0.0).then(|| bare_share_of(template, image, pose, 1.0)).flatten();
    (cfg.accept.bare_weight * share.unwrap_or(0.0)) as f32
}

/// The bare share of a pose (finest-level coordinates), the view magnified by
/// `scale`; `None` without a bare platform map or with the object out of view.
fn bare_share_of(template: &Template, image: &PreparedImage, pose: &Candidate, scale: f64) -> Option<f64> {
    let level_px = f64::from(1u32 << template.finest);
    image.bare.as_ref().and_then(|map| {
        let at = (pose.u * level_px, pose.v * level_px);
        template.footprint.bare_share(map, at, pose.theta - template.pose.theta_deg, scale)
    })
}

/// The best score, each less `cost` at its angle, at `best`'s position over the
/// angles of the symmetry period at least `MARGIN_TURN_DEG` from its own, without
/// refining position: swept in steps of four times the finest level's angle step
/// (twice as fine gave nearly the same margins, the same failures under the
/// acceptance's 0.02, for 3.5 ms more per image), then the best refined by parabola,
/// since a sample can lie up to half a step from a narrow rival peak (a long, thin
/// object's) that falls off steeply.
fn best_rival(template: &Template, plane: &Plane, best: &Candidate, cost: impl Fn(f64) -> f32 + Sync) -> f32 {
    let k = template.finest;
    let level = template.level(k);
    let parallax = template.parallax_at(k, best.u, best.v);
    let period = 360.0 / f64::from(template.symmetry_order);
    let n = (period / (4.0 * level.angle_step_deg)).ceil() as usize;
    let spacing = period / n as f64;
    // Only angles a failure's distance away or farther are rivals.
    let score = |theta: f64| {
        if angle_error_deg(theta, best.theta, template.symmetry_order) >= MARGIN_TURN_DEG {
            score_continuous(level, plane, best.u, best.v, theta - template.pose.theta_deg, &parallax) - cost(theta)
        } else {
            -1.0
        }
    };
    let (theta, at) = (0..n)
        .into_par_iter()
        .map(|j| {
            let theta = best.theta + j as f64 * spacing;
            (theta, score(theta))
        })
        .reduce(|| (best.theta, -1.0), |a, b| if b.1 > a.1 { b } else { a });
    ascend([theta], at, [0.5 * spacing], &[0], |p| score(p[0])).1
}

fn search(template: &Template, pyramid: &Pyramid, prior: &ImagePose, cfg: &AlignConfig) -> Candidate {
    let mut candidates = coarse(template, pyramid, prior, cfg);
    for k in (template.finest..template.coarsest).rev() {
        candidates.par_iter_mut().for_each(|c| *c = refine_lattice(template, pyramid.level(k), k, c));
        candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
        // Halve the field at each level, but keep a runner-up until the finest one.
        let keep = (candidates.len().div_ceil(2)).max(2.min(candidates.len()));
        candidates.truncate(keep);
    }
    let k = template.finest;
    let refined: Vec<Candidate> =
        candidates.par_iter().map(|c| refine_continuous(template, pyramid.level(k), k, c)).collect();
    // Serially, so that a tie goes to the same candidate as with one thread.
    refined
        .into_iter()
        .max_by(|a, b| a.score.total_cmp(&b.score))
        .expect("the coarse search yields at least one candidate")
}

/// Every lattice position of the window at every angle; the best few distinct poses.
fn coarse(template: &Template, pyramid: &Pyramid, prior: &ImagePose, cfg: &AlignConfig) -> Vec<Candidate> {
    let k = template.coarsest;
    let level = template.level(k);
    let plane = pyramid.level(k);
    let scale = 0.5f64.powi(k as i32);
    let step = level.angle_step_deg;
    let period = 360.0 / f64::from(template.symmetry_order);
    let angles: Vec<f64> = match cfg.angles {
        AngleSearch::Full => {
            let n = (period / step).ceil() as usize;
            (0..n).map(|j| j as f64 * period / n as f64).collect()
        }
        AngleSearch::Around { half_range_deg } => {
            let n = (half_range_deg / step).ceil() as i64;
            (-n..=n).map(|j| prior.theta_deg + j as f64 * step).collect()
        }
    };
    let range = |centre: f64, size: usize| {
        let r = cfg.search_radius_px * scale;
        let lo = ((centre - r - 0.5).floor() as isize).clamp(0, size as isize - 1);
        let hi = ((centre + r - 0.5).ceil() as isize).clamp(0, size as isize - 1);
        lo..=hi
    };
    let (xs, ys) = (range(prior.u * scale, plane.width), range(prior.v * scale, plane.height));
    // Parallax at the coarsest level is under a pixel or so: the prior's is enough.
    let parallax = template.parallax_at(k, prior.u * scale, prior.v * scale);
    // The angles in parallel; rayon's collect keeps the serial order, so the stable
    // sort below ranks ties exactly as one thread would.
    let mut all: Vec<Candidate> = angles
        .par_iter()
        .flat_map_iter(|&theta| {
            let offsets = LatticeOffsets::new(level, theta - template.pose.theta_deg, plane.width, &parallax);
            let mut placed = Vec::new();
            for y in ys.clone() {
                score_lattice_row(level, plane, &offsets, xs.clone(), y, |x, score| {
                    placed.push(Candidate { u: x as f64 + 0.5, v: y as f64 + 0.5, theta, score });
                });
            }
            placed
        })
        .collect();
    // Stable, as `sort_by` is, so ties rank as one thread ranks them.
    all.par_sort_by(|a, b| b.score.total_cmp(&a.score));
    // Non-maximum suppression: a kept pose must differ from every kept one by more
    // than two angle steps or by half the object's radius. The coarse peak is blunt,
    // so a looser rule fills the list with shifted copies of one wrong pose (a
    // head-to-tail flip, typically) and drops the right one.
    let separation = 0.5 * f64::from(level.radius);
    let mut kept: Vec<Candidate> = Vec::with_capacity(cfg.candidates);
    for c in all {
        let distinct = kept.iter().all(|q| {
            (c.u - q.u).hypot(c.v - q.v) > separation
                || angle_error_deg(c.theta, q.theta, template.symmetry_order) > 2.0 * step
        });
        if distinct {
            kept.push(c);
            if kept.len() == cfg.candidates.max(1) {
                break;
            }
        }
    }
    kept
}

/// How many of level k's angle steps either way [`refine_lattice`] tries on level
/// k: the coarser level's step (none for the coarsest level, which is searched whole).
pub(crate) fn lattice_turns(template: &Template, k: usize) -> i64 {
    if k >= template.coarsest {
        return 0;
    }
    (template.level(k + 1).angle_step_deg / template.level(k).angle_step_deg).ceil() as i64
}

/// A candidate of level k+1 refined on level k: lattice positions within two
/// pixels and angles within the coarser level's step.
fn refine_lattice(template: &Template, plane: &Plane, k: usize, c: &Candidate) -> Candidate {
    let level = template.level(k);
    let step = level.angle_step_deg;
    let n = lattice_turns(template, k);
    let (cx, cy) = ((c.u * 2.0 - 0.5).round() as isize, (c.v * 2.0 - 0.5).round() as isize);
    let parallax = template.parallax_at(k, c.u * 2.0, c.v * 2.0);
    let mut best = Candidate { score: f32::MIN, ..*c };
    for j in -n..=n {
        let theta = c.theta + j as f64 * step;
        let offsets = LatticeOffsets::new(level, theta - template.pose.theta_deg, plane.width, &parallax);
        for y in cy - 2..=cy + 2 {
            score_lattice_row(level, plane, &offsets, cx - 2..=cx + 2, y, |x, score| {
                if score > best.score {
                    best = Candidate { u: x as f64 + 0.5, v: y as f64 + 0.5, theta, score };
                }
            });
        }
    }
    best
}

/// Sub-pixel, sub-step refinement on the finest level.
pub(crate) fn refine_continuous(template: &Template, plane: &Plane, k: usize, c: &Candidate) -> Candidate {
    let level = template.level(k);
    let theta0 = template.pose.theta_deg;
    let score =
        |u: f64, v: f64, t: f64| score_continuous(level, plane, u, v, t - theta0, &template.parallax_at(k, u, v));
    let start = Candidate { score: score(c.u, c.v, c.theta), ..*c };
    refine_axes(&start, [0.5, 0.5, 0.5 * level.angle_step_deg], &[0, 1, 2], score)
}

/// A parabola through three scores along each of `axes` (0 = u, 1 = v, 2 = θ) in
/// turn, from stencil `h`, halved each round; `c.score` must be `score` at `c`.
pub(crate) fn refine_axes(
    c: &Candidate,
    h: [f64; 3],
    axes: &[usize],
    score: impl Fn(f64, f64, f64) -> f32,
) -> Candidate {
    let (p, best) = ascend([c.u, c.v, c.theta], c.score, h, axes, |p| score(p[0], p[1], p[2]));
    Candidate { u: p[0], v: p[1], theta: p[2], score: best }
}

/// Coordinate ascent of `score` from `p` (scoring `at_p`): a parabola through three
/// scores along each of `axes` in turn, from stencil `h`, halved each round, for
/// [`ASCEND_ROUNDS`] rounds. Returns the point and its score.
pub(crate) fn ascend<const N: usize>(
    p: [f64; N],
    at_p: f32,
    h: [f64; N],
    axes: &[usize],
    score: impl Fn(&[f64; N]) -> f32,
) -> ([f64; N], f32) {
    ascend_rounds(p, at_p, h, axes, ASCEND_ROUNDS, score)
}

/// Rounds of [`ascend`]: its last stencil is `h` / 2^(ASCEND_ROUNDS − 1).
pub(crate) const ASCEND_ROUNDS: usize = 3;

/// [`ascend`] for `rounds` rounds.
pub(crate) fn ascend_rounds<const N: usize>(
    mut p: [f64; N],
    at_p: f32,
    h: [f64; N],
    axes: &[usize],
    rounds: usize,
    score: impl Fn(&[f64; N]) -> f32,
) -> ([f64; N], f32) {
    let mut best = at_p;
    let mut h = h;
    for _round in 0..rounds {
        for &axis in axes {
            let at = |d: f64| {
                let mut q = p;
                q[axis] += d;
                score(&q)
            };
            let (minus, plus) = (at(-h[axis]), at(h[axis]));
            let curvature = minus - 2.0 * best + plus;
            // Only a peak (negative curvature) has a vertex worth moving to.
            let delta = if curvature < 0.0 {
                (0.5 * h[axis] * f64::from(minus - plus) / f64::from(curvature)).clamp(-h[axis], h[axis])
            } else if plus > minus {
                h[axis]
            } else {
                -h[axis]
            };
            // A step to the stencil's end lands where `plus` or `minus` was scored.
            let moved = if delta == h[axis] {
                plus
            } else if delta == -h[axis] {
                minus
            } else {
                at(delta)
            };
            if moved > best {
                p[axis] += delta;
                best = moved;
            }
        }
        h = h.map(|x| x * 0.5);
    }
    (p, best)
}
