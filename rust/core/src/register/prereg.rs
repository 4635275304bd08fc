//! Pre-registration for the first frame: a pose from scratch, no initial guess needed.
//!
//! Landmarks: a few measured points (e.g. the echoes of chosen transducers) each known to lie in
//! a named region of the model (its candidate model points). Every region is thinned to one
//! point per `grid` mm cell. Candidates for the three landmarks spanning the largest triangle
//! are searched depth first, a partial choice dropped as soon as one of its model distances
//! differs from the measured distance between the same landmarks by more than the tolerance
//! (rigid motions keep distances); each full choice is fitted (Horn), and every other landmark
//! matched to its region's candidate nearest where that fit puts it (none within the
//! tolerance: no combination). The combinations whose distances fit best (50 per candidate
//! kept) are fitted by weighted Horn on all landmarks, and the best by fiducial error are
//! then refined among all region points within `refine_radius` of their matches (the same
//! search, unthinned, at the measured tolerance; then each landmark's match in turn replaced
//! by any of those points that lowers the fiducial error, until none does). The ranked
//! candidates are returned.
//!
//! Multi-start: ICP from a set of starts spread around a guess (rotations about the points'
//! centre on a sphere of axes, and shifts), the results merged where they agree and ranked by
//! their residual.

use crate::error::{CoreError, Result};
use crate::geometry::{compose, transform_point};
use crate::register::icp::{icp, IcpOptions, Stop};
use crate::register::rigid;
use crate::spatial::surface::SurfaceModel;
use rayon::prelude::*;
use std::collections::{BinaryHeap, HashMap};

type V = [f64; 3];

fn dist(a: &V, b: &V) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkOptions {
    /// cell size (mm) the regions are thinned to for the coarse search
    pub grid: f64,
    /// how far (mm) a measured distance between two landmarks may differ from the model's
    pub tolerance: f64,
    /// radius (mm) about each coarse match searched again among all region points (at least
    /// the farthest any region point lies from its thinned representative)
    pub refine_radius: f64,
    /// how many candidates to keep (and to refine)
    pub keep: usize,
    /// most choices of the first three landmarks' matches weighed before the search gives up
    pub max_combinations: usize,
}

impl Default for LandmarkOptions {
    fn default() -> Self {
        LandmarkOptions { grid: 3.0, tolerance: 3.0, refine_radius: 4.0, keep: 10, max_combinations: 2_000_000 }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkCandidate {
    /// 4x4 row-major PointsToModel
    pub transform: [f64; 16],
    /// weighted RMS distance of the moved landmarks from their matches, mm
    pub fre: f64,
    /// per landmark, the index of its match in its region
    pub matches: Vec<usize>,
}

/// How many combinations per kept candidate are fitted (the best by distance mismatch).
const SHORTLIST: usize = 50;

/// One point per `grid` cell (the one nearest the cell's centre; the first on ties), as
/// indices into `points`, and the largest distance of a point from its cell's pick.
fn thin(points: &[V], grid: f64) -> (Vec<usize>, f64) {
    let mut cells: HashMap<[i64; 3], usize> = HashMap::new();
    let key = |p: &V| p.map(|c| (c / grid).floor() as i64);
    let centre = |k: &[i64; 3]| k.map(|c| (c as f64 + 0.5) * grid);
    for (i, p) in points.iter().enumerate() {
        let k = key(p);
        let c = centre(&k);
        cells
            .entry(k)
            .and_modify(|j| {
                if dist(p, &c) < dist(&points[*j], &c) {
                    *j = i
                }
            })
            .or_insert(i);
    }
    let mut picks: Vec<usize> = cells.values().copied().collect();
    picks.sort_unstable();
    let spread = points.iter().map(|p| dist(p, &points[cells[&key(p)]])).fold(0.0, f64::max);
    (picks, spread)
}

struct Search<'a> {
    points: &'a [V],
    regions: &'a [Vec<V>],
    /// per landmark, the candidate indices into its region
    cands: Vec<Vec<usize>>,
    /// the landmarks in search order: the three spanning the largest triangle first
    order: &'a [usize],
    tolerance: f64,
    /// how many complete combinations to keep, by their distance mismatch
    keep: usize,
    budget: usize,
    visited: usize,
    /// the kept combinations: (bits of the summed squared distance mismatch, matches), worst on top
    best: BinaryHeap<(u64, Vec<usize>)>,
}

impl<'a> Search<'a> {
    /// The `keep` combinations (one candidate index per landmark) whose distances fit best,
    /// best first.
    fn shortlist(
        points: &'a [V],
        regions: &'a [Vec<V>],
        cands: Vec<Vec<usize>>,
        order: &'a [usize],
        tolerance: f64,
        keep: usize,
        budget: usize,
    ) -> Result<Vec<Vec<usize>>> {
        let mut s =
            Search { points, regions, cands, order, tolerance, keep, budget, visited: 0, best: BinaryHeap::new() };
        s.run(&mut Vec::new())?;
        Ok(s.best.into_sorted_vec().into_iter().map(|(_, m)| m).collect())
    }

