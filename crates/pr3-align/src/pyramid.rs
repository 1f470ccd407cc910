//! Image pyramids by 2×2 box averaging.
//!
//! Level k is the image at scale 1/2^k. Pixel j of level k+1 covers pixels 2j and
//! 2j+1 of level k, so with the corner-origin convention of the labels a point at
//! native coordinate x sits at x / 2^k on level k, exactly.

use image::RgbImage;
use serde::{Deserialize, Serialize};
use wide::f32x4;

/// The three channels the correlation compares.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Features {
    /// Red, green, blue.
    Rgb,
    /// Two opponent chromaticities, (R − G)/S and (R + G − 2B)/S with S = R + G + B,
    /// and the intensity S/3. The chromaticities do not change when shading or a
    /// light change scales a surface's brightness, which raw RGB does: on a curved,
    /// uniformly coloured object the shading pattern otherwise outvotes its shape.
    #[default]
    Opponent,
    /// The two opponent chromaticities alone: blind to shading and highlights on
    /// white or grey surfaces, and so to anything of an object without colour.
    Chroma,
}

/// Chromaticities of pixels darker than this (of full scale 3) are damped: in
/// shadows and on black surfaces they are mostly noise.
const DARK: f32 = 0.15;

/// One pyramid level: row-major RGBA pixels as f32 in [0, 1]. The fourth channel
/// carries a template's mask coverage and is 0 for camera images.
#[derive(Clone, Debug)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<[f32; 4]>,
}

/// ⌊v⌋, as a float and as an index, without the libm call that `f32::floor` is on
/// the default x86-64 target (it has no SSE4.1 rounding instruction): a truncating
/// cast, one less for a negative value with a fraction, and the index from that
/// integer rather than from a second (saturating) conversion of the float. Exact:
/// where |v| < 2²³ every f32's integer part is an i32, and every f32 beyond is an
/// integer already (±∞ and NaN their own floor). Without a call in it, the sums of
/// the loops it is inlined into stay in registers.
#[inline(always)]
pub(crate) fn floor_index(v: f32) -> (f32, isize) {
    if v.abs() < 8_388_608.0 {
        let t = v as i32;
        let t = if t as f32 > v { t - 1 } else { t };
        (t as f32, t as isize)
    } else {
        beyond_i32(v)
    }
}

/// [`floor_index`] where |v| ≥ 2²³ or NaN: a separate, cold function, so that the
/// common path stays a branch to it (computed beside it, the saturating cast cost
/// the correlation loops more than the branch).
#[cold]
#[inline(never)]
fn beyond_i32(v: f32) -> (f32, isize) {
    (v, v as isize)
}

