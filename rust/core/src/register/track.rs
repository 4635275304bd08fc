//! Frame-by-frame bone tracking: ICP warm-started from the last pose, with a speed gate.
//!
//! Each frame's points (e.g. the echoes of an A-mode brace, in the brace frame) are registered
//! to the bone model starting from the last accepted pose. ICP's final pose is taken when the
//! movement it implies is plausible: the largest displacement of the frame's points between
//! the last accepted pose and this one at most `max_speed` times the time since it, plus a
//! `jitter` allowance for the estimate's own noise. Otherwise the lowest-cost pose
//! ICP went through that is plausible is taken (`SpeedLimited`), and when that is only the
//! start, the last pose is kept (`Implausible`), as the A-mode tracking literature does. A bad
//! frame (too few finite points, too few pairs, degenerate geometry, a timestamp not after the
//! last accepted one) never fails: it keeps the last pose and says why. Only accepted frames
//! move the clock the speed is measured from, so the gate widens while frames are rejected and
//! a real fast movement is caught up with.

use crate::error::{CoreError, Result};
use crate::geometry::{rigidity_defect, transform_point, RIGID_TOLERANCE};
use crate::register::icp::{check_options, icp_run, Correspondence, IcpOptions, Iterate, Scratch, Stop, ILL};
use crate::spatial::surface::Hint;
use crate::spatial::surface::SurfaceModel;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerOptions {
    pub icp: IcpOptions,
    /// the fastest plausible bone movement, mm/s
    pub max_speed: f64,
    /// displacement allowed on top of `max_speed` times the time step, mm: the pose estimate's
    /// own frame-to-frame noise (0.3 mm of echo noise moves 25 points' pose by up to about
    /// 0.5 mm, which at 100 frames/s alone reads as 50 mm/s)
    pub jitter: f64,
    /// fewest finite points of positive weight a frame needs
    pub min_points: usize,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            icp: IcpOptions {
                max_iterations: 20,
                tolerance: 0.01,
                correspondence: Correspondence::Walk,
                ..IcpOptions::default()
            },
            max_speed: 100.0,
            jitter: 1.0,
            min_points: 6,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackStatus {
    /// ICP's pose, plausible
    Tracked = 0,
    /// an earlier pose of ICP's: its later ones implied an implausible speed
    SpeedLimited = 1,
    /// every pose ICP found implied an implausible speed: the last pose kept
    Implausible = 2,
    /// fewer than `min_points` finite points of positive weight: the last pose kept
    TooFewPoints = 3,
    /// fewer than 6 points paired within the maximum distance: the last pose kept
    TooFewCorrespondences = 4,
    /// the points cannot fix a pose (normal equations without solution or with a condition
    /// number above 1e8): the last pose kept
    Degenerate = 5,
    /// a timestamp not finite or not after the last accepted frame's: the last pose kept
    BadTimestamp = 6,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackState {
    /// 4x4 row-major PointsToModel
    pub transform: [f64; 16],
    pub status: TrackStatus,
    pub timestamp: f64,
    /// weighted RMS point-to-plane residual at the pose given (NaN when no ICP ran)
    pub rms: f64,
    /// ICP steps taken this frame
    pub iterations: usize,
    /// whether the pose given is the last accepted one
    pub kept_previous: bool,
    /// the bone speed ICP's final pose implied, mm/s (0 on the first frame, NaN when no ICP ran)
    pub speed: f64,
    pub inliers: usize,
    /// whether ICP met its tolerance (rather than its iteration limit)
    pub converged: bool,
}

pub struct BoneTracker {
    pose: [f64; 16],
    last_time: Option<f64>,
    o: TrackerOptions,
    /// each point's closest-point hint from the last frame (the same answers, sooner)
    hints: Vec<Hint>,
    /// ICP's buffers and the poses it went through, kept from frame to frame
    scratch: Scratch,
    seen: Vec<Iterate>,
    used: Vec<usize>,
    before: Vec<[f64; 3]>,
}

impl BoneTracker {
    pub fn new(init: &[f64; 16], o: TrackerOptions) -> Result<Self> {
        if let Some(why) = rigidity_defect(init, RIGID_TOLERANCE) {
            return Err(CoreError::new(format!("init is not a rigid transform: {why}")));
        }
        if !(o.max_speed > 0.0) {
            return Err(CoreError::new(format!("max_speed must be > 0 mm/s, got {}", o.max_speed)));
        }
        if !(o.jitter >= 0.0 && o.jitter.is_finite()) {
            return Err(CoreError::new(format!("jitter must be finite and >= 0 mm, got {}", o.jitter)));
        }
        if o.min_points < 6 {
            return Err(CoreError::new(format!(
                "min_points must be >= 6 (a pose has 6 unknowns), got {}",
                o.min_points
            )));
        }
        check_options(&o.icp)?;
        Ok(BoneTracker {
            pose: *init,
            last_time: None,
            o,
            hints: Vec::new(),
            scratch: Scratch::default(),
            seen: Vec::new(),
            used: Vec::new(),
            before: Vec::new(),
        })
    }

    /// The last accepted pose (PointsToModel).
    pub fn pose(&self) -> [f64; 16] {
        self.pose
    }

    /// The time of the last accepted frame, if any.
    pub fn last_time(&self) -> Option<f64> {
        self.last_time
    }

    /// Starts again from `pose`, forgetting the clock.
    pub fn reset(&mut self, pose: &[f64; 16]) -> Result<()> {
        if let Some(why) = rigidity_defect(pose, RIGID_TOLERANCE) {
            return Err(CoreError::new(format!("pose is not a rigid transform: {why}")));
        }
        self.pose = *pose;
        self.last_time = None;
        Ok(())
    }

    /// One frame: its points (their own frame), optional weights (one per point, >= 0) and its
    /// time in seconds. Errors only for weights of the wrong length or negative/non-finite ones
    /// (a caller's mistake, not a bad frame).
    pub fn update(
        &mut self,
        model: &SurfaceModel,
        points: &[[f64; 3]],
        weights: Option<&[f64]>,
        timestamp: f64,
    ) -> Result<TrackState> {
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
        let keep = |status, rms, iterations, speed, inliers| TrackState {
            transform: self.pose,
            status,
            timestamp,
            rms,
            iterations,
            kept_previous: true,
            speed,
            inliers,
            converged: false,
        };
        let dt = match self.last_time {
            _ if !timestamp.is_finite() => return Ok(keep(TrackStatus::BadTimestamp, f64::NAN, 0, f64::NAN, 0)),
            Some(t) if timestamp <= t => return Ok(keep(TrackStatus::BadTimestamp, f64::NAN, 0, f64::NAN, 0)),
            Some(t) => Some(timestamp - t),
            None => None,
        };
        // (the buffers kept from frame to frame)
        let (mut used, mut before, mut seen) =
            (std::mem::take(&mut self.used), std::mem::take(&mut self.before), std::mem::take(&mut self.seen));
        used.clear();
        used.extend(
            (0..points.len())
                .filter(|&i| points[i].iter().all(|v| v.is_finite()) && weights.is_none_or(|w| w[i] > 0.0)),
        );
        if used.len() < self.o.min_points {
            return Ok(keep(TrackStatus::TooFewPoints, f64::NAN, 0, f64::NAN, 0));
        }
        let start = self.pose;
        // the points where the last pose puts them, once, and how far a pose moves them from there
        before.clear();
        before.extend(used.iter().map(|&i| transform_point(&start, &points[i])));
        // the largest distance a point moved (the square root of the largest square: the same
        // bits, one root instead of one a point)
        let moved = |m: &[f64; 16]| {
            used.iter()
                .zip(&before)
                .map(|(&i, b)| {
                    let a = transform_point(m, &points[i]);
                    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
                })
                .fold(0.0, f64::max)
                .sqrt()
        };
        let limit = dt.map_or(f64::INFINITY, |dt| self.o.max_speed * dt + self.o.jitter);
        // every pose ICP goes through, for the plausible one of lowest cost should its result
        // move too far (rare: so the moves are measured only then)
        seen.clear();
        // the condition number matters only above the threshold (`icp_run`)
        let r = icp_run(
            model,
            points,
            &start,
            weights,
            &self.o.icp,
            &mut self.hints,
            &mut self.scratch,
            &mut |it| seen.push(*it),
            false,
            false,
        )?;
        let shift = moved(&r.transform);
        // the plausible pose of lowest cost (the latest of equal cost), should the result be
        // too far
        let mut best: Option<Iterate> = None;
        if shift > limit {
            for it in &seen {
                if moved(&it.transform) <= limit && best.is_none_or(|b| it.cost <= b.cost) {
                    best = Some(*it);
                }
            }
        }
        (self.used, self.before, self.seen) = (used, before, seen);
        let inliers = r.inliers.iter().filter(|&&b| b).count();
        let speed = dt.map_or(0.0, |dt| shift / dt);
        let failed = match r.stop {
            Stop::TooFewCorrespondences => Some(TrackStatus::TooFewCorrespondences),
            Stop::Degenerate => Some(TrackStatus::Degenerate),
            _ if !(r.condition <= ILL) => Some(TrackStatus::Degenerate),
            Stop::Converged | Stop::MaxIterations => None,
        };
        if let Some(status) = failed {
            return Ok(keep(status, f64::NAN, r.iterations, f64::NAN, inliers));
        }
        let converged = r.stop == Stop::Converged;
        let (transform, status, rms, inliers) = if shift <= limit {
            (r.transform, TrackStatus::Tracked, r.rms_plane, inliers)
        } else {
            match best {
                Some(b) if b.iteration > 0 => (b.transform, TrackStatus::SpeedLimited, b.rms, b.inliers),
                // only the start was plausible
                b => {
                    return Ok(keep(
                        TrackStatus::Implausible,
                        b.map_or(f64::NAN, |b| b.rms),
                        r.iterations,
                        speed,
                        b.map_or(0, |b| b.inliers),
                    ))
                }
            }
        };
        self.pose = transform;
        self.last_time = Some(timestamp);
        Ok(TrackState {
            transform,
            status,
            timestamp,
            rms,
            iterations: r.iterations,
            kept_previous: false,
            speed,
            inliers,
            converged,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed 40 x 30 x 20 mm box, outward wound.
    fn cuboid() -> SurfaceModel {
        let (a, b, c) = (40.0, 30.0, 20.0);
        let v = [
            [0.0, 0.0, 0.0],
            [a, 0.0, 0.0],
            [a, b, 0.0],
            [0.0, b, 0.0],
            [0.0, 0.0, c],
            [a, 0.0, c],
            [a, b, c],
            [0.0, b, c],
        ];
        let f = [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ];
        SurfaceModel::new(&v, &f).unwrap()
    }

    /// Points on three faces of the box (model frame).
    fn on_box() -> Vec<[f64; 3]> {
        let mut p = Vec::new();
        for k in 0..4 {
            let s = 3.0 + 7.0 * k as f64;
            p.push([s, 0.0, 2.0 + 4.0 * k as f64]); // y = 0
            p.push([0.0, 2.0 + 6.0 * k as f64, 3.0 + 3.0 * k as f64]); // x = 0
            p.push([5.0 + 8.0 * k as f64, 4.0 + 5.0 * k as f64, 20.0]); // z = 20
        }
        p
    }

    fn shift(x: f64) -> [f64; 16] {
        [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    }

    #[test]
    fn tracks_gates_and_keeps_the_last_pose_on_bad_frames() {
        let model = cuboid();
        let pts = on_box();
        // the points seen from a frame shifted by -x: PointsToModel = shift(x)
        let seen = |x: f64| pts.iter().map(|p| [p[0] - x, p[1], p[2]]).collect::<Vec<_>>();
        let mut t = BoneTracker::new(&shift(0.5), TrackerOptions::default()).unwrap();
        let s = t.update(&model, &seen(0.0), None, 0.0).unwrap();
        assert_eq!(s.status, TrackStatus::Tracked);
        assert!((s.transform[3] - 0.0).abs() < 1e-6 && !s.kept_previous);
        // 0.5 mm in 10 ms is 50 mm/s: plausible
        let s = t.update(&model, &seen(0.5), None, 0.01).unwrap();
        assert_eq!(s.status, TrackStatus::Tracked);
        assert!((s.transform[3] - 0.5).abs() < 1e-6 && (s.speed - 50.0).abs() < 1e-3);
        // 5 mm in 10 ms: beyond 100 mm/s plus 1 mm of jitter
        let s = t.update(&model, &seen(5.5), None, 0.02).unwrap();
        assert!(matches!(s.status, TrackStatus::SpeedLimited | TrackStatus::Implausible), "{:?}", s.status);
        assert!((s.transform[3] - 0.5).abs() <= 100.0 * 0.01 + 1.0 + 1e-9);
        let last = t.pose();
        for (frame, time, status) in [
            (vec![[f64::NAN; 3]; 12], 0.03, TrackStatus::TooFewPoints),
            (seen(0.5), 0.0, TrackStatus::BadTimestamp),
            (seen(0.5), f64::NAN, TrackStatus::BadTimestamp),
            (seen(500.0), 0.04, TrackStatus::TooFewCorrespondences),
            (vec![seen(0.5)[0]; 12], 0.05, TrackStatus::Degenerate),
        ] {
            let s = t.update(&model, &frame, None, time).unwrap();
            assert_eq!(s.status, status);
            assert!(s.kept_previous && s.transform == last);
        }
        assert!(t.update(&model, &seen(0.5), Some(&[1.0; 3]), 0.06).is_err());
        // the clock only moved with accepted frames, so a later frame may move farther
        let s = t.update(&model, &seen(5.5), None, 0.1).unwrap();
        assert_eq!(s.status, TrackStatus::Tracked, "{s:?}");
    }

    /// A bumpy sphere of radius about 20 mm, finely tessellated (about 5,000 triangles).
    fn bumpy() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let (n, m) = (40, 64);
        let mut v = Vec::new();
        for i in 0..=n {
            let th = std::f64::consts::PI * i as f64 / n as f64;
            for j in 0..m {
                let ph = std::f64::consts::TAU * j as f64 / m as f64;
                let r = 20.0 + 0.8 * (3.0 * th).sin() * (5.0 * ph).cos();
                v.push([r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]);
            }
        }
        let at = |i: usize, j: usize| (i * m + j % m) as u32;
        let mut f = Vec::new();
        for i in 0..n {
            for j in 0..m {
                f.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                f.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        (v, f)
    }

    #[test]
    fn hints_and_the_band_leave_every_frame_s_bits_alone() {
        use crate::spatial::band::BandOptions;
        let (v, f) = bumpy();
        let mut banded = SurfaceModel::new(&v, &f).unwrap();
        banded
            .set_band(Some(BandOptions { reach: 3.0, cell: banded.mean_edge(), memory_limit: 1 << 30, build_after: 0 }))
            .unwrap();
        let plain = SurfaceModel::new(&v, &f).unwrap();
        // 25 points on the upper half (0.2 mm off the surface), seen from a frame that turns
        // and slides a little each frame
        let pts: Vec<[f64; 3]> = (0..25)
            .map(|k| {
                let (th, ph) = (0.3 + 0.05 * k as f64, 0.7 * k as f64);
                let q = banded
                    .closest([30.0 * th.sin() * ph.cos(), 30.0 * th.sin() * ph.sin(), 30.0 * th.cos()], 50.0)
                    .unwrap();
                std::array::from_fn(|a| q.point[a] + 0.2 * (k as f64 * 1.7).sin() * q.normal[a])
            })
            .collect();
        let pose = |k: usize| {
            let (a, x) = (0.002 * k as f64, 0.03 * k as f64);
            [a.cos(), -a.sin(), 0.0, x, a.sin(), a.cos(), 0.0, 0.5 * x, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
        };
        let (mut a, mut b) = (
            BoneTracker::new(&pose(0), TrackerOptions::default()).unwrap(),
            BoneTracker::new(&pose(0), TrackerOptions::default()).unwrap(),
        );
        let mut tracked = 0;
        for k in 0..60 {
            // the points as seen: the inverse of the pose applied to them
            let m = pose(k + 1);
            let seen: Vec<[f64; 3]> = pts
                .iter()
                .map(|p| {
                    let d = [p[0] - m[3], p[1] - m[7], p[2] - m[11]];
                    [
                        m[0] * d[0] + m[4] * d[1] + m[8] * d[2],
                        m[1] * d[0] + m[5] * d[1] + m[9] * d[2],
                        m[2] * d[0] + m[6] * d[1] + m[10] * d[2],
                    ]
                })
                .collect();
            let (sa, sb) = (
                a.update(&banded, &seen, None, k as f64 * 0.01).unwrap(),
                b.update(&plain, &seen, None, k as f64 * 0.01).unwrap(),
            );
            assert_eq!(sa, sb, "frame {k}");
            tracked += (sa.status == TrackStatus::Tracked) as usize;
        }
        assert!(tracked > 50, "{tracked} of 60 frames tracked");
    }

    #[test]
    fn bad_options_are_errors() {
        let o = TrackerOptions::default();
        assert!(BoneTracker::new(&shift(0.0), TrackerOptions { max_speed: 0.0, ..o }).is_err());
        assert!(BoneTracker::new(&shift(0.0), TrackerOptions { jitter: -1.0, ..o }).is_err());
        assert!(BoneTracker::new(&shift(0.0), TrackerOptions { min_points: 5, ..o }).is_err());
        let mut scaled = shift(0.0);
        scaled[0] = 2.0;
        assert!(BoneTracker::new(&scaled, o).is_err());
    }
}
