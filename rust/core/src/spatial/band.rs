//! A narrow band around a surface for exact closest points in constant time.
//!
//! Space near the surface is cut into cubic cells; each cell within `reach` of the surface
//! keeps the short list of triangles that can be the closest one to some point of the cell.
//! A query is one cell lookup, the candidates' lower bounds eight at a time (f32 lanes, AVX2
//! where the CPU has it) and an exact test of those a bound cannot rule out, nearest to the
//! cell's centre first; points outside the band go to the tree (`tree`). Both give the same
//! answer bit for bit: the same exact test (`Triangle::project`, or `project_within`, its
//! bits or a proof that the triangle is farther) and the same rule (the smallest squared
//! distance, then the lowest triangle number). A query can also certify a radius within
//! which its answer holds (`Found::clear`), which spares later queries nearby the search
//! (`SurfaceModel::closest_hinted`).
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
//! Cells are grouped in blocks of 8 x 8 x 8, built all at once in parallel (`build_all`) or as
//! queries need them, and kept; memory is bounded by a budget beyond which blocks are not kept
//! and their queries go to the tree (the same answers, more slowly). A block costs about as
//! much to build as a few thousand queries by the tree, so with `build_after` a block is
//! built only once that many queries have asked for it (until then the tree answers them), by
//! a thread of the band's own in the background: no query waits for a block, and a block asked
//! for a handful of times, by one call, is never built. With `build_after` 0 the first query to
//! reach a block builds it and waits for it.

use super::tree::TriangleTree;
use super::triangle::{Location, Triangle};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};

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
    /// queries of a block the tree answers before the block is built in the background (0: the
    /// first query builds it and waits)
    pub build_after: u32,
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

/// Candidates bounded at once (eight f32 lanes: one AVX2 register).
const LANES: usize = 8;

/// Eight of a cell's candidates by field, in the order of their distance from the centre
/// (lanes past the cell's last candidate have a NaN `g`, which no bound passes).
#[derive(Clone, Copy, Debug)]
struct Group {
    g: [f32; LANES],
    u: [[i8; LANES]; 3],
    triangle: [u32; LANES],
}

impl Group {
    fn of(entries: &[Entry]) -> Group {
        let mut out = Group { g: [f32::NAN; LANES], u: [[0; LANES]; 3], triangle: [0; LANES] };
        for (k, e) in entries.iter().enumerate() {
            out.g[k] = e.g;
            out.triangle[k] = e.triangle;
            for a in 0..3 {
                out.u[a][k] = e.u[a];
            }
        }
        out
    }
}

struct Block {
    /// cell k's candidates are groups[offsets[k]..offsets[k + 1]] (no offsets: no cell in the
    /// band)
    offsets: Box<[u32]>,
    groups: Box<[Group]>,
}

impl Block {
    fn bytes(&self) -> usize {
        4 * self.offsets.len() + std::mem::size_of::<Group>() * self.groups.len() + std::mem::size_of::<Block>()
    }
}

/// The group's bounds at the offset `d` (divided by 127) from the cell's centre, lowered by
/// `lift` and by 1e-5 of `g`: more than the rounding of the f32 arithmetic.
#[inline(always)]
fn bounds(group: &Group, d: [f32; 3], lift: f32) -> [f32; LANES] {
    std::array::from_fn(|k| {
        group.g[k] * (1.0 - 1e-5)
            + (group.u[0][k] as f32 * d[0] + group.u[1][k] as f32 * d[1] + group.u[2][k] as f32 * d[2])
            - lift
    })
}

/// The lanes whose bound is at most `t`, as bits.
#[inline(always)]
fn lanes_at_most(below: &[f32; LANES], t: f32) -> u32 {
    let mut m = 0u32;
    for k in 0..LANES {
        m |= ((below[k] <= t) as u32) << k;
    }
    m
}

