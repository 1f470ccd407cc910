//! Per-channel ZNCC between a template level and an image plane.
//!
//! With template values t (zero mean, unit norm) and image samples x over n
//! points, ZNCC = Σ t·x / sqrt(Σ x² − (Σ x)²/n): the image mean drops out of the
//! numerator because Σ t = 0. Negative channel correlations count as 0; the score
//! is the weighted mean over the template's channels with contrast, per sector, then
//! the mean over sectors, in [0, 1].

use crate::pyramid::{floor_index, Plane};
use crate::template::{Sector, TemplateLevel, TemplatePoint};
use rayon::prelude::*;
use wide::f32x4;

/// Per channel Σ w·x, Σ w·x², Σ t·x, four lanes though the score uses three: a
/// point and a plane pixel (four channels) are added as one vector (SSE, NEON), with the
/// same operations in the same order per lane as scalar code, so the sums are bit
/// for bit those of three scalar lanes (the compiler did not vectorise the scalar
/// loop; the fourth lane sums the plane's alpha, unused).
#[derive(Default)]
struct Sums {
    x: f32x4,
    xx: f32x4,
    tx: f32x4,
}

impl Sums {
    #[inline]
    fn add(&mut self, p: &TemplatePoint, x: &[f32; 4]) {
        let x = f32x4::new(*x);
        let wx = f32x4::splat(p.weight) * x;
        self.x += wx;
        self.xx += wx * x;
        self.tx += f32x4::new(p.value) * x;
    }

    /// `n`: the sum of the points' weights.
    fn zncc(&self, n: f32, weights: &[f32; 3]) -> f32 {
        let (x, xx, tx) = (self.x.to_array(), self.xx.to_array(), self.tx.to_array());
        let (mut total, mut weight) = (0.0, 0.0);
        for c in 0..3 {
            if weights[c] == 0.0 {
                continue;
            }
            let var = xx[c] - x[c] * x[c] / n;
            // A flat image patch correlates with nothing.
            let ncc = if var > 1e-8 { tx[c] / var.sqrt() } else { 0.0 };
            // A channel whose contrast flipped (a platform of another hue turns the
            // object-against-platform edge round in a chromaticity) gives nothing
            // rather than a penalty that would outvote the channels that agree.
            let ncc = ncc.max(0.0);
            total += weights[c] * ncc;
            weight += weights[c];
        }
        total / weight
    }
}

/// Parallax of a 3-D object seen off the optical axis: a point at height z above the
/// reference point's height appears displaced by (p − c)·z/(H − z_p), away from the
/// principal point c, with H the camera height and z_p the point's height above the
/// platform. The template models that fraction as h = offset + γ·o, linear in the
/// point's offset o: one 2-vector γ per object, in the template's frame (so it turns
/// with the object), and one offset for the appearance as a whole.
///
/// The template is cut from the annotated view, which already shows the parallax of
/// where the object stood then (t₀): a point of height h is drawn there at
/// t₀ + o + (t₀ − c + o)·h. Seen at t and turned by R it appears at
/// t + R·o + (t − c + R·o)·h, which is the template's point turned, R·(o + (t₀ − c + o)·h),
/// displaced by h·((t − c) − R·(t₀ − c)): the lever of [`Parallax::lever`]. (Taking
/// the annotated view as flat, t₀ = c, was off by h·R·(t₀ − c): the annotated objects
/// stand 17 px from the centre, a tenth of a typical view's distance.)
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Parallax {
    /// p − c at this level, pixels.
    pub from_centre: (f32, f32),
    /// t₀ − c at this level: where the annotated view's reference point stood.
    pub annotated_from_centre: (f32, f32),
    /// γ at this level (per level pixel).
    pub gamma: [f32; 2],
    /// The whole appearance's height (`ParallaxModel::offset`).
    pub offset: f32,
    /// The silhouette's heights facing away from and toward the image centre
    /// (`ParallaxModel::silhouette`).
    pub silhouette: Option<(f32, f32)>,
}

