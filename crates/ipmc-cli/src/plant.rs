//! `ipmc plant`: an IPMC model in open loop, or as a camera records it.

use std::path::PathBuf;

use ipmc::ident;
use ipmc::plant::{DiscreteSystem, IpmcModel, Limit, Num, model, signals::Signal};

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow, check_all_finite};
use crate::files::{check_out_path, refuse_json_with_stdout};
use crate::flags::{ModelKind, check_samples};
use crate::json::finite_or_null;

#[derive(Debug, clap::Args)]
pub(crate) struct PlantArgs {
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
    /// Relaxing model: fast gain K, mm per volt.
    #[arg(long, default_value_t = model::DEFAULT_GAIN_MM_PER_V)]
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
    /// With --camera-fps: reading noise (mm, standard deviation).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// With --camera-fps: round the readings to this pixel (mm).
    #[arg(long)]
    quantum: Option<f64>,
    /// With --camera-fps: a constant reading offset (mm).
    #[arg(long, default_value_t = 0.0)]
    offset: f64,
    /// With --camera-fps: a linear reading drift (mm per second).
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

pub(crate) fn run(args: &PlantArgs) -> Result<(), CliError> {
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
            return Err(CliError::Message(format!(
                "{flag} is a camera option: add --camera-fps"
            )));
        }
    }
    let tf = match args.model {
        ModelKind::Paper => model::paper_model_mm(args.ts)?,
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
            return Err(CliError::Message(format!(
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
        return Err(CliError::Message(
            "--camera-fps records the grey-box strip: add --model relaxing".into(),
        ));
    }
    let strip = args.strip()?;
    let mut camera = ipmc::plant::sensors::CameraRecorder::builder(fps)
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
        return Err(CliError::Message(format!(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::csv_out::tests::{serde_header, to_text};
    use crate::simulate::LoopRow;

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
