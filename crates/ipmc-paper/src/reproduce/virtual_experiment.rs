//! The virtual experiment (Figs. 15–18), and the grey box fitted to its camera recording.

use std::time::Instant;

use ipmc_control::closed_loop::{LoopOptions, ModelSensor, run as run_loop};
use ipmc_control::metrics::summarize;
use ipmc_control::mrac::Mrac;
use ipmc_control::pid::{Pid, PidGains};
use ipmc_control::taguchi::TaguchiSearch;
use ipmc_control::tune::{Cost, tune_pid};
use ipmc_ident::dataset::{Dataset, Recording};
use ipmc_ident::greybox::{FitOptions, GreyBoxOptions, fit_greybox};
use ipmc_ident::oe::{OeOptions, output_error};
use ipmc_ident::{ModelOrders, metrics};
use ipmc_plant::Num;
use ipmc_plant::signals::Signal;

use super::report::Row;
use super::sim::{camera_pid_factors, hold_s, measured_mm};
use super::{Context, R_MM, Rig, TS_S};
use crate::Result;
use crate::experiment::{self, CameraSensor, ExperimentOptions, LaserFeedback};
use crate::figure::{Figure, Panel, Series};

/// The virtual experiment: the tracker in the loop at 60 fps (Figs. 15–18).
pub(super) fn virtual_experiment(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    // 4. The virtual experiment: tracker in the loop at 60 fps (Figs. 15–18).
    let relaxing = cx
        .strip
        .expect("the control step runs before the experiment");
    let gammas = cx.mrac_gammas;
    let iterations = cx.iterations();
    let config = ExperimentOptions::builder(relaxing).build()?;
    cx.assumptions.push(format!(
        "The camera loop runs once per frame ({} fps); its measurements reach the controller {} frame(s) late.",
        Num(config.fps()),
        config.delay_frames()
    ));
    let fps = config.fps();
    let mut camera = CameraSensor::learn(&config)?;
    // Re-tune for the camera loop: the plant seen every frame (ZOH at 1/60 s), one frame late,
    // with the tracker's noise (0.05 px = 0.0045 mm).
    let ts_c = 1.0 / fps;
    let plant_c = relaxing.discretize(ts_c)?;
    let rc = vec![R_MM; (20.0 * fps) as usize];
    let sensor = ModelSensor::builder()
        .latency(config.delay_frames())
        .noise(0.05 * config.scene().mm_per_px(), 7)
        .build()?;
    let loop_c = LoopOptions::builder(ts_c).sensor(sensor).build()?;
    let search = TaguchiSearch::builder().iterations(iterations).build()?;
    let gc = tune_pid(
        &plant_c,
        &rc,
        &loop_c,
        &camera_pid_factors()?,
        Cost::Hold,
        &search,
    )?
    .gains;
    let exp_s = if quick { 14.0 } else { 20.0 };
    let run = CameraRun {
        config: &config,
        loop_x: config.loop_config()?,
        r_exp: config.reference_mm(R_MM, exp_s),
        exp_s,
    };
    rows.push(camera_pid_step(cx, &run, &mut camera, ts_c, gc)?);
    rows.push(laser_mrac_step(cx, &run, gammas)?);
    rows.push(camera_pid_square(&mut cx.out, &run, &mut camera, ts_c, gc)?);
    rows.push(camera_vs_laser(cx, &config, &mut camera)?);
    rows.push(camera_identification(
        cx,
        &config,
        &mut camera,
        &relaxing,
        ts_c,
    )?);
    rows.push(greybox_from_camera(cx, &config, &mut camera)?);

    cx.experiment = Some(Rig {
        config,
        camera,
        plant_c,
    });
    Ok(rows)
}

/// What the closed-loop figures share: the rig, its loop settings and the step they hold.
struct CameraRun<'a> {
    config: &'a ExperimentOptions,
    loop_x: LoopOptions,
    r_exp: Vec<f64>,
    exp_s: f64,
}

