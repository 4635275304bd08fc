//! Registration: closed-form rigid (and similarity) registration of paired points.

pub mod rigid;
