//! Criterion benchmark of the tip tracker on the default rendered scene (640×480, σ = 4):
//! small-region search (the paper's method) against full-frame search (its baseline), per
//! frame, processing only (frames are rendered beforehand); plus, for scale, imageproc's
//! `canny` on a full frame and on a 64×64 crop, and the renderer itself.
//!
//! ```sh
//! cargo bench --bench tracking
//! ```
//!
//! After criterion's lines it prints `tracking ratio: …`, both trackers timed over the same
//! frames in alternation in this run (the machine's noise hits both alike).

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use image::GrayImage;
use ipmc::vision::route::{Route, RouteLearner, RouteOptions};
use ipmc::vision::synth::{Renderer, SequenceOptions, simulate_sequence};
use ipmc::vision::tracker::{SearchMode, Tracker, TrackerOptions};

/// Two seconds: one period of the default 0.5 Hz drive, so cycling through the frames is a
/// continuous motion.
const SECONDS: f64 = 2.0;

struct Footage {
    frames: Vec<GrayImage>,
    current_ma: Vec<f64>,
    fps: f64,
}

fn footage() -> Footage {
    let spec = SequenceOptions::builder()
        .duration_s(SECONDS)
        .build()
        .expect("valid options");
    let samples = simulate_sequence(&spec).expect("sequence");
    let mut renderer = Renderer::new(spec.scene().clone()).expect("renderer");
    let frames = samples
        .iter()
        .map(|s| renderer.render(s.frame, s.tip_lateral_mm).expect("frame").0)
        .collect();
    Footage {
        frames,
        current_ma: samples.iter().map(|s| s.current_ma).collect(),
        fps: spec.fps(),
    }
}

fn route(f: &Footage) -> Route {
    let mut learner = RouteLearner::new(RouteOptions::default()).expect("config");
    let mut learning = f.frames[..(1.5 * f.fps) as usize].to_vec();
    for frame in &learning {
        learner.push(frame).expect("frame");
    }
    learner.finish(&mut learning).expect("route")
}

/// A tracker that walks the footage in a loop, time always increasing.
struct Walker<'a> {
    tracker: Tracker,
    footage: &'a Footage,
    n: usize,
}

impl<'a> Walker<'a> {
    fn new(route: &Route, footage: &'a Footage, search: SearchMode) -> Self {
        let config = TrackerOptions::builder()
            .search(search)
            .build()
            .expect("tracker options");
        Self {
            tracker: Tracker::new(route.clone(), config).expect("tracker"),
            footage,
            n: 0,
        }
    }

    fn step(&mut self) -> f64 {
        let i = self.n % self.footage.frames.len();
        let t_s = self.n as f64 / self.footage.fps;
        self.n += 1;
        let m = self.tracker.track(
            &self.footage.frames[i],
            t_s,
            Some(self.footage.current_ma[i]),
        );
        m.x_px
    }
}

fn bench(c: &mut Criterion) {
    let f = footage();
    let route = route(&f);
    let mut group = c.benchmark_group("tracking_640x480");
    for (name, search) in [
        ("small_region", SearchMode::Small),
        ("full_frame", SearchMode::Full),
    ] {
        let mut walker = Walker::new(&route, &f, search);
        group.bench_function(name, |b| b.iter(|| black_box(walker.step())));
    }
    group.finish();

    let mut group = c.benchmark_group("for_scale");
    group.sample_size(10);
    let frame = &f.frames[0];
    group.bench_function("imageproc_canny_640x480", |b| {
        b.iter(|| black_box(imageproc::edges::canny(black_box(frame), 20.0, 40.0)))
    });
    let crop = image::imageops::crop_imm(frame, 290, 300, 64, 64).to_image();
    group.bench_function("imageproc_canny_64x64", |b| {
        b.iter(|| black_box(imageproc::edges::canny(black_box(&crop), 20.0, 40.0)))
    });
    let spec = SequenceOptions::default();
    let mut renderer = Renderer::new(spec.scene().clone()).expect("renderer");
    let mut out = GrayImage::new(640, 480);
    let mut k = 0usize;
    group.bench_function("render_640x480", |b| {
        b.iter(|| {
            k += 1;
            black_box(renderer.render_into(k, 5.0, &mut out).expect("frame"))
        })
    });
    group.finish();

    // The ratio, measured side by side: whole passes over the footage, alternating.
    let mut small = Walker::new(&route, &f, SearchMode::Small);
    let mut full = Walker::new(&route, &f, SearchMode::Full);
    let (mut ts, mut tf) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        for (walker, times) in [(&mut small, &mut ts), (&mut full, &mut tf)] {
            let t0 = Instant::now();
            for _ in 0..f.frames.len() {
                black_box(walker.step());
            }
            times.push(t0.elapsed().as_secs_f64() / f.frames.len() as f64);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (ms, mf) = (median(&mut ts), median(&mut tf));
    eprintln!(
        "tracking ratio: small-region {:.2} µs/frame, full-frame {:.2} µs/frame: full/small = \
         {:.1}× ({:.1} % less time; the paper: 17 %)",
        1e6 * ms,
        1e6 * mf,
        mf / ms,
        100.0 * (1.0 - ms / mf)
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
