//! The normals a closest point needs, made for a few triangles at a time on their first use.
//!
//! A surface model's triangles each carry ten normals (the face's, three edges' and three
//! corners' pseudo-normals, three corners' smooth-surface normals) and the four numbers that
//! interpolating the smooth normals needs of the triangle: 272 bytes a triangle.
//! Making them all with the model took half of its making, for queries that often read a few
//! dozen triangles (a first registration). Here the model keeps, with its making, only what
//! they are made from: each triangle's corners as position numbers, and the triangles at each
//! position in input triangle order. A chunk of `CHUNK` triangles gets its normals on the first
//! query that reads one of them, once (`Once`), whatever the thread; every sum runs over the
//! triangles at a position in input triangle order, so the bits are those of making them all
//! at once, in any order of queries and threads.

use super::triangle::Triangle;
use crate::geometry::sub;
use crate::geometry::{cross, dot};
use rayon::prelude::*;
use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::sync::Once;

type V = [f64; 3];

/// Triangles meeting at a vertex at a larger angle than this are a crease: they do not share
/// a smooth normal there.
const CREASE: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// Items made together: few, since a query that reaches a triangle often needs none of its
/// neighbours along the curve (a registration's 26 points reach about as many chunks as
/// points), and making one triangle's normals costs about a microsecond.
const CHUNK: usize = 8;

/// The normals of one triangle: its face, its edges AB, BC, CA, its corners' pseudo-normals and
/// its corners' smooth-surface normals; what interpolating those at a point needs of the
/// triangle alone (`Bary`); and its neighbours across its edges, as a walk reads them.
#[derive(Clone, Copy, Debug)]
pub struct PartNormals {
    pub face: V,
    pub edges: [V; 3],
    pub vertices: [V; 3],
    pub corners: [V; 3],
    pub bary: Bary,
    /// the triangle across each edge: the one other triangle with both its ends, or `u32::MAX`
    /// where no other or more than one has them (an open or non-manifold edge)
    pub across: [u32; 3],
    /// per edge, for a walk on the surface (surface/walk.rs): tan(bend / 2) times the edge's
    /// length, positive where the neighbour across rises to the normal's side (the edge is
    /// concave seen from there), negative where it falls, NaN where it lies in the plane, 0
    /// without a neighbour. A point at height h over the face, inside the edge's line by s, can
    /// be closer to the neighbour's plane than to the face only on the concave side and when
    /// s |e| < |h| |fold|: otherwise the neighbour is no closer than the face (its
    /// half-plane's closest point is on the edge, or farther than h).
    pub fold: [f64; 3],
}

/// The dot products of a triangle's edge vectors from its first corner, e0 = B - A and
/// e1 = C - A, and the determinant of the barycentric equations (`interpolated_normal` of
/// surface.rs computes a point's barycentric coordinates from these: the same bits as from the
/// corners every time).
#[derive(Clone, Copy, Debug)]
pub struct Bary {
    pub d00: f64,
    pub d01: f64,
    pub d11: f64,
    pub den: f64,
}

impl Bary {
    pub fn of(p: &[V; 3]) -> Bary {
        let (e0, e1) = (sub(p[1], p[0]), sub(p[2], p[0]));
        let (d00, d01, d11) = (dot(e0, e0), dot(e0, e1), dot(e1, e1));
        Bary { d00, d01, d11, den: d00 * d11 - d01 * d01 }
    }
}

/// `a` made unit length (zero stays zero).
pub(crate) fn unit(a: V) -> V {
    let n = dot(a, a).sqrt();
    if n > 0.0 {
        [a[0] / n, a[1] / n, a[2] / n]
    } else {
        [0.0; 3]
    }
}

/// `acc += v * s`.
pub(crate) fn add_scaled(acc: &mut V, v: V, s: f64) {
    for k in 0..3 {
        acc[k] += v[k] * s;
    }
}

/// The angle of triangle `t` at its corner `k` (it weights the face normal into the corner's
/// pseudo-normal).
fn corner_angle(t: &Triangle, k: usize) -> f64 {
    let p = &t.corners;
    let (a, b) = (unit(sub(p[(k + 1) % 3], p[k])), unit(sub(p[(k + 2) % 3], p[k])));
    dot(a, b).clamp(-1.0, 1.0).acos()
}

/// Values per item made `CHUNK` items at a time on first use, once, whatever the thread.
struct Chunked<T> {
    done: Box<[Once]>,
    items: Box<[UnsafeCell<MaybeUninit<T>>]>,
}

// SAFETY: a chunk's items are written only inside the chunk's own `Once` (by one thread, once)
// and read only after that `Once` has completed, which orders the writes before every read.
unsafe impl<T: Send + Sync> Sync for Chunked<T> {}

