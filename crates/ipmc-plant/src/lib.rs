//! Discrete LTI systems and models of IPMC actuators (docs in progress).

mod c2d;
mod error;
pub mod model;
pub mod geometry;
pub mod poly;
pub mod sensors;
pub mod signals;
mod saturation;
mod sim;
mod ss;
mod tf;

pub use c2d::{ContinuousTf, Discretization};
pub use error::{Error, Result};
pub use model::{IpmcModel, PAPER_ALPHA};
pub use poly::Complex64;
pub use saturation::{PAPER_LIMIT_V, Saturation};
pub use sim::{DiscreteSystem, Filter};
pub use ss::{StateSpace, StateSpaceSimulator};
pub use tf::{FeedbackSign, TransferFunction};
