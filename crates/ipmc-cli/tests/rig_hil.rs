//! The PID holding a 5 mm step for 10 s on the emulated rig, across processes, compared with
//! `simulate` on the same plant and gains.

mod rig;

use ipmc::control::closed_loop::{LoopOptions, ModelSensor, run as simulate_with};
use ipmc::control::pid::Pid;
use ipmc::plant::IpmcModel;

#[test]
fn pid_step_on_the_emulated_rig_matches_the_simulation() {
    let dir = rig::scratch("pid-step");
    let emulator = rig::emulate(&dir, &[]);
    let (out, s) = rig::run(&dir, &["--reference", "step:5", "--duration", "10"]);
    let report = rig::finish(emulator);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(s["stop"]["reason"], "completed", "{s}");
    // 60 fps: no frame lost by the tracker, 0 V confirmed at the end. What the host's own
    // scheduling decides (frames the emulator's renderer skips when it falls behind, a
    // deadline missed, a frame dropped for lateness, the latency's tail) is measured by
    // `cargo bench` (rig benches), not asserted here; here it has a stated margin for a
    // loaded machine (measured: 538 of 600 frames with two builds and `stress --cpu 2`
    // beside it): 75 % of the frames, 2 % of them late or dropped, the p99 latency within a
    // frame period.
    let frames = s["frames"].as_u64().unwrap();
    assert!(frames >= 450, "{s}");
    assert_eq!(s["lost_frames"], 0, "{s}");
    assert!(s["deadline_misses"].as_u64().unwrap() * 50 <= frames, "{s}");
    assert!(s["dropped_frames"].as_u64().unwrap() * 50 <= frames, "{s}");
    assert!(s["latency_ms"]["p99"].as_f64().unwrap() < 16.7, "{s}");
    assert_eq!(s["final_applied_v"], 0.0, "{s}");
    assert_eq!(report["faults"].as_array().unwrap().len(), 0);

    // The same strip, gains and camera rate in simulation (the camera's reading taken at the
    // frame, no delay: the rig commands within a millisecond of each frame's arrival).
    let plant_ts = 1e-3;
    let mut plant = IpmcModel::default()
        .discretize(plant_ts)
        .unwrap()
        .simulator();
    let mut pid = Pid::paper(0.013, 3.53, 0.0008, 1.0 / 60.0).unwrap();
    let mut camera = ModelSensor::builder().rate_hz(60.0).build().unwrap();
    let r = vec![5.0; 10_000];
    let trace = simulate_with(
        &mut plant,
        &mut pid,
        &mut camera,
        &r,
        &LoopOptions::new(plant_ts).unwrap(),
    )
    .unwrap();

    let rows = rig::log(&dir);
    let num = |row: &std::collections::HashMap<String, String>, c: &str| -> f64 {
        row[c].parse().unwrap()
    };
    let mut sq = 0.0;
    let mut n = 0;
    let mut worst: f64 = 0.0;
    for row in rows.iter().filter(|r| r["status"] == "ok") {
        let t = num(row, "t_s");
        let k = ((t / plant_ts).round() as usize).min(trace.y.len() - 1);
        let d = num(row, "tip_mm") - trace.y[k];
        sq += d * d;
        n += 1;
        if t > 1.0 {
            worst = worst.max(d.abs());
        }
    }
    let rms = (sq / n as f64).sqrt();
    let last = rows.iter().rev().find(|r| r["status"] == "ok").unwrap();
    let u_rig = num(last, "u_cmd");
    let u_sim = trace.u[trace.u.len() - 1];
    eprintln!(
        "rig vs simulate: tip RMS {rms:.4} mm, worst after 1 s {worst:.4} mm; final u {u_rig:.4} vs {u_sim:.4} V"
    );
    // Within: 0.15 mm RMS over the run (1.5 camera pixels; the rig's frames arrive with
    // ±2 ms jitter and its strip starts from the learning sinusoid's residue), 0.1 mm after
    // the first second, and the final voltage within 5 % (measured: 0.02–0.05 mm RMS, 2 %; the
    // strip carries some relaxation from the learning sinusoid into the run).
    // With a stated margin for a loaded machine, whose emulator skips frames (measured under
    // `stress --cpu 2` beside a build: 0.16–0.17 mm RMS, 0.11–0.12 mm worst).
    assert!(rms < 0.2, "tip RMS {rms} mm");
    assert!(worst < 0.15, "worst {worst} mm");
    assert!(
        (u_rig - u_sim).abs() < 0.05 * u_sim.abs(),
        "{u_rig} vs {u_sim}"
    );
    // The hold as simulate measures it. In the paper's ±2 % band (±0.1 mm, one camera pixel)
    // the overshoot's tail hovers at the band's edge, so a 0.02 mm difference moves the
    // settling instant by a few tenths of a second (measured: rig 1.05 s, simulation 0.74 s);
    // in a ±5 % band the two settle within 0.1 s of each other. Both hold to the end.
    use ipmc::control::metrics::{Band, DEFAULT_DWELL_S, hold_time};
    let sim_hold = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S);
    let settled = s["hold"]["settled_at_s"].as_f64().unwrap();
    eprintln!(
        "settled in ±2 %: rig {settled} s, simulation {:?}",
        sim_hold.settled_at_s
    );
    // On a loaded machine the emulator's renderer skips frames and the loop sees fewer: a
    // stated margin of 0.5 s here and 0.3 s in the ±5 % band (measured idle: 0.3 s and under
    // 0.1 s; with two builds and `stress --cpu 2` beside it: 0.35 s and 0.2 s).
    assert!(
        (settled - sim_hold.settled_at_s.unwrap()).abs() < 0.5,
        "{settled} vs {:?}",
        sim_hold.settled_at_s
    );
    assert_eq!(s["hold"]["held_to_end"], true);
    assert!(sim_hold.held_to_end);
    let wide = Band::percent(5.0).unwrap();
    let sim_wide = hold_time(&trace, wide, DEFAULT_DWELL_S)
        .settled_at_s
        .unwrap();
    let rig_e: Vec<f64> = rows
        .iter()
        .filter(|r| r["status"] == "ok")
        .map(|r| num(r, "e"))
        .collect();
    let n = rig_e.len();
    let rig_trace = ipmc::control::closed_loop::Trace::of_errors(
        1.0 / 60.0,
        vec![5.0; n],
        rig_e,
        vec![false; n],
    );
    let rig_wide = hold_time(&rig_trace, wide, DEFAULT_DWELL_S)
        .settled_at_s
        .unwrap();
    eprintln!("settled in ±5 %: rig {rig_wide} s, simulation {sim_wide} s");
    assert!(
        (rig_wide - sim_wide).abs() < 0.3,
        "{rig_wide} vs {sim_wide}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
