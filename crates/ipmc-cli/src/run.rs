//! `ipmc run`: the experiment on a rig, in real time, stopped safely at 0 V on any fault.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::ValueEnum;
use ipmc::control::{Controller, metrics::Band, pid::PidGains};
use ipmc::plant::{IpmcModel, Limit, Num, sensors::DriveCircuit, signals::Signal};
use ipmc_rig::camera::LiveCamera;
use ipmc_rig::drive::{Drive, SafeDrive, SerialDrive, StripRating};
use ipmc_rig::emulator::{Emulator, EmulatorOptions, FaultRecord};
use ipmc_rig::experiment::{
    self, Feedback, Progress, Recorder, Row, RunOptions, StopReason, Summary, Task,
};
use ipmc_rig::faults::FaultOptions;

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow};
use crate::files::check_out_path;
use crate::flags::{self, ControllerFlags, MpcFlags, MracGammas};
use crate::rig::{DEFAULT_BAUD, RIG_ACTIVE, log_records, parse_faults, parse_serial, stop_flag};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum FeedbackKind {
    /// The tracked tip, once per camera frame.
    Camera,
    /// The laser's analog input, once per telemetry sample (1 kHz).
    Laser,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum RunController {
    /// The paper's discrete PID.
    Pid,
    /// The MRAC (see --gammas).
    Mrac,
    /// The constrained MPC on the strip model (see --horizon, --blocks).
    Mpc,
}

#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// The drive: `serial:PATH[@BAUD]` (a board, or an emulator's link), or `emulate` (a
    /// virtual rig in this process, on a pseudo-terminal).
    #[arg(long)]
    drive: String,
    /// The camera's Y4M stream: `-` (stdin), a FIFO or file path, or `emulate` (the
    /// in-process rig's camera; the default with --drive emulate).
    #[arg(long)]
    camera: Option<String>,
    /// What closes the loop.
    #[arg(long, value_enum, default_value = "camera")]
    feedback: FeedbackKind,
    /// The controller.
    #[arg(long, value_enum, default_value = "pid")]
    controller: RunController,
    /// PID proportional gain (V per mm). Default: the gains `ipmc reproduce` tunes for the
    /// paper's strip (`pid::CAMERA_GAINS`, `pid::LASER_GAINS`) — 0.013 with camera feedback
    /// (60 fps), 0.010 with the laser (1 kHz).
    #[arg(long)]
    kp: Option<f64>,
    /// PID integral gain (V per mm·s). Default 3.53 (camera), 3.16 (laser).
    #[arg(long)]
    ki: Option<f64>,
    /// PID derivative gain (V per mm/s). Default 0.0008 (camera), 0 (laser).
    #[arg(long)]
    kd: Option<f64>,
    /// MRAC adaptation gains γ1,γ2,γ3,γ4.
    #[arg(long, default_value = "1e-5,1e-5,1e-5,1e-5")]
    gammas: String,
    /// MPC prediction horizon (s).
    #[arg(long, default_value_t = 4.0)]
    horizon: f64,
    /// MPC input blocks over the horizon.
    #[arg(long, default_value_t = 20)]
    blocks: usize,
    /// The reference (mm), e.g. `step:5`, `square:0.1:5`.
    #[arg(long, default_value = "step:5")]
    reference: String,
    /// The run's length (s), after route learning and rest.
    #[arg(long)]
    duration: f64,
    /// Open loop: drive --input and record the response for `ipmc identify` (--out).
    #[arg(long, requires = "input")]
    open_loop: bool,
    /// The open-loop input (V), e.g. `square:0.1:1`.
    #[arg(long)]
    input: Option<String>,
    /// Drive limit (V, symmetric). Above 3 V only with --strip-rating.
    #[arg(long, default_value_t = 3.0)]
    limit: f64,
    /// The strip's own voltage rating (V), which allows --limit above 3 V (never above it).
    #[arg(long)]
    strip_rating: Option<f64>,
    /// The camera's scale (mm per px). Default: the emulator's scene.
    #[arg(long)]
    mm_per_px: Option<f64>,
    /// Route learning (the paper's 0.5 Hz, 1.5 V sinusoid) before the run (s).
    #[arg(long, default_value_t = 2.0)]
    learn: f64,
    /// Rest at 0 V before the run (s).
    #[arg(long, default_value_t = 1.0)]
    rest: f64,
    /// Stop when no frame came for this long (ms). Default: four frame periods, ≥ 50 ms.
    #[arg(long)]
    stall_ms: Option<f64>,
    /// Stop when the tip was lost for this long (ms).
    #[arg(long, default_value_t = 250.0)]
    lost_ms: f64,
    /// Laser feedback: spin this long before each 1 ms release instead of sleeping (µs); 1000
    /// spins all the time (a core busy, the least jitter).
    #[arg(long, default_value_t = 500.0)]
    spin_us: f64,
    /// The drive's current-sense step (mA): no open circuit is called where a healthy strip
    /// would read below three steps. Default: the drive's calibration (1 mA per count on the
    /// reference drive v2).
    #[arg(long)]
    current_resolution_ma: Option<f64>,
    /// Arm a drive that has no calibration on its design's values (otherwise refused: run
    /// `ipmc rig calibrate` first).
    #[arg(long)]
    accept_default_calibration: bool,
    /// The strip's series resistance (Ω) for the host's drive circuit model (open circuit
    /// and short detection); default 20. IPMC strips are 3–50 Ω.
    #[arg(long)]
    strip_ohm: Option<f64>,
    /// Do not stop on a "stuck strip" (the strip model moving while the tip does not): for
    /// footage that is not of this strip (a replayed recording) or a strip far from the model.
    #[arg(long)]
    no_stuck_check: bool,
    /// The log: one CSV row per frame (camera) or telemetry sample (laser).
    #[arg(long)]
    log: Option<PathBuf>,
    /// Open loop: the recording `t_s,u,y` (y: the tip in mm) for `ipmc identify`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// With --drive emulate: inject a fault, KIND@SECONDS after the emulator starts.
    #[arg(long = "fault")]
    faults: Vec<String>,
    /// With --drive emulate: the camera's frame rate.
    #[arg(long, default_value_t = 60.0)]
    fps: f64,
    /// Print one JSON object on stdout: the summary.
    #[arg(long)]
    json: bool,
}

