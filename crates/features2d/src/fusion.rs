use faer::{Accum, Mat, Par};

use crate::{FeatureMap, Features2dError};

/// Parallelism of the products: sequential. faer's parallel products are not
/// bit-identical across thread counts (a test caught it), and results must
/// not depend on the machine's core count.
fn par() -> Par {
    Par::Seq
}

/// Fuses the maps of several backends per eq. 1: each map's per-cell
/// features are L2-normalised, scaled by its weight `alpha`, and
/// concatenated. All maps must share the same grid (same crop and cell
/// layout).
///
/// # Errors
/// [`Features2dError::Mismatch`] for differing grids,
/// [`Features2dError::NotEnoughData`] for no maps or a non-finite weight.
pub fn fuse(maps: &[(&FeatureMap, f32)]) -> Result<FeatureMap, Features2dError> {
    let Some((first, _)) = maps.first() else {
        return Err(Features2dError::NotEnoughData(
            "fuse needs at least one feature map".into(),
        ));
    };
    for (m, a) in maps {
        if (m.grid_width(), m.grid_height(), m.crop())
            != (first.grid_width(), first.grid_height(), first.crop())
        {
            return Err(Features2dError::Mismatch(format!(
                "grid {}x{} over {:?} vs {}x{} over {:?}",
                m.grid_width(),
                m.grid_height(),
                m.crop(),
                first.grid_width(),
                first.grid_height(),
                first.crop()
            )));
        }
        if !a.is_finite() {
            return Err(Features2dError::NotEnoughData(format!(
                "fusion weight {a} is not finite"
            )));
        }
    }
    let normed: Vec<(FeatureMap, f32)> = maps.iter().map(|(m, a)| (m.normalized(), *a)).collect();
    let channels: usize = normed.iter().map(|(m, _)| m.channels()).sum();
    let mut data = Vec::with_capacity(first.cells() * channels);
    for i in 0..first.cells() {
        for (m, a) in &normed {
            data.extend(m.feature_at(i).unwrap_or(&[]).iter().map(|v| v * a));
        }
    }
    first.with_data(channels, data)
}

/// PCA fitted jointly on the selected cells of a (target, reference) pair
/// (appendix 1.2: "for each 2D universal feature pair ... we reduce its
/// dimension to 64 using PCA"), applied to every cell of both maps, and the
/// projected features L2-normalised. `dims` is clamped to the feature
/// dimension. The sign of each component is fixed (largest loading
/// positive) so the output is deterministic.
///
/// # Errors
/// [`Features2dError::NotEnoughData`] with fewer than 2 selected cells,
/// [`Features2dError::Mismatch`] for differing channel counts or mask
/// lengths, [`Features2dError::Numerical`] if the eigensolver fails.
pub fn joint_pca(
    target: &FeatureMap,
    target_cells: &[bool],
    reference: &FeatureMap,
    reference_cells: &[bool],
    dims: usize,
) -> Result<(FeatureMap, FeatureMap), Features2dError> {
    let c = target.channels();
    if reference.channels() != c {
        return Err(Features2dError::Mismatch(format!(
            "{c} vs {} channels",
            reference.channels()
        )));
    }
    if target_cells.len() != target.cells() || reference_cells.len() != reference.cells() {
        return Err(Features2dError::Mismatch(
            "cell masks must have one entry per cell".into(),
        ));
    }
    let rows: Vec<&[f32]> = target_cells
        .iter()
        .enumerate()
        .filter(|(_, s)| **s)
        .filter_map(|(i, _)| target.feature_at(i))
        .chain(
            reference_cells
                .iter()
                .enumerate()
                .filter(|(_, s)| **s)
                .filter_map(|(i, _)| reference.feature_at(i)),
        )
        .collect();
    let pca = Pca::fit(&rows, dims)?;
    let project = |m: &FeatureMap| -> Result<FeatureMap, Features2dError> {
        m.with_data(pca.dims(), pca.project(m.as_slice()))
    };
    Ok((project(target)?, project(reference)?))
}

