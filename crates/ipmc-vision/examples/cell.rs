//! Runs cells of the robustness matrix by name (all of them when none is named) and prints
//! each one's report: the way to look at one cell while working on the tracker.
//!
//! ```sh
//! cargo run --release -p ipmc-vision --example cell -- microscope ho-microscope-left
//! ```
use ipmc_vision::robustness::{held_out_cells, run_cell, tuning_cells};
use ipmc_vision::tracker::SearchMode;

fn main() {
    let names: Vec<String> = std::env::args().skip(1).collect();
    let full = std::env::var("FULL").is_ok_and(|v| v == "1");
    let search = if full {
        SearchMode::Full
    } else {
        SearchMode::Small
    };
    for cell in tuning_cells().into_iter().chain(held_out_cells()) {
        if !names.is_empty() && !names.iter().any(|n| n == cell.name) {
            continue;
        }
        match run_cell(&cell, search) {
            Ok(r) => println!(
                "{:24} frames {:4} ok {:4} pred {:3} lost {:3} (unocc {:3})  across {:.3} along {:.3} max_ok {:.2} px  {:.3} ms",
                r.name,
                r.frames,
                r.ok,
                r.predicted,
                r.lost,
                r.lost_unoccluded,
                r.across_rms_px,
                r.along_rms_px,
                r.max_ok_err_px,
                r.ms_per_frame_median
            ),
            Err(e) => println!("{:24} error: {e}", cell.name),
        }
    }
}
