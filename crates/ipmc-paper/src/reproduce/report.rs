//! What a reproduction produced: the paper-vs-ours table, the headline numbers and REPORT.md.

use std::fmt::Write as _;
use std::path::PathBuf;

/// One line of the paper-vs-ours table.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Row {
    /// What is compared.
    pub quantity: String,
    /// The paper's figure, as printed.
    pub paper: String,
    /// Ours.
    pub ours: String,
    /// The figure file (stem) that shows it, if any.
    pub figure: Option<String>,
}

/// The headline numbers, for programs (the CLI's `--json`, the integration test).
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Headline {
    /// 4th-order output-error fit on the identification data (%).
    pub ident_fit_4th_percent: f64,
    /// 2nd-order (modal) model's fit on the 0.1 Hz square validation (%).
    pub ident_fit_2nd_validation_percent: f64,
    /// τr of the relaxing strip, calibrated so the simulated PID holds 12.3 s (s).
    pub tau_r_s: f64,
    /// Simulated PID hold (s), paper 12.3.
    pub pid_hold_s: f64,
    /// Simulated MRAC hold (s), paper 13.8.
    pub mrac_hold_s: f64,
    /// MRAC without limit: peak voltage in 100 s (V), paper ~20.
    pub mrac_unlimited_peak_v: f64,
    /// Tracker accuracy across the strip (px RMS), paper 1 px.
    pub tip_rms_x_px: f64,
    /// Tracker accuracy along the strip (px RMS).
    pub tip_rms_y_px: f64,
    /// Small-region processing time per frame (ms).
    pub small_ms_per_frame: f64,
    /// Full-frame processing time per frame (ms).
    pub full_ms_per_frame: f64,
    /// Time saved by the small regions (%), paper 17.
    pub time_saved_percent: f64,
    /// PID with camera feedback at 60 fps: hold (s), paper 12.2.
    pub camera_pid_hold_s: f64,
    /// MRAC with laser feedback: hold (s), paper 13.5.
    pub laser_mrac_hold_s: f64,
    /// Laser peak / tip peak on the 0.5 V sinusoid (Fig. 15).
    pub laser_to_tip_peak_ratio: f64,
    /// Fit of the model identified from camera data, on the true tip (validation, %).
    pub camera_model_fit_percent: f64,
    /// Fit of the model identified from the true tip, same validation (%).
    pub truth_model_fit_percent: f64,
    /// τr of the grey box fitted to the virtual camera's step recording (s).
    pub greybox_tau_r_s: f64,
    /// How many of the grey box's five 95 % intervals (K, τ1, β, τr, K(1 − β)) hold the value
    /// the simulation used.
    pub greybox_covered: usize,
    /// The hold-time bound T* (s) for r = 5 mm ±2 % on the calibrated strip at 60 fps.
    pub bound_s: f64,
    /// MPC hold on the model at 60 fps (s), measured like the bound.
    pub mpc_hold_s: f64,
    /// MPC hold with the camera in the loop (s), measured like the bound.
    pub camera_mpc_hold_s: f64,
}

/// What [`run`](super::run) produced.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Report {
    /// The table, in the order of the paper.
    pub rows: Vec<Row>,
    /// The same numbers as fields.
    pub headline: Headline,
    /// Every file written (figures, data, the report).
    pub files: Vec<PathBuf>,
    /// `REPORT.md`.
    pub report_path: PathBuf,
    /// Wall time (s).
    pub seconds: f64,
}

pub(super) fn fmt_poly(c: &[f64]) -> String {
    let parts: Vec<String> = c.iter().map(|v| format!("{v:.5}")).collect();
    format!("[{}]", parts.join(", "))
}

pub(super) fn report_markdown(
    rows: &[Row],
    assumptions: &[String],
    quick: bool,
    seconds: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# ipmc reproduce: Tsiakmakis et al. (2023), end to end\n"
    );
    let _ = writeln!(
        s,
        "Written by `ipmc reproduce{}` in {seconds:.1} s. Figures in `figures/` (PNG and SVG), the data behind each in `data/` (CSV).\n",
        if quick { " --quick" } else { "" }
    );
    let _ = writeln!(s, "| quantity | paper | ours | figure |");
    let _ = writeln!(s, "|---|---|---|---|");
    for r in rows {
        let fig = r
            .figure
            .as_ref()
            .map_or(String::new(), |f| format!("[{f}](figures/{f}.png)"));
        let _ = writeln!(s, "| {} | {} | {} | {fig} |", r.quantity, r.paper, r.ours);
    }
    let _ = writeln!(s, "\n## Assumptions where the paper is silent\n");
    for a in assumptions {
        let _ = writeln!(s, "- {a}");
    }
    let _ = writeln!(
        s,
        "\nEvery assumption is a named constant; the full list is in the repository's ASSUMPTIONS.md."
    );
    s
}