impl<T> Chunked<T> {
    fn new(n: usize) -> Self {
        let done = (0..n.div_ceil(CHUNK)).map(|_| Once::new()).collect();
        // no memory is touched until a chunk is made
        let uninit: Box<[MaybeUninit<T>]> = Box::new_uninit_slice(n);
        // SAFETY: UnsafeCell<T> has the layout of T (repr(transparent)); no item is read before
        // it is written (see `get`)
        let items = unsafe { Box::from_raw(Box::into_raw(uninit) as *mut [UnsafeCell<MaybeUninit<T>>]) };
        Chunked { done, items }
    }

    /// Item `i`, its chunk made first by `make(j)` for each of its items `j` when it is not yet.
    #[inline(always)]
    fn get(&self, i: usize, make: impl Fn(usize) -> T) -> &T {
        let chunk = i / CHUNK;
        self.done[chunk].call_once(|| self.make(chunk, make));
        // SAFETY: the chunk holding i was written by the call above or an earlier one, which
        // completed before this read
        unsafe { (*self.items[i].get()).assume_init_ref() }
    }

    fn make(&self, chunk: usize, make: impl Fn(usize) -> T) {
        for j in chunk * CHUNK..((chunk + 1) * CHUNK).min(self.items.len()) {
            // SAFETY: only this chunk's `Once` writes item j (j lies in the chunk), once, and
            // nothing reads it before that `Once` completes
            unsafe { (*self.items[j].get()).write(make(j)) };
        }
    }

    /// Item `i` when its chunk is made already.
    fn made(&self, i: usize) -> Option<&T> {
        // SAFETY: as in `get`: the chunk's `Once` completed before the read
        self.done
            .get(i / CHUNK)
            .filter(|d| d.is_completed())
            .map(|_| unsafe { (*self.items[i].get()).assume_init_ref() })
    }

    /// Makes every chunk not made yet, on all cores.
    fn make_all(&self, make: impl Fn(usize) -> T + Sync)
    where
        T: Send + Sync,
    {
        (0..self.done.len()).into_par_iter().for_each(|c| self.done[c].call_once(|| self.make(c, &make)));
    }
}

/// What the normals of a model's triangles are made from, and the normals made so far.
pub struct Normals {
    /// per triangle (the model's order): its corners' position numbers
    corner: Vec<[u32; 3]>,
    /// per position: where its list in `around` begins (and, last, the end of the lists)
    around_start: Vec<u32>,
    /// the triangles at each position, in input triangle order, each as `triangle << 2 |
    /// corner` (which of its corners lies there)
    around: Vec<u32>,
    /// each triangle's angles at its corners (three arc cosines: made once, read by the
    /// normals of every triangle around it)
    angles: Chunked<[f64; 3]>,
    /// each position's pseudo-normal (read by the normals of every triangle there)
    vertices: Chunked<V>,
    parts: Chunked<PartNormals>,
}

impl Normals {
    /// `corner`: each triangle's corners as numbers of `positions` positions; `input`: each
    /// triangle's number among the input triangles (distinct).
    pub fn new(corner: Vec<[u32; 3]>, positions: usize, input: &[u32]) -> Self {
        let n = corner.len();
        assert!(n < 1 << 30, "too many triangles for the normals' lists");
        let mut around_start = vec![0u32; positions + 1];
        for c in &corner {
            for &m in c {
                around_start[m as usize + 1] += 1;
            }
        }
        for i in 0..positions {
            around_start[i + 1] += around_start[i];
        }
        // the triangles in input order: each list is filled in that order, so needs no sort
        let highest = input.iter().copied().max().map_or(0, |h| h as usize + 1);
        let mut in_order = vec![u32::MAX; highest];
        for (i, &t) in input.iter().enumerate() {
            in_order[t as usize] = i as u32;
        }
        let mut around = vec![0u32; around_start[positions] as usize];
        let mut filled = around_start.clone();
        for &i in in_order.iter().filter(|&&i| i != u32::MAX) {
            for (k, &m) in corner[i as usize].iter().enumerate() {
                let slot = &mut filled[m as usize];
                around[*slot as usize] = i << 2 | k as u32;
                *slot += 1;
            }
        }
        Normals {
            corner,
            around_start,
            around,
            angles: Chunked::new(n),
            vertices: Chunked::new(positions),
            parts: Chunked::new(n),
        }
    }

    /// No triangles (a point cloud's model).
    pub fn empty() -> Self {
        Normals::new(Vec::new(), 0, &[])
    }

    /// The angle of triangle `i` at its corner `k` (made with the chunk of its triangle).
    #[inline(always)]
    fn angle(&self, tris: &[Triangle], i: usize, k: usize) -> f64 {
        self.angles.get(i, |j| std::array::from_fn(|k| corner_angle(&tris[j], k)))[k]
    }