impl Plane {
    /// An RGB image (and `alpha`, if given, the same size) as a plane, colour
    /// channels in [0, 1]. `shrink` = 2^k box-averages it down to level k on the way.
    fn from_rgb(image: &RgbImage, alpha: Option<&image::GrayImage>, shrink: usize) -> Self {
        let (w, h) = (image.width() as usize / shrink, image.height() as usize / shrink);
        let (rgb, stride) = (image.as_raw(), image.width() as usize);
        let norm = 1.0 / (255.0 * (shrink * shrink) as f32);
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let mut p = [0.0f32; 4];
                for yy in y * shrink..(y + 1) * shrink {
                    for xx in x * shrink..(x + 1) * shrink {
                        let i = yy * stride + xx;
                        for c in 0..3 {
                            p[c] += f32::from(rgb[3 * i + c]);
                        }
                        p[3] += alpha.map_or(0.0, |m| f32::from(m.as_raw()[i]));
                    }
                }
                data.push(p.map(|v| v * norm));
            }
        }
        Self { width: w, height: h, data }
    }

    /// Converts colour channels 0-2 to `features` in place (channel 3 is kept).
    fn convert(&mut self, features: Features) {
        if features == Features::Rgb {
            return;
        }
        for p in &mut self.data {
            let [r, g, b, a] = *p;
            let s = r + g + b;
            let d = s.max(DARK);
            let intensity = if features == Features::Opponent { s / 3.0 } else { 0.0 };
            *p = [(r - g) / d, (r + g - 2.0 * b) / d, intensity, a];
        }
    }

    /// The pixel at (x, y), with coordinates clamped into the plane: samples that
    /// fall outside repeat the border instead of failing.
    #[inline]
    pub fn clamped(&self, x: isize, y: isize) -> &[f32; 4] {
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        &self.data[y * self.width + x]
    }

    /// The four pixels around continuous coordinates (pixel centres at integer + 0.5,
    /// clamped at the border) as vectors of their four channels, top-left, top-right,
    /// bottom-left, bottom-right, and the fractions across them along x and y.
    #[inline(always)]
    fn taps(&self, x: f32, y: f32) -> ([f32x4; 4], f32x4, f32x4) {
        let (fx, fy) = (x - 0.5, y - 0.5);
        let ((fx0, x0), (fy0, y0)) = (floor_index(fx), floor_index(fy));
        let (ax, ay) = (fx - fx0, fy - fy0);
        // Nearly every sample lies inside, where the four taps need no clamping
        // (clamping them all was 6 % of an evaluation's time).
        let inside = x0 >= 0 && y0 >= 0 && x0 + 1 < self.width as isize && y0 + 1 < self.height as isize;
        let (p00, p10, p01, p11) = if inside {
            let i = y0 as usize * self.width + x0 as usize;
            let (top, bottom) = (&self.data[i..i + 2], &self.data[i + self.width..i + self.width + 2]);
            (&top[0], &top[1], &bottom[0], &bottom[1])
        } else {
            (self.clamped(x0, y0), self.clamped(x0 + 1, y0), self.clamped(x0, y0 + 1), self.clamped(x0 + 1, y0 + 1))
        };
        ([p00, p10, p01, p11].map(|p| f32x4::new(*p)), f32x4::splat(ax), f32x4::splat(ay))
    }

    /// Bilinear sample at continuous coordinates with pixel centres at
    /// integer + 0.5, clamped at the border.
    #[inline(always)]
    pub fn bilinear(&self, x: f32, y: f32) -> [f32; 4] {
        // All four channels as one vector (SSE, NEON): per lane the scalar formula's
        // operations in its order, so bit for bit its result.
        let ([p00, p10, p01, p11], ax, ay) = self.taps(x, y);
        let top = p00 + (p10 - p00) * ax;
        let bottom = p01 + (p11 - p01) * ax;
        (top + (bottom - top) * ay).to_array()
    }

    /// [`Plane::bilinear`] and its derivatives along x and y (of the bilinear
    /// interpolant, from the same four taps): what a Gauss-Newton step needs.
    #[inline]
    pub fn bilinear_with_gradient(&self, x: f32, y: f32) -> [[f32; 4]; 3] {
        let ([p00, p10, p01, p11], ax, ay) = self.taps(x, y);
        let top = p00 + (p10 - p00) * ax;
        let bottom = p01 + (p11 - p01) * ax;
        let (d_top, d_bottom) = (p10 - p00, p11 - p01);
        [
            (top + (bottom - top) * ay).to_array(),
            (d_top + (d_bottom - d_top) * ay).to_array(),
            (bottom - top).to_array(),
        ]
    }

    /// The next coarser level: 2×2 box average (an odd last row or column is dropped).
    pub fn half(&self) -> Self {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            let r0 = &self.data[2 * y * self.width..];
            let r1 = &self.data[(2 * y + 1) * self.width..];
            for x in 0..w {
                let mut p = [0.0; 4];
                for c in 0..4 {
                    p[c] = 0.25 * (r0[2 * x][c] + r0[2 * x + 1][c] + r1[2 * x][c] + r1[2 * x + 1][c]);
                }
                data.push(p);
            }
        }
        Self { width: w, height: h, data }
    }
}

/// Levels `first` to `last` of an image: level k is the image box-averaged by 2^k,
/// then converted to the features (so that every level, of the template and of a
/// camera image alike, is made the same way).
#[derive(Clone, Debug)]
pub struct Pyramid {
    first: usize,
    levels: Vec<Plane>,
}

impl Pyramid {
    /// Builds levels `first..=last`; `alpha` (a mask, the image's size) becomes
    /// channel 3.
    pub fn new(
        image: &RgbImage,
        alpha: Option<&image::GrayImage>,
        features: Features,
        first: usize,
        last: usize,
    ) -> Self {
        let mut levels = vec![Plane::from_rgb(image, alpha, 1 << first)];
        for _ in first..last {
            let next = levels.last().expect("at least the first level").half();
            levels.push(next);
        }
        for plane in &mut levels {
            plane.convert(features);
        }
        Self { first, levels }
    }

