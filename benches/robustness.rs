//! The robustness matrix of issue 11: every cell of `ipmc::vision::robustness` — the tuning
//! cells, then the held-out cells, reported apart — tracked with small-region and with
//! full-frame search, and, when OpenCV is installed, the OpenCV peer
//! (`benches/peers/tracking_peer.py`, its `plain` variant) on the same frames in the same run.
//!
//! ```sh
//! cargo bench --bench robustness                 # every cell
//! cargo bench --bench robustness -- microscope   # the cells whose name contains a word
//! cargo bench --bench robustness -- --no-peer    # without the OpenCV peer
//! ```
//!
//! Stdout is a markdown table per set; progress goes to stderr. Accuracy columns are the
//! small-region run's (errors against the renderer's truth over rows marked `ok` on frames
//! the truth does not mark occluded; across/along the strip's rest axis); "full" repeats its
//! lost count and largest error. Times are per frame, processing only (rendering, learning
//! and decoding excluded), one thread: the median and, in brackets, the 95th percentile.
//! For the peer, each cell's frames are written as PNG to a temporary directory with
//! `truth.csv` and `scene.json` (rendering and writing not timed) and the script runs once
//! over them (`--passes 1`, decoding not timed); its RMS is over the frames where it found a
//! tip (`missing` counts the others).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use image::GrayImage;
use ipmc::vision::robustness::{
    Cell, CellFrames, CellReport, held_out_cells, run_cell, tuning_cells,
};
use ipmc::vision::source::FrameSource;
use ipmc::vision::synth::{SCENE_JSON, SceneDescription, TruthRow, write_truth_csv};
use ipmc::vision::tracker::SearchMode;

/// What the OpenCV peer reported for one cell.
struct PeerRow {
    rms_x_px: f64,
    rms_y_px: f64,
    max_err_px: f64,
    missing: u64,
    median_ms: f64,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let filter: Vec<&str> = args
        .iter()
        .filter(|a| !a.starts_with("--"))
        .map(String::as_str)
        .collect();
    let peer = !args.iter().any(|a| a == "--no-peer") && opencv_available();
    let started = Instant::now();
    println!("# Robustness matrix (issue 11)\n");
    println!(
        "Machine: {} ({} logical CPUs, load average {} at the start); small = small-region \
         search, full = full frame; ms per frame = median [p95], processing only, one \
         thread.\n",
        cpu_model(),
        std::thread::available_parallelism().map_or(0, usize::from),
        load_average()
    );
    if !peer {
        println!(
            "The OpenCV peer columns are empty: `python3 -c 'import cv2'` failed (or \
             --no-peer); `pip install opencv-python-headless numpy` to add them.\n"
        );
    }
    for (title, cells) in [
        ("Tuning cells", tuning_cells()),
        (
            "Held-out cells (not looked at while tuning)",
            held_out_cells(),
        ),
    ] {
        let cells: Vec<Cell> = cells
            .into_iter()
            .filter(|c| filter.is_empty() || filter.iter().any(|f| c.name.contains(f)))
            .collect();
        if cells.is_empty() {
            continue;
        }
        println!("## {title}\n");
        println!(
            "| cell | frames | x RMS px | y RMS px | across RMS px | along RMS px | max ok err px \
             | lost (unoccluded) | predicted | full: lost, max ok err px | ms/frame small \
             | ms/frame full | OpenCV x/y RMS px | OpenCV max px (missing) | OpenCV ms/frame |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for cell in &cells {
            eprintln!(
                "robustness: {} ({}x{}, {} fps, {} s)",
                cell.name,
                cell.scene.width_px(),
                cell.scene.height_px(),
                cell.spec.fps(),
                cell.spec.duration_s()
            );
            let small = run_cell(cell, SearchMode::Small);
            let full = run_cell(cell, SearchMode::Full);
            let peer_row = if peer {
                match run_peer(cell) {
                    Ok(p) => Some(p),
                    Err(e) => {
                        eprintln!("robustness: {}: peer failed: {e}", cell.name);
                        None
                    }
                }
            } else {
                None
            };
            println!("{}", row(cell, &small, &full, peer_row.as_ref()));
        }
        println!();
    }
    eprintln!(
        "robustness: done in {:.0} s",
        started.elapsed().as_secs_f64()
    );
}

