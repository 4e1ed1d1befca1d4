//! The paper's camera measurement on rendered footage: accuracy against the exact truth, the
//! small-region search against the full-frame search, and the hard scene.
//!
//! ```sh
//! cargo run --release --example camera_tracking
//! ```
//!
//! Prints a paper-vs-ours table and writes annotated frames (route, regions, the window
//! searched, the feature edges, the tip) to `target/camera_tracking/`.

use std::path::Path;
use std::time::Instant;

use image::{GrayImage, RgbImage};
use ipmc::vision::Result;
use ipmc::vision::overlay::draw_overlay;
use ipmc::vision::route::{RouteLearner, RouteOptions};
use ipmc::vision::synth::{FrameSample, Renderer, SequenceOptions, TruthTip, simulate_sequence};
use ipmc::vision::tracker::{SearchMode, Status, Tracker, TrackerOptions};

/// One rendered recording held in memory (decoding is not what is measured here).
struct Footage {
    frames: Vec<GrayImage>,
    samples: Vec<FrameSample>,
    truth: Vec<TruthTip>,
}

fn render(spec: &SequenceOptions) -> Result<Footage> {
    let samples: Vec<FrameSample> = simulate_sequence(spec)?
        .into_iter()
        .filter(|s| !s.dropped)
        .collect();
    let mut renderer = Renderer::new(spec.scene().clone())?;
    let (mut frames, mut truth) = (Vec::new(), Vec::new());
    for s in &samples {
        let (img, t) = renderer.render(s.frame, s.tip_lateral_mm)?;
        frames.push(img);
        truth.push(t);
    }
    Ok(Footage {
        frames,
        samples,
        truth,
    })
}

struct Run {
    rms_x: f64,
    rms_y: f64,
    ok: usize,
    not_ok: usize,
    median_us: f64,
}

fn track(f: &Footage, search: SearchMode, overlay_dir: Option<&Path>) -> Result<Run> {
    // Learn from the first 1.5 s (the 0.5 Hz sine has swept its range by then).
    let mut learner = RouteLearner::new(RouteOptions::default())?;
    for frame in f.frames.iter().take(90) {
        learner.push(frame)?;
    }
    let route = learner.finish(&mut &f.frames[..90.min(f.frames.len())])?;
    let config = TrackerOptions::builder().search(search).build()?;
    let mut tracker = Tracker::new(route, config)?;
    let (mut sx, mut sy, mut ok, mut not_ok) = (0.0, 0.0, 0usize, 0usize);
    let mut times = Vec::with_capacity(f.frames.len());
    let mut rgb = RgbImage::new(1, 1);
    for (i, ((frame, s), t)) in f.frames.iter().zip(&f.samples).zip(&f.truth).enumerate() {
        let t0 = Instant::now();
        let m = tracker.track(frame, s.t_s, Some(s.current_ma));
        times.push(t0.elapsed().as_secs_f64());
        if m.status == Status::Ok {
            sx += (m.x_px - t.x_px).powi(2);
            sy += (m.y_px - t.y_px).powi(2);
            ok += 1;
        } else {
            not_ok += 1;
        }
        if let Some(dir) = overlay_dir
            && (i % 60 == 30 || (m.status != Status::Ok && not_ok <= 3))
        {
            draw_overlay(frame, tracker.route(), &m, &mut rgb);
            let path = dir.join(format!("frame_{:05}_{}.png", s.frame, m.status));
            if let Err(e) = rgb.save(&path) {
                eprintln!("camera_tracking: {}: {e}", path.display());
            }
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(Run {
        rms_x: (sx / ok.max(1) as f64).sqrt(),
        rms_y: (sy / ok.max(1) as f64).sqrt(),
        ok,
        not_ok,
        median_us: 1e6 * times[times.len() / 2],
    })
}

fn main() -> Result<()> {
    let out = Path::new("target/camera_tracking");
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!("camera_tracking: {}: {e}", out.display());
    }
    eprintln!("camera_tracking: rendering 10 s of the default scene and of the hard scene…");
    let default = render(&SequenceOptions::default())?;
    let hard = render(&SequenceOptions::hard())?;
    let small = track(&default, SearchMode::Small, Some(out))?;
    let full = track(&default, SearchMode::Full, None)?;
    let hard_small = track(&hard, SearchMode::Small, Some(out))?;
    let mm_per_px = SequenceOptions::default().scene().mm_per_px();

    println!("| paper | ours (default scene, σ = 4 grey levels, 600 frames) |");
    println!("|---|---|");
    println!(
        "| 1 px accuracy (±0.09 mm) | tip x RMS {:.3} px ({:.4} mm), y RMS {:.3} px; {} of {} frames measured |",
        small.rms_x,
        small.rms_x * mm_per_px,
        small.rms_y,
        small.ok,
        small.ok + small.not_ok
    );
    println!(
        "| small regions 17 % faster than the full frame | {:.1} µs vs {:.1} µs per frame: {:.1}× faster ({:.0} % less time) |",
        small.median_us,
        full.median_us,
        full.median_us / small.median_us,
        100.0 * (1.0 - small.median_us / full.median_us)
    );
    println!(
        "| (full-frame search, same detector) | x RMS {:.3} px, y RMS {:.3} px |",
        full.rms_x, full.rms_y
    );
    println!(
        "| (hard scene: bubble, flicker, dropped frames, jump) | x RMS {:.3} px over {} measured frames; {} marked predicted/lost |",
        hard_small.rms_x, hard_small.ok, hard_small.not_ok
    );
    eprintln!("camera_tracking: annotated frames in {}", out.display());
    Ok(())
}
