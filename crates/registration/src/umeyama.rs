use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector3};
use universal6d_core::Sim3;

use crate::{Degeneracy, RegistrationError, Result};

/// Relative tolerance below which a configuration counts as degenerate.
const DEGENERATE_RTOL: f64 = 1e-10;

/// Umeyama's closed-form least-squares fit (paper eq. 4), similarity or
/// rigid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Umeyama {
    /// Estimate the uniform scale (`true`, a similarity) or fix it to 1
    /// (`false`, a rigid transform).
    pub with_scale: bool,
}

impl Default for Umeyama {
    fn default() -> Self {
        Self { with_scale: true }
    }
}

/// Weighted first and second moments of a correspondence set.
pub(crate) struct Moments {
    pub mu_src: Vector3<f64>,
    pub mu_dst: Vector3<f64>,
    /// Mean squared distance of the source points to their centroid.
    pub var_src: f64,
    /// Mean squared distance of the target points to their centroid.
    pub var_dst: f64,
    /// Cross-covariance `Σ w (dst - μ_dst)(src - μ_src)ᵀ / Σ w`.
    pub cov: Matrix3<f64>,
}

/// Checks that sources, targets and weights have one entry per correspondence.
pub(crate) fn check_lengths(
    src: &[Point3<f64>],
    dst: &[Point3<f64>],
    weights: Option<&[f64]>,
) -> Result<()> {
    if src.len() != dst.len() {
        return Err(RegistrationError::LengthMismatch {
            what: "src vs dst",
            left: src.len(),
            right: dst.len(),
        });
    }
    if let Some(w) = weights
        && w.len() != src.len()
    {
        return Err(RegistrationError::LengthMismatch {
            what: "weights vs points",
            left: w.len(),
            right: src.len(),
        });
    }
    Ok(())
}

/// Two-pass weighted moments of `n` correspondences given by `get(i)`.
pub(crate) fn moments(
    n: usize,
    get: impl Fn(usize) -> (Point3<f64>, Point3<f64>, f64),
) -> Result<Moments> {
    if n < 3 {
        return Err(RegistrationError::TooFewPoints { needed: 3, got: n });
    }
    let mut wsum = 0.0;
    let mut ms = Vector3::zeros();
    let mut md = Vector3::zeros();
    for i in 0..n {
        let (s, d, w) = get(i);
        if !s.coords.iter().all(|v| v.is_finite()) {
            return Err(RegistrationError::NonFinite {
                which: "src",
                index: i,
            });
        }
        if !d.coords.iter().all(|v| v.is_finite()) {
            return Err(RegistrationError::NonFinite {
                which: "dst",
                index: i,
            });
        }
        if !w.is_finite() {
            return Err(RegistrationError::NonFinite {
                which: "weights",
                index: i,
            });
        }
        if w < 0.0 {
            return Err(RegistrationError::InvalidWeights(format!(
                "weights[{i}] = {w}"
            )));
        }
        wsum += w;
        ms += s.coords * w;
        md += d.coords * w;
    }
    if wsum <= 0.0 {
        return Err(RegistrationError::InvalidWeights(
            "all weights are zero".into(),
        ));
    }
    let (mu_src, mu_dst) = (ms / wsum, md / wsum);
    let (mut var_src, mut var_dst, mut cov) = (0.0, 0.0, Matrix3::zeros());
    for i in 0..n {
        let (s, d, w) = get(i);
        let (xs, xd) = (s.coords - mu_src, d.coords - mu_dst);
        var_src += w * xs.norm_squared();
        var_dst += w * xd.norm_squared();
        cov += xd * xs.transpose() * w;
    }
    Ok(Moments {
        mu_src,
        mu_dst,
        var_src: var_src / wsum,
        var_dst: var_dst / wsum,
        cov: cov / wsum,
    })
}

impl Moments {
    /// Rejects coincident point sets; the scale of "coincident" is relative
    /// to the coordinates' magnitude.
    pub(crate) fn check_spread(&self) -> Result<()> {
        let tiny = |var: f64, mu: &Vector3<f64>| {
            let mag = 1.0 + mu.norm_squared();
            var <= (DEGENERATE_RTOL * DEGENERATE_RTOL) * mag
        };
        if tiny(self.var_src, &self.mu_src) || tiny(self.var_dst, &self.mu_dst) {
            return Err(RegistrationError::Degenerate(Degeneracy::CoincidentPoints));
        }
        Ok(())
    }
}

