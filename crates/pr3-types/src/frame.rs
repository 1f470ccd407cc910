//! The grayscale frame the network sees: one image resized to the network input.

use fast_image_resize::images::{Image, ImageRef};
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};
use image::DynamicImage;

/// A grayscale image as row-major f32 intensities in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct GrayFrame {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl GrayFrame {
    /// A frame of `width`×`height` filled with `value`.
    pub fn filled(width: u32, height: u32, value: f32) -> Self {
        Self { width, height, data: vec![value; (width * height) as usize] }
    }

    /// Converts an image to grayscale and resizes it to `width`×`height` with a
    /// triangle (area-like) filter. Training sources and camera images both go
    /// through here, so the network sees one kind of resampling.
    ///
    /// The filter is `fast_image_resize`'s bilinear convolution, the same triangle
    /// kernel stretched over the scale factor as `image`'s `FilterType::Triangle`
    /// (the two agree to 2e-7 on a textured 896×600 image, 1e-6 at a factor that is
    /// not an integer; a test checks it), but vectorised: from the camera's 896×600
    /// to the network's 112×75 the frame takes 1.1 ms instead of 2.8, on the path
    /// the network waits on (`bench/RESULTS.md`, session 37).
    pub fn from_image(img: &DynamicImage, width: u32, height: u32) -> Self {
        let gray = img.to_luma32f();
        if gray.dimensions() == (width, height) {
            return Self { width, height, data: gray.into_raw() };
        }
        if gray.width() == 0 || gray.height() == 0 || width == 0 || height == 0 {
            // Nothing to sample from, or nothing to fill: `image`'s behaviour.
            return Self::filled(width, height, 0.0);
        }
        let source = ImageRef::new(gray.width(), gray.height(), bytemuck::cast_slice(gray.as_raw()), PixelType::F32)
            .expect("an f32 buffer of the image's own size is an F32 image");
        let mut resized = Image::new(width, height, PixelType::F32);
        let triangle = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::Bilinear));
        Resizer::new().resize(&source, &mut resized, &triangle).expect("source and destination are both F32");
        Self { width, height, data: bytemuck::pod_collect_to_vec(resized.buffer()) }
    }

    /// [`GrayFrame::from_image`] with `image`'s own triangle filter: what the frames
    /// were made with before (session 36 and earlier), kept to check the two agree.
    #[cfg(test)]
    fn from_image_by_image_crate(img: &DynamicImage, width: u32, height: u32) -> Self {
        let resized = image::imageops::resize(&img.to_luma32f(), width, height, image::imageops::FilterType::Triangle);
        Self { width, height, data: resized.into_raw() }
    }

    /// The value at integer pixel (x, y).
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> f32 {
        self.data[(y * self.width + x) as usize]
    }

    /// Samples bilinearly at continuous pixel coordinates (pixel centres at
    /// integer + 0.5), reflecting at the borders so warped content never shows a
    /// hard constant-colour edge.
    #[inline]
    pub fn sample_reflect(&self, x: f32, y: f32) -> f32 {
        let (w, h) = (self.width as i64, self.height as i64);
        bilinear(x, y, |i, j| self.data[(reflect(j, h) * w + reflect(i, w)) as usize])
    }

    /// The `size`×`size` window whose centre is the continuous point `center`,
    /// sampled bilinearly with reflection at the borders: what a warp by a pure
    /// translation taking `center` to the window's centre gives.
    pub fn window(&self, center: (f64, f64), size: u32) -> Self {
        let half = size as f64 / 2.0;
        let (x0, y0) = ((center.0 - half) as f32, (center.1 - half) as f32);
        let mut data = Vec::with_capacity((size * size) as usize);
        for y in 0..size {
            for x in 0..size {
                data.push(self.sample_reflect(x0 + x as f32 + 0.5, y0 + y as f32 + 0.5));
            }
        }
        Self { width: size, height: size, data }
    }

    /// Samples bilinearly, with zero outside the image (for masks and heatmaps).
    #[inline]
    pub fn sample_zero(&self, x: f32, y: f32) -> f32 {
        let (w, h) = (self.width as i64, self.height as i64);
        bilinear(x, y, |i, j| if i < 0 || j < 0 || i >= w || j >= h { 0.0 } else { self.data[(j * w + i) as usize] })
    }
}

