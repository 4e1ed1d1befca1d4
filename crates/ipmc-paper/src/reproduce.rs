//! `ipmc reproduce`: the paper end to end, one command, every figure and a paper-vs-ours
//! table.
//!
//! [`run`] goes through the paper in order — identification (its §3, Fig. 4), the simulated
//! control results (Figs. 6–14), the camera measurement (accuracy and the small-region
//! speed-up), and the virtual experiment with the tracker in the loop (Figs. 15–18) — writing
//! into [`Options::out_dir`]:
//!
//! - `REPORT.md`: one row per headline number of the paper, ours beside it, and the
//!   assumptions made where the paper is silent;
//! - `figures/*.png` and `*.svg` (pure Rust, embedded font);
//! - `data/*.csv`: the data behind each figure.
//!
//! [`Options::quick`] shortens every run (for the integration test, ≤ 20 s); the full run takes
//! about a minute on two cores.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ipmc_control::bound::{HoldProblem, hold_bound};
use ipmc_control::closed_loop::{LoopOptions, ModelSensor, Trace, run as run_loop, simulate};
use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, held_in_band_s, hold_time, summarize};
use ipmc_control::mrac::Mrac;
use ipmc_control::pid::{Pid, PidGains};
use ipmc_control::taguchi::TaguchiSearch;
use ipmc_control::tune::{Cost, default_mrac_factors, default_pid_factors, tune_mrac, tune_pid};
use ipmc_ident::dataset::{Dataset, Recording};
use ipmc_ident::greybox::{GreyBoxOptions, fit_greybox};
use ipmc_ident::oe::{OeOptions, output_error};
use ipmc_ident::{ModelOrders, metrics};
use ipmc_plant::sensors::{GaussianNoise, Quantizer};
use ipmc_plant::signals::Signal;
use ipmc_plant::{IpmcModel, Limit, Num, PAPER_ALPHA, TransferFunction, model};
use ipmc_vision::route::{RouteLearner, RouteOptions};
use ipmc_vision::synth::{Renderer, SequenceOptions, simulate_sequence};
use ipmc_vision::tracker::{SearchMode, Status, Tracker, TrackerOptions};

use crate::experiment::{self, CameraSensor, ExperimentConfig, LaserFeedback};
use crate::figure::{Figure, Panel, Series};

pub use crate::{Error, Result};

/// What to run and where to write.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Output directory (created). The CLI's default is `target/ipmc-reproduce`.
    pub out_dir: PathBuf,
    /// Shorter runs and searches (≤ 20 s in all), same steps and outputs.
    pub quick: bool,
}

/// One line of the paper-vs-ours table.
#[derive(Debug, Clone, PartialEq)]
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

/// What [`run`] produced.
#[derive(Debug, Clone)]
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

struct Out {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl Out {
    fn figure(&mut self, stem: &str, fig: &Figure) -> Result<()> {
        let png = self.dir.join("figures").join(format!("{stem}.png"));
        let svg = self.dir.join("figures").join(format!("{stem}.svg"));
        fig.write_png(&png)?;
        fig.write_svg(&svg)?;
        self.files.push(png);
        self.files.push(svg);
        Ok(())
    }

    /// Writes `columns` (name, values; equal lengths) as `data/{stem}.csv`.
    fn csv(&mut self, stem: &str, columns: &[(&str, &[f64])]) -> Result<()> {
        let path = self.dir.join("data").join(format!("{stem}.csv"));
        let mut text = String::new();
        let names: Vec<&str> = columns.iter().map(|c| c.0).collect();
        text.push_str(&names.join(","));
        text.push('\n');
        let n = columns.iter().map(|c| c.1.len()).min().unwrap_or(0);
        for i in 0..n {
            for (j, c) in columns.iter().enumerate() {
                if j > 0 {
                    text.push(',');
                }
                let v = c.1[i];
                if v.is_finite() {
                    let _ = write!(text, "{v}");
                }
            }
            text.push('\n');
        }
        write_file(&path, &text)?;
        self.files.push(path);
        Ok(())
    }

    /// A closed-loop trace as the paper draws it (displacement, error, voltage) + its CSV.
    fn trace(
        &mut self,
        stem: &str,
        title: &str,
        trace: &Trace,
        measured: Option<&[f64]>,
    ) -> Result<()> {
        let tip: Vec<f64> = trace.y.iter().map(|y| y * trace.alpha).collect();
        let mut disp = Panel::new("displacement (mm)")
            .series(Series::new("tip", trace.t_s.clone(), tip.clone()))
            .series(Series::new("r", trace.t_s.clone(), trace.r.clone()));
        if let Some(m) = measured {
            disp = disp.series(Series::new("measured", trace.t_s.clone(), m.to_vec()));
        }
        let fig = Figure::new(title, "time (s)")
            .panel(disp)
            .panel(Panel::new("error r − tip (mm)").series(Series::new(
                "e",
                trace.t_s.clone(),
                trace.e.clone(),
            )))
            .panel(Panel::new("applied voltage (V)").series(Series::new(
                "u",
                trace.t_s.clone(),
                trace.u.clone(),
            )));
        self.figure(stem, &fig)?;
        // Data every 10th sample (10 ms): the figures' resolution, a tenth of the size.
        let every = |v: &[f64]| v.iter().step_by(10).copied().collect::<Vec<f64>>();
        let (t, r, e, u) = (
            every(&trace.t_s),
            every(&trace.r),
            every(&trace.e),
            every(&trace.u),
        );
        let tip = every(&tip);
        let m = measured.map(every);
        let mut cols: Vec<(&str, &[f64])> = vec![
            ("t_s", &t),
            ("r_mm", &r),
            ("tip_mm", &tip),
            ("e_mm", &e),
            ("u_v", &u),
        ];
        if let Some(m) = &m {
            cols.push(("measured_mm", m));
        }
        self.csv(stem, &cols)
    }
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e.into(),
    })
}

/// What the controller read over a run, in mm.
fn measured_mm(trace: &Trace) -> Vec<f64> {
    trace.measured.iter().map(|m| m * trace.alpha).collect()
}

fn hold_s(trace: &Trace, run_s: f64) -> f64 {
    hold_time(trace, Band::PAPER, DEFAULT_DWELL_S).seconds(run_s)
}

fn pid_run(
    plant: &TransferFunction,
    g: PidGains,
    duration_s: f64,
    limit: Limit,
    r: &Signal,
) -> Result<Trace> {
    let r = r.sample(TS_S, duration_s)?;
    let mut pid = Pid::builder(TS_S)
        .gains(g.kp, g.ki, g.kd)
        .limit(limit)
        .build()?;
    let mut sim = plant.simulator();
    Ok(simulate(
        &mut sim,
        &mut pid,
        &r,
        &LoopOptions::builder(TS_S).limit(limit).build()?,
    )?)
}

