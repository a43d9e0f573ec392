//! The refinement problem: fixed data, parameters, the total loss and its
//! gradient by the chain rule (see the crate docs for the model).

use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector3};
use universal6d_core::{Intrinsics, Mask, Mesh, RgbdFrame, Sim3};
use universal6d_features3d::{PointFeatures, PointIndex};
use universal6d_render::lod::simplified_triangles;
use universal6d_render::{CpuRasterizer, SoftSilhouetteParams, crop_intrinsics};

use crate::losses::{align_loss, chamfer_loss, mask_loss, pose_losses};
use crate::mesh_reg::Topology;
use crate::{LossWeights, RefineConfig, RefineError};

/// Which posed vertices the camera `k` sees: rasterize the posed mesh and
/// keep the vertices whose depth is within `tolerance` of the z-buffer at
/// their pixel. Unlike a normal test, this handles self-occlusion and
/// meshes with inconsistent winding.
///
/// # Errors
/// Rendering errors (invalid intrinsics).
pub fn visible_vertices(
    p: &[Point3<f64>],
    triangles: &[[u32; 3]],
    k: &Intrinsics,
    tolerance: f64,
) -> Result<Vec<bool>, RefineError> {
    let mesh = Mesh {
        positions: p.iter().map(|q| q.cast()).collect(),
        triangles: triangles.to_vec(),
        normals: None,
        uvs: None,
        colors: None,
        texture: None,
    };
    let vb = CpuRasterizer::default().rasterize(&mesh, &Sim3::identity(), k)?;
    Ok(p.iter()
        .map(|q| {
            let Some((x, y)) = k.project(q) else {
                return false;
            };
            if x < 0.0 || y < 0.0 {
                return false;
            }
            vb.depth
                .get(x as u32, y as u32)
                .is_some_and(|z| *z > 0.0 && q.z <= f64::from(*z) + tolerance)
        })
        .collect())
}

/// The occlusion rule every stage shares: a model surface at depth
/// `surface_z` (metres) that lands outside the target mask may be hidden
/// there when the observed depth `observed` is valid and lies in front of
/// it or at its depth, within `tolerance` (an occluder, or a mask cut short).
/// An observed surface behind it, or no depth, contradicts it instead.
///
/// ```
/// use universal6d_refine::may_be_hidden;
/// assert!(may_be_hidden(0.50, 0.60, 0.02)); // something in front of it
/// assert!(may_be_hidden(0.61, 0.60, 0.02)); // the object itself, cut from the mask
/// assert!(!may_be_hidden(0.90, 0.60, 0.02)); // the table behind: we would see it
/// assert!(!may_be_hidden(0.0, 0.60, 0.02)); // no depth
/// ```
pub fn may_be_hidden(observed: f32, surface_z: f64, tolerance: f64) -> bool {
    universal6d_core::DepthImage::is_valid_depth(observed)
        && f64::from(observed) <= surface_z + tolerance
}

/// What the refinement aligns to: the target's depth points and its mask
/// in a square crop.
#[derive(Debug, Clone)]
pub struct RefineTarget {
    /// Camera-frame points under the (slightly eroded) mask, subsampled.
    pub points: Vec<Point3<f64>>,
    /// Intrinsics of the mask crop.
    pub intrinsics: Intrinsics,
    /// The mask resampled into the crop, row-major.
    pub mask: Vec<bool>,
    /// The frame's depth resampled into the crop, row-major (0 where
    /// invalid or outside the frame; empty when not known).
    pub depth: Vec<f32>,
    /// Crop pixels outside the mask that may hide the object (see
    /// [`RefineTarget::ignore_hidden`]); empty: none. The silhouette term
    /// does not count them and the Chamfer term does not pull visible
    /// vertices that land on them.
    pub ignore: Vec<bool>,
    /// Crop pixels beyond the frame's border, row-major (empty: none):
    /// nothing is observed there, so the object may extend into them (an
    /// object cut off by the border). [`RefineTarget::ignore_hidden`]
    /// treats them as hidden.
    pub beyond_frame: Vec<bool>,
    /// The reference's metric size is known (it is this very object's CAD
    /// model, in metres): refiners keep the coarse scale and the mesh's
    /// shape, and fit the rigid pose only. `false` from
    /// [`RefineTarget::from_frame`].
    pub known_scale: bool,
    /// `Some(axis)` (camera frame, unit): the object stands upright on a
    /// plane with this normal, and the coarse pose's up (`y`) axis lies on
    /// it; refiners turn the pose only about this axis, so it stays
    /// upright (its azimuth, position, scale and shape are still
    /// refined). The pipeline sets it when the coarse stage's winner was
    /// fitted about the supporting plane's normal
    /// (`RefinementSetup::keep_upright`). `None` from
    /// [`RefineTarget::from_frame`]: free rotation.
    pub upright_axis: Option<Unit<Vector3<f64>>>,
}

