//! # ipmc-control (in progress)

pub mod closed_loop;
pub mod controller;
mod error;
pub mod metrics;
pub mod pid;

pub use controller::Controller;
pub use error::{Error, Result};
pub use ipmc_plant;