/// Rotation `U diag(1, 1, d) Vᵀ` maximising `tr(Rᵀ Σ)`, with `d = sign(det U
/// det V)` applied to the smallest singular value (the reflection case), and
/// `tr(D S)` for the scale. Errors on rank < 2.
pub(crate) fn procrustes(cov: &Matrix3<f64>) -> Result<(Rotation3<f64>, f64)> {
    let svd = cov
        .try_svd(true, true, 1e-15, 500)
        .ok_or(RegistrationError::SvdFailed)?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(RegistrationError::SvdFailed);
    };
    let sv = svd.singular_values;
    // Order indices by singular value, descending (nalgebra does not promise an order).
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| sv[b].total_cmp(&sv[a]));
    let [i0, i1, i2] = idx;
    if sv[i0] <= 0.0 || sv[i1] <= DEGENERATE_RTOL * sv[i0] {
        return Err(RegistrationError::Degenerate(if sv[i0] <= 0.0 {
            Degeneracy::CoincidentPoints
        } else {
            Degeneracy::CollinearPoints
        }));
    }
    let d = if u.determinant() * v_t.determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    s[i2] = d;
    let r: Matrix3<f64> = u * Matrix3::from_diagonal(&s) * v_t;
    let trace_ds = sv[i0] + sv[i1] + d * sv[i2];
    Ok((Rotation3::from_matrix_unchecked(r), trace_ds))
}

impl Umeyama {
    /// A similarity fit (the paper's eq. 4).
    pub fn similarity() -> Self {
        Self { with_scale: true }
    }

    /// A rigid fit (scale fixed to 1).
    pub fn rigid() -> Self {
        Self { with_scale: false }
    }

    /// Fits `dst ≈ s R src + t` minimising `Σ w_i |dst_i − (s R src_i + t)|²`.
    ///
    /// # Errors
    /// [`RegistrationError::TooFewPoints`] below 3 points,
    /// [`RegistrationError::LengthMismatch`], [`RegistrationError::NonFinite`],
    /// [`RegistrationError::InvalidWeights`], and
    /// [`RegistrationError::Degenerate`] for coincident or collinear points.
    pub fn fit(
        &self,
        src: &[Point3<f64>],
        dst: &[Point3<f64>],
        weights: Option<&[f64]>,
    ) -> Result<Sim3> {
        check_lengths(src, dst, weights)?;
        self.fit_with(src.len(), |i| {
            (src[i], dst[i], weights.map_or(1.0, |w| w[i]))
        })
    }

    /// Fit over correspondences given by index (no allocation; used by
    /// RANSAC on samples and inlier sets).
    pub(crate) fn fit_with(
        &self,
        n: usize,
        get: impl Fn(usize) -> (Point3<f64>, Point3<f64>, f64),
    ) -> Result<Sim3> {
        let m = moments(n, get)?;
        m.check_spread()?;
        let (rotation, trace_ds) = procrustes(&m.cov)?;
        let scale = if self.with_scale {
            trace_ds / m.var_src
        } else {
            1.0
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(RegistrationError::Degenerate(Degeneracy::CoincidentPoints));
        }
        let translation = m.mu_dst - rotation * m.mu_src * scale;
        Ok(Sim3 {
            rotation,
            translation,
            scale,
        })
    }
}