impl RefineTarget {
    /// The target of `mask` in `frame`: depth points of the mask eroded by
    /// 2 pixels (mask edges bleed into the background), at most
    /// `max_points` (an even subsample), and the mask in a `size x size`
    /// crop padded by 15 %.
    ///
    /// # Errors
    /// [`RefineError::NoTarget`] for an empty mask or no valid depth.
    pub fn from_frame(
        frame: &RgbdFrame,
        mask: &Mask,
        size: u32,
        max_points: usize,
    ) -> Result<Self, RefineError> {
        let bbox = mask
            .bounding_box()
            .ok_or_else(|| RefineError::NoTarget("the mask is empty".into()))?;
        let (intrinsics, window) = crop_intrinsics(frame.intrinsics(), bbox, 0.15, size)?;
        let crop = mask.resample_window(window, size, false);
        let depth = frame.depth().resample_window(window, size, 0.0).into_vec();
        let beyond_frame = mask
            .window_inside(window, size)
            .as_slice()
            .iter()
            .map(|inside| !inside)
            .collect();
        let eroded = mask.grown(-2);
        let mut pts = frame.masked_points(&eroded)?;
        if pts.len() < 10 {
            pts = frame.masked_points(mask)?;
        }
        if pts.is_empty() {
            return Err(RefineError::NoTarget(
                "no valid depth under the mask".into(),
            ));
        }
        let stride = pts.len().div_ceil(max_points.max(1));
        let points = pts.into_iter().step_by(stride.max(1)).collect();
        Ok(Self {
            points,
            intrinsics,
            mask: crop.as_slice().to_vec(),
            depth,
            ignore: Vec::new(),
            beyond_frame,
            known_scale: false,
            upright_axis: None,
        })
    }

    /// Whether crop pixel `i` lies beyond the frame's border.
    pub fn is_beyond_frame(&self, i: usize) -> bool {
        self.beyond_frame.get(i).copied().unwrap_or(false)
    }

    /// Marks the crop pixels outside the mask where the object rendered at
    /// the coarse pose (`rendered`, a depth image in the crop's intrinsics,
    /// 0 where empty) is not contradicted by the observed depth
    /// ([`RefineTarget::depth`]): the observed surface is in front of the
    /// rendered one or at its depth (within `tolerance` metres), so an
    /// occluder or a truncated mask may hide it there; so may a pixel beyond
    /// the frame ([`RefineTarget::beyond_frame`]). A rendered pixel whose
    /// observed surface lies behind it, or that has no depth, stays a
    /// background pixel.
    ///
    /// # Errors
    /// [`RefineError::NoTarget`] when the rendering or the observed depth
    /// does not match the crop.
    pub fn ignore_hidden(
        &mut self,
        rendered: &universal6d_core::DepthImage,
        tolerance: f64,
    ) -> Result<(), RefineError> {
        let n = self.mask.len();
        if rendered.as_slice().len() != n || self.depth.len() != n {
            return Err(RefineError::NoTarget(format!(
                "the rendering has {} pixels and the observed depth {}, the crop {n}",
                rendered.as_slice().len(),
                self.depth.len()
            )));
        }
        use universal6d_core::DepthImage;
        self.ignore = self
            .mask
            .iter()
            .zip(rendered.as_slice().iter().zip(&self.depth))
            .enumerate()
            .map(|(i, (&m, (&r, &o)))| {
                !m && DepthImage::is_valid_depth(r)
                    && (self.is_beyond_frame(i) || may_be_hidden(o, f64::from(r), tolerance))
            })
            .collect();
        Ok(())
    }
}