/// The paper's PID hold (Fig. 9) that [`calibrate_tau_r`] calibrates the strip to (s).
pub const TARGET_PID_HOLD_S: f64 = 12.3;

/// The relaxing strip's τr (K = 6 mm/V, τ1 = 0.114 s, β = 1, at 1 ms) calibrated so that the
/// Taguchi-tuned PID (`iterations` rounds, hold cost) holds 5 mm within ±2 % for
/// [`TARGET_PID_HOLD_S`] under ±3 V: two rounds of tuning at τr, then bisecting τr on
/// [0.5, 20] s (22 steps) with those gains fixed. `ipmc reproduce` and
/// `examples/paper_control` both use it, so that they report the same τr and hold (the
/// `--quick` reproduction skips it and uses a fixed τr near what it gives, with 3 tuning rounds
/// instead of 8).
///
/// # Errors
/// The errors of tuning and simulating.
pub fn calibrate_tau_r(iterations: usize) -> Result<f64> {
    let step = Signal::constant(R_MM)?;
    let mut tau_r = model::DEFAULT_TAU_R_S;
    for _ in 0..2 {
        let g = tuned_pid(&strip(tau_r)?.discretize(TS_S)?, iterations)?;
        let (mut lo, mut hi) = (0.5, 20.0);
        for _ in 0..22 {
            let mid = 0.5 * (lo + hi);
            let trace = pid_run(
                &strip(mid)?.discretize(TS_S)?,
                g,
                20.0,
                Limit::default(),
                &step,
            )?;
            if hold_s(&trace, 20.0) < TARGET_PID_HOLD_S {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        tau_r = 0.5 * (lo + hi);
    }
    Ok(tau_r)
}

fn tuned_pid(plant: &TransferFunction, iterations: usize) -> Result<PidGains> {
    let r = vec![R_MM; (20.0 / TS_S) as usize];
    let search = TaguchiSearch::builder().iterations(iterations).build()?;
    Ok(tune_pid(
        plant,
        &r,
        &LoopOptions::new(TS_S)?,
        &default_pid_factors(),
        Cost::Hold,
        &search,
    )?
    .gains)
}

/// Gain ranges for the camera loop, a decade narrower than [`default_pid_factors`]: with a
/// frame of delay the wide ranges' upper levels (kp = 10, ki = 1000, kd = 0.05) destabilise
/// the loop, every row of the first L9 round fails, and the search has nothing to rank.
fn camera_pid_factors() -> Result<Vec<ipmc_control::taguchi::Factor>> {
    use ipmc_control::taguchi::Factor;
    Ok(vec![
        Factor::log("kp", 1e-3, 1.0)?,
        Factor::log("ki", 0.1, 30.0)?,
        Factor::linear("kd", 0.0, 0.002)?,
    ])
}

fn strip(tau_r_s: f64) -> Result<IpmcModel> {
    Ok(IpmcModel::builder().tau_r_s(tau_r_s).build()?)
}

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
    config: ExperimentConfig,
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
    ("identification", identification),
    ("control simulations", control_simulations),
    ("camera measurement", camera_measurement),
    ("virtual experiment", virtual_experiment),
    ("hold-time bound and MPC", bound_and_mpc),
];

/// Runs the reproduction (see the module docs), calling `progress(step, of, name)` before
/// each of the [`STEPS`].
///
/// # Errors
/// Any layer's error, and [`Error::Io`] naming a file that could not be written.
pub fn run(options: &Options, progress: &mut dyn FnMut(usize, usize, &str)) -> Result<Report> {
    let started = Instant::now();
    for sub in ["figures", "data"] {
        let d = options.out_dir.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| Error::Io {
            path: d.clone(),
            source: e.into(),
        })?;
    }
    let mut cx = Context {
        out: Out {
            dir: options.out_dir.clone(),
            files: Vec::new(),
        },
        quick: options.quick,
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
    let report_path = options.out_dir.join("REPORT.md");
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

/// §3: a sweep + step on a resonant, partly relaxing strip measured with camera-like noise
/// and pixels; 4th order by eq. (1), then 2nd order (Fig. 4).
fn identification(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    let (beta, resonance_hz, noise_mm, quantum_mm) = (1.0 / 3.0, 8.0, 0.02, 0.09);
    let truth = IpmcModel::builder()
        .gain(9.0)
        .tau1_s(0.114)
        .beta(beta)
        .tau_r_s(4.0)
        .resonance(resonance_hz, 0.15)
        .build()?
        .discretize(TS_S)?;
    cx.assumptions.push(format!(
        "Identification (§3): a resonant, partly relaxing strip ({} Hz, β = {beta:.3}) measured with {} mm noise and {} mm pixels; from the camera, the calibrated strip filmed at the camera's rate.",
        Num(resonance_hz),
        Num(noise_mm),
        Num(quantum_mm)
    ));
    let ident_s = if quick { 10.0 } else { 20.0 };
    let excitation = Signal::concat(vec![
        (
            Signal::linear_sweep(0.05, 20.0, 0.5 * ident_s, 0.5)?,
            0.5 * ident_s,
        ),
        (Signal::constant(0.5)?, 0.5 * ident_s),
    ])?;
    let measure = |u: &[f64], seed: u64| -> Result<Vec<f64>> {
        let mut noise = GaussianNoise::new(noise_mm, seed)?;
        let q = Quantizer::new(quantum_mm)?;
        Ok(truth
            .forced_response(u)?
            .iter()
            .map(|y| q.quantize(y + noise.sample()))
            .collect())
    };
    let u = excitation.sample(TS_S, ident_s)?;
    let y = measure(&u, 1)?;
    let data = Dataset::new(u.clone(), y.clone(), TS_S)?;
    let fit = output_error(&data, &ModelOrders::new(4)?, &OeOptions::default())?;
    let second = ipmc_ident::modal::modal_reduction(&fit.tf, 2)?;
    let t: Vec<f64> = (0..u.len()).map(|i| i as f64 * TS_S).collect();
    let y4 = fit.tf.forced_response(&u)?;
    let y2 = second.model.forced_response(&u)?;
    let square = Signal::square(0.1, 0.5)?.sample(TS_S, 20.0)?;
    let y_val = measure(&square, 100)?;
    let fit2_val = metrics::fit_percent(&y_val, &second.model.forced_response(&square)?)?;
    cx.headline.ident_fit_4th_percent = fit.fit_percent;
    cx.headline.ident_fit_2nd_validation_percent = fit2_val;
    cx.out.figure(
        "fig04_identification",
        &Figure::new(
            "Identification: sweep + step, measured vs models",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("measured", t.clone(), y.clone()))
                .series(Series::new("4th order", t.clone(), y4.clone()))
                .series(Series::new("2nd order", t.clone(), y2.clone())),
        )
        .panel(Panel::new("drive (V)").series(Series::new("u", t.clone(), u.clone()))),
    )?;
    cx.out.csv(
        "fig04_identification",
        &[
            ("t_s", &t),
            ("u_v", &u),
            ("y_mm", &y),
            ("y4_mm", &y4),
            ("y2_mm", &y2),
        ],
    )?;
    rows.push(Row {
        quantity: "identified model (§3)".into(),
        paper: "4th-order TF from sweep + step by eq. (1), reduced to 2nd order (eq. 2)".into(),
        ours: format!(
            "4th order fit {:.2} %; 2nd order (modal) {:.1} % on a fresh 0.1 Hz square; den {}",
            fit.fit_percent,
            fit2_val,
            fmt_poly(second.model.den())
        ),
        figure: Some("fig04_identification".into()),
    });
    rows.push(frf_bode(
        cx,
        &u[..u.len() / 2],
        &y[..y.len() / 2],
        &fit.tf,
        &second.model,
    )?);

    Ok(rows)
}

/// Beyond the paper: the empirical frequency response of the identification's sweep (Welch)
/// with the identified models' Bode over it (`figures/frf_bode`).
fn frf_bode(
    cx: &mut Context,
    u: &[f64],
    y: &[f64],
    fourth: &TransferFunction,
    second: &TransferFunction,
) -> Result<Row> {
    use ipmc_ident::frf::{WelchOptions, welch_frf};
    let frf = welch_frf(
        &Dataset::new(u.to_vec(), y.to_vec(), TS_S)?,
        &WelchOptions::default(),
    )?;
    let h4 = fourth.freq_response(&frf.frequency_hz)?;
    let h2 = second.freq_response(&frf.frequency_hz)?;
    cx.out.figure(
        "frf_bode",
        &crate::figure::bode_figure(
            "Frequency response of the sweep (Welch) and the identified models",
            &frf,
            &[("4th order", &h4), ("2nd order", &h2)],
        ),
    )?;
    let (m4, p4) = ipmc_ident::frf::bode(&h4);
    cx.out.csv(
        "frf_bode",
        &[
            ("frequency_hz", &frf.frequency_hz),
            ("magnitude", &frf.magnitude),
            ("phase_deg", &frf.phase_deg),
            ("coherence", &frf.coherence),
            ("model4_magnitude", &m4),
            ("model4_phase_deg", &p4),
        ],
    )?;
    // How far the 4th-order model is from the estimate where the estimate is trustworthy.
    let (mut worst_db, mut top_hz, mut count) = (0.0_f64, 0.0_f64, 0);
    for (((&f, &g2), &m), &model) in frf
        .frequency_hz
        .iter()
        .zip(&frf.coherence)
        .zip(&frf.magnitude)
        .zip(&m4)
    {
        if g2 >= 0.9 && f <= 20.0 {
            worst_db = worst_db.max((20.0 * (model / m).log10()).abs());
            top_hz = top_hz.max(f);
            count += 1;
        }
    }
    Ok(Row {
        quantity: "frequency response of the sweep (beyond the paper)".into(),
        paper: "—".into(),
        ours: format!(
            "Welch, {} averages of {} samples (Hann, 50 % overlap): the 4th-order model within {worst_db:.1} dB of it at the {count} frequencies with γ² ≥ 0.9 up to {top_hz:.1} Hz",
            frf.n_averages, frf.segment_len
        ),
        figure: Some("frf_bode".into()),
    })
}

/// The simulated control results (Figs. 6–14): eq. (2) as printed, then the relaxing strip
/// calibrated so the tuned PID holds as long as the paper's.
fn control_simulations(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    // 2. Control simulations (Figs. 6–14).
    let iterations = cx.iterations();
    let paper = model::paper_model(TS_S)?;
    let g_paper = tuned_pid(&paper, iterations)?;
    let step = Signal::constant(R_MM)?;
    let free = pid_run(
        &paper,
        g_paper,
        if quick { 30.0 } else { 100.0 },
        Limit::none(),
        &step,
    )?;
    let u_start = free.u[(1.0 / TS_S) as usize];
    let u_end = free.u[free.u.len() - 1];
    cx.out.trace(
        "eq2_pid_step_nolimit",
        "Eq. (2) as printed: PID step, no limit — the voltage falls",
        &free,
        None,
    )?;
    rows.push(Row {
        quantity: "eq. (2) under the PID".into(),
        paper: "saturates at ±3 V (Fig. 9)".into(),
        ours: format!("cannot saturate: the holding voltage falls, {u_start:.3} → {u_end:.3} V"),
        figure: Some("eq2_pid_step_nolimit".into()),
    });

    let tau_r = if quick {
        CALIBRATED_TAU_R_S
    } else {
        calibrate_tau_r(iterations)?
    };
    cx.headline.tau_r_s = tau_r;
    let relaxing = strip(tau_r)?;
    cx.assumptions.push(format!(
        "Setpoint {} mm; hold = the time the tip stays within {} after settling ≥ {} s; plant and controllers at {} ms.",
        Num(R_MM),
        Band::PAPER,
        Num(DEFAULT_DWELL_S),
        Num(TS_S * 1e3)
    ));
    cx.assumptions.push(format!(
        "The simulated strip: K = {} mm/V, τ1 = {} s, β = {} with τr calibrated so the Taguchi-tuned PID holds {} s; eq. (2) as printed cannot saturate, so it is shown but not used for hold times.",
        Num(relaxing.gain() * PAPER_ALPHA),
        Num(relaxing.tau1_s()),
        Num(relaxing.beta()),
        Num(TARGET_PID_HOLD_S)
    ));
    cx.assumptions.push(format!(
        "Tuning: Taguchi L9 with iterative refinement ({iterations} rounds), the cost = the hold time of a 20 s run."
    ));
    let plant = relaxing.discretize(TS_S)?;
    let g = tuned_pid(&plant, iterations)?;
    let long_s = if quick { 30.0 } else { 100.0 };
    let fig9 = pid_run(&plant, g, 20.0, Limit::default(), &step)?;
    cx.headline.pid_hold_s = hold_s(&fig9, 20.0);
    cx.out.trace(
        "fig09_pid_step_limit",
        "Fig. 9: PID step, ±3 V (relaxing strip)",
        &fig9,
        None,
    )?;
    cx.out.trace(
        "fig06_pid_step_nolimit",
        "Fig. 6: PID step, no limit (relaxing strip)",
        &pid_run(&plant, g, long_s, Limit::none(), &step)?,
        None,
    )?;
    cx.out.trace(
        "fig07_pid_step_1s_nolimit",
        "Fig. 7: PID step, first second, no limit",
        &pid_run(&plant, g, 1.0, Limit::none(), &step)?,
        None,
    )?;
    let sq = Signal::square(0.1, R_MM)?;
    cx.out.trace(
        "fig08_pid_square_nolimit",
        "Fig. 8: PID, 100 mHz square, no limit",
        &pid_run(&plant, g, 20.0, Limit::none(), &sq)?,
        None,
    )?;
    cx.out.trace(
        "fig10_pid_square_limit",
        "Fig. 10: PID, 100 mHz square, ±3 V",
        &pid_run(&plant, g, 20.0, Limit::default(), &sq)?,
        None,
    )?;
    let sine_trace = pid_run(
        &plant,
        g,
        20.0,
        Limit::default(),
        &Signal::sine(1.0, R_MM, 0.0)?,
    )?;
    let sine_sat =
        sine_trace.saturated.iter().filter(|&&s| s).count() as f64 / sine_trace.u.len() as f64;
    cx.out.trace(
        "fig11_pid_sine_limit",
        "Fig. 11: PID, 1 Hz sine, ±3 V",
        &sine_trace,
        None,
    )?;
    rows.push(Row {
        quantity: "PID hold, simulated (Fig. 9)".into(),
        paper: "12.3 s".into(),
        ours: format!(
            "{:.2} s (relaxing strip K = {} mm/V, τ1 = {} s, β = {}, τr {} {tau_r:.3} s; kp {:.3}, ki {:.2}, kd {:.4})",
            cx.headline.pid_hold_s,
            Num(relaxing.gain() * PAPER_ALPHA),
            Num(relaxing.tau1_s()),
            Num(relaxing.beta()),
            if quick {
                "= (fixed in --quick, which does not calibrate; fewer tuning rounds)"
            } else {
                "calibrated to"
            },
            g.kp,
            g.ki,
            g.kd
        ),
        figure: Some("fig09_pid_step_limit".into()),
    });
    rows.push(Row {
        quantity: "1 Hz sine under ±3 V (Fig. 11)".into(),
        paper: "tracked without saturating".into(),
        ours: format!("{:.1} % of samples at the limit", 100.0 * sine_sat),
        figure: Some("fig11_pid_sine_limit".into()),
    });

    let r20 = vec![R_MM; (20.0 / TS_S) as usize];
    let mrac_search = TaguchiSearch::builder()
        .iterations(if quick { 2 } else { 6 })
        .build()?;
    let tuned = tune_mrac(
        &plant,
        &r20,
        &LoopOptions::new(TS_S)?,
        &Mrac::builder(TS_S),
        &default_mrac_factors(),
        Cost::Hold,
        &mrac_search,
    )?;
    let mut mrac = Mrac::builder(TS_S).gammas(tuned.gammas).build()?;
    let fig14 = simulate(
        &mut plant.simulator(),
        &mut mrac,
        &r20,
        &LoopOptions::new(TS_S)?,
    )?;
    cx.headline.mrac_hold_s = hold_s(&fig14, 20.0);
    cx.out.trace(
        "fig14_mrac_step_limit",
        "Fig. 14: MRAC step, ±3 V (relaxing strip)",
        &fig14,
        None,
    )?;
    let mut mrac_free = Mrac::builder(TS_S)
        .gammas(tuned.gammas)
        .limit(Limit::none())
        .build()?;
    let r_long = vec![R_MM; (long_s / TS_S) as usize];
    let fig13 = simulate(
        &mut plant.simulator(),
        &mut mrac_free,
        &r_long,
        &LoopOptions::builder(TS_S).limit(Limit::none()).build()?,
    )?;
    cx.headline.mrac_unlimited_peak_v = summarize(&fig13).peak_voltage_v;
    cx.out.trace(
        "fig13_mrac_step_nolimit",
        "Fig. 13: MRAC step, no limit",
        &fig13,
        None,
    )?;
    rows.push(Row {
        quantity: "MRAC hold, simulated (Fig. 14)".into(),
        paper: "13.8 s".into(),
        ours: format!(
            "{:.2} s on the same strip (γ {:.1e}, {:.1e}, {:.1e}, {:.1e}): both controllers track almost exactly, and a fully relaxing strip needs (r/K)(1 + t/τr) to stay put whatever computes it",
            cx.headline.mrac_hold_s, tuned.gammas[0], tuned.gammas[1], tuned.gammas[2], tuned.gammas[3]
        ),
        figure: Some("fig14_mrac_step_limit".into()),
    });
    rows.push(Row {
        quantity: format!("MRAC without limit, peak voltage in {long_s:.0} s (Fig. 13)"),
        paper: "up to ~20 V in 100 s".into(),
        ours: format!("{:.1} V", cx.headline.mrac_unlimited_peak_v),
        figure: Some("fig13_mrac_step_nolimit".into()),
    });

    cx.strip = Some(relaxing);
    cx.mrac_gammas = tuned.gammas;
    Ok(rows)
}

/// The camera measurement: accuracy on the rendered scene, small regions vs full frame.
fn camera_measurement(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    // 3. The camera measurement: accuracy on the rendered scene, small regions vs full frame.
    let vision_s = if quick { 3.0 } else { 10.0 };
    let spec = SequenceOptions::builder().duration_s(vision_s).build()?;
    let samples = simulate_sequence(&spec)?;
    let mut renderer = Renderer::new(spec.scene().clone())?;
    let mut frames = Vec::with_capacity(samples.len());
    let mut truth_px = Vec::with_capacity(samples.len());
    for s in &samples {
        let (img, tip) = renderer.render(s.frame, s.tip_lateral_mm)?;
        frames.push(img);
        truth_px.push([tip.x_px, tip.y_px]);
    }
    let mut learner = RouteLearner::new(RouteOptions::default())?;
    for f in frames.iter().take(90) {
        learner.push(f)?;
    }
    let route = learner.finish(&mut &frames[..90.min(frames.len())])?;
    let mut per_mode = Vec::new();
    for search in [SearchMode::Small, SearchMode::Full] {
        let mut best = f64::INFINITY;
        let mut errs = (0.0, 0.0, 0usize);
        let mut xs = Vec::new();
        for _pass in 0..3 {
            let mut tracker = Tracker::new(
                route.clone(),
                TrackerOptions::builder().search(search).build()?,
            )?;
            let mut times = Vec::with_capacity(frames.len());
            errs = (0.0, 0.0, 0);
            xs.clear();
            for ((f, s), t) in frames.iter().zip(&samples).zip(&truth_px) {
                let t0 = Instant::now();
                let m = tracker.track(f, s.t_s, Some(s.current_ma));
                times.push(t0.elapsed().as_secs_f64());
                xs.push(m.x_px);
                if m.status == Status::Ok {
                    errs.0 += (m.x_px - t[0]).powi(2);
                    errs.1 += (m.y_px - t[1]).powi(2);
                    errs.2 += 1;
                }
            }
            times.sort_by(f64::total_cmp);
            best = best.min(1e3 * times[times.len() / 2]);
        }
        per_mode.push((
            best,
            (errs.0 / errs.2.max(1) as f64).sqrt(),
            (errs.1 / errs.2.max(1) as f64).sqrt(),
            xs,
        ));
    }
    cx.headline.small_ms_per_frame = per_mode[0].0;
    cx.headline.full_ms_per_frame = per_mode[1].0;
    cx.headline.time_saved_percent =
        100.0 * (1.0 - cx.headline.small_ms_per_frame / cx.headline.full_ms_per_frame);
    cx.headline.tip_rms_x_px = per_mode[0].1;
    cx.headline.tip_rms_y_px = per_mode[0].2;
    let tv: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
    let ex: Vec<f64> = per_mode[0]
        .3
        .iter()
        .zip(&truth_px)
        .map(|(x, t)| x - t[0])
        .collect();
    let tx: Vec<f64> = truth_px.iter().map(|t| t[0]).collect();
    cx.out.figure(
        "vision_accuracy",
        &Figure::new(
            format!(
                "Camera: tracked tip vs the renderer's truth (σ = {} grey levels)",
                Num(spec.scene().noise_sigma())
            ),
            "time (s)",
        )
        .panel(
            Panel::new("tip x (px)")
                .series(Series::new("truth", tv.clone(), tx.clone()))
                .series(Series::new("tracked", tv.clone(), per_mode[0].3.clone())),
        )
        .panel(Panel::new("error in x (px)").series(Series::new(
            "tracked − truth",
            tv.clone(),
            ex.clone(),
        ))),
    )?;
    cx.out.csv(
        "vision_accuracy",
        &[
            ("t_s", &tv),
            ("truth_x_px", &tx),
            ("tracked_x_px", &per_mode[0].3),
            ("error_x_px", &ex),
        ],
    )?;
    let mm_per_px = spec.scene().mm_per_px();
    cx.assumptions.push(format!(
        "The camera: {}×{} at {} mm/px, the rendered scene of `ipmc_vision::synth` (σ = {} grey levels of noise, blur {} px).",
        spec.scene().width_px(),
        spec.scene().height_px(),
        Num(mm_per_px),
        Num(spec.scene().noise_sigma()),
        Num(spec.scene().blur_sigma_px())
    ));
    rows.push(Row {
        quantity: "camera accuracy".into(),
        paper: "1 px (±0.09 mm)".into(),
        ours: format!(
            "{:.3} px ({:.4} mm) RMS across the strip, {:.3} px along it, σ = {} grey-level noise",
            cx.headline.tip_rms_x_px,
            cx.headline.tip_rms_x_px * mm_per_px,
            cx.headline.tip_rms_y_px,
            Num(spec.scene().noise_sigma())
        ),
        figure: Some("vision_accuracy".into()),
    });
    rows.push(Row {
        quantity: "small regions vs full frame".into(),
        paper: "17 % faster".into(),
        ours: format!(
            "{:.3} vs {:.3} ms per frame: {:.1}× faster, {:.0} % less time (same detector both ways)",
            cx.headline.small_ms_per_frame,
            cx.headline.full_ms_per_frame,
            cx.headline.full_ms_per_frame / cx.headline.small_ms_per_frame,
            cx.headline.time_saved_percent
        ),
        figure: None,
    });
    drop(frames);

    Ok(rows)
}

/// The virtual experiment: the tracker in the loop at 60 fps (Figs. 15–18).
fn virtual_experiment(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    // 4. The virtual experiment: tracker in the loop at 60 fps (Figs. 15–18).
    let relaxing = cx
        .strip
        .expect("the control step runs before the experiment");
    let gammas = cx.mrac_gammas;
    let iterations = cx.iterations();
    let config = ExperimentConfig::new(relaxing);
    cx.assumptions.push(format!(
        "The camera loop runs once per frame ({} fps); its measurements reach the controller {} frame(s) late.",
        Num(config.fps),
        config.delay_frames
    ));
    let fps = config.fps;
    let mut camera = CameraSensor::learn(&config)?;
    // Re-tune for the camera loop: the plant seen every frame (ZOH at 1/60 s), one frame late,
    // with the tracker's noise (0.05 px = 0.0045 mm).
    let ts_c = 1.0 / fps;
    let plant_c = relaxing.discretize(ts_c)?;
    let rc = vec![R_MM; (20.0 * fps) as usize];
    let sensor = ModelSensor::builder()
        .latency(config.delay_frames)
        .noise(0.05 * config.scene.mm_per_px() / 1e3, 7)
        .build()?;
    let loop_c = LoopOptions::builder(ts_c).sensor(sensor).build()?;
    let search = TaguchiSearch::builder().iterations(iterations).build()?;
    let gc = tune_pid(
        &plant_c,
        &rc,
        &loop_c,
        &camera_pid_factors()?,
        Cost::Hold,
        &search,
    )?
    .gains;
    let exp_s = if quick { 14.0 } else { 20.0 };
    let mut pid = Pid::builder(ts_c).gains(gc.kp, gc.ki, gc.kd).build()?;
    let loop_x = config.loop_config()?;
    let r_exp = config.reference_mm(R_MM, exp_s);
    camera.rest();
    let fig16 = run_loop(&mut config.plant()?, &mut pid, &mut camera, &r_exp, &loop_x)?;
    let fig16_frames = camera.counts();
    cx.headline.camera_pid_hold_s = hold_s(&fig16, exp_s);
    cx.out.trace(
        "fig16_camera_pid_step",
        "Fig. 16: PID step with camera feedback at 60 fps, ±3 V",
        &fig16,
        Some(&measured_mm(&fig16)),
    )?;
    rows.push(Row {
        quantity: "PID hold with camera feedback (Fig. 16)".into(),
        paper: "12.2 s".into(),
        ours: format!(
            "{:.2} s (re-tuned for the 60 fps loop, one frame late: kp {:.3}, ki {:.2}, kd {:.4}); {} of {} frames lost",
            cx.headline.camera_pid_hold_s, gc.kp, gc.ki, gc.kd, fig16_frames.lost, fig16_frames.frames
        ),
        figure: Some("fig16_camera_pid_step".into()),
    });
    let mut mrac = Mrac::builder(TS_S).gammas(gammas).build()?;
    let mut laser = LaserFeedback::new(&config);
    let fig17 = run_loop(&mut config.plant()?, &mut mrac, &mut laser, &r_exp, &loop_x)?;
    let fig17_measured = measured_mm(&fig17);
    // Held is about what the controller sees: the laser spot's position.
    let mut laser_view = fig17.clone();
    for (e, (r, m)) in laser_view
        .e
        .iter_mut()
        .zip(laser_view.r.iter().zip(&fig17_measured))
    {
        *e = r - m;
    }
    cx.headline.laser_mrac_hold_s = hold_s(&laser_view, exp_s);
    cx.out.trace(
        "fig17_laser_mrac_step",
        "Fig. 17: MRAC step with laser feedback, ±3 V",
        &fig17,
        Some(&fig17_measured),
    )?;
    rows.push(Row {
        quantity: "MRAC hold with laser feedback (Fig. 17)".into(),
        paper: "13.5 s".into(),
        ours: format!(
            "{:.2} s holding the laser spot ({} mm from the clamp) at {} mm: the tip is then further out and needs more voltage",
            cx.headline.laser_mrac_hold_s,
            Num(config.laser.beam_axial_mm()),
            Num(R_MM)
        ),
        figure: Some("fig17_laser_mrac_step".into()),
    });
    let mut pid = Pid::builder(ts_c).gains(gc.kp, gc.ki, gc.kd).build()?;
    camera.rezero();
    let square = Signal::square(0.1, R_MM)?.sample(config.plant_ts_s, exp_s)?;
    let fig18 = run_loop(
        &mut config.plant()?,
        &mut pid,
        &mut camera,
        &square,
        &loop_x,
    )?;
    let fig18_frames = camera.counts();
    let s18 = summarize(&fig18);
    cx.out.trace(
        "fig18_camera_pid_square",
        "Fig. 18: PID, 100 mHz square with camera feedback, ±3 V",
        &fig18,
        Some(&measured_mm(&fig18)),
    )?;
    rows.push(Row {
        quantity: "PID 100 mHz square with camera feedback (Fig. 18)".into(),
        paper: "tracked, with the camera's delay".into(),
        ours: format!(
            "RMS error {:.2} mm, peak voltage {:.2} V, {} frames lost",
            s18.mse.sqrt(),
            s18.peak_voltage_v,
            fig18_frames.lost
        ),
        figure: Some("fig18_camera_pid_square".into()),
    });

    // Fig. 15: camera vs laser on a 0.5 V sinusoid (the paper gives no frequency).
    let fig15_hz = 0.5;
    cx.assumptions.push(format!(
        "The laser reads the strip {} mm from the clamp ({:.0} % of its length); Fig. 15's sinusoid is {} Hz.",
        Num(config.laser.beam_axial_mm()),
        100.0 * config.laser.beam_axial_mm() / config.scene.geometry().length_mm(),
        Num(fig15_hz)
    ));
    let film = experiment::film_open_loop(
        &config,
        &mut camera,
        &Signal::sine(fig15_hz, 0.5, 0.0)?,
        if quick { 4.0 } else { 10.0 },
    )?;
    let col = |f: fn(&experiment::FilmedFrame) -> f64| film.iter().map(f).collect::<Vec<f64>>();
    let (ft, fu, ftip, fcam, flaser) = (
        col(|f| f.t_s),
        col(|f| f.voltage_v),
        col(|f| f.tip_mm),
        col(|f| f.camera_mm.unwrap_or(f64::NAN)),
        col(|f| f.laser_mm),
    );
    let peak = |v: &[f64]| {
        v.iter()
            .filter(|x| x.is_finite())
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    cx.headline.laser_to_tip_peak_ratio = peak(&flaser) / peak(&ftip);
    let cam_peak_err = (peak(&fcam) - peak(&ftip)).abs();
    cx.out.figure(
        "fig15_camera_vs_laser",
        &Figure::new(
            "Fig. 15: 0.5 V sinusoid, camera and laser on the same run",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("tip (truth)", ft.clone(), ftip.clone()))
                .series(Series::new("camera", ft.clone(), fcam.clone()))
                .series(Series::new("laser (20 mm)", ft.clone(), flaser.clone())),
        )
        .panel(Panel::new("drive (V)").series(Series::new("u", ft.clone(), fu.clone()))),
    )?;
    cx.out.csv(
        "fig15_camera_vs_laser",
        &[
            ("t_s", &ft),
            ("u_v", &fu),
            ("tip_mm", &ftip),
            ("camera_mm", &fcam),
            ("laser_mm", &flaser),
        ],
    )?;
    rows.push(Row {
        quantity: "camera vs laser (Fig. 15)".into(),
        paper: "the laser reads less than the tip at the peaks".into(),
        ours: format!(
            "laser peak = {:.0} % of the tip's (it reads {} mm from the clamp, the tip is at {} mm); camera peak within {:.3} mm of the tip's",
            100.0 * cx.headline.laser_to_tip_peak_ratio,
            Num(config.laser.beam_axial_mm()),
            Num(config.scene.geometry().length_mm()),
            cam_peak_err
        ),
        figure: Some("fig15_camera_vs_laser".into()),
    });

    // Fig. 4 from the camera: identify from tracker data and from the true tip (same frames).
    let id_s = if quick { 12.0 } else { 30.0 };
    let drive = Signal::concat(vec![
        (Signal::log_sweep(0.05, 5.0, 0.5 * id_s, 1.0)?, 0.5 * id_s),
        (Signal::constant(1.0)?, 0.5 * id_s),
    ])?;
    let rec = experiment::film_open_loop(&config, &mut camera, &drive, id_s)?;
    let u_c: Vec<f64> = rec.iter().map(|f| f.voltage_v).collect();
    let tip_c: Vec<f64> = rec.iter().map(|f| f.tip_mm).collect();
    // A lost frame keeps the previous measurement (the tracker marks it; none expected here).
    let mut last = 0.0;
    let cam_c: Vec<f64> = rec
        .iter()
        .map(|f| {
            if let Some(m) = f.camera_mm {
                last = m;
            }
            last
        })
        .collect();
    let spec2 = ModelOrders::new(2)?;
    let from_camera = output_error(
        &Dataset::new(u_c.clone(), cam_c.clone(), ts_c)?,
        &spec2,
        &OeOptions::default(),
    )?;
    let from_truth = output_error(
        &Dataset::new(u_c.clone(), tip_c.clone(), ts_c)?,
        &spec2,
        &OeOptions::default(),
    )?;
    let val_u = Signal::square(0.1, 1.0)?.sample(ts_c, 20.0)?;
    let val_y = relaxing.discretize(ts_c)?.forced_response(&val_u)?;
    let val_y: Vec<f64> = val_y.iter().map(|y| y * ipmc_plant::PAPER_ALPHA).collect();
    cx.headline.camera_model_fit_percent =
        metrics::fit_percent(&val_y, &from_camera.tf.forced_response(&val_u)?)?;
    cx.headline.truth_model_fit_percent =
        metrics::fit_percent(&val_y, &from_truth.tf.forced_response(&val_u)?)?;
    let tc: Vec<f64> = rec.iter().map(|f| f.t_s).collect();
    let yc = from_camera.tf.forced_response(&u_c)?;
    cx.out.figure(
        "fig04_camera_identification",
        &Figure::new(
            "Fig. 4: identification from the tracker (60 fps) vs from the true tip",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("tip (truth)", tc.clone(), tip_c.clone()))
                .series(Series::new("camera", tc.clone(), cam_c.clone()))
                .series(Series::new("model from camera", tc.clone(), yc.clone())),
        )
        .panel(Panel::new("drive (V)").series(Series::new("u", tc.clone(), u_c.clone()))),
    )?;
    cx.out.csv(
        "fig04_camera_identification",
        &[
            ("t_s", &tc),
            ("u_v", &u_c),
            ("tip_mm", &tip_c),
            ("camera_mm", &cam_c),
            ("model_mm", &yc),
        ],
    )?;
    rows.push(Row {
        quantity: "identification from the camera (Fig. 4)".into(),
        paper: "the model is identified from camera measurements".into(),
        ours: format!(
            "2nd-order models at 60 fps: from the tracker {:.2} %, from the true tip {:.2} % (fit on a fresh 0.1 Hz square, truth as reference)",
            cx.headline.camera_model_fit_percent, cx.headline.truth_model_fit_percent
        ),
        figure: Some("fig04_camera_identification".into()),
    });

    rows.push(greybox_from_camera(cx, &config, &mut camera)?);

    cx.experiment = Some(Rig {
        config,
        camera,
        plant_c,
    });
    Ok(rows)
}

