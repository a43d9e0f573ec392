use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use universal6d_core::Sim3;

use crate::{Correspondence, RegistrationError, Result, SimilarityEstimator};

/// A model family RANSAC can hypothesise: a minimal solver, a residual and a
/// non-minimal refit.
///
/// Contract: the driver only passes indices `< data.len()`, samples of
/// exactly [`Estimator::SAMPLE_SIZE`] distinct indices to `fit`, and inlier
/// sets of at least that size to `refit`. A degenerate sample returns `None`
/// and is skipped.
pub trait Estimator {
    /// One observation (for example a [`Correspondence`]).
    type Datum;
    /// The fitted model.
    type Model: Clone;
    /// Size of a minimal sample.
    const SAMPLE_SIZE: usize;

    /// Fits a model to the minimal sample `sample` (indices into `data`).
    fn fit(&self, data: &[Self::Datum], sample: &[usize]) -> Option<Self::Model>;

    /// Residual of one datum under a model, in the units of the threshold
    /// (a distance, not squared).
    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64;

    /// Squared residuals of the block `data[start .. start + out.len()]`.
    /// The driver scores hypotheses through this, block by block; override
    /// it to hoist per-model work (a matrix product) out of the loop, skip
    /// the square root, or read a packed copy of the data made once per run
    /// (`start` indexes it). The default squares [`Estimator::residual`].
    fn residuals_sq(
        &self,
        model: &Self::Model,
        data: &[Self::Datum],
        start: usize,
        out: &mut [f64],
    ) {
        for (o, d) in out.iter_mut().zip(data.iter().skip(start)) {
            let r = self.residual(model, d);
            *o = r * r;
        }
    }

    /// Non-minimal least-squares refit on an inlier set (local optimisation
    /// and the final polish). Defaults to [`Estimator::fit`] on all of them.
    fn refit(&self, data: &[Self::Datum], inliers: &[usize]) -> Option<Self::Model> {
        self.fit(data, inliers)
    }

    /// Size of the data (for [`Threshold::Relative`]); defaults to 1.
    fn extent(&self, _data: &[Self::Datum]) -> f64 {
        1.0
    }
}

/// Turns residuals into a score (higher is better).
///
/// A hypothesis' score is the sum of per-datum contributions; a datum is an
/// inlier when its squared residual is below the squared threshold, and
/// contributes a value in `(0, 1]`, outliers contribute 0. The bound of 1
/// lets the driver stop scoring a hypothesis as soon as it cannot beat the
/// best one.
pub trait Consensus {
    /// Contribution of an inlier with squared residual `r_sq < t_sq`.
    fn contribution(&self, r_sq: f64, t_sq: f64) -> f64;
}

/// Classic RANSAC: the score is the number of inliers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InlierCount;

impl Consensus for InlierCount {
    fn contribution(&self, _r_sq: f64, _t_sq: f64) -> f64 {
        1.0
    }
}

/// MSAC (Torr & Zisserman 2000): the truncated quadratic cost
/// `Σ min(r², T²)`, scored as `Σ (T² − min(r², T²)) / T²` so that higher is
/// better and an exact inlier counts 1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Msac;

impl Consensus for Msac {
    fn contribution(&self, r_sq: f64, t_sq: f64) -> f64 {
        1.0 - r_sq / t_sq
    }
}

/// Draws minimal samples.
pub trait Sampler {
    /// Fills `out` with `out.len()` distinct indices in `0..n` (`n >= out.len()`).
    fn sample(&mut self, n: usize, out: &mut [usize]);
}

/// Uniform sampling without replacement from an explicitly seeded ChaCha8
/// generator: the same seed gives the same sequence on every platform.
#[derive(Debug, Clone)]
pub struct UniformSampler {
    rng: ChaCha8Rng,
}

impl UniformSampler {
    /// A sampler seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Sampler for UniformSampler {
    fn sample(&mut self, n: usize, out: &mut [usize]) {
        for k in 0..out.len() {
            // Rejection: minimal samples are tiny (3-4 of tens to thousands).
            loop {
                let c = self.rng.random_range(0..n);
                if !out[..k].contains(&c) {
                    out[k] = c;
                    break;
                }
            }
        }
    }
}

