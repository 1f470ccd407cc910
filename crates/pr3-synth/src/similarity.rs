//! 2-D similarity transforms in image coordinates (u right, v down).

use nalgebra::{Matrix3, Point2, Vector2};

/// A similarity transform p' = t + s·R(θ)·p in image coordinates. `θ` turns
/// counter-clockwise on screen, the same sense as the pose angle, so rotating an
/// object by `Δθ` adds `Δθ` to its pose angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    matrix: Matrix3<f64>,
}

impl Similarity {
    /// The identity.
    pub fn identity() -> Self {
        Self { matrix: Matrix3::identity() }
    }

    /// Rotates by `angle_deg` (counter-clockwise on screen) and scales by `scale`
    /// about `pivot`, then moves `pivot` to `target`.
    pub fn about(pivot: (f64, f64), target: (f64, f64), angle_deg: f64, scale: f64) -> Self {
        let (s, c) = angle_deg.to_radians().sin_cos();
        // With v pointing down, a counter-clockwise turn on screen maps +u to -v.
        let r = nalgebra::Matrix2::new(c, s, -s, c) * scale;
        let p = Vector2::new(pivot.0, pivot.1);
        let t = Vector2::new(target.0, target.1) - r * p;
        let mut m = Matrix3::identity();
        m.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
        m.fixed_view_mut::<2, 1>(0, 2).copy_from(&t);
        Self { matrix: m }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: (f64, f64)) -> (f64, f64) {
        let q = self.matrix.transform_point(&Point2::new(p.0, p.1));
        (q.x, q.y)
    }

    /// The inverse transform (a similarity is always invertible for scale > 0).
    pub fn inverse(&self) -> Self {
        let inv = self.matrix.try_inverse().expect("similarity with zero scale");
        Self { matrix: inv }
    }

    /// `self` after `first`: applies `first`, then `self`.
    pub fn after(&self, first: &Similarity) -> Self {
        Self { matrix: self.matrix * first.matrix }
    }

    /// The rotation angle in degrees, counter-clockwise on screen.
    pub fn angle_deg(&self) -> f64 {
        (self.matrix[(0, 1)]).atan2(self.matrix[(0, 0)]).to_degrees()
    }

    /// The scale factor.
    pub fn scale(&self) -> f64 {
        self.matrix[(0, 0)].hypot(self.matrix[(0, 1)])
    }

    /// The 3×3 homogeneous matrix.
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.matrix
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_clockwise_on_screen_turns_plus_u_to_minus_v() {
        let s = Similarity::about((0.0, 0.0), (0.0, 0.0), 90.0, 1.0);
        let (u, v) = s.apply((1.0, 0.0));
        assert!(u.abs() < 1e-12 && (v + 1.0).abs() < 1e-12);
        assert!((s.angle_deg() - 90.0).abs() < 1e-9);
    }

    #[test]
    fn pivot_goes_to_target_and_inverse_undoes() {
        let s = Similarity::about((10.0, 20.0), (50.0, 5.0), 37.0, 1.3);
        let (u, v) = s.apply((10.0, 20.0));
        assert!((u - 50.0).abs() < 1e-12 && (v - 5.0).abs() < 1e-12);
        let p = s.inverse().apply(s.apply((3.0, -4.0)));
        assert!((p.0 - 3.0).abs() < 1e-9 && (p.1 + 4.0).abs() < 1e-9);
        assert!((s.scale() - 1.3).abs() < 1e-12);
        let twice = s.after(&s);
        assert!((twice.angle_deg() - 74.0).abs() < 1e-9);
    }
}
