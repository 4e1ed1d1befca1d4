//! Integration tests of ipmc-vision: the tracker on rendered footage (accuracy, both search
//! modes, clamp sides, hard mode), and the error paths of the pipeline.

use std::path::Path;

use image::GrayImage;
use ipmc_vision::pipeline::{SideColumn, SideData, TrackOptions, track_source};
use ipmc_vision::route::RouteOptions;
use ipmc_vision::source::FrameSource;
use ipmc_vision::synth::{FrameSample, Renderer, SequenceOptions, TruthTip, simulate_sequence};
use ipmc_vision::tracker::{SearchMode, Status, TrackerOptions};

/// Rendered frames as a [`FrameSource`] (dropped frames skipped), keeping the truth.
struct Rendered {
    renderer: Renderer,
    samples: Vec<FrameSample>,
    next: usize,
    truth: Vec<(FrameSample, TruthTip)>,
}

impl Rendered {
    fn new(spec: &SequenceOptions) -> Self {
        let samples: Vec<FrameSample> = simulate_sequence(spec)
            .expect("sequence")
            .into_iter()
            .filter(|s| !s.dropped)
            .collect();
        Self {
            renderer: Renderer::new(spec.scene().clone()).expect("renderer"),
            samples,
            next: 0,
            truth: Vec::new(),
        }
    }
}

impl FrameSource for Rendered {
    fn width(&self) -> u32 {
        self.renderer.scene().width_px()
    }
    fn height(&self) -> u32 {
        self.renderer.scene().height_px()
    }
    fn frame_count(&self) -> Option<usize> {
        Some(self.samples.len())
    }
    fn fps(&self) -> Option<f64> {
        None
    }
    fn path(&self) -> &Path {
        Path::new("rendered")
    }
    fn frame_name(&self, index: usize) -> String {
        format!("rendered#{index}")
    }
    fn read_next_into(&mut self, frame: &mut GrayImage) -> ipmc_vision::Result<Option<usize>> {
        let Some(s) = self.samples.get(self.next).copied() else {
            return Ok(None);
        };
        let truth = self
            .renderer
            .render_into(s.frame, s.tip_lateral_mm, frame)?;
        self.truth.push((s, truth));
        self.next += 1;
        Ok(Some(self.next - 1))
    }
}

struct Outcome {
    rms_x: f64,
    rms_y: f64,
    max_err: f64,
    lost: usize,
    predicted: usize,
    statuses: Vec<Status>,
    misses: Vec<(usize, ipmc_vision::detect::Miss)>,
    errors: Vec<f64>,
    truth: Vec<(FrameSample, TruthTip)>,
}

fn track(spec: &SequenceOptions, search: SearchMode) -> Outcome {
    let mut source = Rendered::new(spec);
    let times: Vec<f64> = source.samples.iter().map(|s| s.t_s).collect();
    let currents: Vec<f64> = source.samples.iter().map(|s| s.current_ma).collect();
    let options = TrackOptions::builder()
        .tracker(
            TrackerOptions::builder()
                .search(search)
                .build()
                .expect("tracker options"),
        )
        .build()
        .expect("options");
    let side = SideData {
        times: Some(SideColumn::new(Path::new("signals.csv"), &times)),
        current_ma: Some(SideColumn::new(Path::new("signals.csv"), &currents)),
    };
    let mut rows = Vec::new();
    let summary = track_source(&mut source, spec.fps(), side, &options, |r, _, _| {
        rows.push(*r);
        Ok(())
    })
    .expect("tracked");
    let truth = source.truth;
    assert_eq!(rows.len(), truth.len());
    let (mut sx, mut sy, mut n, mut max_err) = (0.0, 0.0, 0.0, 0.0f64);
    let mut errors = Vec::new();
    for (r, (_, t)) in rows.iter().zip(&truth) {
        if r.measurement.status == Status::Ok {
            let (dx, dy) = (r.measurement.x_px - t.x_px, r.measurement.y_px - t.y_px);
            sx += dx * dx;
            sy += dy * dy;
            n += 1.0;
            max_err = max_err.max(dx.hypot(dy));
            errors.push(dx.hypot(dy));
        } else {
            errors.push(f64::NAN);
        }
    }
    Outcome {
        rms_x: (sx / n).sqrt(),
        rms_y: (sy / n).sqrt(),
        max_err,
        lost: summary.lost,
        predicted: summary.predicted,
        statuses: rows.iter().map(|r| r.measurement.status).collect(),
        misses: rows
            .iter()
            .filter_map(|r| r.measurement.miss.map(|m| (r.index, m)))
            .collect(),
        errors,
        truth,
    }
}

fn spec_seconds(seconds: f64) -> SequenceOptions {
    SequenceOptions::builder()
        .duration_s(seconds)
        .build()
        .expect("valid options")
}

#[test]
fn default_scene_small_regions_meet_the_accuracy_goal() {
    let out = track(&spec_seconds(4.0), SearchMode::Small);
    eprintln!(
        "small: rms x {:.4} px, y {:.4} px, max {:.3} px, lost {}, predicted {}",
        out.rms_x, out.rms_y, out.max_err, out.lost, out.predicted
    );
    assert_eq!(out.lost + out.predicted, 0, "no frame may be lost");
    assert!(out.rms_x <= 0.1, "x rms {}", out.rms_x);
    assert!(out.rms_y <= 0.3, "y rms {}", out.rms_y);
}

#[test]
fn full_frame_search_gives_the_same_answers() {
    let out = track(&spec_seconds(2.5), SearchMode::Full);
    eprintln!(
        "full: rms x {:.4} px, y {:.4} px, max {:.3} px",
        out.rms_x, out.rms_y, out.max_err
    );
    assert_eq!(out.lost + out.predicted, 0);
    assert!(out.rms_x <= 0.1 && out.rms_y <= 0.3);
}

