//! Test backends shared by the pipeline's integration tests.

use std::sync::atomic::{AtomicUsize, Ordering};

use universal6d_pipeline::{
    CropRect, DenseDescriptor, FeatureExtractor, FeatureMap, Features2dError, RgbImage,
};

/// The descriptor, counting the images it is given (its forwards).
#[derive(Default)]
pub struct Counting(pub DenseDescriptor, pub AtomicUsize);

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
