//! `ipmc render`, `ipmc track` and `ipmc calibrate`: the camera side of the toolkit.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use ipmc::plant::geometry::StripGeometry;
use ipmc::plant::signals::Signal;
use ipmc::vision::calib::{self, Calibration, Checkerboard, PixelScale};
use ipmc::vision::pipeline::{LearnLength, SideColumn, SideData, TrackOptions, track_source};
use ipmc::vision::route::RouteOptions;
use ipmc::vision::signals::Signals;
use ipmc::vision::source::{self, FrameSource, ImageSequence};
use ipmc::vision::synth::{
    self, HARD_DROPPED_FRAMES, HARD_FLICKER, HARD_JUMP, Highlight, MICROSCOPE_DRIVE_AMPLITUDE_V,
    Renderer, SCENE_JSON, Scene, SceneDescription, SequenceOptions, TruthRow,
};
use ipmc::vision::tracker::{SearchMode, Status, TrackerOptions};
use ipmc::vision::{self as vision, overlay};
use rayon::prelude::*;

use ipmc::plant::Num;

use crate::CliError;
use crate::csv_out::{CsvNum, CsvOut, CsvRow};
use crate::files::{check_out_path, refuse_input_as_output, refuse_json_with_stdout, same_file};
use crate::flags::parse_coefficients;
use crate::json::finite_or_null;

/// Where the strip is clamped in the image (its free end points the other way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum ClampSide {
    /// Clamped at the top, hanging down.
    Top,
    /// Clamped at the bottom, standing up.
    Bottom,
    /// Clamped on the left, pointing right.
    Left,
    /// Clamped on the right, pointing left.
    Right,
}

impl ClampSide {
    /// Unit direction from the clamp to the free end in image coordinates (y down).
    fn outward(self) -> [f64; 2] {
        match self {
            ClampSide::Top => [0.0, 1.0],
            ClampSide::Bottom => [0.0, -1.0],
            ClampSide::Left => [1.0, 0.0],
            ClampSide::Right => [-1.0, 0.0],
        }
    }
}

/// The scene the other `ipmc render` flags adjust.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Preset {
    /// The paper's camera: 640×480 at 0.09 mm/px, the whole 25 mm strip and its clamp in
    /// view.
    Default,
    /// A 10× microscope: 1920×1080 at 0.53 µm/px, only the end of a 0.2 mm (377 px) thick
    /// strip in view, entering from the --clamp edge, no clamp block; driven at 15 mV
    /// (±160 px at the tip).
    Microscope,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum SearchKind {
    /// Small overlapping regions along the learnt route, chosen from the current (the paper's).
    Small,
    /// The whole frame every frame (the baseline).
    Full,
}