    /// Depth-first over one candidate for each of the first three landmarks (in `order`),
    /// dropping any whose model distances do not fit the measured ones; the others are matched
    /// to the candidate nearest where the three's fit puts them.
    fn run(&mut self, chosen: &mut Vec<usize>) -> Result<()> {
        let depth = chosen.len();
        if depth == 3 {
            self.visited += 1;
            if self.visited > self.budget {
                return Err(CoreError::new(format!(
                    "the landmark search would weigh more than {} combinations: give smaller regions, a coarser \
                        grid or a smaller tolerance",
                    self.budget
                )));
            }
            self.complete(chosen);
            return Ok(());
        }
        let k = self.order[depth];
        for ci in 0..self.cands[k].len() {
            let c = self.cands[k][ci];
            let p = &self.regions[k][c];
            let fits = chosen.iter().enumerate().all(|(d, &cj)| {
                let j = self.order[d];
                (dist(p, &self.regions[j][cj]) - dist(&self.points[k], &self.points[j])).abs() <= self.tolerance
            });
            if fits {
                chosen.push(c);
                self.run(chosen)?;
                chosen.pop();
            }
        }
        Ok(())
    }

    fn complete(&mut self, chosen: &[usize]) {
        let three: Vec<usize> = self.order[..3].to_vec();
        let src: Vec<V> = three.iter().map(|&k| self.points[k]).collect();
        let dst: Vec<V> = three.iter().zip(chosen).map(|(&k, &c)| self.regions[k][c]).collect();
        // collinear matches cannot fix a pose
        let Ok(fit) = rigid::register(&src, &dst, None, false) else { return };
        let mut matches = vec![0usize; self.points.len()];
        for (&k, &c) in three.iter().zip(chosen) {
            matches[k] = c;
        }
        for &k in &self.order[3..] {
            let q = transform_point(&fit.transform, &self.points[k]);
            let near = self.cands[k].iter().copied().min_by(|&a, &b| {
                dist(&self.regions[k][a], &q).total_cmp(&dist(&self.regions[k][b], &q)).then(a.cmp(&b))
            });
            match near {
                Some(c) if dist(&self.regions[k][c], &q) <= self.tolerance => matches[k] = c,
                _ => return,
            }
        }
        let mut mismatch = 0.0;
        for a in 0..self.points.len() {
            for b in 0..a {
                let e = dist(&self.regions[a][matches[a]], &self.regions[b][matches[b]])
                    - dist(&self.points[a], &self.points[b]);
                mismatch += e * e;
            }
        }
        let key = mismatch.to_bits();
        if self.best.len() < self.keep || self.best.peek().is_some_and(|w| (key, &matches) < (w.0, &w.1)) {
            self.best.push((key, matches));
            if self.best.len() > self.keep {
                self.best.pop();
            }
        }
    }
}

/// The landmarks in search order: the three spanning the largest triangle, then the rest.
fn search_order(points: &[V]) -> Vec<usize> {
    let n = points.len();
    let mut best = (f64::NEG_INFINITY, [0, 1, 2]);
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                let (u, v) =
                    ([0, 1, 2].map(|k| points[b][k] - points[a][k]), [0, 1, 2].map(|k| points[c][k] - points[a][k]));
                let x = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
                let area = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
                if area > best.0 {
                    best = (area, [a, b, c]);
                }
            }
        }
    }
    let mut order = best.1.to_vec();
    order.extend((0..n).filter(|k| !best.1.contains(k)));
    order
}

