//! `ipmc reproduce`: the paper end to end.

use std::path::PathBuf;

use crate::CliError;
use crate::json;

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
        // The headline numbers as the library serializes them (null where not finite),
        // beside the run's files.
        let run = serde_json::json!({
            "report": report.report_path.display().to_string(),
            "files": report.files.len(),
            "seconds": report.seconds,
            "quick": args.quick,
        });
        println!(
            "{}",
            json::merged(&[run, json::to_value(&report.headline)?])
        );
    }
    Ok(())
}
