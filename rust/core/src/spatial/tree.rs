//! A bounding-box tree over a surface's triangles for exact closest points: the triangles
//! come sorted along a Morton curve of their centres, and the tree splits that order where
//! the highest bit of the Morton code changes (an octree's planes, each node's box then
//! fitted to its triangles), so it is built in one pass without sorting again or evaluating
//! split costs (a few milliseconds for 60,000 triangles, where parry's binned SAH build took
//! 40). Each inner node holds both children's boxes, so a step tests both and descends to
//! the nearer first; leaves hold up to four consecutive triangles.
//!
//! The answer is fixed by the rule, not by the tree: the smallest squared distance
//! (`Triangle::distance_squared`), then the lowest triangle number; a box is passed over only
//! when even its nearest point is farther than the best found so far (with a margin far above
//! rounding), so ties are all seen.

use super::triangle::Triangle;

type V = [f64; 3];

/// Most triangles in a leaf.
const LEAF: usize = 4;
/// A child reference with this bit set is a leaf: (first triangle << 3) | count.
const LEAF_BIT: u32 = 1 << 31;
/// Margin on pruning: a box is skipped when its squared distance exceeds the best squared
/// distance by more than this relative amount (and an absolute 1e-24 mm^2).
const SLACK: f64 = 1e-11;

#[derive(Clone, Copy, Debug)]
struct Inner {
    lo: [V; 2],
    hi: [V; 2],
    child: [u32; 2],
}

/// The tree (empty for no triangles).
#[derive(Clone, Debug, Default)]
pub struct TriangleTree {
    nodes: Vec<Inner>,
    root: u32,
    root_box: (V, V),
}

fn leaf(first: usize, count: usize) -> u32 {
    LEAF_BIT | (first as u32) << 3 | count as u32
}

fn merge(a: (V, V), b: (V, V)) -> (V, V) {
    (std::array::from_fn(|k| a.0[k].min(b.0[k])), std::array::from_fn(|k| a.1[k].max(b.1[k])))
}

/// The squared distance from `p` to the box (zero inside).
#[inline(always)]
fn box_distance2(lo: &V, hi: &V, p: &V) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        let d = (lo[k] - p[k]).max(p[k] - hi[k]).max(0.0);
        s += d * d;
    }
    s
}

#[inline(always)]
fn beyond(d2: f64, best: f64) -> bool {
    d2 > best * (1.0 + SLACK) + 1e-24
}

/// Where the triangles first..end (more than a leaf's) split: where the highest differing bit
/// of their codes turns from 0 to 1 (at the middle when the codes are all equal).
fn split_at(codes: &[u64], first: usize, end: usize) -> usize {
    let (a, z) = (codes[first], codes[end - 1]);
    if a == z {
        (first + end) / 2
    } else {
        let bit = 63 - (a ^ z).leading_zeros();
        let prefix = a >> bit;
        first + codes[first..end].partition_point(|&c| c >> bit == prefix)
    }
}

/// The smallest box holding triangle `t`.
fn tri_box(t: &Triangle) -> (V, V) {
    let [a, b, c] = t.corners;
    (std::array::from_fn(|k| a[k].min(b[k]).min(c[k])), std::array::from_fn(|k| a[k].max(b[k]).max(c[k])))
}

/// Levels of the tree whose two subtrees are built side by side (up to 2^this tasks).
const PARALLEL_DEPTH: u32 = 3;
/// Fewest triangles worth a task of their own.
const PARALLEL_MIN: usize = 4096;

/// The subtree over triangles first..end as `TriangleTree::build` makes it (the same nodes in
/// the same order: a node, then its first subtree's nodes, then its second's), with the two
/// subtrees of the top `depth` levels built in parallel and then put together; its nodes
/// (numbered from 0), its reference and its box.
fn build_parallel(tris: &[Triangle], codes: &[u64], first: usize, end: usize, depth: u32) -> (Vec<Inner>, u32, (V, V)) {
    if depth == 0 || end - first < PARALLEL_MIN {
        let mut tree = TriangleTree::default();
        tree.nodes.reserve((end - first) / 2 + 1);
        let (root, b) = tree.build(tris, codes, first, end);
        return (tree.nodes, root, b);
    }
    let split = split_at(codes, first, end);
    let ((left, l, lb), (right, r, rb)) = rayon::join(
        || build_parallel(tris, codes, first, split, depth - 1),
        || build_parallel(tris, codes, split, end, depth - 1),
    );
    let moved = |at: u32, by: usize| if at & LEAF_BIT != 0 { at } else { at + by as u32 };
    let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
    nodes.push(Inner { lo: [lb.0, rb.0], hi: [lb.1, rb.1], child: [moved(l, 1), moved(r, 1 + left.len())] });
    for (part, by) in [(&left, 1), (&right, 1 + left.len())] {
        nodes.extend(part.iter().map(|n| Inner { child: n.child.map(|c| moved(c, by)), ..*n }));
    }
    (nodes, 0, merge(lb, rb))
}

