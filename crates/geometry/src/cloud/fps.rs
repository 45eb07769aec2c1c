//! Farthest point sampling (FPS), exact and fast on scanner-sized input.
//!
//! Each step picks the point farthest from everything picked so far. A naive pass touches every
//! point per step (N·k work, memory-bound at 10⁶ points). Here the points live in the leaves of a
//! k-d tree whose nodes carry a bounding box and the largest "distance to the selection" below
//! them; a new sample only visits nodes whose box is closer to it than that largest distance, as
//! in bucket-based FPS (QuickFPS). The result is the same sequence as exhaustive FPS, up to how
//! exact ties are broken.

use super::{CloudError, Point, dist_sq};

/// Points per k-d tree leaf: small enough to prune well, large enough to vectorise the update.
const LEAF_SIZE: usize = 128;

/// Indices of `n` points chosen by farthest point sampling, starting from `start`.
///
/// Deterministic: the same input, `n` and `start` always give the same indices. When `n`
/// exceeds the number of distinct positions (`n > points.len()`, or a cloud with duplicates)
/// the selection repeats itself in order, as PF-Net's data loaders expect a fixed count.
/// `start` is taken modulo the cloud size.
pub fn farthest_point_sample(
    points: &[Point],
    n: usize,
    start: usize,
) -> Result<Vec<usize>, CloudError> {
    if n == 0 {
        return Ok(Vec::new());
    }
    if points.is_empty() {
        return Err(CloudError::Empty);
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(CloudError::NonFinite { index });
    }
    let mut tree = SampleTree::build(points);
    let mut selected = Vec::with_capacity(n);
    let mut next = start % points.len();
    while selected.len() < n.min(points.len()) {
        selected.push(next);
        match tree.add_sample(points[next]) {
            Some(i) => next = i,
            None => break,
        }
    }
    let distinct = selected.len();
    for k in distinct..n {
        selected.push(selected[k % distinct]);
    }
    Ok(selected)
}

/// A k-d tree over the cloud, points stored leaf by leaf (structure of arrays).
struct SampleTree {
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    /// Squared distance of each stored point to the nearest selected sample.
    min_dist: Vec<f32>,
    /// Original index of each stored point.
    original: Vec<usize>,
    nodes: Vec<Node>,
}

struct Node {
    lo: Point,
    hi: Point,
    /// Largest `min_dist` in this subtree.
    max_dist: f32,
    /// Stored position of the point attaining `max_dist`.
    argmax: usize,
    kind: NodeKind,
}

enum NodeKind {
    Leaf { start: usize, end: usize },
    Split { left: usize, right: usize },
}

impl SampleTree {
    fn build(points: &[Point]) -> Self {
        // Partitioning (position, index) pairs in place keeps the build cache-friendly.
        let mut items: Vec<(Point, usize)> = points.iter().copied().zip(0..).collect();
        let mut nodes = Vec::with_capacity(2 * points.len() / LEAF_SIZE + 1);
        Self::build_node(&mut items, 0, &mut nodes);
        let pick = |k: usize| items.iter().map(|(p, _)| p[k]).collect();
        SampleTree {
            xs: pick(0),
            ys: pick(1),
            zs: pick(2),
            min_dist: vec![f32::INFINITY; points.len()],
            original: items.iter().map(|&(_, i)| i).collect(),
            nodes,
        }
    }

    /// Builds the subtree over `items` (stored from `offset`) and returns its node index.
    fn build_node(items: &mut [(Point, usize)], offset: usize, nodes: &mut Vec<Node>) -> usize {
        let (lo, hi) = bounds(items);
        let id = nodes.len();
        nodes.push(Node {
            lo,
            hi,
            max_dist: f32::INFINITY,
            argmax: offset,
            kind: NodeKind::Leaf {
                start: offset,
                end: offset + items.len(),
            },
        });
        if items.len() > LEAF_SIZE {
            let axis = (0..3)
                .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
                .unwrap_or(0);
            let split = 0.5 * (lo[axis] + hi[axis]);
            let mid = partition(items, |p| p[axis] < split);
            if mid == 0 || mid == items.len() {
                return id; // every point shares the same position: one leaf
            }
            let (l, r) = items.split_at_mut(mid);
            let left = Self::build_node(l, offset, nodes);
            let right = Self::build_node(r, offset + mid, nodes);
            nodes[id].kind = NodeKind::Split { left, right };
        }
        id
    }

    /// Records a new sample and returns the original index of the next farthest point, or
    /// `None` when every point coincides with a selected one.
    fn add_sample(&mut self, s: Point) -> Option<usize> {
        self.update(0, s);
        let root = &self.nodes[0];
        (root.max_dist > 0.0).then(|| self.original[root.argmax])
    }