#[derive(Debug, clap::Args)]
pub(crate) struct RenderArgs {
    /// Output directory: gets `frames/`, `signals.csv` and `truth.csv`.
    #[arg(long)]
    out: PathBuf,
    /// Length of the sequence in seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Camera frame rate (frames per second).
    #[arg(long, default_value_t = 60.0)]
    fps: f64,
    /// Pixel noise σ in grey levels.
    #[arg(long, default_value_t = 4.0)]
    noise: f64,
    /// Hard mode: ±10 % flicker, a bubble crossing the route (default preset, clamped at the
    /// top), dropped frames, a jump of the tip by 33 px (3 mm at 0.09 mm/px).
    #[arg(long)]
    hard: bool,
    /// Drive voltage, e.g. `sine:0.5:1.5` (Hz, V), `square:0.1:1`, `step:1`. Default
    /// `sine:0.5:1.5`; `sine:0.5:0.015` with `--preset microscope`.
    #[arg(long)]
    drive: Option<String>,
    /// Where the strip is clamped (with `--preset microscope`: the frame edge it enters
    /// from).
    #[arg(long, value_enum, default_value = "top")]
    clamp: ClampSide,
    /// Seed of the texture, noise and flicker.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The scene the other flags adjust.
    #[arg(long, value_enum, default_value = "default")]
    preset: Preset,
    /// Frame width (px). Default 640 (1920 with the microscope preset).
    #[arg(long)]
    width: Option<u32>,
    /// Frame height (px). Default 480 (1080 with the microscope preset).
    #[arg(long)]
    height: Option<u32>,
    /// Scale (mm per pixel). Default 0.09 (0.00053 with the microscope preset).
    #[arg(long)]
    mm_per_px: Option<f64>,
    /// Image position of the clamp, `X,Y` px (may lie outside the frame). Default: centred
    /// across the frame, 70 px (of 480) from the top edge or 170 px (of 640) from a side
    /// edge, in proportion for other sizes; with the microscope preset, where the strip's
    /// end comes to rest 60 % of the way across the frame.
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
    clamp_px: Option<String>,
    /// Camera roll (degrees), added to the --clamp side's rest direction: about the clamp,
    /// or, with the microscope preset, about the strip's end at rest.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    roll_deg: f64,
    /// Background grey level (default 185).
    #[arg(long)]
    background_level: Option<f64>,
    /// Strip grey level (default 40; above the background for a bright strip on a dark
    /// background).
    #[arg(long)]
    strip_level: Option<f64>,
    /// Optical blur σ (px, default 0.6).
    #[arg(long)]
    blur: Option<f64>,
    /// Vignetting: relative gain drop at the corners, in [0, 1) (default 0.25).
    #[arg(long)]
    vignetting: Option<f64>,
    /// Background texture amplitude (grey levels, default 5).
    #[arg(long)]
    texture: Option<f64>,
    /// Lighting flicker: each frame's gain is uniform in [1 − f, 1 + f] (default 0, 0.1 with
    /// --hard).
    #[arg(long)]
    flicker: Option<f64>,
    /// Illumination gradient `GX,GY`: gain × (1 + GX·(x − cx)/(W/2) + GY·(y − cy)/(H/2)), so
    /// `0.2,0` is 20 % brighter at the right edge; |GX| + |GY| < 1. Default `0,0`.
    #[arg(long, value_name = "GX,GY", allow_hyphen_values = true)]
    gradient: Option<String>,
    /// A specular stripe along the strip, `LEVEL[,WIDTH_FRAC[,OFFSET_FRAC]]`: its grey level,
    /// its Gaussian σ as a fraction of the thickness (default 0.15) and its centre as a
    /// fraction of the half-thickness toward +lateral (default 0).
    #[arg(long, value_name = "LEVEL[,WIDTH_FRAC[,OFFSET_FRAC]]")]
    highlight: Option<String>,
    /// Strip thickness (mm). Default 0.25 (0.2 with the microscope preset).
    #[arg(long)]
    thickness_mm: Option<f64>,
    /// Strip length (mm). Default 25.
    #[arg(long)]
    length_mm: Option<f64>,
    /// Draw no clamp block behind the clamp.
    #[arg(long)]
    no_clamp_block: bool,
    /// Render into a directory whose `frames/` already holds images: delete them first
    /// (otherwise refused, so that no stale frame sits beside the new `signals.csv`).
    #[arg(long)]
    force: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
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

#[derive(Debug, clap::Args)]
pub(crate) struct CalibrateArgs {
    /// Directory of checkerboard images (natural order; the first is the measurement plane).
    #[arg(long)]
    images: PathBuf,
    /// Inner corners per row x per column, e.g. 9x6 (OpenCV's convention).
    #[arg(long)]
    board: String,
    /// Side of a square in mm.
    #[arg(long)]
    square_mm: f64,
    /// Write the calibration as JSON here (for `ipmc track --calibration`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also estimate the third radial coefficient k3.
    #[arg(long)]
    k3: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// The frame memory budget in bytes from `--memory-budget-mb`.
fn memory_budget(mb: u64) -> Result<u64, CliError> {
    mb.checked_mul(1 << 20)
        .ok_or_else(|| CliError::Message(format!("--memory-budget-mb {mb}: too large")))
}

/// Whether `path` has one of the image extensions frame directories are read by.
fn is_image_path(path: &Path) -> bool {
    path.extension().is_some_and(|e| {
        source::IMAGE_EXTENSIONS
            .iter()
            .any(|k| e.eq_ignore_ascii_case(k))
    })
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

/// The most frames `ipmc render` writes (10⁵: 28 min at 60 fps, several GB of PNG).
const MAX_RENDER_FRAMES: f64 = 1e5;

fn io(path: &Path) -> impl Fn(std::io::Error) -> CliError + '_ {
    move |e| CliError::io(path.display().to_string(), e)
}

/// Default width of a `--highlight` stripe (fraction of the thickness).
const DEFAULT_HIGHLIGHT_WIDTH_FRAC: f64 = 0.15;

/// `X,Y` (or `GX,GY`): two numbers.
fn parse_pair(flag: &str, text: &str) -> Result<[f64; 2], CliError> {
    match parse_coefficients(flag, text)?[..] {
        [x, y] => Ok([x, y]),
        ref v => Err(CliError::Message(format!(
            "{flag}: expected two numbers X,Y, got {}",
            v.len()
        ))),
    }
}

/// `LEVEL[,WIDTH_FRAC[,OFFSET_FRAC]]`.
fn parse_highlight(text: &str) -> Result<Highlight, CliError> {
    let v = parse_coefficients("--highlight", text)?;
    if v.is_empty() || v.len() > 3 {
        return Err(CliError::Message(format!(
            "--highlight: expected LEVEL[,WIDTH_FRAC[,OFFSET_FRAC]], got {} numbers",
            v.len()
        )));
    }
    Ok(Highlight {
        level: v[0],
        width_frac: v.get(1).copied().unwrap_or(DEFAULT_HIGHLIGHT_WIDTH_FRAC),
        offset_frac: v.get(2).copied().unwrap_or(0.0),
    })
}

/// The scene `ipmc render`'s flags describe, validated, its strip's end in the frame.
fn render_scene(args: &RenderArgs) -> Result<Scene, CliError> {
    let base = match args.preset {
        Preset::Default => Scene::default(),
        Preset::Microscope => Scene::microscope(),
    };
    let mut b = base.to_builder().noise_sigma(args.noise).seed(args.seed);
    if let Some(w) = args.width {
        b = b.width_px(w);
    }
    if let Some(h) = args.height {
        b = b.height_px(h);
    }
    if let Some(m) = args.mm_per_px {
        b = b.mm_per_px(m);
    }
    if args.length_mm.is_some() || args.thickness_mm.is_some() {
        let g = base.geometry();
        b = b.geometry(StripGeometry::new(
            args.length_mm.unwrap_or(g.length_mm()),
            args.thickness_mm.unwrap_or(g.thickness_mm()),
        )?);
    }
    if let Some(v) = args.background_level {
        b = b.background_level(v);
    }
    if let Some(v) = args.strip_level {
        b = b.strip_level(v);
    }
    if let Some(v) = args.blur {
        b = b.blur_sigma_px(v);
    }
    if let Some(v) = args.vignetting {
        b = b.vignetting(v);
    }
    if let Some(v) = args.texture {
        b = b.texture_amplitude(v);
    }
    if let Some(g) = &args.gradient {
        b = b.gradient(parse_pair("--gradient", g)?);
    }
    if let Some(h) = &args.highlight {
        b = b.highlight(Some(parse_highlight(h)?));
    }
    if args.no_clamp_block {
        b = b.clamp(None);
    }
    if args.hard {
        let mm_per_px = args.mm_per_px.unwrap_or(base.mm_per_px());
        b = b
            .flicker(HARD_FLICKER)
            .dropped_frames(HARD_DROPPED_FRAMES.to_vec())
            // The same jump in pixels at any scale (3 mm at 0.09 mm/px).
            .jump(Some(synth::Jump {
                offset_mm: HARD_JUMP.offset_mm * (mm_per_px / synth::DEFAULT_MM_PER_PX),
                ..HARD_JUMP
            }));
        // The bubble's path is laid out for the default hanging strip.
        if args.preset == Preset::Default && args.clamp == ClampSide::Top {
            b = b.bubble(Scene::hard().bubble());
        }
    }
    if let Some(v) = args.flicker {
        b = b.flicker(v);
    }
    // Catch bad sizes and scales before laying the strip out with them.
    let scene = b.build()?;

    let (w, h) = (f64::from(scene.width_px()), f64::from(scene.height_px()));
    let side_angle = match args.clamp {
        ClampSide::Top => std::f64::consts::FRAC_PI_2,
        ClampSide::Bottom => -std::f64::consts::FRAC_PI_2,
        ClampSide::Left => 0.0,
        ClampSide::Right => std::f64::consts::PI,
    };
    check_finite("--roll-deg", args.roll_deg)?;
    let b = scene
        .to_builder()
        .rest_angle_rad(side_angle + args.roll_deg.to_radians());
    let b = match (&args.clamp_px, args.preset) {
        (Some(text), _) => b.clamp_px(parse_pair("--clamp-px", text)?),
        // The clamp in the frame, as the paper's camera sees it: 70 of 480 px from the top,
        // 170 of 640 px from a side, in proportion for other sizes.
        (None, Preset::Default) => {
            let (top, side) = (70.0 * h / 480.0, 170.0 * w / 640.0);
            b.clamp_px(match args.clamp {
                ClampSide::Top => [0.5 * w, top],
                ClampSide::Bottom => [0.5 * w, h - top],
                ClampSide::Left => [side, 0.5 * h],
                ClampSide::Right => [w - side, 0.5 * h],
            })
        }
        // Only the end in view: it rests 60 % of the way from the edge the strip enters by.
        (None, Preset::Microscope) => {
            let tip = match args.clamp {
                ClampSide::Top => [0.5 * w, 0.6 * h],
                ClampSide::Bottom => [0.5 * w, 0.4 * h],
                ClampSide::Left => [0.6 * w, 0.5 * h],
                ClampSide::Right => [0.4 * w, 0.5 * h],
            };
            b.rest_tip_px(tip)
        }
    };
    let scene = b.build()?;
    let [x, y] = scene.rest_tip_px();
    if !((-0.5..w - 0.5).contains(&x) && (-0.5..h - 0.5).contains(&y)) {
        return Err(CliError::Message(format!(
            "the strip's free end at rest, ({x:.1}, {y:.1}) px, lies outside the {}x{} frame: \
             place the clamp with --clamp-px, or change --mm-per-px or --length-mm",
            scene.width_px(),
            scene.height_px()
        )));
    }
    Ok(scene)
}

fn check_finite(flag: &str, v: f64) -> Result<(), CliError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(CliError::Message(format!(
            "{flag}: expected a finite number, got {v}"
        )))
    }
}