/// Fig. 16: the re-tuned PID `gc` holding the step with the camera in the loop.
fn camera_pid_step(
    cx: &mut Context,
    run: &CameraRun<'_>,
    camera: &mut CameraSensor,
    ts_c: f64,
    gc: PidGains,
) -> Result<Row> {
    let (config, loop_x, r_exp, exp_s) = (run.config, &run.loop_x, &run.r_exp, run.exp_s);
    let mut pid = Pid::builder(ts_c).gains(gc.kp, gc.ki, gc.kd).build()?;
    camera.rest();
    let fig16 = run_loop(&mut config.plant()?, &mut pid, camera, r_exp, loop_x)?;
    let fig16_frames = camera.counts();
    cx.headline.camera_pid_hold_s = hold_s(&fig16, exp_s);
    cx.out.trace(
        "fig16_camera_pid_step",
        "Fig. 16: PID step with camera feedback at 60 fps, ±3 V",
        &fig16,
        Some(&measured_mm(&fig16)),
    )?;
    Ok(Row {
        quantity: "PID hold with camera feedback (Fig. 16)".into(),
        paper: "12.2 s".into(),
        ours: format!(
            "{:.2} s (re-tuned for the 60 fps loop, one frame late: kp {:.3}, ki {:.2}, kd {:.4}); {} of {} frames lost",
            cx.headline.camera_pid_hold_s,
            gc.kp,
            gc.ki,
            gc.kd,
            fig16_frames.lost,
            fig16_frames.frames
        ),
        figure: Some("fig16_camera_pid_step".into()),
    })
}

/// Fig. 17: the MRAC holding the laser spot.
fn laser_mrac_step(cx: &mut Context, run: &CameraRun<'_>, gammas: [f64; 4]) -> Result<Row> {
    let (config, loop_x, r_exp, exp_s) = (run.config, &run.loop_x, &run.r_exp, run.exp_s);
    let mut mrac = Mrac::builder(TS_S).gammas(gammas).build()?;
    let mut laser = LaserFeedback::new(config);
    let fig17 = run_loop(&mut config.plant()?, &mut mrac, &mut laser, r_exp, loop_x)?;
    let fig17_measured = measured_mm(&fig17);
    // Held is about what the controller sees: the laser spot's position.
    let mut laser_view = fig17.clone();
    for (e, (r, m)) in laser_view
        .e
        .iter_mut()
        .zip(laser_view.r.iter().zip(&fig17_measured))
    {
        *e = r - m;
    }
    cx.headline.laser_mrac_hold_s = hold_s(&laser_view, exp_s);
    cx.out.trace(
        "fig17_laser_mrac_step",
        "Fig. 17: MRAC step with laser feedback, ±3 V",
        &fig17,
        Some(&fig17_measured),
    )?;
    Ok(Row {
        quantity: "MRAC hold with laser feedback (Fig. 17)".into(),
        paper: "13.5 s".into(),
        ours: format!(
            "{:.2} s holding the laser spot ({} mm from the clamp) at {} mm: the tip is then further out and needs more voltage",
            cx.headline.laser_mrac_hold_s,
            Num(config.laser().beam_axial_mm()),
            Num(R_MM)
        ),
        figure: Some("fig17_laser_mrac_step".into()),
    })
}

/// Fig. 18: the PID `gc` on a 100 mHz square with the camera in the loop.
fn camera_pid_square(
    out: &mut super::out::Out,
    run: &CameraRun<'_>,
    camera: &mut CameraSensor,
    ts_c: f64,
    gc: PidGains,
) -> Result<Row> {
    let (config, loop_x, exp_s) = (run.config, &run.loop_x, run.exp_s);
    let mut pid = Pid::builder(ts_c).gains(gc.kp, gc.ki, gc.kd).build()?;
    camera.rezero();
    let square = Signal::square(0.1, R_MM)?.sample(config.plant_ts_s(), exp_s)?;
    let fig18 = run_loop(&mut config.plant()?, &mut pid, camera, &square, loop_x)?;
    let fig18_frames = camera.counts();
    let s18 = summarize(&fig18);
    out.trace(
        "fig18_camera_pid_square",
        "Fig. 18: PID, 100 mHz square with camera feedback, ±3 V",
        &fig18,
        Some(&measured_mm(&fig18)),
    )?;
    Ok(Row {
        quantity: "PID 100 mHz square with camera feedback (Fig. 18)".into(),
        paper: "tracked, with the camera's delay".into(),
        ours: format!(
            "RMS error {:.2} mm, peak voltage {:.2} V, {} frames lost",
            s18.mse.sqrt(),
            s18.peak_voltage_v,
            fig18_frames.lost
        ),
        figure: Some("fig18_camera_pid_square".into()),
    })
}