/// Per-point 3D features for `L_g`: one row per target point (the order of
/// [`RefineTarget::points`]) and one per reference vertex.
#[derive(Debug, Clone)]
pub struct AlignFeatures {
    /// Target point features.
    pub target: PointFeatures,
    /// Reference vertex features.
    pub model: PointFeatures,
}

/// The optimised quantities.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Rotation increment `ΔR` (accumulated on the manifold).
    pub rotation: Rotation3<f64>,
    /// Translation increment `ΔT`, metres.
    pub translation: Vector3<f64>,
    /// Per-axis log scale `Δs`.
    pub log_scale: Vector3<f64>,
    /// Per-vertex deformation `ΔV` (object units).
    pub deform: Vec<Vector3<f64>>,
}

impl Params {
    /// The identity start for `n` vertices.
    pub fn zero(n: usize) -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
            log_scale: Vector3::zeros(),
            deform: vec![Vector3::zeros(); n],
        }
    }
}

/// The gradient of the total loss: the rotation's is the tangent
/// (left-perturbation) gradient at the current rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Gradient {
    /// `∂L/∂ω` for `R ← exp([ω]×) R`, at `ω = 0`.
    pub rotation: Vector3<f64>,
    /// `∂L/∂ΔT`.
    pub translation: Vector3<f64>,
    /// `∂L/∂Δs`.
    pub log_scale: Vector3<f64>,
    /// `∂L/∂ΔV`.
    pub deform: Vec<Vector3<f64>>,
}

/// The value of every term (unweighted).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossTerms {
    /// `1 − softIoU`.
    pub mask: f64,
    /// Chamfer.
    pub chamfer: f64,
    /// Universal alignment.
    pub align: f64,
    /// Pose regularisation.
    pub pose: f64,
    /// Centre regularisation.
    pub centre: f64,
    /// Deformation magnitude.
    pub deform: f64,
    /// Edge length.
    pub edge: f64,
    /// Normal consistency.
    pub normal: f64,
    /// Laplacian smoothness.
    pub laplacian: f64,
    /// Pairs used by the alignment term.
    pub pairs: usize,
}

impl LossTerms {
    /// The weighted sum.
    pub fn total(&self, w: &LossWeights) -> f64 {
        w.mask * self.mask
            + w.chamfer * self.chamfer
            + w.align * self.align
            + w.pose * self.pose
            + w.centre * self.centre
            + w.deform * self.deform
            + w.edge * self.edge
            + w.normal * self.normal
            + w.laplacian * self.laplacian
    }
}

/// Fixed data of one refinement.
#[derive(Debug)]
pub struct Problem {
    rest: Vec<Point3<f64>>,
    tris: Vec<[u32; 3]>,
    /// The mask term's triangles ([`RefineConfig::silhouette_triangles`]).
    silhouette_tris: Vec<[u32; 3]>,
    topology: Topology,
    base: Matrix3<f64>,
    base_rotation: Rotation3<f64>,
    t0: Vector3<f64>,
    scale: f64,
    p0: Vec<Point3<f64>>,
    target: Vec<Point3<f64>>,
    target_ids: Vec<usize>,
    index: PointIndex,
    k: Intrinsics,
    mask: Vec<bool>,
    ignore: Vec<bool>,
    silhouette: SoftSilhouetteParams,
    weights: LossWeights,
    beta_g: f32,
    candidates: usize,
    template: Mesh,
}

