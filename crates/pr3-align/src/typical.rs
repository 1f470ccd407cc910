//! When the window around the network's position is not to be trusted: a best
//! score well below what this object scores where it is seen.
//!
//! A fixed score under which the whole image is searched as well (0.45, the
//! acceptance's least score) is right for an object whose look-alikes score low
//! and wrong for one whose look-alikes are close to it: a plain block matches
//! any straight edge, and on the block's val split an occluding bar that drew the
//! network's position off scored 0.65 in the window, the block itself outside it
//! (bench/RESULTS.md, session 38). What a correct pose scores is the
//! object's own: the duck's median on its val split is 0.67, the block's 0.91.
//! So the threshold is a share of the median score of the object aligned over
//! the whole of the unlabeled images, measured when the model is trained.

use crate::search::{align_over_whole_image, Acceptance, AlignConfig};
use crate::template::Template;
use image::RgbImage;

/// The share of the object's typical score below which the window's best sends
/// the search over the whole image. Chosen on the five dev objects' val splits
/// (bench/RESULTS.md, session 38), their median scores standing for the typical
/// ones: the block's bar scored 0.72 of its median, so 0.70 leaves it be and 0.75
/// searches past it; 0.80, a step above, sends 2-18 % of the images to the whole-
/// image search, and there (as with every image searched whole) no correct pose
/// of the five turned into a failure.
pub const WHOLE_IMAGE_SHARE: f64 = 0.8;

/// The median score of `template` aligned over the whole of each image in
/// `images` (unlabeled ones: the object anywhere, hidden in some), `None` for
/// none. A median, so that the images where the object is mostly hidden or the
/// match wrong do not move it.
pub fn typical_score(template: &Template, images: &[RgbImage], cfg: &AlignConfig) -> Option<f64> {
    // The window is the whole image already: no second whole-image search.
    let cfg = AlignConfig { global_below: None, ..*cfg };
    let mut scores: Vec<f64> = images.iter().map(|image| align_over_whole_image(template, image, &cfg).score).collect();
    if scores.is_empty() {
        return None;
    }
    scores.sort_by(f64::total_cmp);
    let mid = scores.len() / 2;
    Some(if scores.len() % 2 == 1 { scores[mid] } else { 0.5 * (scores[mid - 1] + scores[mid]) })
}

/// The score below which the window's best is searched past (`AlignConfig::
/// global_below`) for an object whose typical score is `typical`: its
/// [`WHOLE_IMAGE_SHARE`], and never under the acceptance's least score, below
/// which a window's best would be doubtful anyway.
pub fn whole_image_below(typical: f64, accept: &Acceptance) -> f64 {
    (WHOLE_IMAGE_SHARE * typical).max(accept.min_score)
}
