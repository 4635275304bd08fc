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
    quats: Vec<Quat>,
}

impl<'a> PoseStream<'a> {
    /// Validates `times` (finite, strictly increasing) and `poses` (`16 * n` values, rigid).
    pub fn new(times: &'a [f64], poses: &'a [f64]) -> Result<Self> {
        if times.is_empty() {
            return Err(CoreError::new("times must hold at least one sample"));
        }
        check_increasing(times, "times")?;
        let poses = as_poses(poses, times.len(), "poses")?;
        for (i, p) in poses.iter().enumerate() {
            check_rigid(p, "poses", i)?;
        }
        let quats = poses.iter().map(nearest_rotation_quat).collect();
        Ok(PoseStream { times, poses, quats })
    }

    /// Pose at time `q` and whether it is valid (inside the sampled range, with neighbours no
    /// more than `max_gap` apart). A query equal to a sample time returns that sample's matrix
    /// bit for bit. Outside the range the nearest end pose is returned (invalid); inside a gap
    /// the interpolated pose is returned (invalid).
    pub fn at(&self, q: f64, max_gap: f64) -> (Pose, bool) {
        let n = self.times.len();
        let hi = self.times.partition_point(|&t| t <= q);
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
        let (t0, t1) = (self.times[lo], self.times[hi]);
        let gap = t1 - t0;
        let alpha = (q - t0) / gap;
        let mut out = self.poses[lo];
        quat_to_rotation(&slerp(&self.quats[lo], &self.quats[hi], alpha), &mut out);
        let (a, b) = (&self.poses[lo], &self.poses[hi]);
        for r in 0..3 {
            out[4 * r + 3] = a[4 * r + 3] + alpha * (b[4 * r + 3] - a[4 * r + 3]);
        }
        (out, gap <= max_gap)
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
    let work = |(q, (o, v)): (&f64, (&mut Pose, &mut bool))| {
        let (p, ok) = stream.at(*q, max_gap);
        *o = p;
        *v = ok;
    };
    if query.len() >= PARALLEL_THRESHOLD {
        query
            .par_chunks(CHUNK)
            .zip(out.par_chunks_mut(CHUNK).zip(out_valid.par_chunks_mut(CHUNK)))
            .for_each(|(qc, (oc, vc))| qc.iter().zip(oc.iter_mut().zip(vc.iter_mut())).for_each(work));
    } else {
        query.iter().zip(out.iter_mut().zip(out_valid.iter_mut())).for_each(work);
    }
    Ok(())
}

/// For each query time, the index of the nearest sample in `times` (ties go to the earlier
/// sample) and `times[index] - query`.
pub fn nearest_indices(
    times: &[f64],
    query: &[f64],
    out_index: &mut [usize],
    out_dt: &mut [f64],
) -> Result<()> {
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
