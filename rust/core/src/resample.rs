//! Resampling of pose streams onto other timestamps: SLERP for rotation (shortest arc),
//! linear interpolation for translation, and nearest-timestamp matching.
//!
//! Poses cross this API as flat row-major slices (`16 * n` values), so that callers can hand
//! over numpy memory without copying. Work is split over rayon threads by output element only;
//! no value depends on the thread count.

use crate::error::{CoreError, Result};
use crate::geometry::{check_rigid, nearest_rotation_quat, quat_to_rotation, slerp, Pose, Quat};
use rayon::prelude::*;

/// Query counts above this run in parallel.
const PARALLEL_THRESHOLD: usize = 16_384;
const CHUNK: usize = 4_096;

/// Checks that `times` is finite and strictly increasing; the error names `what` and the index.
pub fn check_increasing(times: &[f64], what: &str) -> Result<()> {
    for (i, t) in times.iter().enumerate() {
        if !t.is_finite() {
            return Err(CoreError::new(format!("{what}[{i}] is not finite ({t})")));
        }
    }
    for i in 1..times.len() {
        if times[i] <= times[i - 1] {
            return Err(CoreError::new(format!(
                "{what} must be strictly increasing: {what}[{i}] = {} <= {what}[{}] = {}",
                times[i],
                i - 1,
                times[i - 1]
            )));
        }
    }
    Ok(())
}

fn check_finite(values: &[f64], what: &str) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CoreError::new(format!("{what}[{i}] is not finite ({})", values[i]))),
    }
}

fn as_poses<'a>(poses: &'a [f64], n: usize, what: &str) -> Result<&'a [Pose]> {
    let (chunks, rest) = poses.as_chunks::<16>();
    if !rest.is_empty() || chunks.len() != n {
        return Err(CoreError::new(format!(
            "{what} must hold {n} 4x4 matrices ({} values), got {} values",
            16 * n,
            poses.len()
        )));
    }
    Ok(chunks)
}

/// A validated pose stream, with the unit quaternion of every sample precomputed.
pub struct PoseStream<'a> {
    times: &'a [f64],
    poses: &'a [Pose],
    quats: std::borrow::Cow<'a, [Quat]>,
}

impl<'a> PoseStream<'a> {
    /// Validates `times` (finite, strictly increasing) and `poses` (`16 * n` values, rigid).
    pub fn new(times: &'a [f64], poses: &'a [f64]) -> Result<Self> {
        if times.is_empty() {
            return Err(CoreError::new("times must hold at least one sample"));
        }
        check_increasing(times, "times")?;
        let poses = as_poses(poses, times.len(), "poses")?;
        let rigid = |(i, p): (usize, &Pose)| check_rigid(p, "poses", i).err();
        let quats: Vec<Quat> = if poses.len() >= PARALLEL_THRESHOLD {
            // the error reported is the one of the first bad pose, as in the serial path
            if let Some(e) = poses.par_iter().enumerate().find_map_first(rigid) {
                return Err(e);
            }
            poses.par_iter().map(nearest_rotation_quat).collect()
        } else {
            if let Some(e) = poses.iter().enumerate().find_map(rigid) {
                return Err(e);
            }
            poses.iter().map(nearest_rotation_quat).collect()
        };
        Ok(PoseStream { times, poses, quats: quats.into() })
    }

    /// Pose at time `q` and whether it is valid (inside the sampled range, with neighbours no
    /// more than `max_gap` apart). A query equal to a sample time returns that sample's matrix
    /// bit for bit. Outside the range the nearest end pose is returned (invalid); inside a gap
    /// the interpolated pose is returned (invalid). Sample rotations that are orthonormal only
    /// approximately (as stored in files) are interpolated from their nearest rotation.
    pub fn at(&self, q: f64, max_gap: f64) -> (Pose, bool) {
        let mut cursor = Cursor::default();
        self.at_with(q, max_gap, &mut cursor)
    }

