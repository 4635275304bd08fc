//! The exact closest point on one triangle, the routine every closest-point query of a
//! surface model uses (the narrow band's candidates and the BVH's leaves alike), so that both
//! paths give the same bits.
//!
//! A triangle keeps its corners, its unit normal, its edges' inward normals in its plane and
//! the inverse squared lengths of its edges AB, BC, CA (192 bytes, three cache lines; the edge
//! vectors, needed only off the face, are computed again, the same bits every time: that
//! measured faster than keeping them, or than computing the inward normals too). A point
//! whose projection falls inside (or on) the triangle is at its plane distance; otherwise the
//! closest point lies on one of the three edges (clamped to its ends, which are then the
//! corners themselves, bit for bit).

use crate::geometry::{cross, dot, sub};

type V = [f64; 3];

/// Where on its triangle a closest point lies: the face, an edge (0 = AB, 1 = BC, 2 = CA) or a
/// corner (0 = A, 1 = B, 2 = C).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    Face,
    Edge(u8),
    Vertex(u8),
}

/// One triangle, ready for closest-point tests (192 bytes, three cache lines).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub struct Triangle {
    pub corners: [V; 3],
    pub normal: V,
    inverse_lengths: V,
    inward: [V; 3],
}

const _: () = assert!(std::mem::size_of::<Triangle>() == 192);

impl Triangle {
    /// A triangle of positive area (the caller leaves the others out).
    pub fn new(a: V, b: V, c: V) -> Self {
        let edges = [sub(b, a), sub(c, b), sub(a, c)];
        let n = cross(edges[0], sub(c, a));
        let len = dot(n, n).sqrt();
        let normal = [n[0] / len, n[1] / len, n[2] / len];
        Triangle {
            corners: [a, b, c],
            normal,
            inverse_lengths: edges.map(|e| 1.0 / dot(e, e)),
            inward: edges.map(|e| cross(normal, e)),
        }
    }

    #[inline(always)]
    fn edges(&self) -> [V; 3] {
        let [a, b, c] = self.corners;
        [sub(b, a), sub(c, b), sub(a, c)]
    }

    /// The squared distance from `p` to the triangle, its closest point and where that lies.
    #[inline(always)]
    pub fn project(&self, p: V) -> (f64, V, Location) {
        let w = [sub(p, self.corners[0]), sub(p, self.corners[1]), sub(p, self.corners[2])];
        let inward = &self.inward;
        if dot(inward[0], w[0]) >= 0.0 && dot(inward[1], w[1]) >= 0.0 && dot(inward[2], w[2]) >= 0.0 {
            let h = dot(self.normal, w[0]);
            let q = [p[0] - h * self.normal[0], p[1] - h * self.normal[1], p[2] - h * self.normal[2]];
            return (h * h, q, Location::Face);
        }
        self.project_off_face(p, &w)
    }

    /// `project` (the same bits), or, when the triangle is surely farther from `p` than the
    /// squared distance `limit` (so that it can neither beat nor tie it), a lower bound of its
    /// squared distance above `limit`: off the face, the squared distance is at least the
    /// plane's plus the square of how far the point's projection lies past an edge's line,
    /// which costs a few products where the edges' closest points cost three clamped
    /// projections. The bound's square root is 1-Lipschitz in `p`.
    #[inline(always)]
    pub fn project_within(&self, p: V, limit: f64) -> Result<(f64, V, Location), f64> {
        let w = [sub(p, self.corners[0]), sub(p, self.corners[1]), sub(p, self.corners[2])];
        let inward = &self.inward;
        let s = [dot(inward[0], w[0]), dot(inward[1], w[1]), dot(inward[2], w[2])];
        let h = dot(self.normal, w[0]);
        if s[0] >= 0.0 && s[1] >= 0.0 && s[2] >= 0.0 {
            let q = [p[0] - h * self.normal[0], p[1] - h * self.normal[1], p[2] - h * self.normal[2]];
            return Ok((h * h, q, Location::Face));
        }
        // |inward_k| = |edge_k| (the unit normal crossed with the edge), so s_k^2 / |edge_k|^2
        // is the squared distance of the projection past edge k's line
        let mut past = 0f64;
        for k in 0..3 {
            if s[k] < 0.0 {
                past = past.max(s[k] * s[k] * self.inverse_lengths[k]);
            }
        }
        let bound = (h * h + past) * (1.0 - 1e-11) - 1e-24;
        if bound > limit {
            return Err(bound);
        }
        Ok(self.project_off_face(p, &w))
    }

    /// `project`'s answer for a point whose projection is off the face (`w` the point less
    /// each corner).
    #[inline(always)]
    fn project_off_face(&self, p: V, w: &[V; 3]) -> (f64, V, Location) {
        let edges = self.edges();
        let mut best = (f64::INFINITY, p, Location::Face);
        for k in 0..3 {
            let s = (dot(w[k], edges[k]) * self.inverse_lengths[k]).clamp(0.0, 1.0);
            let (q, at) = if s >= 1.0 {
                (self.corners[(k + 1) % 3], Location::Vertex(((k + 1) % 3) as u8))
            } else if s <= 0.0 {
                (self.corners[k], Location::Vertex(k as u8))
            } else {
                let e = edges[k];
                (
                    [self.corners[k][0] + s * e[0], self.corners[k][1] + s * e[1], self.corners[k][2] + s * e[2]],
                    Location::Edge(k as u8),
                )
            };
            let d = sub(p, q);
            let d2 = dot(d, d);
            if d2 < best.0 {
                best = (d2, q, at);
            }
        }
        best
    }

    /// `project` (the same bits) and, when the closest point is on the face, the point's
    /// height over the plane (along the normal) and its side of each edge's line in the plane
    /// (times the edge's length: positive inside).
    #[inline(always)]
    pub fn project_sides(&self, p: V) -> ((f64, V, Location), Option<(f64, [f64; 3])>) {
        let w = [sub(p, self.corners[0]), sub(p, self.corners[1]), sub(p, self.corners[2])];
        let inward = &self.inward;
        let s = [dot(inward[0], w[0]), dot(inward[1], w[1]), dot(inward[2], w[2])];
        if s[0] >= 0.0 && s[1] >= 0.0 && s[2] >= 0.0 {
            let h = dot(self.normal, w[0]);
            let q = [p[0] - h * self.normal[0], p[1] - h * self.normal[1], p[2] - h * self.normal[2]];
            return ((h * h, q, Location::Face), Some((h, s)));
        }
        (self.project_off_face(p, &w), None)
    }

    /// The squared distance alone (the same bits as `project`'s).
    #[inline(always)]
    pub fn distance_squared(&self, p: V) -> f64 {
        self.project(p).0
    }
}
