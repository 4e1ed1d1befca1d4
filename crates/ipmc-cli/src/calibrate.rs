//! `ipmc calibrate`: the camera from checkerboard images (Zhang's method).

use std::path::PathBuf;

use ipmc::vision::calib::{self, Checkerboard};
use ipmc::vision::source::{FrameSource, ImageSequence};

use crate::CliError;
use crate::files::is_image_path;
use crate::files::{check_out_path, same_file};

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

pub(crate) fn run(args: &CalibrateArgs) -> Result<(), CliError> {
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