/// Inlier threshold on the residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Threshold {
    /// In the residual's units (metres for [`SimilarityEstimator`]).
    Absolute(f64),
    /// A fraction of [`Estimator::extent`] (the target cloud's bounding-box
    /// diagonal for [`SimilarityEstimator`]): category-level scale is not
    /// known in advance.
    Relative(f64),
}

impl Threshold {
    /// The threshold in absolute units, given the data's `extent` (used by
    /// [`Threshold::Relative`]).
    pub fn absolute(self, extent: f64) -> f64 {
        match self {
            Self::Absolute(t) => t,
            Self::Relative(f) => f * extent,
        }
    }

    /// Checks that the value is a finite positive distance or fraction.
    ///
    /// # Errors
    /// [`RegistrationError::InvalidConfig`] naming `threshold`.
    pub(crate) fn validate(self) -> Result<()> {
        let (Self::Absolute(t) | Self::Relative(t)) = self;
        if t.is_finite() && t > 0.0 {
            Ok(())
        } else {
            Err(RegistrationError::InvalidConfig {
                field: "threshold",
                value: t,
                hint: "a finite positive distance or fraction",
            })
        }
    }
}

/// RANSAC settings. The defaults follow the paper (up to 1,000 hypotheses);
/// the early stop at 99.9 % confidence and local optimisation are on.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RansacConfig {
    /// Maximum number of hypotheses (degenerate samples count).
    pub max_iters: usize,
    /// Inlier threshold.
    pub threshold: Threshold,
    /// Stop early once a hypothesis with this probability of being
    /// outlier-free was drawn (`>= 1` disables the early stop).
    pub confidence: f64,
    /// Refit on the inliers whenever a new best hypothesis appears (LO-RANSAC).
    pub local_optimization: bool,
    /// Maximum refits per local optimisation.
    pub lo_iters: usize,
    /// Fewest inliers for a model to be returned.
    pub min_inliers: usize,
    /// Reject a hypothesis before scoring it when one of its own sample
    /// points is not an inlier of it. A similarity from 3 correspondences
    /// is over-determined (7 degrees of freedom, 9 equations), so a sample
    /// containing an outlier rarely fits itself; a clean sample with noise
    /// well under the threshold always does. Saves most of the scoring work.
    pub check_sample: bool,
    /// Seed of the default [`UniformSampler`].
    pub seed: u64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            max_iters: 1000,
            threshold: Threshold::Relative(0.05),
            confidence: 0.999,
            local_optimization: true,
            lo_iters: 4,
            min_inliers: 3,
            check_sample: true,
            seed: 0,
        }
    }
}

impl RansacConfig {
    fn validate(&self) -> Result<()> {
        let bad =
            |field, value: f64, hint| Err(RegistrationError::InvalidConfig { field, value, hint });
        if self.max_iters == 0 {
            return bad("max_iters", 0.0, "at least 1 hypothesis");
        }
        self.threshold.validate()?;
        if !(self.confidence.is_finite() && self.confidence > 0.0) {
            return bad(
                "confidence",
                self.confidence,
                "in (0, 1]; 1 disables the early stop",
            );
        }
        Ok(())
    }
}

/// The outcome of a RANSAC run.
#[derive(Debug, Clone, PartialEq)]
pub struct RansacResult<M> {
    /// The best model after the final refit, `None` when no hypothesis had
    /// `min_inliers` inliers.
    pub model: Option<M>,
    /// Indices of the inliers of `model`, ascending.
    pub inliers: Vec<usize>,
    /// Hypotheses drawn (including degenerate samples).
    pub iterations: usize,
    /// Consensus score of `model`.
    pub score: f64,
    /// The threshold actually used (absolute units).
    pub threshold: f64,
}

/// Number of hypotheses after which an outlier-free minimal sample was drawn
/// with probability `confidence`, given inlier ratio `w`.
fn needed_iterations(confidence: f64, w: f64, sample_size: usize) -> usize {
    if confidence >= 1.0 {
        return usize::MAX;
    }
    let p_good = w.powi(i32::try_from(sample_size).unwrap_or(i32::MAX));
    if p_good >= 1.0 {
        return 1;
    }
    if p_good <= 0.0 {
        return usize::MAX;
    }
    let k = (1.0 - confidence).ln() / (1.0 - p_good).ln();
    if k.is_finite() {
        k.ceil().max(1.0) as usize
    } else {
        usize::MAX
    }
}

/// Residuals are evaluated in blocks of this many data, after each of which
/// the driver checks whether the hypothesis can still win.
const BLOCK: usize = 64;

