//! A downstream user's first program: one small example from each of the four crates, with
//! assertions on the results. Uses the crates' most stable entry points only.

use std::path::Path;

use ipmc_control::closed_loop::{LoopOptions, simulate};
use ipmc_control::metrics;
use ipmc_control::pid::Pid;
use ipmc_ident::dataset::Dataset;
use ipmc_ident::{ModelOrders, OeOptions, output_error};
use ipmc_plant::signals::Signal;
use ipmc_plant::{DiscreteSystem, IpmcModel, Limit, model};
use ipmc_vision::pipeline::{SideData, TrackOptions, track_source};
use ipmc_vision::source::FrameSource;
use ipmc_vision::synth::{SequenceOptions, render_sequence};

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

fn main() -> AnyResult<()> {
    plant()?;
    ident()?;
    control()?;
    vision()?;
    println!("downstream check: all four crates work from outside the workspace");
    Ok(())
}

/// The paper's eq. (2) under a clamped 1 V step: near its 6 mm/V static deflection at 2 s.
fn plant() -> AnyResult<()> {
    let plant = model::paper_model_mm(model::DEFAULT_TS_S)?;
    let sat = Limit::default();
    let mut sim = plant.simulator();
    let mut y = 0.0;
    for _ in 0..2000 {
        y = sim.step(sat.apply(1.0));
    }
    assert!((y - 6.0).abs() < 0.2, "paper plant at 2 s: {y} mm");
    println!("plant: eq. (2) at 2 s under 1 V: {y:.3} mm");
    Ok(())
}

/// An output-error fit of a 2nd-order strip from 20 s of a simulated PRBS.
fn ident() -> AnyResult<()> {
    let ts = 1e-2;
    let truth = IpmcModel::default().discretize(ts)?;
    let u = Signal::prbs(9, 1.0, 0.1, 7)?.sample(ts, 20.0)?;
    let y = truth.forced_response(&u)?;
    let data = Dataset::new(u, y, ts)?;
    let fit = output_error(&data, &ModelOrders::new(2)?, &OeOptions::default())?;
    assert!(fit.fit_percent > 99.0, "OE fit {} %", fit.fit_percent);
    println!(
        "ident: 2nd-order OE fit {:.3} % ({:?})",
        fit.fit_percent, fit.termination
    );
    Ok(())
}

/// The paper's PID holding a relaxing strip at 5 mm under ±3 V: held ~12 s, then it lets go.
fn control() -> AnyResult<()> {
    let strip = IpmcModel::default().discretize(1e-3)?;
    let mut plant = strip.fixed_simulator::<2>()?;
    let mut pid = Pid::paper(0.5, 20.0, 0.0, 1e-3)?;
    let r = vec![5.0; 20_000];
    let trace = simulate(&mut plant, &mut pid, &r, &LoopOptions::new(1e-3)?)?;
    assert_eq!(trace.y.len(), r.len());
    assert!(
        trace.u.iter().all(|u| u.abs() <= 3.0 + 1e-12),
        "drive beyond ±3 V"
    );
    let hold = metrics::hold_time(&trace, metrics::Band::PAPER, metrics::DEFAULT_DWELL_S);
    let t = hold.hold_time_s.ok_or("the PID never settled")?;
    assert!(t > 11.0 && t < 14.0, "hold time {t} s");
    println!("control: PID hold {t:.2} s on the relaxing strip");
    Ok(())
}

/// Two seconds of the synthetic default scene, rendered and tracked: every frame found,
/// within half a pixel of the renderer's truth.
fn vision() -> AnyResult<()> {
    let spec = SequenceOptions::builder().duration_s(2.0).build().expect("valid options");
    let mut frames = Vec::new();
    let truth = render_sequence(&spec, |_, _, img, _| {
        frames.push(img.clone());
        Ok(())
    })?;
    let n = frames.len();
    let mut worst_px = 0.0f64;
    let summary = track_source(
        &mut Memory { frames, next: 0 },
        60.0,
        SideData::default(),
        &TrackOptions::default(),
        |r, _, _| {
            let t = &truth[r.index];
            let m = &r.measurement;
            worst_px = worst_px.max((m.x_px - t.tip_x_px).hypot(m.y_px - t.tip_y_px));
            Ok(())
        },
    )?;
    assert_eq!((summary.frames, summary.lost), (n, 0));
    assert!(worst_px < 0.5, "worst tip error {worst_px} px");
    println!("vision: {n} frames tracked, worst tip error {worst_px:.3} px");
    Ok(())
}

/// Rendered frames as a frame source.
struct Memory {
    frames: Vec<image::GrayImage>,
    next: usize,
}

impl FrameSource for Memory {
    fn width(&self) -> u32 {
        self.frames[0].width()
    }
    fn height(&self) -> u32 {
        self.frames[0].height()
    }
    fn frame_count(&self) -> Option<usize> {
        Some(self.frames.len())
    }
    fn fps(&self) -> Option<f64> {
        Some(60.0)
    }
    fn path(&self) -> &Path {
        Path::new("memory")
    }
    fn frame_name(&self, i: usize) -> String {
        format!("memory#{i}")
    }
    fn read_next_into(&mut self, f: &mut image::GrayImage) -> ipmc_vision::Result<Option<usize>> {
        let Some(img) = self.frames.get(self.next) else {
            return Ok(None);
        };
        f.clone_from(img);
        self.next += 1;
        Ok(Some(self.next - 1))
    }
}
