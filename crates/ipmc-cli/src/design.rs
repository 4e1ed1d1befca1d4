//! `ipmc design`: identification inputs for a band within the drive limit (a multisine with
//! its crest factor minimised, or a PRBS with its bit period and register chosen for the band).

use std::path::PathBuf;

use clap::ValueEnum;
use ipmc::ident::design::{self, MultisineOptions};
use ipmc::plant::{Limit, Num, PAPER_LIMIT_V, model};

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow};
use crate::files::{check_out_path, refuse_json_with_stdout};
use crate::flags::check_samples;

/// The most clipping iterations accepted.
const MAX_ITERATIONS: usize = 100_000;

#[derive(Debug, clap::Args)]
pub(crate) struct DesignArgs {
    /// What to design.
    #[arg(value_enum)]
    kind: DesignKind,
    /// The band to excite, `F_LO:F_HI` in Hz (0 < F_LO < F_HI ≤ Nyquist).
    #[arg(long)]
    band: String,
    /// Record length in seconds.
    #[arg(long)]
    duration: f64,
    /// Sample period in seconds (the paper does not state one: 1 ms is our assumption).
    #[arg(long, default_value_t = model::DEFAULT_TS_S)]
    ts: f64,
    /// The drive limit in volts (symmetric): the signal's peak, never exceeded; at most the
    /// paper's 3 V.
    #[arg(long, default_value_t = PAPER_LIMIT_V)]
    limit: f64,
    /// Multisine: its period in seconds (lines 1/period apart; default the whole record). For
    /// `ipmc identify --frf` use a --segment of two or more periods.
    #[arg(long)]
    period: Option<f64>,
    /// Multisine: crest-factor iterations (clip, restore the amplitude spectrum).
    #[arg(long, default_value_t = design::DEFAULT_CLIP_ITERATIONS)]
    iterations: usize,
    /// Output CSV `t_s,u` (`-` for stdout).
    #[arg(long)]
    out: PathBuf,
    /// Print one JSON object on stdout (the design's numbers).
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DesignKind {
    /// Equal lines on the period's FFT grid, Schroeder phases, then iterative clipping.
    Multisine,
    /// A maximum-length binary sequence of ±limit, bits ≤ 0.443/F_HI, period ≥ 1/F_LO.
    Prbs,
}

/// A row of `ipmc design --out`: `t_s,u`.
#[derive(Debug, serde::Serialize)]
struct DesignRow {
    t_s: CsvNum,
    u: CsvNum,
}

impl CsvRow for DesignRow {
    const HEADER: &'static [&'static str] = &["t_s", "u"];
}

fn parse_band(text: &str) -> Result<(f64, f64), CliError> {
    let parts: Vec<&str> = text.split(':').collect();
    let num = |s: &str| {
        s.trim().parse::<f64>().map_err(|_| {
            CliError::Message(format!(
                "--band {text:?}: {s:?} is not a number (expected F_LO:F_HI in Hz, e.g. 0.1:5)"
            ))
        })
    };
    match parts[..] {
        [lo, hi] => Ok((num(lo)?, num(hi)?)),
        _ => Err(CliError::Message(format!(
            "--band {text:?}: expected F_LO:F_HI in Hz, e.g. 0.1:5"
        ))),
    }
}

pub(crate) fn run(args: &DesignArgs) -> Result<(), CliError> {
    refuse_json_with_stdout(args.json, Some(&args.out))?;
    check_out_path("--out", &args.out)?;
    let band = parse_band(&args.band)?;
    if args.limit.is_nan() || args.limit > PAPER_LIMIT_V {
        return Err(CliError::Message(format!(
            "--limit {} V is above the strip's {} V drive limit (higher voltage destroys it)",
            Num(args.limit),
            Num(PAPER_LIMIT_V)
        )));
    }
    let limit = Limit::symmetric(args.limit)?;
    let n = check_samples(args.duration, args.ts)?;
    let (u, summary) = match args.kind {
        DesignKind::Multisine => {
            if args.iterations > MAX_ITERATIONS {
                return Err(CliError::Message(format!(
                    "--iterations {} is over the limit of {MAX_ITERATIONS}",
                    args.iterations
                )));
            }
            let period_samples = match args.period {
                None => None,
                Some(p) => {
                    let samples = ipmc::plant::signals::sample_count(p, args.ts)?;
                    if samples > n {
                        return Err(CliError::Message(format!(
                            "--period {} s is longer than --duration {} s",
                            Num(p),
                            Num(args.duration)
                        )));
                    }
                    Some(samples)
                }
            };
            let o = MultisineOptions::builder()
                .period_samples(period_samples)
                .iterations(args.iterations)
                .limit(limit)
                .build()?;
            let m = design::multisine(band, args.duration, args.ts, &o)?;
            eprintln!(
                "ipmc design: multisine, {} lines {}–{} Hz ({} Hz apart), crest factor {:.4} (Schroeder's phases: {:.4}), peak {} V, line amplitude {:.4} V",
                m.frequency_hz.len(),
                Num(m.frequency_hz[0]),
                Num(m.frequency_hz[m.frequency_hz.len() - 1]),
                Num(1.0 / (m.period_samples as f64 * args.ts)),
                m.crest_factor,
                m.schroeder_crest_factor,
                Num(args.limit),
                m.line_amplitude_v
            );
            let summary = serde_json::json!({
                "kind": "multisine",
                "samples": m.u.len(),
                "ts_s": args.ts,
                "period_s": m.period_samples as f64 * args.ts,
                "lines": m.frequency_hz.len(),
                "f_lo_hz": m.frequency_hz[0],
                "f_hi_hz": m.frequency_hz[m.frequency_hz.len() - 1],
                "line_amplitude_v": m.line_amplitude_v,
                "crest_factor": m.crest_factor,
                "schroeder_crest_factor": m.schroeder_crest_factor,
                "peak_v": m.u.iter().fold(0.0_f64, |a, v| a.max(v.abs())),
                "limit_v": args.limit,
            });
            (m.u, summary)
        }
        DesignKind::Prbs => {
            let d = design::prbs_for_band(band, args.ts, &limit)?;
            let u = d.signal.sample(args.ts, args.duration)?;
            if args.duration < d.period_s {
                eprintln!(
                    "ipmc design: warning: --duration {} s is shorter than one PRBS period ({} s): its lines are not all there",
                    Num(args.duration),
                    Num(d.period_s)
                );
            }
            eprintln!(
                "ipmc design: PRBS, {} bits, bit period {} s ({} samples), period {} s, flat to 3 dB up to {} Hz, crest factor 1, ±{} V",
                d.bits,
                Num(d.bit_period_s),
                d.samples_per_bit,
                Num(d.period_s),
                Num(d.half_power_hz),
                Num(args.limit)
            );
            let summary = serde_json::json!({
                "kind": "prbs",
                "samples": u.len(),
                "ts_s": args.ts,
                "bits": d.bits,
                "bit_period_s": d.bit_period_s,
                "samples_per_bit": d.samples_per_bit,
                "period_s": d.period_s,
                "half_power_hz": d.half_power_hz,
                "crest_factor": 1.0,
                "peak_v": args.limit,
                "limit_v": args.limit,
            });
            (u, summary)
        }
    };
    let mut w = CsvOut::create::<DesignRow>(&args.out)?;
    for (k, &v) in u.iter().enumerate() {
        w.row(&DesignRow {
            t_s: CsvNum(k as f64 * args.ts),
            u: CsvNum(v),
        })?;
    }
    w.finish()?;
    if args.json {
        println!("{summary}");
    }
    Ok(())
}
