//! Volume reconstruction: compounding tracked 2D frames into a 3D voxel grid.
//!
//! Two arithmetic paths share one interface: the default double-precision path
//! ([`clean_insert`]) and PLUS's fixed-point "FULL" path ([`plus_insert`]), which reproduces
//! the PLUS toolkit's reconstructions. See `Reconstructor` for the contract.

pub mod clean_insert;
pub mod fixed;
pub mod holes;
pub mod isosurface;
pub mod linear_runs;
pub mod nearest_runs;
pub mod options;
pub mod pixel;
pub mod plus_extent;
pub mod plus_insert;
pub mod plus_linear_runs;
pub mod plus_nearest_mean;
pub mod run_value;
pub mod slab;
mod span;
mod stick;
mod volume_view;

pub use holes::HoleFill;
pub use options::{Compounding, Fan, Grid, Interpolation, Options};
pub use pixel::Pixel;

use crate::error::{CoreError, Result};
use rayon::prelude::*;
use slab::Slab;

/// ``bytes`` in the largest binary unit that keeps the number at or above 1 ("512 B", "3.1 MiB").
pub fn human_bytes(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < units.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", units[unit])
    }
}

/// Default memory budget of a reconstruction (volume, accumulation and sums): 4 GiB.
pub const DEFAULT_MAX_BYTES: u64 = 4 << 30;

/// Bytes a reconstruction of `grid` allocates for `comps` components of `pixel_bytes` each.
pub fn required_bytes(grid: &Grid, opts: &Options, pixel_bytes: usize, comps: usize) -> u64 {
    let n = grid.dims.iter().map(|&d| d as u64).product::<u64>();
    let acc = if opts.plus_compatible { 2 } else { 4 };
    let sum = if !opts.plus_compatible && matches!(opts.compounding, Compounding::Mean | Compounding::Importance) {
        4 * comps as u64
    } else {
        0
    };
    n * (pixel_bytes as u64 * comps as u64 + acc + sum)
}

/// Accumulation buffer of either path.
pub enum Accumulation {
    /// PLUS: 256 per full-weight hit, saturating at 65535.
    Plus(Vec<u16>),
    /// Double-precision path: the total weight that reached each voxel (1 per nearest-
    /// neighbour hit, the trilinear fractions otherwise, times the importance for IMPORTANCE).
    Weight(Vec<f32>),
}

impl Accumulation {
    pub fn as_f32(&self) -> Vec<f32> {
        match self {
            Accumulation::Plus(a) => a.iter().map(|&v| v as f32).collect(),
            Accumulation::Weight(w) => w.clone(),
        }
    }
}

enum Rows {
    Plus(plus_insert::PlusRows),
    Clean(clean_insert::CleanRows),
}

/// Compounds frames of one size into a volume. Frames are inserted in call order; within a
/// frame, z-slabs of the volume are updated in parallel, each visiting the frame's pixels in
/// order, so the result is the same, bit for bit, for any number of threads.
pub struct Reconstructor<T: Pixel> {
    grid: Grid,
    opts: Options,
    width: usize,
    height: usize,
    comps: usize,
    importance: Option<Vec<u8>>,
    data: Vec<T>,
    acc: Accumulation,
    sum: Vec<f32>,
    rows: Rows,
    pool: rayon::ThreadPool,
    threads: usize,
    frames_inserted: u64,
    overflow: u64,
    /// voxel updates a frame makes at most: its pixels inside the masks, times 8 for trilinear
    work: usize,
    /// STICK scan buffers kept between hole fillings
    hole_scratch: holes::HoleScratch,
}

/// Frames making fewer voxel updates than this are inserted on the calling thread.
const PARALLEL_WORK: usize = 250_000;

/// Checks that `m` is an affine transform with an invertible linear part (it may carry the
/// pixel scale, as PLUS's ImageToProbe does).
pub fn check_affine(m: &[f64; 16], what: &str) -> Result<()> {
    if let Some(i) = m.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::new(format!("{what} has a non-finite element at [{}, {}]", i / 4, i % 4)));
    }
    if m[12] != 0.0 || m[13] != 0.0 || m[14] != 0.0 || (m[15] - 1.0).abs() > 1e-12 {
        return Err(CoreError::new(format!("{what} is not affine: its bottom row must be [0, 0, 0, 1]")));
    }
    let det =
        m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) + m[2] * (m[4] * m[9] - m[5] * m[8]);
    let scale = (0..3).map(|c| (m[c] * m[c] + m[4 + c] * m[4 + c] + m[8 + c] * m[8 + c]).sqrt()).product::<f64>();
    if !(det.abs() > 1e-9 * scale.max(f64::MIN_POSITIVE)) {
        return Err(CoreError::new(format!("{what} is singular (its image axes are degenerate)")));
    }
    Ok(())
}