struct Scorer<'a, E: Estimator, C> {
    est: &'a E,
    consensus: &'a C,
    data: &'a [E::Datum],
    t_sq: f64,
    residuals: Vec<f64>,
}

impl<E: Estimator, C: Consensus> Scorer<'_, E, C> {
    /// Scores `model`, filling `inliers`. Returns `None` as soon as the
    /// score can no longer exceed `to_beat` (every datum adds at most 1),
    /// or, with `ties`, can no longer reach it.
    fn score(
        &mut self,
        model: &E::Model,
        inliers: &mut Vec<usize>,
        to_beat: f64,
        ties: bool,
    ) -> Option<f64> {
        inliers.clear();
        let n = self.data.len();
        let mut score = 0.0;
        for (b, res) in self.residuals.chunks_mut(BLOCK).enumerate() {
            self.est.residuals_sq(model, self.data, b * BLOCK, res);
            for (k, &r) in res.iter().enumerate() {
                if r < self.t_sq {
                    inliers.push(b * BLOCK + k);
                    score += self.consensus.contribution(r, self.t_sq);
                }
            }
            let remaining = n.saturating_sub((b + 1) * BLOCK) as f64;
            let reach = score + remaining;
            if reach < to_beat || (!ties && reach == to_beat) {
                return None;
            }
        }
        Some(score)
    }

    /// Repeated refit on the inliers while the score does not get worse.
    /// A tie is taken: the least-squares refit on the same inliers is the
    /// better model. (With [`InlierCount`] a refit can rarely add inliers
    /// when all data already are; refusing ties left a plane at its
    /// 3-point sample, several degrees off on a noisy table ring.)
    fn polish(
        &mut self,
        model: &mut E::Model,
        score: &mut f64,
        inliers: &mut Vec<usize>,
        rounds: usize,
    ) {
        let mut cand_inliers = Vec::with_capacity(self.data.len());
        for _ in 0..rounds {
            if inliers.len() < E::SAMPLE_SIZE {
                break;
            }
            let Some(cand) = self.est.refit(self.data, inliers) else {
                break;
            };
            match self.score(&cand, &mut cand_inliers, *score, true) {
                Some(s) => {
                    *model = cand;
                    *score = s;
                    std::mem::swap(inliers, &mut cand_inliers);
                }
                None => break,
            }
        }
    }
}

/// Generic RANSAC: draws minimal samples with `sampler`, fits them with
/// `estimator`, scores them with `consensus`, refits on improvement when
/// `config.local_optimization` is set, stops early at `config.confidence`,
/// and polishes the best model by refitting on all its inliers.
///
/// Deterministic: the result depends only on the data, the configuration
/// and the sampler's state.
///
/// # Errors
/// [`RegistrationError::InvalidConfig`] for an invalid configuration. Too
/// little data is not an error: the result then has no model.
pub fn ransac<E, C, S>(
    estimator: &E,
    consensus: &C,
    sampler: &mut S,
    data: &[E::Datum],
    config: &RansacConfig,
) -> Result<RansacResult<E::Model>>
where
    E: Estimator,
    C: Consensus,
    S: Sampler,
{
    config.validate()?;
    let threshold = config.threshold.absolute(estimator.extent(data));
    let n = data.len();
    let empty = RansacResult {
        model: None,
        inliers: Vec::new(),
        iterations: 0,
        score: 0.0,
        threshold,
    };
    let k = E::SAMPLE_SIZE;
    if n < k.max(config.min_inliers) || !(threshold.is_finite() && threshold > 0.0) {
        return Ok(empty);
    }
    let mut scorer = Scorer {
        est: estimator,
        consensus,
        data,
        t_sq: threshold * threshold,
        residuals: vec![0.0; n],
    };
    let mut sample = vec![0usize; k];
    let mut inliers = Vec::with_capacity(n);
    let mut best: Option<(E::Model, f64, Vec<usize>)> = None;
    let mut needed = config.max_iters;
    let mut iterations = 0;
    while iterations < config.max_iters.min(needed) {
        iterations += 1;
        sampler.sample(n, &mut sample);
        let Some(mut model) = estimator.fit(data, &sample) else {
            continue;
        };
        if config.check_sample
            && sample.iter().filter_map(|&i| data.get(i)).any(|d| {
                estimator.residual(&model, d).partial_cmp(&threshold)
                    != Some(std::cmp::Ordering::Less)
            })
        {
            continue;
        }
        let best_score = best.as_ref().map_or(f64::NEG_INFINITY, |b| b.1);
        let Some(mut score) = scorer.score(&model, &mut inliers, best_score, false) else {
            continue;
        };
        if inliers.len() < config.min_inliers {
            continue;
        }
        if config.local_optimization {
            scorer.polish(&mut model, &mut score, &mut inliers, config.lo_iters);
        }
        needed = needed_iterations(config.confidence, inliers.len() as f64 / n as f64, k);
        best = Some((model, score, inliers.clone()));
    }
    let Some((mut model, mut score, mut inliers)) = best else {
        return Ok(RansacResult {
            iterations,
            ..empty
        });
    };
    // Final weighted refit on all inliers (twice: the inlier set may grow).
    scorer.polish(&mut model, &mut score, &mut inliers, 2);
    // Report inliers and score from the exact residuals, whatever
    // approximation `residuals_sq` may use for speed.
    let t_sq = threshold * threshold;
    inliers.clear();
    score = 0.0;
    for (i, d) in data.iter().enumerate() {
        let r = estimator.residual(&model, d);
        if r * r < t_sq {
            inliers.push(i);
            score += consensus.contribution(r * r, t_sq);
        }
    }
    Ok(RansacResult {
        model: Some(model),
        inliers,
        iterations,
        score,
        threshold,
    })
}

