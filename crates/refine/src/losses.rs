//! The data and pose terms, each returning its value and its gradient with
//! respect to the posed (camera-frame) vertices `p`. Distances are divided
//! by the coarse scale `s` (the object's diagonal), so weights do not
//! depend on the object's size.

use nalgebra::{Point3, Vector3};
use universal6d_core::Intrinsics;
use universal6d_features3d::PointIndex;
use universal6d_render::{SoftSilhouette, SoftSilhouetteParams};

use crate::RefineError;

/// A value and `∂value/∂p_i` per vertex.
pub type Grad = (f64, Vec<Vector3<f64>>);

/// Mask loss `1 − softIoU(silhouette of p, target)` in the crop `k`
/// (`k.width x k.height` grid, `target` row-major), not counting the pixels
/// set in `ignore` (empty: none).
///
/// # Errors
/// Soft-silhouette errors (non-finite projections).
pub fn mask_loss(
    p: &[Point3<f64>],
    tris: &[[u32; 3]],
    k: &Intrinsics,
    target: &[bool],
    ignore: &[bool],
    params: SoftSilhouetteParams,
) -> Result<Grad, RefineError> {
    let mut uv = Vec::with_capacity(p.len());
    for q in p {
        // Points behind the camera cannot be projected: clamp their depth.
        let z = q.z.max(1e-3);
        uv.push([k.fx * q.x / z + k.cx, k.fy * q.y / z + k.cy]);
    }
    let sil = SoftSilhouette::new(&uv, tris, k.width, k.height, params)?;
    let (iou, d_iou) = sil.soft_iou_ignoring(target, ignore)?;
    let d_cov: Vec<f64> = d_iou.iter().map(|g| -g).collect();
    let d_uv = sil.backward(&uv, tris, &d_cov)?;
    let grad = p
        .iter()
        .zip(&d_uv)
        .map(|(q, g)| {
            if q.z <= 1e-3 {
                return Vector3::zeros();
            }
            let z = q.z;
            Vector3::new(
                g[0] * k.fx / z,
                g[1] * k.fy / z,
                -(g[0] * k.fx * q.x + g[1] * k.fy * q.y) / (z * z),
            )
        })
        .collect();
    Ok((1.0 - iou, grad))
}

/// Two-sided Chamfer loss between the target points (indexed by `index`)
/// and the posed vertices: the mean squared distance from each target point
/// to its nearest vertex, plus the mean from each *camera-facing* vertex
/// (`facing[i]`) to its nearest target point; both over `s²`.
/// Nearest neighbours are held fixed for the gradient (as in ICP).
pub fn chamfer_loss(
    p: &[Point3<f64>],
    facing: &[bool],
    target: &[Point3<f64>],
    index: &PointIndex,
    s: f64,
) -> Grad {
    let mut grad = vec![Vector3::zeros(); p.len()];
    let s2 = s * s;
    let mut value = 0.0;
    if !target.is_empty() && !p.is_empty() {
        let m = target.len() as f64;
        let vertices = PointIndex::new(p);
        for t in target {
            let Some((j, d2)) = vertices.nearest_one(t) else {
                continue;
            };
            value += d2 / (m * s2);
            grad[j] += 2.0 * (p[j] - t) / (m * s2);
        }
        let vis: Vec<usize> = (0..p.len()).filter(|&i| facing[i]).collect();
        let nv = vis.len() as f64;
        for &i in &vis {
            if let Some((j, d2)) = index.nearest_one(&p[i]) {
                let d = p[i] - target[j];
                value += d2 / (nv * s2);
                grad[i] += 2.0 * d / (nv * s2);
            }
        }
    }
    (value, grad)
}

/// Universal alignment loss `L_g = ½ mean |p_i − t|² / s²` over the feature
/// pairs `(vertex i, target point t)`.
pub fn align_loss(p: &[Point3<f64>], pairs: &[(usize, Point3<f64>)], s: f64) -> Grad {
    let mut grad = vec![Vector3::zeros(); p.len()];
    if pairs.is_empty() {
        return (0.0, grad);
    }
    let n = pairs.len() as f64 * s * s;
    let mut value = 0.0;
    for (i, t) in pairs {
        let d = p[*i] - t;
        value += 0.5 * d.norm_squared() / n;
        grad[*i] += d / n;
    }
    (value, grad)
}

/// Pose regularisation `L_p = mean |p_i − p̂_i|² / s²` and centre
/// regularisation `L_ce = |mean p − mean p̂|² / s²` (the paper's norms,
/// squared so they are smooth at the start).
pub fn pose_losses(p: &[Point3<f64>], p0: &[Point3<f64>], s: f64) -> (Grad, Grad) {
    let n = p.len().max(1) as f64;
    let s2 = s * s;
    let mut lp = 0.0;
    let mut gp = Vec::with_capacity(p.len());
    let mut centre = Vector3::zeros();
    for (a, b) in p.iter().zip(p0) {
        let d = a - b;
        lp += d.norm_squared() / (n * s2);
        gp.push(2.0 * d / (n * s2));
        centre += d / n;
    }
    let lce = centre.norm_squared() / s2;
    let gce = vec![2.0 * centre / (n * s2); p.len()];
    ((lp, gp), (lce, gce))
}
