//! An exact nearest-neighbour index over 3D points: a static k-d tree.
//!
//! Every query has one answer whatever the tree's shape: points are ordered
//! by squared distance `dx² + dy² + dz²` (with `d = point − query`, the
//! arithmetic of `norm_squared`), ties by their index in the input. So
//! [`KdTree::nearest_one`] returns what a sequential scan keeping the first
//! minimum returns, bit for bit, and the refinement's Chamfer term and the
//! ICP fits do not change when they stop scanning every point.

use nalgebra::Point3;

/// Points per leaf.
const LEAF: usize = 8;

/// A node: a leaf holds `points[start..end]`; an inner node splits them at
/// `mid` on `axis` (the left part's coordinates are at most `split`, the
/// right part's at least).
#[derive(Debug, Clone)]
enum Node {
    Leaf {
        start: usize,
        end: usize,
    },
    Inner {
        axis: usize,
        split: f64,
        left: usize,
        right: usize,
    },
}

/// A static k-d tree over 3D points (built once, queried many times).
#[derive(Debug, Clone)]
pub struct KdTree {
    /// Coordinates and input index, in tree order.
    points: Vec<([f64; 3], usize)>,
    nodes: Vec<Node>,
}

/// Squared distance with the arithmetic of `(p - q).norm_squared()`.
#[inline]
fn dist2(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
    dx * dx + dy * dy + dz * dz
}

/// `(d, i)` before `(e, j)`: nearer, or as near with the lower index.
#[inline]
fn before(d: f64, i: usize, e: f64, j: usize) -> bool {
    d < e || (d == e && i < j)
}

impl KdTree {
    /// Indexes `points` (their positions in the slice are the returned ids).
    /// Points with a non-finite coordinate are left out: no query returns
    /// them.
    pub fn new(points: &[Point3<f64>]) -> Self {
        let mut pts: Vec<([f64; 3], usize)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.coords.iter().all(|c| c.is_finite()))
            .map(|(i, p)| ([p.x, p.y, p.z], i))
            .collect();
        let mut nodes = Vec::with_capacity(2 * pts.len() / LEAF + 1);
        if !pts.is_empty() {
            let n = pts.len();
            build(&mut pts, 0, n, &mut nodes);
        }
        Self { points: pts, nodes }
    }

    /// Number of indexed (finite) points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no point is indexed.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest point to `q` and its squared distance (ties to the lower
    /// id); `None` when the tree is empty or `q` is not finite.
    pub fn nearest_one(&self, q: &Point3<f64>) -> Option<(usize, f64)> {
        let q = [q.x, q.y, q.z];
        if self.nodes.is_empty() || !q.iter().all(|c| c.is_finite()) {
            return None;
        }
        let mut best = (usize::MAX, f64::INFINITY);
        self.search_one(0, &q, &mut best);
        Some(best)
    }

    fn search_one(&self, node: usize, q: &[f64; 3], best: &mut (usize, f64)) {
        self.descend(
            node,
            q,
            best,
            &|best: &(usize, f64)| best.1,
            &|best, pts| {
                for (p, i) in pts {
                    let d = dist2(p, q);
                    if before(d, *i, best.1, best.0) {
                        *best = (*i, d);
                    }
                }
            },
        );
    }

    /// Depth-first search from `node`, the side of each split that holds
    /// `q` first: `leaf` visits a leaf's points and updates `state`; the
    /// far side is visited unless `bound(state)` (the squared distance a
    /// point must not exceed to count) is below the squared distance to the
    /// split plane. Every point beyond the plane is at least that far; an
    /// equally near one may still have a lower id, so ties are visited.
    fn descend<S>(
        &self,
        node: usize,
        q: &[f64; 3],
        state: &mut S,
        bound: &impl Fn(&S) -> f64,
        leaf: &impl Fn(&mut S, &[([f64; 3], usize)]),
    ) {
        match self.nodes[node] {
            Node::Leaf { start, end } => leaf(state, &self.points[start..end]),
            Node::Inner {
                axis,
                split,
                left,
                right,
            } => {
                let delta = q[axis] - split;
                let (near, far) = if delta <= 0.0 {
                    (left, right)
                } else {
                    (right, left)
                };
                self.descend(near, q, state, bound, leaf);
                if delta * delta <= bound(state) {
                    self.descend(far, q, state, bound, leaf);
                }
            }
        }
    }

    /// The `k` nearest points to `q`, nearest first (ties by id); fewer
    /// when the tree has fewer points, none for a non-finite `q`.
    pub fn nearest(&self, q: &Point3<f64>, k: usize) -> Vec<usize> {
        let q = [q.x, q.y, q.z];
        if k == 0 || self.nodes.is_empty() || !q.iter().all(|c| c.is_finite()) {
            return Vec::new();
        }
        let mut best: Vec<(f64, usize)> = Vec::with_capacity(k + 1);
        self.search_k(0, &q, k, &mut best);
        best.into_iter().map(|(_, i)| i).collect()
    }

    fn search_k(&self, node: usize, q: &[f64; 3], k: usize, best: &mut Vec<(f64, usize)>) {
        let bound = |best: &Vec<(f64, usize)>| {
            if best.len() < k {
                f64::INFINITY
            } else {
                best.last().map_or(f64::INFINITY, |w| w.0)
            }
        };
        self.descend(node, q, best, &bound, &|best, pts| {
            for (p, i) in pts {
                let d = dist2(p, q);
                let full = best.len() == k;
                if full && !best.last().is_some_and(|w| before(d, *i, w.0, w.1)) {
                    continue;
                }
                let at = best.partition_point(|e| before(e.0, e.1, d, *i));
                best.insert(at, (d, *i));
                best.truncate(k);
            }
        });
    }

    /// The points within `radius` of `q` (squared distance at most
    /// `radius²`), ids ascending.
    pub fn within(&self, q: &Point3<f64>, radius: f64) -> Vec<usize> {
        let q = [q.x, q.y, q.z];
        let mut out = Vec::new();
        if !self.nodes.is_empty() && q.iter().all(|c| c.is_finite()) {
            self.search_within(0, &q, radius * radius, &mut out);
        }
        out.sort_unstable();
        out
    }

    fn search_within(&self, node: usize, q: &[f64; 3], r2: f64, out: &mut Vec<usize>) {
        // Beyond a split farther than the radius, no point is in the ball.
        self.descend(node, q, out, &|_: &Vec<usize>| r2, &|out, pts| {
            out.extend(
                pts.iter()
                    .filter(|(p, _)| dist2(p, q) <= r2)
                    .map(|(_, i)| *i),
            );
        });
    }
}

