//! Procedural instances of the six NOCS categories, in metres, NOCS axes
//! (`y` up), with vertex colours from a [`Paint`].
//!
//! Conventions follow the NOCS / Wild6D templates so that either can serve
//! as a reference: the mug's handle points to `+x`; the laptop's hinge runs
//! along `z` with the screen rising at `-x`; the camera's lens looks along
//! `+z`.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::Rng;
use universal6d_core::{Category, Mesh};

use crate::SynthError;
use crate::paint::Paint;

/// A mesh under construction: positions, triangles and per-vertex colours.
#[derive(Debug, Default)]
struct Builder {
    positions: Vec<Point3<f32>>,
    triangles: Vec<[u32; 3]>,
    colors: Vec<[f32; 3]>,
}

impl Builder {
    fn vertex(&mut self, p: Point3<f64>, c: [f32; 3]) -> u32 {
        self.positions.push(p.cast());
        self.colors.push(c);
        (self.positions.len() - 1) as u32
    }

    /// A grid of `rows x cols` vertices from `f(i, j) -> (point, colour)`,
    /// triangulated; `wrap` closes the columns into a ring.
    fn grid(
        &mut self,
        rows: usize,
        cols: usize,
        wrap: bool,
        mut f: impl FnMut(usize, usize) -> (Point3<f64>, [f32; 3]),
    ) {
        let base = self.positions.len() as u32;
        for i in 0..rows {
            for j in 0..cols {
                let (p, c) = f(i, j);
                self.vertex(p, c);
            }
        }
        let idx = |i: usize, j: usize| base + (i * cols + j % cols) as u32;
        let jmax = if wrap { cols } else { cols - 1 };
        for i in 0..rows.saturating_sub(1) {
            for j in 0..jmax {
                let (a, b, c, d) = (idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1));
                self.triangles.push([a, c, b]);
                self.triangles.push([b, c, d]);
            }
        }
    }

    /// A surface of revolution about `y` through the profile `(radius, y)`.
    fn lathe(&mut self, profile: &[(f64, f64)], segments: usize, paint: &Paint, height: f64) {
        self.grid(profile.len(), segments, true, |i, j| {
            let (r, y) = profile[i];
            let th = std::f64::consts::TAU * j as f64 / segments as f64;
            let p = Point3::new(r * th.cos(), y, r * th.sin());
            (p, paint.at(th / std::f64::consts::TAU, y / height))
        });
    }

    /// An axis-aligned box `[lo, hi]` (each face its own vertices), mapped
    /// through `rot` and `offset`.
    fn cuboid(&mut self, lo: Vector3<f64>, hi: Vector3<f64>, frame: &Frame, paint: &Paint) {
        self.cuboid_faces(lo, hi, frame, |_, _| paint);
    }

    /// A box whose face `(axis, side)` (side 0 at `lo`, 1 at `hi`) gets
    /// the paint `face(axis, side)`.
    fn cuboid_faces<'p>(
        &mut self,
        lo: Vector3<f64>,
        hi: Vector3<f64>,
        frame: &Frame,
        face: impl Fn(usize, usize) -> &'p Paint,
    ) {
        let n = 4;
        // 6 faces: (fixed axis, side, u axis, v axis).
        for (axis, side) in [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)] {
            let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
            let paint = face(axis, side);
            self.grid(n, n, false, |i, j| {
                let mut p = Vector3::zeros();
                p[axis] = if side == 0 { lo[axis] } else { hi[axis] };
                let (s, t) = (i as f64 / (n - 1) as f64, j as f64 / (n - 1) as f64);
                p[ua] = lo[ua] + (hi[ua] - lo[ua]) * s;
                p[va] = lo[va] + (hi[va] - lo[va]) * t;
                (frame.apply(p), paint.at(s, t))
            });
        }
    }

    /// A tube of radius `r` along the polyline `centres`, each ring
    /// perpendicular to the local direction (approximately).
    fn tube(&mut self, centres: &[Point3<f64>], r: f64, segments: usize, paint: &Paint) {
        let m = centres.len();
        self.grid(m, segments, true, |i, j| {
            let a = centres[i.saturating_sub(1)];
            let b = centres[(i + 1).min(m - 1)];
            let dir = (b - a).try_normalize(1e-12).unwrap_or_else(Vector3::y);
            let side = dir
                .cross(&Vector3::z())
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::x);
            let up = side.cross(&dir);
            let th = std::f64::consts::TAU * j as f64 / segments as f64;
            let p = centres[i] + (side * th.cos() + up * th.sin()) * r;
            (p, paint.at(i as f64 / m as f64, th / std::f64::consts::TAU))
        });
    }

    fn finish(self) -> Result<Mesh, SynthError> {
        let mut m = Mesh::new(self.positions, self.triangles)?;
        m.colors = Some(self.colors);
        m.validate()?;
        Ok(m)
    }
}

