//! Template alignment: the annotated view of the object, aligned to a camera image
//! by zero-mean normalised cross-correlation (ZNCC) over a coarse-to-fine image
//! pyramid.
//!
//! PR3Net gives a pose to within some pixels and, when its angle has not been
//! learnt well, an unreliable θ. [`align`] searches a window around the network's
//! position at the coarsest pyramid level over all angles (or a band around the
//! network's angle), keeps the best few distinct candidates, refines them level by
//! level and finishes with a sub-pixel, sub-degree parabola fit at the finest level,
//! the last one with the view's magnification free as well (the camera's height).
//! Per-channel ZNCC makes the score indifferent to gain and offset of each colour
//! channel, which is what light and colour-temperature changes mostly are.

mod ambiguity;
mod bare;
mod error;
mod newton;
mod parallax;
mod part;
mod pyramid;
mod reference;
mod scale;
mod score;
mod search;
mod slide;
mod template;
mod turn;
mod typical;

pub use ambiguity::{angle_from_asymmetry_for, angle_weight_for, rotation_ambiguity, RotationAmbiguity};
pub use error::AlignError;
pub use parallax::{fit_parallax, ParallaxFit};
pub use pyramid::{Features, Plane, Pyramid};
pub use reference::{
    asymmetric_part_height, cell_heights, fit_reference_offset, gamma_from_cells, plane_through_cells,
    reference_offset_from_cells, silhouette_for, Anchor, CellHeight, CellPlane, ReferenceFit, SceneHeights,
};
pub use search::{
    align, align_judged, align_judged_prepared, Acceptance, AlignConfig, Alignment, AngleSearch, Doubt, PreparedImage,
};
pub use template::{ParallaxModel, Silhouette, Template, TemplateLevel, TemplatePoint, BACKGROUND_FILE};
pub use typical::{typical_score, whole_image_below, WHOLE_IMAGE_SHARE};