/// A principal-component projection fitted on feature rows: the mean and
/// the top `dims` directions, each with its largest loading positive (a
/// deterministic sign). Used per (target, reference) pair for the 2D maps
/// and for the 3D point features (appendix 1.2: 1024 → 64).
#[derive(Debug, Clone)]
pub struct Pca {
    mean: Vec<f32>,
    basis: Mat<f32>,
}

impl Pca {
    /// Fits on `rows` (each of the same length `c`); `dims` is clamped to `c`.
    ///
    /// # Errors
    /// [`Features2dError::NotEnoughData`] with fewer than 2 rows,
    /// [`Features2dError::Mismatch`] for rows of different lengths,
    /// [`Features2dError::Numerical`] if the eigensolver fails.
    pub fn fit(rows: &[&[f32]], dims: usize) -> Result<Self, Features2dError> {
        let n = rows.len();
        if n < 2 {
            return Err(Features2dError::NotEnoughData(format!(
                "PCA needs at least 2 rows (foreground cells or points), got {n}"
            )));
        }
        let c = rows[0].len();
        if c == 0 || rows.iter().any(|r| r.len() != c) {
            return Err(Features2dError::Mismatch(
                "PCA rows must share one non-zero length".into(),
            ));
        }
        let dims = dims.clamp(1, c);
        let mut mean = vec![0f32; c];
        for r in rows {
            mean.iter_mut()
                .zip(r.iter())
                .for_each(|(m, v)| *m += v / n as f32);
        }
        // Centred data X (n x c).
        let x = Mat::<f32>::from_fn(n, c, |i, j| rows[i][j] - mean[j]);
        let v = top_components(&x, dims)?;
        let mut basis = Mat::<f32>::zeros(c, dims);
        for k in 0..dims {
            // Fix the sign: the largest loading positive.
            let (mut best, mut sign) = (0f32, 1f32);
            for i in 0..c {
                let val = v[(i, k)];
                if val.abs() > best {
                    best = val.abs();
                    sign = val.signum();
                }
            }
            for i in 0..c {
                basis[(i, k)] = v[(i, k)] * sign;
            }
        }
        Ok(Self { mean, basis })
    }

    /// Output dimensions.
    pub fn dims(&self) -> usize {
        self.basis.ncols()
    }

    /// Input dimensions.
    pub fn channels(&self) -> usize {
        self.mean.len()
    }

    /// Projects row-major rows (`data.len()` a multiple of
    /// [`Pca::channels`]; a trailing partial row is ignored) and
    /// L2-normalises each projected row.
    pub fn project(&self, data: &[f32]) -> Vec<f32> {
        let (c, dims) = (self.channels(), self.dims());
        let rows = data.len() / c;
        let xm = Mat::<f32>::from_fn(rows, c, |i, j| data[i * c + j] - self.mean[j]);
        let mut y = Mat::<f32>::zeros(rows, dims);
        faer::linalg::matmul::matmul(
            y.as_mut(),
            Accum::Replace,
            xm.as_ref(),
            self.basis.as_ref(),
            1.0,
            Par::Seq,
        );
        let mut out = Vec::with_capacity(rows * dims);
        for i in 0..rows {
            let row: Vec<f32> = (0..dims).map(|k| y[(i, k)]).collect();
            let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
            out.extend(row.iter().map(|v| if norm > 0.0 { v / norm } else { 0.0 }));
        }
        out
    }
}

fn mul(a: faer::MatRef<'_, f32>, b: faer::MatRef<'_, f32>) -> Mat<f32> {
    let mut out = Mat::<f32>::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a, b, 1.0, par());
    out
}

