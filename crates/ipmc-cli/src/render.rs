//! `ipmc render`: a synthetic camera sequence of a driven strip.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use ipmc::plant::geometry::StripGeometry;
use ipmc::plant::signals::Signal;
use ipmc::vision::signals::Signals;
use ipmc::vision::synth::{
    self, HARD_DROPPED_FRAMES, HARD_FLICKER, HARD_JUMP, Highlight, MICROSCOPE_DRIVE_AMPLITUDE_V,
    Renderer, SCENE_JSON, Scene, SceneDescription, SequenceOptions, TruthRow,
};
use rayon::prelude::*;

use ipmc::plant::Num;

use crate::CliError;
use crate::files::{io, is_image_path};
use crate::flags::parse_coefficients;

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
    pub(crate) fn outward(self) -> [f64; 2] {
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

/// The most frames `ipmc render` writes (10⁵: 28 min at 60 fps, several GB of PNG).
const MAX_RENDER_FRAMES: f64 = 1e5;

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
    Ok(Highlight::new(
        v[0],
        v.get(1).copied().unwrap_or(DEFAULT_HIGHLIGHT_WIDTH_FRAC),
        v.get(2).copied().unwrap_or(0.0),
    )?)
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
        // The scale is checked before the jump made from it, so that a bad one is named.
        ipmc::plant::InvalidParameter::check("mm_per_px", mm_per_px, "a finite scale > 0", |m| {
            m > 0.0
        })
        .map_err(ipmc::vision::Error::from)?;
        b = b
            .flicker(HARD_FLICKER)
            .dropped_frames(HARD_DROPPED_FRAMES.to_vec())
            // The same jump in pixels at any scale (3 mm at 0.09 mm/px).
            .jump(Some(synth::Jump::new(
                HARD_JUMP.from_frame(),
                HARD_JUMP.offset_mm() * (mm_per_px / synth::DEFAULT_MM_PER_PX),
            )?));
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

pub(crate) fn run(args: &RenderArgs) -> Result<(), CliError> {
    check_length(args)?;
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
    clear_stale_frames(&frames_dir, args.force)?;
    std::fs::create_dir_all(&frames_dir).map_err(io(&frames_dir))?;
    let delivered: Vec<_> = samples.iter().filter(|s| !s.dropped).copied().collect();
    eprintln!(
        "ipmc render: {} frames ({} dropped) at {} fps into {}",
        delivered.len(),
        samples.len() - delivered.len(),
        args.fps,
        frames_dir.display()
    );
    let truth = render_frames(&spec, &delivered, &frames_dir)?;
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

/// The frame rate, the duration and the frame count they give, and `--out` a directory.
fn check_length(args: &RenderArgs) -> Result<(), CliError> {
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
    Ok(())
}

/// Frames of an earlier render in `frames_dir` would be read with the new signals: refused,
/// or deleted with `force`.
fn clear_stale_frames(frames_dir: &Path, force: bool) -> Result<(), CliError> {
    let stale: Vec<PathBuf> = match std::fs::read_dir(frames_dir) {
        Ok(entries) => entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image_path(p))
            .collect(),
        Err(_) => Vec::new(),
    };
    if !stale.is_empty() {
        if !force {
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
    Ok(())
}

/// The `delivered` frames of `spec` rendered into `frames_dir` as PNGs, in parallel (one
/// renderer per chunk of 16), with their truth; on an error no frame of this run is left.
fn render_frames(
    spec: &SequenceOptions,
    delivered: &[synth::FrameSample],
    frames_dir: &Path,
) -> Result<Vec<TruthRow>, CliError> {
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
    match rendered {
        Ok(t) => Ok(t),
        Err(e) => {
            // No half sequence is left behind: the frames of this run go with it.
            for s in delivered {
                let _ = std::fs::remove_file(frame_path(s.frame));
            }
            Err(e)
        }
    }
}
