//! `ipmc track`: the strip's free end in camera frames, as CSV.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use ipmc::vision::calib::{Calibration, PixelScale};
use ipmc::vision::pipeline::{LearnLength, SideColumn, SideData, TrackOptions, track_source};
use ipmc::vision::route::RouteOptions;
use ipmc::vision::signals::Signals;
use ipmc::vision::source;
use ipmc::vision::tracker::{SearchMode, Status, TrackerOptions};
use ipmc::vision::{self as vision, overlay};

use ipmc::plant::Num;

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow};
use crate::files::{check_out_path, refuse_input_as_output, refuse_json_with_stdout};
use crate::files::{io, is_image_path};
use crate::json::finite_or_null;
use crate::render::ClampSide;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum SearchKind {
    /// Small overlapping regions along the learnt route, chosen from the current (the paper's).
    Small,
    /// The whole frame every frame (the baseline).
    Full,
}

#[derive(Debug, clap::Args)]
pub(crate) struct TrackArgs {
    /// The frames: a directory of images (png, jpg, tif, bmp; natural order), a .y4m file, or
    /// `-` for a YUV4MPEG2 stream on stdin (`ffmpeg -i clip.mp4 -pix_fmt gray -f
    /// yuv4mpegpipe -`).
    #[arg(long)]
    frames: PathBuf,
    /// Drive signals recorded with the frames: CSV `t_s,voltage_v,current_ma`, one row per
    /// frame. Its t_s are the frame times (unless --timestamps is given); its current picks
    /// the regions to search. Without it the tracker predicts from motion alone.
    #[arg(long)]
    signals: Option<PathBuf>,
    /// Frame times: CSV with a `t_s` column, one row per frame.
    #[arg(long)]
    timestamps: Option<PathBuf>,
    /// Frame rate when no file gives the times (default: the video's, else 60).
    #[arg(long)]
    fps: Option<f64>,
    /// Learn the route from the first S seconds (default: until the swept area settles,
    /// 1–5 s).
    #[arg(long)]
    learn_seconds: Option<f64>,
    /// Scale in mm per pixel (the paper's 0.09 by default); `X,Y` for pixels that are not
    /// square (e.g. a microscope calibrated at `0.000536,0.000518`).
    #[arg(long, conflicts_with = "calibration")]
    mm_per_px: Option<String>,
    /// A camera calibration from `ipmc calibrate` (board laid in the strip's plane in its
    /// first view).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Search small regions (the paper's method) or the full frame.
    #[arg(long, value_enum, default_value = "small")]
    search: SearchKind,
    /// Side of a search region (px) (default: from the measured strip's width and motion).
    #[arg(long)]
    region_px: Option<f64>,
    /// Fraction of a region's side shared with its neighbour.
    #[arg(long, default_value_t = 0.5)]
    overlap: f64,
    /// Where the strip is clamped (default: learnt from the motion).
    #[arg(long, value_enum)]
    clamp: Option<ClampSide>,
    /// Output CSV `frame,t_s,tip_x_px,tip_y_px,displacement_mm,status,quality` (`-` for
    /// stdout); quality is the strip's cross-section contrast in noise σ (filter on it).
    #[arg(long)]
    out: PathBuf,
    /// Write annotated frames (route, regions, searched window, edges, tip) as PNG here.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Threads reading and decoding frames ahead of the tracker (default: one per core). An
    /// image directory is decoded N files at a time, a .y4m stream is read by one thread
    /// when N ≥ 2, each thread at most two frames ahead. 1 decodes on the tracker's thread.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    decode_threads: Option<u32>,
    /// Directory of the temporary file that holds the learning frames while the route is
    /// learnt (width × height bytes per learning frame: 2 MB per 1080p frame; removed when the
    /// run ends). Default: the system's temporary directory.
    #[arg(long, value_name = "DIR")]
    spool_dir: Option<PathBuf>,
    /// Memory the frame buffers may take (MB): larger frames (× decode threads) are refused
    /// before they are allocated.
    #[arg(long, value_name = "MB", default_value_t = 1024,
          value_parser = clap::value_parser!(u64).range(1..=(1u64 << 24)))]
    memory_budget_mb: u64,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// The frame memory budget in bytes from `--memory-budget-mb`.
