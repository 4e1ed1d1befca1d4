//! # ipmc-ident: black-box identification of IPMC actuators (in progress)

pub mod arx;
pub mod dataset;
mod error;
pub mod metrics;
pub mod modal;
pub mod model;
pub mod oe;
pub mod reduce;
pub mod select;

pub use error::{Error, Result};
pub use ipmc_plant;
pub use model::{ModelSpec, PolyModel};