/// `bounds` eight lanes at once (fused multiply-adds: other roundings, well within the lift).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn bounds_avx2(group: &Group, d: [f32; 3], lift: f32) -> [f32; LANES] {
    use std::arch::x86_64::*;
    let u = |a: usize| unsafe {
        _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(group.u[a].as_ptr() as *const __m128i)))
    };
    unsafe {
        let mut s = _mm256_mul_ps(u(0), _mm256_set1_ps(d[0]));
        s = _mm256_fmadd_ps(u(1), _mm256_set1_ps(d[1]), s);
        s = _mm256_fmadd_ps(u(2), _mm256_set1_ps(d[2]), s);
        let below = _mm256_sub_ps(
            _mm256_fmadd_ps(_mm256_loadu_ps(group.g.as_ptr()), _mm256_set1_ps(1.0 - 1e-5), s),
            _mm256_set1_ps(lift),
        );
        let mut out = [0f32; LANES];
        _mm256_storeu_ps(out.as_mut_ptr(), below);
        out
    }
}

/// `lanes_at_most` eight lanes at once.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn lanes_at_most_avx2(below: &[f32; LANES], t: f32) -> u32 {
    use std::arch::x86_64::*;
    unsafe {
        _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_loadu_ps(below.as_ptr()), _mm256_set1_ps(t))) as u32
    }
}

/// `bounds`, with AVX2 when asked.
#[inline(always)]
fn group_bounds<const AVX2: bool>(group: &Group, d: [f32; 3], lift: f32) -> [f32; LANES] {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: AVX2 is asked for only by `scan_avx2`, which runs only where the CPU has it
        return unsafe { bounds_avx2(group, d, lift) };
    }
    bounds(group, d, lift)
}

/// `lanes_at_most`, with AVX2 when asked.
#[inline(always)]
fn group_at_most<const AVX2: bool>(below: &[f32; LANES], t: f32) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: as for `group_bounds`
        return unsafe { lanes_at_most_avx2(below, t) };
    }
    lanes_at_most(below, t)
}

/// `least_untested`, with AVX2 when asked.
#[inline(always)]
fn group_least_untested<const AVX2: bool>(below: &[f32; LANES], tested: u32) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: as for `group_bounds`
        return unsafe { least_untested_avx2(below, tested) };
    }
    least_untested(below, tested)
}

/// `least_untested` eight lanes at once (MINPS keeps its second operand where the first is
/// NaN, so the NaN lanes drop out).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn least_untested_avx2(below: &[f32; LANES], tested: u32) -> f32 {
    use std::arch::x86_64::*;
    unsafe {
        let bits = _mm256_and_si256(_mm256_set1_epi32(tested as i32), _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128));
        let untested = _mm256_castsi256_ps(_mm256_cmpeq_epi32(bits, _mm256_setzero_si256()));
        let inf = _mm256_set1_ps(f32::INFINITY);
        let v = _mm256_blendv_ps(inf, _mm256_loadu_ps(below.as_ptr()), untested);
        let m = _mm256_min_ps(v, inf);
        let m = _mm_min_ps(_mm256_castps256_ps128(m), _mm256_extractf128_ps::<1>(m));
        let m = _mm_min_ps(m, _mm_movehl_ps(m, m));
        let m = _mm_min_ss(m, _mm_shuffle_ps::<1>(m, m));
        _mm_cvtss_f32(m)
    }
}

/// An f32 at least `x` (mm, >= 0), for comparing the f32 bounds with.
#[inline(always)]
fn above(x: f64) -> f32 {
    (x * (1.0 + 1e-6)) as f32 * (1.0 + 1e-6)
}

/// What a band query found: the closest triangle's squared distance, number, foot and where
/// that lies, and with `certify` a radius about the query within which (in the same cell)
/// that triangle stays the closest (0 without).
#[derive(Clone, Copy, Debug)]
pub struct Found {
    pub d2: f64,
    pub part: u32,
    pub foot: V,
    pub at: Location,
    pub clear: f64,
}

/// The smallest bound of the lanes not in `tested` (NaN lanes aside), infinite for none.
#[inline(always)]
fn least_untested(below: &[f32; LANES], tested: u32) -> f32 {
    let mut m = f32::INFINITY;
    for k in 0..LANES {
        let v = if tested >> k & 1 == 1 { f32::INFINITY } else { below[k] };
        m = if v < m { v } else { m };
    }
    m
}