    fn update(&mut self, id: usize, s: Point) {
        let node = &self.nodes[id];
        if box_dist_sq(&s, &node.lo, &node.hi) >= node.max_dist {
            return;
        }
        let (max_dist, argmax) = match node.kind {
            NodeKind::Leaf { start, end } => self.update_leaf(start, end, s),
            NodeKind::Split { left, right } => {
                self.update(left, s);
                self.update(right, s);
                let (l, r) = (&self.nodes[left], &self.nodes[right]);
                if r.max_dist > l.max_dist {
                    (r.max_dist, r.argmax)
                } else {
                    (l.max_dist, l.argmax)
                }
            }
        };
        let node = &mut self.nodes[id];
        node.max_dist = max_dist;
        node.argmax = argmax;
    }

    fn update_leaf(&mut self, start: usize, end: usize, s: Point) -> (f32, usize) {
        let xs = &self.xs[start..end];
        let ys = &self.ys[start..end];
        let zs = &self.zs[start..end];
        let md = &mut self.min_dist[start..end];
        for i in 0..md.len() {
            let (dx, dy, dz) = (xs[i] - s[0], ys[i] - s[1], zs[i] - s[2]);
            md[i] = md[i].min(dx * dx + dy * dy + dz * dz);
        }
        let (mut best, mut at) = (md[0], 0);
        for (i, &d) in md.iter().enumerate().skip(1) {
            if d > best {
                best = d;
                at = i;
            }
        }
        (best, start + at)
    }
}

/// Moves the items whose position satisfies `left` to the front; returns how many there are.
fn partition(items: &mut [(Point, usize)], left: impl Fn(&Point) -> bool) -> usize {
    let mut next = 0;
    for i in 0..items.len() {
        // Branch-free: always swap, advance only for a left item (splits are unpredictable).
        let goes_left = left(&items[i].0);
        items.swap(i, next);
        next += usize::from(goes_left);
    }
    next
}

fn bounds(items: &[(Point, usize)]) -> (Point, Point) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for (p, _) in items {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Squared distance from `p` to the axis-aligned box `[lo, hi]` (0 inside).
fn box_dist_sq(p: &Point, lo: &Point, hi: &Point) -> f32 {
    let nearest = [0, 1, 2].map(|k| p[k].clamp(lo[k], hi[k]));
    dist_sq(p, &nearest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Textbook O(N·k) FPS, the oracle for the tree version.
    fn exhaustive(points: &[Point], n: usize, start: usize) -> Vec<usize> {
        let mut min_dist = vec![f32::INFINITY; points.len()];
        let mut out = vec![start];
        while out.len() < n {
            let last = points[*out.last().unwrap()];
            let mut best = (f32::NEG_INFINITY, 0);
            for (i, p) in points.iter().enumerate() {
                min_dist[i] = min_dist[i].min(dist_sq(p, &last));
                if min_dist[i] > best.0 {
                    best = (min_dist[i], i);
                }
            }
            out.push(best.1);
        }
        out
    }

    fn random_cloud(n: usize, seed: u64) -> Vec<Point> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                [
                    rng.random(),
                    rng.random::<f32>() * 2.0,
                    rng.random::<f32>() * 0.5,
                ]
            })
            .collect()
    }

    #[test]
    fn matches_exhaustive_fps() {
        for (n, k, seed) in [(100, 100, 1), (5000, 300, 2), (20_000, 512, 3)] {
            let pts = random_cloud(n, seed);
            let ours = farthest_point_sample(&pts, k, 7).unwrap();
            let oracle = exhaustive(&pts, k, 7);
            assert_eq!(ours, oracle, "n={n} k={k}");
        }
    }

    #[test]
    fn selection_is_distinct_then_repeats_in_order() {
        let pts = random_cloud(50, 4);
        let idx = farthest_point_sample(&pts, 120, 0).unwrap();
        assert_eq!(idx.len(), 120);
        let mut first: Vec<usize> = idx[..50].to_vec();
        first.sort_unstable();
        first.dedup();
        assert_eq!(first.len(), 50, "first pass visits every point once");
        assert_eq!(&idx[50..100], &idx[..50]);
        assert_eq!(idx[0], 0);
    }

    #[test]
    fn duplicates_are_not_picked_before_new_positions() {
        let mut pts = vec![[0.0, 0.0, 0.0]; 10];
        pts.push([1.0, 0.0, 0.0]);
        let idx = farthest_point_sample(&pts, 4, 0).unwrap();
        assert_eq!(idx, vec![0, 10, 0, 10]);
    }

    #[test]
    fn spreads_points_out() {
        // Two clusters far apart: the first two samples land in different clusters.
        let mut pts = random_cloud(1000, 5);
        pts.extend(
            random_cloud(1000, 6)
                .iter()
                .map(|p| [p[0] + 100.0, p[1], p[2]]),
        );
        let idx = farthest_point_sample(&pts, 2, 0).unwrap();
        assert!(idx[1] >= 1000);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert_eq!(farthest_point_sample(&[], 3, 0), Err(CloudError::Empty));
        assert_eq!(
            farthest_point_sample(&[[0.0, f32::INFINITY, 0.0]], 1, 0),
            Err(CloudError::NonFinite { index: 0 })
        );
        assert!(farthest_point_sample(&[], 0, 0).unwrap().is_empty());
    }
}