/// A rigid placement for builder parts.
struct Frame {
    rotation: Rotation3<f64>,
    offset: Vector3<f64>,
}

impl Frame {
    fn identity() -> Self {
        Self {
            rotation: Rotation3::identity(),
            offset: Vector3::zeros(),
        }
    }
    fn apply(&self, p: Vector3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * p + self.offset)
    }
}

fn closed_profile(r: impl Fn(f64) -> f64, height: f64, rings: usize) -> Vec<(f64, f64)> {
    let mut p = vec![(0.0, 0.0)];
    p.extend((0..=rings).map(|i| {
        let t = i as f64 / rings as f64;
        (r(t), t * height)
    }));
    p.push((0.0, height));
    p
}

/// An open vessel (bowl, mug): outside up, over the rim, inside down.
fn vessel_profile(r: impl Fn(f64) -> f64, height: f64, wall: f64, rings: usize) -> Vec<(f64, f64)> {
    let mut p = vec![(0.0, 0.0)];
    p.extend((0..=rings).map(|i| {
        let t = i as f64 / rings as f64;
        (r(t), t * height)
    }));
    p.extend((0..=rings).rev().map(|i| {
        let t = i as f64 / rings as f64;
        ((r(t) - wall).max(0.0), (t * height).max(wall))
    }));
    p.push((0.0, wall));
    p
}