/// The closest of a cell's candidates to `p` (`d` = `p` less the cell's centre). The bounds
/// are taken eight at a time in f32, lowered by more than their rounding, so that no candidate
/// the f64 bound would keep is passed over; the exact test decides.
///
/// With CERTIFY, the radius within which the answer stays: every other candidate's distance
/// is at least its exact distance here (when tested) or its bound, less how far the point
/// moves (exact distances are 1-Lipschitz; the bounds, tangent planes with gradients of at
/// most 1 + 1/127 per component plus |.|_1 / 254, fall by at most 1.76 times the move), and
/// the winner's rises by at most the move: it stays strictly closest while the point moves
/// less than (next exact - best) / 2 and (next bound - best) / 2.77.
///
/// `seed`: a triangle already known and its `project` answer, the best so far (a candidate
/// farther than it is passed over); the answer is the same as without it when the seed is the
/// closest or a triangle of the surface (every closer one is among the candidates).
#[inline(always)]
fn scan<const AVX2: bool, const CERTIFY: bool, const SEEDED: bool>(
    groups: &[Group],
    tris: &[Triangle],
    p: V,
    d: V,
    seed: Option<&Found>,
) -> Found {
    let l1 = d[0].abs() + d[1].abs() + d[2].abs();
    let slack = l1 / 254.0 + BOUND_MARGIN;
    // the candidates come by their distance from the centre: once that, less the most the
    // bound can fall over the offset (|u| <= 1 + 1/127, times |d| <= |d|_1), passes the best,
    // none of the rest can win
    let reach = l1 * (1.0 + 1.0 / 127.0) + slack;
    // the f32 bound: lower than the f64 one by more than its rounding (< 1e-6 (g + |d|_1))
    let lift = (slack + 1e-5 * (1.0 + l1)) as f32;
    let d32 = d.map(|x| (x / 127.0) as f32);
    let mut best = seed.map_or((f64::INFINITY, u32::MAX, p, Location::Face), |s| (s.d2, s.part, s.foot, s.at));
    let mut best_distance = best.0.sqrt();
    let (mut exact_rest, mut bound_rest) = (f64::INFINITY, f64::INFINITY);
    for group in groups {
        if group.g[0] as f64 - reach > best_distance * (1.0 + 1e-12) {
            if CERTIFY {
                bound_rest = bound_rest.min(group.g[0] as f64 - reach);
            }
            break;
        }
        let below = group_bounds::<AVX2>(group, d32, lift);
        let mut lanes = group_at_most::<AVX2>(&below, above(best_distance));
        let mut tested = 0u32;
        while lanes != 0 {
            // the lane of the lowest bound first: the likeliest winner, whose distance then
            // rules out the most of the rest
            let k = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            tested |= 1 << k;
            let t = group.triangle[k];
            if SEEDED && t == best.1 {
                // the seed itself
                continue;
            }
            match tris[t as usize].project_within(p, best.0) {
                Err(bound) => {
                    if CERTIFY {
                        bound_rest = bound_rest.min(bound.sqrt());
                    }
                }
                Ok((d2, foot, at)) => {
                    if d2 < best.0 || (d2 == best.0 && t < best.1) {
                        if CERTIFY {
                            exact_rest = exact_rest.min(best_distance);
                        }
                        best = (d2, t, foot, at);
                        best_distance = d2.sqrt();
                        lanes &= group_at_most::<AVX2>(&below, above(best_distance));
                    } else if CERTIFY {
                        exact_rest = exact_rest.min(d2.sqrt());
                    }
                }
            }
        }
        if CERTIFY {
            bound_rest = bound_rest.min(group_least_untested::<AVX2>(&below, tested) as f64);
        }
    }
    let clear = if CERTIFY {
        (((exact_rest - best_distance) / 2.0).min((bound_rest - best_distance) / 2.77) * (1.0 - 1e-9) - 1e-10).max(0.0)
    } else {
        0.0
    };
    Found { d2: best.0, part: best.1, foot: best.2, at: best.3, clear }
}

