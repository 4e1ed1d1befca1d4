//! One cell of the tracker's envelope: render a scene with the knobs given as environment
//! variables, track it (small regions, then the full frame) and score it against the truth.
//!
//! Knobs (defaults = the default scene): `W H` (px), `MM` (mm/px), `ANGLE` (rest axis, degrees
//! from +x toward +y; 90 hangs down), `CX CY` (clamp, px), `THICK LEN` (mm), `BG FG` (grey
//! levels), `NOISE`, `BLUR` (px), `VIG`, `TEX`, `SEED`, `FLICKER`, `HL HLW HLO` (a
//! highlight's level, width and offset as fractions of the thickness), `NOCLAMP=1`, `FPS`, `SECS`,
//! `FREQ` (Hz) and `AMP` (V) of the sine drive, `HARD=1` for the hard mode; `VERBOSE=1` lists the
//! rows not `ok`, `DUMP=k` the candidates of frame k.
//!
//! ```sh
//! BG=185 FG=145 NOISE=5 cargo run --release -p ipmc-vision --example envelope
//! ```
#![allow(clippy::too_many_lines)]
use ipmc_plant::geometry::StripGeometry;
use ipmc_plant::signals::Signal;
use ipmc_vision::pipeline::{SideColumn, SideData, TrackOptions, track_source};
use ipmc_vision::source::FrameSource;
use ipmc_vision::synth::{ClampBlock, Renderer, Scene, SequenceOptions, simulate_sequence};
use ipmc_vision::tracker::{SearchMode, Status, TrackerOptions};
use std::path::Path;

struct Memory(Vec<image::GrayImage>, usize, f64);
impl FrameSource for Memory {
    fn width(&self) -> u32 {
        self.0[0].width()
    }
    fn height(&self) -> u32 {
        self.0[0].height()
    }
    fn frame_count(&self) -> Option<usize> {
        Some(self.0.len())
    }
    fn fps(&self) -> Option<f64> {
        Some(self.2)
    }
    fn path(&self) -> &Path {
        Path::new("memory")
    }
    fn frame_name(&self, i: usize) -> String {
        format!("memory#{i}")
    }
    fn read_next_into(&mut self, f: &mut image::GrayImage) -> ipmc_vision::Result<Option<usize>> {
        let Some(img) = self.0.get(self.1) else {
            return Ok(None);
        };
        f.clone_from(img);
        self.1 += 1;
        Ok(Some(self.1 - 1))
    }
}

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

