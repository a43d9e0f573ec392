//! The coarse stage's fit behind one trait: [`Solver`] turns weighted 3D–3D
//! correspondences into a similarity (eq. 4), its inliers and a score.
//!
//! * [`RansacUmeyama`] — RANSAC over minimal 3-point Umeyama fits with
//!   local optimisation and a final refit (the paper's choice, the default).
//! * [`Gnc`] — graduated non-convexity with a truncated least-squares cost
//!   (Yang, Antonante, Tzoumas, Carlone, "Graduated Non-Convexity for
//!   Robust Spatial Perception", RA-L 2020): a non-minimal solver that
//!   re-weights every correspondence at once while the cost is made less
//!   and less convex; standalone (from the all-points fit) or warm-started
//!   from another solver's pose.

use universal6d_core::Sim3;

use crate::{Correspondence, RansacConfig, RegistrationError, Threshold, Umeyama, ransac_umeyama};

/// What a [`Solver`] found.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Solution {
    /// The similarity `dst ≈ s R src + t` (scale 1 from a rigid solver);
    /// `None` when no model had enough support.
    pub model: Option<Sim3>,
    /// Indices of the correspondences within `threshold` of `model`, ascending.
    pub inliers: Vec<usize>,
    /// `Σ_inliers w_i (1 − r_i² / τ²)`: higher is better (MSAC's score).
    pub score: f64,
    /// The inlier threshold τ actually used, metres.
    pub threshold: f64,
}

impl Solution {
    /// A solution from its parts (for [`Solver`] implementations outside
    /// this crate).
    pub fn new(model: Option<Sim3>, inliers: Vec<usize>, score: f64, threshold: f64) -> Self {
        Self {
            model,
            inliers,
            score,
            threshold,
        }
    }
}

/// A robust similarity solver.
///
/// The contract every implementation keeps (the generic property suite in
/// `tests/solvers.rs` checks it):
/// * **determinism**: the same solver value on the same input gives a
///   bit-identical [`Solution`], on any number of threads (any randomness
///   comes from a seed the solver owns);
/// * **typed errors on bad input**: fewer than 3 correspondences is
///   [`RegistrationError::TooFewPoints`], a non-finite coordinate
///   [`RegistrationError::NonFinite`], negative weights
///   [`RegistrationError::InvalidWeights`], invalid settings
///   [`RegistrationError::InvalidConfig`]; a configuration without a
///   well-defined transform (all points coincident or collinear) is
///   [`RegistrationError::Degenerate`];
/// * **no reflections**: `det R = +1`;
/// * no consensus is not an error: `model` is `None`.
pub trait Solver: Send + Sync {
    /// A short name for reports, e.g. `ransac`.
    fn name(&self) -> &str;

    /// Fits `data` (`src` object points, `dst` camera points).
    ///
    /// # Errors
    /// See the trait's contract.
    fn solve(&self, data: &[Correspondence]) -> Result<Solution, RegistrationError>;
}

/// Checks the input as the [`Solver`] contract says.
///
/// # Errors
/// [`RegistrationError::TooFewPoints`], [`RegistrationError::NonFinite`],
/// [`RegistrationError::InvalidWeights`], [`RegistrationError::Degenerate`].
pub fn check_input(data: &[Correspondence], rigid: bool) -> Result<(), RegistrationError> {
    if data.len() < 3 {
        return Err(RegistrationError::TooFewPoints {
            needed: 3,
            got: data.len(),
        });
    }
    for (index, c) in data.iter().enumerate() {
        if !c.src.iter().all(|v| v.is_finite()) {
            return Err(RegistrationError::NonFinite {
                which: "src",
                index,
            });
        }
        if !c.dst.iter().all(|v| v.is_finite()) {
            return Err(RegistrationError::NonFinite {
                which: "dst",
                index,
            });
        }
        if !(c.weight.is_finite() && c.weight >= 0.0) {
            return Err(RegistrationError::InvalidWeights(format!(
                "weight[{index}] = {}",
                c.weight
            )));
        }
    }
    // The all-points fit exists exactly when the configuration is not
    // degenerate (coincident or collinear points, zero total weight).
    fit(data, rigid, |i| data[i].weight).map(|_| ())
}