fn memory_budget(mb: u64) -> Result<u64, CliError> {
    mb.checked_mul(1 << 20)
        .ok_or_else(|| CliError::Message(format!("--memory-budget-mb {mb}: too large")))
}

/// Whether `inner` is `outer` or lies inside it (compared canonically; `inner` need not exist
/// yet: its nearest existing ancestor is compared).
fn is_inside(inner: &Path, outer: &Path) -> bool {
    let Ok(outer) = std::fs::canonicalize(outer) else {
        return false;
    };
    let mut probe = if inner.is_absolute() {
        inner.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(inner))
            .unwrap_or_else(|_| inner.to_path_buf())
    };
    loop {
        if let Ok(c) = std::fs::canonicalize(&probe) {
            return c.starts_with(&outer);
        }
        if !probe.pop() {
            return false;
        }
    }
}

/// Pixel → mm for the displacement column.
enum Scale {
    Uniform(PixelScale),
    /// Non-square pixels: mm per pixel along x and along y.
    Anisotropic([f64; 2]),
    Camera(Box<Calibration>),
}

/// `X` or `X,Y` mm per pixel, each finite and > 0.
fn parse_mm_per_px(text: &str) -> Result<Scale, CliError> {
    let bad = || {
        CliError::Message(format!(
            "--mm-per-px {text:?}: expected a scale in mm per pixel (> 0), or X,Y for non-square \
             pixels"
        ))
    };
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|_| bad()))
        .collect::<Result<_, _>>()?;
    if !values.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(bad());
    }
    // Beyond a metre per pixel (or below a picometre) no camera is meant, and products of
    // pixel offsets with the scale could overflow.
    if let Some(v) = values.iter().find(|v| !(1e-9..=1e3).contains(*v)) {
        return Err(CliError::Message(format!(
            "--mm-per-px {text:?}: {} mm per pixel is outside [1e-9, 1000]",
            Num(*v)
        )));
    }
    match values[..] {
        [mm] => Ok(Scale::Uniform(PixelScale::new(mm)?)),
        [x, y] => Ok(Scale::Anisotropic([x, y])),
        _ => Err(bad()),
    }
}

impl Scale {
    /// Displacement (mm) of `p` from `p0` along the image direction `lateral`.
    fn displacement_mm(&self, p0: [f64; 2], p: [f64; 2], lateral: [f64; 2]) -> f64 {
        match self {
            Scale::Uniform(s) => s.to_mm((p[0] - p0[0]) * lateral[0] + (p[1] - p0[1]) * lateral[1]),
            Scale::Anisotropic([sx, sy]) => {
                // The lateral direction in mm, where a pixel step along it lands.
                let (dx, dy) = (lateral[0] * sx, lateral[1] * sy);
                let n = dx.hypot(dy);
                ((p[0] - p0[0]) * sx * dx + (p[1] - p0[1]) * sy * dy) / n
            }
            Scale::Camera(c) => {
                // The lateral direction in the plane: where a pixel step along it lands.
                let a = c.plane_mm(p0);
                let b = c.plane_mm([p0[0] + lateral[0], p0[1] + lateral[1]]);
                let q = c.plane_mm(p);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let n = dx.hypot(dy);
                ((q[0] - a[0]) * dx + (q[1] - a[1]) * dy) / n
            }
        }
    }
}

/// A row of `ipmc track --out`: `frame,t_s,tip_x_px,tip_y_px,displacement_mm,status,quality`
/// (positions empty for a lost frame, the displacement until the first `ok` one).
#[derive(Debug, serde::Serialize)]
struct TipRow {
    frame: usize,
    t_s: CsvNum,
    tip_x_px: Option<CsvNum>,
    tip_y_px: Option<CsvNum>,
    displacement_mm: Option<CsvNum>,
    status: &'static str,
    quality: Option<Quality>,
}

