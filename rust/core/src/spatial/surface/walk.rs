//! Closest points by a walk on the surface: from the triangle of a point's last answer across
//! the edges and corners its closest point falls on, to a neighbour that is closer, until none
//! is. A walk ends at a local minimum of the distance over the triangle and its neighbours,
//! which near a smooth bone is almost always the closest point itself; it is not certified
//! (another part of the surface may be closer), so a caller that needs the exact answer checks
//! it with a query (`SurfaceModel::pair_hinted`) at the end, as ICP's walking inner loop does.

use super::{Hint, PartNormals, SurfaceModel, V};
use crate::geometry::{dot, sub};
use crate::spatial::band::Found;
use crate::spatial::triangle::Location;

/// The most triangles a walk steps over before it leaves the point to an exact query (a walk
/// that long has met a point far from its last one: the query is as quick there).
const STEPS: usize = 8;

/// Whether `(d2, part)` comes before `(e2, u)`: the exact query's order (the smaller squared
/// distance, then the lower triangle).
#[inline(always)]
fn before(e2: f64, u: u32, d2: f64, part: u32) -> bool {
    e2 < d2 || (e2 == d2 && u < part)
}

impl SurfaceModel {
    /// `pair_hinted`'s kind of pair (closest point, smooth normal there, distance) by a walk
    /// from the triangle of `hint`'s last answer; an exact query (`pair_hinted`) when the hint
    /// has none, when the point lies more than the mean edge from where that answer was asked
    /// for, when the walk meets an edge with no single neighbour, and when it runs past its
    /// step budget. The triangle found and the point are left in `hint` (its certificate
    /// dropped).
    #[inline]
    pub fn pair_walked(&self, p: V, max_distance: f64, hint: &mut Hint) -> Option<(V, V, f64)> {
        if !p.iter().all(|c| c.is_finite()) || self.tris.is_empty() {
            return None;
        }
        // past the mean edge from its last query (made once: one pass over the triangles), a
        // walk costs what a query does
        let reach = *self.walk_reach.get_or_init(|| self.mean_edge());
        let m = sub(p, hint.at);
        let start = hint.last_of(self.id).filter(|_| dot(m, m) <= reach * reach);
        let Some(start) = start else { return self.pair_hinted(p, max_distance, hint) };
        match self.walk(p, start) {
            Some((part, point, normals)) => {
                (hint.last, hint.at, hint.clear) = (part, p, 0.0);
                self.pair_with(p, part, point, normals, max_distance)
            }
            None => self.pair_hinted(p, max_distance, hint),
        }
    }

    /// `pair_hinted`'s answer, the same bits, checked from the triangle of `hint`'s last answer
    /// (a walk's): the band's candidates farther than it are passed over, so confirming a
    /// walk's answer costs less than a query (`Band::closest_seeded`). The triangle found is
    /// left in `hint`.
    #[inline]
    pub fn pair_checked(&self, p: V, max_distance: f64, hint: &mut Hint) -> Option<(V, V, f64)> {
        if !p.iter().all(|c| c.is_finite()) || self.tris.is_empty() {
            return None;
        }
        let known = hint.last_of(self.id).zip(self.band.as_ref()).and_then(|(t, b)| Some((t, b, b.spot(p)?)));
        let Some((start, band, spot)) = known else { return self.pair_hinted(p, max_distance, hint) };
        let (d2, foot, at) = self.tris[start as usize].project(p);
        let seed = Found { d2, part: start, foot, at, clear: 0.0 };
        match band.closest_seeded(&spot, p, &seed) {
            Some(f) => {
                hint.last = f.part;
                self.pair_on(p, f.part, f.foot, max_distance)
            }
            None => self.pair_hinted(p, max_distance, hint),
        }
    }

    /// The triangle (and the point on it) where a walk from `start` towards `p` ends, or None
    /// when it needs an exact query instead. From a closest point on the face, a step goes to
    /// a neighbour across a concave edge that could be closer (`PartNormals::fold`); from one on
    /// an edge, to the closest of the three neighbours; from a corner, to the closest of the
    /// triangles there; each only when strictly closer in the exact query's order, so a walk
    /// never cycles.
    fn walk(&self, p: V, start: u32) -> Option<(u32, V, &PartNormals)> {
        let mut part = start;
        let ((mut d2, mut point, mut at), mut sides) = self.tris[part as usize].project_sides(p);
        for _ in 0..STEPS {
            let mut best = (d2, part, point, at);
            let consider = |u: u32, best: &mut (f64, u32, V, Location)| {
                if let Ok((e2, q, a)) = self.tris[u as usize].project_within(p, best.0) {
                    if before(e2, u, best.0, best.1) {
                        *best = (e2, u, q, a);
                    }
                }
            };
            // this triangle's normals (its neighbours, and the smooth normal where the walk ends)
            let normals = self.normals.part(&self.tris, part);
            match at {
                Location::Face => {
                    let (h, s) = sides.expect("a closest point on the face comes with its sides");
                    let (across, fold) = (&normals.across, &normals.fold);
                    for k in 0..3 {
                        // NaN folds (a neighbour in the plane) are always looked at
                        let concave = !(h * fold[k] <= 0.0) && !(s[k] >= h.abs() * fold[k].abs());
                        if concave && across[k] != u32::MAX {
                            consider(across[k], &mut best);
                        }
                    }
                }
                Location::Edge(k) => {
                    for (j, &u) in normals.across.iter().enumerate() {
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
                return Some((part, point, normals));
            }
            (d2, part, point, at) = best;
            // the step's answer was `project_within`'s; its sides, where the walk goes on from
            // the face, are taken again
            sides = (at == Location::Face).then(|| self.tris[part as usize].project_sides(p).1).flatten();
        }
        None
    }
}
