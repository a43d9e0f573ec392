use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use crate::umeyama::{check_lengths, moments, procrustes};
use crate::{Degeneracy, RegistrationError, Result};

/// A transform with per-axis scale in the object frame:
/// `x' = R diag(scale) x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnisotropicSim3 {
    /// Rotation.
    pub rotation: Rotation3<f64>,
    /// Translation.
    pub translation: Vector3<f64>,
    /// Per-axis scale (object frame), all positive.
    pub scale: Vector3<f64>,
}

impl AnisotropicSim3 {
    /// Applies the transform.
    pub fn apply(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * p.coords.component_mul(&self.scale) + self.translation)
    }

    /// The uniform-scale part: scale = geometric mean of the axis scales;
    /// what remains is `scale / mean`, the object-frame aspect.
    pub fn split_uniform(&self) -> (universal6d_core::Sim3, Vector3<f64>) {
        let g = (self.scale.x * self.scale.y * self.scale.z).cbrt();
        (
            universal6d_core::Sim3 {
                rotation: self.rotation,
                translation: self.translation,
                scale: g,
            },
            self.scale / g,
        )
    }
}

/// Weighted least squares for `dst ≈ R diag(s) src + t` by alternation:
/// rotation by Procrustes on the scaled source, then the closed-form
/// per-axis scale `s_k = Σ w y_k x_k / Σ w x_k²` with `y = Rᵀ(dst − μ_dst)`,
/// starting from the isotropic Umeyama solution. Stops when the relative
/// change of the objective falls below `1e-12` or after `max_iters`.
///
/// # Errors
/// As [`crate::umeyama`]; additionally [`RegistrationError::Degenerate`]
/// when the source has no extent along an object axis (that axis' scale is
/// undetermined).
pub fn umeyama_anisotropic(
    src: &[Point3<f64>],
    dst: &[Point3<f64>],
    weights: Option<&[f64]>,
    max_iters: usize,
) -> Result<AnisotropicSim3> {
    check_lengths(src, dst, weights)?;
    anisotropic_with(src.len(), max_iters, |i| {
        (src[i], dst[i], weights.map_or(1.0, |w| w[i]))
    })
}

pub(crate) fn anisotropic_with(
    n: usize,
    max_iters: usize,
    get: impl Fn(usize) -> (Point3<f64>, Point3<f64>, f64),
) -> Result<AnisotropicSim3> {
    let m = moments(n, &get)?;
    m.check_spread()?;
    let (mut rotation, trace_ds) = procrustes(&m.cov)?;
    let s0 = trace_ds / m.var_src;
    let mut scale = Vector3::repeat(s0);
    // Per-axis second moments of the centred source: Σ w x_k².
    let mut sxx = Vector3::zeros();
    let mut wsum = 0.0;
    for i in 0..n {
        let (s, _, w) = get(i);
        let x = s.coords - m.mu_src;
        sxx += x.component_mul(&x) * w;
        wsum += w;
    }
    sxx /= wsum;
    let max_sxx = sxx.max();
    if sxx.min() <= 1e-12 * max_sxx {
        return Err(RegistrationError::Degenerate(Degeneracy::CollinearPoints));
    }
    let objective = |r: &Rotation3<f64>, s: &Vector3<f64>| {
        let mut e = 0.0;
        for i in 0..n {
            let (p, q, w) = get(i);
            let x = (p.coords - m.mu_src).component_mul(s);
            e += w * (q.coords - m.mu_dst - r * x).norm_squared();
        }
        e / wsum
    };
    let mut prev = objective(&rotation, &scale);
    for _ in 0..max_iters {
        // Scale step given R: cov = Σ w y' x'ᵀ with y' = dst − μ, x' = src − μ.
        // Rᵀ cov has diagonal Σ w y_k x_k with y = Rᵀ(dst − μ).
        let rc: Matrix3<f64> = rotation.matrix().transpose() * m.cov;
        let new_scale = Vector3::new(rc[(0, 0)] / sxx.x, rc[(1, 1)] / sxx.y, rc[(2, 2)] / sxx.z);
        if new_scale.iter().any(|&v| !(v.is_finite() && v > 0.0)) {
            break;
        }
        scale = new_scale;
        // Rotation step given S: Procrustes on (S x, y): cov_S = cov * S.
        let (r, _) = procrustes(&(m.cov * Matrix3::from_diagonal(&scale)))?;
        rotation = r;
        let e = objective(&rotation, &scale);
        let done = (prev - e).abs() <= 1e-12 * prev.max(1e-300);
        prev = e;
        if done {
            break;
        }
    }
    let translation = m.mu_dst - rotation * m.mu_src.component_mul(&scale);
    Ok(AnisotropicSim3 {
        rotation,
        translation,
        scale,
    })
}