impl CsvRow for TipRow {
    const HEADER: &'static [&'static str] = &[
        "frame",
        "t_s",
        "tip_x_px",
        "tip_y_px",
        "displacement_mm",
        "status",
        "quality",
    ];
}

/// The quality figure, the cross-section's contrast in noise σ: one decimal (a figure to
/// filter on, not a measurement), or as [`Num`] writes it when beyond 1e9.
#[derive(Debug, Clone, Copy)]
struct Quality(f64);

impl serde::Serialize for Quality {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.abs() < 1e9 {
            s.collect_str(&format_args!("{:.1}", self.0))
        } else {
            s.collect_str(&Num(self.0))
        }
    }
}

pub(crate) fn run(args: &TrackArgs) -> Result<(), CliError> {
    check_paths(args)?;
    let scale = match (&args.calibration, &args.mm_per_px) {
        (Some(path), _) => Scale::Camera(Box::new(Calibration::load_json(path)?)),
        (None, Some(mm)) => parse_mm_per_px(mm)?,
        (None, None) => Scale::Uniform(PixelScale::paper()),
    };
    let source_options = source::SourceOptions::builder()
        .memory_budget_bytes(memory_budget(args.memory_budget_mb)?)
        .decode_threads(
            args.decode_threads
                .map_or_else(source::default_decode_threads, |n| n as usize),
        )
        .build()?;
    let mut frames = source::open_frames_with(&args.frames, &source_options)?;
    let fps = args.fps.or(frames.fps()).unwrap_or(60.0);
    let (signals, times) = side_columns(args, frames.as_ref())?;
    let options = track_options(args)?;
    if let Some(dir) = &args.overlay {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let side = SideData {
        times: times.as_ref().map(|(p, t)| SideColumn::new(p, t)),
        current_ma: signals
            .as_ref()
            .map(|(p, s)| SideColumn::new(p, s.current_ma())),
    };
    let mut rows = RowWriter {
        writer: CsvOut::create::<TipRow>(&args.out)?,
        reference: None,
        rgb: image::RgbImage::new(1, 1),
        scale,
        args,
    };
    eprintln!(
        "ipmc track: {} ({}x{} px), {} search, {} decode thread{}",
        frames.path().display(),
        frames.width(),
        frames.height(),
        match args.search {
            SearchKind::Small => "small-region",
            SearchKind::Full => "full-frame",
        },
        source_options.decode_threads(),
        if source_options.decode_threads() == 1 {
            ""
        } else {
            "s"
        }
    );
    let started = std::time::Instant::now();
    let summary = track_source(
        frames.as_mut(),
        fps,
        side,
        &options,
        |record, img, tracker| rows.write(record, img, tracker),
    )
    .map_err(|e| match e {
        // A full disk or a missing directory: say where else the spool can go.
        vision::Error::Spool { .. } => {
            CliError::Message(format!("{e} (choose a directory with --spool-dir)"))
        }
        e => e.into(),
    })?;
    rows.writer.finish()?;
    // End to end: reading, learning, tracking and writing, as the user waits for it.
    let frames_per_s = summary.frames as f64 / started.elapsed().as_secs_f64();
    eprintln!(
        "ipmc track: {} frames ({} learning), {} lost, {} predicted; median {:.4} ms/frame, \
         decode {:.3} ms/frame (the wait for it, with threads decoding ahead); \
         {frames_per_s:.0} frames/s end to end; wrote {}",
        summary.frames,
        summary.learn_frames,
        summary.lost,
        summary.predicted,
        summary.process_ms_quantile(0.5),
        summary.decode_ms_mean(),
        args.out.display()
    );
    if args.json {
        let route = &summary.route;
        println!(
            "{}",
            serde_json::json!({
                "frames": summary.frames,
                "lost": summary.lost,
                "predicted": summary.predicted,
                "median_ms_per_frame": finite_or_null(summary.process_ms_quantile(0.5)),
                "p95_ms_per_frame": finite_or_null(summary.process_ms_quantile(0.95)),
                "decode_ms_per_frame": finite_or_null(summary.decode_ms_mean()),
                "decode_threads": source_options.decode_threads(),
                "frames_per_s": finite_or_null(frames_per_s),
                "learn_frames": summary.learn_frames,
                "learn_ms": 1e3 * summary.learn_s,
                "search": match args.search { SearchKind::Small => "small", SearchKind::Full => "full" },
                "regions": route.regions().len(),
                "outward": route.outward(),
                "out": args.out.display().to_string(),
            })
        );
    }
    Ok(())
}

/// Every output checked against the inputs before any work, and the frame rate.
fn check_paths(args: &TrackArgs) -> Result<(), CliError> {
    refuse_json_with_stdout(args.json, Some(&args.out))?;
    check_out_path("--out", &args.out)?;
    refuse_input_as_output(
        "--out",
        &args.out,
        &[
            ("--signals", args.signals.as_deref()),
            ("--timestamps", args.timestamps.as_deref()),
            ("--calibration", args.calibration.as_deref()),
            ("--frames", Some(args.frames.as_path())),
        ],
    )?;
    if args.frames.is_dir() && is_image_path(&args.out) && is_inside(&args.out, &args.frames) {
        return Err(CliError::Message(format!(
            "--out {} is an image inside the --frames directory: the next run would read it \
             as a frame",
            args.out.display()
        )));
    }
    if let Some(dir) = &args.overlay
        && args.frames.is_dir()
        && is_inside(dir, &args.frames)
    {
        return Err(CliError::Message(format!(
            "--overlay {} is inside the --frames directory {}: its PNGs would be read as \
             frames; choose another directory",
            dir.display(),
            args.frames.display()
        )));
    }
    if let Some(fps) = args.fps
        && !(fps.is_finite() && fps > 0.0)
    {
        return Err(CliError::Message(format!(
            "--fps {}: expected a finite frame rate > 0",
            Num(fps)
        )));
    }
    Ok(())
}

/// The recorded signals, and the frame times: the timestamps file, else the signals' t_s,
/// else none (i/fps). Their lengths are checked against a source that knows its frames.
#[allow(clippy::type_complexity)]
fn side_columns(
    args: &TrackArgs,
    frames: &dyn source::FrameSource,
) -> Result<(Option<(PathBuf, Signals)>, Option<(PathBuf, Vec<f64>)>), CliError> {
    let signals = match &args.signals {
        Some(p) => Some((p.clone(), Signals::read_csv(p)?)),
        None => None,
    };
    let timestamps = match &args.timestamps {
        Some(p) => {
            let t = match frames.frame_count() {
                Some(n) => source::read_timestamps_csv(p, n)?,
                None => source::Timestamps::read_csv_any(p)?.into_vec(),
            };
            Some((p.clone(), t))
        }
        None => None,
    };
    // Frame times: the timestamps file, else the signals' t_s, else i/fps.
    let times: Option<(PathBuf, Vec<f64>)> = match (&timestamps, &signals) {
        (Some((p, t)), _) => Some((p.clone(), t.clone())),
        (None, Some((p, s))) => Some((p.clone(), s.t_s().to_vec())),
        (None, None) => None,
    };
    if let (Some(n), Some((p, s))) = (frames.frame_count(), &signals) {
        let frame_times: Vec<f64> = match &timestamps {
            Some((_, t)) => t.clone(),
            None => s.t_s().to_vec(),
        };
        if frame_times.len() != n {
            return Err(vision::Error::FramesMismatch {
                path: p.clone(),
                message: format!(
                    "{} has {} rows for {n} frames",
                    p.file_name().map_or_else(
                        || p.display().to_string(),
                        |f| f.to_string_lossy().into_owned()
                    ),
                    frame_times.len()
                ),
            }
            .into());
        }
        s.check_frames(p, &frame_times)?;
    }
    Ok((signals, times))
}

/// The route's, the tracker's and the learning's settings from the flags.
fn track_options(args: &TrackArgs) -> Result<TrackOptions, CliError> {
    let route = RouteOptions::builder()
        .region_px(args.region_px)
        .overlap(args.overlap)
        .outward(args.clamp.map(ClampSide::outward))
        .build()?;
    let tracker = TrackerOptions::builder()
        .search(match args.search {
            SearchKind::Small => SearchMode::Small,
            SearchKind::Full => SearchMode::Full,
        })
        .build()?;
    let mut options = TrackOptions::builder().route(route).tracker(tracker).learn(
        args.learn_seconds
            .map_or(LearnLength::Auto, LearnLength::Seconds),
    );
    if let Some(dir) = &args.spool_dir {
        options = options.spool_dir(dir.clone());
    }
    Ok(options.build()?)
}

/// One CSV row (and overlay) per tracked frame, the displacement from the first Ok frame.
struct RowWriter<'a> {
    writer: CsvOut,
    reference: Option<[f64; 2]>,
    rgb: image::RgbImage,
    scale: Scale,
    args: &'a TrackArgs,
}