impl Problem {
    /// Sets up the problem; target points farther than 0.75 of the
    /// object's size from the coarse centre are dropped (mask bleed).
    ///
    /// # Errors
    /// [`RefineError::NoTarget`] when fewer than 10 target points remain or
    /// the crop mask does not match its intrinsics; mesh errors.
    pub fn new(
        mesh: &Mesh,
        coarse: &Sim3,
        target: &RefineTarget,
        config: &RefineConfig,
    ) -> Result<Self, RefineError> {
        mesh.validate()?;
        if target.mask.len() != target.intrinsics.width as usize * target.intrinsics.height as usize
        {
            return Err(RefineError::NoTarget(format!(
                "the crop mask has {} pixels, its intrinsics {}x{}",
                target.mask.len(),
                target.intrinsics.width,
                target.intrinsics.height
            )));
        }
        let rest: Vec<Point3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
        let base = coarse.rotation.matrix() * coarse.scale;
        let t0 = coarse.translation;
        let p0 = rest
            .iter()
            .map(|v| Point3::from(base * v.coords + t0))
            .collect();
        let (target_ids, kept): (Vec<usize>, Vec<Point3<f64>>) = target
            .points
            .iter()
            .enumerate()
            .filter(|(_, p)| (p.coords - t0).norm() < 0.75 * coarse.scale)
            .map(|(i, p)| (i, *p))
            .unzip();
        if kept.len() < 10 {
            return Err(RefineError::NoTarget(format!(
                "{} of {} target points lie near the coarse pose",
                kept.len(),
                target.points.len()
            )));
        }
        Ok(Self {
            topology: Topology::new(&rest, &mesh.triangles),
            index: PointIndex::new(&kept),
            rest,
            tris: mesh.triangles.clone(),
            silhouette_tris: if config.silhouette_triangles == 0 {
                mesh.triangles.clone()
            } else {
                simplified_triangles(
                    &mesh.positions,
                    &mesh.triangles,
                    config.silhouette_triangles,
                    0.01,
                )
            },
            base,
            base_rotation: coarse.rotation,
            t0,
            scale: coarse.scale,
            p0,
            target: kept,
            target_ids,
            k: target.intrinsics,
            mask: target.mask.clone(),
            ignore: if target.ignore.len() == target.mask.len() {
                target.ignore.clone()
            } else {
                Vec::new()
            },
            silhouette: config.silhouette,
            weights: config.weights,
            beta_g: config.beta_g,
            candidates: config.pair_candidates.max(1),
            template: mesh.clone(),
        })
    }