impl Parallax {
    /// How far a point one unit of parallax height h above the reference point is
    /// displaced, relative to where the template turned by (cos, sin) has it:
    /// (t − c) − R·(t₀ − c).
    #[inline]
    pub(crate) fn lever(&self, (cos, sin): (f32, f32)) -> (f32, f32) {
        let (ax, ay) = self.annotated_from_centre;
        (self.from_centre.0 - (cos * ax + sin * ay), self.from_centre.1 - (-sin * ax + cos * ay))
    }

    /// The parallax height h of point `p` of a template turned by (cos, sin).
    #[inline]
    pub(crate) fn height(&self, p: &TemplatePoint, (cos, sin): (f32, f32)) -> f32 {
        // Ring points are platform beside the silhouette: they do not follow γ·o
        // (measured: letting them do so costs the duck 1.5 % SR and 2.8° AAE), but
        // the silhouette's height on the side their normal faces, where it is known.
        if p.ring {
            match self.silhouette {
                Some((outward, inward)) => {
                    let (nx, ny) = (cos * p.normal[0] + sin * p.normal[1], -sin * p.normal[0] + cos * p.normal[1]);
                    if nx * self.from_centre.0 + ny * self.from_centre.1 > 0.0 {
                        outward
                    } else {
                        inward
                    }
                }
                None => self.offset,
            }
        } else {
            self.offset + self.gamma[0] * p.dx + self.gamma[1] * p.dy
        }
    }

    /// Where point `p` of a template turned by (cos, sin) appears, relative to where
    /// the turned template has it.
    #[inline]
    pub(crate) fn displacement(&self, p: &TemplatePoint, turn: (f32, f32)) -> (f32, f32) {
        let h = self.height(p, turn);
        let (lx, ly) = self.lever(turn);
        (lx * h, ly * h)
    }
}

/// The level's point offsets rotated by `delta_deg` (counter-clockwise on screen),
/// displaced by the parallax and rounded to whole pixels, for lattice positions on
/// a plane `width` wide.
pub(crate) struct LatticeOffsets {
    xy: Vec<(isize, isize)>,
    /// Row-major index offsets, for positions where every point falls inside.
    linear: Vec<isize>,
    min: (isize, isize),
    max: (isize, isize),
}

impl LatticeOffsets {
    pub(crate) fn new(level: &TemplateLevel, delta_deg: f64, width: usize, parallax: &Parallax) -> Self {
        let (s, c) = delta_deg.to_radians().sin_cos();
        let (s, c) = (s as f32, c as f32);
        let lever = parallax.lever((c, s));
        let xy: Vec<(isize, isize)> = level
            .points
            .iter()
            .map(|p| {
                // A lattice position sits at a pixel centre, so the sample lies in
                // pixel x + round(offset).
                let h = parallax.height(p, (c, s));
                let (px, py) = (lever.0 * h, lever.1 * h);
                let ox = c * p.dx + s * p.dy + px;
                let oy = -s * p.dx + c * p.dy + py;
                (floor_index(ox + 0.5).1, floor_index(oy + 0.5).1)
            })
            .collect();
        let linear = xy.iter().map(|&(x, y)| y * width as isize + x).collect();
        let min = xy.iter().fold((isize::MAX, isize::MAX), |m, &(x, y)| (m.0.min(x), m.1.min(y)));
        let max = xy.iter().fold((isize::MIN, isize::MIN), |m, &(x, y)| (m.0.max(x), m.1.max(y)));
        Self { xy, linear, min, max }
    }
}

