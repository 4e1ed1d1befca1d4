//! `ipmc reproduce`: the paper end to end, one command, every figure and a paper-vs-ours
//! table.
//!
//! [`run`] goes through the paper in order — identification (its §3, Fig. 4), the simulated
//! control results (Figs. 6–14), the camera measurement (accuracy and the small-region
//! speed-up), and the virtual experiment with the tracker in the loop (Figs. 15–18) — writing
//! into [`ReproduceOptions::out_dir`]:
//!
//! - `REPORT.md`: one row per headline number of the paper, ours beside it, and the
//!   assumptions made where the paper is silent;
//! - `figures/*.png` and `*.svg` (pure Rust, embedded font);
//! - `data/*.csv`: the data behind each figure.
//!
//! [`ReproduceOptions::quick`] shortens every run (for the integration test, ≤ 20 s); the full run takes
//! about a minute on two cores.

use std::time::Instant;

use ipmc_plant::{IpmcModel, TransferFunction};

use crate::experiment::{CameraSensor, ExperimentOptions};

mod bound;
mod camera;
mod control;
mod identification;
mod options;
mod out;
mod report;
mod sim;
mod virtual_experiment;

use out::{Out, write_file};
use report::report_markdown;

pub use crate::{Error, Result};
pub use options::{ReproduceOptions, ReproduceOptionsBuilder};
pub use report::{Headline, Report, Row};
pub use sim::{TARGET_PID_HOLD_S, calibrate_tau_r};

/// The steps [`run`] reports progress on, in order: those of the plan, then the report.
pub const STEPS: [&str; 6] = [
    PLAN[0].0, PLAN[1].0, PLAN[2].0, PLAN[3].0, PLAN[4].0, "report",
];

/// Plant sample period of every simulation (s): 1 ms (the paper gives none).
const TS_S: f64 = 1e-3;
/// The setpoint (mm): 5 mm (the paper gives none).
const R_MM: f64 = 5.0;
/// τr of the quick run, which does not calibrate: near what the full run's
/// [`calibrate_tau_r`] finds (see REPORT.md).
const CALIBRATED_TAU_R_S: f64 = 4.64;

/// What the steps share: where they write, how long they run, and what earlier steps found.
struct Context {
    out: Out,
    quick: bool,
    headline: Headline,
    /// The relaxing strip the control step calibrates (τr), used from then on.
    strip: Option<IpmcModel>,
    /// The MRAC's adaptation gains the control step tunes.
    mrac_gammas: [f64; 4],
    /// The virtual experiment's rig, camera and 60 fps plant, for the bound and the MPC.
    experiment: Option<Rig>,
    /// One line per assumption, written by the step that makes it.
    assumptions: Vec<String>,
}

/// The virtual experiment's parts that the last step reuses.
struct Rig {
    config: ExperimentOptions,
    camera: CameraSensor,
    plant_c: TransferFunction,
}

impl Context {
    /// Taguchi rounds of the PID tuning.
    fn iterations(&self) -> usize {
        if self.quick { 3 } else { 8 }
    }
}

/// One step of the reproduction: its rows of the table, in the paper's order.
type Step = fn(&mut Context) -> Result<Vec<Row>>;

/// The steps, in order, with the names [`STEPS`] reports.
const PLAN: [(&str, Step); 5] = [
    ("identification", identification::identification),
    ("control simulations", control::control_simulations),
    ("camera measurement", camera::camera_measurement),
    ("virtual experiment", virtual_experiment::virtual_experiment),
    ("hold-time bound and MPC", bound::bound_and_mpc),
];

/// Runs the reproduction (see the module docs), calling `progress(step, of, name)` before
/// each of the [`STEPS`].
///
/// # Errors
/// Any layer's error, and [`Error::Io`] naming a file that could not be written.
pub fn run(
    options: &ReproduceOptions,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Report> {
    let started = Instant::now();
    for sub in ["figures", "data"] {
        let d = options.out_dir().join(sub);
        std::fs::create_dir_all(&d).map_err(|e| Error::Io {
            path: d.clone(),
            source: e.into(),
        })?;
    }
    let mut cx = Context {
        out: Out {
            dir: options.out_dir().to_path_buf().clone(),
            files: Vec::new(),
        },
        quick: options.quick(),
        headline: Headline::default(),
        strip: None,
        mrac_gammas: [0.0; 4],
        experiment: None,
        assumptions: Vec::new(),
    };
    let mut rows = Vec::new();
    for (k, (name, step)) in PLAN.iter().enumerate() {
        progress(k + 1, STEPS.len(), name);
        rows.extend(step(&mut cx)?);
    }
    progress(STEPS.len(), STEPS.len(), STEPS[STEPS.len() - 1]);
    let seconds = started.elapsed().as_secs_f64();
    let report_path = options.out_dir().join("REPORT.md");
    write_file(
        &report_path,
        &report_markdown(&rows, &cx.assumptions, cx.quick, seconds),
    )?;
    cx.out.files.push(report_path.clone());
    Ok(Report {
        rows,
        headline: cx.headline,
        files: cx.out.files,
        report_path,
        seconds,
    })
}