impl<T: Pixel> Reconstructor<T> {
    /// A new, empty reconstruction. `importance` (one weight 0..255 per pixel) is required for
    /// IMPORTANCE compounding. `threads`: None for all cores. Refuses a volume larger than
    /// `max_bytes` before allocating anything.
    pub fn new(
        grid: Grid,
        opts: Options,
        width: usize,
        height: usize,
        comps: usize,
        importance: Option<Vec<u8>>,
        threads: Option<usize>,
        max_bytes: u64,
    ) -> Result<Self> {
        grid.check()?;
        opts.check()?;
        if width == 0 || height == 0 || comps == 0 {
            return Err(CoreError::new(format!(
                "frames must have at least one pixel and component, got {width} x {height} x {comps}"
            )));
        }
        if width > i32::MAX as usize / 4 || height > i32::MAX as usize / 4 {
            return Err(CoreError::new("frame size is too large"));
        }
        match (&importance, opts.compounding) {
            (None, Compounding::Importance) => {
                return Err(CoreError::new("IMPORTANCE compounding needs an importance mask"))
            }
            (Some(m), _) if m.len() != width * height => {
                return Err(CoreError::new(format!(
                    "importance mask must have one value per pixel ({width} x {height}), got {}",
                    m.len()
                )))
            }
            _ => {}
        }
        let need = required_bytes(&grid, &opts, std::mem::size_of::<T>(), comps);
        if need > max_bytes {
            return Err(CoreError::new(format!(
                "the volume of {} x {} x {} voxels at spacing {:?} mm needs {}, more than the budget of {}; \
                 use a coarser spacing, a smaller region (origin and dimensions) or raise max_bytes",
                grid.dims[0],
                grid.dims[1],
                grid.dims[2],
                grid.spacing,
                human_bytes(need),
                human_bytes(max_bytes)
            )));
        }
        let n = grid.voxels();
        let threads = threads.unwrap_or_else(rayon::current_num_threads).max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| CoreError::new(format!("cannot start {threads} threads: {e}")))?;
        let (acc, sum) = if opts.plus_compatible {
            (Accumulation::Plus(vec![0; n]), Vec::new())
        } else {
            let mean = matches!(opts.compounding, Compounding::Mean | Compounding::Importance);
            let sum = if mean { vec![0.0; n * comps] } else { Vec::new() };
            (Accumulation::Weight(vec![0.0; n]), sum)
        };
        // the clean masks also count the pixels a frame contributes (for the PLUS path too)
        let clean_rows = clean_insert::CleanRows::new(&opts, width, height);
        let work = clean_rows.pixels() * if opts.interpolation == Interpolation::Linear { 8 } else { 1 };
        let rows = if opts.plus_compatible {
            Rows::Plus(plus_insert::PlusRows::new(&opts, width, height))
        } else {
            Rows::Clean(clean_rows)
        };
        Ok(Reconstructor {
            grid,
            opts,
            width,
            height,
            comps,
            importance,
            data: vec![T::default(); n * comps],
            acc,
            sum,
            rows,
            pool,
            threads,
            frames_inserted: 0,
            overflow: 0,
            work,
            hole_scratch: holes::HoleScratch::default(),
        })
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    pub fn options(&self) -> &Options {
        &self.opts
    }

    pub fn frames_inserted(&self) -> u64 {
        self.frames_inserted
    }

    /// Voxels whose PLUS accumulation buffer saturated (PLUS-compatible path only).
    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// ImagePixel -> VolumeVoxel: inverse(grid) * ImageToReference * pixel spacing.
    fn index_matrix(&self, t: &[f64; 16]) -> [f64; 16] {
        let mut m = [0.0; 16];
        let ps = [self.opts.pixel_spacing[0], self.opts.pixel_spacing[1], 1.0];
        for r in 0..3 {
            for c in 0..3 {
                m[4 * r + c] = t[4 * r + c] * ps[c] / self.grid.spacing[r];
            }
            m[4 * r + 3] = (t[4 * r + 3] - self.grid.origin[r]) / self.grid.spacing[r];
        }
        m[15] = 1.0;
        m
    }

