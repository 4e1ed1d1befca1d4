#![doc = include_str!("../README.md")]

mod error;
pub mod experiment;
pub mod figure;
pub mod reproduce;

pub use error::{Error, Result};
