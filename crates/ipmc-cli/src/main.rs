//! `ipmc`: the command line of the ipmc toolkit.
//!
//! Every subcommand has `--help`. With `--json` exactly one JSON object goes to stdout; logs go
//! to stderr; on error the exit code is non-zero and stderr holds a one-line cause.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use ipmc::control::{self, Controller, closed_loop, metrics as control_metrics, pid::Pid};
use ipmc::ident;
use ipmc::plant::{self, DiscreteSystem, IpmcModel, Limit, Num, model, signals::Signal};

mod csv_out;
mod design;
mod flags;
mod hold;
mod identify;
mod rig;
mod vision;

use csv_out::{CsvNum, CsvOut, CsvRow};
use flags::MracGammas;
use ipmc::control::pid::PidGains;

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
    #[command(allow_negative_numbers = true)]
    Plant(PlantArgs),
    /// Identify a discrete transfer function from a recording (CSV `t_s,u,y`) by minimising
    /// the simulated output MSE (the paper's eq. 1), and optionally reduce its order.
    #[command(allow_negative_numbers = true)]
    Identify(identify::IdentifyArgs),
    /// Design an identification input for a band within the drive limit: a crest-factor
    /// minimised multisine or a PRBS; writes `t_s,u` as CSV, the crest factor on stderr.
    #[command(allow_negative_numbers = true)]
    Design(design::DesignArgs),
    /// Simulate a closed loop (the paper's PID) on an IPMC plant, write `t_s,r,y,e,u` as CSV
    /// and report the hold time.
    #[command(allow_negative_numbers = true)]
    Simulate(SimulateArgs),
    /// Tune the PID gains or the MRAC adaptation gains by the Taguchi method on a closed-loop
    /// simulation, and print the chosen gains, the cost and the S/N table.
    #[command(allow_negative_numbers = true)]
    Tune(TuneArgs),
    /// Track the strip's free end in camera frames (images or Y4M video) and write
    /// `frame,t_s,tip_x_px,tip_y_px,displacement_mm,status,quality` as CSV.
    #[command(allow_negative_numbers = true)]
    Track(vision::TrackArgs),
    /// Render a synthetic camera sequence of a driven strip: `frames/`, `signals.csv`,
    /// `truth.csv`.
    #[command(allow_negative_numbers = true)]
    Render(vision::RenderArgs),
    /// Calibrate the camera from checkerboard images (Zhang's method with distortion).
    #[command(allow_negative_numbers = true)]
    Calibrate(vision::CalibrateArgs),
    /// The hold-time bound: the longest any controller can keep a setpoint within a band under
    /// the drive limit (a linear program per horizon); `bound_s` null when it cannot be held.
    #[command(allow_negative_numbers = true)]
    HoldBound(hold::HoldBoundArgs),
    /// The bound over setpoints and bands: which positions can be held for how long.
    #[command(allow_negative_numbers = true)]
    HoldMap(hold::HoldMapArgs),
    /// Reproduce the paper end to end: identification, the control simulations, the camera,
    /// the virtual experiment; writes REPORT.md, figures (PNG, SVG) and their data (CSV).
    #[command(allow_negative_numbers = true)]
    Reproduce(ReproduceArgs),
    /// Run the experiment on a rig (a board on a serial port, or `--drive emulate`): route
    /// learning, then the closed loop (or --open-loop for identification recordings) in real
    /// time, stopped safely at 0 V on any fault; a CSV log per frame and a JSON summary.
    #[command(allow_negative_numbers = true)]
    Run(rig::RunArgs),
    /// The rig's tools: a virtual rig (`emulate`) and a drive's conformance check (`check`).
    Rig(rig::RigArgs),
}