/// Every how many frames the virtual camera's step recording loses one (a USB camera's 1 %).
const GREYBOX_DROP_EVERY: usize = 100;

/// The strip's physics from the virtual camera: a 1 V step from rest filmed at 60 fps and
/// tracked, 1 % of the frames lost (so the time stamps are uneven), fitted by the grey box at
/// the frames' own times with an offset and a drift; each parameter with its 95 % interval
/// beside the value the simulation used (where the reproduction calibrated τr by hand).
fn greybox_from_camera(
    cx: &mut Context,
    config: &ExperimentConfig,
    camera: &mut CameraSensor,
) -> Result<Row> {
    let step_s = if cx.quick { 12.0 } else { 20.0 };
    let film = experiment::film_open_loop(config, camera, &Signal::step(1.0, 0.5)?, step_s)?;
    let kept: Vec<&experiment::FilmedFrame> = film
        .iter()
        .enumerate()
        .filter(|(k, f)| k % GREYBOX_DROP_EVERY != GREYBOX_DROP_EVERY / 3 && f.camera_mm.is_some())
        .map(|(_, f)| f)
        .collect();
    let t: Vec<f64> = kept.iter().map(|f| f.t_s).collect();
    let u: Vec<f64> = kept.iter().map(|f| f.voltage_v).collect();
    let y: Vec<f64> = kept.iter().filter_map(|f| f.camera_mm).collect();
    let options = GreyBoxOptions::builder().drift(true).build()?;
    let started = Instant::now();
    let fit = fit_greybox(&Recording::new(t.clone(), u.clone(), y.clone())?, &options)?;
    let fit_ms = 1e3 * started.elapsed().as_secs_f64();
    let strip = config.strip;
    let truth = [
        ("K (mm/V)", fit.gain, strip.gain() * PAPER_ALPHA),
        ("τ1 (s)", fit.tau1_s, strip.tau1_s()),
        ("β", fit.beta, strip.beta()),
        ("τr (s)", fit.tau_r_s, strip.tau_r_s()),
        (
            "K(1 − β) (mm/V)",
            fit.static_gain,
            strip.static_gain() * PAPER_ALPHA,
        ),
    ];
    let covered = truth.iter().filter(|(_, e, v)| e.covers(*v)).count();
    // The tracker's own scale on these frames (camera over true tip where the tip is out by
    // more than a millimetre): a systematic error no interval of the noise can cover.
    let (sum_ct, sum_tt) =
        kept.iter()
            .filter(|f| f.tip_mm.abs() > 1.0)
            .fold((0.0, 0.0), |(ct, tt), f| {
                (
                    ct + f.camera_mm.unwrap_or(0.0) * f.tip_mm,
                    tt + f.tip_mm * f.tip_mm,
                )
            });
    let tracker_scale = if sum_tt > 0.0 {
        sum_ct / sum_tt
    } else {
        f64::NAN
    };
    cx.headline.greybox_covered = covered;
    cx.headline.greybox_tau_r_s = fit.tau_r_s.value;
    let yhat = fit.response(&t, &u)?;
    let offset = fit.nuisance.offset.map_or(0.0, |o| o.value);
    let drift = fit.nuisance.drift_per_s.map_or(0.0, |d| d.value);
    let model: Vec<f64> = yhat
        .iter()
        .zip(&t)
        .map(|(m, tk)| m + offset + drift * (tk - t[0]))
        .collect();
    cx.out.figure(
        "greybox_camera_step",
        &Figure::new(
            "The strip's grey box from the camera: a 1 V step at 60 fps, 1 % of frames lost",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("camera", t.clone(), y.clone()))
                .series(Series::new("grey box", t.clone(), model.clone())),
        ),
    )?;
    cx.out.csv(
        "greybox_camera_step",
        &[
            ("t_s", &t),
            ("u_v", &u),
            ("camera_mm", &y),
            ("model_mm", &model),
        ],
    )?;
    let listed: Vec<String> = truth
        .iter()
        .map(|(name, e, v)| {
            format!(
                "{name} {:.4} [{:.4}, {:.4}] (simulated {:.4}{})",
                e.value,
                e.ci95[0],
                e.ci95[1],
                v,
                if e.covers(*v) { "" } else { ", outside" }
            )
        })
        .collect();
    Ok(Row {
        quantity: "the strip's physics from a camera step (beyond the paper)".into(),
        paper: "τr and β are not identified; the reproduction calibrates τr by hand".into(),
        ours: format!(
            "{} of {} frames at uneven times, fitted in {:.0} ms: {}; {covered} of 5 intervals hold the simulated value; residual lag-1 correlation {:.2}; the tracker reads the tip at {:.4} × its true displacement (its systematic error, outside any interval of the noise)",
            t.len(),
            film.len(),
            fit_ms,
            listed.join("; "),
            fit.quality.residual_lag1,
            tracker_scale
        ),
        figure: Some("greybox_camera_step".into()),
    })
}

