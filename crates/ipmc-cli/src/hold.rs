//! `ipmc hold-bound` and `ipmc hold-map`: how long any controller can hold a setpoint.

use std::path::PathBuf;

use ipmc::control::bound::{HoldProblem, hold_bound};
use ipmc::control::metrics::Band;
use ipmc::plant::signals::Signal;
use ipmc::plant::{Limit, TransferFunction};
use ipmc_paper::figure::{Figure, Panel, Series};

use ipmc::plant::Num;

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow};
use crate::files::{check_out_path, refuse_json_with_stdout};
use crate::flags::{self, ControllerFlags, MpcFlags, MracGammas, parse_pid_gains};
use crate::flags::{CoefficientFlags, ModelKind, parse_coefficients};
use crate::json::finite_or_null;
use ipmc::control::pid::PidGains;

/// A row of `ipmc hold-bound --out`: the optimal trajectory `t_s,u_v,y_mm` (`u_v` empty past
/// the last input).
#[derive(Debug, serde::Serialize)]
struct TrajectoryRow {
    t_s: CsvNum,
    u_v: Option<CsvNum>,
    y_mm: CsvNum,
}

impl CsvRow for TrajectoryRow {
    const HEADER: &'static [&'static str] = &["t_s", "u_v", "y_mm"];
}

/// One cell of the hold map: the bound for a setpoint and a band.
#[derive(Debug, Clone, Copy)]
struct MapCell {
    r_mm: f64,
    band_percent: f64,
    /// T* (s); `None` when the setpoint cannot be held at all.
    bound_s: Option<f64>,
    /// Held to the longest horizon searched (T* is then a lower bound).
    held_to_horizon: bool,
}

/// A row of `ipmc hold-map --out`: `r_mm,band_percent,bound_s,held_to_horizon,mpc_s,pid_s,mrac_s`
/// (a controller's column empty when it was not run).
#[derive(Debug, serde::Serialize)]
struct MapRow {
    r_mm: CsvNum,
    band_percent: CsvNum,
    bound_s: Option<CsvNum>,
    held_to_horizon: bool,
    mpc_s: Option<CsvNum>,
    pid_s: Option<CsvNum>,
    mrac_s: Option<CsvNum>,
}

impl CsvRow for MapRow {
    const HEADER: &'static [&'static str] = &[
        "r_mm",
        "band_percent",
        "bound_s",
        "held_to_horizon",
        "mpc_s",
        "pid_s",
        "mrac_s",
    ];
}

/// `Err` unless the band (% of the setpoint) is finite and in (0, 100].
pub(crate) fn check_band(band_percent: f64) -> Result<(), CliError> {
    if band_percent.is_finite() && band_percent > 0.0 && band_percent <= 100.0 {
        Ok(())
    } else {
        Err(CliError::Message(format!(
            "--band {}: expected a band in (0, 100] % of the setpoint",
            Num(band_percent)
        )))
    }
}

/// Most cells (setpoints × bands) of a hold map: each is a search over linear programs.
const MAX_MAP_CELLS: usize = 2000;

/// Longest horizon searched, in samples of the bound's program (the default 120 s down to
/// ts = 60 µs).
const MAX_HORIZON_SAMPLES: f64 = 2e6;

/// The plant flags shared by both subcommands.
#[derive(Debug, clap::Args)]
pub(crate) struct PlantChoice {
    /// Plant model (ignored when --num/--den are given): eq. (2), or the fully relaxing strip
    /// (K = 6 mm/V, τ1 = 0.114 s, β = 1, τr = 4.8 s).
    #[arg(long, value_enum, default_value = "relaxing")]
    plant: ModelKind,
    #[command(flatten)]
    coefficients: CoefficientFlags,
    /// Sample period (s) of the bound's linear program (the plant is ZOH-discretised at it).
    #[arg(long, default_value_t = 0.01)]
    ts: f64,
    /// Drive limit (V), symmetric.
    #[arg(long, default_value_t = 3.0)]
    limit: f64,
    /// Settling allowance (s): the output is free before it.
    #[arg(long, default_value_t = 0.5)]
    settle: f64,
    /// Longest hold searched (s).
    #[arg(long, default_value_t = 120.0)]
    horizon: f64,
}