fn main() {
    let d = Scene::default();
    let w = env("W", 640.0) as u32;
    let h = env("H", 480.0) as u32;
    let mm = env("MM", 0.09);
    let angle = env("ANGLE", 90.0).to_radians();
    let thick = env("THICK", 0.25);
    let len = env("LEN", 25.0);
    let cx = env("CX", w as f64 / 2.0);
    let cy = env("CY", 70.0 * h as f64 / 480.0);
    let scene = d
        .to_builder()
        .width_px(w)
        .height_px(h)
        .mm_per_px(mm)
        .rest_angle_rad(angle)
        .clamp_px([cx, cy])
        .geometry(StripGeometry::new(len, thick).unwrap())
        .background_level(env("BG", 185.0))
        .strip_level(env("FG", 40.0))
        .noise_sigma(env("NOISE", 4.0))
        .blur_sigma_px(env("BLUR", 0.6))
        .vignetting(env("VIG", 0.25))
        .texture_amplitude(env("TEX", 5.0))
        .seed(env("SEED", 1.0) as u64)
        .flicker(env("FLICKER", 0.0))
        .highlight((env("HL", -1.0) >= 0.0).then(|| {
            ipmc_vision::synth::Highlight::new(env("HL", 0.0), env("HLW", 0.12), env("HLO", 0.2))
                .expect("a valid highlight")
        }))
        .clamp(if env("NOCLAMP", 0.0) > 0.0 {
            None
        } else {
            Some(ClampBlock::default())
        })
        .build()
        .expect("valid options");
    let fps = env("FPS", 60.0);
    let hard = env("HARD", 0.0) > 0.0;
    let scene = if hard {
        Scene::hard().to_builder().build().expect("valid options")
    } else {
        scene
    };
    let spec = if hard {
        SequenceOptions::hard()
            .to_builder()
            .duration_s(env("SECS", 8.0))
            .build()
            .expect("valid options")
    } else {
        SequenceOptions::with_scene(scene.clone())
            .to_builder()
            .duration_s(env("SECS", 4.0))
            .fps(fps)
            .drive(Signal::sine(env("FREQ", 0.5), env("AMP", 1.5), 0.0).unwrap())
            .build()
            .expect("valid options")
    };
    let samples = simulate_sequence(&spec).unwrap();
    let mut r = Renderer::new(scene.clone()).unwrap();
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    let t0 = std::time::Instant::now();
    for s in &samples {
        let (img, tip) = r.render(s.frame, s.tip_lateral_mm).unwrap();
        frames.push(img);
        truth.push(tip);
    }
    eprintln!(
        "render {:.1} ms/frame",
        t0.elapsed().as_secs_f64() * 1e3 / frames.len() as f64
    );
    if let Ok(p) = std::env::var("SAVE") {
        frames[frames.len() / 2].save(p).unwrap();
    }
    if let Ok(b) = std::env::var("TRYBOX") {
        // Diagnostics: the detector with a given strip width on the middle frame.
        let b: f64 = b.parse().unwrap_or(8.0);
        let evidence = ipmc_vision::evidence::EvidenceOptions::builder()
            .box_px((b as u32).max(2))
            .threshold(10.0)
            .polarity(ipmc_vision::detect::Polarity::Dark)
            .build()
            .expect("evidence options");
        let params = ipmc_vision::detect::DetectorOptions::for_strip(b, 0.8, 4.0)
            .to_builder()
            .evidence(evidence)
            .build()
            .expect("detector options");
        let k = frames.len() / 2;
        let f = &frames[k];
        let mut map = ipmc_vision::evidence::EvidenceMap::new();
        map.compute(f, ipmc_vision::detect::Window::full(f), &params.evidence());
        let mut out = [[0.0; 2]; 6];
        let n = map.candidates([0.0, 1.0], 2.0 * params.half_band_px() + 2.0, &mut out);
        eprintln!("truth {:?} params {params:?}", truth[k]);
        for c in &out[..n] {
            let cell = f64::from(params.evidence().cell_px());
            let r = ipmc_vision::detect::refine_tip(f, &params, [c[0], c[1] - cell], [0.0, 1.0]);
            eprintln!("cand {c:?} -> {r:?}");
        }
        let face = 2.0 * params.half_band_px() + f64::from(params.evidence().cell_px());
        let n = map.candidates([0.0, 1.0], face, &mut out);
        for c in &out[..n] {
            let cell = f64::from(params.evidence().cell_px());
            let ax = map.axis_near(*c, 3.0 * f64::from(params.evidence().box_px()), [0.0, 1.0]);
            for a in [ax, Some([0.0, 1.0])].into_iter().flatten() {
                let r = ipmc_vision::detect::refine_tip(
                    f,
                    &params,
                    [c[0] - cell * a[0], c[1] - cell * a[1]],
                    a,
                );
                eprintln!(
                    "detect-like cand {c:?} axis {a:?} -> {:?}",
                    r.map(|f| (f.x_px, f.y_px))
                );
            }
        }
        let mut det = ipmc_vision::detect::Detector::new();
        eprintln!(
            "detect: {:?}",
            det.detect(
                f,
                &params,
                ipmc_vision::detect::Window::full(f),
                [0.0, 1.0],
                None,
                None
            )
        );
        return;
    }
    let current: Vec<f64> = samples.iter().map(|s| s.current_ma).collect();
    let (sa, ca) = angle.sin_cos();
    let a = [ca, sa];
    let n = [sa, -ca];
    for mode in [SearchMode::Small, SearchMode::Full] {
        let side = SideData {
            times: None,
            current_ma: Some(SideColumn::new(Path::new("s"), &current)),
        };
        let tracker = TrackerOptions::builder()
            .search(mode)
            .build()
            .expect("tracker options");
        let opts = TrackOptions::builder()
            .tracker(tracker)
            .build()
            .expect("options");
        let (mut se_a, mut se_l, mut cnt, mut maxe, mut lost, mut pred) =
            (0.0, 0.0, 0usize, 0.0f64, 0, 0);
        let mut snrs = Vec::new();
        let res = track_source(
            &mut Memory(frames.clone(), 0, fps),
            fps,
            side,
            &opts,
            |rec, _, _| {
                let m = &rec.measurement;
                let t = &truth[rec.index];
                match m.status {
                    Status::Ok => {
                        let (dx, dy) = (m.x_px - t.x_px, m.y_px - t.y_px);
                        let ea = dx * a[0] + dy * a[1];
                        let el = dx * n[0] + dy * n[1];
                        se_a += ea * ea;
                        se_l += el * el;
                        cnt += 1;
                        maxe = maxe.max(dx.hypot(dy));
                        if let Some(f) = m.fit {
                            snrs.push(f.snr);
                        }
                    }
                    Status::Lost => lost += 1,
                    Status::Predicted => pred += 1,
                }
                if m.status == Status::Ok && std::env::var("VERBOSE").is_ok() {
                    let e = (m.x_px - t.x_px).hypot(m.y_px - t.y_px);
                    if e > 0.8 {
                        let f = m.fit.unwrap();
                        eprintln!(
                            "frame {} OK err {e:.2} snr {:.1} width {:.2} iters {} flank {:.1}",
                            rec.index, f.snr, f.width_px, f.iterations, f.flank_rms
                        );
                    }
                }
                if m.status != Status::Ok && std::env::var("VERBOSE").is_ok() {
                    eprintln!(
                        "frame {} {:?} {:?} occl {} searched {:?}",
                        rec.index, m.status, m.miss, t.occluded, m.searched
                    );
                }
                Ok(())
            },
        );
        match res {
            Ok(sum) => {
                if let Ok(k) = std::env::var("DUMP") {
                    let k: usize = k.parse().unwrap();
                    let route = &sum.route;
                    let params = *route.params();
                    let mut map = ipmc_vision::evidence::EvidenceMap::new();
                    let e = params
                        .evidence()
                        .to_builder()
                        .polarity(params.polarity())
                        .build()
                        .expect("evidence options");
                    map.compute(
                        &frames[k],
                        ipmc_vision::detect::Window::full(&frames[k]),
                        &e,
                    );
                    let mut out = [[0.0; 2]; 6];
                    let n = map.candidates(
                        route.outward(),
                        2.0 * params.half_band_px() + 2.0,
                        &mut out,
                    );
                    eprintln!(
                        "truth {:?} bubble {:?}",
                        truth[k],
                        scene.bubble().and_then(|b| b.centre_px(k))
                    );
                    for c in &out[..n] {
                        let a = route.outward();
                        let r = ipmc_vision::detect::refine_tip(
                            &frames[k],
                            &params,
                            [c[0] - 2.0 * a[0], c[1] - 2.0 * a[1]],
                            a,
                        );
                        eprintln!(
                            "cand {c:?} -> {:?}",
                            r.map(|f| (f.x_px, f.y_px, f.flank_rms, f.mass_ratio()))
                        );
                    }
                    eprintln!("params {params:?}");
                    frames[k].save("/tmp/dump.png").unwrap();
                }
                snrs.sort_by(f64::total_cmp);
                println!(
                    "{:?}: frames {} ok {} lost {} pred {} across {:.3} along {:.3} max {:.3} ms p50 {:.3} p95 {:.3} snr_med {:.1} outward {:?} box {} hb {:.1} fit {:.0} regions {} size {:.0}",
                    mode,
                    sum.frames,
                    cnt,
                    lost,
                    pred,
                    (se_l / cnt as f64).sqrt(),
                    (se_a / cnt as f64).sqrt(),
                    maxe,
                    sum.process_ms_quantile(0.5),
                    sum.process_ms_quantile(0.95),
                    snrs.get(snrs.len() / 2).copied().unwrap_or(0.0),
                    sum.route.outward(),
                    sum.route.params().evidence().box_px(),
                    sum.route.params().half_band_px(),
                    sum.route.params().fit_length_px(),
                    sum.route.regions().len(),
                    sum.route.regions()[0].size_px
                );
            }
            Err(e) => println!("{mode:?}: error {e}"),
        }
    }
}