    /// Inserts one frame (`width * height * comps` values, row-major, MF orientation) placed by
    /// `image_to_reference` (row-major 4x4, image pixels times the pixel spacing to mm).
    pub fn insert(&mut self, frame: &[T], image_to_reference: &[f64; 16]) -> Result<()> {
        if frame.len() != self.width * self.height * self.comps {
            return Err(CoreError::new(format!(
                "frame must hold {} x {} x {} values, got {}",
                self.height,
                self.width,
                self.comps,
                frame.len()
            )));
        }
        check_affine(image_to_reference, "image_to_reference")?;
        let m = self.index_matrix(image_to_reference);
        let (nx, ny, nz) = (self.grid.dims[0], self.grid.dims[1], self.grid.dims[2]);
        // slabs of whole z planes over the planes this frame can reach: one for a single
        // thread or a small frame (waking the pool would cost more than it saves), two per
        // thread otherwise (balance)
        let (z0, z1) = frame_z_range(&m, self.width, self.height, nz);
        let tasks = if self.threads == 1 || self.work < PARALLEL_WORK { 1 } else { self.threads * 2 };
        let bounds: Vec<usize> = (0..=tasks).map(|k| z0 + (z1 - z0) * k / tasks).collect();
        let bounds: Vec<usize> =
            bounds.iter().enumerate().filter(|&(k, &b)| k == 0 || b > bounds[k - 1]).map(|(_, &b)| b).collect();
        let comps = self.comps;
        let (width, height) = (self.width, self.height);
        let importance = self.importance.as_deref();
        let opts = &self.opts;
        let rows = &self.rows;
        let overflow: u64 = match (&mut self.acc, rows) {
            (Accumulation::Plus(acc), Rows::Plus(plus_rows)) => {
                let plan = plus_insert::PlusFrame::new(&m, plus_rows, height, self.grid.dims);
                let mut slabs = make_slabs(&mut self.data, acc, &mut [], nx, ny, comps, &bounds);
                Self::run_slabs(&self.pool, &mut slabs, |s| {
                    plus_insert::insert(s, frame, importance, width, &plan, opts, nz as i32)
                });
                slabs.iter().map(|s| s.overflow).sum()
            }
            (Accumulation::Weight(acc), Rows::Clean(clean_rows)) => {
                let mut slabs = make_slabs(&mut self.data, acc, &mut self.sum, nx, ny, comps, &bounds);
                Self::run_slabs(&self.pool, &mut slabs, |s| {
                    clean_insert::insert(s, frame, importance, width, &m, clean_rows, opts, nz as i32)
                });
                0
            }
            _ => unreachable!("the accumulation and the rows are built for the same path"),
        };
        self.overflow += overflow;
        self.frames_inserted += 1;
        Ok(())
    }

    /// Runs `f` on every slab: in the pool, or on the calling thread for a single slab.
    fn run_slabs<S: Send>(pool: &rayon::ThreadPool, slabs: &mut [S], f: impl Fn(&mut S) + Sync + Send) {
        if slabs.len() <= 1 {
            slabs.iter_mut().for_each(f);
        } else {
            pool.install(|| slabs.par_iter_mut().for_each(&f));
        }
    }

    /// A copy of the accumulation buffer as it stands.
    pub fn accumulation(&self) -> Accumulation {
        match &self.acc {
            Accumulation::Plus(a) => Accumulation::Plus(a.clone()),
            Accumulation::Weight(w) => Accumulation::Weight(w.clone()),
        }
    }

    /// [`Reconstructor::accumulation`], copied in parallel pieces; ends with
    /// [`crate::CoreError::cancelled`] when a stop is asked for (a large volume's copy takes
    /// seconds on a machine that faults its pages in slowly).
    pub fn accumulation_cancellable(&self) -> Result<Accumulation> {
        Ok(match &self.acc {
            Accumulation::Plus(a) => Accumulation::Plus(self.pool.install(|| copy_cancellable(a))?),
            Accumulation::Weight(w) => Accumulation::Weight(self.pool.install(|| copy_cancellable(w))?),
        })
    }

    /// [`Reconstructor::snapshot`] that a stop request ends (see [`Reconstructor::accumulation_cancellable`]).
    pub fn snapshot_cancellable(&self) -> Result<(Vec<T>, Accumulation)> {
        let values = if self.sum.is_empty() {
            self.pool.install(|| copy_cancellable(&self.data))?
        } else {
            self.values_cancellable()?
        };
        Ok((values, self.accumulation_cancellable()?))
    }

    /// The volume as it stands: voxel values (x fastest, components interleaved) and the
    /// accumulation. MEAN / IMPORTANCE on the double-precision path divide the weighted sums
    /// here, rounding half away from zero for integer pixel types.
    pub fn snapshot(&self) -> (Vec<T>, Accumulation) {
        (self.values(), self.accumulation())
    }

    /// The voxel values as they stand (see [`Reconstructor::snapshot`]), without the
    /// accumulation; ends with [`crate::CoreError::cancelled`] when a stop is asked for.
    pub fn values_cancellable(&self) -> Result<Vec<T>> {
        if self.sum.is_empty() {
            return self.pool.install(|| copy_cancellable(&self.data));
        }
        let out = self.values_until(crate::cancel::requested);
        crate::cancel::check()?;
        Ok(out)
    }

    fn values(&self) -> Vec<T> {
        self.values_until(|| false)
    }