/// RANSAC + Umeyama on correspondences with the defaults of the coarse
/// stage: a packed [`SimilarityEstimator`], [`Msac`] consensus and a
/// [`UniformSampler`] seeded with `config.seed`.
///
/// # Errors
/// As [`ransac`].
pub fn ransac_similarity(
    data: &[Correspondence],
    config: &RansacConfig,
) -> Result<RansacResult<Sim3>> {
    ransac_umeyama(data, config, crate::Umeyama::similarity())
}

/// [`ransac_similarity`] with the Umeyama fit of `solver`: a similarity,
/// or rigid ([`crate::Umeyama::rigid`]: scale 1, for a reference of known
/// metric size).
///
/// # Errors
/// As [`ransac`].
pub fn ransac_umeyama(
    data: &[Correspondence],
    config: &RansacConfig,
    solver: crate::Umeyama,
) -> Result<RansacResult<Sim3>> {
    let mut sampler = UniformSampler::new(config.seed);
    let estimator = SimilarityEstimator::packed(solver, data);
    ransac(&estimator, &Msac, &mut sampler, data, config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn needed_iterations_formula() {
        // w = 0.5, s = 3: p = 1/8; log(0.001)/log(7/8) = 51.7 -> 52
        assert_eq!(needed_iterations(0.999, 0.5, 3), 52);
        assert_eq!(needed_iterations(1.0, 0.5, 3), usize::MAX);
        assert_eq!(needed_iterations(0.99, 1.0, 3), 1);
        assert_eq!(needed_iterations(0.99, 0.0, 3), usize::MAX);
    }

    #[test]
    fn sampler_draws_distinct_in_range() {
        let mut s = UniformSampler::new(7);
        let mut out = [0usize; 3];
        for _ in 0..1000 {
            s.sample(5, &mut out);
            assert!(out.iter().all(|&i| i < 5));
            assert!(out[0] != out[1] && out[1] != out[2] && out[0] != out[2]);
        }
    }

    #[test]
    fn consensus_contributions() {
        assert_eq!(InlierCount.contribution(0.9, 1.0), 1.0);
        assert!((Msac.contribution(0.25, 1.0) - 0.75).abs() < 1e-15);
        assert_eq!(Msac.contribution(0.0, 4.0), 1.0);
    }

    #[test]
    fn invalid_config_is_an_error() {
        let c = RansacConfig {
            threshold: Threshold::Absolute(-1.0),
            ..RansacConfig::default()
        };
        assert!(matches!(
            ransac_similarity(&[], &c),
            Err(RegistrationError::InvalidConfig {
                field: "threshold",
                ..
            })
        ));
        let c = RansacConfig {
            max_iters: 0,
            ..RansacConfig::default()
        };
        assert!(ransac_similarity(&[], &c).is_err());
        let r = ransac_similarity(&[], &RansacConfig::default()).unwrap();
        assert!(r.model.is_none());
    }
}
