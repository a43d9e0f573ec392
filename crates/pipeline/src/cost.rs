//! Cost in forward passes: the unit that does not depend on the machine.
//!
//! Absolute times on shared machines differ by up to 3x, but the share of
//! an estimate spent per network forward does not. [`Estimator::forward_unit`]
//! times one forward of a 224 x 224 image through the estimator's feature
//! backends in the calling process; dividing a stage's milliseconds by it
//! gives that stage's cost in forwards ([`ForwardUnit::units`]).

use std::time::Instant;

use universal6d_core::RgbImage;

use crate::{Estimator, PipelineError, Timings};

/// Side of the image the unit forward is timed on (the ViT-S/14 input of the
/// paper's crops).
pub const UNIT_INPUT_PX: u32 = 224;

/// One forward of the estimator's feature backends, timed in this process.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct ForwardUnit {
    /// Median wall time of one forward, milliseconds.
    pub ms: f64,
    /// Forwards timed (after one untimed warm-up).
    pub samples: usize,
    /// The backends' names (`+`-joined), so that a unit is never read as a
    /// ViT forward when it was another backend's.
    pub backend: String,
}

impl ForwardUnit {
    /// `ms` in units of this forward.
    pub fn units(&self, ms: f64) -> f64 {
        ms / self.ms.max(f64::MIN_POSITIVE)
    }

    /// The mean of several timings of the same backends (e.g. at the start
    /// and the end of a long run); `None` for none.
    pub fn mean(units: &[ForwardUnit]) -> Option<ForwardUnit> {
        let first = units.first()?;
        Some(ForwardUnit {
            ms: units.iter().map(|u| u.ms).sum::<f64>() / units.len() as f64,
            samples: units.iter().map(|u| u.samples).sum(),
            backend: first.backend.clone(),
        })
    }

    /// The stages of `t` in units, in the order of [`STAGES`].
    pub fn stage_units(&self, t: &Timings) -> Vec<f64> {
        stage_ms(t).iter().map(|ms| self.units(*ms)).collect()
    }
}

/// The stage names of [`stage_ms`], in order.
pub const STAGES: [&str; 8] = [
    "features",
    "render",
    "correspond",
    "ransac",
    "scoring",
    "refine",
    "rest",
    "total",
];

/// The stages of `t` in milliseconds, in the order of [`STAGES`]; `rest` is
/// the total less the listed stages (input checks, the upright turn's
/// bookkeeping, the refinement's target preparation).
pub fn stage_ms(t: &Timings) -> [f64; 8] {
    let listed =
        t.features_ms + t.render_ms + t.correspond_ms + t.ransac_ms + t.scoring_ms + t.refine_ms;
    [
        t.features_ms,
        t.render_ms,
        t.correspond_ms,
        t.ransac_ms,
        t.scoring_ms,
        t.refine_ms,
        (t.total_ms - listed).max(0.0),
        t.total_ms,
    ]
}

impl Estimator {
    /// Times one forward of a [`UNIT_INPUT_PX`]-square image through the
    /// feature backends: one untimed warm-up, then the median of `samples`
    /// (at least 1). A mid-grey image with a bright square, so that no
    /// backend can take a shortcut on a constant input.
    ///
    /// ```
    /// use std::sync::Arc;
    /// use universal6d_pipeline::{DenseDescriptor, Estimator};
    ///
    /// let est = Estimator::new(Arc::new(DenseDescriptor::default()));
    /// let unit = est.forward_unit(3)?;
    /// assert_eq!(unit.samples, 3);
    /// assert!(unit.ms > 0.0);
    /// assert!((unit.units(2.0 * unit.ms) - 2.0).abs() < 1e-9);
    /// # Ok::<(), universal6d_pipeline::PipelineError>(())
    /// ```
    ///
    /// # Errors
    /// The backends' errors.
    pub fn forward_unit(&self, samples: usize) -> Result<ForwardUnit, PipelineError> {
        let n = UNIT_INPUT_PX;
        let image = RgbImage::from_fn(n, n, |x, y| {
            let inside = (n / 4..3 * n / 4).contains(&x) && (n / 4..3 * n / 4).contains(&y);
            if inside { [220, 200, 180] } else { [128; 3] }
        });
        let samples = samples.max(1);
        self.extract(&[(&image, None)])?;
        let mut times = Vec::with_capacity(samples);
        for _ in 0..samples {
            let t = Instant::now();
            self.extract(&[(&image, None)])?;
            times.push(crate::estimator::ms(t));
        }
        times.sort_by(f64::total_cmp);
        Ok(ForwardUnit {
            ms: times[times.len() / 2].max(1e-6),
            samples,
            backend: self.feature_name(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_split_the_total() {
        let t = Timings {
            features_ms: 500.0,
            render_ms: 20.0,
            correspond_ms: 100.0,
            ransac_ms: 30.0,
            scoring_ms: 50.0,
            refine_ms: 200.0,
            total_ms: 1000.0,
        };
        let s = stage_ms(&t);
        assert_eq!(s, [500.0, 20.0, 100.0, 30.0, 50.0, 200.0, 100.0, 1000.0]);
        let unit = ForwardUnit {
            ms: 100.0,
            samples: 1,
            backend: "x".into(),
        };
        assert_eq!(
            unit.stage_units(&t),
            vec![5.0, 0.2, 1.0, 0.3, 0.5, 2.0, 1.0, 10.0]
        );
        let other = ForwardUnit {
            ms: 300.0,
            samples: 5,
            backend: "x".into(),
        };
        let m = ForwardUnit::mean(&[unit, other]).unwrap();
        assert_eq!((m.ms, m.samples), (200.0, 6));
        assert_eq!(ForwardUnit::mean(&[]), None);
    }
}