impl Umeyama {
    /// Fits `dst ≈ s R_a(θ) B src + t` over the angle `θ` of a turn about
    /// the unit `axis` (in `dst`'s frame), for a fixed `base` rotation `B`,
    /// minimising the same weighted squared error as [`Umeyama::fit`] (not in
    /// the paper). With `B y = axis`, every result keeps the source's `y` on
    /// the axis: an object stood upright on a plane stays upright, and only
    /// its azimuth, position and size are fitted.
    ///
    /// With `a_i = B src_i` and `d_i = dst_i`, both centred, and
    /// `C = Σ w d aᵀ / Σ w`, the objective `Σ w dᵀ R_a(θ) a` is
    /// `aᵀC a + cos θ (tr C − aᵀC a) + sin θ Σ [a]× ∘ C`, so
    /// `θ = atan2(Σ [a]× ∘ C, tr C − aᵀC a)`, and `s` is its maximum over
    /// the source variance, as in the unconstrained fit.
    ///
    /// ```
    /// use nalgebra::{Point3, Rotation3, Unit, Vector3};
    /// use universal6d_registration::Umeyama;
    ///
    /// let axis = Unit::new_normalize(Vector3::new(0.1, -1.0, 0.2));
    /// let base = Rotation3::rotation_between(&Vector3::y(), &axis).unwrap();
    /// let truth = Rotation3::from_axis_angle(&axis, 0.7) * base;
    /// let src: Vec<Point3<f64>> = (0..8)
    ///     .map(|i| Point3::new(f64::from(i % 2), f64::from(i / 2 % 2), f64::from(i / 4)))
    ///     .collect();
    /// let dst: Vec<Point3<f64>> =
    ///     src.iter().map(|p| truth * (p * 0.5) + Vector3::new(0.0, 0.1, 1.0)).collect();
    /// let fit = Umeyama::similarity().fit_about_axis(&src, &dst, None, &base, &axis)?;
    /// assert!((fit.scale - 0.5).abs() < 1e-12);
    /// assert!((fit.rotation.matrix() - truth.matrix()).norm() < 1e-12);
    /// # Ok::<(), universal6d_registration::RegistrationError>(())
    /// ```
    ///
    /// # Errors
    /// As [`Umeyama::fit`]; [`RegistrationError::Degenerate`] also when every
    /// centred point lies on the axis (the angle is undetermined).
    pub fn fit_about_axis(
        &self,
        src: &[Point3<f64>],
        dst: &[Point3<f64>],
        weights: Option<&[f64]>,
        base: &Rotation3<f64>,
        axis: &Unit<Vector3<f64>>,
    ) -> Result<Sim3> {
        check_lengths(src, dst, weights)?;
        let m = moments(src.len(), |i| {
            (base * src[i], dst[i], weights.map_or(1.0, |w| w[i]))
        })?;
        m.check_spread()?;
        let n = axis.into_inner();
        let c = &m.cov;
        let along = n.dot(&(c * n));
        let cos_part = c.trace() - along;
        let sin_part = n.cross_matrix().component_mul(c).sum();
        let planar = cos_part.hypot(sin_part);
        if planar.is_nan() || planar <= DEGENERATE_RTOL * (m.var_src * m.var_dst).sqrt() {
            return Err(RegistrationError::Degenerate(Degeneracy::CollinearPoints));
        }
        let turn = Rotation3::from_axis_angle(axis, sin_part.atan2(cos_part));
        let scale = if self.with_scale {
            (along + planar) / m.var_src
        } else {
            1.0
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(RegistrationError::Degenerate(Degeneracy::CoincidentPoints));
        }
        let rotation = turn * base;
        // `m.mu_src` is the centroid of the rotated sources `B src`.
        let translation = m.mu_dst - turn * m.mu_src * scale;
        Ok(Sim3 {
            rotation,
            translation,
            scale,
        })
    }
}

/// Weighted least-squares similarity `dst ≈ s R src + t` (Umeyama 1991);
/// `weights = None` weighs all correspondences equally.
///
/// # Errors
/// See [`Umeyama::fit`].
pub fn umeyama(src: &[Point3<f64>], dst: &[Point3<f64>], weights: Option<&[f64]>) -> Result<Sim3> {
    Umeyama::similarity().fit(src, dst, weights)
}