    /// The triangles at a position (`triangle << 2 | corner`, in input triangle order).
    #[inline(always)]
    pub(crate) fn around_of(&self, position: u32) -> &[u32] {
        &self.around[self.around_start[position as usize] as usize..self.around_start[position as usize + 1] as usize]
    }

    /// Triangle `i`'s corners as position numbers.
    #[inline(always)]
    pub(crate) fn corners_of(&self, i: u32) -> [u32; 3] {
        self.corner[i as usize]
    }

    /// The angle-weighted pseudo-normal of a position: its triangles' normals weighted by their
    /// angles there (zero for a position of no triangle).
    pub fn at_position(&self, tris: &[Triangle], position: u32) -> V {
        *self.vertices.get(position as usize, |m| self.pseudo_normal(tris, m as u32))
    }

    fn pseudo_normal(&self, tris: &[Triangle], position: u32) -> V {
        let mut n = [0.0; 3];
        for &e in self.around_of(position) {
            let u = (e >> 2) as usize;
            add_scaled(&mut n, tris[u].normal, self.angle(tris, u, (e & 3) as usize));
        }
        unit(n)
    }

    /// Triangle `i`'s normals (`tris` the model's triangles, those these were made for).
    #[inline(always)]
    pub fn part(&self, tris: &[Triangle], i: u32) -> &PartNormals {
        self.parts.get(i as usize, |j| self.make(tris, j))
    }

    /// Triangle `i`'s normals when they are made already (a prefetch needs no more).
    pub fn made(&self, i: u32) -> Option<&PartNormals> {
        self.parts.made(i as usize)
    }

    /// Makes every triangle's normals now, on all cores.
    pub fn make_all(&self, tris: &[Triangle]) {
        self.parts.make_all(|j| self.make(tris, j));
    }

    /// Triangle `i`'s normals: an edge's normal is the sum of the normals of the triangles on
    /// it (those at one end that also have the other); a corner's normal for the smooth
    /// surface is the angle-weighted sum of the normals of the triangles there within the
    /// crease angle of this one's (so that a box's flat faces stay flat, while a smooth bone's
    /// normals vary smoothly across its triangles).
    fn make(&self, tris: &[Triangle], i: usize) -> PartNormals {
        let cos_crease = CREASE.cos();
        let (m, own) = (self.corner[i], tris[i].normal);
        let (mut edges, mut corners) = ([[0.0; 3]; 3], [[0.0; 3]; 3]);
        // the one other triangle on each edge (`u32::MAX - 1` while a second is seen)
        let mut across = [u32::MAX; 3];
        for k in 0..3 {
            let next = m[(k + 1) % 3];
            for &e in self.around_of(m[k]) {
                let u = (e >> 2) as usize;
                let n = tris[u].normal;
                if self.corner[u].contains(&next) {
                    add_scaled(&mut edges[k], n, 1.0);
                    if u != i {
                        across[k] = if across[k] == u32::MAX { u as u32 } else { u32::MAX - 1 };
                    }
                }
                if dot(n, own) >= cos_crease {
                    add_scaled(&mut corners[k], n, self.angle(tris, u, (e & 3) as usize));
                }
            }
        }
        PartNormals {
            face: own,
            edges: edges.map(unit),
            vertices: m.map(|l| self.at_position(tris, l)),
            corners: corners.map(unit),
            bary: Bary::of(&tris[i].corners),
            across: across.map(|u| if u == u32::MAX - 1 { u32::MAX } else { u }),
            fold: std::array::from_fn(|k| self.fold(tris, i, k, across[k])),
        }
    }

    /// `PartNormals::fold` of triangle `i`'s edge `k`, whose neighbour across is `u`.
    fn fold(&self, tris: &[Triangle], i: usize, k: usize, u: u32) -> f64 {
        if u >= u32::MAX - 1 {
            return 0.0;
        }
        let (a, b, m) = (&tris[i], &tris[u as usize], self.corner[i]);
        // the neighbour's corner off the shared edge, and its side of this plane
        let ends = [m[k], m[(k + 1) % 3]];
        let far = (0..3).find(|&j| !ends.contains(&self.corner[u as usize][j])).unwrap_or(0);
        let rise = dot(a.normal, sub(b.corners[far], a.corners[k]));
        let bend = cross(a.normal, b.normal);
        let (s, c) = (dot(bend, bend).sqrt(), dot(a.normal, b.normal));
        let edge = sub(a.corners[(k + 1) % 3], a.corners[k]);
        let e = dot(edge, edge).sqrt();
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
    }
}
