//! Render-and-compare scoring of pose hypotheses (not in the paper).
//!
//! Feature matching leaves poses ambiguous that the shape alone cannot
//! settle: the azimuth of nearly symmetric objects (a mug's handle covers
//! few cells), the front and back of a laptop or a camera. Each hypothesis
//! is rendered in a small square crop around the target and compared with
//! the target's mask, depth and features resampled into the same crop:
//!
//! `score = IoU_visible × depth agreement × feature agreement^w × upright prior`
//!
//! * **IoU_visible**: IoU of the rendered and target masks where a
//!   rendered pixel outside the target mask counts against the hypothesis
//!   only when the observed depth *contradicts* it: the observed surface
//!   lies behind the rendered one (we would see the object), or there is no
//!   depth. A rendered pixel whose observed surface is in front of it, or
//!   at the same depth, may be hidden by an occluder or cut from a
//!   truncated mask, and is not counted; nor is one outside the frame
//!   (an object cut off by the image border).
//! * **depth agreement**: share of pixels inside both masks with valid
//!   depth whose rendered and observed depths differ by less than the
//!   tolerance.
//! * **feature agreement**: the mean cosine between each target feature
//!   cell and the reference's feature at the surface point the hypothesis
//!   puts under it. That feature is read from the precomputed reference
//!   views that see the point (a depth test in the view) from the same side
//!   as the target camera under the hypothesis (weighted by the cosine of
//!   the two viewing directions). A laptop's keyboard lands on the back of
//!   its lid when turned front to back, and a camera's lens on the back of
//!   its body: shape and depth agree, features do not. It costs no forward
//!   pass: the reference views' features are already there.
//!   Its exponent `w` ([`crate::HypothesisConfig::feature_exponent`], 0.5
//!   by default) weighs it against the other terms: of the four it is the
//!   noisiest, and the best of some 38 hypotheses tends to win on its
//!   noise (see that field's docs).
//! * **upright prior**: `(1 + cos α) / 2` with `α` the angle between the
//!   hypothesis' up axis and the normal of the supporting plane (1 without a
//!   plane): soft, so tilted objects can still win.

use nalgebra::{Point3, Vector3};
use universal6d_core::{DepthImage, Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_features2d::FeatureMap;
use universal6d_render::{Renderer, Rendering, ViewPlan};

use crate::PipelineError;

/// A reference view as the scorer reads it: its camera, its depth (for
/// the visibility test), its L2-normalised features and its camera centre
/// in object coordinates.
#[derive(Debug, Clone)]
pub(crate) struct FieldView {
    plan: ViewPlan,
    depth: DepthImage,
    features: FeatureMap,
    centre: Point3<f64>,
}

impl FieldView {
    pub(crate) fn new(plan: &ViewPlan, render: &Rendering, features: &FeatureMap) -> Self {
        Self {
            plan: *plan,
            depth: render.depth.clone(),
            features: features.normalized(),
            centre: plan.pose.inverse().apply(&Point3::origin()),
        }
    }
}

/// The target's mask, depth and feature cells resampled into the
/// comparison crop.
#[derive(Debug, Clone)]
pub(crate) struct CompareTarget {
    intrinsics: Intrinsics,
    mask: Mask,
    depth: DepthImage,
    /// Crop pixels that come from inside the frame (outside, nothing is known).
    inside: Mask,
    /// Foreground feature cells: the crop pixel under the cell centre and
    /// the cell's L2-normalised feature.
    cells: Vec<(u32, u32, Vec<f32>)>,
    /// Normal of the supporting plane (towards the camera), if any.
    up: Option<Vector3<f64>>,
    /// Whether rendered pixels the depth says may be hidden are left out.
    visible_iou: bool,
    /// The feature term's exponent in the score.
    feature_exponent: f64,
}

/// Scores of one hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct CompareScore {
    /// IoU of the rendered and target masks in the comparison crop, not
    /// counting rendered pixels the depth says may be hidden.
    pub iou: f64,
    /// Share of overlapping pixels whose depths agree.
    pub depth_agreement: f64,
    /// Mean cosine between target features and the reference features the
    /// hypothesis puts under them (1 when feature scoring is off).
    pub feature_agreement: f64,
    /// `(1 + cos α) / 2` of the angle between the hypothesis' up axis and
    /// the supporting plane's normal (1 without a plane).
    pub upright: f64,
    /// Rendered pixels outside the target mask that the depth says may be
    /// hidden (not counted against the hypothesis).
    pub hidden_px: usize,
    /// The exponent of the feature term in [`CompareScore::score`]
    /// ([`crate::HypothesisConfig::feature_exponent`]).
    pub feature_exponent: f64,
}