/// Fig. 15: the camera and the laser on one open-loop sinusoid.
fn camera_vs_laser(
    cx: &mut Context,
    config: &ExperimentOptions,
    camera: &mut CameraSensor,
) -> Result<Row> {
    // Fig. 15: camera vs laser on a 0.5 V sinusoid (the paper gives no frequency).
    let fig15_hz = 0.5;
    cx.assumptions.push(format!(
        "The laser reads the strip {} mm from the clamp ({:.0} % of its length); Fig. 15's sinusoid is {} Hz.",
        Num(config.laser().beam_axial_mm()),
        100.0 * config.laser().beam_axial_mm() / config.scene().geometry().length_mm(),
        Num(fig15_hz)
    ));
    let film = experiment::film_open_loop(
        config,
        camera,
        &Signal::sine(fig15_hz, 0.5, 0.0)?,
        if cx.quick { 4.0 } else { 10.0 },
    )?;
    let col = |f: fn(&experiment::FilmedFrame) -> f64| film.iter().map(f).collect::<Vec<f64>>();
    let (ft, fu, ftip, fcam, flaser) = (
        col(|f| f.t_s),
        col(|f| f.voltage_v),
        col(|f| f.tip_mm),
        col(|f| f.camera_mm.unwrap_or(f64::NAN)),
        col(|f| f.laser_mm),
    );
    let peak = |v: &[f64]| {
        v.iter()
            .filter(|x| x.is_finite())
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    cx.headline.laser_to_tip_peak_ratio = peak(&flaser) / peak(&ftip);
    let cam_peak_err = (peak(&fcam) - peak(&ftip)).abs();
    cx.out.figure(
        "fig15_camera_vs_laser",
        &Figure::new(
            "Fig. 15: 0.5 V sinusoid, camera and laser on the same run",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("tip (truth)", ft.clone(), ftip.clone()))
                .series(Series::new("camera", ft.clone(), fcam.clone()))
                .series(Series::new("laser (20 mm)", ft.clone(), flaser.clone())),
        )
        .panel(Panel::new("drive (V)").series(Series::new("u", ft.clone(), fu.clone()))),
    )?;
    cx.out.csv(
        "fig15_camera_vs_laser",
        &[
            ("t_s", &ft),
            ("u_v", &fu),
            ("tip_mm", &ftip),
            ("camera_mm", &fcam),
            ("laser_mm", &flaser),
        ],
    )?;
    Ok(Row {
        quantity: "camera vs laser (Fig. 15)".into(),
        paper: "the laser reads less than the tip at the peaks".into(),
        ours: format!(
            "laser peak = {:.0} % of the tip's (it reads {} mm from the clamp, the tip is at {} mm); camera peak within {:.3} mm of the tip's",
            100.0 * cx.headline.laser_to_tip_peak_ratio,
            Num(config.laser().beam_axial_mm()),
            Num(config.scene().geometry().length_mm()),
            cam_peak_err
        ),
        figure: Some("fig15_camera_vs_laser".into()),
    })
}