#[derive(Debug, clap::Args)]
struct ReproduceArgs {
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

#[derive(Debug, Clone, Copy, ValueEnum)]
enum TuneMethod {
    /// Orthogonal arrays with S/N ratios and iterative range refinement.
    Taguchi,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ArrayKind {
    /// L9(3⁴): 9 runs per round.
    L9,
    /// L18(2¹×3⁷): 18 runs per round (its 3-level columns).
    L18,
    /// L27(3¹³): 27 runs per round.
    L27,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum CostKind {
    /// Mean squared error of r − α·y (smaller the better).
    Mse,
    /// Hold time within ±2 % (larger the better).
    Hold,
}

#[derive(Debug, clap::Args)]
struct TuneArgs {
    /// The controller to tune.
    #[arg(long, value_enum, default_value = "pid")]
    controller: ControllerKind,
    /// The tuning method.
    #[arg(long, value_enum, default_value = "taguchi")]
    method: TuneMethod,
    /// The orthogonal array.
    #[arg(long, value_enum, default_value = "l9")]
    array: ArrayKind,
    /// What to optimise.
    #[arg(long, value_enum, default_value = "hold")]
    cost: CostKind,
    /// Refinement rounds.
    #[arg(long, default_value_t = 8)]
    iterations: usize,
    /// Plant model.
    #[arg(long, value_enum, default_value = "relaxing")]
    plant: ModelKind,
    /// Sample period in seconds.
    #[arg(long, default_value_t = model::DEFAULT_TS_S)]
    ts: f64,
    /// Reference, e.g. `step:5` (mm).
    #[arg(long, default_value = "step:5")]
    reference: String,
    /// Simulated time of each run, seconds.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ControllerKind {
    /// The paper's discrete PID (Fig. 5): e = r − α·y, no anti-windup.
    Pid,
    /// Model-reference adaptive control with four adaptation gains (see --gammas).
    Mrac,
    /// Constrained model-predictive control that spends the least voltage the band allows
    /// (see --horizon, --blocks, --band, --settle); it approaches the hold-time bound.
    Mpc,
}

#[derive(Debug, clap::Args)]
struct SimulateArgs {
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
    /// Output scaling α: e = r − α·y.
    #[arg(long, default_value_t = ipmc::plant::PAPER_ALPHA)]
    alpha: f64,
    /// Drive limit in volts (symmetric).
    #[arg(long, default_value_t = ipmc::plant::PAPER_LIMIT_V, conflicts_with = "no_limit")]
    limit: f64,
    /// No drive limit (the paper's runs "without applied voltage saturation").
    #[arg(long)]
    no_limit: bool,
    /// Plant model (ignored when --num/--den are given).
    #[arg(long, value_enum, default_value = "paper")]
    plant: ModelKind,
    /// Plant numerator, descending powers of z, comma-separated.
    #[arg(long, requires = "den", allow_hyphen_values = true)]
    num: Option<String>,
    /// Plant denominator, descending powers of z, comma-separated.
    #[arg(long, requires = "num", allow_hyphen_values = true)]
    den: Option<String>,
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

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ModelKind {
    /// The paper's reduced model, eq. (2) (output in metres).
    Paper,
    /// The grey-box relaxing strip K/(τ1 s+1)·(τr s+1−β)/(τr s+1), ZOH-discretised.
    Relaxing,
}

#[derive(Debug, clap::Args)]
struct PlantArgs {
    /// Which model to simulate.
    #[arg(long, value_enum, default_value = "paper")]
    model: ModelKind,
    /// Drive signal, e.g. `step:1`, `square:0.1:1` (Hz, V), `sine:1:0.5`, `prbs:7:1:0.05`;
    /// several joined with `+` are summed.
    #[arg(long)]
    input: String,
    /// Simulated time in seconds.
    #[arg(long)]
    duration: f64,
    /// Sample period in seconds (the paper does not state one: 1 ms is our assumption).
    #[arg(long, default_value_t = model::DEFAULT_TS_S)]
    ts: f64,
    /// Clamp the drive to ±LIMIT volts before the plant (off by default in open loop).
    #[arg(long)]
    limit: Option<f64>,
    /// Relaxing model: fast gain K, output units per volt.
    #[arg(long, default_value_t = model::DEFAULT_GAIN_PER_V)]
    gain: f64,
    /// Relaxing model: fast time constant τ1 in seconds.
    #[arg(long, default_value_t = model::DEFAULT_TAU1_S)]
    tau1: f64,
    /// Relaxing model: relaxed fraction β in [0, 1].
    #[arg(long, default_value_t = model::DEFAULT_BETA)]
    beta: f64,
    /// Relaxing model: relaxation time constant τr in seconds.
    #[arg(long, default_value_t = model::DEFAULT_TAU_R_S)]
    tau_r: f64,
    /// Relaxing model: add a bending resonance at this frequency in Hz.
    #[arg(long)]
    resonance_hz: Option<f64>,
    /// Relaxing model: damping ratio of the resonance.
    #[arg(long, default_value_t = 0.15)]
    damping: f64,
    /// Record the output as a camera does instead, at this frame rate: one row per frame kept
    /// (uneven `t_s` when frames are lost), the drive (on the --ts grid) read at each frame and
    /// held to the next, the model integrated exactly between them (relaxing model only).
    #[arg(long)]
    camera_fps: Option<f64>,
    /// With --camera-fps: the probability that a frame is lost, in [0, 1).
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// With --camera-fps: reading noise (output units, standard deviation).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// With --camera-fps: round the readings to this pixel (output units).
    #[arg(long)]
    quantum: Option<f64>,
    /// With --camera-fps: a constant reading offset (output units).
    #[arg(long, default_value_t = 0.0)]
    offset: f64,
    /// With --camera-fps: a linear reading drift (output units per second).
    #[arg(long, default_value_t = 0.0)]
    drift: f64,
    /// With --camera-fps: the seed of the lost frames and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output CSV path (`-` for stdout).
    #[arg(long)]
    out: PathBuf,
    /// Print one JSON summary object on stdout.
    #[arg(long)]
    json: bool,
}

/// A one-line error for the user.
#[derive(Debug)]
pub(crate) struct CliError(pub(crate) String);

impl From<plant::Error> for CliError {
    fn from(e: plant::Error) -> Self {
        CliError(e.to_string())
    }
}

impl From<control::Error> for CliError {
    fn from(e: control::Error) -> Self {
        CliError(e.to_string())
    }
}

impl From<ident::Error> for CliError {
    fn from(e: ident::Error) -> Self {
        CliError(e.to_string())
    }
}

/// The temporary files of outputs being written: removed if the run is interrupted.
static PENDING: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    PENDING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Registers a temporary file for removal on Ctrl-C (`remove`: unregisters it).
pub(crate) fn pending_temporary(path: &Path, remove: bool) {
    let mut p = pending();
    if remove {
        p.retain(|q| q != path);
    } else {
        p.push(path.to_path_buf());
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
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
        for tmp in pending().drain(..) {
            let _ = std::fs::remove_file(tmp);
        }
        eprintln!("ipmc: interrupted; no output was replaced");
        std::process::exit(130);
    });
    let result = match cli.command {
        Command::Plant(args) => run_plant(&args),
        Command::Identify(args) => identify::run(&args),
        Command::Design(args) => design::run(&args),
        Command::Simulate(args) => run_simulate(&args),
        Command::Tune(args) => run_tune(&args),
        Command::Track(args) => vision::run_track(&args),
        Command::Render(args) => vision::run_render(&args),
        Command::Calibrate(args) => vision::run_calibrate(&args),
        Command::Reproduce(args) => run_reproduce(&args),
        Command::HoldBound(args) => hold::run_hold_bound(&args),
        Command::HoldMap(args) => hold::run_hold_map(&args),
        Command::Run(args) => rig::run_run(&args),
        Command::Rig(args) => rig::run_rig(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError(msg)) => {
            eprintln!("ipmc: {msg}");
            ExitCode::FAILURE
        }
    }
}

/// A row of `ipmc plant --out`: `t_s,u_v,y`.
#[derive(Debug, serde::Serialize)]
struct PlantRow {
    t_s: CsvNum,
    u_v: CsvNum,
    y: CsvNum,
}

impl CsvRow for PlantRow {
    const HEADER: &'static [&'static str] = &["t_s", "u_v", "y"];
}

/// A row of `ipmc simulate --out`: `t_s,r,y,e,u`.
#[derive(Debug, serde::Serialize)]
struct LoopRow {
    t_s: CsvNum,
    r: CsvNum,
    y: CsvNum,
    e: CsvNum,
    u: CsvNum,
}

impl CsvRow for LoopRow {
    const HEADER: &'static [&'static str] = &["t_s", "r", "y", "e", "u"];
}

fn run_plant(args: &PlantArgs) -> Result<(), CliError> {
    if args.camera_fps.is_some() {
        return run_plant_camera(args);
    }
    for (on, flag) in [
        (args.drop != 0.0, "--drop"),
        (args.noise != 0.0, "--noise"),
        (args.quantum.is_some(), "--quantum"),
        (args.offset != 0.0, "--offset"),
        (args.drift != 0.0, "--drift"),
    ] {
        if on {
            return Err(CliError(format!(
                "{flag} is a camera option: add --camera-fps"
            )));
        }
    }
    let tf = match args.model {
        ModelKind::Paper => model::paper_model(args.ts)?,
        ModelKind::Relaxing => args.strip()?.discretize(args.ts)?,
    };
    refuse_json_with_stdout(args.json, Some(&args.out))?;
    check_out_path("--out", &args.out)?;
    let signal: Signal = args.input.parse()?;
    check_samples(args.duration, args.ts)?;
    let u = signal.sample(args.ts, args.duration)?;
    let sat = match args.limit {
        Some(l) => Limit::symmetric(l)?,
        None => Limit::none(),
    };
    let mut sim = tf.simulator();
    let (mut y_min, mut y_max, mut y_last) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
    let mut rows = Vec::with_capacity(u.len());
    for (n, &un) in u.iter().enumerate() {
        let uv = sat.apply(un);
        let y = sim.step(uv);
        if !(uv.is_finite() && y.is_finite()) {
            return Err(CliError(format!(
                "--input {}: at t = {} s the drive is {} V and the output {}: not finite \
                 (the input or the model overflows)",
                args.input,
                Num(n as f64 * args.ts),
                Num(uv),
                Num(y)
            )));
        }
        y_min = y_min.min(y);
        y_max = y_max.max(y);
        y_last = y;
        rows.push((uv, y));
    }
    let mut writer = CsvOut::create::<PlantRow>(&args.out)?;
    for (n, &(u_v, y)) in rows.iter().enumerate() {
        writer.row(&PlantRow {
            t_s: CsvNum(n as f64 * args.ts),
            u_v: CsvNum(u_v),
            y: CsvNum(y),
        })?;
    }
    writer.finish()?;
    eprintln!(
        "ipmc plant: {} samples at ts = {} s written to {}",
        u.len(),
        args.ts,
        args.out.display()
    );
    if args.json {
        let summary = serde_json::json!({
            "model": format!("{:?}", args.model).to_lowercase(),
            "samples": u.len(),
            "ts_s": args.ts,
            "num": tf.num(),
            "den": tf.den(),
            "y_min": finite_or_null(y_min),
            "y_max": finite_or_null(y_max),
            "y_final": finite_or_null(y_last),
            "out": args.out.display().to_string(),
        });
        println!("{summary}");
    }
    Ok(())
}

impl PlantArgs {
    /// The relaxing strip of `--gain --tau1 --beta --tau-r [--resonance-hz --damping]`.
    fn strip(&self) -> Result<IpmcModel, CliError> {
        let mut b = IpmcModel::builder()
            .gain(self.gain)
            .tau1_s(self.tau1)
            .beta(self.beta)
            .tau_r_s(self.tau_r);
        if let Some(f) = self.resonance_hz {
            b = b.resonance(f, self.damping);
        }
        Ok(b.build()?)
    }
}

/// `ipmc plant --camera-fps`: the relaxing strip as a camera records it.
fn run_plant_camera(args: &PlantArgs) -> Result<(), CliError> {
    let fps = args.camera_fps.unwrap_or(0.0);
    if !matches!(args.model, ModelKind::Relaxing) {
        return Err(CliError(
            "--camera-fps records the grey-box strip: add --model relaxing".into(),
        ));
    }
    let strip = args.strip()?;
    let mut camera = plant::sensors::CameraRecorder::builder(fps)
        .drop_probability(args.drop)
        .noise(args.noise)
        .offset(args.offset)
        .drift_per_s(args.drift)
        .seed(args.seed);
    if let Some(q) = args.quantum {
        camera = camera.quantum(q);
    }
    let camera = camera.build()?;
    refuse_json_with_stdout(args.json, Some(&args.out))?;
    check_out_path("--out", &args.out)?;
    let signal: Signal = args.input.parse()?;
    let t = camera.frame_times_s(args.duration)?;
    if t.len() < 2 {
        return Err(CliError(format!(
            "--duration {} s at --camera-fps {} keeps {} frame(s): too few to record",
            Num(args.duration),
            Num(fps),
            t.len()
        )));
    }
    let sat = match args.limit {
        Some(l) => Limit::symmetric(l)?,
        None => Limit::none(),
    };
    // The drive on the --ts grid, read at each frame (the last grid sample at or before it).
    check_samples(args.duration, args.ts)?;
    let fine = signal.sample(args.ts, args.duration)?;
    let u: Vec<f64> = t
        .iter()
        .map(|&tk| {
            let i = ((tk / args.ts) + 1e-9).floor() as usize;
            sat.apply(fine[i.min(fine.len() - 1)])
        })
        .collect();
    check_all_finite("--input", &u, "the drive is not finite")?;
    let clean = ident::greybox::simulate(&strip, &t, &u)?;
    let y = camera.read(&t, &clean);
    check_all_finite("the recording", &y, "the output overflows")?;
    let mut writer = CsvOut::create::<PlantRow>(&args.out)?;
    for ((&t_s, &u_v), &y) in t.iter().zip(&u).zip(&y) {
        writer.row(&PlantRow {
            t_s: CsvNum(t_s),
            u_v: CsvNum(u_v),
            y: CsvNum(y),
        })?;
    }
    writer.finish()?;
    let frames = (args.duration * fps).floor() as usize;
    eprintln!(
        "ipmc plant: {} of {} frames at {} fps written to {}",
        t.len(),
        frames,
        Num(fps),
        args.out.display()
    );
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "model": "relaxing",
                "camera_fps": fps,
                "frames": frames,
                "kept": t.len(),
                "out": args.out.display().to_string(),
            })
        );
    }
    Ok(())
}