/// Bilinear interpolation at continuous coordinates (pixel centres at integer +
/// 0.5) of the pixel values that `get(column, row)` returns.
#[inline]
fn bilinear(x: f32, y: f32, get: impl Fn(i64, i64) -> f32) -> f32 {
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (ax, ay) = (fx - x0, fy - y0);
    let (i, j) = (x0 as i64, y0 as i64);
    let top = get(i, j) * (1.0 - ax) + get(i + 1, j) * ax;
    let bottom = get(i, j + 1) * (1.0 - ax) + get(i + 1, j + 1) * ax;
    top * (1.0 - ay) + bottom * ay
}

/// Reflects an index into [0, n) (mirror without repeating the edge pixel twice).
fn reflect(i: i64, n: i64) -> i64 {
    // Inside is the common case; the division below is not cheap.
    if (0..n).contains(&i) {
        return i;
    }
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let m = i.rem_euclid(period);
    if m < n {
        m
    } else {
        period - m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_is_centred_on_its_point() {
        let mut f = GrayFrame::filled(10, 8, 0.0);
        f.data[3 * 10 + 6] = 1.0; // pixel (6, 3)
                                  // A 4-px window about the corner (6, 3) has that corner at its own centre
                                  // (2, 2), so pixel (6, 3) of the frame is its pixel (2, 2).
        let w = f.window((6.0, 3.0), 4);
        assert_eq!((w.width, w.height), (4, 4));
        assert_eq!(w.at(2, 2), 1.0);
        assert_eq!(w.data.iter().sum::<f32>(), 1.0);
        // Half a pixel further, the pixel is shared among four.
        let w = f.window((6.5, 3.5), 4);
        assert!((w.at(1, 1) - 0.25).abs() < 1e-6 && (w.at(2, 2) - 0.25).abs() < 1e-6);
    }

    #[test]
    fn bilinear_sampling_at_centres_and_between() {
        let f = GrayFrame { width: 2, height: 1, data: vec![0.0, 1.0] };
        assert_eq!(f.sample_reflect(0.5, 0.5), 0.0);
        assert_eq!(f.sample_reflect(1.5, 0.5), 1.0);
        assert!((f.sample_reflect(1.0, 0.5) - 0.5).abs() < 1e-6);
        assert_eq!(f.sample_zero(-0.5, 0.5), 0.0);
        assert!((f.sample_zero(2.0, 0.5) - 0.5).abs() < 1e-6);
    }

    /// An RGB image with edges, gradients and fine texture (a camera image's kind
    /// of content): every pixel differs from its neighbours.
    fn textured(width: u32, height: u32) -> DynamicImage {
        DynamicImage::ImageRgb8(image::RgbImage::from_fn(width, height, |x, y| {
            let edge = if (x / 37 + y / 23) % 2 == 0 { 60 } else { 0 };
            let grain = (x.wrapping_mul(7919) ^ y.wrapping_mul(104_729)) % 41;
            image::Rgb([(x % 256) as u8, (edge + grain + y % 150) as u8, ((x * y) % 199) as u8])
        }))
    }

    #[test]
    fn the_frame_is_the_triangle_filter_that_the_image_crate_computes() {
        // Down by the camera-to-network factor, by a factor that is not an integer,
        // and up: each pixel as `image`'s Triangle gives it, to float rounding.
        for ((w, h), (nw, nh)) in [((896, 600), (112, 75)), ((300, 201), (97, 64)), ((40, 30), (64, 48))] {
            let image = textured(w, h);
            let fast = GrayFrame::from_image(&image, nw, nh);
            let reference = GrayFrame::from_image_by_image_crate(&image, nw, nh);
            assert_eq!((fast.width, fast.height, fast.data.len()), (nw, nh, (nw * nh) as usize));
            let worst = fast.data.iter().zip(&reference.data).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(worst < 1e-5, "{w}×{h} → {nw}×{nh}: {worst} apart");
        }
    }

    #[test]
    fn a_frame_of_the_image_size_is_its_gray_and_an_empty_image_gives_zeros() {
        let image = textured(16, 9);
        assert_eq!(GrayFrame::from_image(&image, 16, 9).data, image.to_luma32f().into_raw());
        let empty = DynamicImage::ImageRgb8(image::RgbImage::new(0, 0));
        assert_eq!(GrayFrame::from_image(&empty, 4, 3), GrayFrame::filled(4, 3, 0.0));
    }

    #[test]
    fn reflect_mirrors_indices() {
        assert_eq!(reflect(-1, 4), 1);
        assert_eq!(reflect(4, 4), 2);
        assert_eq!(reflect(7, 4), 1);
        assert_eq!(reflect(3, 4), 3);
    }
}