/// Eigendecomposition of a symmetric matrix, eigenvalues ascending, with
/// explicit sequential parallelism (the convenience `self_adjoint_eigen`
/// follows the global setting, whose parallel path is not bit-identical
/// across thread counts).
fn sym_eigen(a: &Mat<f32>) -> Result<Mat<f32>, Features2dError> {
    let n = a.nrows();
    let mut u = Mat::<f32>::zeros(n, n);
    let mut s = faer::diag::Diag::<f32>::zeros(n);
    let scratch = faer::linalg::evd::self_adjoint_evd_scratch::<f32>(
        n,
        faer::linalg::evd::ComputeEigenvectors::Yes,
        Par::Seq,
        Default::default(),
    );
    let mut buf = faer::dyn_stack::MemBuffer::new(scratch);
    faer::linalg::evd::self_adjoint_evd(
        a.as_ref(),
        s.as_mut(),
        Some(u.as_mut()),
        Par::Seq,
        faer::dyn_stack::MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|e| Features2dError::Numerical(format!("{e:?}")))?;
    Ok(u)
}

/// `a · b` with eight partial sums: vectorisable, and in a fixed order,
/// so that the same inputs give the same bits on any thread count.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Orthonormalises the columns in place (modified Gram–Schmidt), on a
/// contiguous column-major copy so that the inner loops vectorise.
fn orthonormalize(q: &mut Mat<f32>) {
    let (c, l) = (q.nrows(), q.ncols());
    let mut cols: Vec<f32> = (0..l).flat_map(|j| q.col_as_slice(j).to_vec()).collect();
    for j in 0..l {
        let (done, rest) = cols.split_at_mut(j * c);
        let col = &mut rest[..c];
        for k in 0..j {
            let prev = &done[k * c..(k + 1) * c];
            let dot = dot(prev, col);
            for (v, p) in col.iter_mut().zip(prev) {
                *v -= dot * p;
            }
        }
        let norm = dot(col, col).sqrt();
        if norm > 0.0 {
            col.iter_mut().for_each(|v| *v /= norm);
        }
    }
    for j in 0..l {
        q.col_as_slice_mut(j)
            .copy_from_slice(&cols[j * c..(j + 1) * c]);
    }
}

/// Extra directions kept during the subspace iteration.
const OVERSAMPLE: usize = 16;
/// Subspace iterations: the top-64 subspace of DINOv2 features settles in a
/// few (the matching precision is unchanged against the full eigensolve).
const SUBSPACE_ITERS: usize = 6;

