//! Discrete LTI systems and models of IPMC actuators (placeholder docs, rewritten below).

mod error;
pub mod sim;
pub mod geometry;
pub mod sensors;
pub mod signals;

pub use error::{Error, Result};
pub use sim::DiscreteSystem;