pub(crate) fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

/// An output: standard output, or a file written beside its target and renamed over it by
/// [`Out::finish`] (dropped unfinished, on an error, it leaves the target as it was).
pub(crate) enum Out {
    Stdout(std::io::BufWriter<std::io::StdoutLock<'static>>),
    File(ipmc::vision::atomic::AtomicFile),
}

impl Write for Out {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Out::Stdout(w) => w.write(buf),
            Out::File(f) => f.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Out::Stdout(w) => w.flush(),
            Out::File(f) => f.flush(),
        }
    }
}

impl Out {
    /// Flushes standard output, or renames the finished file into place.
    pub(crate) fn finish(self) -> Result<(), CliError> {
        match self {
            Out::Stdout(mut w) => w
                .flush()
                .map_err(|e| CliError(format!("standard output: {e}"))),
            Out::File(f) => {
                let tmp = f.temporary_path().to_path_buf();
                let result = f.commit().map_err(CliError::from);
                pending().retain(|p| *p != tmp);
                result
            }
        }
    }
}

/// Writes `fig` as `stem.png` and `stem.svg`, each drawn beside its target and renamed into
/// place only when both are drawn (a failed or interrupted run leaves the old pair).
pub(crate) fn write_figure(fig: &ipmc_paper::figure::Figure, stem: &Path) -> Result<(), CliError> {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let tmp = |p: &Path, ext: &str| {
        let name = p
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        p.with_file_name(format!(".{name}.{}.tmp.{ext}", std::process::id()))
    };
    let (png_tmp, svg_tmp) = (tmp(&png, "png"), tmp(&svg, "svg"));
    pending_temporary(&png_tmp, false);
    pending_temporary(&svg_tmp, false);
    let drawn = fig
        .write_png(&png_tmp)
        .and_then(|()| fig.write_svg(&svg_tmp))
        .map_err(|e| CliError(e.to_string()))
        .and_then(|()| {
            std::fs::rename(&png_tmp, &png)
                .map_err(|e| CliError(format!("{}: {e}", png.display())))?;
            std::fs::rename(&svg_tmp, &svg).map_err(|e| CliError(format!("{}: {e}", svg.display())))
        });
    if drawn.is_err() {
        let _ = std::fs::remove_file(&png_tmp);
        let _ = std::fs::remove_file(&svg_tmp);
    }
    pending_temporary(&png_tmp, true);
    pending_temporary(&svg_tmp, true);
    drawn
}