impl RowWriter<'_> {
    fn write(
        &mut self,
        record: &ipmc::vision::pipeline::FrameRecord,
        img: &image::GrayImage,
        tracker: &ipmc::vision::tracker::Tracker,
    ) -> vision::Result<()> {
        let (args, scale) = (self.args, &self.scale);
        let m = &record.measurement;
        let lateral = tracker.route().lateral();
        let has_pos = m.status != Status::Lost;
        if m.status == Status::Ok && self.reference.is_none() {
            self.reference = Some([m.x_px, m.y_px]);
        }
        let disp = match (self.reference, has_pos) {
            (Some(p0), true) => {
                let d = scale.displacement_mm(p0, [m.x_px, m.y_px], lateral);
                if !d.is_finite() {
                    return Err(vision::Error::InvalidParameter(
                        ipmc::plant::InvalidParameter {
                            name: "displacement_mm (from the scale: check --mm-per-px or \
                               --calibration)",
                            value: d,
                            expected: "a finite displacement",
                        },
                    ));
                }
                Some(CsvNum(d))
            }
            _ => None,
        };
        self.writer
            .row_or_cause(&TipRow {
                frame: record.index,
                t_s: CsvNum(record.t_s),
                tip_x_px: has_pos.then_some(CsvNum(m.x_px)),
                tip_y_px: has_pos.then_some(CsvNum(m.y_px)),
                displacement_mm: disp,
                status: m.status.as_str(),
                quality: m.fit.map(|f| Quality(f.snr)),
            })
            .map_err(|message| vision::Error::Io {
                path: args.out.clone(),
                source: std::io::Error::other(message).into(),
            })?;
        if let Some(dir) = &args.overlay {
            overlay::draw_overlay(img, tracker.route(), m, &mut self.rgb);
            let path = dir.join(format!("overlay_{:05}.png", record.index));
            self.rgb.save(&path).map_err(|e| vision::Error::Io {
                path: path.clone(),
                source: std::io::Error::other(e).into(),
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::csv_out::tests::{serde_header, to_text};

    #[test]
    fn tip_rows_match_their_header_and_the_old_format() {
        let rows = [
            TipRow {
                frame: 0,
                t_s: CsvNum(0.0),
                tip_x_px: Some(CsvNum(320.25)),
                tip_y_px: Some(CsvNum(400.0)),
                displacement_mm: Some(CsvNum(0.0)),
                status: Status::Ok.as_str(),
                quality: Some(Quality(41.26)),
            },
            TipRow {
                frame: 1,
                t_s: CsvNum(1.0 / 60.0),
                tip_x_px: None,
                tip_y_px: None,
                displacement_mm: None,
                status: Status::Lost.as_str(),
                quality: None,
            },
        ];
        assert_eq!(serde_header(&rows[0]), TipRow::HEADER);
        assert_eq!(
            to_text(&rows),
            format!(
                "frame,t_s,tip_x_px,tip_y_px,displacement_mm,status,quality\n\
                 0,0,320.25,400,0,ok,41.3\n1,{},,,,lost,\n",
                1.0 / 60.0
            )
        );
    }
}
