//! `signals.csv` and the timestamps file (`ipmc track --signals/--timestamps`): finite,
//! strictly increasing times, or a typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;

#[path = "scratch.rs"]
mod scratch;

fuzz_target!(|data: &[u8]| {
    thread_local! {
        static PATH: std::path::PathBuf = scratch::scratch_dir("csv").join("input.csv");
    }
    PATH.with(|path| {
        std::fs::write(path, data).expect("write");
        if let Ok(s) = ipmc_vision::signals::Signals::read_csv(path) {
            assert!(s.t_s().windows(2).all(|w| w[0] < w[1]));
            assert!(s.t_s().iter().all(|t| t.is_finite()));
            let _ = s.check_frames(path, s.t_s());
        }
        if let Ok(t) = ipmc_vision::source::Timestamps::read_csv_any(path) {
            assert!(t.t_s().windows(2).all(|w| w[0] < w[1]));
            let n = t.len();
            let _ = ipmc_vision::source::read_timestamps_csv(path, n);
            let _ = ipmc_vision::source::read_timestamps_csv(path, n + 1);
        }
    });
});
