//! `ipmc`: the command line of the ipmc toolkit.
//!
//! Every subcommand has `--help`. With `--json` exactly one JSON object goes to stdout; logs go
//! to stderr; on error the exit code is non-zero and stderr holds a one-line cause.
//!
//! This file only parses and dispatches: each subcommand lives in its own module, flags become
//! library values in [`flags`], outputs are written through [`files`] and [`csv_out`].

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

mod calibrate;
mod csv_out;
mod design;
mod error;
mod files;
mod flags;
mod hold;
mod identify;
mod json;
mod plant;
mod progress;
mod render;
mod reproduce;
mod rig;
mod run;
mod simulate;
mod track;
mod tune;

pub(crate) use error::CliError;

/// Identify, control and film ionic polymer-metal composite (IPMC) actuators.
#[derive(Debug, Parser)]
#[command(name = "ipmc", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate an IPMC plant model in open loop and write `t_s,u_v,y` as CSV.
    Plant(plant::PlantArgs),
    /// Identify a discrete transfer function from a recording (CSV `t_s,u,y`) by minimising
    /// the simulated output MSE (the paper's eq. 1), and optionally reduce its order.
    Identify(identify::IdentifyArgs),
    /// Design an identification input for a band within the drive limit: a crest-factor
    /// minimised multisine or a PRBS; writes `t_s,u` as CSV, the crest factor on stderr.
    Design(design::DesignArgs),
    /// Simulate a closed loop (the paper's PID) on an IPMC plant, write `t_s,r,y,e,u` as CSV
    /// and report the hold time.
    Simulate(simulate::SimulateArgs),
    /// Tune the PID gains or the MRAC adaptation gains by the Taguchi method on a closed-loop
    /// simulation, and print the chosen gains, the cost and the S/N table.
    Tune(tune::TuneArgs),
    /// Track the strip's free end in camera frames (images or Y4M video) and write
    /// `frame,t_s,tip_x_px,tip_y_px,displacement_mm,status,quality` as CSV.
    Track(track::TrackArgs),
    /// Render a synthetic camera sequence of a driven strip: `frames/`, `signals.csv`,
    /// `truth.csv`.
    Render(render::RenderArgs),
    /// Calibrate the camera from checkerboard images (Zhang's method with distortion).
    Calibrate(calibrate::CalibrateArgs),
    /// The hold-time bound: the longest any controller can keep a setpoint within a band under
    /// the drive limit (a linear program per horizon); `bound_s` null when it cannot be held.
    HoldBound(hold::HoldBoundArgs),
    /// The bound over setpoints and bands: which positions can be held for how long.
    HoldMap(hold::HoldMapArgs),
    /// Reproduce the paper end to end: identification, the control simulations, the camera,
    /// the virtual experiment; writes REPORT.md, figures (PNG, SVG) and their data (CSV).
    Reproduce(reproduce::ReproduceArgs),
    /// Run the experiment on a rig (a board on a serial port, or `--drive emulate`): route
    /// learning, then the closed loop (or --open-loop for identification recordings) in real
    /// time, stopped safely at 0 V on any fault; a CSV log per frame and a JSON summary.
    Run(run::RunArgs),
    /// The rig's tools: a virtual rig (`emulate`) and a drive's conformance check (`check`).
    Rig(rig::RigArgs),
}

/// Parses the command line. Every subcommand takes negative numbers as values (`--offset -2`,
/// `--reference step:-5`): set here once, for all of them.
fn parse() -> Cli {
    fn negatives(command: clap::Command) -> clap::Command {
        command
            .allow_negative_numbers(true)
            .mut_subcommands(negatives)
    }
    let mut matches = Cli::command().mut_subcommands(negatives).get_matches();
    Cli::from_arg_matches_mut(&mut matches).unwrap_or_else(|e| e.exit())
}

fn main() -> ExitCode {
    let cli = parse();
    // Ctrl-C: no output is replaced by a partial one (they are renamed into place only when
    // complete); remove the temporary files and stop with the shell's 130.
    let _ = ctrlc::set_handler(|| {
        // A rig command stops itself at 0 V (a second signal exits at once).
        if rig::RIG_ACTIVE.load(std::sync::atomic::Ordering::SeqCst) {
            let stop = rig::stop_flag();
            if !stop.swap(true, std::sync::atomic::Ordering::SeqCst) {
                eprintln!("ipmc: stopping: 0 V, then exit");
                return;
            }
        }
        files::remove_pending();
        eprintln!("ipmc: interrupted; no output was replaced");
        std::process::exit(130);
    });
    let result = match cli.command {
        Command::Plant(args) => plant::run(&args),
        Command::Identify(args) => identify::run(&args),
        Command::Design(args) => design::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Tune(args) => tune::run(&args),
        Command::Track(args) => track::run(&args),
        Command::Render(args) => render::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::HoldBound(args) => hold::run_hold_bound(&args),
        Command::HoldMap(args) => hold::run_hold_map(&args),
        Command::Run(args) => run::run(&args),
        Command::Rig(args) => rig::run_rig(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ipmc: {}", e.chain());
            ExitCode::FAILURE
        }
    }
}
