//! The classical baseline: scaled ICP of the reference against the
//! target's depth points, started from the coarse pose.

use nalgebra::Point3;
use universal6d_core::{Mesh, Sim3};
use universal6d_features3d::PointIndex;
use universal6d_registration::umeyama;

use crate::{RefineError, RefineTarget, visible_vertices};

/// Scaled ICP: each iteration matches the visible (z-buffer) posed vertices to
/// their nearest target points, drops pairs farther than 2.5 times the
/// median distance, and refits a similarity (Umeyama) to the kept pairs;
/// `iterations` rounds (e.g. 20), stopping early when the pose stops moving.
///
/// # Errors
/// [`RefineError::NoTarget`] without target points, rendering errors.
pub fn icp_refine(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    iterations: usize,
) -> Result<Sim3, RefineError> {
    if target.points.len() < 3 {
        return Err(RefineError::NoTarget(
            "ICP needs at least 3 target points".into(),
        ));
    }
    let index = PointIndex::new(&target.points);
    let rest: Vec<Point3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let mut pose = *coarse;
    for _ in 0..iterations {
        let posed: Vec<Point3<f64>> = rest.iter().map(|v| pose.apply(v)).collect();
        let visible = visible_vertices(
            &posed,
            &mesh.triangles,
            &target.intrinsics,
            0.02 * pose.scale,
        )?;
        let mut pairs: Vec<(Point3<f64>, Point3<f64>, f64)> = Vec::new();
        for ((v, p), vis) in rest.iter().zip(&posed).zip(&visible) {
            let p = *p;
            if !vis {
                continue;
            }
            if let Some(&j) = index.nearest(&p, 1).first() {
                pairs.push((*v, target.points[j], (target.points[j] - p).norm()));
            }
        }
        if pairs.len() < 3 {
            break;
        }
        let mut d: Vec<f64> = pairs.iter().map(|x| x.2).collect();
        d.sort_by(f64::total_cmp);
        let cut = 2.5 * d[d.len() / 2].max(1e-6);
        let (src, dst): (Vec<Point3<f64>>, Vec<Point3<f64>>) = pairs
            .iter()
            .filter(|x| x.2 <= cut)
            .map(|x| (x.0, x.1))
            .unzip();
        if src.len() < 3 {
            break;
        }
        // A degenerate refit (coincident pairs) ends the iterations at the
        // last good pose rather than failing the baseline.
        let Ok(next) = umeyama(&src, &dst, None) else {
            break;
        };
        let moved = (next.translation - pose.translation).norm()
            + pose.rotation_angle_rad(&next) * pose.scale;
        pose = next;
        if moved < 1e-5 * pose.scale {
            break;
        }
    }
    Ok(pose)
}