pub(crate) fn run_render(args: &RenderArgs) -> Result<(), CliError> {
    if !(args.fps.is_finite() && args.fps > 0.0) {
        return Err(CliError::Message(format!(
            "--fps {}: expected a finite frame rate > 0",
            Num(args.fps)
        )));
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(CliError::Message(format!(
            "--seconds {}: expected a finite duration > 0",
            Num(args.seconds)
        )));
    }
    let n_frames = (args.seconds * args.fps).round();
    if n_frames < 1.0 {
        return Err(CliError::Message(format!(
            "--seconds {} at --fps {} gives no frames: render at least one frame period",
            Num(args.seconds),
            Num(args.fps)
        )));
    }
    if n_frames > MAX_RENDER_FRAMES {
        return Err(CliError::Message(format!(
            "--seconds {} at --fps {} is {} frames, over the limit of {}",
            Num(args.seconds),
            Num(args.fps),
            Num(n_frames),
            Num(MAX_RENDER_FRAMES)
        )));
    }
    if args.out.exists() && !args.out.is_dir() {
        return Err(CliError::Message(format!(
            "--out {}: is a file, expected a directory",
            args.out.display()
        )));
    }
    let scene = render_scene(args)?;
    let drive: Signal = match (&args.drive, args.preset) {
        (Some(d), _) => d.parse()?,
        (None, Preset::Default) => "sine:0.5:1.5".parse()?,
        (None, Preset::Microscope) => Signal::sine(0.5, MICROSCOPE_DRIVE_AMPLITUDE_V, 0.0)?,
    };
    let spec = SequenceOptions::with_scene(scene)
        .to_builder()
        .fps(args.fps)
        .duration_s(args.seconds)
        .drive(drive)
        .build()?;
    let samples = synth::simulate_sequence(&spec)?;
    let frames_dir = args.out.join("frames");
    // Frames of an earlier render would be read with the new signals: refuse, or clear them.
    let stale: Vec<PathBuf> = match std::fs::read_dir(&frames_dir) {
        Ok(entries) => entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image_path(p))
            .collect(),
        Err(_) => Vec::new(),
    };
    if !stale.is_empty() {
        if !args.force {
            return Err(CliError::Message(format!(
                "{} already holds {} frames: render into an empty directory, or pass --force \
                 to delete them",
                frames_dir.display(),
                stale.len()
            )));
        }
        for p in &stale {
            std::fs::remove_file(p).map_err(io(p))?;
        }
        eprintln!(
            "ipmc render: --force: deleted {} frames from {}",
            stale.len(),
            frames_dir.display()
        );
    }
    std::fs::create_dir_all(&frames_dir).map_err(io(&frames_dir))?;
    let delivered: Vec<_> = samples.iter().filter(|s| !s.dropped).copied().collect();
    eprintln!(
        "ipmc render: {} frames ({} dropped) at {} fps into {}",
        delivered.len(),
        samples.len() - delivered.len(),
        args.fps,
        frames_dir.display()
    );
    let renderer = Renderer::new(spec.scene().clone())?;
    // Frames are independent: render and encode them in parallel, one renderer per chunk.
    let frame_path = |frame: usize| frames_dir.join(format!("frame_{frame:05}.png"));
    let rendered: Result<Vec<TruthRow>, CliError> = delivered
        .par_chunks(16)
        .map(|chunk| -> Result<Vec<TruthRow>, CliError> {
            let mut r = renderer.clone();
            let mut img = synth::GrayImage::new(1, 1);
            let mut rows = Vec::with_capacity(chunk.len());
            for s in chunk {
                let t = r.render_into(s.frame, s.tip_lateral_mm, &mut img)?;
                let path = frame_path(s.frame);
                img.save(&path).map_err(|e| CliError::Image {
                    path: path.display().to_string(),
                    source: e,
                })?;
                rows.push(TruthRow::new(s.frame, s.t_s, &t));
            }
            Ok(rows)
        })
        .collect::<Result<Vec<_>, _>>()
        .map(|v| v.into_iter().flatten().collect());
    let truth = match rendered {
        Ok(t) => t,
        Err(e) => {
            // No half sequence is left behind: the frames of this run go with it.
            for s in &delivered {
                let _ = std::fs::remove_file(frame_path(s.frame));
            }
            return Err(e);
        }
    };
    let signals = Signals::from_columns(
        delivered.iter().map(|s| s.t_s).collect(),
        delivered.iter().map(|s| s.voltage_v).collect(),
        delivered.iter().map(|s| s.current_ma).collect(),
    )?;
    let signals_path = args.out.join("signals.csv");
    signals.write_csv(&signals_path)?;
    let truth_path = args.out.join("truth.csv");
    synth::write_truth_csv(&truth_path, &truth)?;
    let scene_path = args.out.join(SCENE_JSON);
    SceneDescription::new(&spec)?.save_json(&scene_path)?;
    eprintln!(
        "ipmc render: wrote {}, {} and {}",
        signals_path.display(),
        truth_path.display(),
        scene_path.display()
    );
    if args.json {
        let occluded = truth.iter().filter(|t| t.occluded).count();
        println!(
            "{}",
            serde_json::json!({
                "frames": delivered.len(),
                "dropped": samples.len() - delivered.len(),
                "occluded": occluded,
                "fps": args.fps,
                "mm_per_px": spec.scene().mm_per_px(),
                "frames_dir": frames_dir.display().to_string(),
                "signals": signals_path.display().to_string(),
                "truth": truth_path.display().to_string(),
                "scene": scene_path.display().to_string(),
                "width_px": spec.scene().width_px(),
                "height_px": spec.scene().height_px(),
            })
        );
    }
    Ok(())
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