/// ZNCC with the reference point at the centre of pixel (x, y), nearest sampling.
fn score_lattice(level: &TemplateLevel, plane: &Plane, offsets: &LatticeOffsets, x: isize, y: isize) -> f32 {
    let inside = x + offsets.min.0 >= 0
        && y + offsets.min.1 >= 0
        && x + offsets.max.0 < plane.width as isize
        && y + offsets.max.1 < plane.height as isize;
    let base = y * plane.width as isize + x;
    combine(level, |range| {
        let mut sums = Sums::default();
        let points = &level.points[range.clone()];
        if inside {
            // The common case, without per-sample clamping.
            for (p, &off) in points.iter().zip(&offsets.linear[range]) {
                sums.add(p, &plane.data[(base + off) as usize]);
            }
        } else {
            for (p, &(ox, oy)) in points.iter().zip(&offsets.xy[range]) {
                sums.add(p, plane.clamped(x + ox, y + oy));
            }
        }
        sums
    })
}

/// [`score_lattice`] at every x of `xs` on row y, in order, each handed to `each`:
/// where two neighbouring positions both hold the template inside the plane, they
/// are summed in one pass over the points. Each position's sums are added in the
/// points' order as alone, so every score is bit for bit [`score_lattice`]'s; but
/// the one pass keeps two independent chains of additions in flight where one
/// position's sums wait on their own previous addition (the loop's bound: it does
/// little else per point).
pub(crate) fn score_lattice_row(
    level: &TemplateLevel,
    plane: &Plane,
    offsets: &LatticeOffsets,
    xs: std::ops::RangeInclusive<isize>,
    y: isize,
    mut each: impl FnMut(isize, f32),
) {
    let rows_inside = y + offsets.min.1 >= 0 && y + offsets.max.1 < plane.height as isize;
    let mut x = *xs.start();
    while x <= *xs.end() {
        let pair_inside =
            rows_inside && x < *xs.end() && x + offsets.min.0 >= 0 && x + 1 + offsets.max.0 < plane.width as isize;
        if !pair_inside {
            each(x, score_lattice(level, plane, offsets, x, y));
            x += 1;
            continue;
        }
        let base = y * plane.width as isize + x;
        let [left, right] = mean_scores(level.sectors.iter().map(|sector| {
            sector.usable.then(|| {
                let (mut left, mut right) = (Sums::default(), Sums::default());
                let range = sector.start..sector.end;
                for (p, &off) in level.points[range.clone()].iter().zip(&offsets.linear[range]) {
                    let i = (base + off) as usize;
                    let pair = &plane.data[i..i + 2];
                    left.add(p, &pair[0]);
                    right.add(p, &pair[1]);
                }
                [left, right].map(|sums| sums.zncc(sector.weight_sum, &sector.channel_weights))
            })
        }));
        each(x, left);
        each(x + 1, right);
        x += 2;
    }
}

/// The level's score from its sectors' sums: the mean ZNCC of the usable sectors.
/// Each sector is normalised on its own, so shading that brightens one side of the
/// object and an occluder over one side disturb that sector's term only. (Dropping
/// the worst sectors as well was measured: it also drops the one small part that
/// tells a mug's angle, its handle, and collapses that object.)
fn combine(level: &TemplateLevel, sums_of: impl FnMut(std::ops::Range<usize>) -> Sums) -> f32 {
    mean_score(each_sector(level, sums_of))
}

/// Each sector's ZNCC from its sums (`None`: not usable, and not summed).
fn each_sector<'a>(
    level: &'a TemplateLevel,
    mut sums_of: impl FnMut(std::ops::Range<usize>) -> Sums + 'a,
) -> impl Iterator<Item = Option<f32>> + 'a {
    level.sectors.iter().map(move |sector| sector_score(sector, &mut sums_of))
}

/// A sector's ZNCC from its sums (`None`: not usable, and not summed).
fn sector_score(sector: &Sector, mut sums_of: impl FnMut(std::ops::Range<usize>) -> Sums) -> Option<f32> {
    sector.usable.then(|| sums_of(sector.start..sector.end).zncc(sector.weight_sum, &sector.channel_weights))
}

/// The level's score from its sectors' own ([`sector_scores`]): their mean over the
/// usable ones.
pub(crate) fn mean_score(scores: impl IntoIterator<Item = Option<f32>>) -> f32 {
    let [mean] = mean_scores(scores.into_iter().map(|z| z.map(|z| [z])));
    mean
}