/// Builds the subtree of `pts[start..end]` (non-empty) and returns its node.
fn build(pts: &mut [([f64; 3], usize)], start: usize, end: usize, nodes: &mut Vec<Node>) -> usize {
    let at = nodes.len();
    if end - start <= LEAF {
        nodes.push(Node::Leaf { start, end });
        return at;
    }
    let part = &mut pts[start..end];
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (p, _) in part.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let axis = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])).then(b.cmp(&a)))
        .unwrap_or(0);
    if hi[axis] - lo[axis] <= 0.0 {
        // All points coincide: one leaf, however many.
        nodes.push(Node::Leaf { start, end });
        return at;
    }
    let half = part.len() / 2;
    part.select_nth_unstable_by(half, |a, b| {
        a.0[axis].total_cmp(&b.0[axis]).then(a.1.cmp(&b.1))
    });
    let split = part[half].0[axis];
    let mid = start + half;
    nodes.push(Node::Leaf { start, end }); // placeholder
    let left = build(pts, start, mid, nodes);
    let right = build(pts, mid, end, nodes);
    nodes[at] = Node::Inner {
        axis,
        split,
        left,
        right,
    };
    at
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The sequential scan keeping the first minimum.
    fn scan(points: &[Point3<f64>], q: &Point3<f64>) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (i, p) in points.iter().enumerate() {
            if !p.coords.iter().all(|c| c.is_finite()) {
                continue;
            }
            let d = (p - q).norm_squared();
            if best.is_none_or(|b| d < b.1) {
                best = Some((i, d));
            }
        }
        best
    }

    fn sorted_by_distance(points: &[Point3<f64>], q: &Point3<f64>) -> Vec<(f64, usize)> {
        let mut all: Vec<(f64, usize)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.coords.iter().all(|c| c.is_finite()))
            .map(|(i, p)| ((p - q).norm_squared(), i))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all
    }

    /// Points on a coarse lattice, so that ties and coincident points occur.
    fn lattice() -> impl Strategy<Value = Vec<Point3<f64>>> {
        prop::collection::vec((-4i32..4, -4i32..4, -2i32..2), 0..120).prop_map(|v| {
            v.into_iter()
                .map(|(x, y, z)| Point3::new(f64::from(x) * 0.5, f64::from(y) * 0.25, f64::from(z)))
                .collect()
        })
    }

    fn query() -> impl Strategy<Value = Point3<f64>> {
        (-10i32..10, -10i32..10, -6i32..6).prop_map(|(x, y, z)| {
            Point3::new(f64::from(x) * 0.25, f64::from(y) * 0.25, f64::from(z) * 0.5)
        })
    }

    proptest! {
        #[test]
        fn nearest_one_is_the_first_minimum_of_a_scan(pts in lattice(), q in query()) {
            let t = KdTree::new(&pts);
            prop_assert_eq!(t.nearest_one(&q), scan(&pts, &q));
        }

        #[test]
        fn nearest_k_is_the_sorted_prefix(pts in lattice(), q in query(), k in 0usize..20) {
            let t = KdTree::new(&pts);
            let want: Vec<usize> = sorted_by_distance(&pts, &q).into_iter().take(k).map(|e| e.1).collect();
            prop_assert_eq!(t.nearest(&q, k), want);
        }

        #[test]
        fn within_is_every_point_in_the_ball(pts in lattice(), q in query(), r in 0.0f64..2.0) {
            let t = KdTree::new(&pts);
            let mut want: Vec<usize> = sorted_by_distance(&pts, &q)
                .into_iter()
                .filter(|e| e.0 <= r * r)
                .map(|e| e.1)
                .collect();
            want.sort_unstable();
            prop_assert_eq!(t.within(&q, r), want);
        }

        #[test]
        fn random_points_agree_with_a_scan(
            pts in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 1..300),
            q in (-1.5f64..1.5, -1.5f64..1.5, -1.5f64..1.5),
        ) {
            let pts: Vec<Point3<f64>> = pts.into_iter().map(|(x, y, z)| Point3::new(x, y, z)).collect();
            let q = Point3::new(q.0, q.1, q.2);
            prop_assert_eq!(KdTree::new(&pts).nearest_one(&q), scan(&pts, &q));
        }
    }

    #[test]
    fn ties_go_to_the_lower_index_and_non_finite_points_are_left_out() {
        let pts = [
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(f64::NAN, 0.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 0.0, f64::INFINITY),
        ];
        let t = KdTree::new(&pts);
        assert_eq!(t.len(), 3);
        assert_eq!(t.nearest_one(&Point3::origin()), Some((0, 1.0)));
        assert_eq!(t.nearest(&Point3::new(0.5, 0.0, 0.0), 3), vec![0, 3, 2]);
        assert_eq!(t.within(&Point3::origin(), 1.0), vec![0, 2, 3]);
        assert_eq!(t.nearest_one(&Point3::new(f64::NAN, 0.0, 0.0)), None);
        assert!(KdTree::new(&[]).nearest_one(&Point3::origin()).is_none());
    }

    #[test]
    fn a_tie_across_a_split_goes_to_the_lower_index_on_the_far_side() {
        // x = 0..15 with ids in reverse: the query at x = 7.5 is as near to
        // x = 7 (id 8, on its side of the root's split at x = 8) as to
        // x = 8 (id 7, beyond it).
        let pts: Vec<Point3<f64>> = (0..16)
            .map(|i| Point3::new(f64::from(15 - i), 0.0, 0.0))
            .collect();
        let t = KdTree::new(&pts);
        let q = Point3::new(7.5, 0.0, 0.0);
        assert_eq!(t.nearest_one(&q), Some((7, 0.25)));
        assert_eq!(t.nearest(&q, 1), vec![7]);
        assert_eq!(t.nearest(&q, 3), vec![7, 8, 6]);
    }

    #[test]
    fn many_coincident_points_make_one_leaf() {
        let pts = vec![Point3::new(0.3, 0.3, 0.3); 50];
        let t = KdTree::new(&pts);
        assert_eq!(t.nearest_one(&Point3::origin()).map(|b| b.0), Some(0));
        assert_eq!(t.nearest(&Point3::origin(), 2), vec![0, 1]);
    }
}