/// Opens `path` (`-`: standard output) for writing; a file appears only on [`Out::finish`].
pub(crate) fn open_out(path: &Path) -> Result<Out, CliError> {
    if path == Path::new("-") {
        return Ok(Out::Stdout(std::io::BufWriter::new(
            std::io::stdout().lock(),
        )));
    }
    let file = ipmc::vision::atomic::AtomicFile::create(path)?;
    pending().push(file.temporary_path().to_path_buf());
    Ok(Out::File(file))
}

/// Checks, before any work, that `path` (`-` passes) can be written as a file: its directory
/// exists and it is not a directory itself.
pub(crate) fn check_out_path(flag: &str, path: &Path) -> Result<(), CliError> {
    if path == Path::new("-") {
        return Ok(());
    }
    if path.is_dir() {
        return Err(CliError(format!(
            "{flag} {}: is a directory, not a file",
            path.display()
        )));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(CliError(format!(
            "{flag} {}: directory {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    Ok(())
}

/// Whether `a` and `b` are the same existing file (the same device and inode; canonical paths
/// where inodes are not available).
pub(crate) fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let _ = (&ma, &mb);
        ma.dev() == mb.dev() && ma.ino() == mb.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (ma, mb);
        matches!(
            (std::fs::canonicalize(a), std::fs::canonicalize(b)),
            (Ok(x), Ok(y)) if x == y
        )
    }
}

/// Refuses an output `out` (given as `out_flag`) that is one of the `inputs` (flag, path),
/// so that a run never overwrites what it reads.
pub(crate) fn refuse_input_as_output(
    out_flag: &str,
    out: &Path,
    inputs: &[(&str, Option<&Path>)],
) -> Result<(), CliError> {
    if out == Path::new("-") {
        return Ok(());
    }
    for (flag, input) in inputs {
        if let Some(input) = input
            && same_file(out, input)
        {
            return Err(CliError(format!(
                "{out_flag} {} is the {flag} input: choose another output path",
                out.display()
            )));
        }
    }
    Ok(())
}

/// The most samples a run may have (2·10⁷: 5.5 h at 1 ms), so that a mistyped duration or
/// sample period is an error, not an exhausted memory.
pub(crate) const MAX_SAMPLES: f64 = 2e7;

/// Checks that `duration_s / ts_s` samples is at least one and at most [`MAX_SAMPLES`].
pub(crate) fn check_samples(duration_s: f64, ts_s: f64) -> Result<usize, CliError> {
    let n = plant::signals::sample_count(duration_s, ts_s)?;
    if n == 0 {
        return Err(CliError(format!(
            "--duration {} at --ts {} gives no samples: the duration must be at least one \
             sample period",
            Num(duration_s),
            Num(ts_s)
        )));
    }
    if n as f64 > MAX_SAMPLES {
        return Err(CliError(format!(
            "--duration {} at --ts {} is {} samples, over the limit of {}",
            Num(duration_s),
            Num(ts_s),
            Num(n as f64),
            Num(MAX_SAMPLES)
        )));
    }
    Ok(n)
}

/// `Err` naming `what` and `cause` unless every value is finite: nothing non-finite reaches
/// a CSV file.
pub(crate) fn check_all_finite(what: &str, values: &[f64], cause: &str) -> Result<(), CliError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CliError(format!(
            "{what}[{i}] = {} is not finite: {cause}",
            Num(values[i])
        ))),
    }
}

