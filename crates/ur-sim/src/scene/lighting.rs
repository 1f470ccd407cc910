//! Capture-to-capture variation of a camera image: exposure, white balance, an
//! illumination gradient and sensor noise, so that consecutive captures of a still
//! scene differ as a real camera's do. Mild by design: the inspection cell has its own
//! lighting; the data sets' stronger variations are what the pose model trains for.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// How strongly captures vary, and the seed that makes the variation reproducible
/// (capture n of a scene with seed s is the same image every time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// 0 = every capture the nominal image, 1 = the default mild variation.
    pub strength: f64,
    pub seed: u64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self { strength: 1.0, seed: 0 }
    }
}

impl Lighting {
    /// No variation at all: the textures as the data set holds them.
    pub const NONE: Lighting = Lighting { strength: 0.0, seed: 0 };

    /// The variation of capture `frame`.
    pub fn for_frame(&self, frame: u64, (width, height): (u32, u32)) -> FrameLight {
        let s = self.strength;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ frame.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut around_one = |half_range: f64| 1.0 + s * rng.gen_range(-half_range..=half_range);
        let gain = around_one(0.08);
        let balance = [around_one(0.03), around_one(0.03), around_one(0.03)];
        let direction = rng.gen_range(0.0..std::f64::consts::TAU);
        let amplitude = s * rng.gen_range(0.0..=0.05);
        // A gradient of `amplitude` from the image centre to its edge along `direction`.
        let gradient =
            [2.0 * amplitude * direction.cos() / width as f64, 2.0 * amplitude * direction.sin() / height as f64];
        // Read noise of about 1 DN, as an industrial camera at base gain has.
        let noise = (s > 0.0).then(|| Normal::new(0.0, 1.2 * s).expect("a positive standard deviation"));
        FrameLight { gain, balance, gradient, centre: [width as f64 / 2.0, height as f64 / 2.0], noise, rng }
    }
}

/// The variation of one capture, applied pixel by pixel.
pub struct FrameLight {
    gain: f64,
    balance: [f64; 3],
    gradient: [f64; 2],
    centre: [f64; 2],
    noise: Option<Normal<f64>>,
    rng: ChaCha8Rng,
}

impl FrameLight {
    /// Pixel (u, v)'s colour after this capture's light and noise, rounded to 8 bits.
    pub fn apply(&mut self, rgb: [f64; 3], u: f64, v: f64) -> [u8; 3] {
        let light =
            self.gain * (1.0 + self.gradient[0] * (u - self.centre[0]) + self.gradient[1] * (v - self.centre[1]));
        let mut out = [0u8; 3];
        for c in 0..3 {
            let n = self.noise.map_or(0.0, |noise| noise.sample(&mut self.rng));
            out[c] = (rgb[c] * light * self.balance[c] + n).round().clamp(0.0, 255.0) as u8;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_variation_keeps_the_colour() {
        let mut light = Lighting::NONE.for_frame(7, (100, 50));
        assert_eq!(light.apply([10.4, 200.0, 254.6], 3.0, 40.0), [10, 200, 255]);
    }

    #[test]
    fn the_same_frame_varies_the_same_way_and_another_frame_differently() {
        let lighting = Lighting { strength: 1.0, seed: 3 };
        let sample = |frame| {
            let mut light = lighting.for_frame(frame, (100, 50));
            (0..20).map(|i| light.apply([128.0; 3], i as f64, 10.0)).collect::<Vec<_>>()
        };
        assert_eq!(sample(1), sample(1));
        assert_ne!(sample(1), sample(2));
    }
}