fn fit(
    data: &[Correspondence],
    rigid: bool,
    weight: impl Fn(usize) -> f64,
) -> Result<Sim3, RegistrationError> {
    let solver = if rigid {
        Umeyama::rigid()
    } else {
        Umeyama::similarity()
    };
    solver.fit_with(data.len(), |i| (data[i].src, data[i].dst, weight(i)))
}

fn residual_sq(model: &Sim3, c: &Correspondence) -> f64 {
    (c.dst - model.apply(&c.src)).norm_squared()
}

/// The inliers of `model` and their MSAC score.
fn support(model: &Sim3, data: &[Correspondence], threshold: f64) -> (Vec<usize>, f64) {
    let t_sq = threshold * threshold;
    let mut inliers = Vec::new();
    let mut score = 0.0;
    for (i, c) in data.iter().enumerate() {
        let r = residual_sq(model, c);
        if r <= t_sq {
            inliers.push(i);
            score += c.weight * (1.0 - r / t_sq);
        }
    }
    (inliers, score)
}

/// RANSAC + Umeyama ([`crate::ransac_similarity`], or rigid) behind [`Solver`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct RansacUmeyama {
    /// The RANSAC settings (seed included).
    pub config: RansacConfig,
    /// Fit rigid transforms (scale 1) instead of similarities: for a
    /// reference whose metric size is known.
    pub rigid: bool,
}

impl RansacUmeyama {
    /// Similarities, with these settings.
    pub const fn new(config: RansacConfig) -> Self {
        Self {
            config,
            rigid: false,
        }
    }

    /// Rigid transforms (scale 1), with these settings.
    pub const fn rigid(config: RansacConfig) -> Self {
        Self {
            config,
            rigid: true,
        }
    }
}

impl Solver for RansacUmeyama {
    fn name(&self) -> &str {
        "ransac"
    }

    fn solve(&self, data: &[Correspondence]) -> Result<Solution, RegistrationError> {
        check_input(data, self.rigid)?;
        let fit = if self.rigid {
            Umeyama::rigid()
        } else {
            Umeyama::similarity()
        };
        let r = ransac_umeyama(data, &self.config, fit)?;
        Ok(Solution {
            model: r.model,
            inliers: r.inliers,
            score: r.score,
            threshold: r.threshold,
        })
    }
}

/// Graduated non-convexity for the truncated least-squares cost
/// `Σ w_i min(r_i², τ²)` (Yang et al. 2020, Algorithm 1 with the TLS
/// surrogate): starting from `μ = τ² / (2 r_max² − τ²)` (nearly convex),
/// each round sets every weight from its residual,
///
/// ```text
/// w_i = 1                              if r_i² ≤ μ/(μ+1) τ²
///       0                              if r_i² ≥ (μ+1)/μ τ²
///       τ √(μ(μ+1)) / r_i − μ          otherwise,
/// ```
///
/// refits the weighted Umeyama similarity and multiplies `μ` by
/// `mu_factor`, until the weights are binary. Then the inliers (`r ≤ τ`)
/// are refitted, as RANSAC's last step does.
#[derive(Clone)]
#[non_exhaustive]
pub struct Gnc {
    /// The TLS threshold τ (relative to the target cloud's box diagonal, or absolute).
    pub threshold: Threshold,
    /// Growth of μ per round (the paper: 1.4).
    pub mu_factor: f64,
    /// Most rounds.
    pub max_rounds: usize,
    /// Fewest inliers for a model to be returned.
    pub min_inliers: usize,
    /// A rigid fit (scale 1).
    pub rigid: bool,
    /// Start from this solver's pose instead of the all-points fit (when
    /// it finds one): GNC alone degrades above about 70 % outliers.
    pub warm_start: Option<std::sync::Arc<dyn Solver>>,
}

impl std::fmt::Debug for Gnc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gnc")
            .field("threshold", &self.threshold)
            .field("mu_factor", &self.mu_factor)
            .field("max_rounds", &self.max_rounds)
            .field("min_inliers", &self.min_inliers)
            .field("rigid", &self.rigid)
            .field(
                "warm_start",
                &self.warm_start.as_ref().map(|s| s.name().to_string()),
            )
            .finish()
    }
}

impl Default for Gnc {
    /// The coarse stage's threshold (5 % of the target's size), μ × 1.4,
    /// at most 100 rounds, standalone.
    fn default() -> Self {
        Self {
            threshold: RansacConfig::default().threshold,
            mu_factor: 1.4,
            max_rounds: 100,
            min_inliers: 3,
            rigid: false,
            warm_start: None,
        }
    }
}

