//! A-mode ultrasound: echo detection in RF lines (filters, envelope, echo position and
//! confidence per transducer).

pub mod detect;
pub mod filters;
pub mod levels;
pub mod twente;
pub mod zero_phase;