/// Refuses `--json` with `--out -`: both would write to standard output.
pub(crate) fn refuse_json_with_stdout(json: bool, out: Option<&Path>) -> Result<(), CliError> {
    if json && out == Some(Path::new("-")) {
        return Err(CliError(
            "--json and --out - both want stdout: write the CSV to a file".into(),
        ));
    }
    Ok(())
}

/// Parses `b0,b1,…`, naming the offending token.
pub(crate) fn parse_coefficients(flag: &str, text: &str) -> Result<Vec<f64>, CliError> {
    text.split(',')
        .map(|tok| {
            tok.trim()
                .parse::<f64>()
                .map_err(|_| CliError(format!("{flag}: cannot parse {:?} as a number", tok.trim())))
        })
        .collect()
}

/// Longest MPC prediction horizon (samples): its programs grow with it.
pub(crate) const MAX_MPC_HORIZON_SAMPLES: f64 = 20_000.0;

/// Most MPC input blocks.
pub(crate) const MAX_MPC_BLOCKS: usize = 500;

/// Checks the MPC's horizon (s at `ts`) and blocks against their limits.
pub(crate) fn check_mpc_size(horizon_s: f64, blocks: usize, ts: f64) -> Result<(), CliError> {
    if !(horizon_s.is_finite() && horizon_s > 0.0) {
        return Err(CliError(format!(
            "--horizon {}: expected a finite horizon > 0 s",
            Num(horizon_s)
        )));
    }
    let n = (horizon_s / ts).round();
    if n > MAX_MPC_HORIZON_SAMPLES {
        return Err(CliError(format!(
            "--horizon {} s at --ts {} is {} samples, over the MPC's limit of {} samples",
            Num(horizon_s),
            Num(ts),
            Num(n),
            Num(MAX_MPC_HORIZON_SAMPLES)
        )));
    }
    if blocks > MAX_MPC_BLOCKS {
        return Err(CliError(format!(
            "--blocks {blocks}: over the MPC's limit of {MAX_MPC_BLOCKS} blocks"
        )));
    }
    Ok(())
}

