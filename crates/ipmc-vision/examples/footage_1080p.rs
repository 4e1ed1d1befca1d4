//! Writes 1920×1080 footage of the strip for measuring decoding, streaming and memory:
//! a directory of PNG frames, or a YUV4MPEG2 (`Cmono`) stream of any length.
//!
//! ```sh
//! # 480 PNG frames (8 s at 60 fps) into DIR/frame_00000.png …
//! cargo run --release -p ipmc-vision --example footage_1080p -- png DIR 480
//! # 36000 frames (10 min at 60 fps) as Y4M, to a file or to stdout (`-`)
//! cargo run --release -p ipmc-vision --example footage_1080p -- y4m clip.y4m 36000
//! ```
//!
//! The scene: the default strip at 0.03 mm/px (833 px long, ≈ 7 px thick) hanging from
//! (960, 70), σ = 4 noise, swinging ±6 mm as a 0.5 Hz sine (no plant, so the motion repeats
//! exactly). One period (120 frames) is rendered once and repeated, so a stream of any length
//! costs the writer no more rendering, and the tracker sees a continuous motion.

use std::io::Write;
use std::path::Path;

use image::GrayImage;
use ipmc_vision::synth::{Renderer, Scene};

/// Frames in one period of the 0.5 Hz swing at 60 fps.
const PERIOD_FRAMES: usize = 120;

/// Peak tip displacement (mm).
const AMPLITUDE_MM: f64 = 6.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [kind, out, n] = args.as_slice() else {
        return Err("usage: footage_1080p png|y4m OUT FRAMES (OUT `-` for stdout with y4m)".into());
    };
    let n: usize = n.parse()?;
    let scene = Scene::builder()
        .width_px(1920)
        .height_px(1080)
        .mm_per_px(0.03)
        .clamp_px([960.0, 70.0])
        .build()?;
    let period = render_period(&scene)?;
    match kind.as_str() {
        "png" => {
            let dir = Path::new(out);
            std::fs::create_dir_all(dir)?;
            // Encoding is the slow part: spread it over the cores.
            let threads = std::thread::available_parallelism().map_or(1, usize::from);
            std::thread::scope(|s| -> Result<(), String> {
                let workers: Vec<_> = (0..threads)
                    .map(|k| {
                        let period = &period;
                        s.spawn(move || -> Result<(), String> {
                            for i in (k..n).step_by(threads) {
                                let path = dir.join(format!("frame_{i:05}.png"));
                                period[i % PERIOD_FRAMES]
                                    .save(&path)
                                    .map_err(|e| format!("{}: {e}", path.display()))?;
                            }
                            Ok(())
                        })
                    })
                    .collect();
                workers
                    .into_iter()
                    .try_for_each(|w| w.join().map_err(|_| "a writer panicked".to_owned())?)
            })?;
        }
        "y4m" => {
            let sink: Box<dyn Write> = if out == "-" {
                Box::new(std::io::stdout().lock())
            } else {
                Box::new(std::fs::File::create(out)?)
            };
            let mut sink = std::io::BufWriter::with_capacity(1 << 22, sink);
            writeln!(sink, "YUV4MPEG2 W1920 H1080 F60:1 Ip A1:1 Cmono")?;
            for i in 0..n {
                sink.write_all(b"FRAME\n")?;
                sink.write_all(period[i % PERIOD_FRAMES].as_raw())?;
            }
            sink.flush()?;
        }
        other => return Err(format!("unknown kind {other:?}: png or y4m").into()),
    }
    eprintln!("footage_1080p: wrote {n} frames of 1920x1080 to {out}");
    Ok(())
}

/// One period of the swing, rendered on every core.
fn render_period(scene: &Scene) -> Result<Vec<GrayImage>, Box<dyn std::error::Error>> {
    let renderer = Renderer::new(scene.clone())?;
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    let mut frames = vec![GrayImage::new(1, 1); PERIOD_FRAMES];
    std::thread::scope(|s| -> ipmc_vision::Result<()> {
        let chunk = PERIOD_FRAMES.div_ceil(threads);
        let workers: Vec<_> = frames
            .chunks_mut(chunk)
            .enumerate()
            .map(|(c, out)| {
                let mut r = renderer.clone();
                s.spawn(move || -> ipmc_vision::Result<()> {
                    for (j, img) in out.iter_mut().enumerate() {
                        let i = c * chunk + j;
                        let phase = std::f64::consts::TAU * i as f64 / PERIOD_FRAMES as f64;
                        r.render_into(i, AMPLITUDE_MM * phase.sin(), img)?;
                    }
                    Ok(())
                })
            })
            .collect();
        for w in workers {
            w.join().expect("a renderer panicked")?;
        }
        Ok(())
    })?;
    Ok(frames)
}
