#![doc = include_str!("../README.md")]

pub use ipmc_control as control;
pub use ipmc_ident as ident;
pub use ipmc_plant as plant;
pub use ipmc_vision as vision;
