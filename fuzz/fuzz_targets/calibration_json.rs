//! The calibration file (`ipmc track --calibration`): a calibration that loads maps the
//! image centre to a finite point of the plane at a finite positive scale; anything else is
//! a typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;

#[path = "scratch.rs"]
mod scratch;

fuzz_target!(|data: &[u8]| {
    thread_local! {
        static PATH: std::path::PathBuf = scratch::scratch_dir("calib").join("calib.json");
    }
    PATH.with(|path| {
        std::fs::write(path, data).expect("write");
        if let Ok(c) = ipmc_vision::calib::Calibration::load_json(path) {
            let centre = [c.camera.cx, c.camera.cy];
            let p = c.plane_mm(centre);
            assert!(p.iter().all(|v| v.is_finite()), "{p:?}");
            let s = c.mm_per_px_at(centre);
            assert!(s.is_finite() && s > 0.0, "{s}");
        }
    });
});