/// Top `dims` principal directions (columns, c x dims) of the centred data.
/// Narrow features use the full eigendecomposition of the covariance; wide
/// ones a block subspace iteration on it followed by a Rayleigh–Ritz step
/// (a deterministic start), which replaces a 384x384 eigensolve by a few
/// 384x80 products and an 80x80 eigensolve.
fn top_components(x: &Mat<f32>, dims: usize) -> Result<Mat<f32>, Features2dError> {
    let cov = mul(x.transpose(), x.as_ref());
    let c = cov.nrows();
    let l = dims + OVERSAMPLE;
    if 2 * l >= c {
        let u = sym_eigen(&cov)?;
        return Ok(Mat::from_fn(c, dims, |i, k| u[(i, c - 1 - k)]));
    }
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut q = Mat::<f32>::from_fn(c, l, |_, _| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    });
    orthonormalize(&mut q);
    for _ in 0..SUBSPACE_ITERS {
        q = mul(cov.as_ref(), q.as_ref());
        orthonormalize(&mut q);
    }
    let t = mul(q.transpose(), mul(cov.as_ref(), q.as_ref()).as_ref());
    let u = sym_eigen(&t)?;
    let v = mul(q.as_ref(), u.as_ref());
    Ok(Mat::from_fn(c, dims, |i, k| v[(i, l - 1 - k)]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CropRect;

    #[test]
    fn pca_is_identical_on_any_thread_count() {
        let data: Vec<f32> = (0..400 * 96)
            .map(|i| ((i as u32).wrapping_mul(2_654_435_761) % 1000) as f32 / 1000.0)
            .collect();
        let m = FeatureMap::new(20, 20, 96, data, CropRect::square(0, 0, 280), 280).unwrap();
        let cells = vec![true; 400];
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| joint_pca(&m, &cells, &m, &cells, 32).unwrap())
        };
        let (a, b) = (run(1), run(3));
        assert_eq!(a.0.as_slice(), b.0.as_slice());
    }

    #[test]
    fn subspace_iteration_finds_the_top_components() {
        // 600 cells of 128-d features with a decaying spectrum: the top 8 of
        // the subspace iteration align with the exact eigenvectors.
        let mut state = 7u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        let x = Mat::<f32>::from_fn(600, 128, |_, j| rnd() * 10.0 / (1.0 + j as f32));
        let cov = mul(x.transpose(), x.as_ref());
        let exact = sym_eigen(&cov).unwrap();
        let fast = top_components(&x, 8).unwrap();
        for k in 0..8 {
            let dot: f32 = (0..128).map(|i| exact[(i, 127 - k)] * fast[(i, k)]).sum();
            assert!(dot.abs() > 0.99, "component {k}: |cos| {}", dot.abs());
        }
    }

    fn map(data: Vec<f32>, c: usize) -> FeatureMap {
        let cells = data.len() / c;
        FeatureMap::new(cells, 1, c, data, CropRect::square(0, 0, 10), 14).unwrap()
    }

    #[test]
    fn fusion_normalises_weights_and_concatenates() {
        let a = map(vec![3.0, 4.0, 0.0, 2.0], 2);
        let b = map(vec![1.0, 0.0, 0.0, 0.0], 2);
        let f = fuse(&[(&a, 0.7), (&b, 0.3)]).unwrap();
        assert_eq!(f.channels(), 4);
        let c0 = f.feature_at(0).unwrap();
        assert!(
            (c0[0] - 0.42).abs() < 1e-6
                && (c0[1] - 0.56).abs() < 1e-6
                && (c0[2] - 0.3).abs() < 1e-6
        );
        // A zero feature stays zero.
        assert_eq!(f.feature_at(1).unwrap()[2..], [0.0, 0.0]);
        let other = FeatureMap::new(2, 1, 2, vec![0.0; 4], CropRect::square(5, 0, 10), 14).unwrap();
        assert!(matches!(
            fuse(&[(&a, 1.0), (&other, 1.0)]),
            Err(Features2dError::Mismatch(_))
        ));
    }

    #[test]
    fn pca_recovers_the_dominant_direction() {
        // Points spread along (1, 1, 0) with tiny noise in z: one component
        // explains everything; projected features are ±1.
        let t: Vec<f32> = (0..10)
            .flat_map(|i| {
                let s = i as f32 - 4.5;
                [s, s, 0.01 * (i % 2) as f32]
            })
            .collect();
        let r: Vec<f32> = (0..6)
            .flat_map(|i| {
                let s = 2.0 * (i as f32 - 2.5);
                [s, s, -0.01 * (i % 2) as f32]
            })
            .collect();
        let (tm, rm) = (map(t, 3), map(r, 3));
        let (pt, pr) = joint_pca(&tm, &[true; 10], &rm, &[true; 6], 1).unwrap();
        assert_eq!(pt.channels(), 1);
        // Cells below the mean project to -1, above to +1 (after normalisation).
        let first = pt.feature_at(0).unwrap()[0];
        let last = pt.feature_at(9).unwrap()[0];
        assert!(
            (first.abs() - 1.0).abs() < 1e-5 && (first + last).abs() < 1e-5,
            "{first} {last}"
        );
        assert!((pr.feature_at(0).unwrap()[0] - first).abs() < 1e-5);
        assert!(joint_pca(&tm, &[false; 10], &rm, &[false; 6], 1).is_err());
    }
}
