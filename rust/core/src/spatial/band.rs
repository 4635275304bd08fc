//! A narrow band around a surface for exact closest points in constant time.
//!
//! Space near the surface is cut into cubic cells; each cell within `reach` of the surface
//! keeps the short list of triangles that can be the closest one to some point of the cell.
//! A query is one cell lookup and an exact test of each triangle listed; points outside the
//! band go to the tree (`tree`). Both give the same answer bit for bit: the same exact test
//! (`Triangle::project`) and the same rule (the smallest squared distance, then the lowest
//! triangle number).
//!
//! Which triangles a cell keeps (c its centre, r its half diagonal, g_t the distance to triangle
//! t, a convex function of the point): the triangles within g(c) + 2r of c (Lipschitz: the
//! closest triangle to any point of the cell is among them), less those that cannot win
//! anywhere in the cell against one of the few triangles nearest to c. Triangle t cannot beat
//! t' in the cell when the tangent plane of g_t at c (a lower bound of g_t, by convexity) lies
//! above g_t' at all eight corners: g_t' is below the trilinear interpolation of its corner
//! values (convexity again), the tangent plane is its own trilinear interpolation, so their
//! difference is a convex combination of the corner differences, positive everywhere. Far
//! from the surface this keeps the triangles within about two cells of the foot of the
//! centre, however far the cell is (the Lipschitz rule alone keeps a disc that grows with the
//! square root of the distance).
//!
//! Cells are grouped in blocks of 8 x 8 x 8, each built on first use (or all at once, in
//! parallel) and kept; memory is bounded by a budget beyond which blocks are not kept and
//! their queries go to the tree (the same answers, more slowly).

use super::triangle::Triangle;
use super::tree::TriangleTree;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

type V = [f64; 3];

/// Cells per block along each axis.
const BLOCK: usize = 8;
/// Competitors a candidate must lose to everywhere in the cell to be left out.
const COMPETITORS: usize = 4;

/// The closest triangle to `p` within `max_distance` by the tree: (squared distance,
/// triangle), the smallest squared distance and then the lowest triangle.
#[inline]
pub fn closest_by_tree(tree: &TriangleTree, tris: &[Triangle], p: V, max_distance: f64) -> Option<(f64, u32)> {
    let limit = if max_distance.is_finite() { max_distance * (1.0 + 1e-9) + 1e-9 } else { f64::INFINITY };
    tree.closest(tris, p, limit)
}

/// The band's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandOptions {
    /// every point within this distance of the surface (mm) lies in a cell of the band
    pub reach: f64,
    /// edge of a cell, mm
    pub cell: f64,
    /// most bytes of cell lists kept; blocks beyond it are not kept (their queries use the tree)
    pub memory_limit: usize,
}

/// A cell's candidate triangle, with what bounds its distance from below at any point p of
/// the cell: g_t(p) >= g + u . (p - c) - |p - c|_1 / 254 (the tangent plane at the centre c,
/// with `g` rounded down and the gradient `u` stored to 1/127 in each component).
#[derive(Clone, Copy, Debug)]
struct Entry {
    triangle: u32,
    g: f32,
    u: [i8; 3],
}

/// Margin (mm, plus a relative part) for the rounding of the bound's float arithmetic.
const BOUND_MARGIN: f64 = 1e-6;

struct Block {
    /// cell k's triangles are entries[offsets[k]..offsets[k + 1]] (no offsets: no cell in the
    /// band)
    offsets: Box<[u32]>,
    entries: Box<[Entry]>,
}

impl Block {
    fn bytes(&self) -> usize {
        4 * self.offsets.len() + std::mem::size_of::<Entry>() * self.entries.len() + std::mem::size_of::<Block>()
    }
}

/// Counts of the band as built so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BandStats {
    pub blocks: usize,
    pub blocks_built: usize,
    /// blocks built but not kept for the memory limit
    pub blocks_over_budget: usize,
    /// cells of the built blocks within the band
    pub cells: usize,
    pub candidates: usize,
    pub max_candidates: usize,
    pub bytes: usize,
}

pub struct Band {
    o: BandOptions,
    origin: V,
    /// cells along x, y, z
    cells: [usize; 3],
    blocks_along: [usize; 3],
    blocks: Vec<OnceLock<Option<Block>>>,
    bytes: AtomicUsize,
}

