#![doc = include_str!("../README.md")]

pub mod experiment;
pub mod figure;
pub mod reproduce;
