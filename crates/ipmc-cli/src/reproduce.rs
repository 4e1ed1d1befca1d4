//! `ipmc reproduce`: the paper end to end.

use std::path::PathBuf;

use crate::CliError;
use crate::json::finite_or_null;

#[derive(Debug, clap::Args)]
pub(crate) struct ReproduceArgs {
    /// Output directory.
    #[arg(long, default_value = "target/ipmc-reproduce")]
    out: PathBuf,
    /// Shorter runs and searches (≤ 20 s in all); the same steps, figures and table.
    #[arg(long)]
    quick: bool,
    /// Print one JSON object on stdout (the headline numbers and the files).
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &ReproduceArgs) -> Result<(), CliError> {
    use ipmc_paper::reproduce::{self, ReproduceOptions, STEPS};
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(STEPS.len() as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "ipmc reproduce: [{bar:30}] {pos}/{len} {msg} ({elapsed})",
        )
        .map_err(|e| CliError::Message(e.to_string()))?
        .progress_chars("=> "),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let options = ReproduceOptions::builder(args.out.clone())
        .quick(args.quick)
        .build()?;
    let report = reproduce::run(&options, &mut |step, _of, name| {
        bar.set_position(step as u64 - 1);
        bar.set_message(name.to_string());
    })
    .map_err(|e| CliError::Message(e.to_string()))?;
    bar.set_position(STEPS.len() as u64);
    bar.finish_with_message("done");
    eprintln!(
        "ipmc reproduce: {} files in {} ({:.1} s); the table is in {}",
        report.files.len(),
        args.out.display(),
        report.seconds,
        report.report_path.display()
    );
    if args.json {
        let h = &report.headline;
        println!(
            "{}",
            serde_json::json!({
                "report": report.report_path.display().to_string(),
                "files": report.files.len(),
                "seconds": report.seconds,
                "quick": args.quick,
                "ident_fit_4th_percent": finite_or_null(h.ident_fit_4th_percent),
                "ident_fit_2nd_validation_percent": finite_or_null(h.ident_fit_2nd_validation_percent),
                "tau_r_s": finite_or_null(h.tau_r_s),
                "pid_hold_s": finite_or_null(h.pid_hold_s),
                "mrac_hold_s": finite_or_null(h.mrac_hold_s),
                "mrac_unlimited_peak_v": finite_or_null(h.mrac_unlimited_peak_v),
                "tip_rms_x_px": finite_or_null(h.tip_rms_x_px),
                "tip_rms_y_px": finite_or_null(h.tip_rms_y_px),
                "small_ms_per_frame": finite_or_null(h.small_ms_per_frame),
                "full_ms_per_frame": finite_or_null(h.full_ms_per_frame),
                "time_saved_percent": finite_or_null(h.time_saved_percent),
                "camera_pid_hold_s": finite_or_null(h.camera_pid_hold_s),
                "laser_mrac_hold_s": finite_or_null(h.laser_mrac_hold_s),
                "laser_to_tip_peak_ratio": finite_or_null(h.laser_to_tip_peak_ratio),
                "camera_model_fit_percent": finite_or_null(h.camera_model_fit_percent),
                "truth_model_fit_percent": finite_or_null(h.truth_model_fit_percent),
                "greybox_tau_r_s": finite_or_null(h.greybox_tau_r_s),
                "greybox_covered": h.greybox_covered,
                "bound_s": finite_or_null(h.bound_s),
                "mpc_hold_s": finite_or_null(h.mpc_hold_s),
                "camera_mpc_hold_s": finite_or_null(h.camera_mpc_hold_s),
            })
        );
    }
    Ok(())
}
