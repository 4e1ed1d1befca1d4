//! `ipmc simulate`: a closed loop on a plant model, its trace as CSV and its hold time.

use std::path::PathBuf;

use ipmc::control::pid::PidGains;
use ipmc::control::{closed_loop, metrics as control_metrics, metrics::Band};
use ipmc::plant::{Limit, model, signals::Signal};

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow, check_all_finite};
use crate::files::{check_out_path, refuse_json_with_stdout};
use crate::flags::{
    self, CoefficientFlags, ControllerFlags, ControllerKind, ModelKind, MpcFlags, MracGammas,
    check_samples,
};
use crate::hold;
use crate::json;
use crate::progress::progress_bar;

#[derive(Debug, clap::Args)]
pub(crate) struct SimulateArgs {
    /// The controller.
    #[arg(long, value_enum, default_value = "pid")]
    controller: ControllerKind,
    /// Proportional gain (V per mm).
    #[arg(long, default_value_t = 0.0)]
    kp: f64,
    /// Integral gain (V per mm·s).
    #[arg(long, default_value_t = 0.0)]
    ki: f64,
    /// Derivative gain (V per mm/s).
    #[arg(long, default_value_t = 0.0)]
    kd: f64,
    /// MRAC adaptation gains γ1,γ2,γ3,γ4 (comma-separated).
    #[arg(long, default_value = "1e-3,1e-3,1e-3,1e-3")]
    gammas: String,
    /// MPC prediction horizon (s).
    #[arg(long, default_value_t = 4.0)]
    horizon: f64,
    /// MPC input blocks over the horizon.
    #[arg(long, default_value_t = 20)]
    blocks: usize,
    /// MPC band half-width in % of the setpoint (soft constraint).
    #[arg(long, default_value_t = 2.0)]
    band: f64,
    /// MPC settling allowance (s): the band is not enforced before it.
    #[arg(long, default_value_t = 0.5)]
    settle: f64,
    /// Drive limit in volts (symmetric).
    #[arg(long, default_value_t = ipmc::plant::PAPER_LIMIT_V, conflicts_with = "no_limit")]
    limit: f64,
    /// No drive limit (the paper's runs "without applied voltage saturation").
    #[arg(long)]
    no_limit: bool,
    /// Plant model (ignored when --num/--den are given).
    #[arg(long, value_enum, default_value = "paper")]
    plant: ModelKind,
    #[command(flatten)]
    coefficients: CoefficientFlags,
    /// Sample period in seconds (the paper does not state one: 1 ms is our assumption).
    #[arg(long, default_value_t = model::DEFAULT_TS_S)]
    ts: f64,
    /// Reference, e.g. `step:5` (mm), `square:0.1:5`, `sine:1:5`.
    #[arg(long)]
    reference: String,
    /// Simulated time in seconds.
    #[arg(long)]
    duration: f64,
    /// Output CSV path.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// A row of `ipmc simulate --out`: `t_s,r,y,e,u`.
#[derive(Debug, serde::Serialize)]
pub(crate) struct LoopRow {
    pub(crate) t_s: CsvNum,
    pub(crate) r: CsvNum,
    pub(crate) y: CsvNum,
    pub(crate) e: CsvNum,
    pub(crate) u: CsvNum,
}

impl CsvRow for LoopRow {
    const HEADER: &'static [&'static str] = &["t_s", "r", "y", "e", "u"];
}

pub(crate) fn run(args: &SimulateArgs) -> Result<(), CliError> {
    refuse_json_with_stdout(args.json, args.out.as_deref())?;
    if let Some(path) = &args.out {
        check_out_path("--out", path)?;
    }
    check_samples(args.duration, args.ts)?;
    let tf = flags::plant_tf(args.plant, args.coefficients.coefficients(), args.ts)?;
    if !tf.is_strictly_proper() {
        return Err(CliError::Message(
            "the plant must be strictly proper (numerator degree < denominator degree): \
             y[n] is measured before u[n] is applied"
                .into(),
        ));
    }
    // `--no-limit`: no clamp at all, in the controller and in the loop (not a large bound).
    let limit = if args.no_limit {
        Limit::none()
    } else {
        Limit::symmetric(args.limit)?
    };
    let choice = controller_choice(args, &tf)?;
    let mut controller = flags::controller(choice, args.ts, limit)?;
    let reference: Signal = args.reference.parse()?;
    let r = reference.sample(args.ts, args.duration)?;
    let config = closed_loop::LoopOptions::builder(args.ts)
        .limit(limit)
        .build()?;
    let mut plant_sim = tf.simulator();
    let bar = progress_bar(r.len() as u64, "simulate");
    // The bar advances every 256 samples.
    let mut progress = |sample: &closed_loop::Sample| {
        if (sample.index + 1).is_multiple_of(256) {
            bar.set_position(sample.index as u64 + 1);
        }
        true
    };
    let trace = closed_loop::simulate_observed(
        &mut plant_sim,
        controller.as_mut(),
        &r,
        &config,
        &mut progress,
    );
    bar.finish_and_clear();
    let trace = trace?;
    if let Some(path) = &args.out {
        write_trace(path, &trace)?;
    }
    report(args.json, &trace)
}