/// [`mean_score`] of N placements at once, from each usable sector's N scores: per
/// placement the same sum in the sectors' order.
fn mean_scores<const N: usize>(scores: impl IntoIterator<Item = Option<[f32; N]>>) -> [f32; N] {
    let (mut total, mut usable) = ([0.0f32; N], 0);
    for z in scores.into_iter().flatten() {
        for (total, z) in total.iter_mut().zip(z) {
            *total += z;
        }
        usable += 1;
    }
    total.map(|total| total / usable.max(1) as f32)
}

/// ZNCC with the reference point at continuous level coordinates (u, v) and the
/// template turned by `delta_deg` and displaced by the parallax, bilinear sampling.
pub(crate) fn score_continuous(
    level: &TemplateLevel,
    plane: &Plane,
    u: f64,
    v: f64,
    delta_deg: f64,
    parallax: &Parallax,
) -> f32 {
    score_placed(level, plane, &Placement::new(u, v, delta_deg, parallax))
}

/// ZNCC of the template placed by `place`, bilinear sampling.
pub(crate) fn score_placed(level: &TemplateLevel, plane: &Plane, place: &Placement) -> f32 {
    combine(level, |range| placed_sums(level, plane, place, range))
}

/// [`score_placed`] with the sectors summed on rayon's threads, for the steps that
/// run alone on the every-pixel level (the last refinement's Newton steps), where
/// the second core would otherwise idle: each sector's sums are the same in the
/// same order, and their mean is taken in the sectors' order, so the score is bit
/// for bit [`score_placed`]'s. (On the sub-grid levels a score is too little work:
/// waking a thread per score made the last refinement's ascent slower, not faster.)
pub(crate) fn score_placed_parallel(level: &TemplateLevel, plane: &Plane, place: &Placement) -> f32 {
    mean_score(sector_scores(level, plane, place))
}

/// Each sector's own ZNCC with the template placed by `place` (`None`: not usable),
/// the sectors on rayon's threads (see [`score_placed_parallel`]).
pub(crate) fn sector_scores(level: &TemplateLevel, plane: &Plane, place: &Placement) -> Vec<Option<f32>> {
    level
        .sectors
        .par_iter()
        .map(|sector| sector_score(sector, |range| placed_sums(level, plane, place, range)))
        .collect()
}

fn placed_sums(level: &TemplateLevel, plane: &Plane, place: &Placement, range: std::ops::Range<usize>) -> Sums {
    let mut sums = Sums::default();
    for p in &level.points[range] {
        sums.add(p, &place.sample(plane, p));
    }
    sums
}

/// The template placed with its reference point at continuous level coordinates
/// (u, v), turned by `delta_deg`, magnified and displaced by the parallax.
pub(crate) struct Placement {
    u: f32,
    v: f32,
    sin: f32,
    cos: f32,
    /// The magnification times (cos, sin): the offsets' turn and scale at once.
    turn: (f32, f32),
    /// [`Parallax::lever`] at this turn, once per placement.
    lever: (f32, f32),
    /// A copy (a few words), so that a placement can be made and returned where
    /// its parallax is computed.
    parallax: Parallax,
}

impl Placement {
    pub(crate) fn new(u: f64, v: f64, delta_deg: f64, parallax: &Parallax) -> Self {
        Self::magnified(u, v, delta_deg, 1.0, parallax)
    }

    /// The template's offsets scaled by `scale` about its reference point as well (the
    /// camera nearer or farther than in the annotated view); the parallax stays the
    /// model's.
    pub(crate) fn magnified(u: f64, v: f64, delta_deg: f64, scale: f64, parallax: &Parallax) -> Self {
        let (s, c) = delta_deg.to_radians().sin_cos();
        let (sin, cos) = (s as f32, c as f32);
        let turn = ((scale * c) as f32, (scale * s) as f32);
        Self { u: u as f32, v: v as f32, sin, cos, turn, lever: parallax.lever((cos, sin)), parallax: *parallax }
    }