/// Fig. 4 from the camera: 2nd-order models identified from the tracker and from the true tip
/// (the same frames), scored on a fresh square against the strip.
fn camera_identification(
    cx: &mut Context,
    config: &ExperimentOptions,
    camera: &mut CameraSensor,
    relaxing: &ipmc_plant::IpmcModel,
    ts_c: f64,
) -> Result<Row> {
    // Fig. 4 from the camera: identify from tracker data and from the true tip (same frames).
    let id_s = if cx.quick { 12.0 } else { 30.0 };
    let drive = Signal::concat(vec![
        (Signal::log_sweep(0.05, 5.0, 0.5 * id_s, 1.0)?, 0.5 * id_s),
        (Signal::constant(1.0)?, 0.5 * id_s),
    ])?;
    let rec = experiment::film_open_loop(config, camera, &drive, id_s)?;
    let u_c: Vec<f64> = rec.iter().map(|f| f.voltage_v).collect();
    let tip_c: Vec<f64> = rec.iter().map(|f| f.tip_mm).collect();
    // A lost frame keeps the previous measurement (the tracker marks it; none expected here).
    let mut last = 0.0;
    let cam_c: Vec<f64> = rec
        .iter()
        .map(|f| {
            if let Some(m) = f.camera_mm {
                last = m;
            }
            last
        })
        .collect();
    let spec2 = ModelOrders::new(2)?;
    let from_camera = output_error(
        &Dataset::new(u_c.clone(), cam_c.clone(), ts_c)?,
        &spec2,
        &OeOptions::default(),
    )?;
    let from_truth = output_error(
        &Dataset::new(u_c.clone(), tip_c.clone(), ts_c)?,
        &spec2,
        &OeOptions::default(),
    )?;
    let val_u = Signal::square(0.1, 1.0)?.sample(ts_c, 20.0)?;
    let val_y = relaxing.discretize(ts_c)?.forced_response(&val_u)?;
    cx.headline.camera_model_fit_percent =
        metrics::fit_percent(&val_y, &from_camera.tf.forced_response(&val_u)?)?;
    cx.headline.truth_model_fit_percent =
        metrics::fit_percent(&val_y, &from_truth.tf.forced_response(&val_u)?)?;
    let tc: Vec<f64> = rec.iter().map(|f| f.t_s).collect();
    let yc = from_camera.tf.forced_response(&u_c)?;
    cx.out.figure(
        "fig04_camera_identification",
        &Figure::new(
            "Fig. 4: identification from the tracker (60 fps) vs from the true tip",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("tip (truth)", tc.clone(), tip_c.clone()))
                .series(Series::new("camera", tc.clone(), cam_c.clone()))
                .series(Series::new("model from camera", tc.clone(), yc.clone())),
        )
        .panel(Panel::new("drive (V)").series(Series::new("u", tc.clone(), u_c.clone()))),
    )?;
    cx.out.csv(
        "fig04_camera_identification",
        &[
            ("t_s", &tc),
            ("u_v", &u_c),
            ("tip_mm", &tip_c),
            ("camera_mm", &cam_c),
            ("model_mm", &yc),
        ],
    )?;
    Ok(Row {
        quantity: "identification from the camera (Fig. 4)".into(),
        paper: "the model is identified from camera measurements".into(),
        ours: format!(
            "2nd-order models at 60 fps: from the tracker {:.2} %, from the true tip {:.2} % (fit on a fresh 0.1 Hz square, truth as reference)",
            cx.headline.camera_model_fit_percent, cx.headline.truth_model_fit_percent
        ),
        figure: Some("fig04_camera_identification".into()),
    })
}

/// Every how many frames the virtual camera's step recording loses one (a USB camera's 1 %).
pub(super) const GREYBOX_DROP_EVERY: usize = 100;

