//! Test backends and references shared by the pipeline's integration
//! tests.

use std::sync::atomic::{AtomicUsize, Ordering};

use universal6d_pipeline::{
    Category, CropRect, DenseDescriptor, Estimator, FeatureExtractor, FeatureMap, Features2dError,
    ReferenceModel, RgbImage,
};
use universal6d_synth::reference_instance;

/// The descriptor, counting the images it is given (its forwards).
#[allow(dead_code)] // not every test file uses it
#[derive(Default)]
pub struct Counting(pub DenseDescriptor, pub AtomicUsize);

#[allow(dead_code)] // not every test file uses it
impl Counting {
    /// Images extracted so far.
    pub fn seen(&self) -> usize {
        self.1.load(Ordering::SeqCst)
    }
}

impl FeatureExtractor for Counting {
    fn name(&self) -> &str {
        "counting"
    }
    fn extract(
        &self,
        image: &RgbImage,
        crop: Option<CropRect>,
    ) -> Result<FeatureMap, Features2dError> {
        self.1.fetch_add(1, Ordering::SeqCst);
        self.0.extract(image, crop)
    }
}

/// The procedural reference instance 0 of `category`, prepared by `est`.
#[allow(dead_code)] // not every test file uses it
pub fn procedural(est: &Estimator, category: &Category) -> ReferenceModel {
    est.reference(reference_instance(category, 0).unwrap(), category.clone())
        .unwrap()
}
