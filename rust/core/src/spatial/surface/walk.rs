//! Closest points by a walk on the surface: from the triangle of a point's last answer across
//! the edges and corners its closest point falls on, to a neighbour that is closer, until none
//! is. A walk ends at a local minimum of the distance over the triangle and its neighbours,
//! which near a smooth bone is almost always the closest point itself; it is not certified
//! (another part of the surface may be closer), so a caller that needs the exact answer checks
//! it with a query (`SurfaceModel::pair_hinted`) at the end, as ICP's walking inner loop does.

use super::{Hint, SurfaceModel, V};
use crate::geometry::{cross, dot, sub};
use crate::spatial::normals::Normals;
use crate::spatial::triangle::{Location, Triangle};
use rayon::prelude::*;

/// The most triangles a walk steps over before it leaves the point to an exact query (a walk
/// that long has met a point far from its last one: the query is as quick there).
const STEPS: usize = 8;

/// What a walk reads of each triangle beside the triangle itself.
pub(crate) struct WalkMesh {
    /// the triangle across each edge (`Normals::edge_neighbours`)
    across: Vec<[u32; 3]>,
    /// per edge: tan(bend / 2) times the edge's length, positive where the neighbour rises to
    /// the normal's side (the edge is concave seen from there), negative where it falls. A point
    /// at height h over the face, inside the edge's line by s, can be closer to the neighbour's
    /// plane than to the face only on the concave side and when s |e| < |h| |fold|: otherwise
    /// the neighbour is no closer than the face (its half-plane's closest point is on the edge,
    /// or farther than h).
    fold: Vec<[f64; 3]>,
}

impl WalkMesh {
    pub(crate) fn new(tris: &[Triangle], normals: &Normals) -> WalkMesh {
        let across = normals.edge_neighbours();
        let fold = (0..tris.len())
            .into_par_iter()
            .with_min_len(4096)
            .map(|i| {
                let (a, m) = (&tris[i], normals.corners_of(i as u32));
                std::array::from_fn(|k| {
                    let u = across[i][k];
                    if u == u32::MAX {
                        return 0.0;
                    }
                    let b = &tris[u as usize];
                    // the neighbour's corner off the shared edge, and its side of this plane
                    let ends = [m[k], m[(k + 1) % 3]];
                    let far = (0..3).find(|&j| !ends.contains(&normals.corners_of(u)[j])).unwrap_or(0);
                    let rise = dot(a.normal, sub(b.corners[far], a.corners[k]));
                    let (s, c) = (norm(cross(a.normal, b.normal)), dot(a.normal, b.normal));
                    let e = norm(sub(a.corners[(k + 1) % 3], a.corners[k]));
                    // tan(bend / 2) = sin / (1 + cos), widened past its rounding
                    let t = if c > -1.0 + 1e-12 { s / (1.0 + c) } else { f64::INFINITY };
                    let wide = t * e * (1.0 + 1e-6) + 1e-9;
                    if rise > 0.0 {
                        wide
                    } else if rise < 0.0 {
                        -wide
                    } else {
                        // in the plane: either side may see it
                        f64::NAN
                    }
                })
            })
            .collect();
        WalkMesh { across, fold }
    }
}

fn norm(a: V) -> f64 {
    dot(a, a).sqrt()
}

/// Whether `(d2, part)` comes before `(e2, u)`: the exact query's order (the smaller squared
/// distance, then the lower triangle).
#[inline(always)]
fn before(e2: f64, u: u32, d2: f64, part: u32) -> bool {
    e2 < d2 || (e2 == d2 && u < part)
}

impl SurfaceModel {
    /// `pair_hinted`'s kind of pair (closest point, smooth normal there, distance) by a walk
    /// from the triangle of `hint`'s last answer; an exact query (`pair_hinted`) when the hint
    /// has none, when the walk meets an edge with no single neighbour, and when it runs past its
    /// step budget. The triangle found is left in `hint`, the hint's certificate untouched.
    #[inline]
    pub fn pair_walked(&self, p: V, max_distance: f64, hint: &mut Hint) -> Option<(V, V, f64)> {
        if !p.iter().all(|c| c.is_finite()) || self.tris.is_empty() {
            return None;
        }
        let Some(start) = hint.last_of(self.id) else { return self.pair_hinted(p, max_distance, hint) };
        match self.walk(p, start) {
            Some((part, point)) => {
                hint.last = part;
                self.pair_on(p, part, point, max_distance)
            }
            None => self.pair_hinted(p, max_distance, hint),
        }
    }

    /// The triangle (and the point on it) where a walk from `start` towards `p` ends, or None
    /// when it needs an exact query instead. From a closest point on the face, a step goes to
    /// a neighbour across a concave edge that could be closer (`WalkMesh::fold`); from one on
    /// an edge, to the closest of the three neighbours; from a corner, to the closest of the
    /// triangles there; each only when strictly closer in the exact query's order, so a walk
    /// never cycles.
    fn walk(&self, p: V, start: u32) -> Option<(u32, V)> {
        let mesh = self.walk_mesh.get_or_init(|| WalkMesh::new(&self.tris, &self.normals));
        let mut part = start;
        let (mut d2, mut point, mut at) = self.tris[part as usize].project(p);
        for _ in 0..STEPS {
            let mut best = (d2, part, point, at);
            let consider = |u: u32, best: &mut (f64, u32, V, Location)| {
                if let Ok((e2, q, a)) = self.tris[u as usize].project_within(p, best.0) {
                    if before(e2, u, best.0, best.1) {
                        *best = (e2, u, q, a);
                    }
                }
            };
            match at {
                Location::Face => {
                    let (h, s) = self.tris[part as usize].sides(p);
                    let (across, fold) = (&mesh.across[part as usize], &mesh.fold[part as usize]);
                    for k in 0..3 {
                        // NaN folds (a neighbour in the plane) are always looked at
                        let concave = !(h * fold[k] <= 0.0) && !(s[k] >= h.abs() * fold[k].abs());
                        if concave && across[k] != u32::MAX {
                            consider(across[k], &mut best);
                        }
                    }
                }
                Location::Edge(k) => {
                    for (j, &u) in mesh.across[part as usize].iter().enumerate() {
                        if u != u32::MAX {
                            consider(u, &mut best);
                        } else if j == k as usize {
                            return None;
                        }
                    }
                }
                Location::Vertex(k) => {
                    let corner = self.normals.corners_of(part)[k as usize];
                    for &e in self.normals.around_of(corner) {
                        if e >> 2 != part {
                            consider(e >> 2, &mut best);
                        }
                    }
                }
            }
            if best.1 == part {
                return Some((part, point));
            }
            (d2, part, point, at) = best;
        }
        None
    }
}
