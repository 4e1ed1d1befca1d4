//! The virtual experiment: the paper's §4.2 with the real tracker in the loop.
//!
//! ```sh
//! cargo run --release -p ipmc-paper --example virtual_experiment
//! ```
//!
//! The calibrated relaxing strip at 1 kHz, filmed at 60 fps by the renderer, measured by the
//! tracker one frame late; the paper's PID (its gains for the camera loop) runs once per frame
//! and holds its ±3 V command in between. Beside it: the same gains with the true tip at the
//! frame rate (what the tuning saw), and the laser read every millisecond. `ipmc reproduce`
//! runs this with Taguchi-tuned gains and draws it (Figs. 15–18).

use ipmc_control::closed_loop::{Sensor, run};
use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, hold_time};
use ipmc_control::pid::Pid;
use ipmc_paper::experiment::{CameraSensor, ExperimentOptions};
use ipmc_plant::IpmcModel;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // τr calibrated so that the simulated PID holds 12.3 s (see `ipmc reproduce`).
    let strip = IpmcModel::builder().tau_r_s(4.64).build()?;
    let config = ExperimentOptions::builder(strip).build()?;
    let ts = 1.0 / config.fps();
    // The camera loop's gains from `ipmc reproduce` (Taguchi, hold-time cost, one frame late).
    let (kp, ki, kd) = (0.013, 3.53, 0.0008);
    let r = config.reference_mm(5.0, 20.0);
    let started = std::time::Instant::now();
    let mut camera = CameraSensor::learn(&config)?;
    println!(
        "route learnt in {:.0} ms",
        started.elapsed().as_secs_f64() * 1e3
    );
    let mut model = config.model_camera()?;
    let sensors: [(&str, &mut dyn Sensor); 2] = [
        ("camera + tracker, 60 fps, 1 frame late", &mut camera),
        ("true tip at 60 fps, 1 frame late", &mut model),
    ];
    for (label, sensor) in sensors {
        let mut pid = Pid::builder(ts).gains(kp, ki, kd).build()?;
        let t0 = std::time::Instant::now();
        let trace = run(
            &mut config.plant()?,
            &mut pid,
            sensor,
            &r,
            &config.loop_config()?,
        )?;
        let h = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S);
        println!(
            "{label:<40} hold {:>6} s, saturation at {:>6} s; {} frames, {} missed ({:.2} s)",
            h.hold_time_s.map_or("—".into(), |t| format!("{t:.2}")),
            h.saturation_time_s
                .map_or("never".into(), |t| format!("{t:.2}")),
            trace.measurements,
            trace.missed,
            t0.elapsed().as_secs_f64()
        );
    }
    println!(
        "camera: {:?} (the paper, Fig. 16: the PID with camera feedback holds 12.2 s)",
        camera.counts()
    );
    Ok(())
}