impl Gnc {
    /// Warm-started from `solver`'s pose.
    pub fn warm_started(solver: std::sync::Arc<dyn Solver>) -> Self {
        Self {
            warm_start: Some(solver),
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), RegistrationError> {
        let bad =
            |field, value: f64, hint| Err(RegistrationError::InvalidConfig { field, value, hint });
        self.threshold.validate()?;
        if !(self.mu_factor.is_finite() && self.mu_factor > 1.0) {
            return bad("mu_factor", self.mu_factor, "a factor above 1");
        }
        if self.max_rounds == 0 {
            return bad("max_rounds", 0.0, "at least 1 round");
        }
        Ok(())
    }
}

impl Solver for Gnc {
    fn name(&self) -> &str {
        if self.warm_start.is_some() {
            "gnc (warm)"
        } else {
            "gnc"
        }
    }

    fn solve(&self, data: &[Correspondence]) -> Result<Solution, RegistrationError> {
        self.validate()?;
        check_input(data, self.rigid)?;
        let tau = self
            .threshold
            .absolute(crate::estimator::target_extent(data));
        if !(tau.is_finite() && tau > 0.0) {
            return Err(RegistrationError::Degenerate(
                crate::Degeneracy::CoincidentPoints,
            ));
        }
        let t_sq = tau * tau;
        let start = match &self.warm_start {
            Some(s) => s.solve(data)?.model,
            None => None,
        };
        let mut model = match start {
            Some(m) => m,
            None => fit(data, self.rigid, |i| data[i].weight)?,
        };
        let start = start.map(|_| ());
        let mut r_sq: Vec<f64> = data.iter().map(|c| residual_sq(&model, c)).collect();
        let r_max = r_sq.iter().copied().fold(0.0, f64::max);
        if 2.0 * r_max > t_sq {
            // From scratch the surrogate starts nearly convex; from a warm
            // pose it starts at mu = 1 (weights fall from 1 to 0 between
            // r = tau/sqrt(2) and r = tau sqrt(2)), so that the outliers the
            // warm pose already rejects cannot pull it away again.
            let convex = t_sq / (2.0 * r_max - t_sq);
            let mut mu = if start.is_some() {
                convex.max(1.0)
            } else {
                convex
            };
            let mut w = vec![1.0; data.len()];
            for _ in 0..self.max_rounds {
                let (lo, hi) = (mu / (mu + 1.0) * t_sq, (mu + 1.0) / mu * t_sq);
                for (wi, &r) in w.iter_mut().zip(&r_sq) {
                    *wi = if r <= lo {
                        1.0
                    } else if r >= hi {
                        0.0
                    } else {
                        tau * (mu * (mu + 1.0)).sqrt() / r.sqrt() - mu
                    };
                }
                // Too few weighted points to fit: keep the last model.
                let Ok(next) = fit(data, self.rigid, |i| w[i] * data[i].weight) else {
                    break;
                };
                model = next;
                for (r, c) in r_sq.iter_mut().zip(data) {
                    *r = residual_sq(&model, c);
                }
                let undecided: f64 = w.iter().map(|wi| wi * (1.0 - wi)).sum();
                if undecided < 1e-9 {
                    break;
                }
                mu *= self.mu_factor;
            }
        }
        // The inliers' refit, kept only when it does not lose support.
        let (inliers, score) = support(&model, data, tau);
        let (model, inliers, score) = if inliers.len() >= 3 {
            match fit(data, self.rigid, |i| {
                if inliers.binary_search(&i).is_ok() {
                    data[i].weight
                } else {
                    0.0
                }
            }) {
                Ok(refit) => {
                    let (ri, rs) = support(&refit, data, tau);
                    if rs >= score {
                        (refit, ri, rs)
                    } else {
                        (model, inliers, score)
                    }
                }
                Err(_) => (model, inliers, score),
            }
        } else {
            (model, inliers, score)
        };
        let enough = inliers.len() >= self.min_inliers.max(3);
        Ok(Solution {
            model: enough.then_some(model),
            inliers: if enough { inliers } else { Vec::new() },
            score: if enough { score } else { 0.0 },
            threshold: tau,
        })
    }
}
