//! # ipmc-vision: camera measurement of the IPMC free end
//!
//! (Crate overview: written when the tracker lands.)

pub use ipmc_plant;

mod error;

pub mod calib;
pub mod detect;
pub mod overlay;
pub mod pipeline;
pub mod route;
pub mod signals;
pub mod source;
pub mod synth;
pub mod tracker;

pub use error::{Error, Result};
