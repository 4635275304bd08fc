//! Weighted point-to-plane ICP of a few measured points against a surface model.
//!
//! Each iteration pairs every point (moved by the current pose) with its closest point on the
//! surface and the smooth normal there (the triangle's corner normals interpolated at that
//! point: the tangent plane of the smooth bone the mesh samples), or with its nearest vertex and that
//! vertex's pseudo-normal, keeps the pairs within
//! `max_distance` (and, with trimming, the best fraction of them), weighs them by the given
//! weights times the robust kernel's IRLS weight, and takes one Gauss–Newton step on the 6x6
//! normal equations of the point-to-plane residuals `n . (q - c)`. The step is solved in a
//! frame centred at the points' weighted centroid with rotations scaled by their RMS radius
//! (so that rotation and translation are commensurate), with Levenberg damping when the
//! equations are ill-conditioned; it is applied as an exact rotation (Rodrigues) about the
//! centroid, so the pose stays orthonormal, and halved while it raises the robust cost with the
//! new pairs by more than the facets' ripple (pairs change with the pose; a full step can
//! overshoot and cycle between them, and a strictly descending one stops in the ripples).
//! Weights enter the equations once.

use crate::error::{CoreError, Result};
use crate::geometry::{rigidity_defect, transform_point, RIGID_TOLERANCE};
use crate::spatial::band::Spot;
use crate::spatial::surface::{Hint, SurfaceModel};
use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3, Vector6};
use rayon::prelude::*;