    /// The voxel values; chunks after `stop()` turns true are left at zero.
    fn values_until(&self, stop: impl Fn() -> bool + Sync) -> Vec<T> {
        if self.sum.is_empty() {
            return self.data.clone();
        }
        let Accumulation::Weight(w) = &self.acc else { unreachable!("sums exist only on the double path") };
        let comps = self.comps;
        let mut out = vec![T::default(); self.data.len()];
        self.pool.install(|| {
            out.par_chunks_mut(comps * 4096).zip(self.sum.par_chunks(comps * 4096)).zip(w.par_chunks(4096)).for_each(
                |((o, s), w)| {
                    if stop() {
                        return;
                    }
                    for (v, wv) in w.iter().enumerate() {
                        if *wv > 0.0 {
                            for c in 0..comps {
                                o[v * comps + c] = T::from_f64_round(s[v * comps + c] as f64 / *wv as f64);
                            }
                        }
                    }
                },
            );
        });
        out
    }

    /// Hole filling of the current volume (see [`holes::fill_holes`]); returns the filled
    /// values and how many holes no method could fill.
    pub fn fill_holes(&self, methods: &[HoleFill]) -> Result<(Vec<T>, usize)> {
        let dims = self.grid.dims;
        self.pool.install(|| match &self.acc {
            // the voxel values are the volume itself: no copy
            Accumulation::Plus(acc) => {
                holes::fill_holes_with(&self.data, acc, dims, self.comps, methods, &self.hole_scratch)
            }
            Accumulation::Weight(acc) if self.sum.is_empty() => {
                holes::fill_holes_with(&self.data, acc, dims, self.comps, methods, &self.hole_scratch)
            }
            Accumulation::Weight(acc) => {
                holes::fill_holes_with(&self.values_cancellable()?, acc, dims, self.comps, methods, &self.hole_scratch)
            }
        })
    }
}

/// A copy of `src` in parallel pieces, each skipped once a stop is asked for (then Err).
pub(crate) fn copy_cancellable<T: Copy + Default + Send + Sync>(src: &[T]) -> Result<Vec<T>> {
    crate::cancel::check()?;
    let mut out = vec![T::default(); src.len()];
    out.par_chunks_mut(1 << 16).zip(src.par_chunks(1 << 16)).for_each(|(o, s)| {
        if !crate::cancel::requested() {
            o.copy_from_slice(s);
        }
    });
    crate::cancel::check()?;
    Ok(out)
}

/// The z planes `z0..z1` a frame can reach through `m` (ImagePixel -> VolumeVoxel): its
/// position is affine in the pixel, so its extremes are at the frame's corners; two planes of
/// margin cover rounding, trilinear splatting's upper neighbour and PLUS's fixed point.
fn frame_z_range(m: &[f64; 16], width: usize, height: usize, nz: usize) -> (usize, usize) {
    let (u, v) = ((width - 1) as f64, (height - 1) as f64);
    let zs = [m[11], m[8] * u + m[11], m[9] * v + m[11], m[8] * u + m[9] * v + m[11]];
    let (lo, hi) = zs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &z| (a.min(z), b.max(z)));
    let z0 = (lo.floor() - 2.0).clamp(0.0, nz as f64) as usize;
    let z1 = (hi.floor() + 3.0).clamp(0.0, nz as f64) as usize;
    (z0, z1.max(z0))
}

/// Cuts planes `bounds[0]..bounds[last]` of the volume buffers into slabs between consecutive
/// bounds.
#[allow(clippy::too_many_arguments)]
fn make_slabs<'a, T: Pixel, A>(
    data: &'a mut [T],
    acc: &'a mut [A],
    sum: &'a mut [f32],
    nx: usize,
    ny: usize,
    comps: usize,
    bounds: &[usize],
) -> Vec<Slab<'a, T, A>> {
    let plane = nx * ny;
    let mut out = Vec::new();
    let Some(&first) = bounds.first() else { return out };
    let has_sum = !sum.is_empty();
    let (mut data, mut acc, mut sum) = (
        &mut data[first * plane * comps..],
        &mut acc[first * plane..],
        if has_sum { &mut sum[first * plane * comps..] } else { sum },
    );
    for w in bounds.windows(2) {
        let k = w[1] - w[0];
        let (d, dr) = std::mem::take(&mut data).split_at_mut(k * plane * comps);
        let (a, ar) = std::mem::take(&mut acc).split_at_mut(k * plane);
        let (s, sr) =
            if has_sum { std::mem::take(&mut sum).split_at_mut(k * plane * comps) } else { (&mut [][..], &mut [][..]) };
        out.push(Slab {
            z0: w[0] as i32,
            z1: w[1] as i32,
            nx: nx as i32,
            ny: ny as i32,
            comps,
            data: d,
            acc: a,
            sum: s,
            overflow: 0,
        });
        data = dr;
        acc = ar;
        sum = sr;
    }
    out
}

#[cfg(test)]
mod tests;
