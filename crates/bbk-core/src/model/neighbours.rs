//! Exact k-nearest-neighbour queries over a fixed set of points: a k-d tree in a dimension known at run
//! time, with no allocation per query, that can leave out the points of one group (the steps of one
//! stored episode, for the leave-one-episode-out predictions of [`super::StepModel`]).
//!
//! Written here rather than taken from a crate: kiddo fixes the dimension at compile time, kdtree
//! allocates a vector per query, and neither can skip a group of points, which this model needs for
//! every evaluated policy before every ask.

/// The most neighbours a query may ask for (the buffer of [`Neighbours`] is this long).
pub(crate) const MAX_NEIGHBOURS: usize = 16;

/// The nearest points found by [`KdTree::nearest`], nearest first: their squared distances and
/// their sample indices.
#[derive(Debug, Clone)]
pub(crate) struct Neighbours {
    len: usize,
    squared_distance: [f64; MAX_NEIGHBOURS],
    sample: [u32; MAX_NEIGHBOURS],
}

impl Default for Neighbours {
    fn default() -> Self {
        Self {
            len: 0,
            squared_distance: [0.0; MAX_NEIGHBOURS],
            sample: [0; MAX_NEIGHBOURS],
        }
    }
}

impl Neighbours {
    /// Forgets what was found.
    pub(crate) fn clear(&mut self) {
        self.len = 0;
    }

    /// The sample indices found, nearest first.
    pub(crate) fn samples(&self) -> &[u32] {
        &self.sample[..self.len]
    }

    /// Their squared distances, ascending.
    #[cfg(test)]
    pub(crate) fn squared_distances(&self) -> &[f64] {
        &self.squared_distance[..self.len]
    }

    fn worst(&self) -> f64 {
        self.squared_distance[self.len - 1]
    }

    /// Keeps (d, sample) if it is among the `k` nearest so far; an equal distance keeps the earlier.
    fn offer(&mut self, k: usize, d: f64, sample: u32) {
        if self.len == k && d >= self.worst() {
            return;
        }
        let mut at = self.len.min(k - 1);
        if self.len < k {
            self.len += 1;
        }
        while at > 0 && self.squared_distance[at - 1] > d {
            self.squared_distance[at] = self.squared_distance[at - 1];
            self.sample[at] = self.sample[at - 1];
            at -= 1;
        }
        self.squared_distance[at] = d;
        self.sample[at] = sample;
    }
}

/// A k-d tree over points given row-major, each with a sample index (its row) and a group.
///
/// The tree is implicit: the node of a range of positions is its middle position, the median of the
/// range along the dimension in which the range spreads most, with the lower half before it.
#[derive(Debug, Clone)]
pub(crate) struct KdTree {
    dim: usize,
    /// The points in tree order, row-major.
    points: Vec<f64>,
    /// The sample index (row in the input) of each position.
    sample: Vec<u32>,
    /// The group of each position.
    group: Vec<u32>,
    /// The dimension the node at each position splits.
    split: Vec<usize>,
}

impl KdTree {
    /// The tree of `points` (row-major, `dim` columns, finite) with one group per row.
    pub(crate) fn new(dim: usize, points: &[f64], groups: &[u32]) -> Self {
        let n = groups.len();
        debug_assert_eq!(points.len(), n * dim);
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut split = vec![0; n];
        build(dim, points, &mut order, 0, &mut split);
        let mut ordered = Vec::with_capacity(n * dim);
        for &s in &order {
            let s = s as usize;
            ordered.extend_from_slice(&points[s * dim..(s + 1) * dim]);
        }
        Self {
            dim,
            points: ordered,
            group: order.iter().map(|&s| groups[s as usize]).collect(),
            sample: order,
            split,
        }
    }

    /// The points held.
    pub(crate) fn len(&self) -> usize {
        self.sample.len()
    }

    /// The `k` (1..=[`MAX_NEIGHBOURS`]) points nearest to `query` in Euclidean distance, leaving out
    /// those of group `exclude`, into `out` (fewer when fewer are left).
    pub(crate) fn nearest(
        &self,
        query: &[f64],
        k: usize,
        exclude: Option<u32>,
        out: &mut Neighbours,
    ) {
        debug_assert!((1..=MAX_NEIGHBOURS).contains(&k));
        debug_assert_eq!(query.len(), self.dim);
        out.len = 0;
        self.search(0, self.len(), query, k, exclude, out);
    }

    fn point(&self, position: usize) -> &[f64] {
        &self.points[position * self.dim..(position + 1) * self.dim]
    }

    fn search(
        &self,
        lo: usize,
        hi: usize,
        query: &[f64],
        k: usize,
        exclude: Option<u32>,
        out: &mut Neighbours,
    ) {
        if lo >= hi {
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let point = self.point(mid);
        if exclude != Some(self.group[mid]) {
            let d = point
                .iter()
                .zip(query)
                .map(|(p, q)| (p - q) * (p - q))
                .sum();
            out.offer(k, d, self.sample[mid]);
        }
        let axis = self.split[mid];
        let gap = query[axis] - point[axis];
        let (near, far) = if gap < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, query, k, exclude, out);
        // The far side can hold a nearer point only if the splitting plane is nearer than the
        // worst kept (or fewer than k are kept).
        if out.len < k || gap * gap < out.worst() {
            self.search(far.0, far.1, query, k, exclude, out);
        }
    }
}

/// Orders `order` (the sample indices of positions `offset..offset + order.len()`) into a k-d tree,
/// writing each node's split dimension.
fn build(dim: usize, points: &[f64], order: &mut [u32], offset: usize, split: &mut [usize]) {
    if order.is_empty() {
        return;
    }
    let coordinate = |s: u32, axis: usize| points[s as usize * dim + axis];
    let axis = (0..dim)
        .map(|axis| {
            let (lo, hi) = order
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &s| {
                    let x = coordinate(s, axis);
                    (lo.min(x), hi.max(x))
                });
            (axis, hi - lo)
        })
        // The first of the widest, so that the tree depends on the points alone.
        .fold((0, f64::NEG_INFINITY), |best, (axis, spread)| {
            if spread > best.1 {
                (axis, spread)
            } else {
                best
            }
        })
        .0;
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        coordinate(a, axis)
            .total_cmp(&coordinate(b, axis))
            .then(a.cmp(&b))
    });
    split[offset + mid] = axis;
    let (lower, rest) = order.split_at_mut(mid);
    build(dim, points, lower, offset, split);
    build(dim, points, &mut rest[1..], offset + mid + 1, split);
}

/// Squared distances of every point (row-major) to `query`, sorted, leaving out group `exclude`: the
/// brute-force reference of the tests.
#[cfg(test)]
pub(crate) fn brute_force(
    dim: usize,
    points: &[f64],
    groups: &[u32],
    query: &[f64],
    exclude: Option<u32>,
) -> Vec<f64> {
    let mut d: Vec<f64> = points
        .chunks_exact(dim)
        .zip(groups)
        .filter(|(_, g)| exclude != Some(**g))
        .map(|(p, _)| p.iter().zip(query).map(|(a, b)| (a - b) * (a - b)).sum())
        .collect();
    d.sort_by(f64::total_cmp);
    d
}