type V = [f64; 3];

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    L2,
    Huber,
    Tukey,
    Cauchy,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Correspondence {
    /// the exact closest point on the triangles
    Mesh,
    /// the nearest vertex (faster, approximate)
    Vertex,
    /// the exact closest point at the result, walked to between iterations: each point's
    /// closest point is followed across the mesh's edges from the triangle of its last one
    /// (`SurfaceModel::pair_walked`), and when ICP stops, every point is paired exactly; where
    /// any pair differs ICP goes on from there with exact pairs, so the result is always one
    /// exact ICP could stop at
    Walk,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpOptions {
    pub max_iterations: usize,
    pub max_distance: f64,
    pub kernel: Kernel,
    pub kernel_scale: f64,
    pub trim_fraction: f64,
    pub correspondence: Correspondence,
    /// stop when a step moves (or the next would move) the points by less than this (mm),
    /// rotation included
    pub tolerance: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        IcpOptions {
            max_iterations: 30,
            max_distance: 10.0,
            kernel: Kernel::L2,
            kernel_scale: 1.0,
            trim_fraction: 0.0,
            correspondence: Correspondence::Mesh,
            tolerance: 1e-6,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    Converged,
    MaxIterations,
    TooFewCorrespondences,
    Degenerate,
}

#[derive(Clone, Debug, PartialEq)]
pub struct IcpResult {
    /// 4x4 row-major PointsToModel
    pub transform: [f64; 16],
    pub iterations: usize,
    pub stop: Stop,
    /// weighted RMS of the point-to-plane residuals of the inliers at the final pose
    pub rms_plane: f64,
    /// weighted RMS of the true point-to-surface distances of the inliers at the final pose
    pub rms_surface: f64,
    pub inliers: Vec<bool>,
    /// of the normal equations in the centred, scaled frame at the last step
    pub condition: f64,
    /// their weakest direction: (rotation axis, translation), unit in the scaled frame
    pub weakest: [f64; 6],
}

/// Clouds of at least this many points are paired in parallel.
const PARALLEL: usize = 512;
/// Fewest correspondences for the 6 unknowns.
const MIN_PAIRS: usize = 6;
/// A step may raise the cost by this fraction and still be taken whole: the mesh's facets make
/// ripples of about this size in the cost, with shallow minima of their own along weakly
/// constrained directions (0.1–1 degree apart for 25 points on a tibia) that a strictly
/// descending step would stop in.
const RIPPLE: f64 = 1e-3;
/// With walked pairs, a step moving the points by less than this many tolerances pairs them
/// exactly: ICP is likely to stop there, and its pairs then need no check (10 measured the
/// fastest on benches/band.py's swinging tibia, against 1, 3, 30, 100 and every step).
const NEARLY_CONVERGED: f64 = 10.0;
/// Condition number above which the step is damped (and a tracker calls the frame degenerate).
pub const ILL: f64 = 1e8;

/// What ICP works in, kept by a caller that runs it frame after frame (a tracker) so that no
/// call allocates it again; `Default` for one call. Only speed depends on what it held before.
#[derive(Default)]
pub(crate) struct Scratch {
    pairs: Pairs,
    next: Pairs,
    used: Vec<usize>,
}

#[derive(Default)]
struct Pairs {
    q: Vec<Vector3<f64>>,
    c: Vec<Vector3<f64>>,
    n: Vec<Vector3<f64>>,
    w: Vec<f64>,
    inlier: Vec<bool>,
    /// distance of each paired point from its pair (to the surface itself for mesh pairs)
    dist: Vec<f64>,
    /// each point's triangle (the surface model's order, `u32::MAX` for none) for walked pairs
    parts: Vec<u32>,
    /// scratch for prefetching: the points moved, and their band cells
    moved: Vec<[f64; 3]>,
    spots: Vec<Option<Spot>>,
    /// scratch: the points left out (not finite, or of weight 0)
    skip: Vec<bool>,
    /// the cost the steps lower (robust costs of the point-to-plane residuals, points without a
    /// pair or trimmed at the cap, each times its given weight), and the weighted
    /// point-to-plane RMS and count of the weighted inliers: made with the pairs
    cost: f64,
    rms: f64,
    counted: usize,
}

impl Pairs {
    fn resize(&mut self, n: usize) {
        self.q.resize(n, Vector3::zeros());
        self.c.resize(n, Vector3::zeros());
        self.n.resize(n, Vector3::zeros());
        self.w.resize(n, 0.0);
        self.inlier.resize(n, false);
        self.dist.resize(n, f64::INFINITY);
        self.parts.resize(n, u32::MAX);
    }

    /// Whether both hold the same pairs, bit for bit (triangles, points, normals, weights).
    fn same_as(&self, other: &Pairs) -> bool {
        let bits = |v: &Vector3<f64>| v.map(f64::to_bits);
        (0..self.q.len()).all(|i| {
            self.inlier[i] == other.inlier[i]
                && self.parts[i] == other.parts[i]
                && self.w[i].to_bits() == other.w[i].to_bits()
                && bits(&self.c[i]) == bits(&other.c[i])
                && bits(&self.n[i]) == bits(&other.n[i])
        })
    }
}

fn kernel_weight(k: Kernel, scale: f64, r: f64) -> f64 {
    let a = r.abs() / scale;
    match k {
        Kernel::L2 => 1.0,
        Kernel::Huber => {
            if a <= 1.0 {
                1.0
            } else {
                1.0 / a
            }
        }
        Kernel::Tukey => {
            if a < 1.0 {
                (1.0 - a * a) * (1.0 - a * a)
            } else {
                0.0
            }
        }
        Kernel::Cauchy => 1.0 / (1.0 + a * a),
    }
}

/// The robust cost of one residual (`r^2` near 0 for every kernel), capped at its value at
/// `cap` so that pairs lost to the maximum distance do not make a step look better.
fn kernel_cost(k: Kernel, scale: f64, cap: f64, r: f64) -> f64 {
    let rho = |r: f64| {
        let a = r.abs() / scale;
        let s2 = scale * scale;
        match k {
            Kernel::L2 => r * r,
            Kernel::Huber => {
                if a <= 1.0 {
                    r * r
                } else {
                    s2 * (2.0 * a - 1.0)
                }
            }
            Kernel::Tukey => s2 / 3.0 * (1.0 - (1.0 - a.min(1.0) * a.min(1.0)).powi(3)),
            Kernel::Cauchy => s2 * (1.0 + a * a).ln(),
        }
    };
    rho(r.abs().min(cap))
}

/// Checks the options alone (for callers that run ICP many times).
pub fn check_options(o: &IcpOptions) -> Result<()> {
    if o.max_iterations == 0 {
        return Err(CoreError::new("max_iterations must be >= 1"));
    }
    for (name, v) in [("max_distance", o.max_distance), ("kernel_scale", o.kernel_scale), ("tolerance", o.tolerance)] {
        if !(v > 0.0) {
            return Err(CoreError::new(format!("{name} must be > 0, got {v}")));
        }
    }
    if !(0.0..1.0).contains(&o.trim_fraction) {
        return Err(CoreError::new(format!("trim_fraction must be in [0, 1), got {}", o.trim_fraction)));
    }
    Ok(())
}

fn check(points: &[[f64; 3]], init: &[f64; 16], weights: Option<&[f64]>, o: &IcpOptions) -> Result<()> {
    check_options(o)?;
    if let Some(why) = rigidity_defect(init, RIGID_TOLERANCE) {
        return Err(CoreError::new(format!("init is not a rigid transform: {why}")));
    }
    if let Some(w) = weights {
        if w.len() != points.len() {
            return Err(CoreError::new(format!(
                "weights must hold one value per point ({}), got {}",
                points.len(),
                w.len()
            )));
        }
        if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(CoreError::new(format!("weights must be finite and >= 0, got {} at index {i}", w[i])));
        }
    }
    Ok(())
}

/// The pairs of `points` moved by `m`, with their weights (given weight times kernel) and
/// which are inliers.
/// `prefetch`: fetch the points' memory in a pass of its own first (worth it when it is not
/// in cache: a call's first pairing, not a tracker's, whose last frame read the same).
/// `check`: walked pairs are paired exactly instead, from the triangles the walks left in the
/// hints (`SurfaceModel::pair_checked`).
#[allow(clippy::too_many_arguments)]
fn pair(
    model: &SurfaceModel,
    points: &[[f64; 3]],
    m: &[f64; 16],
    weights: Option<&[f64]>,
    o: &IcpOptions,
    hints: &mut [Hint],
    pairs: &mut Pairs,
    prefetch: bool,
    check: bool,
) {
    let n = points.len();
    pairs.resize(n);
    // the points left out: not finite, or of weight 0
    pairs.skip.clear();
    pairs.skip.extend((0..n).map(|i| !points[i].iter().all(|v| v.is_finite()) || weights.map_or(1.0, |w| w[i]) == 0.0));
    // the scratch out of `pairs` while `put` writes them
    let (mut moved, mut spots, skip) =
        (std::mem::take(&mut pairs.moved), std::mem::take(&mut pairs.spots), std::mem::take(&mut pairs.skip));
    // the pair of point q (a point left out has none)
    #[inline(always)]
    fn find(model: &SurfaceModel, o: &IcpOptions, check: bool, q: V, hint: &mut Hint) -> Option<(V, V, f64)> {
        match o.correspondence {
            Correspondence::Mesh => model.pair_hinted(q, o.max_distance, hint),
            Correspondence::Walk if check => model.pair_checked(q, o.max_distance, hint),
            Correspondence::Walk => model.pair_walked(q, o.max_distance, hint),
            Correspondence::Vertex => model.nearest_vertex(q, o.max_distance).map(|c| (c.point, c.normal, c.distance)),
        }
    }
    // the weight is set with the cost below (0 for a point without a pair)
    let mut put = |i: usize, q: V, f: Option<(V, V, f64)>| {
        pairs.w[i] = 0.0;
        match f {
            Some((c, nrm, d)) if Vector3::new(nrm[0], nrm[1], nrm[2]).norm() != 0.0 => {
                (pairs.q[i], pairs.c[i], pairs.n[i], pairs.inlier[i], pairs.dist[i]) =
                    (Vector3::from(q), Vector3::from(c), Vector3::from(nrm), true, d);
            }
            _ => {
                (pairs.q[i], pairs.c[i], pairs.n[i], pairs.inlier[i], pairs.dist[i]) =
                    (Vector3::zeros(), Vector3::zeros(), Vector3::zeros(), false, f64::INFINITY);
            }
        }
    };
    // large clouds are paired in parallel (each point on its own: the same result)
    if n >= PARALLEL {
        let found: Vec<_> = hints
            .par_iter_mut()
            .enumerate()
            .with_min_len(PARALLEL / 2)
            .map(|(i, h)| {
                let q = transform_point(m, &points[i]);
                (q, if skip[i] { None } else { find(model, o, check, q, h) })
            })
            .collect();
        for (i, (q, f)) in found.into_iter().enumerate() {
            put(i, q, f);
        }
    } else {
        // the points moved first (and with `prefetch` their memory fetched at once: the loads
        // overlap, 10-25% off a call whose model is not in cache), then the queries
        moved.clear();
        moved.extend(points.iter().map(|p| transform_point(m, p)));
        if prefetch && o.correspondence != Correspondence::Vertex {
            model.prefetch(&moved, hints, &mut spots);
        }
        for (i, h) in hints.iter_mut().enumerate() {
            let q = moved[i];
            put(i, q, if skip[i] { None } else { find(model, o, check, q, h) });
        }
    }
    (pairs.moved, pairs.spots) = (moved, spots);
    // the triangles, which only a walk's check compares
    if o.correspondence == Correspondence::Walk {
        for (i, h) in hints.iter().enumerate() {
            pairs.parts[i] = if skip[i] { u32::MAX } else { h.last() };
        }
    }
    if o.trim_fraction > 0.0 {
        let mut order: Vec<usize> = (0..n).filter(|&i| pairs.inlier[i]).collect();
        order.sort_by(|&a, &b| pairs.dist[a].total_cmp(&pairs.dist[b]).then(a.cmp(&b)));
        let keep = ((order.len() as f64) * (1.0 - o.trim_fraction)).ceil() as usize;
        for &i in &order[keep..] {
            pairs.inlier[i] = false;
        }
    }
    // the weights, and with them the robust cost and the RMS (in the point order, as they
    // always were summed)
    let (mut cost, mut sp, mut sw, mut counted) = (0.0, 0.0, 0.0, 0);
    for i in 0..n {
        let given = weights.map_or(1.0, |w| w[i]);
        if pairs.inlier[i] {
            let r = pairs.n[i].dot(&(pairs.q[i] - pairs.c[i]));
            let w = given * kernel_weight(o.kernel, o.kernel_scale, r);
            pairs.w[i] = w;
            cost += given * kernel_cost(o.kernel, o.kernel_scale, o.max_distance, r);
            if w > 0.0 {
                sp += w * r * r;
                sw += w;
                counted += 1;
            }
        } else if !skip[i] {
            cost += given * kernel_cost(o.kernel, o.kernel_scale, o.max_distance, o.max_distance);
        }
    }
    (pairs.cost, pairs.rms, pairs.counted) = (cost, if sw > 0.0 { (sp / sw).sqrt() } else { f64::NAN }, counted);
    pairs.skip = skip;
}

/// The condition number of the normal equations, their weakest direction and largest
/// eigenvalue.
fn conditioning(a: &Matrix6<f64>) -> (f64, [f64; 6], f64) {
    let eig = SymmetricEigen::new(*a);
    let (mut lo, mut hi) = (0, 0);
    for k in 0..6 {
        if eig.eigenvalues[k] < eig.eigenvalues[lo] {
            lo = k;
        }
        if eig.eigenvalues[k] > eig.eigenvalues[hi] {
            hi = k;
        }
    }
    let (emin, emax) = (eig.eigenvalues[lo].max(0.0), eig.eigenvalues[hi]);
    let v = eig.eigenvectors.column(lo);
    (if emin > 0.0 { emax / emin } else { f64::INFINITY }, [v[0], v[1], v[2], v[3], v[4], v[5]], emax)
}

/// trace(A^-1) from A's Cholesky factor L: the squared Frobenius norm of L^-1 (a triangular
/// inverse, a seventh of the work of A's inverse).
fn inverse_trace(c: &nalgebra::Cholesky<f64, nalgebra::U6>) -> f64 {
    let l = c.l_dirty();
    let mut inv = [[0.0f64; 6]; 6];
    let mut sum = 0.0;
    for j in 0..6 {
        inv[j][j] = 1.0 / l[(j, j)];
        sum += inv[j][j] * inv[j][j];
        for i in j + 1..6 {
            let mut acc = 0.0;
            for k in j..i {
                acc += l[(i, k)] * inv[k][j];
            }
            inv[i][j] = -acc / l[(i, i)];
            sum += inv[i][j] * inv[i][j];
        }
    }
    sum
}

/// Rotation by the vector `w` (axis times angle), exactly orthonormal.
fn rodrigues(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let k = if theta > 0.0 { w / theta } else { Vector3::zeros() };
    let kx = Matrix3::new(0.0, -k[2], k[1], k[2], 0.0, -k[0], -k[1], k[0], 0.0);
    Matrix3::identity() + kx * theta.sin() + kx * kx * (1.0 - theta.cos())
}

/// `m` moved by the rotation `w` (axis times angle) about `mu` and then by `t`.
fn moved_pose(m: &[f64; 16], w: &Vector3<f64>, t: &Vector3<f64>, mu: &Vector3<f64>) -> [f64; 16] {
    let r = rodrigues(w);
    let shift = mu + t - r * mu;
    let cur = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let nr = r * cur;
    let nt = r * Vector3::new(m[3], m[7], m[11]) + shift;
    [
        nr[(0, 0)],
        nr[(0, 1)],
        nr[(0, 2)],
        nt[0],
        nr[(1, 0)],
        nr[(1, 1)],
        nr[(1, 2)],
        nt[1],
        nr[(2, 0)],
        nr[(2, 1)],
        nr[(2, 2)],
        nt[2],
        0.0,
        0.0,
        0.0,
        1.0,
    ]
}

fn iterate(m: &[f64; 16], iteration: usize, pairs: &Pairs) -> Iterate {
    Iterate { transform: *m, iteration, cost: pairs.cost, rms: pairs.rms, inliers: pairs.counted }
}

/// Registers `points` (in their own frame) to the model, starting from `init` (PointsToModel).
pub fn icp(
    model: &SurfaceModel,
    points: &[[f64; 3]],
    init: &[f64; 16],
    weights: Option<&[f64]>,
    o: &IcpOptions,
) -> Result<IcpResult> {
    icp_visiting(model, points, init, weights, o, &mut |_| {})
}

/// One pose ICP went through: the start, then the pose after each step.
#[derive(Clone, Copy, Debug)]
pub struct Iterate {
    pub transform: [f64; 16],
    /// the number of steps taken to reach it (0: the start)
    pub iteration: usize,
    /// the robust cost the steps lower (unpaired points counted at the maximum distance)
    pub cost: f64,
    /// weighted RMS point-to-plane residual of the inliers there
    pub rms: f64,
    pub inliers: usize,
}

/// `icp`, calling `visit` with every pose it goes through (the start included).
pub fn icp_visiting(
    model: &SurfaceModel,
    points: &[[f64; 3]],
    init: &[f64; 16],
    weights: Option<&[f64]>,
    o: &IcpOptions,
    visit: &mut dyn FnMut(&Iterate),
) -> Result<IcpResult> {
    icp_hinted(model, points, init, weights, o, &mut Vec::new(), visit)
}

/// `icp_visiting` with a hint per point (`SurfaceModel::closest_hinted`) kept from call to
/// call (a tracker's frames): the same result, sooner when the points move little. `hints`
/// is resized to the points (new hints know nothing).
pub fn icp_hinted(
    model: &SurfaceModel,
    points: &[[f64; 3]],
    init: &[f64; 16],
    weights: Option<&[f64]>,
    o: &IcpOptions,
    hints: &mut Vec<Hint>,
    visit: &mut dyn FnMut(&Iterate),
) -> Result<IcpResult> {
    icp_run(model, points, init, weights, o, hints, &mut Scratch::default(), visit, true, true)
}

/// ICP itself. Without `exact_condition` the result's condition is exact only where it is
/// above the damping threshold; below, it may be an upper bound of it (at most 36 times the
/// true value, never above the threshold) and the weakest direction NaN: all a tracker
/// needs, without an eigen-decomposition per call. `cold`: the model's memory near the points
/// is likely not in cache (prefetched for the first pairing).
#[allow(clippy::too_many_arguments)]
pub(crate) fn icp_run(
    model: &SurfaceModel,
    points: &[[f64; 3]],
    init: &[f64; 16],
    weights: Option<&[f64]>,
    o: &IcpOptions,
    hints: &mut Vec<Hint>,
    scratch: &mut Scratch,
    visit: &mut dyn FnMut(&Iterate),
    exact_condition: bool,
    cold: bool,
) -> Result<IcpResult> {
    check(points, init, weights, o)?;
    hints.resize(points.len(), Hint::default());
    match o.correspondence {
        Correspondence::Mesh => model.need_surface("correspondence 'mesh' (closest points on the surface)")?,
        Correspondence::Walk => model.need_surface("correspondence 'walk' (closest points on the surface)")?,
        Correspondence::Vertex => {}
    }
    let mut m = *init;
    let mut stop = Stop::MaxIterations;
    let mut iterations = 0;
    let (mut condition, mut weakest) = (f64::INFINITY, [0.0; 6]);
    let Scratch { pairs, next, used } = scratch;
    pair(model, points, &m, weights, o, hints, pairs, cold, false);
    let mut cost = pairs.cost;
    // the last step's normal equations, and whether their condition was taken there
    let (mut last, mut conditioned) = (None, false);
    visit(&iterate(&m, 0, pairs));
    // walked pairs until ICP stops, then the exact ones there (see `Correspondence::Walk`);
    // `exact`: the options once nothing is walked any more
    let mut walking = o.correspondence == Correspondence::Walk;
    let exact = if walking { IcpOptions { correspondence: Correspondence::Mesh, ..*o } } else { *o };
    // whether `pairs` are exact ones (a walk's last step pairs exactly: see below)
    let mut checked = !walking;
    let mut passes = 0;
    loop {
        let po = if walking { o } else { &exact };
        while passes < o.max_iterations {
            passes += 1;
            used.clear();
            used.extend((0..points.len()).filter(|&i| pairs.inlier[i] && pairs.w[i] > 0.0));
            if used.len() < MIN_PAIRS {
                stop = Stop::TooFewCorrespondences;
                break;
            }
            iterations += 1;
            let total: f64 = used.iter().map(|&i| pairs.w[i]).sum();
            let mu = used.iter().fold(Vector3::zeros(), |a, &i| a + pairs.q[i] * pairs.w[i]) / total;
            let radius = (used.iter().map(|&i| pairs.w[i] * (pairs.q[i] - mu).norm_squared()).sum::<f64>() / total)
                .sqrt()
                .max(1e-9);
            // the normal equations, their upper triangle summed (in plain arrays: the same sums
            // in the same order as into the matrix, without its indexing) and mirrored
            let (mut upper, mut rhs) = ([[0.0f64; 6]; 6], [0.0f64; 6]);
            for &i in used.iter() {
                let (q, n) = (pairs.q[i] - mu, pairs.n[i]);
                let rot = q.cross(&n) / radius;
                let j = [rot[0], rot[1], rot[2], n[0], n[1], n[2]];
                let r = n.dot(&(pairs.q[i] - pairs.c[i]));
                let w = pairs.w[i];
                for r_ in 0..6 {
                    let wj = j[r_] * w;
                    for c_ in r_..6 {
                        upper[r_][c_] += wj * j[c_];
                    }
                    rhs[r_] -= wj * r;
                }
            }
            let a = Matrix6::from_fn(|r_, c_| if c_ >= r_ { upper[r_][c_] } else { upper[c_][r_] });
            let b = Vector6::from(rhs);
            last = Some(a);
            // the condition number bounded from above cheaply (trace(A) trace(A^-1), at most 36
            // times too high) decides when it is surely below the damping threshold; otherwise
            // the eigen-decomposition decides, as it always did (the same step either way)
            let plain = a.cholesky().map(|c| (a.trace() * inverse_trace(&c), c)).filter(|(k, _)| *k <= ILL);
            let step = if let Some((bound, c)) = plain {
                conditioned = false;
                if !exact_condition {
                    (condition, weakest) = (bound, [f64::NAN; 6]);
                }
                c.solve(&b)
            } else {
                conditioned = true;
                let (k, w, emax) = conditioning(&a);
                if !(emax > 0.0) {
                    stop = Stop::Degenerate;
                    break;
                }
                (condition, weakest) = (k, w);
                let damped = if condition > ILL { a + Matrix6::identity() * (emax / ILL) } else { a };
                let Some(step) = damped.cholesky().map(|c| c.solve(&b)) else {
                    stop = Stop::Degenerate;
                    break;
                };
                step
            };
            // a step that would move the points by less than the tolerance is not taken: converged
            // (this saves pairing the points once more for nothing)
            if (Vector3::new(step[0], step[1], step[2]).norm() * 2.0 + Vector3::new(step[3], step[4], step[5]).norm())
                < o.tolerance
            {
                iterations -= 1;
                stop = Stop::Converged;
                break;
            }
            // the Gauss-Newton step, halved until it lowers the cost with the new pairs (the
            // pairs change with the pose, so a full step can overshoot and cycle)
            let mut accepted = None;
            let mut scale = 1.0;
            for _ in 0..8 {
                let w = Vector3::new(step[0], step[1], step[2]) * (scale / radius);
                let t = Vector3::new(step[3], step[4], step[5]) * scale;
                let candidate = moved_pose(&m, &w, &t, &mu);
                let moved = w.norm() * radius * 2.0 + t.norm();
                // a step this short is likely the last or the one before it (the next is then
                // below the tolerance): walked pairs are paired exactly there at once (from the
                // walks' triangles) rather than walked and then checked when ICP stops
                let last_step = walking && moved < o.tolerance * NEARLY_CONVERGED;
                pair(model, points, &candidate, weights, po, hints, next, false, last_step);
                let next_cost = next.cost;
                if next_cost <= cost * (1.0 + RIPPLE) {
                    accepted = Some((candidate, next_cost, moved, last_step || !walking));
                    break;
                }
                scale *= 0.5;
            }
            let Some((candidate, next_cost, moved, exact_pairs)) = accepted else {
                // no step lowers the cost: a minimum, as far as these steps can tell
                stop = Stop::Converged;
                break;
            };
            (m, cost, checked) = (candidate, next_cost, exact_pairs);
            std::mem::swap(pairs, next);
            visit(&iterate(&m, iterations, pairs));
            // how far the step moved the points at most: rotation over their radius, translation
            if moved < o.tolerance {
                stop = Stop::Converged;
                break;
            }
        }
        if !walking || checked {
            break;
        }
        // the exact pairs where ICP stopped: the same bits, and it stops as exact ICP would there;
        // otherwise it goes on from them with exact pairs
        walking = false;
        pair(model, points, &m, weights, o, hints, next, false, true);
        if next.same_as(pairs) {
            break;
        }
        std::mem::swap(pairs, next);
        cost = pairs.cost;
        visit(&iterate(&m, iterations, pairs));
        stop = Stop::MaxIterations;
    }
    if let (Some(a), false, true) = (last, conditioned, exact_condition) {
        (condition, weakest, _) = conditioning(&a);
    }
    // the residuals at the final pose (`pairs` are those of `m`): point-to-plane as for every
    // iterate, and the true distance to the surface
    let rms_plane = pairs.rms;
    let (mut ss, mut sw) = (0.0, 0.0);
    for i in 0..points.len() {
        if pairs.inlier[i] && pairs.w[i] > 0.0 {
            let d = match o.correspondence {
                Correspondence::Mesh | Correspondence::Walk => pairs.dist[i],
                // the nearest vertex lies on the surface, so the surface is no farther than it:
                // that bound keeps the search small
                Correspondence::Vertex => model
                    .closest([pairs.q[i][0], pairs.q[i][1], pairs.q[i][2]], pairs.dist[i] * (1.0 + 1e-12) + 1e-12)
                    .map_or(f64::NAN, |c| c.signed_distance),
            };
            ss += pairs.w[i] * d * d;
            sw += pairs.w[i];
        }
    }
    let rms_surface = if sw > 0.0 { (ss / sw).sqrt() } else { f64::NAN };
    Ok(IcpResult {
        transform: m,
        iterations,
        stop,
        rms_plane,
        rms_surface,
        inliers: pairs.inlier.clone(),
        condition,
        weakest,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inverse_trace_from_the_cholesky_factor_is_the_inverse_s_trace() {
        let mut seed = 3u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for scale in [1e-6, 1.0, 1e6] {
            for _ in 0..50 {
                let m = Matrix6::from_fn(|_, _| next() * scale);
                let a = m * m.transpose() + Matrix6::identity() * (1e-3 * scale * scale);
                let c = a.cholesky().unwrap();
                let want = c.inverse().trace();
                assert!((inverse_trace(&c) - want).abs() <= 1e-9 * want, "{} against {want}", inverse_trace(&c));
            }
        }
    }
}
