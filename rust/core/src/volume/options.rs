//! What a reconstruction is asked to do: the output grid, interpolation, compounding and the
//! frame masks (clip rectangle, fan, pixel rejection).

use crate::error::{CoreError, Result};

/// Output grid: voxel (i, j, k) is centred at `origin + spacing * (i, j, k)` in the Reference
/// frame (millimetres). Axis-aligned with Reference, as PLUS's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    pub origin: [f64; 3],
    pub spacing: [f64; 3],
    /// (nx, ny, nz)
    pub dims: [usize; 3],
}

impl Grid {
    pub fn voxels(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn check(&self) -> Result<()> {
        if self.origin.iter().any(|v| !v.is_finite()) {
            return Err(CoreError::new(format!("origin must be finite, got {:?}", self.origin)));
        }
        if self.spacing.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(CoreError::new(format!("spacing must be finite and > 0, got {:?}", self.spacing)));
        }
        if self.dims.contains(&0) {
            return Err(CoreError::new(format!("dimensions must all be >= 1, got {:?}", self.dims)));
        }
        if self.dims.iter().any(|&d| d > i32::MAX as usize / 2) {
            return Err(CoreError::new(format!("dimensions {:?} are too large", self.dims)));
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    Nearest,
    Linear,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compounding {
    Mean,
    Maximum,
    Latest,
    Importance,
}

/// Fan geometry of a curvilinear or sector probe, in image pixels (PLUS's FanOriginPixel,
/// FanAnglesDeg, FanRadiusStartPixel, FanRadiusStopPixel). Angles are measured from the image
/// y axis (depth), positive towards +x; radii in pixel-spacing units from the origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fan {
    pub origin: [f64; 2],
    pub angles_deg: [f64; 2],
    pub radius_start: f64,
    pub radius_stop: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    pub interpolation: Interpolation,
    pub compounding: Compounding,
    /// (origin x, origin y, size x, size y) in pixels.
    pub clip: Option<[f64; 4]>,
    pub fan: Option<Fan>,
    /// Pixels whose mean over components is below this are not inserted.
    pub pixel_rejection: Option<f64>,
    /// PLUS's "FULL" fixed-point arithmetic instead of the double-precision path.
    pub plus_compatible: bool,
    /// Image pixel spacing (x, y) in mm; PLUS sequences use 1 and put the scale in ImageToProbe.
    pub pixel_spacing: [f64; 2],
}

impl Default for Options {
    fn default() -> Self {
        Options {
            interpolation: Interpolation::Nearest,
            compounding: Compounding::Mean,
            clip: None,
            fan: None,
            pixel_rejection: None,
            plus_compatible: false,
            pixel_spacing: [1.0, 1.0],
        }
    }
}

impl Options {
    pub fn check(&self) -> Result<()> {
        if let Some(c) = self.clip {
            if c.iter().any(|v| !v.is_finite()) || c[2] <= 0.0 || c[3] <= 0.0 {
                return Err(CoreError::new(format!("clip_rectangle must be finite with a positive size, got {c:?}")));
            }
        }
        if let Some(f) = self.fan {
            let vals = [f.origin[0], f.origin[1], f.angles_deg[0], f.angles_deg[1], f.radius_start, f.radius_stop];
            if vals.iter().any(|v| !v.is_finite()) {
                return Err(CoreError::new(format!("fan parameters must be finite, got {f:?}")));
            }
            if f.angles_deg.iter().any(|a| a.abs() >= 90.0) {
                return Err(CoreError::new(format!(
                    "fan angles must lie in (-90, 90) degrees, got {:?}",
                    f.angles_deg
                )));
            }
            if f.radius_start < 0.0 || f.radius_stop <= f.radius_start {
                return Err(CoreError::new(format!(
                    "fan radii must satisfy 0 <= start < stop, got start {} and stop {}",
                    f.radius_start, f.radius_stop
                )));
            }
        }
        if let Some(t) = self.pixel_rejection {
            if !t.is_finite() {
                return Err(CoreError::new("pixel_rejection_threshold must be finite"));
            }
        }
        if self.pixel_spacing.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(CoreError::new(format!("pixel spacing must be finite and > 0, got {:?}", self.pixel_spacing)));
        }
        Ok(())
    }
}

/// Compounding modes as const-generic parameters of the insertion loops.
pub(crate) mod mode {
    pub const MEAN: u8 = 0;
    pub const MAXIMUM: u8 = 1;
    pub const LATEST: u8 = 2;
    pub const IMPORTANCE: u8 = 3;
}

/// Calls `$f::<$t, LINEAR, MODE>($args)` with the interpolation and the compounding of `$opts`
/// as const parameters, so that each combination compiles to its own loop.
macro_rules! dispatch {
    ($opts:expr, $f:ident::<$t:ty>($($arg:expr),* $(,)?)) => {{
        use $crate::volume::options::{mode, Compounding, Interpolation};
        let linear = $opts.interpolation == Interpolation::Linear;
        macro_rules! go {
            ($m:expr) => {
                if linear { $f::<$t, true, { $m }>($($arg),*) } else { $f::<$t, false, { $m }>($($arg),*) }
            };
        }
        match $opts.compounding {
            Compounding::Mean => go!(mode::MEAN),
            Compounding::Maximum => go!(mode::MAXIMUM),
            Compounding::Latest => go!(mode::LATEST),
            Compounding::Importance => go!(mode::IMPORTANCE),
        }
    }};
}
pub(crate) use dispatch;
