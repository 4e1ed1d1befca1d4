//! `ipmc rig emulate|replay|check|calibrate|bringup`: the rig's tools, and what `ipmc run` shares
//! with them (the stop flag, serial and fault flags).

mod bringup;
mod check;
mod emulate;

use bringup::{BringupArgs, CalibrateArgs, run_bringup, run_calibrate};
use check::{CheckArgs, run_check, run_info};
use emulate::{EmulateArgs, ReplayArgs, run_emulate, run_replay};

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Subcommand;
use ipmc::plant::Num;
use ipmc_rig::emulator::{FaultRecord, Injection};

use crate::CliError;

/// Set by Ctrl-C/SIGTERM while a rig command runs: the run stops at 0 V instead of the process
/// exiting at once.
pub(crate) static RIG_ACTIVE: AtomicBool = AtomicBool::new(false);

pub(crate) static RIG_STOP: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();

/// The stop flag Ctrl-C sets during a rig command.
pub(crate) fn stop_flag() -> Arc<AtomicBool> {
    RIG_STOP
        .get_or_init(|| Arc::new(AtomicBool::new(false)))
        .clone()
}

/// The serial speed on a real UART (a pseudo-terminal ignores it).
pub(crate) const DEFAULT_BAUD: u32 = 500_000;

#[derive(Debug, Subcommand)]
pub(crate) enum RigCommand {
    /// A virtual rig: the drive on a pseudo-terminal speaking the firmware's protocol, the
    /// strip at 1 kHz, its current and the laser, and the camera rendered in real time as Y4M
    /// into a FIFO or stdout. Runs until --duration, Ctrl-C, the camera's reader leaves, or the
    /// host has been silent for --host-gone.
    Emulate(EmulateArgs),
    /// Play a recorded Y4M clip to stdout as a live stream at --fps (each frame released on
    /// time), e.g. into `ipmc run --camera -`, or faster than the camera to load the pipeline.
    Replay(ReplayArgs),
    /// Check that a drive speaks the protocol and keeps its safety rules (INFO and
    /// CALIBRATION, reset cause, telemetry rate, starts disarmed, calibration state, arming
    /// with the read-back at 0 V, commands read back, hard limit, resync after garbage,
    /// version mismatch, the 100 ms watchdog switching the stage off).
    Check(CheckArgs),
    /// What a drive says about itself: INFO and CALIBRATION.
    Info(CheckArgs),
    /// Calibrate a drive against a dummy resistor on its output: the DAC's gain and offset
    /// from the read-back, the current scale from V/R; stored in its EEPROM, then checked.
    /// Never with a strip connected: it drives ±2 V.
    Calibrate(CalibrateArgs),
    /// The automatable steps of a new board's first power-up (docs/rig-bringup.md), each
    /// with its reading and pass/fail, on a dummy resistor. Never with a strip connected: it
    /// drives the hard limit.
    Bringup(BringupArgs),
}

#[derive(Debug, clap::Args)]
pub(crate) struct RigArgs {
    #[command(subcommand)]
    command: RigCommand,
}

/// `serial:PATH[@BAUD]`.
pub(crate) fn parse_serial(spec: &str) -> Result<(String, u32), CliError> {
    let rest = spec.strip_prefix("serial:").ok_or_else(|| {
        CliError::Message(format!(
            "--drive {spec:?}: expected serial:PATH[@BAUD] or emulate"
        ))
    })?;
    match rest.rsplit_once('@') {
        Some((path, baud)) => {
            let baud: u32 = baud
                .parse()
                .ok()
                .filter(|b| (1200..=12_000_000).contains(b))
                .ok_or_else(|| {
                    CliError::Message(format!(
                        "--drive {spec:?}: baud {baud:?} is not a rate in 1200..=12000000"
                    ))
                })?;
            Ok((path.to_owned(), baud))
        }
        None if rest.is_empty() => {
            Err(CliError::Message(format!("--drive {spec:?}: no port path")))
        }
        None => Ok((rest.to_owned(), DEFAULT_BAUD)),
    }
}

pub(crate) fn parse_faults(specs: &[String]) -> Result<Vec<Injection>, CliError> {
    specs
        .iter()
        .map(|s| {
            s.parse::<Injection>()
                .map_err(|e| CliError::Message(format!("--fault {e}")))
        })
        .collect()
}

pub(crate) fn log_records(records: &[FaultRecord]) {
    for r in records {
        match r.zero_after_ms() {
            Some(ms) => eprintln!(
                "emulator: fault {} at {} s: the strip at 0 V {} ms later",
                r.injection.fault.name(),
                Num(r.injection.at_s),
                Num((ms * 10.0).round() / 10.0)
            ),
            None => eprintln!(
                "emulator: fault {} at {} s: the strip never reached 0 V after it",
                r.injection.fault.name(),
                Num(r.injection.at_s)
            ),
        }
    }
}

pub(crate) fn run_rig(args: &RigArgs) -> Result<(), CliError> {
    match &args.command {
        RigCommand::Emulate(a) => run_emulate(a),
        RigCommand::Check(a) => run_check(a),
        RigCommand::Info(a) => run_info(a),
        RigCommand::Calibrate(a) => run_calibrate(a),
        RigCommand::Bringup(a) => run_bringup(a),
        RigCommand::Replay(a) => run_replay(a),
    }
}
