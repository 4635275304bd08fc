//! Registration: closed-form rigid (and similarity) registration of paired points.

pub mod icp;
pub mod rigid;