/// Ranked candidate poses (best first) of `points` (their own frame) from each landmark's
/// region of model points.
pub fn landmark_search(
    points: &[V],
    regions: &[Vec<V>],
    weights: Option<&[f64]>,
    o: &LandmarkOptions,
) -> Result<Vec<LandmarkCandidate>> {
    if points.len() < 3 {
        return Err(CoreError::new(format!(
            "landmark pre-registration needs at least 3 landmarks, got {}",
            points.len()
        )));
    }
    if regions.len() != points.len() {
        return Err(CoreError::new(format!(
            "one region per landmark is needed ({}), got {}",
            points.len(),
            regions.len()
        )));
    }
    for (name, v) in [("grid", o.grid), ("tolerance", o.tolerance)] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(CoreError::new(format!("{name} must be finite and > 0 mm, got {v}")));
        }
    }
    if !(o.refine_radius >= 0.0 && o.refine_radius.is_finite()) {
        return Err(CoreError::new(format!("refine_radius must be finite and >= 0 mm, got {}", o.refine_radius)));
    }
    if o.keep == 0 {
        return Err(CoreError::new("keep must be >= 1"));
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(CoreError::new(format!("landmark {i} is not finite: {:?}", points[i])));
    }
    for (k, r) in regions.iter().enumerate() {
        if r.is_empty() {
            return Err(CoreError::new(format!("region {k} holds no model point")));
        }
        if let Some(i) = r.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(CoreError::new(format!("region {k} holds a non-finite point at index {i}")));
        }
    }
    if let Some(w) = weights {
        if w.len() != points.len() || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(CoreError::new(format!("weights must hold {} finite values >= 0", points.len())));
        }
    }
    // coarse: thinned regions, the tolerance widened by how far thinning moves a point
    let thinned: Vec<(Vec<usize>, f64)> = regions.iter().map(|r| thin(r, o.grid)).collect();
    let spread = thinned.iter().map(|t| t.1).fold(0.0, f64::max);
    let order = search_order(points);
    // the weighted Horn fit of some matches (collinear or coincident ones fix no pose: none)
    let fit = |matches: Vec<usize>| {
        let target: Vec<V> = matches.iter().enumerate().map(|(k, &i)| regions[k][i]).collect();
        rigid::register(points, &target, weights, false).ok().map(|f| LandmarkCandidate {
            transform: f.transform,
            fre: f.fre,
            matches,
        })
    };
    // the combinations whose distances fit best, then the best of those by a weighted Horn fit
    let cands = thinned.into_iter().map(|t| t.0).collect();
    let coarse = Search::shortlist(
        points,
        regions,
        cands,
        &order,
        o.tolerance + 2.0 * spread,
        o.keep * SHORTLIST,
        o.max_combinations,
    )?;
    let mut fitted: Vec<LandmarkCandidate> = coarse.into_iter().filter_map(fit).collect();
    fitted.sort_by(|a, b| a.fre.total_cmp(&b.fre).then_with(|| a.matches.cmp(&b.matches)));
    fitted.truncate(o.keep);
    // refine each among all region points within the radius of its matches (at least as far
    // as thinning moved a point, so that the true match is among them)
    let radius = o.refine_radius.max(spread);
    let mut out: Vec<LandmarkCandidate> = Vec::new();
    for c in &fitted {
        let near: Vec<Vec<usize>> = (0..points.len())
            .map(|k| {
                let m = regions[k][c.matches[k]];
                (0..regions[k].len()).filter(|&i| dist(&regions[k][i], &m) <= radius).collect()
            })
            .collect();
        // the same search among all those points, at the measured tolerance
        let fine =
            Search::shortlist(points, regions, near.clone(), &order, o.tolerance, SHORTLIST, o.max_combinations)?;
        let mut best = c.clone();
        for f in fine.into_iter().filter_map(fit) {
            if f.fre < best.fre {
                best = f;
            }
        }
        // then one landmark at a time, each region point within the radius, while the fit improves
        for _ in 0..20 {
            let mut improved = false;
            for k in 0..points.len() {
                for &i in &near[k] {
                    if i == best.matches[k] {
                        continue;
                    }
                    let mut matches = best.matches.clone();
                    matches[k] = i;
                    if let Some(f) = fit(matches).filter(|f| f.fre < best.fre) {
                        best = f;
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
        if !out.iter().any(|b| b.matches == best.matches) {
            out.push(best);
        }
    }
    out.sort_by(|a, b| a.fre.total_cmp(&b.fre).then_with(|| a.matches.cmp(&b.matches)));
    Ok(out)
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MultiStartOptions {
    /// rotations of the starts about the points' centre (about 26 axes): up to this angle,
    /// radians
    pub max_angle: f64,
    /// number of rotation steps between 0 and `max_angle`
    pub angle_steps: usize,
    /// shifts of the starts: up to this distance (mm) along +-x, +-y, +-z of the model frame
    pub max_shift: f64,
    pub shift_steps: usize,
    /// results closer than this (mm, at the points, rotation included) are one candidate
    pub merge: f64,
    pub keep: usize,
}

impl Default for MultiStartOptions {
    fn default() -> Self {
        MultiStartOptions {
            max_angle: 30f64.to_radians(),
            angle_steps: 2,
            max_shift: 10.0,
            shift_steps: 1,
            merge: 0.1,
            keep: 5,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct MultiStartCandidate {
    pub transform: [f64; 16],
    /// ICP's RMS point-to-surface distance of the inliers, mm
    pub rms: f64,
    /// fraction of the points paired within the maximum distance
    pub inlier_fraction: f64,
    /// how many starts ended here
    pub votes: usize,
}

/// The 26 directions of a cube's faces, edges and corners, unit length.
fn directions() -> Vec<V> {
    let mut out = Vec::new();
    for x in -1i32..=1 {
        for y in -1i32..=1 {
            for z in -1i32..=1 {
                if (x, y, z) != (0, 0, 0) {
                    let n = ((x * x + y * y + z * z) as f64).sqrt();
                    out.push([x as f64 / n, y as f64 / n, z as f64 / n]);
                }
            }
        }
    }
    out
}

/// The pose moving points by `angle` about the unit `axis` through `centre`, then by `shift`.
fn motion(axis: &V, angle: f64, centre: &V, shift: &V) -> [f64; 16] {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = *axis;
    let t = 1.0 - c;
    let r = [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ];
    let mut m = [0.0; 16];
    for i in 0..3 {
        m[4 * i..4 * i + 3].copy_from_slice(&r[i]);
        m[4 * i + 3] = centre[i] + shift[i] - (0..3).map(|k| r[i][k] * centre[k]).sum::<f64>();
    }
    m[15] = 1.0;
    m
}

/// The starts: `init` moved by every rotation (26 axes x `angle_steps` angles up to
/// `max_angle`) about `centre` (model frame) and every shift (6 directions x `shift_steps`),
/// `init` itself first.
fn starts(init: &[f64; 16], centre: &V, o: &MultiStartOptions) -> Vec<[f64; 16]> {
    let still = [0.0; 3];
    let mut moves = vec![motion(&[1.0, 0.0, 0.0], 0.0, centre, &still)];
    for axis in directions() {
        for k in 1..=o.angle_steps {
            moves.push(motion(&axis, o.max_angle * k as f64 / o.angle_steps as f64, centre, &still));
        }
    }
    for axis in
        [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    {
        for k in 1..=o.shift_steps {
            let d = o.max_shift * k as f64 / o.shift_steps as f64;
            moves.push(motion(&axis, 0.0, centre, &axis.map(|a| a * d)));
        }
    }
    moves.iter().map(|m| compose(m, init)).collect()
}

/// ICP from many starts around `init`, merged and ranked: most points paired first, then
/// lowest RMS distance.
pub fn multistart_icp(
    model: &SurfaceModel,
    points: &[V],
    init: &[f64; 16],
    weights: Option<&[f64]>,
    icp_o: &IcpOptions,
    o: &MultiStartOptions,
) -> Result<Vec<MultiStartCandidate>> {
    if !(o.max_angle >= 0.0 && o.max_angle.is_finite() && o.max_shift >= 0.0 && o.max_shift.is_finite()) {
        return Err(CoreError::new(format!(
            "max_angle and max_shift must be finite and >= 0, got {} and {}",
            o.max_angle, o.max_shift
        )));
    }
    if !(o.merge > 0.0) || o.keep == 0 {
        return Err(CoreError::new("merge must be > 0 and keep >= 1"));
    }
    let finite: Vec<&V> = points.iter().filter(|p| p.iter().all(|c| c.is_finite())).collect();
    if finite.is_empty() {
        return Err(CoreError::new("no finite point to register"));
    }
    let centre_local =
        finite.iter().fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]).map(|c| c / finite.len() as f64);
    let centre = transform_point(init, &centre_local);
    let runs: Vec<Result<_>> =
        starts(init, &centre, o).par_iter().map(|s| icp(model, points, s, weights, icp_o)).collect();
    let mut results = Vec::new();
    for r in runs {
        let r = r?;
        if matches!(r.stop, Stop::Converged | Stop::MaxIterations) && r.rms_surface.is_finite() {
            let fraction = r.inliers.iter().filter(|&&b| b).count() as f64 / points.len() as f64;
            results.push(MultiStartCandidate {
                transform: r.transform,
                rms: r.rms_surface,
                inlier_fraction: fraction,
                votes: 1,
            });
        }
    }
    results.sort_by(|a, b| b.inlier_fraction.total_cmp(&a.inlier_fraction).then(a.rms.total_cmp(&b.rms)));
    let mut merged: Vec<MultiStartCandidate> = Vec::new();
    for r in results {
        let same = merged.iter_mut().find(|m| {
            finite
                .iter()
                .map(|p| dist(&transform_point(&m.transform, p), &transform_point(&r.transform, p)))
                .fold(0.0, f64::max)
                < o.merge
        });
        match same {
            Some(m) => m.votes += 1,
            None => merged.push(r),
        }
    }
    merged.truncate(o.keep);
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moved(m: &[f64; 16], p: &[V]) -> Vec<V> {
        p.iter().map(|q| transform_point(m, q)).collect()
    }

    /// A rigid PointsToModel: rotation about (1, 2, 2)/3 by 0.7 rad and a shift.
    fn pose() -> [f64; 16] {
        motion(&[1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0], 0.7, &[0.0; 3], &[10.0, -5.0, 3.0])
    }

    /// `c` and pseudo-random points within `radius` of it (no lattice: a lattice's shifts would
    /// match every region equally well).
    fn region(c: V, radius: f64, seed: u64) -> Vec<V> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut out = vec![c];
        while out.len() < 60 {
            let p = [c[0] + radius * next(), c[1] + radius * next(), c[2] + radius * next()];
            if dist(&p, &c) <= radius {
                out.push(p);
            }
        }
        out
    }

    #[test]
    fn exact_landmarks_give_the_exact_pose() {
        let model: Vec<V> =
            vec![[0.0, 0.0, 0.0], [40.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 25.0], [20.0, 20.0, 10.0]];
        let truth = pose();
        // the landmarks in their own frame: the inverse pose of the model points
        let r = [[truth[0], truth[4], truth[8]], [truth[1], truth[5], truth[9]], [truth[2], truth[6], truth[10]]];
        let measured: Vec<V> = model
            .iter()
            .map(|p| std::array::from_fn(|i| (0..3).map(|k| r[i][k] * (p[k] - truth[4 * k + 3])).sum()))
            .collect();
        let regions: Vec<Vec<V>> = model.iter().enumerate().map(|(k, &c)| region(c, 3.0, k as u64)).collect();
        let o = LandmarkOptions { tolerance: 0.5, refine_radius: 2.0, keep: 3, ..LandmarkOptions::default() };
        let found = landmark_search(&measured, &regions, None, &o).unwrap();
        let best = &found[0];
        assert!(best.fre < 1e-9, "{}", best.fre);
        for (a, b) in moved(&best.transform, &measured).iter().zip(&model) {
            assert!(dist(a, b) < 1e-9);
        }
        assert!(found.windows(2).all(|w| w[0].fre <= w[1].fre));
    }

    #[test]
    fn bad_landmark_input_is_an_error() {
        let p: Vec<V> = vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let r = vec![vec![[0.0; 3]]; 3];
        let o = LandmarkOptions::default();
        assert!(landmark_search(&p[..2], &r[..2], None, &o).unwrap_err().to_string().contains("at least 3"));
        assert!(landmark_search(&p, &r[..2], None, &o).unwrap_err().to_string().contains("one region per landmark"));
        assert!(landmark_search(&p, &[r[0].clone(), vec![], r[2].clone()], None, &o)
            .unwrap_err()
            .to_string()
            .contains("region 1"));
        assert!(landmark_search(&p, &r, None, &LandmarkOptions { grid: 0.0, ..o })
            .unwrap_err()
            .to_string()
            .contains("grid"));
        // all matches at one point: collinear, no candidate, no error
        assert!(landmark_search(&p, &r, None, &LandmarkOptions { tolerance: 10.0, ..o }).unwrap().is_empty());
    }

    #[test]
    fn starts_are_rigid_and_begin_with_init() {
        let init = pose();
        let s = starts(&init, &[1.0, 2.0, 3.0], &MultiStartOptions::default());
        assert_eq!(s.len(), 1 + 26 * 2 + 6);
        assert_eq!(s[0], init);
        for m in &s {
            assert!(crate::geometry::rigidity_defect(m, 1e-9).is_none());
        }
    }
}
