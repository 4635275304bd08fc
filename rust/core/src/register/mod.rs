//! Registration: closed-form rigid (and similarity) registration of paired points, ICP against
//! a surface model, pre-registration without a starting pose, and frame-by-frame bone tracking.

pub mod icp;
pub mod prereg;
pub mod rigid;
pub mod track;
