//! The host's CPU work per 1 kHz laser sample, without the waiting: decode a telemetry frame,
//! run the fault detectors, update the PID, encode the command. The real-time figures (latency,
//! jitter) are whole runs: `benches/rig/latency.sh`.

use criterion::{Criterion, criterion_group, criterion_main};
use ipmc_control::Controller;
use ipmc_control::pid::Pid;
use ipmc_plant::IpmcModel;
use ipmc_plant::sensors::DriveCircuit;
use ipmc_rig::drive::Reading;
use ipmc_rig::faults::{FaultMonitor, FaultOptions};
use ipmc_rig::protocol::{Decoder, MAX_FRAME, Message, Telemetry};
use std::hint::black_box;
use std::time::Instant;

fn host_step(c: &mut Criterion) {
    let mut frame = [0u8; MAX_FRAME];
    let t = Telemetry {
        seq: 7,
        t_us: 7000,
        applied_mv: 1200,
        current_ua: 5200,
        laser_adc: 700,
        ..Telemetry::default()
    };
    let n = Message::Telemetry(t).encode(&mut frame);
    let mut decoder = Decoder::new();
    let mut monitor = FaultMonitor::new(
        FaultOptions::default(),
        DriveCircuit::default(),
        &IpmcModel::default(),
        1e-3,
        1000.0,
    )
    .unwrap();
    let mut pid = Pid::paper(0.010, 3.16, 0.0, 1e-3).unwrap();
    let mut out = [0u8; MAX_FRAME];
    let arrival = Instant::now();
    let mut k = 0u64;
    c.bench_function("rig_host_step_1khz", |b| {
        b.iter(|| {
            k += 1;
            let mut u = 0.0;
            for m in decoder.feed(black_box(&frame[..n])) {
                if let Ok(Message::Telemetry(t)) = m {
                    let r = Reading {
                        telemetry: t,
                        arrival,
                    };
                    let tk = k as f64 * 1e-3;
                    black_box(monitor.on_reading(tk, &r));
                    let spot_mm = f64::from(t.laser_adc) * 20.0 / 4095.0 - 10.0;
                    black_box(monitor.on_tip(tk, spot_mm));
                    u = pid.update(2.0, spot_mm * 1e-3);
                }
            }
            let cmd = Message::SetVoltage {
                seq: k as u16,
                mv: (u * 1e3) as i16,
            };
            black_box(cmd.encode(&mut out))
        })
    });
}

criterion_group!(benches, host_step);
criterion_main!(benches);