    /// Where point `p` lands, level coordinates.
    #[inline]
    fn position(&self, p: &TemplatePoint) -> (f32, f32) {
        let h = self.parallax.height(p, (self.cos, self.sin));
        let (px, py) = (self.lever.0 * h, self.lever.1 * h);
        let (c, s) = self.turn;
        (self.u + c * p.dx + s * p.dy + px, self.v - s * p.dx + c * p.dy + py)
    }

    /// Where point `p` lands, and how it moves per unit of each of the placement's
    /// parameters: u, v, the angle in degrees and the logarithm of the magnification
    /// (the parallax's own change with them left out: a fraction of a per cent of
    /// the point's).
    #[inline]
    pub(crate) fn locate(&self, p: &TemplatePoint) -> ((f32, f32), [(f32, f32); 4]) {
        let (c, s) = self.turn;
        let (rx, ry) = (c * p.dx + s * p.dy, -s * p.dx + c * p.dy);
        let per_deg = std::f32::consts::PI / 180.0;
        (self.position(p), [(1.0, 0.0), (0.0, 1.0), (per_deg * ry, -per_deg * rx), (rx, ry)])
    }

    /// The plane's features under point `p`, bilinear.
    #[inline]
    pub(crate) fn sample(&self, plane: &Plane, p: &TemplatePoint) -> [f32; 4] {
        let (x, y) = self.position(p);
        plane.bilinear(x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring_point(normal: [f32; 2]) -> TemplatePoint {
        TemplatePoint { dx: 10.0, dy: 0.0, value: [0.0; 4], weight: 1.0, ring: true, normal }
    }

    #[test]
    fn the_vector_sums_are_the_scalar_sums_bit_for_bit() {
        // A fixed pseudo-random sequence of points and pixels.
        let mut state = 12_345u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        let (mut sums, mut scalar) = (Sums::default(), [[0.0f32; 3]; 3]);
        for _ in 0..1000 {
            let value = [next() - 0.5, next() - 0.5, next() - 0.5, 0.0];
            let p = TemplatePoint { value, weight: next(), ..ring_point([0.0; 2]) };
            let x = [next(), next(), next(), next()];
            sums.add(&p, &x);
            for c in 0..3 {
                let wx = p.weight * x[c];
                scalar[0][c] += wx;
                scalar[1][c] += wx * x[c];
                scalar[2][c] += p.value[c] * x[c];
            }
        }
        for (vector, scalar) in [sums.x, sums.xx, sums.tx].iter().zip(scalar) {
            let lanes = vector.to_array();
            assert_eq!(lanes[..3].iter().map(|v| v.to_bits()).collect::<Vec<_>>(), scalar.map(f32::to_bits));
        }
    }

    #[test]
    fn a_row_scored_in_pairs_is_each_position_scored_alone_bit_for_bit() {
        use crate::{AlignConfig, Pyramid, Template};
        use image::{GrayImage, Luma, Rgb, RgbImage};
        use pr3_types::ImagePose;
        // A shaded disc with a notch on a plain platform, seen shifted.
        let draw = |cx: f64, cy: f64| {
            let mut image = RgbImage::from_pixel(160, 120, Rgb([90, 100, 120]));
            let mut mask = GrayImage::new(160, 120);
            for (x, y, p) in image.enumerate_pixels_mut() {
                let (dx, dy) = (f64::from(x) + 0.5 - cx, f64::from(y) + 0.5 - cy);
                if dx.hypot(dy) <= 30.0 && !(dx > 10.0 && dy.abs() < 6.0) {
                    *p = Rgb([(120.0 + 2.0 * dx) as u8, (140.0 - dy) as u8, 60]);
                    mask.put_pixel(x, y, Luma([255]));
                }
            }
            (image, mask)
        };
        let (image, mask) = draw(80.0, 60.0);
        let cfg = AlignConfig::default();
        let template = Template::new(&image, &mask, ImagePose::new(80.0, 60.0, 0.0), 1, &cfg).unwrap();
        let (view, _) = draw(74.0, 63.0);
        let pyramid = Pyramid::new(&view, None, template.features, template.finest, template.coarsest);
        let k = template.finest;
        let (level, plane) = (template.level(k), pyramid.level(k));
        let parallax = template.parallax_at(k, 37.0, 31.0);
        for delta in [0.0, 17.0, 200.0] {
            let offsets = LatticeOffsets::new(level, delta, plane.width, &parallax);
            // Rows and columns from beyond the border (the single, clamped path) to inside.
            let width = plane.width as isize;
            for y in [-3, 0, 5, plane.height as isize / 2, plane.height as isize - 1] {
                let mut row = Vec::new();
                score_lattice_row(level, plane, &offsets, -4..=width + 2, y, |x, z| row.push((x, z)));
                let alone: Vec<_> =
                    (-4..=width + 2).map(|x| (x, score_lattice(level, plane, &offsets, x, y))).collect();
                assert_eq!(
                    row.iter().map(|(x, z)| (*x, z.to_bits())).collect::<Vec<_>>(),
                    alone.iter().map(|(x, z)| (*x, z.to_bits())).collect::<Vec<_>>(),
                    "row {y}, turned {delta}°"
                );
            }
        }
    }

    #[test]
    fn the_ring_follows_the_silhouette_side_its_normal_faces_as_the_template_turns() {
        // The object 100 px right of the image centre.
        let parallax = Parallax {
            from_centre: (100.0, 0.0),
            annotated_from_centre: (0.0, 0.0),
            gamma: [1e-3, 0.0],
            offset: 0.01,
            silhouette: Some((0.03, 0.01)),
        };
        let unturned = (1.0, 0.0);
        // Normal +x faces away from the centre: the top's height; −x toward it.
        assert_eq!(parallax.displacement(&ring_point([1.0, 0.0]), unturned), (3.0, 0.0));
        assert_eq!(parallax.displacement(&ring_point([-1.0, 0.0]), unturned), (1.0, 0.0));
        // Turned a half turn (cos −1, sin 0), the +x normal faces the centre.
        assert_eq!(parallax.displacement(&ring_point([1.0, 0.0]), (-1.0, 0.0)), (1.0, 0.0));
        // Without a silhouette the ring stands at the offset, without γ·o.
        let flat = Parallax { silhouette: None, ..parallax };
        assert_eq!(flat.displacement(&ring_point([1.0, 0.0]), unturned), (1.0, 0.0));
        // The object's own points follow offset + γ·o whatever their normal.
        let own = TemplatePoint { ring: false, normal: [0.0; 2], ..ring_point([0.0; 2]) };
        let (x, y) = parallax.displacement(&own, unturned);
        assert!((x - 2.0).abs() < 1e-6 && y == 0.0, "{x} {y}");
    }

    #[test]
    fn the_lever_is_what_moved_since_the_annotated_view() {
        // Annotated 20 px right of the centre, seen again there unturned: no
        // parallax beyond what the template already shows.
        let parallax = Parallax {
            from_centre: (20.0, 0.0),
            annotated_from_centre: (20.0, 0.0),
            offset: 0.05,
            ..Parallax::default()
        };
        let own = TemplatePoint { ring: false, ..ring_point([0.0; 2]) };
        assert_eq!(parallax.displacement(&own, (1.0, 0.0)), (0.0, 0.0));
        // Turned a half turn in place: the template's baked-in displacement, which
        // pointed right, now points left, so the point must move right by twice it.
        let (x, y) = parallax.displacement(&own, (-1.0, 0.0));
        assert!((x - 2.0).abs() < 1e-6 && y.abs() < 1e-6, "{x} {y}");
        // A quarter turn counter-clockwise on screen (cos 0, sin 1): R·(20, 0) is
        // (0, −20) in image coordinates (v down), so the lever is (20, 20).
        assert_eq!(parallax.lever((0.0, 1.0)), (20.0, 20.0));
    }
}
