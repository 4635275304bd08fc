//! Calibration cores: a small dense Levenberg-Marquardt solver and the least-squares problems
//! that run it in loops (the joint hand-eye refinement, point-target probe calibration).

pub mod hand_eye;
pub mod lm;
pub mod point_target;
pub mod so3;
