//! Adam (Kingma and Ba 2015) with per-group learning rates; the rotation
//! steps on the manifold, `R ← exp([δ]×) R`, from its tangent gradient.

use nalgebra::{Rotation3, Unit, Vector3};

use crate::problem::{Gradient, Params};

const B1: f64 = 0.9;
const B2: f64 = 0.999;
const EPS: f64 = 1e-12;

/// Learning rates per parameter group.
pub(crate) struct Rates {
    pub rotation: f64,
    pub translation: f64,
    pub scale: f64,
    pub deform: f64,
}

#[derive(Clone, Copy, Default)]
struct Moments {
    m: Vector3<f64>,
    v: Vector3<f64>,
}

impl Moments {
    /// Updates the moments with `g` and returns the step direction `m̂ / (√v̂ + ε)`.
    fn update(&mut self, g: &Vector3<f64>, t: i32) -> Vector3<f64> {
        self.m = self.m * B1 + g * (1.0 - B1);
        self.v = self.v * B2 + g.component_mul(g) * (1.0 - B2);
        let mh = self.m / (1.0 - B1.powi(t));
        let vh = self.v / (1.0 - B2.powi(t));
        mh.zip_map(&vh, |m, v| m / (v.sqrt() + EPS))
    }
}

/// Adam state.
pub(crate) struct Adam {
    t: i32,
    rotation: Moments,
    translation: Moments,
    scale: Moments,
    deform: Vec<Moments>,
}

impl Adam {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            t: 0,
            rotation: Moments::default(),
            translation: Moments::default(),
            scale: Moments::default(),
            deform: vec![Moments::default(); n],
        }
    }

    /// One step. With `axis` (unit, camera frame) the rotation turns only
    /// about it: Adam runs on the one angle about the axis (its gradient
    /// `axis · g`), since Adam's per-component normalisation would turn a
    /// projected 3-vector step off the axis.
    pub(crate) fn step(
        &mut self,
        x: &mut Params,
        g: &Gradient,
        lr: &Rates,
        axis: Option<&Unit<Vector3<f64>>>,
    ) {
        self.t += 1;
        let t = self.t;
        let d = match axis {
            Some(a) => {
                let about = Vector3::new(a.dot(&g.rotation), 0.0, 0.0);
                a.into_inner() * self.rotation.update(&about, t).x
            }
            None => self.rotation.update(&g.rotation, t),
        };
        x.rotation = Rotation3::new(-d * lr.rotation) * x.rotation;
        x.translation -= self.translation.update(&g.translation, t) * lr.translation;
        x.log_scale -= self.scale.update(&g.log_scale, t) * lr.scale;
        if lr.deform > 0.0 {
            for ((v, m), gv) in x.deform.iter_mut().zip(&mut self.deform).zip(&g.deform) {
                *v -= m.update(gv, t) * lr.deform;
            }
        }
    }
}