pub(crate) fn run_track(args: &TrackArgs) -> Result<(), CliError> {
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
    let options = options.build()?;
    if let Some(dir) = &args.overlay {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let side = SideData {
        times: times.as_ref().map(|(p, t)| SideColumn::new(p, t)),
        current_ma: signals
            .as_ref()
            .map(|(p, s)| SideColumn::new(p, s.current_ma())),
    };
    let mut writer = CsvOut::create::<TipRow>(&args.out)?;
    let mut reference: Option<[f64; 2]> = None;
    let mut rgb = image::RgbImage::new(1, 1);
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
        |record, img, tracker| {
            let m = &record.measurement;
            let lateral = tracker.route().lateral();
            let has_pos = m.status != Status::Lost;
            if m.status == Status::Ok && reference.is_none() {
                reference = Some([m.x_px, m.y_px]);
            }
            let disp = match (reference, has_pos) {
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
            writer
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
                overlay::draw_overlay(img, tracker.route(), m, &mut rgb);
                let path = dir.join(format!("overlay_{:05}.png", record.index));
                rgb.save(&path).map_err(|e| vision::Error::Io {
                    path: path.clone(),
                    source: std::io::Error::other(e).into(),
                })?;
            }
            Ok(())
        },
    )
    .map_err(|e| match e {
        // A full disk or a missing directory: say where else the spool can go.
        vision::Error::Spool { .. } => {
            CliError::Message(format!("{e} (choose a directory with --spool-dir)"))
        }
        e => e.into(),
    })?;
    writer.finish()?;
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

pub(crate) fn run_calibrate(args: &CalibrateArgs) -> Result<(), CliError> {
    let board = Checkerboard::parse(&args.board, args.square_mm)?;
    let mut seq = ImageSequence::open(&args.images)?;
    if let Some(out) = &args.out {
        check_out_path("--out", out)?;
        if let Some(f) = seq.files().iter().find(|f| same_file(out, f)) {
            return Err(CliError::Message(format!(
                "--out {} is the board image {}: choose another path for the JSON",
                out.display(),
                f.display()
            )));
        }
        if is_image_path(out) {
            return Err(CliError::Message(format!(
                "--out {}: the calibration is JSON, not an image (use a .json path)",
                out.display()
            )));
        }
    }
    let mut views = Vec::new();
    let mut names = Vec::new();
    while let Some((i, img)) = seq.read_next()? {
        let name = seq.frame_name(i);
        let corners = calib::find_corners(&img, &board)
            .map_err(|e| CliError::Message(format!("{name}: {e}")))?;
        eprintln!("ipmc calibrate: {name}: {} corners", corners.len());
        views.push(corners);
        names.push(name);
    }
    let options = calib::CalibrateOptions::builder()
        .estimate_k3(args.k3)
        .build()?;
    let c = calib::calibrate_with(&views, &board, seq.width(), seq.height(), &options)?;
    if let Some(out) = &args.out {
        c.save_json(out)?;
        eprintln!("ipmc calibrate: wrote {}", out.display());
    }
    let cam = &c.camera;
    eprintln!(
        "ipmc calibrate: {} views, RMS {:.4} px; fx {:.3} fy {:.3} cx {:.3} cy {:.3}; \
         k1 {:.5} k2 {:.5} p1 {:.6} p2 {:.6}; {:.5} mm/px at the image centre",
        views.len(),
        c.rms_px,
        cam.fx,
        cam.fy,
        cam.cx,
        cam.cy,
        cam.k1,
        cam.k2,
        cam.p1,
        cam.p2,
        c.mm_per_px_at([cam.cx, cam.cy])
    );
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "views": views.len(),
                "rms_px": c.rms_px,
                "per_view_rms_px": c.per_view_rms_px,
                "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                "k1": cam.k1, "k2": cam.k2, "k3": cam.k3, "p1": cam.p1, "p2": cam.p2,
                "mm_per_px_centre": c.mm_per_px_at([cam.cx, cam.cy]),
                "images": names,
                "out": args.out.as_ref().map(|p| p.display().to_string()),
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
