//! Translating image tensors for the consistency loss (eq. 7).

use tch::Tensor;

/// Moves the content of each C×H×W image of an N×C×H×W batch by its integer
/// (Δu, Δv) (positive = right/down), filling the uncovered border by reflection.
/// So an object at (u, v) in `images` is at (u + Δu, v + Δv) in the result.
pub fn translate(images: &Tensor, shifts: &[(i64, i64)]) -> Tensor {
    let size = images.size();
    let (h, w) = (size[2], size[3]);
    let pad = shifts.iter().map(|&(du, dv)| du.abs().max(dv.abs())).max().unwrap_or(0);
    if pad == 0 {
        return images.shallow_clone();
    }
    assert!(pad < h.min(w), "shift {pad} too large for {w}x{h}");
    let padded = images.reflection_pad2d([pad, pad, pad, pad]);
    let moved: Vec<Tensor> = shifts
        .iter()
        .enumerate()
        .map(|(i, &(du, dv))| padded.get(i as i64).narrow(2, pad - du, w).narrow(1, pad - dv, h))
        .collect();
    Tensor::stack(&moved, 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_moves_by_plus_shift() {
        let img = Tensor::zeros([1, 1, 8, 10], (tch::Kind::Float, tch::Device::Cpu));
        let _ = img.get(0).get(0).get(3).get(4).fill_(1.0); // row 3, column 4
        let moved = translate(&img, &[(2, -1)]);
        assert_eq!(moved.size(), vec![1, 1, 8, 10]);
        assert_eq!(moved.double_value(&[0, 0, 2, 6]), 1.0);
        assert_eq!(moved.sum(tch::Kind::Float).double_value(&[]), 1.0);
    }
}