/// The controller the flags ask for (the MPC predicting with `tf`).
fn controller_choice(
    args: &SimulateArgs,
    tf: &ipmc::plant::TransferFunction,
) -> Result<ControllerFlags, CliError> {
    Ok(match args.controller {
        ControllerKind::Pid => ControllerFlags::Pid(PidGains {
            kp: args.kp,
            ki: args.ki,
            kd: args.kd,
        }),
        ControllerKind::Mrac => ControllerFlags::Mrac(MracGammas::parse("--gammas", &args.gammas)?),
        ControllerKind::Mpc if args.no_limit => {
            // The MPC's programs are built on the limit (|u| ≤ L rows, its cost the peak
            // voltage under it): there is no MPC without one, and no bound is invented.
            return Err(CliError::Message(
                "--no-limit with --controller mpc: the MPC needs a drive limit (its programs \
                 constrain |u| ≤ --limit); give --limit instead"
                    .into(),
            ));
        }
        ControllerKind::Mpc => {
            hold::check_band(args.band)?;
            let reference: Signal = args.reference.parse()?;
            let r0 = reference
                .sample(args.ts, args.duration)?
                .last()
                .copied()
                .unwrap_or(0.0);
            ControllerFlags::Mpc(MpcFlags {
                plant: tf.clone(),
                horizon_s: Some(args.horizon),
                blocks: Some(args.blocks),
                // ±band % of the setpoint the reference ends at (a delayed step starts at 0).
                band: Band::mm(Band::percent(args.band)?.half_width_mm(r0))?,
                settle_s: Some(args.settle),
            })
        }
    })
}

/// The trace as `t_s,r,y,e,u` at `path`, refused if any value overflowed.
fn write_trace(path: &std::path::Path, trace: &closed_loop::Trace) -> Result<(), CliError> {
    let cause = "the reference, gains or plant overflow";
    check_all_finite("r", &trace.r, cause)?;
    check_all_finite("y", &trace.y, cause)?;
    check_all_finite("e", &trace.e, cause)?;
    check_all_finite("u", &trace.u, cause)?;
    let mut w = CsvOut::create::<LoopRow>(path)?;
    for i in 0..trace.t_s.len() {
        w.row(&LoopRow {
            t_s: CsvNum(trace.t_s[i]),
            r: CsvNum(trace.r[i]),
            y: CsvNum(trace.y[i]),
            e: CsvNum(trace.e[i]),
            u: CsvNum(trace.u[i]),
        })?;
    }
    w.finish()?;
    eprintln!(
        "ipmc simulate: {} samples written to {}",
        trace.t_s.len(),
        path.display()
    );
    Ok(())
}

/// The hold time and the trace's summary: one JSON object on stdout, or lines for a reader.
fn report(json_out: bool, trace: &closed_loop::Trace) -> Result<(), CliError> {
    let hold = control_metrics::hold_time(
        trace,
        control_metrics::Band::PAPER,
        control_metrics::DEFAULT_DWELL_S,
    );
    let summary = control_metrics::summarize(trace);
    if json_out {
        // The hold time and the trace's summary, as the control crate serializes them.
        let out = json::merged(&[json::to_value(&hold)?, json::to_value(&summary)?]);
        println!("{out}");
        return Ok(());
    }
    let show = |v: Option<f64>| v.map_or("never".to_string(), |t| format!("{t:.3} s"));
    println!("settled into ±2 % at: {}", show(hold.settled_at_s));
    println!(
        "hold time (first exit from the band): {}{}",
        show(hold.hold_time_s),
        if hold.held_to_end {
            " (held to the end of the run)"
        } else {
            ""
        }
    );
    println!(
        "command first at the limit: {}",
        show(hold.saturation_time_s)
    );
    println!(
        "MSE {:.6} mm², IAE {:.6} mm·s, peak |u| {:.3} V",
        summary.mse, summary.iae, summary.peak_voltage_v
    );
    Ok(())
}