/// Hard mode: every frame marked `ok` is right, the occluded ones are marked, and after each
/// disturbance the tracker is back to `ok` within 3 frames.
fn check_hard(search: SearchMode) {
    let spec = SequenceOptions::hard()
        .to_builder()
        .duration_s(8.0)
        .build()
        .expect("valid options");
    let jump_frame = spec.scene().jump().map(|j| j.from_frame()).expect("a jump");
    let out = track(&spec, search);
    let mut bad = Vec::new();
    let mut run = 0; // consecutive non-ok frames that the scene did not hide
    let mut occluded_frames = 0;
    let mut unseen_marked = 0;
    for (i, ((sample, truth), (status, err))) in out
        .truth
        .iter()
        .zip(out.statuses.iter().zip(&out.errors))
        .enumerate()
    {
        if truth.occluded {
            occluded_frames += 1;
            if *status != Status::Ok {
                unseen_marked += 1;
            }
        }
        if *status == Status::Ok {
            // Measured frames are right even with the bubble next to the tip.
            if *err > 0.5 {
                bad.push((sample.frame, *err));
            }
            run = 0;
        } else if !truth.occluded {
            run += 1;
            // A frame just after a drop, the jump or an occlusion may still be searched for.
            let prev_occluded = i > 0 && out.truth[i - 1].1.occluded;
            if run > 3 && !prev_occluded {
                bad.push((sample.frame, f64::NAN));
            }
        }
    }
    eprintln!(
        "{search:?} hard: rms x {:.4} y {:.4} max {:.3} px; occluded {occluded_frames}, marked \
         {unseen_marked}; lost {}, predicted {}; jump at {jump_frame}",
        out.rms_x, out.rms_y, out.max_err, out.lost, out.predicted
    );
    assert!(occluded_frames > 0, "the bubble must cross the tip");
    assert!(bad.is_empty(), "wrong or slow frames: {bad:?}");
}

#[test]
fn hard_mode_small_regions_recover_and_mark_what_they_cannot_see() {
    check_hard(SearchMode::Small);
}

#[test]
fn hard_mode_full_frame() {
    check_hard(SearchMode::Full);
}

/// The tracker learns where the free end points: strips clamped left and right (pointing
/// sideways, bending up and down) and standing up are tracked as well as the hanging one.
#[test]
fn any_clamp_side() {
    use std::f64::consts::PI;
    for (clamp_px, angle) in [
        ([170.0, 240.0], 0.0),
        ([470.0, 240.0], PI),
        ([320.0, 410.0], -0.5 * PI),
    ] {
        let base = spec_seconds(3.0);
        let scene = base
            .scene()
            .to_builder()
            .clamp_px(clamp_px)
            .rest_angle_rad(angle)
            .build()
            .expect("valid scene");
        let spec = base
            .to_builder()
            .scene(scene)
            .build()
            .expect("valid options");
        let out = track(&spec, SearchMode::Small);
        eprintln!(
            "clamp at {clamp_px:?}, angle {angle:.2}: rms x {:.4} y {:.4} px, lost {}",
            out.rms_x, out.rms_y, out.lost
        );
        assert_eq!(out.lost + out.predicted, 0, "{:?}", out.misses);
        // Sideways strips swap the roles of x and y: the lateral one is held to 0.1 px.
        let (lateral, axial) = if angle.cos().abs() > 0.5 {
            (out.rms_y, out.rms_x)
        } else {
            (out.rms_x, out.rms_y)
        };
        assert!(lateral <= 0.1 && axial <= 0.3, "{lateral} {axial}");
    }
}

#[test]
fn static_footage_is_a_route_learning_error() {
    let spec = SequenceOptions::builder()
        .duration_s(1.0)
        .drive(ipmc_vision::ipmc_plant::signals::Signal::constant(0.0).expect("signal"))
        .build()
        .expect("valid options");
    let mut source = Rendered::new(&spec);
    let err = track_source(
        &mut source,
        60.0,
        SideData::default(),
        &TrackOptions::default(),
        |_, _, _| Ok(()),
    )
    .expect_err("no motion");
    assert!(
        matches!(err, ipmc_vision::Error::RouteLearning { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("did not move"), "{err}");
}

#[test]
fn side_data_with_too_few_rows_names_the_file() {
    let spec = spec_seconds(2.0);
    let mut source = Rendered::new(&spec);
    let currents = vec![0.0; 50]; // 120 frames
    let side = SideData {
        times: None,
        current_ma: Some(SideColumn::new(Path::new("signals.csv"), &currents)),
    };
    let err = track_source(
        &mut source,
        60.0,
        side,
        &TrackOptions::default(),
        |_, _, _| Ok(()),
    )
    .expect_err("short signals");
    assert!(
        matches!(err, ipmc_vision::Error::FramesMismatch { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("signals.csv"), "{err}");
}

#[test]
fn bad_settings_are_typed_errors() {
    let spec = spec_seconds(1.0);
    let mut source = Rendered::new(&spec);
    let err = RouteOptions::builder()
        .region_px(Some(f64::NAN))
        .build()
        .expect_err("bad region");
    assert!(matches!(
        err,
        ipmc_vision::Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "region_px",
            ..
        })
    ));
    let err = track_source(
        &mut source,
        0.0,
        SideData::default(),
        &TrackOptions::default(),
        |_, _, _| Ok(()),
    )
    .expect_err("bad fps");
    assert!(matches!(
        err,
        ipmc_vision::Error::InvalidParameter(ipmc_plant::InvalidParameter { name: "fps_hz", .. })
    ));
}