/// A progress bar on stderr for a loop of `len` steps (hidden when stderr is not a terminal).
pub(crate) fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "ipmc {what}: [{{bar:30}}] {{pos}}/{{len}} ({{elapsed}}, about {{eta}} left)"
    )) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// A controller that advances a progress bar every 256 samples.
struct WithProgress<'a> {
    inner: &'a mut dyn Controller,
    bar: indicatif::ProgressBar,
    n: u64,
}

impl Controller for WithProgress<'_> {
    fn update(&mut self, r: f64, y: f64) -> f64 {
        self.n += 1;
        if self.n.is_multiple_of(256) {
            self.bar.set_position(self.n);
        }
        self.inner.update(r, y)
    }

    fn reset(&mut self) {
        self.n = 0;
        self.inner.reset();
    }

    fn parameters(&self) -> &[f64] {
        self.inner.parameters()
    }
}

impl SimulateArgs {
    /// `--kp --ki --kd`.
    fn gains(&self) -> PidGains {
        PidGains {
            kp: self.kp,
            ki: self.ki,
            kd: self.kd,
        }
    }
}

fn run_simulate(args: &SimulateArgs) -> Result<(), CliError> {
    refuse_json_with_stdout(args.json, args.out.as_deref())?;
    if let Some(path) = &args.out {
        check_out_path("--out", path)?;
    }
    check_samples(args.duration, args.ts)?;
    let tf = match (&args.num, &args.den) {
        (Some(num), Some(den)) => plant::TransferFunction::new(
            parse_coefficients("--num", num)?,
            parse_coefficients("--den", den)?,
            args.ts,
        )?,
        _ => match args.plant {
            ModelKind::Paper => model::paper_model(args.ts)?,
            ModelKind::Relaxing => IpmcModel::default().discretize(args.ts)?,
        },
    };
    if !tf.is_strictly_proper() {
        return Err(CliError(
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
    let mut controller: Box<dyn Controller> = match args.controller {
        ControllerKind::Pid => {
            let g = args.gains();
            Box::new(
                Pid::builder(args.ts)
                    .gains(g.kp, g.ki, g.kd)
                    .alpha(args.alpha)
                    .limit(limit)
                    .build()?,
            )
        }
        ControllerKind::Mrac => {
            let MracGammas(gammas) = MracGammas::parse("--gammas", &args.gammas)?;
            Box::new(
                control::mrac::Mrac::builder(args.ts)
                    .gammas(gammas)
                    .alpha(args.alpha)
                    .limit(limit)
                    .build()?,
            )
        }
        ControllerKind::Mpc if args.no_limit => {
            // The MPC's programs are built on the limit (|u| ≤ L rows, its cost the peak
            // voltage under it): there is no MPC without one, and no bound is invented.
            return Err(CliError(
                "--no-limit with --controller mpc: the MPC needs a drive limit (its programs \
                 constrain |u| ≤ --limit); give --limit instead"
                    .into(),
            ));
        }
        ControllerKind::Mpc => {
            check_mpc_size(args.horizon, args.blocks, args.ts)?;
            hold::check_band(args.band)?;
            let reference: Signal = args.reference.parse()?;
            let r0 = reference
                .sample(args.ts, args.duration)?
                .last()
                .copied()
                .unwrap_or(0.0);
            Box::new(
                control::mpc::Mpc::builder(tf.clone())
                    .horizon_s(args.horizon)
                    .blocks(args.blocks)
                    // ±band % of the setpoint the reference ends at (a delayed step starts at 0).
                    .band(control_metrics::Band::mm(
                        control_metrics::Band::percent(args.band)?.half_width_mm(r0),
                    )?)
                    .settle_s(args.settle)
                    .limit(Limit::symmetric(args.limit)?)
                    .alpha(args.alpha)
                    .build()?,
            )
        }
    };
    let reference: Signal = args.reference.parse()?;
    let r = reference.sample(args.ts, args.duration)?;
    let config = closed_loop::LoopConfig::builder(args.ts)
        .limit(limit)
        .alpha(args.alpha)
        .build()?;
    let mut plant_sim = tf.simulator();
    let bar = progress_bar(r.len() as u64, "simulate");
    let mut with_progress = WithProgress {
        inner: controller.as_mut(),
        bar: bar.clone(),
        n: 0,
    };
    let trace = closed_loop::simulate(&mut plant_sim, &mut with_progress, &r, &config);
    bar.finish_and_clear();
    let trace = trace?;
    if let Some(path) = &args.out {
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
            r.len(),
            path.display()
        );
    }
    let hold = control_metrics::hold_time(
        &trace,
        control_metrics::Band::PAPER,
        control_metrics::DEFAULT_DWELL_S,
    );
    let summary = control_metrics::summarize(&trace);
    if args.json {
        let out = serde_json::json!({
            "hold_time_s": hold.hold_time_s,
            "saturation_time_s": hold.saturation_time_s,
            "settled_at_s": hold.settled_at_s,
            "held_to_end": hold.held_to_end,
            "mse": summary.mse,
            "iae": summary.iae,
            "peak_voltage_v": summary.peak_voltage_v,
        });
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

/// Most Taguchi refinement rounds.
const MAX_TUNE_ITERATIONS: usize = 1000;

fn run_tune(args: &TuneArgs) -> Result<(), CliError> {
    use control::taguchi::{Array, TaguchiSearch};
    use control::tune;
    let TuneMethod::Taguchi = args.method;
    let tf = match args.plant {
        ModelKind::Paper => model::paper_model(args.ts)?,
        ModelKind::Relaxing => IpmcModel::default().discretize(args.ts)?,
    };
    check_samples(args.duration, args.ts)?;
    if args.iterations > MAX_TUNE_ITERATIONS {
        return Err(CliError(format!(
            "--iterations {}: over the limit of {MAX_TUNE_ITERATIONS} rounds",
            args.iterations
        )));
    }
    let r = args
        .reference
        .parse::<Signal>()?
        .sample(args.ts, args.duration)?;
    let config = closed_loop::LoopConfig::new(args.ts)?;
    let array = match args.array {
        ArrayKind::L9 => Array::L9,
        ArrayKind::L18 => Array::L18,
        ArrayKind::L27 => Array::L27,
    };
    let search = TaguchiSearch::new()
        .with_array(array)
        .with_iterations(args.iterations);
    let cost = match args.cost {
        CostKind::Mse => tune::Cost::Mse,
        CostKind::Hold => tune::Cost::Hold,
    };
    eprintln!(
        "ipmc tune: {} rounds of {} runs of {} s",
        args.iterations,
        array.runs(),
        args.duration
    );
    let started = std::time::Instant::now();
    let (names, best, best_cost, result): (Vec<&str>, Vec<f64>, f64, _) = match args.controller {
        ControllerKind::Mpc => {
            return Err(CliError(
                "ipmc tune tunes the PID and the MRAC; the MPC needs no tuning (its cost is the \
                 voltage, its constraint the band): use `ipmc simulate --controller mpc`"
                    .into(),
            ));
        }
        ControllerKind::Pid => {
            let t = tune::tune_pid(
                &tf,
                &r,
                &config,
                &tune::default_pid_factors(),
                cost,
                &search,
            )?;
            let (names, values) = flags::named(&t.gains).into_iter().unzip();
            (names, values, t.cost, t.search)
        }
        ControllerKind::Mrac => {
            let t = tune::tune_mrac(
                &tf,
                &r,
                &config,
                &control::mrac::Mrac::builder(args.ts),
                &tune::default_mrac_factors(),
                cost,
                &search,
            )?;
            let (names, values) = MracGammas(t.gammas).named().into_iter().unzip();
            (names, values, t.cost, t.search)
        }
    };
    let seconds = started.elapsed().as_secs_f64();
    if !result.best_sn.is_finite() {
        return Err(CliError(format!(
            "tune: none of the {} runs gave a usable {:?} cost (S/N {} dB: every run failed, \
             e.g. never held the band): no gains to choose; try more --iterations, a longer \
             --duration or another --reference",
            result.evaluations,
            args.cost,
            Num(result.best_sn)
        )));
    }
    let last = result.history.last();
    if args.json {
        let gains: serde_json::Map<String, serde_json::Value> = names
            .iter()
            .zip(&best)
            .map(|(n, v)| (n.to_string(), serde_json::json!(v)))
            .collect();
        let sn_table: Vec<serde_json::Value> = last
            .map(|rec| {
                rec.effects
                    .iter()
                    .zip(&names)
                    .map(|(e, n)| {
                        serde_json::json!({
                            "factor": n,
                            "mean_sn_db": e.finite_mean_sn,
                            "failed_runs": e.failed_runs,
                            "runs": e.runs,
                            "best_level": e.best_level,
                            "delta_db": shown_delta(e),
                            "rank": e.rank,
                        })
                    })
                    .collect()
            })
            .unwrap_or_default();
        let out = serde_json::json!({
            "gains": gains,
            "cost": best_cost,
            "sn_db": result.best_sn,
            "evaluations": result.evaluations,
            "iterations": result.iterations,
            "seconds": seconds,
            "sn_table": sn_table,
        });
        println!("{out}");
        return Ok(());
    }
    for (n, v) in names.iter().zip(&best) {
        println!("{n} = {v:.6e}");
    }
    println!(
        "cost ({:?}) = {best_cost:.6}, S/N {:.3} dB, {} runs in {:.0} ms",
        args.cost,
        result.best_sn,
        result.evaluations,
        seconds * 1e3
    );
    if let Some(rec) = last {
        println!("S/N table of the last round (mean S/N in dB per level):");
        println!(
            "  {:<8} {:>12} {:>12} {:>12} {:>8} {:>5}",
            "factor", "level 0", "level 1", "level 2", "delta", "rank"
        );
        let mut any_failed = false;
        for (e, n) in rec.effects.iter().zip(&names) {
            let cells: [String; 3] = std::array::from_fn(|level| {
                match (e.failed_runs[level], e.finite_mean_sn[level]) {
                    (0, Some(m)) => format!("{m:.4}"),
                    (0, None) => "+inf".to_string(),
                    (k, _) => {
                        any_failed = true;
                        format!("{k}/{} failed", e.runs[level])
                    }
                }
            });
            let delta = shown_delta(e).map_or_else(|| "—".to_string(), |d| format!("{d:.4}"));
            println!(
                "  {n:<8} {:>12} {:>12} {:>12} {delta:>8} {:>5}",
                cells[0], cells[1], cells[2], e.rank
            );
        }
        if any_failed {
            println!(
                "  (\"k/n failed\": k of the level's n runs gave no usable cost, S/N −∞; the \
                 level ranks below every level without failures)"
            );
        }
    }
    Ok(())
}

/// A factor's spread of S/N to show: `None` when a level holds a failed or a perfect run,
/// where the ranking's spread is a score, not a number of dB.
fn shown_delta(e: &control::taguchi::MainEffect) -> Option<f64> {
    let all_finite =
        e.failed_runs.iter().all(|&k| k == 0) && e.finite_mean_sn.iter().all(Option::is_some);
    (all_finite && e.delta.is_finite()).then_some(e.delta)
}

fn run_reproduce(args: &ReproduceArgs) -> Result<(), CliError> {
    use ipmc_paper::reproduce::{self, ReproduceOptions, STEPS};
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(STEPS.len() as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "ipmc reproduce: [{bar:30}] {pos}/{len} {msg} ({elapsed})",
        )
        .map_err(|e| CliError(e.to_string()))?
        .progress_chars("=> "),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let options = ReproduceOptions::builder(args.out.clone())
        .quick(args.quick)
        .build()
        .map_err(|e| CliError(e.to_string()))?;
    let report = reproduce::run(&options, &mut |step, _of, name| {
        bar.set_position(step as u64 - 1);
        bar.set_message(name.to_string());
    })
    .map_err(|e| CliError(e.to_string()))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::csv_out::tests::{serde_header, to_text};

    #[test]
    fn csv_rows_match_their_headers_and_the_old_format() {
        let row = PlantRow {
            t_s: CsvNum(0.001),
            u_v: CsvNum(3.0),
            y: CsvNum(1.5e-9),
        };
        assert_eq!(serde_header(&row), PlantRow::HEADER);
        assert_eq!(to_text(&[row]), "t_s,u_v,y\n0.001,3,1.5e-9\n");
        let row = LoopRow {
            t_s: CsvNum(20.0),
            r: CsvNum(5.0),
            y: CsvNum(0.004999),
            e: CsvNum(0.001),
            u: CsvNum(-2.5),
        };
        assert_eq!(serde_header(&row), LoopRow::HEADER);
        assert_eq!(to_text(&[row]), "t_s,r,y,e,u\n20,5,0.004999,0.001,-2.5\n");
    }
}