/// A row of `ipmc run --log`.
#[derive(Debug, serde::Serialize)]
pub(crate) struct LogRow {
    t_s: CsvNum,
    frame: Option<usize>,
    capture_to_command_ms: CsvNum,
    tip_mm: CsvNum,
    r: CsvNum,
    e: CsvNum,
    u_cmd: CsvNum,
    u_applied: CsvNum,
    current_ma: CsvNum,
    status: &'static str,
    fault: &'static str,
}

impl CsvRow for LogRow {
    const HEADER: &'static [&'static str] = &[
        "t_s",
        "frame",
        "capture_to_command_ms",
        "tip_mm",
        "r",
        "e",
        "u_cmd",
        "u_applied",
        "current_ma",
        "status",
        "fault",
    ];
}

/// A row of `ipmc run --open-loop --out`: what `ipmc identify` reads.
#[derive(Debug, serde::Serialize)]
pub(crate) struct RecordingRow {
    t_s: CsvNum,
    u: CsvNum,
    /// The tip (mm).
    y: CsvNum,
}

impl CsvRow for RecordingRow {
    const HEADER: &'static [&'static str] = &["t_s", "u", "y"];
}

/// The log, the recording and the progress line.
pub(crate) struct CliRecorder {
    log: Option<CsvOut>,
    recording: Option<CsvOut>,
    /// Open loop: the nominal sample period of the recording's time column.
    period_s: f64,
    first_frame: Option<usize>,
    samples: u64,
    live: bool,
    last_line: Instant,
    failed: Option<String>,
}