fn smoothstep(a: f64, b: f64, t: f64) -> f64 {
    let x = ((t - a) / (b - a)).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A random instance of `category`: metric size drawn around the
/// category's typical size, shape parameters drawn per instance, painted
/// with `paint`. The mesh is centred on its bounding box.
///
/// # Errors
/// [`SynthError::Unsupported`] for [`Category::Other`].
pub fn instance(
    category: &Category,
    rng: &mut impl Rng,
    paint: &Paint,
) -> Result<Mesh, SynthError> {
    Ok(instance_parts(category, rng, paint)?.0)
}

/// [`instance`], and the range of the triangles of a mug's handle.
pub(crate) fn instance_parts(
    category: &Category,
    rng: &mut impl Rng,
    paint: &Paint,
) -> Result<(Mesh, Option<std::ops::Range<u32>>), SynthError> {
    let mut b = Builder::default();
    let mut handle = None;
    let seg = 40;
    match category {
        Category::Bottle => {
            let h = rng.random_range(0.16..0.28);
            let r = h * rng.random_range(0.15..0.24);
            let neck = r * rng.random_range(0.25..0.45);
            let shoulder = rng.random_range(0.5..0.75);
            let neck_start = shoulder + rng.random_range(0.1..0.2);
            let prof = closed_profile(
                |t| {
                    let s = smoothstep(shoulder, neck_start.min(0.95), t);
                    let base = if t < 0.04 { r * (0.9 + 2.5 * t) } else { r };
                    base * (1.0 - s) + neck * s
                },
                h,
                24,
            );
            b.lathe(&prof, seg, paint, h);
        }
        Category::Can => {
            let h = rng.random_range(0.09..0.17);
            let r = rng.random_range(0.028..0.045);
            let prof = closed_profile(
                |t| {
                    if !(0.03..=0.97).contains(&t) {
                        r * 0.93
                    } else {
                        r
                    }
                },
                h,
                16,
            );
            b.lathe(&prof, seg, paint, h);
        }
        Category::Bowl => {
            let rr = rng.random_range(0.06..0.11);
            let h = rr * rng.random_range(0.45..0.8);
            let foot = rr * rng.random_range(0.35..0.55);
            let bulge = rng.random_range(0.3..0.8);
            let prof = vessel_profile(|t| foot + (rr - foot) * t.powf(bulge), h, 0.006, 14);
            b.lathe(&prof, seg, paint, h);
        }
        Category::Mug => {
            let h = rng.random_range(0.08..0.12);
            let r = h * rng.random_range(0.35..0.5);
            let taper = rng.random_range(0.85..1.05);
            let prof = vessel_profile(|t| r * (taper + (1.0 - taper) * t), h, 0.005, 12);
            b.lathe(&prof, seg, paint, h);
            // Handle: a half ring on +x.
            let hr = h * rng.random_range(0.25..0.38);
            let thick = h * rng.random_range(0.05..0.08);
            let cy = h * rng.random_range(0.45..0.55);
            let pts: Vec<Point3<f64>> = (0..=16)
                .map(|i| {
                    let a =
                        -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * f64::from(i) / 16.0;
                    Point3::new(r * 0.9 + hr * 0.9 * a.cos(), cy + hr * a.sin(), 0.0)
                })
                .collect();
            let first = b.triangles.len() as u32;
            b.tube(&pts, thick, 10, paint);
            handle = Some(first..b.triangles.len() as u32);
        }
        Category::Laptop => {
            let w = rng.random_range(0.26..0.36); // along z (hinge)
            let d = w * rng.random_range(0.65..0.78); // along x
            let t = rng.random_range(0.012..0.022);
            let open = rng.random_range(95f64..135.0).to_radians();
            // The inner faces look like a laptop's: a keyboard on the
            // base's top face, a dark display on the screen's front face;
            // the outside is the paint. No extra draws from `rng`.
            let keyboard = Paint {
                base: [0.2, 0.2, 0.22],
                accent: paint.base.map(|c| c * 0.6),
                pattern: crate::Pattern::Checker(3, 3),
            };
            let display = Paint::plain([0.16, 0.18, 0.24]);
            b.cuboid_faces(
                Vector3::new(-d / 2.0, 0.0, -w / 2.0),
                Vector3::new(d / 2.0, t, w / 2.0),
                &Frame::identity(),
                |axis, side| {
                    if (axis, side) == (1, 1) {
                        &keyboard
                    } else {
                        paint
                    }
                },
            );
            // Screen: hinged at x = -d/2, rotated up from the base by
            // `open` about z, so that it rises at -x (its local x axis turns
            // from along the base to (cos open, sin open)); its local y = 0
            // face is the display, facing the keyboard.
            let frame = Frame {
                rotation: Rotation3::from_axis_angle(&Vector3::z_axis(), open),
                offset: Vector3::new(-d / 2.0, t, 0.0),
            };
            let outside = paint.darker();
            b.cuboid_faces(
                Vector3::new(0.0, 0.0, -w / 2.0),
                Vector3::new(d, t * 0.6, w / 2.0),
                &frame,
                |axis, side| {
                    if (axis, side) == (1, 0) {
                        &display
                    } else {
                        &outside
                    }
                },
            );
        }
        Category::Camera => {
            let w = rng.random_range(0.1..0.15);
            let h = w * rng.random_range(0.6..0.8);
            let dp = w * rng.random_range(0.45..0.7);
            b.cuboid(
                Vector3::new(-w / 2.0, 0.0, -dp / 2.0),
                Vector3::new(w / 2.0, h, dp / 2.0),
                &Frame::identity(),
                paint,
            );
            // Lens: a cylinder along +z, slightly off centre.
            let lr = h * rng.random_range(0.28..0.4);
            let ll = w * rng.random_range(0.3..0.7);
            let lx = w * rng.random_range(-0.1..0.1);
            let dark = paint.darker();
            b.grid(8, seg, true, |i, j| {
                let th = std::f64::consts::TAU * j as f64 / seg as f64;
                let (rad, z) = match i {
                    0 => (0.0, dp / 2.0),
                    7 => (0.0, dp / 2.0 + ll),
                    k => (
                        lr * if k == 6 { 0.8 } else { 1.0 },
                        dp / 2.0 + ll * (k - 1) as f64 / 5.0,
                    ),
                };
                let p = Point3::new(lx + rad * th.cos(), h * 0.5 + rad * th.sin(), z);
                (p, dark.at(th / std::f64::consts::TAU, i as f64 / 7.0))
            });
            // Grip on the right, a viewfinder bump on top.
            let gw = w * rng.random_range(0.15..0.25);
            b.cuboid(
                Vector3::new(w / 2.0 - gw, 0.0, dp / 2.0),
                Vector3::new(w / 2.0, h * 0.9, dp / 2.0 + dp * 0.35),
                &Frame::identity(),
                &dark,
            );
            b.cuboid(
                Vector3::new(-w * 0.15, h, -dp * 0.3),
                Vector3::new(w * 0.15, h * 1.18, dp * 0.3),
                &Frame::identity(),
                paint,
            );
        }
        Category::Other(name) => return Err(SynthError::Unsupported(name.clone())),
    }
    let mesh = b.finish()?;
    let c = mesh
        .aabb()
        .map(|a| a.center().coords)
        .unwrap_or_else(Vector3::zeros);
    Ok((
        mesh.transformed(&universal6d_core::Sim3::rigid(Rotation3::identity(), -c)),
        handle,
    ))
}

/// A flat table top of `side x side` metres centred at the origin in the
/// `y = 0` plane, `tiles x tiles` tiles with their own vertices (crisp
/// tile edges).
///
/// # Errors
/// Never for valid sizes; mesh validation errors otherwise.
pub fn table(side: f64, tiles: usize, paint: &Paint) -> Result<Mesh, SynthError> {
    let mut b = Builder::default();
    let step = side / tiles as f64;
    for i in 0..tiles {
        for j in 0..tiles {
            let c = paint.tile(i, j);
            let (x0, z0) = (-side / 2.0 + i as f64 * step, -side / 2.0 + j as f64 * step);
            b.grid(2, 2, false, |a, bb| {
                (
                    Point3::new(x0 + a as f64 * step, 0.0, z0 + bb as f64 * step),
                    c,
                )
            });
        }
    }
    b.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_category_builds_a_valid_centred_mesh_with_variation() {
        let paint = Paint::plain([0.5; 3]);
        for c in Category::nocs() {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let a = instance(&c, &mut rng, &paint).unwrap();
            let b = instance(&c, &mut rng, &paint).unwrap();
            a.validate().unwrap();
            let centre = a.aabb().unwrap().center();
            assert!(centre.coords.norm() < 1e-6, "{c}: {centre}");
            let (ea, eb) = (a.extents(), b.extents());
            assert!(
                (ea - eb).norm() > 1e-3,
                "{c}: two instances with the same size"
            );
            // Plausible metric sizes: between 3 cm and 45 cm per axis.
            assert!(ea.iter().all(|e| (0.03..0.45).contains(e)), "{c}: {ea}");
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        // The mug's handle widens it along x and sits on +x: after centring
        // on the box, the body's axis (vertex 0, the bottom centre) is at -x.
        let mug = instance(&Category::Mug, &mut rng, &paint).unwrap();
        assert!(
            mug.extents().x > mug.extents().z + 0.01,
            "{}",
            mug.extents()
        );
        assert!(mug.positions[0].x < -0.005, "{}", mug.positions[0]);
        assert!(instance(&Category::Other("x".into()), &mut rng, &paint).is_err());
    }

    /// The laptop follows the NOCS / Wild6D template convention: the base
    /// lies at the bottom of the box, the screen rises from the hinge at
    /// `-x`, and the inner faces (keyboard, display) differ from the
    /// outside. (It used to fold the screen below the base, a tent.)
    #[test]
    fn laptop_screen_rises_at_minus_x_above_its_base() {
        let paint = Paint::plain([0.5, 0.3, 0.2]);
        for seed in 0..20 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let m = instance(&Category::Laptop, &mut rng, &paint).unwrap();
            let e = m.extents();
            let (lo, hi) = (-e / 2.0, e / 2.0);
            // The top fifth of the box is the screen's far edge, behind
            // the hinge; the bottom fifth is the base, spanning x.
            let top: Vec<_> = m
                .positions
                .iter()
                .filter(|p| f64::from(p.y) > hi.y - 0.2 * e.y)
                .collect();
            assert!(!top.is_empty(), "seed {seed}");
            for p in &top {
                assert!(f64::from(p.x) < lo.x + 0.35 * e.x, "seed {seed}: {p}");
            }
            let bottom_x = m
                .positions
                .iter()
                .filter(|p| f64::from(p.y) < lo.y + 0.01)
                .map(|p| f64::from(p.x))
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(bottom_x > hi.x - 1e-4, "seed {seed}: {bottom_x}");
            // Taller than the base's thickness: the screen stands up.
            assert!(e.y > 0.15, "seed {seed}: {e}");
            // Inner faces are painted apart from the outside.
            let distinct: std::collections::BTreeSet<[u32; 3]> = m
                .colors
                .as_ref()
                .unwrap()
                .iter()
                .map(|c| c.map(f32::to_bits))
                .collect();
            assert!(distinct.len() >= 4, "seed {seed}: {distinct:?}");
        }
    }

    #[test]
    fn table_is_flat_and_tiled() {
        let t = table(1.0, 4, &Paint::plain([0.3; 3])).unwrap();
        assert_eq!(t.vertex_count(), 64);
        assert_eq!(t.triangle_count(), 32);
        assert!(t.positions.iter().all(|p| p.y == 0.0));
    }
}
