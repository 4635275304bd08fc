//! Registration: closed-form rigid (and similarity) registration of paired points, ICP against
//! a surface model, and frame-by-frame bone tracking.

pub mod icp;
pub mod rigid;
pub mod track;