impl CliRecorder {
    /// The log and the recording the flags name (created now), `period_s` the recording's
    /// sample period.
    fn new(args: &RunArgs, period_s: f64) -> Result<Self, CliError> {
        Ok(Self {
            log: args
                .log
                .as_deref()
                .map(CsvOut::create::<LogRow>)
                .transpose()?,
            recording: args
                .out
                .as_deref()
                .map(CsvOut::create::<RecordingRow>)
                .transpose()?,
            period_s,
            first_frame: None,
            samples: 0,
            live: std::io::stderr().is_terminal(),
            last_line: Instant::now(),
            failed: None,
        })
    }
}

impl Recorder for CliRecorder {
    fn row(&mut self, row: &Row) -> ipmc_rig::Result<()> {
        if let Some(log) = &mut self.log {
            let r = LogRow {
                t_s: CsvNum(row.t_s),
                frame: row.frame,
                capture_to_command_ms: CsvNum(row.capture_to_command_ms),
                tip_mm: CsvNum(row.tip_mm),
                r: CsvNum(row.r_mm),
                e: CsvNum(row.e_mm),
                u_cmd: CsvNum(row.u_cmd_v),
                u_applied: CsvNum(row.u_applied_v),
                current_ma: CsvNum(row.current_ma),
                status: row.status,
                fault: row.fault.map_or("", |f| f.as_str()),
            };
            if let Err(e) = log.row_or_cause(&r) {
                self.failed = Some(e.clone());
                return Err(ipmc_rig::Error::Camera {
                    what: format!("the log: {e}"),
                });
            }
        }
        if let (Some(rec), None) = (&mut self.recording, row.fault) {
            // Uniform time stamps from the frame index (the identification needs them);
            // a frame the camera dropped leaves a gap that `ipmc identify` reports.
            let k = match (row.frame, self.first_frame) {
                (Some(f), None) => {
                    self.first_frame = Some(f);
                    0
                }
                (Some(f), Some(f0)) => f - f0,
                (None, _) => self.samples as usize,
            };
            self.samples += 1;
            let r = RecordingRow {
                t_s: CsvNum(k as f64 * self.period_s),
                u: CsvNum(row.u_cmd_v),
                y: CsvNum(row.tip_mm),
            };
            if let Err(e) = rec.row_or_cause(&r) {
                self.failed = Some(e.clone());
                return Err(ipmc_rig::Error::Camera {
                    what: format!("the recording: {e}"),
                });
            }
        }
        Ok(())
    }

    fn progress(&mut self, p: &Progress) {
        let every = if self.live { 100 } else { 1000 };
        if self.last_line.elapsed() < Duration::from_millis(every) {
            return;
        }
        self.last_line = Instant::now();
        let line = match p.row {
            Some(r) => format!(
                "{} {:6.2} s  tip {:+7.3} mm  e {:+7.3} mm  u {:+6.3} V  {:6.2} mA  lost {}  p99 {:.2} ms",
                p.phase,
                p.t_s,
                r.tip_mm,
                r.e_mm,
                r.u_applied_v,
                r.current_ma,
                p.lost_frames,
                p.latency_p99_ms
            ),
            None => format!("{} {:6.2} s", p.phase, p.t_s),
        };
        if self.live {
            eprint!("\r\x1b[2K{line}");
        } else {
            eprintln!("{line}");
        }
    }
}

pub(crate) fn pid_defaults(feedback: FeedbackKind) -> (f64, f64, f64) {
    let g = match feedback {
        FeedbackKind::Camera => ipmc::control::pid::CAMERA_GAINS,
        FeedbackKind::Laser => ipmc::control::pid::LASER_GAINS,
    };
    (g.kp, g.ki, g.kd)
}