/// `scan` with AVX2 when `avx2` (which the caller has checked the CPU for).
#[inline(always)]
fn scan_at<const CERTIFY: bool>(
    groups: &[Group],
    tris: &[Triangle],
    p: V,
    d: V,
    avx2: bool,
    seed: Option<&Found>,
) -> Found {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is true only below the level the CPU has
        return unsafe {
            match seed {
                Some(_) => scan_avx2::<CERTIFY, true>(groups, tris, p, d, seed),
                None => scan_avx2::<CERTIFY, false>(groups, tris, p, d, None),
            }
        };
    }
    let _ = avx2;
    match seed {
        Some(_) => scan::<false, CERTIFY, true>(groups, tris, p, d, seed),
        None => scan::<false, CERTIFY, false>(groups, tris, p, d, None),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn scan_avx2<const CERTIFY: bool, const SEEDED: bool>(
    groups: &[Group],
    tris: &[Triangle],
    p: V,
    d: V,
    seed: Option<&Found>,
) -> Found {
    scan::<true, CERTIFY, SEEDED>(groups, tris, p, d, seed)
}

/// Starts loading the cache line of `x` (nothing where the CPU has no prefetch).
#[inline(always)]
pub fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults, and the pointer is a valid reference
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(x as *const T as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Starts loading every cache line of `x`.
#[inline(always)]
pub fn prefetch_bytes<T>(x: &T) {
    let start = x as *const T as *const u8;
    let mut at = 0;
    while at < std::mem::size_of::<T>() {
        // SAFETY: within the object
        prefetch(unsafe { &*start.add(at) });
        at += 64;
    }
}

/// A point's cell: its block, its number in the block and its place along each axis.
#[derive(Clone, Copy, Debug)]
pub struct Spot {
    block: usize,
    cell: usize,
    at: [usize; 3],
}

impl Spot {
    /// The cell's key (`Band::order_key`).
    #[inline(always)]
    pub fn key(&self) -> u64 {
        (self.block * BLOCK * BLOCK * BLOCK + self.cell) as u64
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

/// The band: its grid and blocks, shared with its builder thread.
pub struct Band {
    inner: Arc<Grid>,
}

/// What a band holds (its methods are the band's).
pub struct Grid {
    o: BandOptions,
    origin: V,
    /// cells along x, y, z
    cells: [usize; 3],
    inverse_cell: f64,
    blocks_along: [usize; 3],
    blocks: Vec<OnceLock<Option<Block>>>,
    /// queries of each unbuilt block answered by the tree
    asks: Vec<AtomicU32>,
    bytes: AtomicUsize,
    tree: Arc<TriangleTree>,
    tris: Arc<Vec<Triangle>>,
    /// blocks asked for `build_after` times, waiting for the builder, and whether it runs
    queue: Mutex<Vec<usize>>,
    building: AtomicBool,
    /// the process whose builder thread `building` speaks of
    builder_process: AtomicU32,
}

impl std::ops::Deref for Band {
    type Target = Grid;
    fn deref(&self) -> &Grid {
        &self.inner
    }
}

impl Band {
    /// An empty band over the box `lo`..`hi` of the triangles `tris` (with their tree); blocks
    /// are built as queries need them, or by `build_all`.
    pub fn new(tree: Arc<TriangleTree>, tris: Arc<Vec<Triangle>>, lo: V, hi: V, o: BandOptions) -> Band {
        let pad = o.reach + o.cell;
        let origin = [lo[0] - pad, lo[1] - pad, lo[2] - pad];
        let cells: [usize; 3] =
            std::array::from_fn(|k| (((hi[k] - lo[k] + 2.0 * pad) / o.cell).ceil() as usize).max(1));
        let blocks_along = cells.map(|n| n.div_ceil(BLOCK));
        let count = blocks_along.iter().product();
        let grid = Grid {
            o,
            origin,
            cells,
            inverse_cell: 1.0 / o.cell,
            blocks_along,
            blocks: (0..count).map(|_| OnceLock::new()).collect(),
            asks: (0..count).map(|_| AtomicU32::new(0)).collect(),
            bytes: AtomicUsize::new(0),
            tree,
            tris,
            queue: Mutex::new(Vec::new()),
            building: AtomicBool::new(false),
            builder_process: AtomicU32::new(0),
        };
        Band { inner: Arc::new(grid) }
    }

    /// Counts a query of the unbuilt block `b` and, at the `build_after`th, hands the block to
    /// the builder thread (started when none runs; it ends when no block waits, or when the
    /// band is dropped).
    fn asked(&self, b: usize) {
        if self.asks[b].fetch_add(1, Ordering::Relaxed) + 1 != self.o.build_after {
            return;
        }
        // never waits on the lock: a process forked while the builder held it has it held for
        // good (the block is then counted again from zero, its queries answered by the tree)
        match self.queue.try_lock() {
            Ok(mut queue) => queue.push(b),
            Err(std::sync::TryLockError::Poisoned(e)) => e.into_inner().push(b),
            Err(std::sync::TryLockError::WouldBlock) => {
                self.asks[b].store(0, Ordering::Relaxed);
                return;
            }
        }
        // a builder runs, unless it was another process's (this one forked from it)
        let me = std::process::id();
        if self.building.swap(true, Ordering::AcqRel) && self.builder_process.load(Ordering::Acquire) == me {
            return;
        }
        self.builder_process.store(me, Ordering::Release);
        let band = Arc::downgrade(&self.inner);
        let started = std::thread::Builder::new().name("echovox-band".into()).spawn(move || Grid::build_queued(band));
        if started.is_err() {
            // no thread to be had: the blocks wait for the next query that reaches the count
            self.building.store(false, Ordering::Release);
            if let Ok(mut queue) = self.queue.try_lock() {
                for b in std::mem::take(&mut *queue) {
                    self.asks[b].store(0, Ordering::Relaxed);
                }
            }
        }
    }

    /// The closest triangle to `p` (the smallest squared distance, then the lowest triangle),
    /// or None when `p` is outside the band (or its block is over the memory budget). With
    /// CERTIFY, `Found::clear` says how far `p` may move within the cell before the answer
    /// could change.
    #[inline]
    pub fn closest<const CERTIFY: bool>(&self, p: V) -> Option<Found> {
        self.closest_in::<CERTIFY>(&self.spot(p)?, p)
    }

    /// `closest` for a `p` whose cell is `spot`.
    #[inline]
    pub fn closest_in<const CERTIFY: bool>(&self, spot: &Spot, p: V) -> Option<Found> {
        self.closest_at_level::<CERTIFY>(spot, p, crate::simd::level() >= crate::simd::Level::Avx2, None)
    }

    /// `closest_in` (the same answer, no certificate) when `seed`, a triangle of the surface
    /// with its `Triangle::project` answer for `p`, is known: the candidates farther than it are
    /// passed over, so checking that it is the closest costs less than finding it.
    #[inline]
    pub fn closest_seeded(&self, spot: &Spot, p: V, seed: &Found) -> Option<Found> {
        self.closest_at_level::<false>(spot, p, crate::simd::level() >= crate::simd::Level::Avx2, Some(seed))
    }

    /// `closest_in` with AVX2 or not (`avx2` only where the CPU has it).
    #[inline(always)]
    fn closest_at_level<const CERTIFY: bool>(
        &self,
        spot: &Spot,
        p: V,
        avx2: bool,
        seed: Option<&Found>,
    ) -> Option<Found> {
        let (b, c) = (spot.block, spot.cell);
        let block = match self.blocks[b].get() {
            Some(built) => built.as_ref()?,
            None if self.o.build_after == 0 => self.fill(b).as_ref()?,
            None => {
                self.asked(b);
                return None;
            }
        };
        if block.offsets.is_empty() {
            return None;
        }
        let groups = &block.groups[block.offsets[c] as usize..block.offsets[c + 1] as usize];
        if groups.is_empty() {
            return None;
        }
        let centre = self.centre_of(spot.at);
        let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
        Some(scan_at::<CERTIFY>(groups, &self.tris, p, d, avx2, seed))
    }

    /// `closest` by the portable loops and, where the CPU has it, by AVX2 (for tests: the
    /// answers must be the same bits; the process's level is left alone).
    #[cfg(test)]
    pub(crate) fn closest_both_ways<const CERTIFY: bool>(&self, p: V) -> (Option<Found>, Option<Found>) {
        let Some(spot) = self.spot(p) else { return (None, None) };
        let avx2 = crate::simd::best() >= crate::simd::Level::Avx2;
        (
            self.closest_at_level::<CERTIFY>(&spot, p, false, None),
            self.closest_at_level::<CERTIFY>(&spot, p, avx2, None),
        )
    }

    /// The builder's queue, held (for tests: a lock that another thread, or a forked-away one,
    /// holds).
    #[cfg(test)]
    pub(crate) fn hold_queue(&self) -> std::sync::MutexGuard<'_, Vec<usize>> {
        self.queue.lock().unwrap()
    }

    /// Builds every block now, in parallel.
    pub fn build_all(&self) {
        (0..self.blocks.len()).into_par_iter().for_each(|b| {
            if !crate::cancel::requested() {
                // a block left unbuilt by a stop request is built when queries need it
                self.fill(b);
            }
        });
    }
}

impl Grid {
    /// The builder thread: the queued blocks, newest first, while the band lives.
    fn build_queued(band: Weak<Grid>) {
        loop {
            let Some(grid) = band.upgrade() else { return };
            let next = grid.queue.lock().unwrap_or_else(|e| e.into_inner()).pop();
            match next {
                Some(b) => {
                    grid.fill(b);
                }
                None => {
                    grid.building.store(false, Ordering::Release);
                    // a block queued after the pop and before the store finds the flag still
                    // set: take it up, unless another builder has started since
                    let waiting = !grid.queue.lock().unwrap_or_else(|e| e.into_inner()).is_empty();
                    if !waiting || grid.building.swap(true, Ordering::AcqRel) {
                        return;
                    }
                }
            }
        }
    }

    /// The block `b`, built now if no one has (waiting for whoever builds it).
    fn fill(&self, b: usize) -> &Option<Block> {
        self.blocks[b].get_or_init(|| self.keep(self.build(b)))
    }

    pub fn options(&self) -> BandOptions {
        self.o
    }

    /// The cell of `p`: (block, cell in block, the cell along each axis), or None outside
    /// the grid.
    #[inline(always)]
    fn locate(&self, p: V) -> Option<(usize, usize, [usize; 3])> {
        let mut at = [0usize; 3];
        for k in 0..3 {
            // times the inverse: a point within rounding of a cell's face may land in the
            // neighbour, whose lists hold for it too (they were chosen with margins far wider)
            let f = (p[k] - self.origin[k]) * self.inverse_cell;
            // NaN fails both
            if !(f >= 0.0 && f < self.cells[k] as f64) {
                return None;
            }
            // SAFETY: f is finite, >= 0 and below a cell count
            at[k] = unsafe { f.to_int_unchecked::<u32>() } as usize;
        }
        let b = ((at[2] / BLOCK) * self.blocks_along[1] + at[1] / BLOCK) * self.blocks_along[0] + at[0] / BLOCK;
        let c = ((at[2] % BLOCK) * BLOCK + at[1] % BLOCK) * BLOCK + at[0] % BLOCK;
        Some((b, c, at))
    }

    /// The centre of the cell `at` (along each axis).
    #[inline(always)]
    fn centre_of(&self, at: [usize; 3]) -> V {
        std::array::from_fn(|k| self.origin[k] + (at[k] as f64 + 0.5) * self.o.cell)
    }

    /// A key that orders points by their block and cell (those outside the grid last, all
    /// with the one key past every cell's).
    pub fn order_key(&self, p: V) -> u64 {
        self.spot(p).map_or((self.blocks.len() * BLOCK * BLOCK * BLOCK) as u64, |s| s.key())
    }

    /// The cell of `p`, or None outside the grid.
    #[inline(always)]
    pub fn spot(&self, p: V) -> Option<Spot> {
        self.locate(p).map(|(block, cell, at)| Spot { block, cell, at })
    }

    /// Starts loading the list offsets of `spot`'s block (the first read of a query there),
    /// when the block is built.
    #[inline]
    pub fn prefetch_offsets(&self, spot: &Spot) {
        if let Some(Some(block)) = self.blocks[spot.block].get() {
            if let Some(o) = block.offsets.get(spot.cell) {
                prefetch(o);
            }
        }
    }

    /// Starts loading `spot`'s first candidates (when its offsets are in, or soon).
    #[inline]
    pub fn prefetch_candidates(&self, spot: &Spot) {
        if let Some(Some(block)) = self.blocks[spot.block].get() {
            if let (Some(&a), Some(&b)) = (block.offsets.get(spot.cell), block.offsets.get(spot.cell + 1)) {
                for g in &block.groups[a as usize..(b as usize).min(a as usize + 2)] {
                    prefetch_bytes(g);
                }
            }
        }
    }

    /// The first candidate of `spot`'s cell (the nearest to its centre, usually the closest),
    /// when the block is built: for prefetching its triangle.
    #[inline]
    pub fn first_candidate(&self, spot: &Spot) -> Option<u32> {
        let block = self.blocks[spot.block].get()?.as_ref()?;
        let a = *block.offsets.get(spot.cell)?;
        (a < *block.offsets.get(spot.cell + 1)?).then(|| block.groups[a as usize].triangle[0])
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
        let (bx, by, bz) = (
            b % self.blocks_along[0],
            (b / self.blocks_along[0]) % self.blocks_along[1],
            b / (self.blocks_along[0] * self.blocks_along[1]),
        );
        let (cx, cy, cz) = (c % BLOCK, (c / BLOCK) % BLOCK, c / (BLOCK * BLOCK));
        self.centre_of([bx * BLOCK + cx, by * BLOCK + cy, bz * BLOCK + cz])
    }

    fn build(&self, b: usize) -> Block {
        let mut offsets = Vec::with_capacity(BLOCK * BLOCK * BLOCK + 1);
        let mut groups: Vec<Group> = Vec::new();
        let mut ids: Vec<Entry> = Vec::new();
        offsets.push(0u32);
        let mut any = false;
        for c in 0..BLOCK * BLOCK * BLOCK {
            let centre = self.centre(b, c);
            let inside = (0..3).all(|k| centre[k] < self.origin[k] + self.cells[k] as f64 * self.o.cell);
            if inside {
                ids.clear();
                cell_candidates(&self.tree, &self.tris, centre, self.o.cell, self.o.reach, &mut ids);
                any |= !ids.is_empty();
                groups.extend(ids.chunks(LANES).map(Group::of));
            }
            offsets.push(groups.len() as u32);
        }
        if !any {
            return Block { offsets: Box::new([]), groups: Box::new([]) };
        }
        Block { offsets: offsets.into_boxed_slice(), groups: groups.into_boxed_slice() }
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
                let n: usize = block.groups[w[0] as usize..w[1] as usize]
                    .iter()
                    .map(|g| g.g.iter().filter(|x| !x.is_nan()).count())
                    .sum();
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
    let rivals: Vec<[f64; 8]> = near
        .iter()
        .take(COMPETITORS)
        .map(|&(_, t, _)| corners.map(|k| tris[t as usize].distance_squared(k).sqrt()))
        .collect();
    for &(g, t, foot) in &near {
        let u = if g > 1e-12 { [(c[0] - foot[0]) / g, (c[1] - foot[1]) / g, (c[2] - foot[2]) / g] } else { [0.0; 3] };
        let margin = 1e-9 * (1.0 + g);
        // the tangent plane of g_t at the centre, at each corner
        let below: [f64; 8] = std::array::from_fn(|k| {
            g + u[0] * (corners[k][0] - c[0]) + u[1] * (corners[k][1] - c[1]) + u[2] * (corners[k][2] - c[2]) - margin
        });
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