impl CompareScore {
    /// The product of the four terms, the feature term floored at 0.01 and
    /// raised to [`CompareScore::feature_exponent`].
    pub fn score(&self) -> f64 {
        self.iou
            * self.depth_agreement
            * self.feature_agreement.max(0.01).powf(self.feature_exponent)
            * self.upright
    }
}

/// The feature-map cell under continuous source coordinates `(x, y)`.
fn cell_at(map: &FeatureMap, x: f64, y: f64) -> Option<usize> {
    let c = map.crop();
    let (sx, sy) = map.stride();
    let gx = ((x - c.x0 as f64) / sx).floor();
    let gy = ((y - c.y0 as f64) / sy).floor();
    let (w, h) = (map.grid_width() as f64, map.grid_height() as f64);
    (gx >= 0.0 && gy >= 0.0 && gx < w && gy < h)
        .then(|| gy as usize * map.grid_width() + gx as usize)
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl CompareTarget {
    /// Nearest-pixel resampling of `mask` and the frame's depth into a
    /// `size x size` crop of the window `(x0, y0, side)`; the foreground
    /// cells of the target's feature map `tmap` (features of that window);
    /// `up`, the supporting plane's normal.
    pub(crate) fn new(
        frame: &RgbdFrame,
        mask: &Mask,
        window: (i64, i64, u32),
        size: u32,
        tmap: Option<&FeatureMap>,
        up: Option<Vector3<f64>>,
        visible_iou: bool,
    ) -> Result<Self, PipelineError> {
        let (x0, y0, side) = window;
        let intrinsics = frame
            .intrinsics()
            .crop_resize(x0, y0, side, side, size, size)?;
        let m = mask.resample_window(window, size, false);
        let depth = frame.depth().resample_window(window, size, 0.0);
        let (w, h) = mask.size();
        let inside = Mask::filled(w, h, true).resample_window(window, size, false);
        let mut cells = Vec::new();
        if let Some(tmap) = tmap {
            let fg = tmap.downsample_mask(mask, 0.5);
            let scale = f64::from(size) / f64::from(side);
            for gy in 0..tmap.grid_height() {
                for gx in 0..tmap.grid_width() {
                    let i = gy * tmap.grid_width() + gx;
                    if !fg[i] {
                        continue;
                    }
                    let (x, y) = tmap.cell_center(gx, gy);
                    let (u, v) = ((x - x0 as f64) * scale, (y - y0 as f64) * scale);
                    if u < 0.0 || v < 0.0 || u >= f64::from(size) || v >= f64::from(size) {
                        continue;
                    }
                    if let Some(f) = tmap.feature_at(i) {
                        let n = dot(f, f).sqrt();
                        let f = f
                            .iter()
                            .map(|x| if n > 0.0 { x / n } else { 0.0 })
                            .collect();
                        cells.push((u as u32, v as u32, f));
                    }
                }
            }
        }
        Ok(Self {
            intrinsics,
            mask: m,
            depth,
            inside,
            cells,
            up,
            visible_iou,
            feature_exponent: 1.0,
        })
    }

    /// The same target, its scores' feature term raised to `exponent`.
    pub(crate) fn with_feature_exponent(mut self, exponent: f64) -> Self {
        self.feature_exponent = exponent;
        self
    }

    /// Renders `mesh` at `pose` and compares it with the target; `field`
    /// holds the reference views for the feature term (empty: no feature
    /// term).
    pub(crate) fn score(
        &self,
        renderer: &dyn Renderer,
        mesh: &Mesh,
        pose: &Sim3,
        tolerance: f64,
        field: &[FieldView],
    ) -> Result<CompareScore, PipelineError> {
        let r = renderer.render(mesh, pose, &self.intrinsics)?;
        let (mut inter, mut union, mut hidden) = (0usize, 0usize, 0usize);
        let (mut both, mut agree) = (0usize, 0usize);
        for (((rm, tm), (rd, td)), seen) in r
            .mask
            .as_slice()
            .iter()
            .zip(self.mask.as_slice())
            .zip(r.depth.as_slice().iter().zip(self.depth.as_slice()))
            .zip(self.inside.as_slice())
        {
            let valid = DepthImage::is_valid_depth(*td);
            match (*rm, *tm) {
                (true, true) => {
                    inter += 1;
                    union += 1;
                    if valid {
                        both += 1;
                        agree += usize::from(f64::from((rd - td).abs()) < tolerance);
                    }
                }
                (false, true) => union += 1,
                (true, false) => {
                    let contradicted = if *seen {
                        !universal6d_refine::may_be_hidden(*td, f64::from(*rd), tolerance)
                    } else {
                        false // outside the frame: nothing is known
                    };
                    if !self.visible_iou || contradicted {
                        union += 1;
                    } else {
                        hidden += 1;
                    }
                }
                (false, false) => {}
            }
        }
        let feature_agreement = if field.is_empty() || self.cells.is_empty() {
            1.0
        } else {
            self.feature_agreement(&r, pose, field)
        };
        let upright = self.up.map_or(1.0, |n| {
            let y = pose.rotation * Vector3::y();
            (1.0 + y.dot(&n).clamp(-1.0, 1.0)) / 2.0
        });
        Ok(CompareScore {
            iou: if union == 0 {
                0.0
            } else {
                inter as f64 / union as f64
            },
            depth_agreement: if both == 0 {
                0.0
            } else {
                agree as f64 / both as f64
            },
            feature_agreement,
            upright,
            hidden_px: hidden,
            feature_exponent: self.feature_exponent,
        })
    }

    /// Mean cosine between the target cells and the reference features
    /// under them at this hypothesis (see the module docs).
    fn feature_agreement(&self, r: &Rendering, pose: &Sim3, field: &[FieldView]) -> f64 {
        let camera = pose.inverse().apply(&Point3::origin());
        let channels = field[0].features.channels();
        let mut acc = vec![0f32; channels];
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (u, v, tf) in &self.cells {
            if !r.mask.get(*u, *v).copied().unwrap_or(false) {
                continue;
            }
            let Some(o) = r.object_coords.get(*u, *v) else {
                continue;
            };
            let o = Point3::new(f64::from(o[0]), f64::from(o[1]), f64::from(o[2]));
            let Some(to_target) = (camera - o).try_normalize(1e-12) else {
                continue;
            };
            acc.iter_mut().for_each(|a| *a = 0.0);
            let mut wsum = 0.0f32;
            for view in field {
                let Some(to_view) = (view.centre - o).try_normalize(1e-12) else {
                    continue;
                };
                let w = to_target.dot(&to_view);
                if w <= 0.0 {
                    continue;
                }
                let pc = view.plan.pose.apply(&o);
                let Some((x, y)) = view.plan.intrinsics.project(&pc) else {
                    continue;
                };
                if !view.plan.intrinsics.contains(x, y) {
                    continue;
                }
                let d = view.depth.get(x as u32, y as u32).copied().unwrap_or(0.0);
                // Visible in that view: the z-buffer holds this very point.
                if !DepthImage::is_valid_depth(d)
                    || (f64::from(d) - pc.z).abs() > 0.02 * view.plan.pose.scale
                {
                    continue;
                }
                let Some(f) =
                    cell_at(&view.features, x, y).and_then(|i| view.features.feature_at(i))
                else {
                    continue;
                };
                let w = w as f32;
                acc.iter_mut().zip(f).for_each(|(a, b)| *a += w * b);
                wsum += w;
            }
            if wsum <= 0.0 {
                continue;
            }
            let norm = dot(&acc, &acc).sqrt();
            if norm > 0.0 {
                sum += f64::from(dot(tf, &acc) / norm);
                n += 1;
            }
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    }
}

#[cfg(test)]
mod tests {
    use super::CompareScore;

    fn scores(feature_exponent: f64) -> CompareScore {
        CompareScore {
            iou: 0.8,
            depth_agreement: 0.9,
            feature_agreement: 0.25,
            upright: 1.0,
            hidden_px: 0,
            feature_exponent,
        }
    }

    #[test]
    fn the_feature_term_is_weighed_by_its_exponent() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(scores(1.0).score(), 0.8 * 0.9 * 0.25));
        assert!(close(scores(0.5).score(), 0.8 * 0.9 * 0.5));
        assert!(close(scores(0.0).score(), 0.8 * 0.9));
        // The floor: a negative agreement counts as 0.01.
        let mut s = scores(0.5);
        s.feature_agreement = -0.3;
        assert!(close(s.score(), 0.8 * 0.9 * 0.1));
    }
}