    /// Level `k` (scale 1/2^k); panics outside the levels built.
    pub fn level(&self, k: usize) -> &Plane {
        &self.levels[k - self.first]
    }
}

/// `image` at `size` (the same camera at another resolution setting), borrowed when
/// it already is.
pub(crate) fn resized(image: &RgbImage, size: (u32, u32)) -> std::borrow::Cow<'_, RgbImage> {
    if image.dimensions() == size {
        std::borrow::Cow::Borrowed(image)
    } else {
        std::borrow::Cow::Owned(image::imageops::resize(image, size.0, size.1, image::imageops::FilterType::Triangle))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_averages_blocks_and_keeps_corner_origin() {
        let mut img = RgbImage::new(4, 2);
        img.put_pixel(0, 0, image::Rgb([255, 0, 0]));
        img.put_pixel(3, 1, image::Rgb([0, 255, 0]));
        let half = Plane::from_rgb(&img, None, 1).half();
        assert_eq!(Plane::from_rgb(&img, None, 2).data, half.data, "direct and stepwise shrink agree");
        assert_eq!((half.width, half.height), (2, 1));
        assert!((half.data[0][0] - 0.25).abs() < 1e-6 && half.data[0][1] == 0.0);
        assert!((half.data[1][1] - 0.25).abs() < 1e-6 && half.data[1][0] == 0.0);
    }

    #[test]
    fn the_cast_floor_is_floor() {
        let mut values: Vec<f32> = (-20_000..20_000).map(|i| i as f32 * 0.0371).collect();
        values.extend([-1.0, -0.5, -1e-7, 0.0, 1e-7, 0.5, 8_388_607.5, -8_388_607.5, 8_388_608.0, 1e9, -1e9]);
        values.extend([f32::MAX, f32::MIN, f32::INFINITY, f32::NEG_INFINITY]);
        for v in values {
            // == holds ±0 equal: -0.0 comes out as 0.0, which samples the same pixel.
            let (f, i) = floor_index(v);
            assert_eq!((f, i), (v.floor(), v.floor() as isize), "{v}");
        }
        assert!(floor_index(f32::NAN).0.is_nan());
        assert_eq!(floor_index(f32::NAN).1, 0);
    }

    #[test]
    fn bilinear_is_the_same_inside_and_at_the_border() {
        // 3×2 plane: the fast path (inside) and the clamped one agree where both apply.
        let mut img = RgbImage::new(3, 2);
        for (i, p) in img.pixels_mut().enumerate() {
            *p = image::Rgb([40 * i as u8, 255 - 30 * i as u8, 7 * i as u8]);
        }
        let plane = Plane::from_rgb(&img, None, 1);
        let clamped = |x: f32, y: f32| {
            let (fx, fy) = (x - 0.5, y - 0.5);
            let (x0, y0) = (fx.floor(), fy.floor());
            let (ax, ay) = (fx - x0, fy - y0);
            let (x0, y0) = (x0 as isize, y0 as isize);
            let tap = |dx, dy| plane.clamped(x0 + dx, y0 + dy);
            std::array::from_fn::<f32, 4, _>(|c| {
                let top = tap(0, 0)[c] + (tap(1, 0)[c] - tap(0, 0)[c]) * ax;
                let bottom = tap(0, 1)[c] + (tap(1, 1)[c] - tap(0, 1)[c]) * ax;
                top + (bottom - top) * ay
            })
        };
        for (x, y) in [(1.2, 0.9), (2.4, 1.5), (0.5, 0.5), (2.5, 1.5), (0.1, 1.9), (-3.0, 0.7), (2.9, 5.0)] {
            assert_eq!(plane.bilinear(x, y), clamped(x, y), "at ({x}, {y})");
        }
    }

    #[test]
    fn bilinear_hits_pixel_centres_and_interpolates_between() {
        let mut img = RgbImage::new(2, 1);
        img.put_pixel(1, 0, image::Rgb([255, 255, 255]));
        let plane = Plane::from_rgb(&img, None, 1);
        assert_eq!(plane.bilinear(0.5, 0.5)[0], 0.0);
        assert_eq!(plane.bilinear(1.5, 0.5)[0], 1.0);
        assert!((plane.bilinear(1.0, 0.5)[0] - 0.5).abs() < 1e-6);
        // Outside: the border repeats.
        assert_eq!(plane.bilinear(9.0, -3.0)[0], 1.0);
    }
}