/// Umeyama's solution for exactly three correspondences, without an SVD.
///
/// Three centred points span a plane, so the cross-covariance has rank 2
/// and the optimum of eq. 4 is the best orthogonal map between the two
/// triangles' planes: a 2D Procrustes problem (rotation or in-plane
/// reflection, whichever fits better; the reflection becomes a proper 3D
/// rotation by flipping the normal), solved in closed form with `atan2`.
/// This is the same optimum the SVD route finds (`tr(DS) = d1 + d2`), at
/// a fraction of the cost; RANSAC calls it once per hypothesis.
pub(crate) fn umeyama3(
    src: [Point3<f64>; 3],
    dst: [Point3<f64>; 3],
    with_scale: bool,
) -> Option<Sim3> {
    let third = 1.0 / 3.0;
    let mu_s = (src[0].coords + src[1].coords + src[2].coords) * third;
    let mu_d = (dst[0].coords + dst[1].coords + dst[2].coords) * third;
    let frame = |p: &[Point3<f64>; 3]| -> Option<Matrix3<f64>> {
        let e1 = p[1] - p[0];
        let n = e1.cross(&(p[2] - p[0]));
        let scale = e1.norm_squared().max((p[2] - p[0]).norm_squared());
        // Collinear (or coincident) when the triangle's area is negligible.
        let area_sq = n.norm_squared();
        if area_sq.is_nan() || area_sq <= (DEGENERATE_RTOL * scale) * (DEGENERATE_RTOL * scale) {
            return None;
        }
        let e1 = e1.normalize();
        let e3 = n.normalize();
        Some(Matrix3::from_columns(&[e1, e3.cross(&e1), e3]))
    };
    let bs = frame(&src)?;
    let bd = frame(&dst)?;
    let (mut m11, mut m12, mut m21, mut m22, mut var_s) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..3 {
        let xs = src[k].coords - mu_s;
        let yd = dst[k].coords - mu_d;
        let (ax, ay) = (xs.dot(&bs.column(0)), xs.dot(&bs.column(1)));
        let (bx, by) = (yd.dot(&bd.column(0)), yd.dot(&bd.column(1)));
        m11 += bx * ax;
        m12 += bx * ay;
        m21 += by * ax;
        m22 += by * ay;
        var_s += xs.norm_squared();
    }
    let (rc, rs) = (m11 + m22, m21 - m12);
    let (fc, fs) = (m11 - m22, m12 + m21);
    let value_rot = (rc * rc + rs * rs).sqrt();
    let value_ref = (fc * fc + fs * fs).sqrt();
    let q = if value_rot >= value_ref {
        let (c, s) = (rc / value_rot, rs / value_rot);
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    } else {
        let (c, s) = (fc / value_ref, fs / value_ref);
        Matrix3::new(c, s, 0.0, s, -c, 0.0, 0.0, 0.0, -1.0)
    };
    let value = value_rot.max(value_ref);
    if !(value > 0.0 && var_s > 0.0) {
        return None;
    }
    let r = bd * q * bs.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    let scale = if with_scale { value / var_s } else { 1.0 };
    if !scale.is_finite() {
        return None;
    }
    Some(Sim3 {
        rotation,
        translation: mu_d - rotation * mu_s * scale,
        scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_p() -> impl Strategy<Value = Point3<f64>> {
        prop::array::uniform3(-1.0..1.0f64).prop_map(Point3::from)
    }

    proptest! {
        #[test]
        fn three_point_solver_equals_svd_umeyama(s in prop::array::uniform3(arb_p()),
                                                  d in prop::array::uniform3(arb_p()),
                                                  with_scale in any::<bool>()) {
            // Arbitrary (noisy, unrelated) triangles: both must find the same optimum.
            let tri_ok = |p: &[Point3<f64>; 3]| (p[1] - p[0]).cross(&(p[2] - p[0])).norm() > 1e-2;
            prop_assume!(tri_ok(&s) && tri_ok(&d));
            let fast = umeyama3(s, d, with_scale).unwrap();
            let svd = Umeyama { with_scale }.fit(&s, &d, None).unwrap();
            prop_assert!((fast.rotation.matrix() - svd.rotation.matrix()).norm() < 1e-8,
                "{} vs {}", fast.rotation.matrix(), svd.rotation.matrix());
            prop_assert!((fast.scale - svd.scale).abs() < 1e-8 * svd.scale);
            prop_assert!((fast.translation - svd.translation).norm() < 1e-8);
            prop_assert!((fast.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
        }
    }

    proptest! {
        #[test]
        fn axis_fit_recovers_a_turn_about_the_axis(
            pts in prop::collection::vec(arb_p(), 4..20),
            axis in prop::array::uniform3(-1.0..1.0f64),
            tilt in prop::array::uniform3(-3.0..3.0f64),
            angle in -3.1..3.1f64,
            scale in 0.1..3.0f64,
            t in prop::array::uniform3(-2.0..2.0f64),
        ) {
            let axis = Vector3::from(axis);
            prop_assume!(axis.norm() > 0.1);
            let axis = Unit::new_normalize(axis);
            // Points that are not all on one line through the axis.
            let mu = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
            let base = Rotation3::new(Vector3::from(tilt));
            let off = pts.iter().map(|p| (base * (p.coords - mu)).cross(&axis).norm()).fold(0.0, f64::max);
            prop_assume!(off > 0.05);
            let truth = Rotation3::from_axis_angle(&axis, angle) * base;
            let t = Vector3::from(t);
            let dst: Vec<Point3<f64>> = pts.iter().map(|p| truth * (p * scale) + t).collect();
            let fit = Umeyama::similarity().fit_about_axis(&pts, &dst, None, &base, &axis).unwrap();
            let gap = (fit.rotation.matrix() - truth.matrix()).norm();
            prop_assert!(gap < 1e-7, "{gap}");
            prop_assert!((fit.scale - scale).abs() < 1e-7 * scale);
            prop_assert!((fit.translation - t).norm() < 1e-6);
            // Only turned about the axis: B's image of any direction keeps
            // its component along the axis.
            let v = base * Vector3::y();
            prop_assert!(((fit.rotation * Vector3::y()).dot(&axis) - v.dot(&axis)).abs() < 1e-9);
        }

        #[test]
        fn axis_fit_is_optimal_among_turns_about_the_axis(
            src in prop::collection::vec(arb_p(), 4..12),
            dst in prop::collection::vec(arb_p(), 12),
            axis in prop::array::uniform3(-1.0..1.0f64),
            delta in prop_oneof![-0.3..-0.01f64, 0.01..0.3f64],
        ) {
            let axis = Vector3::from(axis);
            prop_assume!(axis.norm() > 0.1);
            let axis = Unit::new_normalize(axis);
            let dst = &dst[..src.len()];
            let base = Rotation3::identity();
            let Ok(fit) = Umeyama::similarity().fit_about_axis(&src, dst, None, &base, &axis) else {
                return Ok(());
            };
            let cost = |p: &Sim3| -> f64 {
                src.iter().zip(dst).map(|(s, d)| (p.apply(s) - d).norm_squared()).sum()
            };
            // Turning further about the axis (refitting the translation
            // for that rotation and scale) never lowers the error.
            let turned = Rotation3::from_axis_angle(&axis, delta) * fit.rotation;
            let mu_s = src.iter().map(|p| p.coords).sum::<Vector3<f64>>() / src.len() as f64;
            let mu_d = dst.iter().map(|p| p.coords).sum::<Vector3<f64>>() / dst.len() as f64;
            let other = Sim3 { rotation: turned, translation: mu_d - turned * mu_s * fit.scale, scale: fit.scale };
            prop_assert!(cost(&fit) <= cost(&other) + 1e-9, "{} > {}", cost(&fit), cost(&other));
        }
    }

    #[test]
    fn axis_fit_rejects_points_on_the_axis() {
        let axis = Unit::new_normalize(Vector3::y());
        let src: Vec<Point3<f64>> = (0..4)
            .map(|i| Point3::new(0.0, f64::from(i), 0.0))
            .collect();
        let dst = src.clone();
        let r =
            Umeyama::similarity().fit_about_axis(&src, &dst, None, &Rotation3::identity(), &axis);
        assert!(matches!(r, Err(RegistrationError::Degenerate(_))), "{r:?}");
    }

    #[test]
    fn three_point_solver_rejects_collinear() {
        let line = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 1.0),
            Point3::new(2.0, 2.0, 2.0),
        ];
        let tri = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        assert!(umeyama3(line, tri, true).is_none());
        assert!(umeyama3(tri, line, true).is_none());
        assert!(umeyama3([tri[0]; 3], tri, true).is_none());
    }
}