pub(crate) fn controller(
    args: &RunArgs,
    ts_s: f64,
    reference: &Signal,
) -> Result<Box<dyn Controller>, CliError> {
    let limit = Limit::symmetric(args.limit)?;
    let choice = match args.controller {
        RunController::Pid => {
            let (kp, ki, kd) = pid_defaults(args.feedback);
            ControllerFlags::Pid(PidGains {
                kp: args.kp.unwrap_or(kp),
                ki: args.ki.unwrap_or(ki),
                kd: args.kd.unwrap_or(kd),
            })
        }
        RunController::Mrac => ControllerFlags::Mrac(MracGammas::parse("--gammas", &args.gammas)?),
        RunController::Mpc => {
            let r_end = reference
                .sample(ts_s, args.duration)?
                .last()
                .copied()
                .unwrap_or(0.0);
            ControllerFlags::Mpc(MpcFlags {
                plant: IpmcModel::default().discretize(ts_s)?,
                horizon_s: Some(args.horizon),
                blocks: Some(args.blocks),
                band: Band::mm(Band::PAPER.half_width_mm(r_end))?,
                settle_s: None,
            })
        }
    };
    flags::controller(choice, ts_s, limit)
}

/// `ipmc run --json`: the summary as the rig serializes it, and the emulator's fault records.
#[derive(serde::Serialize)]
struct RunJson<'a> {
    #[serde(flatten)]
    summary: &'a Summary,
    emulator_faults: Option<&'a [FaultRecord]>,
}

/// The summary as JSON.
pub(crate) fn summary_json(s: &Summary, emulator: Option<&[FaultRecord]>) -> serde_json::Value {
    let json = RunJson {
        summary: s,
        emulator_faults: emulator,
    };
    serde_json::to_value(json).expect("a summary serializes")
}

pub(crate) fn run(args: &RunArgs) -> Result<(), CliError> {
    let plan = check_args(args)?;
    RIG_ACTIVE.store(true, Ordering::SeqCst);
    let mut rig = Rig::open(args)?;
    let (mut drive, cal_na_per_count, telemetry_hz) = connect(args, &rig, plan.rating)?;
    rig.drain_camera();
    let fps = rig
        .camera
        .as_ref()
        .and_then(LiveCamera::fps)
        .unwrap_or(args.fps);
    let ts_s = match plan.feedback {
        Feedback::Camera => 1.0 / fps,
        Feedback::Laser => 1.0 / f64::from(telemetry_hz),
    };
    let config = run_options(args, plan.feedback, cal_na_per_count)?;
    let mut recorder = CliRecorder::new(args, ts_s)?;
    let mut boxed;
    let task = if args.open_loop {
        Task::Open {
            input: plan.input.expect("clap requires --input with --open-loop"),
        }
    } else {
        boxed = controller(args, ts_s, &plan.reference)?;
        Task::Closed {
            controller: boxed.as_mut(),
            reference: plan.reference,
        }
    };
    eprintln!(
        "run: {}resting {} s, then {} s",
        if config.learn_s() > 0.0 {
            "learning the route, "
        } else {
            ""
        },
        Num(args.rest),
        Num(args.duration)
    );
    let summary = experiment::run(
        &mut drive,
        rig.camera.as_mut(),
        task,
        &config,
        &mut recorder,
    );
    if recorder.live {
        eprintln!();
    }
    let records = rig.stop();
    report(args, summary?, recorder, records.as_deref())
}

/// What the flags name, checked before anything is opened.
struct Plan {
    reference: Signal,
    input: Option<Signal>,
    feedback: Feedback,
    rating: Option<StripRating>,
}

/// The flags' checks that need no rig: the outputs, the duration, the signals, the limit.
fn check_args(args: &RunArgs) -> Result<Plan, CliError> {
    for (flag, p) in [("--log", &args.log), ("--out", &args.out)] {
        if let Some(p) = p {
            if p == Path::new("-") && args.json {
                return Err(CliError::Message(format!(
                    "--json and {flag} - both want stdout: write the CSV to a file"
                )));
            }
            check_out_path(flag, p)?;
        }
    }
    if args.out.is_some() && !args.open_loop {
        return Err(CliError::Message(
            "--out is the open-loop recording: add --open-loop --input".into(),
        ));
    }
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 14_400.0) {
        return Err(CliError::Message(format!(
            "--duration {}: expected a value in (0, 14400] s",
            args.duration
        )));
    }
    if args.drive != "emulate" && !args.faults.is_empty() {
        return Err(CliError::Message(
            "--fault needs --drive emulate (a real rig's faults are not injected)".into(),
        ));
    }
    let reference: Signal = args.reference.parse()?;
    let input: Option<Signal> = args.input.as_deref().map(str::parse).transpose()?;
    let feedback = match args.feedback {
        FeedbackKind::Camera => Feedback::Camera,
        FeedbackKind::Laser => Feedback::Laser,
    };
    let rating = args.strip_rating.map(StripRating::new).transpose()?;
    ipmc_rig::drive::check_limit(args.limit, rating)?;
    Ok(Plan {
        reference,
        input,
        feedback,
        rating,
    })
}

