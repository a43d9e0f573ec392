//! Drawing posed 3D boxes over a frame (the paper's Fig. 5 style).

use nalgebra::{Point3, Vector3};
use universal6d_core::{Intrinsics, RgbImage, Sim3};

/// Ground truth colour.
pub const RED: [u8; 3] = [230, 30, 30];
/// Estimate colour.
pub const GREEN: [u8; 3] = [30, 220, 60];

/// The 12 edges of the box of `extents` posed by `pose`, projected; an
/// edge with an end behind the camera is skipped.
fn box_edges(pose: &Sim3, extents: &Vector3<f64>, k: &Intrinsics) -> Vec<((f64, f64), (f64, f64))> {
    let h = extents / 2.0;
    let corner = |i: usize| {
        let s = |b: usize| if i & b != 0 { 1.0 } else { -1.0 };
        pose.apply(&Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z))
    };
    let mut edges = Vec::with_capacity(12);
    for i in 0..8usize {
        for b in [1usize, 2, 4] {
            if i & b == 0
                && let (Some(a), Some(c)) = (k.project(&corner(i)), k.project(&corner(i | b)))
            {
                edges.push((a, c));
            }
        }
    }
    edges
}

fn plot(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0
        && y >= 0
        && let Some(p) = img.get_mut(x as u32, y as u32)
    {
        *p = c;
    }
}

/// Draws a line of width 2 (clipped to the image; very long lines are cut
/// at 4,000 steps).
fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
    let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).clamp(1, 4000);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        let (xi, yi) = (x.floor() as i64, y.floor() as i64);
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            plot(img, xi + dx, yi + dy, c);
        }
    }
}

/// Draws the box of `extents` at `pose` in colour `c` onto `img`, whose
/// camera is `k`; also marks the box's up (`y`) axis from its centre.
pub fn draw_box(
    img: &mut RgbImage,
    pose: &Sim3,
    extents: &Vector3<f64>,
    k: &Intrinsics,
    c: [u8; 3],
) {
    for (a, b) in box_edges(pose, extents, k) {
        line(img, a, b, c);
    }
    let centre = pose.apply(&Point3::origin());
    let top = pose.apply(&Point3::new(0.0, extents.y / 2.0, 0.0));
    if let (Some(a), Some(b)) = (k.project(&centre), k.project(&top)) {
        line(img, a, b, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn a_box_in_front_of_the_camera_has_twelve_edges_on_screen() {
        let k = Intrinsics::new(100.0, 100.0, 32.0, 32.0, 64, 64).unwrap();
        let pose = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 2.0), 1.0).unwrap();
        let e = Vector3::new(0.4, 0.4, 0.4);
        assert_eq!(box_edges(&pose, &e, &k).len(), 12);
        let mut img = RgbImage::filled(64, 64, [0; 3]);
        draw_box(&mut img, &pose, &e, &k, GREEN);
        // The front face's top edge: z = 1.8, y = -0.2 -> v = 32 - 100 * 0.2 / 1.8 = 20.9.
        assert_eq!(img.get(32, 20), Some(&GREEN));
        assert_eq!(img.get(5, 5), Some(&[0; 3]));
        // Behind the camera: nothing drawn.
        let behind = Sim3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, -2.0), 1.0).unwrap();
        assert!(box_edges(&behind, &e, &k).is_empty());
    }
}
