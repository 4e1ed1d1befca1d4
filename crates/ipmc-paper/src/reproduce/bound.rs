//! Beyond the paper: the hold-time bound and the MPC.

use ipmc_control::bound::{HoldProblem, hold_bound};
use ipmc_control::closed_loop::{LoopOptions, run as run_loop, simulate};
use ipmc_control::metrics::{Band, held_in_band_s};
use ipmc_plant::{Num, TransferFunction};

use super::report::Row;
use super::sim::{hold_s, measured_mm};
use super::{Context, R_MM, Rig};
use crate::Result;
use crate::figure::{Figure, Panel, Series};

/// Beyond the paper: the longest any controller can hold, and an MPC that gets there.
pub(super) fn bound_and_mpc(cx: &mut Context) -> Result<Vec<Row>> {
    let Rig {
        config,
        mut camera,
        plant_c,
    } = cx
        .experiment
        .take()
        .expect("the experiment step runs before the bound");
    let fps = config.fps();
    let ts_c = 1.0 / fps;
    let loop_x = config.loop_config()?;
    let mut rows = Vec::new();
    // 5. Beyond the paper: the longest any controller can hold, and an MPC that gets there.
    let band = Band::PAPER;
    let problem = HoldProblem::builder(plant_c.clone(), R_MM)
        .band(band)
        .build()?;
    let bound_c = hold_bound(&problem)?;
    cx.headline.bound_s = bound_c.bound_s.unwrap_or(0.0);
    let mut mpc = ipmc_control::mpc::Mpc::builder(plant_c.clone())
        .band(band)
        .build()?;
    let r_mpc = vec![R_MM; ((cx.headline.bound_s + 3.0) * fps) as usize];
    let mpc_model = simulate(
        &mut plant_c.simulator(),
        &mut mpc,
        &r_mpc,
        &LoopOptions::new(ts_c)?,
    )?;
    cx.headline.mpc_hold_s = held_in_band_s(&mpc_model, band, problem.settle_s());
    // With the camera: one frame late, and aiming 20 % inside the band (the tracker's noise
    // and the delay would otherwise step out of it at the edge).
    let mut mpc_cam = ipmc_control::mpc::Mpc::builder(plant_c.clone())
        .band(band)
        .latency_samples(config.delay_frames())
        .margin(0.2)
        .build()?;
    camera.rezero();
    let mpc_run_s = r_mpc.len() as f64 / fps;
    let r_mpc_exp = config.reference_mm(R_MM, mpc_run_s);
    let mpc_run = run_loop(
        &mut config.plant()?,
        &mut mpc_cam,
        &mut camera,
        &r_mpc_exp,
        &loop_x,
    )?;
    // With the camera the loop acts at frame instants, one frame late: measured like the
    // paper's holds (settled ≥ 1 s, first exit), as the PID's row above.
    cx.headline.camera_mpc_hold_s = hold_s(&mpc_run, mpc_run_s);
    cx.out.trace(
        "mpc_camera_step",
        "MPC step with camera feedback at 60 fps, ±3 V",
        &mpc_run,
        Some(&measured_mm(&mpc_run)),
    )?;
    let pid_bound_style = cx.headline.camera_pid_hold_s;
    rows.push(Row {
        quantity: "longest possible hold (the bound, beyond the paper)".into(),
        paper: "— (PID 12.3 s, MRAC 13.8 s)".into(),
        ours: format!(
            "T* = {:.2} s for r = {} mm {band}, ±{} V, output free for {} s (the calibrated strip at {} fps; {} LPs): no controller can hold longer",
            cx.headline.bound_s,
            Num(R_MM),
            Num(problem.limit_v()),
            Num(problem.settle_s()),
            Num(fps),
            bound_c.solves
        ),
        figure: Some("hold_map".into()),
    });
    rows.push(Row {
        quantity: "MPC hold (beyond the paper)".into(),
        paper: "—".into(),
        ours: format!(
            "{:.2} s on the model ({:.1} % of T*, in the band from {} s as the bound counts), {:.2} s with the camera in the loop (measured as the paper's holds; PID: {:.2} s)",
            cx.headline.mpc_hold_s,
            100.0 * cx.headline.mpc_hold_s / cx.headline.bound_s.max(1e-9),
            Num(problem.settle_s()),
            cx.headline.camera_mpc_hold_s,
            pid_bound_style
        ),
        figure: Some("mpc_camera_step".into()),
    });
    hold_map(cx, &plant_c, pid_bound_style)?;

    Ok(rows)
}

/// The hold map: T* over setpoints and bands, with the PID's and the MPC's camera holds at
/// 5 mm beside it.
fn hold_map(cx: &mut Context, plant_c: &TransferFunction, pid_hold_s: f64) -> Result<()> {
    // The hold map: T* over setpoints and bands.
    let setpoints: Vec<f64> = if cx.quick {
        vec![2.0, 4.0, 5.0, 6.0, 8.0]
    } else {
        (2..=16).map(|k| 0.5 * k as f64).collect()
    };
    let mut fig = Panel::new("longest hold T* (s)");
    let mut cols: Vec<(String, Vec<f64>)> = Vec::new();
    for pct in [1.0, 2.0, 5.0] {
        let mut t = Vec::new();
        for &r in &setpoints {
            let b = hold_bound(
                &HoldProblem::builder(plant_c.clone(), r)
                    .band(Band::percent(pct)?)
                    .build()?,
            )?;
            t.push(b.bound_s.unwrap_or(f64::NAN));
        }
        fig = fig.series(Series::new(
            format!("T*, ±{pct} %"),
            setpoints.clone(),
            t.clone(),
        ));
        cols.push((format!("bound_s_{pct}pct"), t));
    }
    fig = fig
        .series(Series::new(
            "PID (camera), 5 mm",
            vec![R_MM],
            vec![pid_hold_s],
        ))
        .series(Series::new(
            "MPC (camera), 5 mm",
            vec![R_MM],
            vec![cx.headline.camera_mpc_hold_s],
        ));
    cx.out.figure(
        "hold_map",
        &Figure::new(
            "Hold-time map: the longest any controller keeps r under ±3 V",
            "setpoint r (mm)",
        )
        .panel(fig),
    )?;
    let mut csv_cols: Vec<(&str, &[f64])> = vec![("r_mm", &setpoints)];
    for (name, v) in &cols {
        csv_cols.push((name.as_str(), v.as_slice()));
    }
    cx.out.csv("hold_map", &csv_cols)?;
    Ok(())
}
