use nalgebra::{Matrix3, Matrix4, Point3, Rotation3, Vector3};

use crate::{CoreError, Result};

/// A similarity transform `x' = s * R * x + t` (object to camera, paper eq. 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    /// Rotation `R`.
    pub rotation: Rotation3<f64>,
    /// Translation `t` (metres).
    pub translation: Vector3<f64>,
    /// Uniform scale `s > 0`.
    pub scale: f64,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// Validated constructor.
    ///
    /// # Errors
    /// [`CoreError::InvalidTransform`] for a non-positive or non-finite scale
    /// or a non-finite translation.
    pub fn new(rotation: Rotation3<f64>, translation: Vector3<f64>, scale: f64) -> Result<Self> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(CoreError::InvalidTransform(format!(
                "scale must be finite and positive, got {scale}"
            )));
        }
        if !translation.iter().all(|v| v.is_finite()) {
            return Err(CoreError::InvalidTransform(format!(
                "translation must be finite, got {translation:?}"
            )));
        }
        if !rotation.matrix().iter().all(|v| v.is_finite()) {
            return Err(CoreError::InvalidTransform(
                "rotation must be finite".into(),
            ));
        }
        Ok(Self {
            rotation,
            translation,
            scale,
        })
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// A rigid transform (scale 1).
    pub fn rigid(rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
            scale: 1.0,
        }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * p.coords * self.scale + self.translation)
    }

    /// Applies the transform to an `f32` point.
    pub fn apply_f32(&self, p: &Point3<f32>) -> Point3<f32> {
        self.apply(&p.cast::<f64>()).cast::<f32>()
    }

    /// Applies only the linear part `s * R` (for directions and offsets).
    pub fn apply_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * v * self.scale
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Sim3) -> Sim3 {
        Sim3 {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation * self.scale + self.translation,
            scale: self.scale * other.scale,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Sim3 {
        let r_inv = self.rotation.inverse();
        let s_inv = 1.0 / self.scale;
        Sim3 {
            rotation: r_inv,
            translation: -(r_inv * self.translation) * s_inv,
            scale: s_inv,
        }
    }

    /// The homogeneous 4x4 matrix `[[sR, t], [0, 1]]` (the NOCS `sRT`).
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        let sr = self.rotation.matrix() * self.scale;
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&sr);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// Decomposes a homogeneous `sRT` matrix: `s = cbrt(det(sR))`, `R = sR / s`
    /// re-orthonormalised.
    ///
    /// # Errors
    /// [`CoreError::InvalidTransform`] when the last row is not `[0,0,0,1]`,
    /// the determinant is not positive, or `sR / s` is not a rotation to
    /// within `1e-3`.
    pub fn from_matrix(m: &Matrix4<f64>) -> Result<Self> {
        if !m.iter().all(|v| v.is_finite()) {
            return Err(CoreError::InvalidTransform(
                "matrix has non-finite entries".into(),
            ));
        }
        let last = m.fixed_view::<1, 4>(3, 0);
        if (last - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0)).norm() > 1e-9 {
            return Err(CoreError::InvalidTransform(format!(
                "last row must be [0, 0, 0, 1], got {last}"
            )));
        }
        let sr: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let det = sr.determinant();
        if det.is_nan() || det <= 0.0 {
            return Err(CoreError::InvalidTransform(format!(
                "the 3x3 block must have a positive determinant, got {det}"
            )));
        }
        let scale = det.cbrt();
        let r = sr / scale;
        let orth_err = (r.transpose() * r - Matrix3::identity()).norm();
        if orth_err > 1e-3 {
            return Err(CoreError::InvalidTransform(format!(
                "the 3x3 block is not a scaled rotation (|R^T R - I| = {orth_err:.2e}); \
                 anisotropic scales belong in the box extents"
            )));
        }
        let rotation = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
        Self::new(rotation, m.fixed_view::<3, 1>(0, 3).into_owned(), scale)
    }

    /// Geodesic angle between the rotations of two transforms, in radians,
    /// accurate near 0 and near π (see [`rotation_angle`]).
    pub fn rotation_angle_rad(&self, other: &Sim3) -> f64 {
        rotation_angle(&(self.rotation.inverse() * other.rotation))
    }

    /// Geodesic angle between the rotations of two transforms, in degrees.
    pub fn rotation_angle_deg(&self, other: &Sim3) -> f64 {
        self.rotation_angle_rad(other).to_degrees()
    }
}