    /// Deformed object-frame vertices `W = V + ΔV` and `q = e^{Δs} ⊙ W`.
    fn deformed(&self, x: &Params) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
        let e = x.log_scale.map(f64::exp);
        let w: Vec<Point3<f64>> = self
            .rest
            .iter()
            .zip(&x.deform)
            .map(|(v, d)| v + d)
            .collect();
        let q = w.iter().map(|w| w.coords.component_mul(&e)).collect();
        (w, q)
    }

    /// Posed vertices of `x`.
    pub fn posed(&self, x: &Params) -> Vec<Point3<f64>> {
        let a = x.rotation.matrix() * self.base;
        let t = self.t0 + x.translation;
        self.deformed(x)
            .1
            .iter()
            .map(|q| Point3::from(a * q + t))
            .collect()
    }

    /// `L_g` pairs at `x`: for each target point, among its
    /// `pair_candidates` nearest posed vertices, the one with the highest
    /// feature cosine, kept when above `β_g`.
    pub fn pairs(&self, x: &Params, features: Option<&AlignFeatures>) -> Vec<(usize, Point3<f64>)> {
        let Some(f) = features else {
            return Vec::new();
        };
        let p = self.posed(x);
        let index = PointIndex::new(&p);
        let mut out = Vec::new();
        for (t, &id) in self.target.iter().zip(&self.target_ids) {
            let best = index
                .nearest(t, self.candidates)
                .into_iter()
                .map(|j| (j, f.target.cosine(id, &f.model, j)))
                .fold(None::<(usize, f32)>, |acc, c| match acc {
                    Some(a) if a.1 >= c.1 => Some(a),
                    _ => Some(c),
                });
            if let Some((j, c)) = best
                && c > self.beta_g
            {
                out.push((j, *t));
            }
        }
        out
    }

    /// The vertices visible at `x` in the mask crop's camera (tolerance
    /// 2 % of the object's size), for the Chamfer term.
    ///
    /// # Errors
    /// Rendering errors.
    pub fn visibility(&self, x: &Params) -> Result<Vec<bool>, RefineError> {
        let p = self.posed(x);
        let mut visible = visible_vertices(&p, &self.tris, &self.k, 0.02 * self.scale)?;
        if !self.ignore.is_empty() {
            // A vertex on a pixel that may be hidden has no depth counterpart.
            for (v, q) in visible.iter_mut().zip(&p) {
                if let Some((x, y)) = self.k.project(q)
                    && self.k.contains(x, y)
                {
                    let i = y as usize * self.k.width as usize + x as usize;
                    if self.ignore.get(i).copied().unwrap_or(false) {
                        *v = false;
                    }
                }
            }
        }
        Ok(visible)
    }

    /// Loss terms at `x` and, when `with_grad`, the gradient of the
    /// weighted total; `visible` selects the vertices of the Chamfer
    /// term's model-to-target side (from [`Problem::visibility`]).
    ///
    /// # Errors
    /// Soft-silhouette errors.
    pub fn evaluate(
        &self,
        x: &Params,
        pairs: &[(usize, Point3<f64>)],
        visible: &[bool],
        with_grad: bool,
    ) -> Result<(LossTerms, Gradient), RefineError> {
        let w8 = &self.weights;
        let n = self.rest.len();
        let rot = x.rotation.matrix();
        let a = rot * self.base;
        let (w, q) = self.deformed(x);
        let t = self.t0 + x.translation;
        let p: Vec<Point3<f64>> = q.iter().map(|q| Point3::from(a * q + t)).collect();
        let facing: Vec<bool> = (0..n)
            .map(|i| visible.get(i).copied().unwrap_or(false))
            .collect();
        let mut terms = LossTerms {
            pairs: pairs.len(),
            ..LossTerms::default()
        };
        let mut gp = vec![Vector3::zeros(); n];
        let mut add = |g: &[Vector3<f64>], wt: f64| {
            gp.iter_mut().zip(g).for_each(|(a, b)| *a += b * wt);
        };
        if w8.mask > 0.0 {
            let (v, g) = mask_loss(
                &p,
                &self.silhouette_tris,
                &self.k,
                &self.mask,
                &self.ignore,
                self.silhouette,
            )?;
            terms.mask = v;
            add(&g, w8.mask);
        }
        let (v, g) = chamfer_loss(&p, &facing, &self.target, &self.index, self.scale);
        terms.chamfer = v;
        add(&g, w8.chamfer);
        let (v, g) = align_loss(&p, pairs, self.scale);
        terms.align = v;
        add(&g, w8.align);
        let ((lp, gpo), (lce, gce)) = pose_losses(&p, &self.p0, self.scale);
        terms.pose = lp;
        terms.centre = lce;
        add(&gpo, w8.pose);
        add(&gce, w8.centre);
        // Terms on W and ΔV.
        terms.deform = x.deform.iter().map(|d| d.norm_squared()).sum::<f64>() / n.max(1) as f64;
        let (ve, ge) = self.topology.edge_loss(&w);
        let (vn, gn) = self.topology.normal_loss(&w);
        let (vl, gl) = self.topology.laplacian_loss(&x.deform);
        terms.edge = ve;
        terms.normal = vn;
        terms.laplacian = vl;
        if !with_grad {
            return Ok((
                terms,
                Gradient {
                    rotation: Vector3::zeros(),
                    translation: Vector3::zeros(),
                    log_scale: Vector3::zeros(),
                    deform: Vec::new(),
                },
            ));
        }
        let e = x.log_scale.map(f64::exp);
        let at = a.transpose();
        let mut g_rot = Vector3::zeros();
        let mut g_t = Vector3::zeros();
        let mut g_s = Vector3::zeros();
        let mut g_dv = Vec::with_capacity(n);
        for i in 0..n {
            let gi = gp[i];
            g_t += gi;
            g_rot += (a * q[i]).cross(&gi);
            let gq = at * gi;
            g_s += gq.component_mul(&q[i]);
            let gw = gq.component_mul(&e) + ge[i] * w8.edge + gn[i] * w8.normal;
            g_dv.push(gw + gl[i] * w8.laplacian + x.deform[i] * (2.0 * w8.deform / n as f64));
        }
        Ok((
            terms,
            Gradient {
                rotation: g_rot,
                translation: g_t,
                log_scale: g_s,
                deform: g_dv,
            },
        ))
    }

    /// The refined pose (coarse uniform scale), the deformed mesh and the
    /// per-axis scale.
    ///
    /// # Errors
    /// Mesh validation errors.
    pub fn result(&self, x: &Params) -> Result<(Sim3, Mesh, Vector3<f64>), RefineError> {
        let (_, q) = self.deformed(x);
        let mut mesh = self.template.clone();
        mesh.positions = q.iter().map(|q| Point3::from(*q).cast()).collect();
        mesh.normals = None;
        mesh.validate()?;
        let pose = Sim3::new(
            x.rotation * self.base_rotation,
            self.t0 + x.translation,
            self.scale,
        )?;
        Ok((pose, mesh, x.log_scale.map(f64::exp)))
    }
}