fn row(
    cell: &Cell,
    small: &ipmc::vision::Result<CellReport>,
    full: &ipmc::vision::Result<CellReport>,
    peer: Option<&PeerRow>,
) -> String {
    let peer_cells = match peer {
        Some(p) => format!(
            "{:.3} / {:.3} | {:.2} ({}) | {:.2}",
            p.rms_x_px, p.rms_y_px, p.max_err_px, p.missing, p.median_ms
        ),
        None => "– | – | –".to_string(),
    };
    let full_cells = match full {
        Ok(f) => (
            format!("{}, {:.2}", f.lost, f.max_ok_err_px),
            format!("{:.3} [{:.3}]", f.ms_per_frame_median, f.ms_per_frame_p95),
        ),
        Err(e) => (format!("failed: {e}"), "–".to_string()),
    };
    match small {
        Ok(r) => format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {} ({}) | {} | {} | {:.3} [{:.3}] | {} | {} |",
            cell.name,
            r.frames,
            r.x_rms_px,
            r.y_rms_px,
            r.across_rms_px,
            r.along_rms_px,
            r.max_ok_err_px,
            r.lost,
            r.lost_unoccluded,
            r.predicted,
            full_cells.0,
            r.ms_per_frame_median,
            r.ms_per_frame_p95,
            full_cells.1,
            peer_cells
        ),
        Err(e) => format!(
            "| {} | failed: {e} | | | | | | | | {} | | {} | {} |",
            cell.name, full_cells.0, full_cells.1, peer_cells
        ),
    }
}

fn opencv_available() -> bool {
    Command::new("python3")
        .args(["-c", "import cv2, numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Writes the cell's frames, truth and scene description to a temporary directory and runs
/// the OpenCV peer on them.
fn run_peer(cell: &Cell) -> Result<PeerRow, String> {
    let dir = std::env::temp_dir().join(format!(
        "ipmc-robustness-{}-{}",
        std::process::id(),
        cell.name
    ));
    let result = write_scene(cell, &dir).and_then(|()| peer_on(&dir));
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn write_scene(cell: &Cell, dir: &Path) -> Result<(), String> {
    let frames_dir = dir.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| format!("{}: {e}", frames_dir.display()))?;
    let mut source = CellFrames::new(cell).map_err(|e| e.to_string())?;
    let truth = source.truth().map_err(|e| e.to_string())?;
    let rows: Vec<TruthRow> = source
        .samples()
        .iter()
        .zip(&truth)
        .map(|(s, t)| TruthRow::new(s.frame, s.t_s, t))
        .collect();
    let numbers: Vec<usize> = source.samples().iter().map(|s| s.frame).collect();
    let mut frame = GrayImage::new(1, 1);
    while let Some(i) = source
        .read_next_into(&mut frame)
        .map_err(|e| e.to_string())?
    {
        let path: PathBuf = frames_dir.join(format!("frame_{:05}.png", numbers[i]));
        frame
            .save(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    write_truth_csv(dir.join("truth.csv"), &rows).map_err(|e| e.to_string())?;
    SceneDescription::new(&cell.spec)
        .and_then(|d| d.save_json(dir.join(SCENE_JSON)))
        .map_err(|e| e.to_string())
}

fn peer_on(dir: &Path) -> Result<PeerRow, String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/peers/tracking_peer.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg("--scene")
        .arg(dir)
        .args(["--variant", "plain", "--passes", "1"])
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().next().ok_or("the peer printed nothing")?;
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let num = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    Ok(PeerRow {
        rms_x_px: num("rms_x_px"),
        rms_y_px: num("rms_y_px"),
        max_err_px: num("max_err_px"),
        missing: v["frames_missing"].as_u64().unwrap_or(0),
        median_ms: num("median_ms_per_frame"),
    })
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string())
}

/// The 1-minute load average (Linux), for the record: timings on a loaded machine are slower.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".to_string())
}