impl TriangleTree {
    /// The tree over `tris`, whose Morton codes `codes` (one per triangle) are in ascending
    /// order. At most 2^28 triangles.
    pub fn new(tris: &[Triangle], codes: &[u64]) -> Self {
        assert_eq!(tris.len(), codes.len());
        assert!(tris.len() < 1 << 28, "too many triangles for the tree");
        let mut tree = TriangleTree::default();
        if tris.is_empty() {
            return tree;
        }
        // (a leaf's box from its triangles' corners: no array of boxes, whose memory would cost
        // more to fault in than its boxes cost to compute)
        let (nodes, root, root_box) = build_parallel(tris, codes, 0, tris.len(), PARALLEL_DEPTH);
        tree.nodes = nodes;
        tree.root = root;
        tree.root_box = root_box;
        tree
    }

    /// Builds the subtree over triangles first..end, returning its reference and box.
    fn build(&mut self, tris: &[Triangle], codes: &[u64], first: usize, end: usize) -> (u32, (V, V)) {
        if end - first <= LEAF {
            let b = tris[first + 1..end].iter().fold(tri_box(&tris[first]), |acc, t| merge(acc, tri_box(t)));
            return (leaf(first, end - first), b);
        }
        let split = split_at(codes, first, end);
        let slot = self.nodes.len();
        self.nodes.push(Inner { lo: [[0.0; 3]; 2], hi: [[0.0; 3]; 2], child: [0; 2] });
        let (l, lb) = self.build(tris, codes, first, split);
        let (r, rb) = self.build(tris, codes, split, end);
        self.nodes[slot] = Inner { lo: [lb.0, rb.0], hi: [lb.1, rb.1], child: [l, r] };
        (slot as u32, merge(lb, rb))
    }

    /// The closest triangle to `p` within `limit` (squared distance, triangle): the smallest
    /// squared distance, then the lowest triangle; None when no triangle is that near.
    #[inline]
    pub fn closest(&self, tris: &[Triangle], p: V, limit: f64) -> Option<(f64, u32)> {
        if tris.is_empty() {
            return None;
        }
        let mut best = (if limit.is_finite() { limit * limit } else { f64::INFINITY }, u32::MAX);
        // deeper than any tree: 63 levels of code bits and 28 of halving equal codes
        let mut stack: [(u32, f64); 96] = [(0, 0.0); 96];
        let mut top = 0;
        let d2 = box_distance2(&self.root_box.0, &self.root_box.1, &p);
        if beyond(d2, best.0) {
            return None;
        }
        let mut at = self.root;
        loop {
            if at & LEAF_BIT != 0 {
                let first = ((at & !LEAF_BIT) >> 3) as usize;
                for i in first..first + (at & 7) as usize {
                    let d2 = tris[i].distance_squared(p);
                    if d2 < best.0 || (d2 == best.0 && (i as u32) < best.1) {
                        best = (d2, i as u32);
                    }
                }
            } else {
                let n = &self.nodes[at as usize];
                let d0 = box_distance2(&n.lo[0], &n.hi[0], &p);
                let d1 = box_distance2(&n.lo[1], &n.hi[1], &p);
                let (near, dn, far, df) =
                    if d1 < d0 { (n.child[1], d1, n.child[0], d0) } else { (n.child[0], d0, n.child[1], d1) };
                if !beyond(dn, best.0) {
                    if !beyond(df, best.0) {
                        stack[top] = (far, df);
                        top += 1;
                    }
                    at = near;
                    continue;
                }
            }
            // the next box still within reach of the best
            loop {
                if top == 0 {
                    return (best.1 != u32::MAX).then_some(best);
                }
                top -= 1;
                let (next, d2) = stack[top];
                if !beyond(d2, best.0) {
                    at = next;
                    break;
                }
            }
        }
    }

