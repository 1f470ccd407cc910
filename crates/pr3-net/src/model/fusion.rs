//! Image-coordinate fusion (paper eq. 1): {I, I⊙Cu, I+Cu, I⊙Cv, I+Cv}.

use tch::{Kind, Tensor};

/// Normalised coordinate maps of an H×W image, each 1×1×H×W:
/// Cu = j/W and Cv = i/H for 1-based column j and row i (eq. 1, read with W for
/// columns and H for rows), so both run over (0, 1].
pub fn coordinate_maps(height: i64, width: i64, device: tch::Device) -> (Tensor, Tensor) {
    let opts = (Kind::Float, device);
    let cu = (Tensor::arange_start(1, width + 1, opts) / width as f64)
        .view([1, 1, 1, width])
        .expand([1, 1, height, width], false);
    let cv = (Tensor::arange_start(1, height + 1, opts) / height as f64)
        .view([1, 1, height, 1])
        .expand([1, 1, height, width], false);
    (cu, cv)
}

/// Fuses N×1×H×W images with the coordinate maps into N×5×H×W, or returns the
/// images unchanged when `coord_maps` is off (the ablation without CM).
pub fn fuse(images: &Tensor, coord_maps: bool) -> Tensor {
    if !coord_maps {
        return images.shallow_clone();
    }
    let size = images.size();
    let (n, h, w) = (size[0], size[2], size[3]);
    let (cu, cv) = coordinate_maps(h, w, images.device());
    let (cu, cv) = (cu.expand([n, 1, h, w], false), cv.expand([n, 1, h, w], false));
    Tensor::cat(&[images.shallow_clone(), images * &cu, images + &cu, images * &cv, images + &cv], 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fusion_channels_have_the_paper_values() {
        let img = Tensor::from_slice(&[0.5f32, 1.0, 0.0, 0.25, 0.8, 0.1]).view([1, 1, 2, 3]);
        let fused = fuse(&img, true);
        assert_eq!(fused.size(), vec![1, 5, 2, 3]);
        let at = |c: i64, i: i64, j: i64| fused.double_value(&[0, c, i, j]);
        // Pixel (row 1, column 2) in 0-based indices: Cu = 3/3, Cv = 2/2.
        assert!((at(0, 1, 2) - 0.1).abs() < 1e-6);
        assert!((at(1, 1, 2) - 0.1).abs() < 1e-6);
        assert!((at(2, 1, 2) - 1.1).abs() < 1e-6);
        assert!((at(3, 1, 2) - 0.1).abs() < 1e-6);
        assert!((at(4, 1, 2) - 1.1).abs() < 1e-6);
        // Pixel (row 0, column 0): Cu = 1/3, Cv = 1/2.
        assert!((at(1, 0, 0) - 0.5 / 3.0).abs() < 1e-6);
        assert!((at(2, 0, 0) - (0.5 + 1.0 / 3.0)).abs() < 1e-6);
        assert!((at(3, 0, 0) - 0.25).abs() < 1e-6);
        assert!((at(4, 0, 0) - 1.0).abs() < 1e-6);
        assert_eq!(fuse(&img, false).size(), vec![1, 1, 2, 3]);
    }
}
