//! The camera measurement: the tracker's accuracy and the small regions' speed-up.

use std::time::Instant;

use ipmc_plant::Num;
use ipmc_vision::route::{RouteLearner, RouteOptions};
use ipmc_vision::synth::{Renderer, SequenceOptions, simulate_sequence};
use ipmc_vision::tracker::{SearchMode, Status, Tracker, TrackerOptions};

use super::Context;
use super::report::Row;
use crate::Result;
use crate::figure::{Figure, Panel, Series};

/// The camera measurement: accuracy on the rendered scene, small regions vs full frame.
pub(super) fn camera_measurement(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    // 3. The camera measurement: accuracy on the rendered scene, small regions vs full frame.
    let vision_s = if quick { 3.0 } else { 10.0 };
    let spec = SequenceOptions::builder().duration_s(vision_s).build()?;
    let samples = simulate_sequence(&spec)?;
    let mut renderer = Renderer::new(spec.scene().clone())?;
    let mut frames = Vec::with_capacity(samples.len());
    let mut truth_px = Vec::with_capacity(samples.len());
    for s in &samples {
        let (img, tip) = renderer.render(s.frame, s.tip_lateral_mm)?;
        frames.push(img);
        truth_px.push([tip.x_px, tip.y_px]);
    }
    let mut learner = RouteLearner::new(RouteOptions::default())?;
    for f in frames.iter().take(90) {
        learner.push(f)?;
    }
    let route = learner.finish(&mut &frames[..90.min(frames.len())])?;
    let per_mode = [SearchMode::Small, SearchMode::Full]
        .into_iter()
        .map(|search| track_all(&route, search, &frames, &samples, &truth_px))
        .collect::<Result<Vec<_>>>()?;
    cx.headline.small_ms_per_frame = per_mode[0].0;
    cx.headline.full_ms_per_frame = per_mode[1].0;
    cx.headline.time_saved_percent =
        100.0 * (1.0 - cx.headline.small_ms_per_frame / cx.headline.full_ms_per_frame);
    cx.headline.tip_rms_x_px = per_mode[0].1;
    cx.headline.tip_rms_y_px = per_mode[0].2;
    let tv: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
    let ex: Vec<f64> = per_mode[0]
        .3
        .iter()
        .zip(&truth_px)
        .map(|(x, t)| x - t[0])
        .collect();
    let tx: Vec<f64> = truth_px.iter().map(|t| t[0]).collect();
    cx.out.figure(
        "vision_accuracy",
        &Figure::new(
            format!(
                "Camera: tracked tip vs the renderer's truth (σ = {} grey levels)",
                Num(spec.scene().noise_sigma())
            ),
            "time (s)",
        )
        .panel(
            Panel::new("tip x (px)")
                .series(Series::new("truth", tv.clone(), tx.clone()))
                .series(Series::new("tracked", tv.clone(), per_mode[0].3.clone())),
        )
        .panel(Panel::new("error in x (px)").series(Series::new(
            "tracked − truth",
            tv.clone(),
            ex.clone(),
        ))),
    )?;
    cx.out.csv(
        "vision_accuracy",
        &[
            ("t_s", &tv),
            ("truth_x_px", &tx),
            ("tracked_x_px", &per_mode[0].3),
            ("error_x_px", &ex),
        ],
    )?;
    let mm_per_px = spec.scene().mm_per_px();
    cx.assumptions.push(format!(
        "The camera: {}×{} at {} mm/px, the rendered scene of `ipmc_vision::synth` (σ = {} grey levels of noise, blur {} px).",
        spec.scene().width_px(),
        spec.scene().height_px(),
        Num(mm_per_px),
        Num(spec.scene().noise_sigma()),
        Num(spec.scene().blur_sigma_px())
    ));
    rows.push(Row {
        quantity: "camera accuracy".into(),
        paper: "1 px (±0.09 mm)".into(),
        ours: format!(
            "{:.3} px ({:.4} mm) RMS across the strip, {:.3} px along it, σ = {} grey-level noise",
            cx.headline.tip_rms_x_px,
            cx.headline.tip_rms_x_px * mm_per_px,
            cx.headline.tip_rms_y_px,
            Num(spec.scene().noise_sigma())
        ),
        figure: Some("vision_accuracy".into()),
    });
    rows.push(Row {
        quantity: "small regions vs full frame".into(),
        paper: "17 % faster".into(),
        ours: format!(
            "{:.3} vs {:.3} ms per frame: {:.1}× faster, {:.0} % less time (same detector both ways)",
            cx.headline.small_ms_per_frame,
            cx.headline.full_ms_per_frame,
            cx.headline.full_ms_per_frame / cx.headline.small_ms_per_frame,
            cx.headline.time_saved_percent
        ),
        figure: None,
    });
    drop(frames);

    Ok(rows)
}

/// The best of three passes of `search` over `frames`: the median time per frame (ms), the
/// RMS error across and along the strip (px, frames tracked Ok) and the tracked x per frame.
fn track_all(
    route: &ipmc_vision::route::Route,
    search: SearchMode,
    frames: &[image::GrayImage],
    samples: &[ipmc_vision::synth::FrameSample],
    truth_px: &[[f64; 2]],
) -> Result<(f64, f64, f64, Vec<f64>)> {
    let mut best = f64::INFINITY;
    let mut errs = (0.0, 0.0, 0usize);
    let mut xs = Vec::new();
    for _pass in 0..3 {
        let mut tracker = Tracker::new(
            route.clone(),
            TrackerOptions::builder().search(search).build()?,
        )?;
        let mut times = Vec::with_capacity(frames.len());
        errs = (0.0, 0.0, 0);
        xs.clear();
        for ((f, s), t) in frames.iter().zip(samples).zip(truth_px) {
            let t0 = Instant::now();
            let m = tracker.track(f, s.t_s, Some(s.current_ma));
            times.push(t0.elapsed().as_secs_f64());
            xs.push(m.x_px);
            if m.status == Status::Ok {
                errs.0 += (m.x_px - t[0]).powi(2);
                errs.1 += (m.y_px - t[1]).powi(2);
                errs.2 += 1;
            }
        }
        times.sort_by(f64::total_cmp);
        best = best.min(1e3 * times[times.len() / 2]);
    }
    Ok((
        best,
        (errs.0 / errs.2.max(1) as f64).sqrt(),
        (errs.1 / errs.2.max(1) as f64).sqrt(),
        xs,
    ))
}
