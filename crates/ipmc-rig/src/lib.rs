//! # ipmc-rig: the paper's experiment on a real bench
//!
//! A live camera, a drive that cannot exceed ±3 V, and the controllers of `ipmc-control`
//! closing the loop in real time:
//!
//! - [`protocol`]: the framed, checksummed, versioned serial protocol the drive speaks
//!   (`docs/rig-protocol.md`), with resynchronisation after garbage.
//! - [`device`]: the drive's side of it (hard limit, 100 ms watchdog, latched faults), as the
//!   firmware in `firmware/` implements it.
//! - [`drive`]: the [`drive::Drive`] trait, the serial link ([`drive::SerialDrive`]) and the
//!   host's safety layer ([`drive::SafeDrive`]).
//! - [`camera`]: live frames from any [`ipmc_vision::source::FrameSource`] (a YUV4MPEG2 stream
//!   on standard input or a FIFO), stamped on arrival; a Y4M writer.
//! - [`emulator`]: a virtual rig on a pseudo-terminal: the strip at 1 kHz, its current, the
//!   laser, and the camera rendered in real time; fault injection.
//! - [`faults`]: open circuit, short, a stuck strip and a stalled camera, detected from the
//!   drive circuit model and the frames.
//! - [`experiment`]: the real-time executor: route learning, the closed (or open) loop, the
//!   stop rules, the per-frame log and its summary.
//!
//! ```no_run
//! use ipmc_rig::emulator::{Emulator, EmulatorOptions};
//! use ipmc_rig::drive::{SafeDrive, SerialDrive};
//! use std::time::Duration;
//!
//! // A virtual rig on a pseudo-terminal, and the host's drive on it.
//! let (emulator, _video) = Emulator::spawn(EmulatorOptions::default())?;
//! let link = SerialDrive::open(emulator.link_path(), 500_000, Duration::from_secs(1))?;
//! let mut drive = SafeDrive::new(link, 3.0, None)?;
//! drive.arm()?; // the drive starts disarmed (0 V until armed)
//! drive.command(1.0)?;
//! # Ok::<(), ipmc_rig::Error>(())
//! ```

pub mod board;
pub mod bringup;
pub mod calibrate;
pub mod camera;
pub mod conformance;
pub mod device;
pub mod drive;
pub mod emulator;
mod error;
pub mod experiment;
pub mod faults;
mod options;
pub mod protocol;

pub use error::{Error, Result};

/// The README's example, compiled as a doctest.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