impl Band {
    /// An empty band over the box `lo`..`hi` of the surface (blocks are built on use).
    pub fn new(lo: V, hi: V, o: BandOptions) -> Band {
        let pad = o.reach + o.cell;
        let origin = [lo[0] - pad, lo[1] - pad, lo[2] - pad];
        let cells: [usize; 3] = std::array::from_fn(|k| (((hi[k] - lo[k] + 2.0 * pad) / o.cell).ceil() as usize).max(1));
        let blocks_along = cells.map(|n| n.div_ceil(BLOCK));
        let count = blocks_along.iter().product();
        Band { o, origin, cells, blocks_along, blocks: (0..count).map(|_| OnceLock::new()).collect(), bytes: AtomicUsize::new(0) }
    }

    pub fn options(&self) -> BandOptions {
        self.o
    }

    /// The cell of `p`: (block, cell in block), or None outside the grid.
    #[inline(always)]
    fn locate(&self, p: V) -> Option<(usize, usize)> {
        let mut at = [0usize; 3];
        for k in 0..3 {
            let f = (p[k] - self.origin[k]) / self.o.cell;
            // NaN fails both
            if !(f >= 0.0 && f < self.cells[k] as f64) {
                return None;
            }
            at[k] = f as usize;
        }
        let b = ((at[2] / BLOCK) * self.blocks_along[1] + at[1] / BLOCK) * self.blocks_along[0] + at[0] / BLOCK;
        let c = ((at[2] % BLOCK) * BLOCK + at[1] % BLOCK) * BLOCK + at[0] % BLOCK;
        Some((b, c))
    }

    /// A key that orders points by their block and cell (those outside the grid last).
    pub fn order_key(&self, p: V) -> u64 {
        self.locate(p).map_or(u64::MAX, |(b, c)| (b * BLOCK * BLOCK * BLOCK + c) as u64)
    }

    /// The closest triangle to `p` (squared distance, triangle; the smallest squared distance,
    /// then the lowest triangle), or None when `p` is outside the band (or its block is over
    /// the memory budget).
    #[inline]
    pub fn closest(&self, tree: &TriangleTree, tris: &[Triangle], p: V) -> Option<(f64, u32)> {
        let (b, c) = self.locate(p)?;
        let block = self.blocks[b].get_or_init(|| self.keep(self.build(tree, tris, b))).as_ref()?;
        if block.offsets.is_empty() {
            return None;
        }
        let entries = &block.entries[block.offsets[c] as usize..block.offsets[c + 1] as usize];
        if entries.is_empty() {
            return None;
        }
        let centre = self.centre(b, c);
        let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
        let l1 = d[0].abs() + d[1].abs() + d[2].abs();
        let slack = l1 / 254.0 + BOUND_MARGIN;
        // the entries come by their distance from the centre: once that, less the most the
        // bound can fall over the offset (|u| <= 1 + 1/127, times |d| <= |d|_1), passes the
        // best, none of the rest can win
        let reach = l1 * (1.0 + 1.0 / 127.0) + slack;
        let mut best = (f64::INFINITY, u32::MAX);
        let mut best_distance = f64::INFINITY;
        for e in entries {
            let g = e.g as f64;
            if g - reach > best_distance * (1.0 + 1e-12) {
                break;
            }
            let below = g + (e.u[0] as f64 * d[0] + e.u[1] as f64 * d[1] + e.u[2] as f64 * d[2]) * (1.0 / 127.0) - slack - g * 1e-12;
            if below > best_distance * (1.0 + 1e-12) {
                continue;
            }
            let d2 = tris[e.triangle as usize].distance_squared(p);
            if d2 < best.0 || (d2 == best.0 && e.triangle < best.1) {
                best = (d2, e.triangle);
                best_distance = d2.sqrt();
            }
        }
        Some(best)
    }

    /// Builds every block now, in parallel.
    pub fn build_all(&self, tree: &TriangleTree, tris: &[Triangle]) {
        (0..self.blocks.len()).into_par_iter().for_each(|b| {
            self.blocks[b].get_or_init(|| self.keep(self.build(tree, tris, b)));
        });
    }

    /// The block, if the memory budget allows it.
    fn keep(&self, block: Block) -> Option<Block> {
        let bytes = block.bytes();
        let mut now = self.bytes.load(Ordering::Relaxed);
        loop {
            if now + bytes > self.o.memory_limit {
                return None;
            }
            match self.bytes.compare_exchange_weak(now, now + bytes, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => return Some(block),
                Err(seen) => now = seen,
            }
        }
    }