impl PlantChoice {
    fn plant(&self) -> Result<TransferFunction, CliError> {
        let n = (self.horizon / self.ts).round();
        if self.ts.is_finite() && self.ts > 0.0 && n > MAX_HORIZON_SAMPLES {
            return Err(CliError::Message(format!(
                "--horizon {} s at --ts {} is {} samples, over the limit of {}",
                Num(self.horizon),
                Num(self.ts),
                Num(n),
                Num(MAX_HORIZON_SAMPLES)
            )));
        }
        flags::plant_tf(self.plant, self.coefficients.coefficients(), self.ts)
    }

    fn problem(
        &self,
        plant: TransferFunction,
        r_mm: f64,
        band_percent: f64,
    ) -> Result<HoldProblem, CliError> {
        check_band(band_percent)?;
        Ok(HoldProblem::builder(plant, r_mm)
            .band(Band::percent(band_percent)?)
            .settle_s(self.settle)
            .limit(Limit::symmetric(self.limit)?)
            .max_horizon_s(self.horizon)
            .build()?)
    }
}

#[derive(Debug, clap::Args)]
pub(crate) struct HoldBoundArgs {
    #[command(flatten)]
    plant: PlantChoice,
    /// The setpoint, a step: `step:5` (mm) or `const:5`.
    #[arg(long, default_value = "step:5")]
    reference: String,
    /// Band half-width in % of the setpoint.
    #[arg(long, default_value_t = 2.0)]
    band: f64,
    /// Write the optimal trajectory `t_s,u_v,y_mm` as CSV here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub(crate) struct HoldMapArgs {
    #[command(flatten)]
    plant: PlantChoice,
    /// Setpoints (mm): `from:to:step`, e.g. `1:8:0.5`.
    #[arg(long, default_value = "1:8:0.5")]
    setpoints: String,
    /// Bands in % of the setpoint, comma-separated.
    #[arg(long, default_value = "1,2,5")]
    bands: String,
    /// Write the table as CSV here (`-` for stdout): `r_mm,band_percent,bound_s`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Draw the map (PNG and SVG) to this path without extension.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Also simulate the MPC (horizon 4 s, 20 blocks) on every cell and report its hold.
    #[arg(long)]
    mpc: bool,
    /// Also simulate the paper's PID with these gains `kp,ki,kd` (at --ts) on every cell.
    #[arg(long, allow_hyphen_values = true)]
    pid: Option<String>,
    /// Also simulate the MRAC with these adaptation gains `γ1,γ2,γ3,γ4` (at --ts).
    #[arg(long)]
    mrac: Option<String>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// The constant value of a step/constant reference spec after `settle_s`.
fn setpoint(spec: &str, settle_s: f64) -> Result<f64, CliError> {
    let signal: Signal = spec.parse()?;
    let v = signal.sample(0.01, settle_s + 20.0)?;
    let start = ((settle_s / 0.01).ceil() as usize).min(v.len() - 1);
    let r = v[start];
    if v[start..]
        .iter()
        .any(|x| (x - r).abs() > 1e-12 * r.abs().max(1.0))
    {
        return Err(CliError::Message(format!(
            "--reference {spec}: the bound needs a constant setpoint after the settling allowance (use step:A)"
        )));
    }
    Ok(r)
}

pub(crate) fn run_hold_bound(args: &HoldBoundArgs) -> Result<(), CliError> {
    refuse_json_with_stdout(args.json, args.out.as_deref())?;
    if let Some(path) = &args.out {
        check_out_path("--out", path)?;
    }
    check_band(args.band)?;
    let plant = args.plant.plant()?;
    let r = setpoint(&args.reference, args.plant.settle)?;
    let problem = args.plant.problem(plant, r, args.band)?;
    let started = std::time::Instant::now();
    // One search of linear programs, long at fine sample periods: a spinner with the time
    // spent (on a terminal only).
    let spinner =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("ipmc hold-bound: {spinner} solving ({elapsed})")
    {
        spinner.set_style(style);
    }
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    let b = hold_bound(&problem);
    spinner.finish_and_clear();
    let b = b?;
    let elapsed = started.elapsed().as_secs_f64();
    let ts = problem.plant().ts_s();
    match b.bound_s {
        Some(t) if b.held_to_horizon => eprintln!(
            "ipmc hold-bound: r = {} mm ±{} % can be held at least {t:.2} s (the whole horizon searched) ({} LPs, {:.0} ms)",
            Num(r),
            Num(args.band),
            b.solves,
            1e3 * elapsed
        ),
        Some(t) => eprintln!(
            "ipmc hold-bound: r = {} mm ±{} % can be held at most until t = {t:.2} s under ±{} V ({} LPs, {:.0} ms)\n  certified: a witness of peak {:.4} V holds to {t:.2} s in simulation; holding one sample longer needs at least {:.4} V (dual certificate)",
            Num(r),
            Num(args.band),
            Num(args.plant.limit),
            b.solves,
            1e3 * elapsed,
            b.witness_peak_v,
            b.certificate
                .as_ref()
                .map_or(f64::NAN, |c| c.peak_lower_bound_v),
        ),
        None => eprintln!(
            "ipmc hold-bound: r = {} mm ±{} % cannot be held at all under ±{} V (not reachable by t = {} s; certified: it needs at least {:.4} V)",
            Num(r),
            Num(args.band),
            Num(args.plant.limit),
            Num(args.plant.settle),
            b.certificate
                .as_ref()
                .map_or(f64::NAN, |c| c.peak_lower_bound_v),
        ),
    }
    if let Some(path) = &args.out {
        crate::csv_out::check_all_finite(
            "y_mm",
            &b.y_mm,
            "the bound's program failed numerically",
        )?;
        crate::csv_out::check_all_finite("u_v", &b.u, "the bound's program failed numerically")?;
        let mut w = CsvOut::create::<TrajectoryRow>(path)?;
        for (i, &y) in b.y_mm.iter().enumerate() {
            w.row(&TrajectoryRow {
                t_s: CsvNum(i as f64 * ts),
                u_v: b.u.get(i).copied().map(CsvNum),
                y_mm: CsvNum(y),
            })?;
        }
        w.finish()?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "bound_s": b.bound_s.map(finite_or_null),
                "held_to_horizon": b.held_to_horizon,
                "samples": b.samples,
                "r_mm": r,
                "band_percent": args.band,
                "band_mm": problem.band_mm(),
                "settle_s": problem.settle_s(),
                "limit_v": problem.limit_v(),
                "ts_s": ts,
                "solves": b.solves,
                "solve_ms": 1e3 * elapsed,
                "u_peak_v": b.witness_peak_v,
                // Every decided horizon was checked: a witness simulated through the plant,
                // a dual certificate recomputed from it (an uncertifiable step is an error).
                "certified": true,
                "witness_peak_v": b.witness_peak_v,
                "witness_excursion_mm": b.witness_excursion_mm,
                "witness_tolerance_mm": b.witness_tolerance_mm,
                "certificate_samples": b.certificate.as_ref().map(|c| c.samples),
                "certificate_peak_lower_bound_v": b.certificate.as_ref().map(|c| finite_or_null(c.peak_lower_bound_v)),
            })
        );
    }
    Ok(())
}

