//! `ipmc rig emulate` (a virtual rig) and `ipmc rig replay` (a clip as a live stream).

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use ipmc::plant::{Num, sensors::DriveCircuit};
use ipmc_rig::emulator::{Emulator, EmulatorOptions};

use super::{RIG_ACTIVE, log_records, parse_faults, stop_flag};
use crate::CliError;

#[derive(Debug, clap::Args)]
pub(crate) struct EmulateArgs {
    /// Make a symbolic link to the pseudo-terminal here (e.g. /tmp/ipmc-rig), for
    /// `ipmc run --drive serial:/tmp/ipmc-rig`.
    #[arg(long)]
    link: Option<PathBuf>,
    /// Where the camera's Y4M stream goes: `-` (stdout) or a path (a FIFO made with mkfifo,
    /// or a file).
    #[arg(long, default_value = "-")]
    video: PathBuf,
    /// Camera frames per second.
    #[arg(long, default_value_t = 60.0)]
    fps: f64,
    /// Inject a fault: KIND@SECONDS after the start, KIND one of unplug, short, stuck,
    /// camera-stall, garbage:BYTES, late-frames:MS, dac-stuck, dac-shutdown, adc-dead, hang,
    /// brown-out, reset. Repeatable.
    #[arg(long = "fault")]
    faults: Vec<String>,
    /// A board with a blank EEPROM: no calibration (it refuses to arm until calibrated or
    /// the host accepts the defaults).
    #[arg(long)]
    uncalibrated: bool,
    /// A dummy resistor of this many ohms on the output instead of the strip's circuit (for
    /// `ipmc rig calibrate` and `ipmc rig bringup`).
    #[arg(long)]
    dummy_ohm: Option<f64>,
    /// The strip's series resistance (Ω; default 20; IPMC strips are 3–50 Ω).
    #[arg(long)]
    strip_ohm: Option<f64>,
    /// Stop after this many seconds (default: run until stopped).
    #[arg(long)]
    duration: Option<f64>,
    /// Stop when the host, once connected, has sent nothing for this long (s); 0: never.
    #[arg(long, default_value_t = 2.0)]
    host_gone: f64,
    /// At the end, print one JSON object on stdout: what became of each fault (needs --video
    /// to be a path).
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub(crate) struct ReplayArgs {
    /// The clip (a .y4m file, at most 1 GiB of luma frames).
    clip: PathBuf,
    /// Frames per second of the stream written (the clip's own rate is ignored).
    #[arg(long)]
    fps: f64,
    /// Play the clip this many times.
    #[arg(long, default_value_t = 1)]
    loops: usize,
}

pub(crate) fn run_emulate(args: &EmulateArgs) -> Result<(), CliError> {
    if args.json && args.video == Path::new("-") {
        return Err(CliError::Message(
            "--json and --video - both want stdout: give --video a path".into(),
        ));
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(CliError::Message(format!(
            "--duration {d}: expected a finite value > 0 s"
        )));
    }
    if !(args.host_gone.is_finite() && args.host_gone >= 0.0) {
        return Err(CliError::Message(format!(
            "--host-gone {}: expected a finite value ≥ 0 s",
            args.host_gone
        )));
    }
    let mut config = EmulatorOptions::builder()
        .fps(args.fps)
        .faults(parse_faults(&args.faults)?)
        .link(args.link.clone());
    if args.uncalibrated {
        config = config.eeprom(None);
    }
    let mut circuit = DriveCircuit::default();
    if let Some(r) = args.strip_ohm {
        circuit.series_resistance_ohm = r;
    }
    if let Some(r) = args.dummy_ohm {
        // A resistor: a capacitance no run charges, no leakage.
        circuit = DriveCircuit {
            series_resistance_ohm: r,
            capacitance_f: 1000.0,
            leakage_resistance_ohm: f64::INFINITY,
        };
    }
    let config = config.circuit(circuit).build()?;
    RIG_ACTIVE.store(true, Ordering::SeqCst);
    let stop = stop_flag();
    let emulator = if args.video == Path::new("-") {
        Emulator::start(config, std::io::stdout())?
    } else {
        let path = args.video.clone();
        Emulator::start_with(config, move || {
            std::fs::OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(true)
                .open(path)
        })?
    };
    eprintln!(
        "emulator: drive on {}{}",
        emulator.link_path(),
        match &args.link {
            Some(l) => format!(" (link {})", l.display()),
            None => String::new(),
        }
    );
    let start = Instant::now();
    let host_gone = (args.host_gone > 0.0).then(|| Duration::from_secs_f64(args.host_gone));
    while !stop.load(Ordering::Relaxed)
        && !emulator.stopped()
        && args
            .duration
            .is_none_or(|d| start.elapsed().as_secs_f64() < d)
        && host_gone.is_none_or(|g| emulator.host_silent_for().is_none_or(|s| s <= g))
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    let camera_error = emulator.camera_error();
    let records = emulator.stop();
    log_records(&records);
    if let Some(why) = camera_error {
        return Err(CliError::Message(format!("emulator: {why}")));
    }
    if args.json {
        let out = serde_json::json!({
            "run_s": start.elapsed().as_secs_f64(),
            "faults": records,
        });
        println!("{out}");
    }
    Ok(())
}

pub(crate) fn run_replay(args: &ReplayArgs) -> Result<(), CliError> {
    let options = ipmc::vision::source::SourceOptions::builder()
        .decode_threads(1)
        .build()?;
    let mut clip = ipmc::vision::source::Y4mSource::open_with(&args.clip, &options)?;
    let out = std::io::BufWriter::with_capacity(1 << 20, std::io::stdout().lock());
    match ipmc_rig::camera::replay(&mut clip, args.fps, args.loops, out) {
        Ok((n, late)) => {
            eprintln!(
                "replay: {n} frames at {} fps, {late} more than a period late",
                Num(args.fps)
            );
            Ok(())
        }
        // The reader went away: the end of the replay, not a failure.
        Err(ipmc_rig::Error::Io { source, .. })
            if source.kind() == std::io::ErrorKind::BrokenPipe =>
        {
            Ok(())
        }
        Err(e) => Err(e.into()),
    }
}