    /// [`PoseStream::at`] reusing the search position and the interval set-up of the previous
    /// query: sorted queries then cost no binary search and, within one interval, no
    /// trigonometry beyond one `sin_cos`. The result does not depend on the cursor's state.
    pub fn at_with(&self, q: f64, max_gap: f64, cursor: &mut Cursor) -> (Pose, bool) {
        let n = self.times.len();
        let hi = self.find(q, cursor.hi);
        cursor.hi = hi;
        if hi == 0 {
            return (self.poses[0], false);
        }
        let lo = hi - 1;
        if self.times[lo] == q {
            return (self.poses[lo], true);
        }
        if hi == n {
            return (self.poses[n - 1], false);
        }
        if cursor.interval.as_ref().map(|iv| iv.lo) != Some(lo) {
            cursor.interval = Some(Interval::new(self, lo));
        }
        let iv = cursor.interval.as_ref().expect("set above");
        let alpha = (q - iv.t0) / iv.gap;
        let mut out = self.poses[lo];
        quat_to_rotation(&iv.rotation(alpha), &mut out);
        let (a, b) = (&self.poses[lo], &self.poses[hi]);
        for r in 0..3 {
            out[4 * r + 3] = a[4 * r + 3] + alpha * (b[4 * r + 3] - a[4 * r + 3]);
        }
        (out, iv.gap <= max_gap)
    }

    /// Index of the first sample later than `q`, searched from `hint` outwards first.
    fn find(&self, q: f64, hint: usize) -> usize {
        let t = self.times;
        let n = t.len();
        let mut hi = hint.min(n);
        // a few steps forward or back cover sorted and nearly sorted queries
        for _ in 0..4 {
            let above = hi == n || t[hi] > q;
            let below_ok = hi == 0 || t[hi - 1] <= q;
            if above && below_ok {
                return hi;
            }
            if !above {
                hi += 1;
            } else {
                hi -= 1;
            }
        }
        t.partition_point(|&x| x <= q)
    }
}

/// A pose stream that grows as samples arrive (a live tracker's): each sample checked once
/// when appended (a time after the last, a rigid pose), its quaternion kept, so that a query
/// costs a binary search and one interpolation however long the stream. Queries give the same
/// bits as [`resample_poses`] over the samples so far.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    times: Vec<f64>,
    poses: Vec<Pose>,
    quats: Vec<Quat>,
}

impl Trajectory {
    /// A trajectory of `times` (finite, strictly increasing) and `poses` (`16 * n` values,
    /// rigid); both may be empty.
    pub fn new(times: &[f64], poses: &[f64]) -> Result<Self> {
        if times.is_empty() {
            as_poses(poses, 0, "poses")?;
            return Ok(Trajectory::default());
        }
        let stream = PoseStream::new(times, poses)?;
        Ok(Trajectory { times: times.to_vec(), poses: stream.poses.to_vec(), quats: stream.quats.into_owned() })
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The last sample's time, if any.
    pub fn last_time(&self) -> Option<f64> {
        self.times.last().copied()
    }

    /// Appends one sample; a time not after the last one, or a pose that is not rigid, is
    /// refused (the trajectory unchanged).
    pub fn append(&mut self, time: f64, pose: &Pose) -> Result<()> {
        if !time.is_finite() {
            return Err(CoreError::new(format!("time must be finite, got {time}")));
        }
        if let Some(&last) = self.times.last() {
            if time <= last {
                return Err(CoreError::new(format!(
                    "samples must come in time order: {time} is not after the last sample's {last}"
                )));
            }
        }
        check_rigid(pose, "pose", self.times.len())?;
        self.times.push(time);
        self.poses.push(*pose);
        self.quats.push(nearest_rotation_quat(pose));
        Ok(())
    }

    /// The poses at `query` and whether each is valid (see [`PoseStream::at`]), written into
    /// `out_poses` (`16 * query.len()` values) and `out_valid`.
    pub fn at(&self, query: &[f64], max_gap: f64, out_poses: &mut [f64], out_valid: &mut [bool]) -> Result<()> {
        check_max_gap(max_gap)?;
        check_finite(query, "query_times")?;
        if self.times.is_empty() {
            return Err(CoreError::new("the trajectory holds no sample yet"));
        }
        let (out, rest) = out_poses.as_chunks_mut::<16>();
        if !rest.is_empty() || out.len() != query.len() || out_valid.len() != query.len() {
            return Err(CoreError::new("output buffers must match the number of query times"));
        }
        let stream =
            PoseStream { times: &self.times, poses: &self.poses, quats: std::borrow::Cow::Borrowed(&self.quats) };
        let mut cursor = Cursor::default();
        for ((q, o), v) in query.iter().zip(out.iter_mut()).zip(out_valid.iter_mut()) {
            (*o, *v) = stream.at_with(*q, max_gap, &mut cursor);
        }
        Ok(())
    }
}

/// Search state carried from one query to the next (see [`PoseStream::at_with`]).
#[derive(Default)]
pub struct Cursor {
    hi: usize,
    interval: Option<Interval>,
}

/// SLERP set-up of one interval between samples `lo` and `lo + 1`: the rotation at `alpha` is
/// `q0 cos(alpha theta) + perp sin(alpha theta)`, with `perp` the unit quaternion orthogonal to
/// `q0` in the plane of `q0` and `q1` (shortest arc).
struct Interval {
    lo: usize,
    t0: f64,
    gap: f64,
    q0: Quat,
    q1: Quat,
    perp: Quat,
    theta: f64,
}

impl Interval {
    fn new(s: &PoseStream<'_>, lo: usize) -> Self {
        let q0 = s.quats[lo];
        let mut q1 = s.quats[lo + 1];
        let mut dot: f64 = (0..4).map(|k| q0[k] * q1[k]).sum();
        if dot < 0.0 {
            dot = -dot;
            q1 = [-q1[0], -q1[1], -q1[2], -q1[3]];
        }
        let mut perp = [0.0; 4];
        let mut theta = 0.0;
        if dot < 1.0 - 1e-12 {
            for k in 0..4 {
                perp[k] = q1[k] - dot * q0[k];
            }
            let norm = (perp.iter().map(|v| v * v).sum::<f64>()).sqrt();
            for v in perp.iter_mut() {
                *v /= norm;
            }
            // the angle from both its sine and cosine keeps full precision at any size
            theta = norm.atan2(dot);
        }
        Interval { lo, t0: s.times[lo], gap: s.times[lo + 1] - s.times[lo], q0, q1, perp, theta }
    }