    /// Calls `visit` with every triangle whose box comes within `radius` of `p` (in the tree's
    /// order; callers that keep a set sort it).
    pub fn within(&self, p: V, radius: f64, mut visit: impl FnMut(u32)) {
        if self.nodes.is_empty() && self.root == 0 {
            return;
        }
        let r2 = radius * radius;
        if beyond(box_distance2(&self.root_box.0, &self.root_box.1, &p), r2) {
            return;
        }
        let mut stack: Vec<u32> = vec![self.root];
        while let Some(at) = stack.pop() {
            if at & LEAF_BIT != 0 {
                let first = (at & !LEAF_BIT) >> 3;
                (first..first + (at & 7)).for_each(&mut visit);
                continue;
            }
            let n = &self.nodes[at as usize];
            for s in 0..2 {
                if !beyond(box_distance2(&n.lo[s], &n.hi[s], &p), r2) {
                    stack.push(n.child[s]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Random triangles (some tiny, some long slivers, some repeated), in Morton order.
    fn soup(n: usize, seed: u64) -> (Vec<Triangle>, Vec<u64>) {
        let mut s = seed;
        let mut tris = Vec::new();
        while tris.len() < n {
            let c = [lcg(&mut s) * 50.0, lcg(&mut s) * 50.0, lcg(&mut s) * 20.0];
            let size = if lcg(&mut s) < 0.2 { 1e-3 } else { 2.0 };
            let sliver = if lcg(&mut s) < 0.2 { 10.0 } else { 1.0 };
            let v = |s: &mut u64, k: f64| {
                [c[0] + (lcg(s) - 0.5) * size * k, c[1] + (lcg(s) - 0.5) * size, c[2] + (lcg(s) - 0.5) * size]
            };
            let (a, b, d) = (v(&mut s, sliver), v(&mut s, sliver), v(&mut s, 1.0));
            let t = Triangle::new(a, b, d);
            if t.normal.iter().all(|x| x.is_finite()) {
                tris.push(t);
                if lcg(&mut s) < 0.05 {
                    tris.push(t);
                }
            }
        }
        let mut keyed: Vec<(u64, usize)> = tris
            .iter()
            .enumerate()
            .map(|(i, t)| ((t.corners[0][0] * 1e3) as u64 >> 3 << 20 | (t.corners[0][1] * 10.0) as u64, i))
            .collect();
        keyed.sort_unstable();
        (keyed.iter().map(|&(_, i)| tris[i]).collect(), keyed.iter().map(|&(c, _)| c).collect())
    }

    fn brute(tris: &[Triangle], p: V, limit: f64) -> Option<(f64, u32)> {
        let mut best = (f64::INFINITY, u32::MAX);
        for (i, t) in tris.iter().enumerate() {
            let d2 = t.distance_squared(p);
            if d2 < best.0 || (d2 == best.0 && (i as u32) < best.1) {
                best = (d2, i as u32);
            }
        }
        (best.0 <= limit * limit).then_some(best)
    }

    #[test]
    fn the_parallel_build_gives_the_serial_build_s_nodes() {
        for (n, seed) in [(5000, 6), (40_000, 7)] {
            let (tris, codes) = soup(n, seed);
            let tree = TriangleTree::new(&tris, &codes);
            let mut serial = TriangleTree::default();
            let (root, root_box) = serial.build(&tris, &codes, 0, tris.len());
            assert!(tree.nodes.len() > 1000);
            assert_eq!(
                format!("{:?}", (root, root_box, &serial.nodes)),
                format!("{:?}", (tree.root, tree.root_box, &tree.nodes)),
                "{n}"
            );
        }
    }

    #[test]
    fn closest_equals_brute_force_near_far_and_on_the_triangles() {
        for (n, seed) in [(1, 1), (3, 2), (7, 3), (500, 4), (3000, 5)] {
            let (tris, codes) = soup(n, seed);
            let tree = TriangleTree::new(&tris, &codes);
            let mut s = seed * 77;
            for q in 0..2000 {
                let p = match q % 3 {
                    0 => [lcg(&mut s) * 60.0 - 5.0, lcg(&mut s) * 60.0 - 5.0, lcg(&mut s) * 30.0 - 5.0],
                    1 => tris[(lcg(&mut s) * tris.len() as f64) as usize % tris.len()].corners[q % 3 / 2],
                    _ => [lcg(&mut s) * 1e3 - 500.0, 200.0, -100.0],
                };
                for limit in [f64::INFINITY, 1.0, 0.0] {
                    assert_eq!(tree.closest(&tris, p, limit), brute(&tris, p, limit), "n {n} p {p:?} limit {limit}");
                }
            }
        }
    }

    #[test]
    fn within_gives_every_triangle_near_enough() {
        let (tris, codes) = soup(2000, 9);
        let tree = TriangleTree::new(&tris, &codes);
        let mut s = 5;
        for _ in 0..300 {
            let p = [lcg(&mut s) * 50.0, lcg(&mut s) * 50.0, lcg(&mut s) * 20.0];
            let r = lcg(&mut s) * 5.0;
            let mut seen = Vec::new();
            tree.within(p, r, |t| seen.push(t));
            seen.sort_unstable();
            assert!(seen.windows(2).all(|w| w[0] < w[1]), "each triangle once");
            for (i, t) in tris.iter().enumerate() {
                if t.distance_squared(p).sqrt() <= r {
                    assert!(seen.binary_search(&(i as u32)).is_ok());
                }
            }
        }
    }
}
