//! `ipmc rig calibrate` and `ipmc rig bringup`: a board's calibration and first power-up on a
//! dummy load.

use std::sync::atomic::Ordering;
use std::time::Duration;

use ipmc_rig::drive::{Drive, SerialDrive};

use super::check::info_json;
use super::{RIG_ACTIVE, parse_serial};
use crate::CliError;

#[derive(Debug, clap::Args)]
pub(crate) struct CalibrateArgs {
    /// The drive: `serial:PATH[@BAUD]`.
    #[arg(long)]
    drive: String,
    /// The dummy resistor on the output (Ω), e.g. 22 (5 W).
    #[arg(long)]
    dummy_ohm: f64,
    /// The board id to store (default: keep the drive's).
    #[arg(long)]
    board_id: Option<u32>,
    /// The laser's range to store, `MIN_MM:MAX_MM` (its reading at 0 V and at 5 V, from its
    /// data sheet; default: keep the drive's, −10:10 on a new board).
    #[arg(long, allow_hyphen_values = true)]
    laser_range: Option<String>,
    /// Measure and report only; store nothing.
    #[arg(long)]
    dry_run: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub(crate) struct BringupArgs {
    /// The drive: `serial:PATH[@BAUD]`.
    #[arg(long)]
    drive: String,
    /// The dummy resistor on the output (Ω): the current is checked against V/R.
    #[arg(long)]
    dummy_ohm: Option<f64>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run_calibrate(args: &CalibrateArgs) -> Result<(), CliError> {
    let (path, baud) = parse_serial(&args.drive)?;
    let mut plan =
        ipmc_rig::calibrate::CalibrationPlan::builder(args.dummy_ohm).store(!args.dry_run);
    if let Some(id) = args.board_id {
        plan = plan.board_id(id);
    }
    if let Some(spec) = &args.laser_range {
        let bad = || {
            CliError::Message(format!(
                "--laser-range {spec}: expected MIN_MM:MAX_MM with MIN < MAX, within ±100 mm"
            ))
        };
        let (lo, hi) = spec.split_once(':').ok_or_else(bad)?;
        let (lo, hi): (f64, f64) = (
            lo.trim().parse().map_err(|_| bad())?,
            hi.trim().parse().map_err(|_| bad())?,
        );
        if !(lo.is_finite() && hi.is_finite() && lo < hi && lo.abs() <= 100.0 && hi.abs() <= 100.0)
        {
            return Err(bad());
        }
        plan = plan.laser_range_um((lo * 1e3).round() as i32, ((hi - lo) * 1e3).round() as u32);
    }
    let plan = plan.build()?;
    RIG_ACTIVE.store(true, Ordering::SeqCst);
    let mut drive = SerialDrive::open(&path, baud, Duration::from_secs(5))?;
    eprintln!(
        "calibrate: driving -2 … +2 V into the {} Ω dummy on {path}",
        args.dummy_ohm
    );
    let r = plan.run(&mut drive)?;
    let v = r.values;
    if args.json {
        let out = serde_json::json!({
            "drive": path,
            "stored": r.stored,
            "before": {
                "state": r.before.state.name(),
                "dac_fs_mv": r.before.values.dac_fs_mv,
                "dac_offset_mv": r.before.values.dac_offset_mv,
                "current_na_per_count": r.before.values.current_na_per_count,
            },
            "values": v,
            "dac_residual_mv": r.dac_residual_mv,
            "current_residual_percent": r.current_residual_percent,
            "dummy_reads_ohm": r.dummy_reads_ohm,
            "points": r.points,
            "verify_error_mv": r.verify_error_mv.iter().map(|&(mv, e)| serde_json::json!({
                "commanded_mv": mv, "error_mv": e,
            })).collect::<Vec<_>>(),
            "verify_max_error_mv": if r.verify_max_error_mv.is_finite() { Some(r.verify_max_error_mv) } else { None },
        });
        println!("{out}");
    } else {
        println!(
            "full scale {} mV (was {}), offset {} mV (was {}), current {} nA per count (was {}); fit residuals {:.2} mV, {:.2} %; the dummy reads {:.2} Ω",
            v.dac_fs_mv,
            r.before.values.dac_fs_mv,
            v.dac_offset_mv,
            r.before.values.dac_offset_mv,
            v.current_na_per_count,
            r.before.values.current_na_per_count,
            r.dac_residual_mv,
            r.current_residual_percent,
            r.dummy_reads_ohm
        );
        if r.stored {
            println!(
                "stored; on the new values the read-back is within {:.1} mV of the command",
                r.verify_max_error_mv
            );
        } else {
            println!("not stored (--dry-run)");
        }
    }
    Ok(())
}

pub(crate) fn run_bringup(args: &BringupArgs) -> Result<(), CliError> {
    let (path, baud) = parse_serial(&args.drive)?;
    let mut plan = ipmc_rig::bringup::BringupPlan::builder();
    if let Some(r) = args.dummy_ohm {
        plan = plan.dummy_ohm(r);
    }
    let plan = plan.build()?;
    RIG_ACTIVE.store(true, Ordering::SeqCst);
    let mut drive = SerialDrive::open(&path, baud, Duration::from_secs(5))?;
    let report = plan.run(&mut drive)?;
    if args.json {
        let out = serde_json::json!({
            "drive": path,
            "passed": report.passed(),
            "info": info_json(&drive.info(), &drive.calibration()),
            "steps": report.steps,
        });
        println!("{out}");
    } else {
        for s in &report.steps {
            println!(
                "{:<16} {}  {}",
                s.name,
                if s.passed { "pass" } else { "FAIL" },
                s.reading
            );
        }
    }
    if report.passed() {
        Ok(())
    } else {
        Err(CliError::Message(format!(
            "bring-up failed: {}",
            report.failed().join(", ")
        )))
    }
}
