//! `ipmc rig check`: a drive's conformance to the protocol and its safety rules.

use std::time::Duration;

use ipmc_rig::drive::{Drive, SerialDrive};

use super::parse_serial;
use crate::CliError;

#[derive(Debug, clap::Args)]
pub(crate) struct CheckArgs {
    /// The drive: `serial:PATH[@BAUD]`.
    #[arg(long)]
    drive: String,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run_check(args: &CheckArgs) -> Result<(), CliError> {
    let (path, baud) = parse_serial(&args.drive)?;
    let report = ipmc_rig::conformance::check_serial(&path, baud, Duration::from_secs(5))?;
    if args.json {
        let out = serde_json::json!({
            "drive": path,
            "passed": report.passed(),
            "telemetry_hz": report.telemetry_hz,
            "watchdog_trip_ms": report.watchdog_trip_ms,
            "hard_limit_mv": report.info.hard_limit_mv,
            "rating_mv": report.info.rating_mv,
            "watchdog_ms": report.info.watchdog_ms,
            "firmware": format!("{}.{}", report.info.fw_major, report.info.fw_minor),
            "board_id": report.info.board_id,
            "reset_cause": report.info.reset_cause.names(),
            "calibration": report.calibration.state.name(),
            "checks": report.checks,
        });
        println!("{out}");
    } else {
        for c in &report.checks {
            println!(
                "{:<20} {}  {}",
                c.name,
                if c.passed { "pass" } else { "FAIL" },
                c.detail
            );
        }
    }
    if report.passed() {
        Ok(())
    } else {
        Err(CliError::Message(format!(
            "the drive failed: {}",
            report.failed().join(", ")
        )))
    }
}

pub(crate) fn info_json(
    info: &ipmc_rig::protocol::Info,
    cal: &ipmc_rig::protocol::Calibration,
) -> serde_json::Value {
    let v = cal.values;
    serde_json::json!({
        "board_id": info.board_id,
        "firmware": format!("{}.{}", info.fw_major, info.fw_minor),
        "reset_cause": info.reset_cause.names(),
        "rating_mv": info.rating_mv,
        "hard_limit_mv": info.hard_limit_mv,
        "watchdog_ms": info.watchdog_ms,
        "hw_watchdog_ms": info.hw_watchdog_ms,
        "telemetry_hz": info.telemetry_hz,
        "dac_bits": info.dac_bits,
        "adc_bits": info.adc_bits,
        "laser_full_scale": info.laser_full_scale,
        "overcurrent_ma": info.overcurrent_ma,
        "avcc_mv": info.avcc_mv,
        "calibration": {
            "state": cal.state.name(),
            "dac_fs_mv": v.dac_fs_mv,
            "dac_offset_mv": v.dac_offset_mv,
            "current_na_per_count": v.current_na_per_count,
            "laser_min_um": v.laser_min_um,
            "laser_span_um": v.laser_span_um,
            "current_zero_counts": cal.current_zero_counts,
            "readback_zero_counts": cal.readback_zero_counts,
        },
    })
}

pub(crate) fn run_info(args: &CheckArgs) -> Result<(), CliError> {
    let (path, baud) = parse_serial(&args.drive)?;
    let drive = SerialDrive::open(&path, baud, Duration::from_secs(5))?;
    let out = info_json(&drive.info(), &drive.calibration());
    if args.json {
        println!("{out}");
    } else {
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    }
    Ok(())
}