fn parse_range(text: &str) -> Result<Vec<f64>, CliError> {
    let parts = parse_coefficients_sep("--setpoints", text, ':')?;
    let [from, to, step] = parts[..] else {
        return Err(CliError::Message(format!(
            "--setpoints {text}: expected from:to:step"
        )));
    };
    if !(from.is_finite() && to.is_finite() && step.is_finite()) {
        return Err(CliError::Message(format!(
            "--setpoints {text}: expected finite numbers"
        )));
    }
    if !(step > 0.0 && to >= from) {
        return Err(CliError::Message(format!(
            "--setpoints {text}: expected from ≤ to and a step > 0"
        )));
    }
    let n = ((to - from) / step + 1e-9).floor();
    if n + 1.0 > MAX_MAP_CELLS as f64 {
        return Err(CliError::Message(format!(
            "--setpoints {text}: {} setpoints, over the limit of {MAX_MAP_CELLS}",
            Num(n + 1.0)
        )));
    }
    let n = n as usize;
    Ok((0..=n).map(|i| from + step * i as f64).collect())
}

fn parse_coefficients_sep(flag: &str, text: &str, sep: char) -> Result<Vec<f64>, CliError> {
    parse_coefficients(flag, &text.replace(sep, ","))
}

pub(crate) fn run_hold_map(args: &HoldMapArgs) -> Result<(), CliError> {
    let grid = MapGrid::from_args(args)?;
    let started = std::time::Instant::now();
    let map = map_cells(args, &grid, started)?;
    let mut pending_table = match &args.out {
        Some(path) => Some(write_map_csv(path, &map)?),
        None => None,
    };
    if !args.json && args.out.is_none() {
        print_map_table(&grid, &map);
    }
    if let Some(stem) = &args.plot {
        draw_map(stem, args.plant.limit, &grid, &map, &mut pending_table)?;
    }
    if let Some(w) = pending_table {
        w.finish()?;
    }
    if args.json {
        let rows: Vec<serde_json::Value> = map
            .table
            .iter()
            .zip(&map.achieved)
            .map(|(c, a)| {
                serde_json::json!({"r_mm": c.r_mm, "band_percent": c.band_percent,
                    "bound_s": c.bound_s, "held_to_horizon": c.held_to_horizon,
                    "mpc_s": a[0], "pid_s": a[1], "mrac_s": a[2]})
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({"rows": rows, "seconds": started.elapsed().as_secs_f64()})
        );
    }
    Ok(())
}

/// The map's axes and controllers, every flag checked (and every output path) before the work.
struct MapGrid {
    plant: TransferFunction,
    setpoints: Vec<f64>,
    bands: Vec<f64>,
    pid: Option<PidGains>,
    mrac: Option<MracGammas>,
}

impl MapGrid {
    fn from_args(args: &HoldMapArgs) -> Result<Self, CliError> {
        refuse_json_with_stdout(args.json, args.out.as_deref())?;
        // Every output checked before the work, all written at its end.
        if let Some(path) = &args.out {
            check_out_path("--out", path)?;
        }
        if let Some(stem) = &args.plot {
            check_out_path("--plot", &stem.with_extension("png"))?;
        }
        let plant = args.plant.plant()?;
        let setpoints = parse_range(&args.setpoints)?;
        let bands = parse_coefficients("--bands", &args.bands)?;
        if bands.len() * setpoints.len() > MAX_MAP_CELLS {
            return Err(CliError::Message(format!(
                "--setpoints {} × --bands {}: {} cells, over the limit of {MAX_MAP_CELLS}",
                args.setpoints,
                args.bands,
                bands.len() * setpoints.len()
            )));
        }
        for &b in &bands {
            check_band(b)
                .map_err(|e| CliError::Message(e.to_string().replacen("--band", "--bands", 1)))?;
        }
        if args.mpc {
            // The MPC's own defaults (4 s, 20 blocks) at --ts.
            crate::flags::check_mpc_size(4.0, 20, args.plant.ts).map_err(|e| {
                CliError::Message(e.to_string().replacen(
                    "--horizon",
                    "--mpc: the MPC's horizon",
                    1,
                ))
            })?;
        }
        let pid = args
            .pid
            .as_ref()
            .map(|g| parse_pid_gains("--pid", g))
            .transpose()?;
        let mrac = args
            .mrac
            .as_ref()
            .map(|g| MracGammas::parse("--mrac", g))
            .transpose()?;
        Ok(Self {
            plant,
            setpoints,
            bands,
            pid,
            mrac,
        })
    }
}

/// The map, ordered by band, then setpoint: the bound per cell and the controllers' holds
/// (MPC, PID, MRAC; `None` for one not run).
struct HoldMap {
    table: Vec<MapCell>,
    achieved: Vec<[Option<f64>; 3]>,
}

/// Every cell of `grid`: the bound, and each controller's hold measured like the bound (in
/// the band from the settling allowance to the first exit).
fn map_cells(
    args: &HoldMapArgs,
    grid: &MapGrid,
    started: std::time::Instant,
) -> Result<HoldMap, CliError> {
    let plant = &grid.plant;
    let bar =
        crate::progress::progress_bar((grid.bands.len() * grid.setpoints.len()) as u64, "hold-map");
    let mut map = HoldMap {
        table: Vec::new(),
        achieved: Vec::new(),
    };
    let limit = Limit::symmetric(args.plant.limit)?;
    for &band in &grid.bands {
        for &r in &grid.setpoints {
            let b = hold_bound(&args.plant.problem(plant.clone(), r, band)?)?;
            let run_s = b.bound_s.unwrap_or(args.plant.settle) + 3.0;
            let delta = band / 100.0 * r.abs();
            let build = |choice| flags::controller(choice, args.plant.ts, limit).map(Some);
            let mpc = || -> Result<_, CliError> {
                build(ControllerFlags::Mpc(MpcFlags {
                    plant: plant.clone(),
                    horizon_s: None,
                    blocks: None,
                    band: Band::mm(delta)?,
                    settle_s: Some(args.plant.settle),
                }))
            };
            let mut controllers = [
                args.mpc.then(mpc).transpose()?.flatten(),
                grid.pid
                    .map(|g| build(ControllerFlags::Pid(g)))
                    .transpose()?
                    .flatten(),
                grid.mrac
                    .map(|g| build(ControllerFlags::Mrac(g)))
                    .transpose()?
                    .flatten(),
            ];
            let mut cells = [None; 3];
            for (cell, c) in cells.iter_mut().zip(controllers.iter_mut()) {
                if let Some(c) = c {
                    *cell = Some(controller_hold(
                        plant,
                        c.as_mut(),
                        r,
                        delta,
                        run_s,
                        &args.plant,
                    )?);
                }
            }
            map.achieved.push(cells);
            map.table.push(MapCell {
                r_mm: r,
                band_percent: band,
                bound_s: b.bound_s,
                held_to_horizon: b.held_to_horizon,
            });
            bar.inc(1);
        }
        bar.suspend(|| {
            eprintln!(
                "ipmc hold-map: ±{band} % done ({:.1} s)",
                started.elapsed().as_secs_f64()
            );
        });
    }
    bar.finish_and_clear();
    Ok(map)
}

/// The map's table at `path`, to be finished (renamed into place) with the plots.
fn write_map_csv(path: &std::path::Path, map: &HoldMap) -> Result<CsvOut, CliError> {
    let mut w = CsvOut::create::<MapRow>(path)?;
    for (c, a) in map.table.iter().zip(&map.achieved) {
        w.row(&MapRow {
            r_mm: CsvNum(c.r_mm),
            band_percent: CsvNum(c.band_percent),
            bound_s: c.bound_s.map(CsvNum),
            held_to_horizon: c.held_to_horizon,
            mpc_s: a[0].map(CsvNum),
            pid_s: a[1].map(CsvNum),
            mrac_s: a[2].map(CsvNum),
        })?;
    }
    Ok(w)
}

/// A human table on stderr: rows setpoints, columns bands.
fn print_map_table(grid: &MapGrid, map: &HoldMap) {
    let mut line = String::from("r (mm)");
    for b in &grid.bands {
        line.push_str(&format!("  ±{b} % (s)"));
    }
    eprintln!("{line}");
    // The table is ordered by band, then setpoint.
    for (si, &r) in grid.setpoints.iter().enumerate() {
        let mut line = format!("{r:>6.2}");
        for bi in 0..grid.bands.len() {
            let cell = map.table[bi * grid.setpoints.len() + si]
                .bound_s
                .map_or("—".to_string(), |t| format!("{t:.2}"));
            line.push_str(&format!("  {cell:>10}"));
        }
        eprintln!("{line}");
    }
}

/// The map drawn to `stem`.png and .svg, beside their targets first and renamed into place
/// with the table (`pending_table`, finished here) once all are drawn.
fn draw_map(
    stem: &std::path::Path,
    limit_v: f64,
    grid: &MapGrid,
    map: &HoldMap,
    pending_table: &mut Option<CsvOut>,
) -> Result<(), CliError> {
    let n = grid.setpoints.len();
    let mut panel = Panel::new("longest hold T* (s)");
    for (bi, &b) in grid.bands.iter().enumerate() {
        let rows = &map.table[bi * n..(bi + 1) * n];
        let (x, y): (Vec<f64>, Vec<f64>) = rows
            .iter()
            .filter_map(|c| c.bound_s.map(|t| (c.r_mm, t)))
            .unzip();
        panel = panel.series(Series::new(format!("T*, ±{b} %"), x, y));
        for (ci, name) in ["MPC", "PID", "MRAC"].iter().enumerate() {
            let (x, y): (Vec<f64>, Vec<f64>) = rows
                .iter()
                .zip(&map.achieved[bi * n..(bi + 1) * n])
                .filter_map(|(c, a)| a[ci].map(|t| (c.r_mm, t)))
                .unzip();
            if !x.is_empty() {
                panel = panel.series(Series::new(format!("{name}, ±{b} %"), x, y));
            }
        }
    }
    let fig = Figure::new(
        format!("Hold-time map: the longest any controller holds r under ±{limit_v} V"),
        "setpoint r (mm)",
    )
    .panel(panel);
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let tmp = |p: &std::path::Path, ext: &str| {
        let name = p
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        p.with_file_name(format!(".{name}.{}.tmp.{ext}", std::process::id()))
    };
    let (png_tmp, svg_tmp) = (tmp(&png, "png"), tmp(&svg, "svg"));
    crate::files::pending_temporary(&png_tmp, false);
    crate::files::pending_temporary(&svg_tmp, false);
    let drawn = fig
        .write_png(&png_tmp)
        .and_then(|()| fig.write_svg(&svg_tmp))
        .map_err(|e| CliError::Message(e.to_string()))
        .and_then(|()| match pending_table.take() {
            Some(w) => w.finish(),
            None => Ok(()),
        })
        .and_then(|()| {
            std::fs::rename(&png_tmp, &png)
                .and_then(|()| std::fs::rename(&svg_tmp, &svg))
                .map_err(|e| CliError::io(png.display().to_string(), e))
        });
    if drawn.is_err() {
        let _ = std::fs::remove_file(&png_tmp);
        let _ = std::fs::remove_file(&svg_tmp);
    }
    crate::files::pending_temporary(&png_tmp, true);
    crate::files::pending_temporary(&svg_tmp, true);
    drawn?;
    eprintln!(
        "ipmc hold-map: drew {} and {}",
        png.display(),
        svg.display()
    );
    Ok(())
}

/// A controller's hold on `plant` for setpoint `r` (mm), measured like the bound: the last
/// instant the output is in the band, counting from the settling allowance.
fn controller_hold(
    plant: &TransferFunction,
    controller: &mut dyn ipmc::control::Controller,
    r: f64,
    delta: f64,
    run_s: f64,
    choice: &PlantChoice,
) -> Result<f64, CliError> {
    use ipmc::control::closed_loop::{LoopOptions, simulate};
    let ts = plant.ts_s();
    let reference = vec![r; (run_s / ts).ceil() as usize];
    let config = LoopOptions::builder(ts)
        .limit(Limit::symmetric(choice.limit)?)
        .build()?;
    let trace = match simulate(&mut plant.simulator(), controller, &reference, &config) {
        Ok(t) => t,
        Err(ipmc::control::Error::Diverged { .. }) => return Ok(0.0),
        Err(e) => return Err(e.into()),
    };
    Ok(ipmc::control::metrics::held_in_band_s(
        &trace,
        Band::mm(delta)?,
        choice.settle,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::csv_out::tests::{serde_header, to_text};
    use proptest::prelude::*;

    #[test]
    fn csv_rows_match_their_headers_and_the_old_format() {
        let row = MapRow {
            r_mm: CsvNum(5.0),
            band_percent: CsvNum(2.0),
            bound_s: Some(CsvNum(14.41)),
            held_to_horizon: false,
            mpc_s: None,
            pid_s: Some(CsvNum(12.0)),
            mrac_s: None,
        };
        assert_eq!(serde_header(&row), MapRow::HEADER);
        assert_eq!(
            to_text(&[row]),
            "r_mm,band_percent,bound_s,held_to_horizon,mpc_s,pid_s,mrac_s\n5,2,14.41,false,,12,\n"
        );
        let row = TrajectoryRow {
            t_s: CsvNum(0.01),
            u_v: None,
            y_mm: CsvNum(-3e-7),
        };
        assert_eq!(serde_header(&row), TrajectoryRow::HEADER);
        assert_eq!(to_text(&[row]), "t_s,u_v,y_mm\n0.01,,-3e-7\n");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// Any `--setpoints` text: a bounded, finite, increasing list, or an error naming it.
        #[test]
        fn setpoint_ranges_are_bounded(text in "[-+0-9.eEinfa:,]{0,24}") {
            match parse_range(&text) {
                Ok(v) => {
                    prop_assert!(!v.is_empty() && v.len() <= MAX_MAP_CELLS);
                    prop_assert!(v.iter().all(|x| x.is_finite()));
                    prop_assert!(v.windows(2).all(|w| w[0] <= w[1]));
                }
                Err(e) => prop_assert!(e.to_string().contains("--setpoints")),
            }
        }

        /// Ranges from numbers, including huge and tiny ones.
        #[test]
        fn numeric_ranges_are_bounded(
            from in prop::num::f64::ANY,
            to in prop::num::f64::ANY,
            step in prop::num::f64::ANY,
        ) {
            let text = format!("{from:e}:{to:e}:{step:e}");
            if let Ok(v) = parse_range(&text) {
                prop_assert!(v.len() <= MAX_MAP_CELLS);
                prop_assert!(v.iter().all(|x| x.is_finite()));
            }
        }

        /// Bands: accepted exactly in (0, 100].
        #[test]
        fn bands_are_checked(b in prop::num::f64::ANY) {
            prop_assert_eq!(check_band(b).is_ok(), b > 0.0 && b <= 100.0);
        }
    }
}