/// Beyond the paper: the longest any controller can hold, and an MPC that gets there.
fn bound_and_mpc(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let Rig {
        config,
        mut camera,
        plant_c,
    } = cx
        .experiment
        .take()
        .expect("the experiment step runs before the bound");
    let fps = config.fps;
    let ts_c = 1.0 / fps;
    let loop_x = config.loop_config()?;
    let mut rows = Vec::new();
    // 5. Beyond the paper: the longest any controller can hold, and an MPC that gets there.
    let band = Band::PAPER;
    let problem = HoldProblem::builder(plant_c.clone(), R_MM)
        .band(band)
        .build()?;
    let bound_c = hold_bound(&problem)?;
    cx.headline.bound_s = bound_c.bound_s.unwrap_or(0.0);
    let mut mpc = ipmc_control::mpc::Mpc::builder(plant_c.clone())
        .band(band)
        .build()?;
    let r_mpc = vec![R_MM; ((cx.headline.bound_s + 3.0) * fps) as usize];
    let mpc_model = simulate(
        &mut plant_c.simulator(),
        &mut mpc,
        &r_mpc,
        &LoopOptions::new(ts_c)?,
    )?;
    cx.headline.mpc_hold_s = held_in_band_s(&mpc_model, band, problem.settle_s());
    // With the camera: one frame late, and aiming 20 % inside the band (the tracker's noise
    // and the delay would otherwise step out of it at the edge).
    let mut mpc_cam = ipmc_control::mpc::Mpc::builder(plant_c.clone())
        .band(band)
        .latency_samples(config.delay_frames)
        .margin(0.2)
        .build()?;
    camera.rezero();
    let mpc_run_s = r_mpc.len() as f64 / fps;
    let r_mpc_exp = config.reference_mm(R_MM, mpc_run_s);
    let mpc_run = run_loop(
        &mut config.plant()?,
        &mut mpc_cam,
        &mut camera,
        &r_mpc_exp,
        &loop_x,
    )?;
    // With the camera the loop acts at frame instants, one frame late: measured like the
    // paper's holds (settled ≥ 1 s, first exit), as the PID's row above.
    cx.headline.camera_mpc_hold_s = hold_s(&mpc_run, mpc_run_s);
    cx.out.trace(
        "mpc_camera_step",
        "MPC step with camera feedback at 60 fps, ±3 V",
        &mpc_run,
        Some(&measured_mm(&mpc_run)),
    )?;
    let pid_bound_style = cx.headline.camera_pid_hold_s;
    rows.push(Row {
        quantity: "longest possible hold (the bound, beyond the paper)".into(),
        paper: "— (PID 12.3 s, MRAC 13.8 s)".into(),
        ours: format!(
            "T* = {:.2} s for r = {} mm {band}, ±{} V, output free for {} s (the calibrated strip at {} fps; {} LPs): no controller can hold longer",
            cx.headline.bound_s,
            Num(R_MM),
            Num(problem.limit_v()),
            Num(problem.settle_s()),
            Num(fps),
            bound_c.solves
        ),
        figure: Some("hold_map".into()),
    });
    rows.push(Row {
        quantity: "MPC hold (beyond the paper)".into(),
        paper: "—".into(),
        ours: format!(
            "{:.2} s on the model ({:.1} % of T*, in the band from {} s as the bound counts), {:.2} s with the camera in the loop (measured as the paper's holds; PID: {:.2} s)",
            cx.headline.mpc_hold_s,
            100.0 * cx.headline.mpc_hold_s / cx.headline.bound_s.max(1e-9),
            Num(problem.settle_s()),
            cx.headline.camera_mpc_hold_s,
            pid_bound_style
        ),
        figure: Some("mpc_camera_step".into()),
    });
    // The hold map: T* over setpoints and bands.
    let setpoints: Vec<f64> = if quick {
        vec![2.0, 4.0, 5.0, 6.0, 8.0]
    } else {
        (2..=16).map(|k| 0.5 * k as f64).collect()
    };
    let mut fig = Panel::new("longest hold T* (s)");
    let mut cols: Vec<(String, Vec<f64>)> = Vec::new();
    for pct in [1.0, 2.0, 5.0] {
        let mut t = Vec::new();
        for &r in &setpoints {
            let b = hold_bound(
                &HoldProblem::builder(plant_c.clone(), r)
                    .band(Band::percent(pct)?)
                    .build()?,
            )?;
            t.push(b.bound_s.unwrap_or(f64::NAN));
        }
        fig = fig.series(Series::new(
            format!("T*, ±{pct} %"),
            setpoints.clone(),
            t.clone(),
        ));
        cols.push((format!("bound_s_{pct}pct"), t));
    }
    fig = fig
        .series(Series::new(
            "PID (camera), 5 mm",
            vec![R_MM],
            vec![pid_bound_style],
        ))
        .series(Series::new(
            "MPC (camera), 5 mm",
            vec![R_MM],
            vec![cx.headline.camera_mpc_hold_s],
        ));
    cx.out.figure(
        "hold_map",
        &Figure::new(
            "Hold-time map: the longest any controller keeps r under ±3 V",
            "setpoint r (mm)",
        )
        .panel(fig),
    )?;
    let mut csv_cols: Vec<(&str, &[f64])> = vec![("r_mm", &setpoints)];
    for (name, v) in &cols {
        csv_cols.push((name.as_str(), v.as_slice()));
    }
    cx.out.csv("hold_map", &csv_cols)?;

    Ok(rows)
}

fn fmt_poly(c: &[f64]) -> String {
    let parts: Vec<String> = c.iter().map(|v| format!("{v:.5}")).collect();
    format!("[{}]", parts.join(", "))
}

fn report_markdown(rows: &[Row], assumptions: &[String], quick: bool, seconds: f64) -> String {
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
