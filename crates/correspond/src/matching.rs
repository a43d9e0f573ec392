use faer::{Accum, Mat, Par};
use universal6d_features2d::FeatureMap;

use crate::CorrespondError;

/// How correspondences are selected from the score matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Selection {
    /// The `m` target cells of smallest cyclical distance (eq. 3).
    #[default]
    Cyclical,
    /// Mutual nearest neighbours (cyclical distance 0), best `m` by similarity.
    Mutual,
}

/// Matching settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct MatchConfig {
    /// Correspondences kept per image pair (the paper's `M`).
    pub m: usize,
    /// Selection rule.
    pub selection: Selection,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            m: 50,
            selection: Selection::Cyclical,
        }
    }
}

/// One cell correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellMatch {
    /// Target cell `(gx, gy)`.
    pub target: (usize, usize),
    /// Its best reference cell.
    pub reference: (usize, usize),
    /// Cosine similarity of the pair.
    pub similarity: f32,
    /// Cyclical distance in grid cells (0 for mutual nearest neighbours).
    pub cycle_distance: f32,
}

/// The selected matches of one image pair.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct MatchResult {
    /// Matches, best first.
    pub matches: Vec<CellMatch>,
    /// Mean similarity of the selected matches (the paper's view confidence).
    pub confidence: f32,
}

/// Rows of the L2-normalised features of the selected cells, and their indices.
fn gather(map: &FeatureMap, cells: &[bool]) -> (Mat<f32>, Vec<usize>) {
    let idx: Vec<usize> = cells
        .iter()
        .enumerate()
        .filter(|(_, s)| **s)
        .map(|(i, _)| i)
        .collect();
    let c = map.channels();
    let mut m = Mat::<f32>::zeros(idx.len(), c);
    for (r, &i) in idx.iter().enumerate() {
        let f = map.feature_at(i).unwrap_or(&[]);
        let n = f.iter().map(|v| v * v).sum::<f32>().sqrt();
        for (j, v) in f.iter().enumerate() {
            m[(r, j)] = if n > 0.0 { v / n } else { 0.0 };
        }
    }
    (m, idx)
}

/// Matches the foreground cells of `target` to those of `reference` (eq. 2
/// and 3).
///
/// # Errors
/// [`CorrespondError::Mismatch`] for differing channel counts or mask
/// lengths, [`CorrespondError::EmptyMask`] when a mask selects nothing.
pub fn match_cells(
    target: &FeatureMap,
    target_cells: &[bool],
    reference: &FeatureMap,
    reference_cells: &[bool],
    config: &MatchConfig,
) -> Result<MatchResult, CorrespondError> {
    if target.channels() != reference.channels() {
        return Err(CorrespondError::Mismatch(format!(
            "{} vs {} feature channels",
            target.channels(),
            reference.channels()
        )));
    }
    if target_cells.len() != target.cells() || reference_cells.len() != reference.cells() {
        return Err(CorrespondError::Mismatch(
            "cell masks need one entry per cell".into(),
        ));
    }
    let (t, ti) = gather(target, target_cells);
    let (r, ri) = gather(reference, reference_cells);
    if ti.is_empty() {
        return Err(CorrespondError::EmptyMask("target"));
    }
    if ri.is_empty() {
        return Err(CorrespondError::EmptyMask("reference"));
    }
    let mut s = Mat::<f32>::zeros(ti.len(), ri.len());
    faer::linalg::matmul::matmul(
        s.as_mut(),
        Accum::Replace,
        t.as_ref(),
        r.transpose(),
        1.0,
        Par::Seq,
    );
    // Row argmax (target -> reference) and column argmax (reference -> target)
    // in one pass over the column-major score matrix; ties go to the lower
    // index.
    let mut row_best = vec![(0usize, f32::NEG_INFINITY); ti.len()];
    let mut col_best = vec![0usize; ri.len()];
    for (q, cb) in col_best.iter_mut().enumerate() {
        let col = s.col_as_slice(q);
        let mut best = (0usize, f32::NEG_INFINITY);
        for (p, (&v, rb)) in col.iter().zip(row_best.iter_mut()).enumerate() {
            if v > best.1 {
                best = (p, v);
            }
            if v > rb.1 {
                *rb = (q, v);
            }
        }
        *cb = best.0;
    }
    let gw_t = target.grid_width();
    let gw_r = reference.grid_width();
    let mut cand: Vec<CellMatch> = (0..ti.len())
        .map(|p| {
            let (q, sim) = row_best[p];
            let back = col_best[q];
            let (a, b) = (ti[p], ti[back]);
            let (ax, ay, bx, by) = (
                (a % gw_t) as f32,
                (a / gw_t) as f32,
                (b % gw_t) as f32,
                (b / gw_t) as f32,
            );
            CellMatch {
                target: (a % gw_t, a / gw_t),
                reference: (ri[q] % gw_r, ri[q] / gw_r),
                similarity: sim,
                cycle_distance: ((ax - bx).powi(2) + (ay - by).powi(2)).sqrt(),
            }
        })
        .collect();
    if config.selection == Selection::Mutual {
        cand.retain(|c| c.cycle_distance == 0.0);
    }
    cand.sort_by(|a, b| {
        a.cycle_distance
            .total_cmp(&b.cycle_distance)
            .then(b.similarity.total_cmp(&a.similarity))
            .then(a.target.1.cmp(&b.target.1))
            .then(a.target.0.cmp(&b.target.0))
    });
    cand.truncate(config.m);
    let confidence = if cand.is_empty() {
        0.0
    } else {
        cand.iter().map(|c| c.similarity).sum::<f32>() / cand.len() as f32
    };
    Ok(MatchResult {
        matches: cand,
        confidence,
    })
}
