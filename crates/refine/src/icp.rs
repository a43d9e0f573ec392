//! The classical baseline: scaled ICP of the reference against the
//! target's depth points, started from the coarse pose.

use nalgebra::Point3;
use universal6d_core::{Mesh, Sim3};
use universal6d_features3d::PointIndex;
use universal6d_registration::{Umeyama, umeyama};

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
    icp_trace(mesh, coarse, target, iterations).map(|(pose, _)| pose)
}

/// [`icp_refine`] with its loss: the trimmed mean nearest-point distance
/// before each round and at the final pose.
pub(crate) fn icp_trace(
    mesh: &Mesh,
    coarse: &Sim3,
    target: &RefineTarget,
    iterations: usize,
) -> Result<(Sim3, Vec<f64>), RefineError> {
    if target.points.len() < 3 {
        return Err(RefineError::NoTarget(
            "ICP needs at least 3 target points".into(),
        ));
    }
    let index = PointIndex::new(&target.points);
    let rest: Vec<Point3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let mut pose = *coarse;
    let mut losses = Vec::with_capacity(iterations + 1);
    for _ in 0..iterations {
        let Some((src, dst, loss)) = trimmed_pairs(mesh, &rest, &pose, target, &index)? else {
            break;
        };
        losses.push(loss);
        // A degenerate refit (coincident pairs) ends the iterations at the
        // last good pose rather than failing the baseline.
        // A known metric size: the rigid fit of the posed-scale points.
        let next = if target.known_scale {
            let scaled: Vec<Point3<f64>> = src.iter().map(|p| p * pose.scale).collect();
            Umeyama::rigid().fit(&scaled, &dst, None).map(|r| Sim3 {
                scale: pose.scale,
                ..r
            })
        } else {
            umeyama(&src, &dst, None)
        };
        let Ok(next) = next else {
            break;
        };
        let moved = (next.translation - pose.translation).norm()
            + pose.rotation_angle_rad(&next) * pose.scale;
        pose = next;
        if moved < 1e-5 * pose.scale {
            break;
        }
    }
    if let Some((_, _, loss)) = trimmed_pairs(mesh, &rest, &pose, target, &index)? {
        losses.push(loss);
    }
    Ok((pose, losses))
}

/// The pairs of one ICP round at `pose`: visible posed vertices and their
/// nearest target points, those farther than 2.5 times the median dropped;
/// with the kept pairs' mean distance. `None` below 3 kept pairs.
#[allow(clippy::type_complexity)]
fn trimmed_pairs(
    mesh: &Mesh,
    rest: &[Point3<f64>],
    pose: &Sim3,
    target: &RefineTarget,
    index: &PointIndex,
) -> Result<Option<(Vec<Point3<f64>>, Vec<Point3<f64>>, f64)>, RefineError> {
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
        return Ok(None);
    }
    let mut d: Vec<f64> = pairs.iter().map(|x| x.2).collect();
    d.sort_by(f64::total_cmp);
    let cut = 2.5 * d[d.len() / 2].max(1e-6);
    let kept: Vec<&(Point3<f64>, Point3<f64>, f64)> = pairs.iter().filter(|x| x.2 <= cut).collect();
    if kept.len() < 3 {
        return Ok(None);
    }
    let loss = kept.iter().map(|x| x.2).sum::<f64>() / kept.len() as f64;
    let (src, dst) = kept.iter().map(|x| (x.0, x.1)).unzip();
    Ok(Some((src, dst, loss)))
}
