#![doc = include_str!("../README.md")]

pub mod experiment;
pub mod figure;
pub mod reproduce;

pub use ipmc_control as control;
pub use ipmc_ident as ident;
pub use ipmc_plant as plant;
pub use ipmc_vision as vision;