/// Angle of a rotation in `[0, π]`, as `atan2(|skew part| , (tr − 1) / 2)`:
/// unlike `acos((tr − 1) / 2)` it neither returns NaN when rounding pushes the
/// cosine past ±1 nor loses precision near 0.
pub fn rotation_angle(r: &Rotation3<f64>) -> f64 {
    let m = r.matrix();
    let cos = ((m.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let sin = 0.5
        * Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        )
        .norm();
    sin.atan2(cos)
}

impl std::ops::Mul for Sim3 {
    type Output = Sim3;
    fn mul(self, rhs: Sim3) -> Sim3 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_sim3() -> impl Strategy<Value = Sim3> {
        (
            prop::array::uniform3(-3.2..3.2f64),
            prop::array::uniform3(-5.0..5.0f64),
            0.05..5.0f64,
        )
            .prop_map(|(aa, t, s)| Sim3 {
                rotation: Rotation3::new(Vector3::from(aa)),
                translation: Vector3::from(t),
                scale: s,
            })
    }

    fn arb_point() -> impl Strategy<Value = Point3<f64>> {
        prop::array::uniform3(-2.0..2.0f64).prop_map(Point3::from)
    }

    proptest! {
        #[test]
        fn inverse_round_trip(t in arb_sim3(), p in arb_point()) {
            let q = t.inverse().apply(&t.apply(&p));
            prop_assert!((q - p).norm() < 1e-9);
            let id = t.compose(&t.inverse());
            prop_assert!((id.scale - 1.0).abs() < 1e-12);
            prop_assert!(id.translation.norm() < 1e-9);
            prop_assert!((id.rotation.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-12);
        }

        #[test]
        fn compose_matches_sequential_application(a in arb_sim3(), b in arb_sim3(), p in arb_point()) {
            let lhs = a.compose(&b).apply(&p);
            let rhs = a.apply(&b.apply(&p));
            prop_assert!((lhs - rhs).norm() < 1e-9 * (1.0 + rhs.coords.norm()));
        }

        #[test]
        fn matrix_round_trip(t in arb_sim3(), p in arb_point()) {
            let m = t.to_matrix();
            let back = Sim3::from_matrix(&m).unwrap();
            prop_assert!((back.scale - t.scale).abs() < 1e-9 * t.scale);
            prop_assert!((back.apply(&p) - t.apply(&p)).norm() < 1e-8);
            let hp = m * p.to_homogeneous();
            prop_assert!((hp.xyz() - t.apply(&p).coords).norm() < 1e-9 * (1.0 + hp.norm()));
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(Sim3::new(Rotation3::identity(), Vector3::zeros(), 0.0).is_err());
        assert!(Sim3::new(Rotation3::identity(), Vector3::zeros(), f64::NAN).is_err());
        assert!(Sim3::new(Rotation3::identity(), Vector3::new(f64::NAN, 0.0, 0.0), 1.0).is_err());
        let mut reflect = Matrix4::identity();
        reflect[(0, 0)] = -1.0;
        assert!(matches!(
            Sim3::from_matrix(&reflect),
            Err(CoreError::InvalidTransform(_))
        ));
        let mut aniso = Matrix4::identity();
        aniso[(0, 0)] = 2.0;
        assert!(Sim3::from_matrix(&aniso).is_err());
    }

    #[test]
    fn rotation_angle_is_robust() {
        for t in [
            0.0,
            1e-9,
            1e-4,
            1.0,
            3.0,
            std::f64::consts::PI - 1e-7,
            std::f64::consts::PI,
        ] {
            let r = Rotation3::from_axis_angle(&Vector3::y_axis(), t);
            assert!((rotation_angle(&r) - t).abs() < 1e-12, "{t}");
        }
        // A product that rounds the trace slightly above 3.
        let r = Rotation3::from_matrix_unchecked(Matrix3::identity() * (1.0 + 1e-15));
        assert_eq!(rotation_angle(&r), 0.0);
    }

    #[test]
    fn known_transform() {
        let t = Sim3::new(
            Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
            Vector3::new(1.0, 2.0, 3.0),
            2.0,
        )
        .unwrap();
        let p = t.apply(&Point3::new(1.0, 0.0, 0.0));
        assert!((p - Point3::new(1.0, 4.0, 3.0)).norm() < 1e-12);
        assert!((t.rotation_angle_deg(&Sim3::identity()) - 90.0).abs() < 1e-9);
    }
}