    fn centre(&self, b: usize, c: usize) -> V {
        let (bx, by, bz) = (b % self.blocks_along[0], (b / self.blocks_along[0]) % self.blocks_along[1], b / (self.blocks_along[0] * self.blocks_along[1]));
        let (cx, cy, cz) = (c % BLOCK, (c / BLOCK) % BLOCK, c / (BLOCK * BLOCK));
        let at = [bx * BLOCK + cx, by * BLOCK + cy, bz * BLOCK + cz];
        std::array::from_fn(|k| self.origin[k] + (at[k] as f64 + 0.5) * self.o.cell)
    }

    fn build(&self, tree: &TriangleTree, tris: &[Triangle], b: usize) -> Block {
        let mut offsets = Vec::with_capacity(BLOCK * BLOCK * BLOCK + 1);
        let mut ids: Vec<Entry> = Vec::new();
        offsets.push(0u32);
        let mut any = false;
        for c in 0..BLOCK * BLOCK * BLOCK {
            let centre = self.centre(b, c);
            let inside = (0..3).all(|k| centre[k] < self.origin[k] + self.cells[k] as f64 * self.o.cell);
            if inside {
                let before = ids.len();
                cell_candidates(tree, tris, centre, self.o.cell, self.o.reach, &mut ids);
                any |= ids.len() > before;
            }
            offsets.push(ids.len() as u32);
        }
        if !any {
            return Block { offsets: Box::new([]), entries: Box::new([]) };
        }
        Block { offsets: offsets.into_boxed_slice(), entries: ids.into_boxed_slice() }
    }

    /// What the blocks built so far hold.
    pub fn stats(&self) -> BandStats {
        let mut s = BandStats { blocks: self.blocks.len(), ..BandStats::default() };
        for b in &self.blocks {
            let Some(built) = b.get() else { continue };
            s.blocks_built += 1;
            let Some(block) = built else {
                s.blocks_over_budget += 1;
                continue;
            };
            s.bytes += block.bytes();
            for w in block.offsets.windows(2) {
                let n = (w[1] - w[0]) as usize;
                if n > 0 {
                    s.cells += 1;
                    s.candidates += n;
                    s.max_candidates = s.max_candidates.max(n);
                }
            }
        }
        s
    }
}

/// Appends to `out` the triangles that can be closest to some point of the cell of edge `h`
/// about `c`, if the cell comes within `reach` of the surface (nothing otherwise).
fn cell_candidates(tree: &TriangleTree, tris: &[Triangle], c: V, h: f64, reach: f64, out: &mut Vec<Entry>) {
    let r = h * 3f64.sqrt() / 2.0;
    let Some((d2, _)) = closest_by_tree(tree, tris, c, reach + r) else { return };
    let dc = d2.sqrt();
    if dc > reach + r {
        return;
    }
    // every triangle within dc + 2r of the centre, with its distance and foot there
    let gather = (dc + 2.0 * r) * (1.0 + 1e-9) + 1e-9;
    let mut near: Vec<(f64, u32, V)> = Vec::new();
    tree.within(c, gather, |leaf| {
        let (d2, foot, _) = tris[leaf as usize].project(c);
        let g = d2.sqrt();
        if g <= gather {
            near.push((g, leaf, foot));
        }
    });
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let half = h / 2.0;
    let corners: [V; 8] = std::array::from_fn(|k| {
        let s = |bit: usize| if k >> bit & 1 == 1 { half } else { -half };
        [c[0] + s(0), c[1] + s(1), c[2] + s(2)]
    });
    // the competitors' distances at the corners
    let rivals: Vec<[f64; 8]> = near.iter().take(COMPETITORS).map(|&(_, t, _)| corners.map(|k| tris[t as usize].distance_squared(k).sqrt())).collect();
    for &(g, t, foot) in &near {
        let u = if g > 1e-12 { [(c[0] - foot[0]) / g, (c[1] - foot[1]) / g, (c[2] - foot[2]) / g] } else { [0.0; 3] };
        let margin = 1e-9 * (1.0 + g);
        // the tangent plane of g_t at the centre, at each corner
        let below: [f64; 8] = std::array::from_fn(|k| g + u[0] * (corners[k][0] - c[0]) + u[1] * (corners[k][1] - c[1]) + u[2] * (corners[k][2] - c[2]) - margin);
        let beaten = rivals.iter().any(|rival| (0..8).all(|k| below[k] > rival[k]));
        if !beaten {
            // g rounded down to f32, the gradient to the nearest 1/127
            let mut g32 = g as f32;
            if g32 as f64 > g {
                g32 = f32::from_bits(g32.to_bits() - 1).max(0.0);
            }
            out.push(Entry { triangle: t, g: g32, u: u.map(|x| (x * 127.0).round().clamp(-127.0, 127.0) as i8) });
        }
    }
}