    fn rotation(&self, alpha: f64) -> Quat {
        if self.theta == 0.0 {
            // nearly identical rotations: normalised linear blend
            return slerp(&self.q0, &self.q1, alpha);
        }
        let (sn, cs) = (alpha * self.theta).sin_cos();
        let q = [
            cs * self.q0[0] + sn * self.perp[0],
            cs * self.q0[1] + sn * self.perp[1],
            cs * self.q0[2] + sn * self.perp[2],
            cs * self.q0[3] + sn * self.perp[3],
        ];
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    }
}

fn check_max_gap(max_gap: f64) -> Result<()> {
    if max_gap.is_nan() || max_gap <= 0.0 {
        return Err(CoreError::new(format!("max_gap must be > 0 (seconds), got {max_gap}")));
    }
    Ok(())
}

/// Resamples the pose stream (`times`, `poses`) at `query`, writing `16 * query.len()` values
/// into `out_poses` and one flag per query into `out_valid`. See [`PoseStream::at`].
pub fn resample_poses(
    times: &[f64],
    poses: &[f64],
    query: &[f64],
    max_gap: f64,
    out_poses: &mut [f64],
    out_valid: &mut [bool],
) -> Result<()> {
    check_max_gap(max_gap)?;
    check_finite(query, "query_times")?;
    let stream = PoseStream::new(times, poses)?;
    let (out, rest) = out_poses.as_chunks_mut::<16>();
    if !rest.is_empty() || out.len() != query.len() || out_valid.len() != query.len() {
        return Err(CoreError::new("output buffers must match the number of query times"));
    }
    let chunk = |qc: &[f64], oc: &mut [Pose], vc: &mut [bool]| {
        let mut cursor = Cursor::default();
        for ((q, o), v) in qc.iter().zip(oc.iter_mut()).zip(vc.iter_mut()) {
            (*o, *v) = stream.at_with(*q, max_gap, &mut cursor);
        }
    };
    if query.len() >= PARALLEL_THRESHOLD {
        query
            .par_chunks(CHUNK)
            .zip(out.par_chunks_mut(CHUNK).zip(out_valid.par_chunks_mut(CHUNK)))
            .for_each(|(qc, (oc, vc))| chunk(qc, oc, vc));
    } else {
        chunk(query, out, out_valid);
    }
    Ok(())
}

/// For each query time, the index of the nearest sample in `times` (ties go to the earlier
/// sample) and `times[index] - query`.
pub fn nearest_indices(times: &[f64], query: &[f64], out_index: &mut [usize], out_dt: &mut [f64]) -> Result<()> {
    if times.is_empty() {
        return Err(CoreError::new("times must hold at least one sample"));
    }
    check_increasing(times, "times")?;
    check_finite(query, "query_times")?;
    if out_index.len() != query.len() || out_dt.len() != query.len() {
        return Err(CoreError::new("output buffers must match the number of query times"));
    }
    let work = |(q, (i, d)): (&f64, (&mut usize, &mut f64))| {
        let hi = times.partition_point(|&t| t < *q);
        let idx = if hi == 0 {
            0
        } else if hi == times.len() || (*q - times[hi - 1]) <= (times[hi] - *q) {
            hi - 1
        } else {
            hi
        };
        *i = idx;
        *d = times[idx] - *q;
    };
    if query.len() >= PARALLEL_THRESHOLD {
        query
            .par_chunks(CHUNK)
            .zip(out_index.par_chunks_mut(CHUNK).zip(out_dt.par_chunks_mut(CHUNK)))
            .for_each(|(qc, (ic, dc))| qc.iter().zip(ic.iter_mut().zip(dc.iter_mut())).for_each(work));
    } else {
        query.iter().zip(out_index.iter_mut().zip(out_dt.iter_mut())).for_each(work);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rotation_angle_between, IDENTITY};

    fn pose(angle: f64, x: f64) -> Pose {
        let (s, c) = angle.sin_cos();
        [c, -s, 0.0, x, s, c, 0.0, 2.0 * x, 0.0, 0.0, 1.0, -x, 0.0, 0.0, 0.0, 1.0]
    }

    fn flat(p: &[Pose]) -> Vec<f64> {
        p.iter().flatten().copied().collect()
    }

    fn run(times: &[f64], poses: &[Pose], q: &[f64], gap: f64) -> Result<(Vec<f64>, Vec<bool>)> {
        let mut out = vec![0.0; 16 * q.len()];
        let mut valid = vec![false; q.len()];
        resample_poses(times, &flat(poses), q, gap, &mut out, &mut valid)?;
        Ok((out, valid))
    }

    #[test]
    fn a_trajectory_grown_sample_by_sample_gives_the_bits_of_resample_poses() {
        let poses: Vec<Pose> =
            (0..200).map(|i| pose(0.03 * i as f64 + 0.2 * (i as f64 * 0.7).sin(), 0.5 * i as f64)).collect();
        let times: Vec<f64> = (0..200).map(|i| 0.01 * i as f64 + if i > 120 { 0.3 } else { 0.0 }).collect();
        let q: Vec<f64> = (0..500).map(|i| -0.05 + 0.0051 * i as f64).collect();
        let mut grown = Trajectory::default();
        for (t, p) in times.iter().zip(&poses) {
            grown.append(*t, p).unwrap();
        }
        let whole = Trajectory::new(&times, &flat(&poses)).unwrap();
        let (want, want_ok) = run(&times, &poses, &q, 0.05).unwrap();
        for tr in [&grown, &whole] {
            let (mut got, mut ok) = (vec![0.0; 16 * q.len()], vec![false; q.len()]);
            tr.at(&q, 0.05, &mut got, &mut ok).unwrap();
            assert_eq!(
                got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            assert_eq!(ok, want_ok);
        }
        assert!(grown.clone().append(times[199], &poses[0]).is_err());
        assert!(grown.clone().append(9.0, &[2.0; 16]).is_err());
        assert!(Trajectory::default().at(&q, 0.05, &mut vec![0.0; 16 * q.len()], &mut vec![false; q.len()]).is_err());
    }

    #[test]
    fn midpoint_is_halfway_on_the_geodesic() {
        let (out, valid) = run(&[0.0, 1.0], &[pose(0.0, 0.0), pose(1.0, 10.0)], &[0.5], 2.0).unwrap();
        assert!(valid[0]);
        let p: Pose = out[..16].try_into().unwrap();
        let expect = pose(0.5, 5.0);
        assert!(p.iter().zip(&expect).all(|(a, b)| (a - b).abs() < 1e-14));
    }

    #[test]
    fn sample_times_return_samples_exactly() {
        let poses = [pose(0.1, 1.0), pose(0.2, 2.0), pose(0.4, 3.0)];
        let (out, valid) = run(&[0.0, 0.5, 1.0], &poses, &[0.0, 0.5, 1.0], 1.0).unwrap();
        assert_eq!(out, flat(&poses));
        assert_eq!(valid, vec![true; 3]);
    }

    #[test]
    fn out_of_range_and_gaps_are_invalid() {
        let poses = [pose(0.1, 1.0), pose(0.2, 2.0), pose(0.4, 3.0)];
        let (out, valid) = run(&[0.0, 0.5, 3.0], &poses, &[-1.0, 0.25, 1.0, 4.0], 1.0).unwrap();
        assert_eq!(valid, vec![false, true, false, false]);
        assert_eq!(&out[..16], &poses[0][..]);
        assert_eq!(&out[48..], &poses[2][..]);
    }

    #[test]
    fn bad_input_names_index() {
        let poses = [IDENTITY, IDENTITY];
        assert!(run(&[0.0, 0.0], &poses, &[0.0], 1.0).unwrap_err().0.contains("times[1]"));
        assert!(run(&[0.0, f64::NAN], &poses, &[0.0], 1.0).unwrap_err().0.contains("times[1]"));
        assert!(run(&[0.0, 1.0], &poses, &[f64::INFINITY], 1.0).unwrap_err().0.contains("query_times[0]"));
        assert!(run(&[0.0, 1.0], &poses, &[0.0], 0.0).unwrap_err().0.contains("max_gap"));
        let mut bad = IDENTITY;
        bad[5] = 3.0;
        assert!(run(&[0.0, 1.0], &[IDENTITY, bad], &[0.0], 1.0).unwrap_err().0.contains("poses[1]"));
        assert!(run(&[], &[], &[0.0], 1.0).is_err());
    }

    #[test]
    fn parallel_path_equals_serial_path() {
        let n = 200;
        let times: Vec<f64> = (0..n).map(|i| i as f64 * 0.005).collect();
        let poses: Vec<Pose> = (0..n).map(|i| pose(i as f64 * 0.01, i as f64)).collect();
        let q: Vec<f64> = (0..PARALLEL_THRESHOLD + 7).map(|i| i as f64 * 1e-4 - 0.01).collect();
        let (par, vpar) = run(&times, &poses, &q, 0.5).unwrap();
        let flat_poses = flat(&poses);
        let stream = PoseStream::new(&times, &flat_poses).unwrap();
        for (i, &t) in q.iter().enumerate() {
            let (p, v) = stream.at(t, 0.5);
            assert_eq!(&par[16 * i..16 * i + 16], &p[..]);
            assert_eq!(vpar[i], v);
        }
        // consecutive interpolated rotations change smoothly
        for i in 1..q.len() {
            let a: Pose = par[16 * (i - 1)..16 * i].try_into().unwrap();
            let b: Pose = par[16 * i..16 * i + 16].try_into().unwrap();
            assert!(rotation_angle_between(&a, &b) < 0.01);
        }
    }

    #[test]
    fn query_order_does_not_change_results() {
        let n = 50;
        let times: Vec<f64> = (0..n).map(|i| i as f64 * 0.01 + (i % 3) as f64 * 1e-3).collect();
        let poses: Vec<Pose> = (0..n).map(|i| pose((i as f64 * 0.37).sin(), i as f64)).collect();
        let sorted: Vec<f64> = (0..997).map(|i| -0.02 + i as f64 * 0.00055).collect();
        // a fixed scramble of the same queries
        let scrambled: Vec<f64> = (0..997).map(|i| sorted[(i * 389) % 997]).collect();
        let (a, va) = run(&times, &poses, &sorted, 0.5).unwrap();
        let (b, vb) = run(&times, &poses, &scrambled, 0.5).unwrap();
        for i in 0..997 {
            let j = (i * 389) % 997;
            assert_eq!(&b[16 * i..16 * i + 16], &a[16 * j..16 * j + 16]);
            assert_eq!(vb[i], va[j]);
        }
    }

    #[test]
    fn nearest_matching() {
        let times = [0.0, 1.0, 2.0];
        let q = [-5.0, 0.4, 0.5, 0.6, 2.5];
        let mut idx = [0usize; 5];
        let mut dt = [0.0; 5];
        nearest_indices(&times, &q, &mut idx, &mut dt).unwrap();
        assert_eq!(idx, [0, 0, 0, 1, 2]);
        assert_eq!(dt, [5.0, -0.4, -0.5, 0.4, -0.5]);
    }
}
