//! The recording's own echo levels, for validity relative to them: bone is the strongest
//! reflector a brace's transducers see, so in a line that misses it (bone absent, or beyond the
//! record) the strongest echo is a soft-tissue interface, far weaker than the recording's bone
//! echoes but often above a fixed threshold.

use crate::error::{CoreError, Result};

/// Running levels over the last `history` frames: the frame level (the median over those frames
/// of each frame's 75th percentile of confidence) and each line's level (the 75th percentile of
/// that line's confidences over those frames). An echo stays valid only if its confidence is at
/// least `relative` times the lower of the two: a line whose beam meets the bone obliquely keeps
/// its weaker echoes (its own level is lower), and a line that sees only tissue for a while is
/// still held to the frame level.
#[derive(Clone, Debug)]
pub struct RecordingLevels {
    relative: f64,
    history: usize,
    n_lines: usize,
    /// frames seen (the rings' fill is the lesser of this and `history`)
    frames: usize,
    /// ring of frame levels, and of confidences (frame-major: slot * n_lines + line)
    frame_levels: Vec<f64>,
    confidences: Vec<f64>,
    scratch: Vec<f64>,
    /// the last frame's floors, per line
    floors: Vec<f64>,
}

/// numpy's default ("linear") percentile of `v`, which it sorts; `q` in [0, 1].
fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    let h = (v.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    if lo + 1 >= v.len() {
        return v[v.len() - 1];
    }
    v[lo] + (h - lo as f64) * (v[lo + 1] - v[lo])
}

impl RecordingLevels {
    pub fn new(relative: f64, history: usize, n_lines: usize) -> Result<Self> {
        if !(0.0..1.0).contains(&relative) {
            return Err(CoreError::new(format!("relative must be a fraction in [0, 1), got {relative}")));
        }
        if history == 0 {
            return Err(CoreError::new("history must be at least 1 frame"));
        }
        Ok(RecordingLevels {
            relative,
            history,
            n_lines,
            frames: 0,
            frame_levels: vec![0.0; history],
            confidences: vec![0.0; history * n_lines],
            scratch: Vec::with_capacity(history.max(n_lines)),
            floors: vec![0.0; n_lines],
        })
    }

    /// Forgets every frame (a new recording).
    pub fn reset(&mut self) {
        self.frames = 0;
    }

    /// The frame level so far (None before the first frame).
    pub fn frame_level(&mut self) -> Option<f64> {
        let n = self.frames.min(self.history);
        if n == 0 {
            return None;
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.frame_levels[..n]);
        Some(percentile(&mut self.scratch, 0.5))
    }

    /// Takes in one frame's confidences (one per line, in order) and returns each line's floor:
    /// an echo below it is not valid.
    pub fn update(&mut self, confidences: impl IntoIterator<Item = f64>) -> &[f64] {
        let slot = self.frames % self.history;
        let row = &mut self.confidences[slot * self.n_lines..(slot + 1) * self.n_lines];
        let mut count = 0;
        for (c, v) in row.iter_mut().zip(confidences) {
            *c = v;
            count += 1;
        }
        debug_assert_eq!(count, self.n_lines);
        if self.n_lines == 0 {
            return &self.floors;
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(row);
        self.frame_levels[slot] = percentile(&mut self.scratch, 0.75);
        self.frames += 1;
        let n = self.frames.min(self.history);
        let frame = self.frame_level().unwrap_or(0.0);
        for line in 0..self.n_lines {
            self.scratch.clear();
            self.scratch.extend((0..n).map(|s| self.confidences[s * self.n_lines + line]));
            let own = percentile(&mut self.scratch, 0.75);
            self.floors[line] = self.relative * frame.min(own);
        }
        &self.floors
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// which of the frame's echoes (confidences) stay valid
    fn valid(lv: &mut RecordingLevels, frame: [f64; 3]) -> [bool; 3] {
        let floors = lv.update(frame).to_vec();
        [0, 1, 2].map(|i| frame[i] >= 6.0 && frame[i] >= floors[i])
    }

    #[test]
    fn percentiles_are_numpys() {
        assert_eq!(percentile(&mut [3.0, 1.0, 2.0, 4.0], 0.75), 3.25);
        assert_eq!(percentile(&mut [5.0], 0.75), 5.0);
        assert_eq!(percentile(&mut [2.0, 1.0], 0.5), 1.5);
    }

    #[test]
    fn a_tissue_echo_in_a_line_that_usually_sees_bone_is_invalid_and_weak_lines_keep_theirs() {
        let mut lv = RecordingLevels::new(0.5, 8, 3).unwrap();
        // lines 0 and 1 see bone at 24, line 2 meets it obliquely at 9
        for _ in 0..8 {
            assert_eq!(valid(&mut lv, [24.0, 24.0, 9.0]), [true; 3]);
        }
        assert_eq!(valid(&mut lv, [8.0, 24.0, 8.5]), [false, true, true]);
        assert_eq!(lv.frame_level(), Some(24.0));
        lv.reset();
        assert_eq!(lv.frame_level(), None);
        assert_eq!(valid(&mut lv, [8.0, 24.0, 8.5]), [true; 3], "a first frame is judged on its own lines");
    }

    #[test]
    fn bad_settings_are_refused() {
        assert!(RecordingLevels::new(1.0, 8, 3).is_err());
        assert!(RecordingLevels::new(-0.1, 8, 3).is_err());
        assert!(RecordingLevels::new(0.5, 0, 3).is_err());
    }
}