/// The strip's physics from the virtual camera: a 1 V step from rest filmed at 60 fps and
/// tracked, 1 % of the frames lost (so the time stamps are uneven), fitted by the grey box at
/// the frames' own times with an offset and a drift; each parameter with its 95 % interval
/// beside the value the simulation used (where the reproduction calibrated τr by hand).
pub(super) fn greybox_from_camera(
    cx: &mut Context,
    config: &ExperimentOptions,
    camera: &mut CameraSensor,
) -> Result<Row> {
    let step_s = if cx.quick { 12.0 } else { 20.0 };
    let film = experiment::film_open_loop(config, camera, &Signal::step(1.0, 0.5)?, step_s)?;
    let kept: Vec<&experiment::FilmedFrame> = film
        .iter()
        .enumerate()
        .filter(|(k, f)| k % GREYBOX_DROP_EVERY != GREYBOX_DROP_EVERY / 3 && f.camera_mm.is_some())
        .map(|(_, f)| f)
        .collect();
    let t: Vec<f64> = kept.iter().map(|f| f.t_s).collect();
    let u: Vec<f64> = kept.iter().map(|f| f.voltage_v).collect();
    let y: Vec<f64> = kept.iter().filter_map(|f| f.camera_mm).collect();
    let drift = FitOptions::builder().drift(true).build()?;
    let options = GreyBoxOptions::builder().fit(drift).build()?;
    let started = Instant::now();
    let fit = fit_greybox(&Recording::new(t.clone(), u.clone(), y.clone())?, &options)?;
    let fit_ms = 1e3 * started.elapsed().as_secs_f64();
    let strip = config.strip();
    let truth = [
        ("K (mm/V)", fit.gain, strip.gain()),
        ("τ1 (s)", fit.tau1_s, strip.tau1_s()),
        ("β", fit.beta, strip.beta()),
        ("τr (s)", fit.tau_r_s, strip.tau_r_s()),
        ("K(1 − β) (mm/V)", fit.static_gain, strip.static_gain()),
    ];
    let covered = truth.iter().filter(|(_, e, v)| e.covers(*v)).count();
    // The tracker's own scale on these frames (camera over true tip where the tip is out by
    // more than a millimetre): a systematic error no interval of the noise can cover.
    let (sum_ct, sum_tt) =
        kept.iter()
            .filter(|f| f.tip_mm.abs() > 1.0)
            .fold((0.0, 0.0), |(ct, tt), f| {
                (
                    ct + f.camera_mm.unwrap_or(0.0) * f.tip_mm,
                    tt + f.tip_mm * f.tip_mm,
                )
            });
    let tracker_scale = if sum_tt > 0.0 {
        sum_ct / sum_tt
    } else {
        f64::NAN
    };
    cx.headline.greybox_covered = covered;
    cx.headline.greybox_tau_r_s = fit.tau_r_s.value;
    let yhat = fit.response(&t, &u)?;
    let offset = fit.nuisance.offset.map_or(0.0, |o| o.value);
    let drift = fit.nuisance.drift_per_s.map_or(0.0, |d| d.value);
    let model: Vec<f64> = yhat
        .iter()
        .zip(&t)
        .map(|(m, tk)| m + offset + drift * (tk - t[0]))
        .collect();
    cx.out.figure(
        "greybox_camera_step",
        &Figure::new(
            "The strip's grey box from the camera: a 1 V step at 60 fps, 1 % of frames lost",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("camera", t.clone(), y.clone()))
                .series(Series::new("grey box", t.clone(), model.clone())),
        ),
    )?;
    cx.out.csv(
        "greybox_camera_step",
        &[
            ("t_s", &t),
            ("u_v", &u),
            ("camera_mm", &y),
            ("model_mm", &model),
        ],
    )?;
    let listed: Vec<String> = truth
        .iter()
        .map(|(name, e, v)| {
            format!(
                "{name} {:.4} [{:.4}, {:.4}] (simulated {:.4}{})",
                e.value,
                e.ci95[0],
                e.ci95[1],
                v,
                if e.covers(*v) { "" } else { ", outside" }
            )
        })
        .collect();
    Ok(Row {
        quantity: "the strip's physics from a camera step (beyond the paper)".into(),
        paper: "τr and β are not identified; the reproduction calibrates τr by hand".into(),
        ours: format!(
            "{} of {} frames at uneven times, fitted in {:.0} ms: {}; {covered} of 5 intervals hold the simulated value; residual lag-1 correlation {:.2}; the tracker reads the tip at {:.4} × its true displacement (its systematic error, outside any interval of the noise)",
            t.len(),
            film.len(),
            fit_ms,
            listed.join("; "),
            fit.quality.residual_lag1,
            tracker_scale
        ),
        figure: Some("greybox_camera_step".into()),
    })
}