/// The rig: the in-process emulator (with its camera's stream until taken), the camera, and
/// the drive's port.
struct Rig {
    emulator: Option<(Emulator, Option<std::io::PipeReader>)>,
    camera: Option<LiveCamera>,
    port: String,
    baud: u32,
}

impl Rig {
    /// The in-process emulator's link and camera, or the named ones. The camera first: a
    /// stream that takes a while to start (ffmpeg, a FIFO's writer) does so before the drive
    /// is armed.
    fn open(args: &RunArgs) -> Result<Self, CliError> {
        let emulated = args.drive == "emulate";
        let mut emulator = None;
        let camera_spec = args.camera.clone().or_else(|| {
            (emulated && args.feedback == FeedbackKind::Camera).then(|| "emulate".to_owned())
        });
        let (port, baud) = if emulated {
            let config = EmulatorOptions::builder()
                .fps(args.fps)
                .camera(camera_spec.as_deref() == Some("emulate"))
                .faults(parse_faults(&args.faults)?)
                .build()?;
            let (e, video) = Emulator::spawn(config)?;
            let port = e.link_path().to_owned();
            emulator = Some((e, Some(video)));
            (port, DEFAULT_BAUD)
        } else {
            parse_serial(&args.drive)?
        };
        let camera = match camera_spec.as_deref() {
            Some("emulate") => {
                let video = emulator
                    .as_mut()
                    .and_then(|(_, v)| v.take())
                    .ok_or_else(|| {
                        CliError::Message("--camera emulate needs --drive emulate".into())
                    })?;
                Some(LiveCamera::from_reader(video, "emulator")?)
            }
            Some(path) => {
                eprintln!("run: waiting for the camera stream {path}");
                Some(LiveCamera::open_y4m(Path::new(path))?)
            }
            None => None,
        };
        Ok(Self {
            emulator,
            camera,
            port,
            baud,
        })
    }

    /// An unread in-process camera would block the emulator: drain it.
    fn drain_camera(&mut self) {
        if let Some(mut video) = self.emulator.as_mut().and_then(|(_, v)| v.take()) {
            std::thread::spawn(move || std::io::copy(&mut video, &mut std::io::sink()));
        }
    }

    /// Closes the camera, then stops the emulator: its fault records, logged.
    fn stop(self) -> Option<Vec<FaultRecord>> {
        // The camera's reader goes first, so that the emulator's camera is not left writing.
        drop(self.camera);
        let records = self.emulator.map(|(e, _)| e.stop());
        if let Some(r) = &records {
            log_records(r);
        }
        records
    }
}

/// The host's drive on the rig's port, announced; with the calibration's current step (nA
/// per count) and the telemetry rate (Hz).
fn connect(
    args: &RunArgs,
    rig: &Rig,
    rating: Option<StripRating>,
) -> Result<(SafeDrive<SerialDrive>, u32, u16), CliError> {
    eprintln!("run: connecting to the drive on {}", rig.port);
    let link = SerialDrive::open(&rig.port, rig.baud, Duration::from_secs(5))?;
    let info = link.info();
    let cal = link.calibration();
    eprintln!(
        "run: drive board {}, firmware {}.{}, rating {} mV, hard limit {} mV, watchdog {} ms, telemetry {} Hz, calibration {}, last reset {}",
        info.board_id,
        info.fw_major,
        info.fw_minor,
        info.rating_mv,
        info.hard_limit_mv,
        info.watchdog_ms,
        info.telemetry_hz,
        cal.state.name(),
        info.reset_cause.names()
    );
    let mut drive = SafeDrive::new(link, args.limit, rating)?;
    drive.accept_default_calibration(args.accept_default_calibration);
    Ok((drive, cal.values.current_na_per_count, info.telemetry_hz))
}

/// The run's settings from the flags, the current sense's step from the drive's calibration
/// (`na_per_count`).
fn run_options(
    args: &RunArgs,
    feedback: Feedback,
    na_per_count: u32,
) -> Result<RunOptions, CliError> {
    let mut circuit = DriveCircuit::default();
    if let Some(r) = args.strip_ohm {
        circuit.series_resistance_ohm = r;
    }
    let faults = FaultOptions::builder()
        .stuck_check(!args.no_stuck_check)
        // The current sense's step, from the drive's own calibration.
        .current_resolution_ma(
            args.current_resolution_ma
                .unwrap_or(f64::from(na_per_count) * 1e-6),
        )
        .build()?;
    let mut config = RunOptions::builder(args.duration, feedback)
        .learn_s(if feedback == Feedback::Camera {
            args.learn
        } else {
            0.0
        })
        .rest_s(args.rest)
        .stall_s(args.stall_ms.map(|ms| ms * 1e-3))
        .lost_s(args.lost_ms * 1e-3)
        .stop(Some(stop_flag()))
        .faults(faults)
        .circuit(circuit)
        .spin_s(args.spin_us * 1e-6);
    if let Some(s) = args.mm_per_px {
        config = config.mm_per_px(s);
    }
    Ok(config.build()?)
}

/// After the run: the log and the recording finished (kept on a fault too: they are its
/// evidence), the summary printed, and a fault as the command's error.
fn report(
    args: &RunArgs,
    summary: Summary,
    recorder: CliRecorder,
    records: Option<&[FaultRecord]>,
) -> Result<(), CliError> {
    let CliRecorder {
        log,
        recording,
        failed,
        ..
    } = recorder;
    if let Some(why) = failed {
        return Err(CliError::Message(why));
    }
    if let Some(log) = log {
        log.finish()?;
    }
    if let Some(rec) = recording {
        rec.finish()?;
    }
    if args.json {
        println!("{}", summary_json(&summary, records));
    } else {
        print_summary(&summary);
    }
    match &summary.stop {
        StopReason::Completed => Ok(()),
        StopReason::Fault(f) => Err(CliError::Message(format!(
            "stopped at {} s by {}: {} (0 V confirmed {})",
            Num((f.t_s * 1e3).round() / 1e3),
            f.kind.as_str(),
            f.detail,
            match summary.zero_after_ms {
                Some(ms) => format!("{} ms later", Num((ms * 10.0).round() / 10.0)),
                None => "— not within 100 ms".into(),
            }
        ))),
    }
}

pub(crate) fn print_summary(s: &Summary) {
    match &s.stop {
        StopReason::Completed => println!("completed {} s", Num((s.run_s * 100.0).round() / 100.0)),
        StopReason::Fault(f) => println!(
            "stopped by {} at {:.3} s: {}",
            f.kind.as_str(),
            f.t_s,
            f.detail
        ),
    }
    if let Some(h) = s.hold {
        println!(
            "hold: settled {}, {}",
            h.settled_at_s
                .map_or("never".into(), |t| format!("at {t:.2} s")),
            match (h.hold_time_s, h.held_to_end) {
                (Some(t), _) => format!("left the ±{:.3} mm band at {t:.2} s", s.band_mm),
                (None, true) => format!("held in ±{:.3} mm to the end", s.band_mm),
                (None, false) => "no hold".into(),
            }
        );
    }
    println!(
        "latency (arrival → command): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; deadline misses {} of {}",
        s.latency.p50_ms, s.latency.p99_ms, s.latency.max_ms, s.deadline_misses, s.updates
    );
    println!(
        "frames {}, lost {}, dropped {}; telemetry {} (gaps {}); peak {:.3} V",
        s.frames, s.lost_frames, s.dropped_frames, s.telemetry, s.telemetry_gaps, s.peak_applied_v
    );
}
