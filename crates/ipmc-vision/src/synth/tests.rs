//! Tests of the renderer and the sequences.

use approx::assert_abs_diff_eq;
use image::GrayImage;
use ipmc_plant::geometry::StripGeometry;

use super::*;
use crate::Error;

/// A clean scene: no noise, blur, vignetting, texture or clamp block.
fn clean() -> Scene {
    Scene {
        noise_sigma: 0.0,
        blur_sigma_px: 0.0,
        vignetting: 0.0,
        texture_amplitude: 0.0,
        clamp: None,
        ..Scene::default()
    }
}

fn mean_and_std(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[test]
fn truth_tip_of_the_straight_strip_is_one_length_down_the_axis() {
    let r = checked_renderer(Scene::default()).unwrap();
    let t = r.truth_tip(0, 0.0).unwrap();
    assert_abs_diff_eq!(t.x_px, 320.0, epsilon = 1e-12);
    assert_abs_diff_eq!(t.y_px, 70.0 + 25.0 / 0.09, epsilon = 1e-9);
    assert!(!t.occluded);
    // Any rest direction: clamp + L/mm_per_px along the axis.
    let phi = 0.7_f64;
    let scene = Scene {
        rest_angle_rad: phi,
        clamp_px: [101.25, 33.5],
        ..Scene::default()
    };
    let t = checked_renderer(scene).unwrap().truth_tip(3, 0.0).unwrap();
    assert_abs_diff_eq!(t.x_px, 101.25 + 25.0 / 0.09 * phi.cos(), epsilon = 1e-9);
    assert_abs_diff_eq!(t.y_px, 33.5 + 25.0 / 0.09 * phi.sin(), epsilon = 1e-9);
}

#[test]
fn truth_tip_of_a_bent_strip_is_the_geometry_mapped_by_hand() {
    let r = checked_renderer(Scene::default()).unwrap();
    let g = StripGeometry::default();
    for lateral in [-12.0, -3.3, 0.01, 4.0, 8.5, 18.0] {
        let tip = g.tip_for_curvature(g.curvature_for_tip(lateral).unwrap());
        let t = r.truth_tip(0, lateral).unwrap();
        // Hanging down: +lateral is +x, +axial is +y.
        assert_abs_diff_eq!(t.x_px, 320.0 + tip.lateral_mm / 0.09, epsilon = 1e-9);
        assert_abs_diff_eq!(t.y_px, 70.0 + tip.axial_mm / 0.09, epsilon = 1e-9);
        assert_abs_diff_eq!(t.lateral_mm, lateral);
    }
}

#[test]
fn rotated_scenes_put_the_tip_where_expected() {
    let g = StripGeometry::default();
    let lateral = 5.0;
    let tip = g.tip_for_curvature(g.curvature_for_tip(lateral).unwrap());
    // Clamped on the left, pointing right: +lateral is up (−y).
    let left = Scene {
        rest_angle_rad: 0.0,
        clamp_px: [100.0, 240.0],
        ..clean()
    };
    // Clamped on the right, pointing left: +lateral is down (+y).
    let right = Scene {
        rest_angle_rad: std::f64::consts::PI,
        clamp_px: [540.0, 240.0],
        ..clean()
    };
    let expected = [
        [100.0 + tip.axial_mm / 0.09, 240.0 - tip.lateral_mm / 0.09],
        [540.0 - tip.axial_mm / 0.09, 240.0 + tip.lateral_mm / 0.09],
    ];
    for (scene, want) in [left, right].into_iter().zip(expected) {
        let mut r = checked_renderer(scene.clone()).unwrap();
        let (img, t) = r.render(0, lateral).unwrap();
        assert_abs_diff_eq!(t.x_px, want[0], epsilon = 1e-9);
        assert_abs_diff_eq!(t.y_px, want[1], epsilon = 1e-9);
        // The strip is dark 3 px back from the tip along its tangent, bright 3 px beyond.
        let theta = g.curvature_for_tip(lateral).unwrap() * 25.0;
        let (a, n) = scene.axes();
        let tangent = [
            theta.cos() * a[0] + theta.sin() * n[0],
            theta.cos() * a[1] + theta.sin() * n[1],
        ];
        let at = |k: f64| {
            let x = (t.x_px + k * tangent[0]).round() as u32;
            let y = (t.y_px + k * tangent[1]).round() as u32;
            img.get_pixel(x, y).0[0]
        };
        assert!(at(-3.0) < 60, "inside {}", at(-3.0));
        assert_eq!(at(3.0), 185);
    }
}

/// Σ(background − level) over the image, from the renderer's noiseless levels.
fn total_darkness(r: &Renderer, background: f64) -> f64 {
    r.levels_of_last_frame()
        .iter()
        .map(|&l| background - f64::from(l))
        .sum()
}

#[test]
fn total_darkness_is_the_strip_area() {
    let area_px2 = 25.0 * 0.25 / (0.09 * 0.09);
    let contrast = 185.0 - 40.0;
    for (phi, clamp, blur) in [
        (std::f64::consts::FRAC_PI_2, [320.0, 70.0], 0.0),
        (std::f64::consts::FRAC_PI_2, [320.37, 70.81], 0.6),
        (0.4, [150.2, 100.6], 0.0),
        (-2.5, [500.5, 420.25], 0.6),
    ] {
        let scene = Scene {
            rest_angle_rad: phi,
            clamp_px: clamp,
            blur_sigma_px: blur,
            ..clean()
        };
        let mut r = checked_renderer(scene).unwrap();
        let mut img = GrayImage::new(1, 1);
        for lateral in [0.0, 0.77, -3.3, 8.5, -15.0] {
            r.render_into(0, lateral, &mut img).unwrap();
            let exact = total_darkness(&r, 185.0);
            let rel = exact / (contrast * area_px2) - 1.0;
            assert!(
                rel.abs() < 1e-3,
                "phi {phi} lateral {lateral}: relative error {rel}"
            );
            // The quantised image too (rounding errors average out).
            let quantised: f64 = img.as_raw().iter().map(|&v| 185.0 - f64::from(v)).sum();
            let rel = quantised / (contrast * area_px2) - 1.0;
            assert!(rel.abs() < 1e-2, "quantised: relative error {rel}");
        }
    }
}

#[test]
fn the_clamp_block_ends_at_the_strip_and_has_its_area() {
    let scene = Scene {
        clamp: Some(ClampBlock::default()),
        ..clean()
    };
    let mut r = checked_renderer(scene).unwrap();
    let mut img = GrayImage::new(1, 1);
    r.render_into(0, 0.0, &mut img).unwrap();
    let strip = (185.0 - 40.0) * 25.0 * 0.25 / (0.09 * 0.09);
    let block = (185.0 - 30.0) * 50.0 * 40.0;
    let rel = total_darkness(&r, 185.0) / (strip + block) - 1.0;
    assert!(rel.abs() < 1e-4, "{rel}");
    // The block's face at s = 0 is the row y = 70: rows 69 and 71 are block and strip.
    assert_eq!(img.get_pixel(300, 69).0[0], 30);
    assert_eq!(img.get_pixel(300, 71).0[0], 185);
    assert_eq!(img.get_pixel(320, 71).0[0], 40);
    // The pixel straddling s = 0 is half block, half strip.
    assert_eq!(img.get_pixel(320, 70).0[0], 35);
}

/// Darkness-weighted mean of the signed offset (px) from the centreline over the strip's
/// last ~10 px: pixels weighted by their darkness times a raised-cosine window of the arc
/// distance back from the tip, 0 at `from_px` and `from_px + 10` px. (A hard cut in arc
/// length would select a staircase of pixels across the tilted strip whose first moment is
/// itself off by a few hundredths of a pixel.)
fn tip_offset_centroid_px(r: &Renderer, lateral: f64, from_px: f64) -> f64 {
    let scene = r.scene();
    let g = scene.geometry;
    let kappa = g.curvature_for_tip(lateral).unwrap();
    let levels = r.levels_of_last_frame();
    let w = scene.width_px as usize;
    let (mut sum_w, mut sum_wt) = (0.0, 0.0);
    for (i, &l) in levels.iter().enumerate() {
        let dark = 185.0 - f64::from(l);
        if dark <= 1e-6 {
            continue;
        }
        let p = scene.strip_point_mm([(i % w) as f64, (i / w) as f64]);
        let c = strip_coordinates(kappa, p);
        let u = ((g.length_mm() - c.arc_mm) / scene.mm_per_px - from_px) / 10.0;
        if (0.0..=1.0).contains(&u) {
            let window = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * u).cos();
            sum_w += dark * window;
            sum_wt += dark * window * c.offset_mm / scene.mm_per_px;
        }
    }
    sum_wt / sum_w
}

#[test]
fn darkness_centroid_near_the_tip_lies_on_the_centreline() {
    // With the optical blur (σ = 0.6 px, the default) the pixel-centre centroid is free of
    // aliasing; without blur, sampling a box-filtered edge at pixel centres moves the centroid
    // of a 2.8 px wide strip by up to ~0.04 px per row with the edge's sub-pixel phase (a
    // property of point sampling, not of the coverage, which the next test checks exactly).
    let mut worst: f64 = 0.0;
    for (phi, clamp) in [
        (std::f64::consts::FRAC_PI_2, [320.0, 70.0]),
        (std::f64::consts::FRAC_PI_2, [320.3, 70.7]),
        (1.1, [250.45, 60.1]),
        (-0.3, [40.2, 300.9]),
    ] {
        let scene = Scene {
            rest_angle_rad: phi,
            clamp_px: clamp,
            blur_sigma_px: DEFAULT_BLUR_SIGMA_PX,
            ..clean()
        };
        let mut r = checked_renderer(scene).unwrap();
        let mut img = GrayImage::new(1, 1);
        for lateral in [0.0, 0.4, 2.0, -5.3, 9.9, 16.0] {
            r.render_into(0, lateral, &mut img).unwrap();
            let offset = tip_offset_centroid_px(&r, lateral, 1.0);
            worst = worst.max(offset.abs());
            println!("phi {phi:.2} lateral {lateral:5.1}: {offset:+.5} px");
            assert!(
                offset.abs() <= 0.02,
                "phi {phi} lateral {lateral}: {offset} px"
            );
        }
    }
    assert!(worst < 0.01, "worst {worst} px");
}

#[test]
fn pixel_coverage_matches_brute_force_integration() {
    // Without blur the level of a pixel is 185 − 145 × its covered fraction; compare with
    // 200 × 200 point samples of the inside test, at the tip, along the sides and at the clamp.
    let g = StripGeometry::default();
    let h_mm = g.thickness_mm();
    for (phi, clamp, lateral) in [
        (std::f64::consts::FRAC_PI_2, [320.0, 70.0], 0.0),
        (0.9, [200.3, 60.6], 6.1),
        (2.0, [400.7, 50.2], -13.0),
    ] {
        let scene = Scene {
            rest_angle_rad: phi,
            clamp_px: clamp,
            ..clean()
        };
        let mut r = checked_renderer(scene.clone()).unwrap();
        r.render(0, lateral).unwrap();
        let levels = r.levels_of_last_frame();
        let kappa = g.curvature_for_tip(lateral).unwrap();
        let truth = r.truth_tip(0, lateral).unwrap();
        let mid = scene.image_point_px(g.point_at(kappa, 12.0));
        let mut worst: f64 = 0.0;
        for centre in [[truth.x_px, truth.y_px], mid, clamp] {
            for dy in -3..=3 {
                for dx in -3..=3 {
                    let (x, y) = (
                        centre[0].round() + f64::from(dx),
                        centre[1].round() + f64::from(dy),
                    );
                    let n = 200;
                    let mut inside = 0usize;
                    for j in 0..n {
                        for i in 0..n {
                            let sx = x - 0.5 + (i as f64 + 0.5) / n as f64;
                            let sy = y - 0.5 + (j as f64 + 0.5) / n as f64;
                            let c = strip_coordinates(kappa, scene.strip_point_mm([sx, sy]));
                            inside += usize::from(
                                c.offset_mm.abs() <= 0.5 * h_mm
                                    && (0.0..=g.length_mm()).contains(&c.arc_mm),
                            );
                        }
                    }
                    let brute = inside as f64 / (n * n) as f64;
                    let level = f64::from(levels[y as usize * 640 + x as usize]);
                    let rendered = (185.0 - level) / 145.0;
                    worst = worst.max((rendered - brute).abs());
                }
            }
        }
        // Point sampling at 200 × 200 resolves areas to ~1/(4·200) along an edge.
        assert!(
            worst < 4e-3,
            "phi {phi} lateral {lateral}: worst coverage error {worst}"
        );
    }
}

#[test]
fn noise_is_gaussian_with_the_set_sigma() {
    let noisy = Scene::default();
    let quiet = Scene {
        noise_sigma: 0.0,
        ..Scene::default()
    };
    let (a, _) = checked_renderer(noisy).unwrap().render(4, 3.0).unwrap();
    let (b, _) = checked_renderer(quiet).unwrap().render(4, 3.0).unwrap();
    let diff: Vec<f64> = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| f64::from(x) - f64::from(y))
        .collect();
    let (mean, std) = mean_and_std(diff.iter().copied());
    assert!(mean.abs() < 0.05, "mean {mean}");
    assert!((std / 4.0 - 1.0).abs() < 0.05, "std {std}");
    let beyond = diff.iter().filter(|d| d.abs() > 8.5).count() as f64 / diff.len() as f64;
    // P(|n + rounding| > 8.5) for σ = 4: about 2 × (1 − Φ(2.125)) = 3.4 %.
    assert!((beyond - 0.034).abs() < 0.006, "{beyond}");
}

#[test]
fn frames_are_deterministic_and_independent_of_order() {
    let mut r = checked_renderer(Scene::default()).unwrap();
    let mut img = GrayImage::new(640, 480);
    let ptr = img.as_raw().as_ptr();
    r.render_into(7, 1.0, &mut img).unwrap();
    let first = img.clone();
    r.render_into(3, 1.0, &mut img).unwrap();
    let other = img.clone();
    r.render_into(7, 1.0, &mut img).unwrap();
    assert_eq!(img.as_raw(), first.as_raw());
    assert_ne!(other.as_raw(), first.as_raw());
    assert_eq!(img.as_raw().as_ptr(), ptr, "the output buffer is reused");
    let (fresh, _) = checked_renderer(Scene::default())
        .unwrap()
        .render(3, 1.0)
        .unwrap();
    assert_eq!(fresh.as_raw(), other.as_raw());
    // Another seed, another texture and noise.
    let (seeded, _) = checked_renderer(Scene {
        seed: 99,
        ..Scene::default()
    })
    .unwrap()
    .render(3, 1.0)
    .unwrap();
    assert_ne!(seeded.as_raw(), other.as_raw());
}

#[test]
fn vignetting_darkens_the_corners() {
    let scene = Scene {
        noise_sigma: 0.0,
        texture_amplitude: 0.0,
        ..Scene::default()
    };
    let (img, _) = checked_renderer(scene).unwrap().render(0, 0.0).unwrap();
    assert_eq!(img.get_pixel(0, 0).0[0], (185.0_f64 * 0.75).round() as u8);
    assert_eq!(
        img.get_pixel(639, 479).0[0],
        (185.0_f64 * 0.75).round() as u8
    );
    assert!(img.get_pixel(500, 240).0[0] > 175);
}

#[test]
fn hard_mode_bubble_crosses_the_tips_route() {
    let spec = SequenceOptions::hard();
    let frames = simulate_sequence(&spec).unwrap();
    let r = checked_renderer(spec.scene.clone()).unwrap();
    let occluded: Vec<usize> = frames
        .iter()
        .filter(|f| r.truth_tip(f.frame, f.tip_lateral_mm).unwrap().occluded)
        .map(|f| f.frame)
        .collect();
    assert!(occluded.len() >= 5, "occluded frames: {occluded:?}");
    assert!(occluded.len() < 100, "occluded frames: {occluded:?}");
    // The jump: 3 mm more from frame 360 on, against the same scene without it.
    let plain = simulate_sequence(&SequenceOptions::default()).unwrap();
    assert_abs_diff_eq!(
        frames[359].tip_lateral_mm,
        plain[359].tip_lateral_mm,
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(
        frames[360].tip_lateral_mm - plain[360].tip_lateral_mm,
        3.0,
        epsilon = 1e-12
    );
    let dropped: Vec<usize> = frames
        .iter()
        .filter(|f| f.dropped)
        .map(|f| f.frame)
        .collect();
    assert_eq!(dropped, HARD_DROPPED_FRAMES);
}

#[test]
fn the_bubble_occludes_the_strip() {
    let scene = Scene {
        bubble: Some(
            Bubble::builder(12.0, [320.0, 200.0], [0.0, 0.0], 0)
                .build()
                .unwrap(),
        ),
        ..clean()
    };
    let (img, t) = checked_renderer(scene).unwrap().render(0, 0.0).unwrap();
    assert!(!t.occluded);
    // The core is bright even where the strip passes behind it; the rim is dark.
    assert_eq!(img.get_pixel(320, 200).0[0], 225);
    assert_eq!(img.get_pixel(331, 200).0[0], 60);
    assert_eq!(img.get_pixel(320, 150).0[0], 40);
    let covering = Scene {
        bubble: Some(
            Bubble::builder(10.0, [330.0, 350.0], [-1.0, 0.0], 5)
                .build()
                .unwrap(),
        ),
        ..clean()
    };
    let r = checked_renderer(covering).unwrap();
    assert!(
        !r.truth_tip(0, 0.0).unwrap().occluded,
        "absent before first_frame"
    );
    assert!(
        r.truth_tip(5, 0.0).unwrap().occluded,
        "tip 10.3 px from the centre"
    );
    assert!(r.truth_tip(10, 0.0).unwrap().occluded);
    assert!(!r.truth_tip(30, 0.0).unwrap().occluded);
}

#[test]
fn dropped_frames_are_not_delivered() {
    let spec = SequenceOptions {
        duration_s: 0.1,
        scene: Scene {
            dropped_frames: vec![1, 3, 4],
            ..Scene::default()
        },
        ..SequenceOptions::default()
    };
    let mut seen = Vec::new();
    let rows = render_sequence(&spec, |k, t_s, img, truth| {
        assert_eq!(img.dimensions(), (640, 480));
        assert_abs_diff_eq!(t_s, k as f64 / 60.0);
        assert!(truth.lateral_mm.abs() < 1.0);
        seen.push(k);
        Ok(())
    })
    .unwrap();
    assert_eq!(seen, [0, 2, 5]);
    assert_eq!(rows.iter().map(|r| r.frame).collect::<Vec<_>>(), [0, 2, 5]);
    // A callback error stops the sequence.
    let err = render_sequence(&spec, |_, _, _, _| {
        Err(Error::RouteLearning {
            reason: "stop".into(),
        })
    });
    assert!(matches!(err, Err(Error::RouteLearning { .. })));
}

#[test]
fn flicker_changes_mean_brightness_by_up_to_ten_percent() {
    let base = Scene {
        noise_sigma: 0.0,
        ..Scene::default()
    };
    let flickering = Scene {
        flicker: HARD_FLICKER,
        ..base.clone()
    };
    let (steady, _) = checked_renderer(base).unwrap().render(0, 0.0).unwrap();
    let mean = |img: &GrayImage| img.as_raw().iter().map(|&v| f64::from(v)).sum::<f64>();
    let reference = mean(&steady);
    let mut r = checked_renderer(flickering).unwrap();
    let mut img = GrayImage::new(1, 1);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for k in 0..40 {
        r.render_into(k, 0.0, &mut img).unwrap();
        let ratio = mean(&img) / reference;
        assert!((0.899..=1.101).contains(&ratio), "frame {k}: {ratio}");
        assert_abs_diff_eq!(ratio, r.flicker_gain(k), epsilon = 2e-3);
        lo = lo.min(ratio);
        hi = hi.max(ratio);
    }
    assert!(hi - lo > 0.1, "flicker range {lo}..{hi}");
}

#[test]
fn default_sequence_swings_the_tip() {
    let frames = simulate_sequence(&SequenceOptions::default()).unwrap();
    assert_eq!(frames.len(), 600);
    assert_abs_diff_eq!(frames[599].t_s, 599.0 / 60.0, epsilon = 1e-12);
    let peak = frames
        .iter()
        .map(|f| f.tip_lateral_mm.abs())
        .fold(0.0, f64::max);
    assert!((7.0..10.0).contains(&peak), "peak {peak} mm");
    for f in &frames {
        let t = (f.t_s / 1e-3).round() * 1e-3;
        assert_abs_diff_eq!(
            f.voltage_v,
            1.5 * (std::f64::consts::PI * t).sin(),
            epsilon = 1e-9
        );
        assert!(f.current_ma.abs() < 1e3 * 1.5 / 20.0 + 1e-9);
        assert!(!f.dropped);
    }
    assert!(frames[30].current_ma.abs() > 1.0);
}

#[test]
fn bad_input_gives_typed_errors() {
    let bad = |scene: Scene| checked_renderer(scene).err();
    for m in [0.0, -0.09, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            bad(Scene {
                mm_per_px: m,
                ..Scene::default()
            }),
            Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "mm_per_px",
                ..
            }))
        ));
    }
    assert!(matches!(
        bad(Scene {
            supersample: 0,
            ..Scene::default()
        }),
        Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "supersample",
            ..
        }))
    ));
    assert!(matches!(
        bad(Scene {
            clamp_px: [f64::NAN, 0.0],
            ..Scene::default()
        }),
        Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "clamp_px",
            ..
        }))
    ));
    assert!(matches!(
        bad(Scene {
            width_px: 0,
            ..Scene::default()
        }),
        Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "width_px",
            ..
        }))
    ));
    assert!(matches!(
        bad(Scene {
            noise_sigma: -1.0,
            ..Scene::default()
        }),
        Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "noise_sigma",
            ..
        }))
    ));
    assert!(matches!(
        bad(Scene {
            vignetting: 1.0,
            ..Scene::default()
        }),
        Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "vignetting",
            ..
        }))
    ));
    assert!(matches!(
        Bubble::builder(1.5, [0.0, 0.0], [0.0, 0.0], 0)
            .build()
            .err(),
        Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "bubble.radius_px",
            ..
        }))
    ));
    // A tip beyond reach: the image is left alone.
    let mut r = checked_renderer(Scene::default()).unwrap();
    let mut img = GrayImage::new(2, 2);
    for lateral in [18.2, -30.0, f64::NAN] {
        assert!(matches!(
            r.render_into(0, lateral, &mut img),
            Err(Error::Plant {
                source: ipmc_plant::Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "tip_lateral_mm",
                    ..
                })
            })
        ));
    }
    assert_eq!(img.dimensions(), (2, 2));
    // A drive too large for the strip.
    let spec = SequenceOptions {
        drive: ipmc_plant::signals::Signal::constant(4.0).unwrap(),
        duration_s: 1.0,
        ..SequenceOptions::default()
    };
    assert!(matches!(
        simulate_sequence(&spec),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "tip_lateral_mm",
            ..
        }))
    ));
    assert!(matches!(
        simulate_sequence(&SequenceOptions {
            fps: 0.0,
            ..SequenceOptions::default()
        }),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "fps",
            ..
        }))
    ));
}

#[test]
fn truth_csv_round_trips() {
    let dir = std::env::temp_dir().join(format!("ipmc-synth-truth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("truth.csv");
    let rows = [
        TruthRow {
            frame: 0,
            t_s: 0.0,
            tip_x_px: 320.0,
            tip_y_px: 347.777_777_777_777_8,
            lateral_mm: 0.0,
            occluded: false,
        },
        TruthRow {
            frame: 2,
            t_s: 2.0 / 60.0,
            tip_x_px: 321.123_456_789,
            tip_y_px: 347.1,
            lateral_mm: 0.1,
            occluded: true,
        },
    ];
    write_truth_csv(&path, &rows).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("frame,t_s,tip_x_px,tip_y_px,lateral_mm,occluded\n0,0,320,"));
    assert!(text.trim_end().ends_with(",1"));
    assert_eq!(read_truth_csv(&path).unwrap(), rows);
    std::fs::write(&path, "frame,t_s\n").unwrap();
    assert!(matches!(
        read_truth_csv(&path),
        Err(Error::Csv { line: 1, .. })
    ));
    std::fs::write(
        &path,
        "frame,t_s,tip_x_px,tip_y_px,lateral_mm,occluded\n1,0,x,0,0,0\n",
    )
    .unwrap();
    assert!(matches!(
        read_truth_csv(&path),
        Err(Error::Csv { line: 2, .. })
    ));
    assert!(matches!(
        read_truth_csv(dir.join("missing.csv")),
        Err(Error::Io { .. })
    ));
    assert!(matches!(
        write_truth_csv(dir.join("no/such/dir.csv"), &rows),
        Err(Error::Io { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Release timing: `cargo test -p ipmc-vision --release -- --ignored --nocapture render_time`.
#[test]
#[ignore = "timing, run in release"]
fn render_time_per_frame() {
    for (name, scene) in [
        ("default", Scene::default()),
        ("hard", Scene::hard()),
        (
            "supersample 8",
            Scene {
                supersample: 8,
                ..Scene::default()
            },
        ),
        (
            "no noise",
            Scene {
                noise_sigma: 0.0,
                ..Scene::default()
            },
        ),
        (
            "no noise, no blur",
            Scene {
                noise_sigma: 0.0,
                blur_sigma_px: 0.0,
                ..Scene::default()
            },
        ),
    ] {
        let mut r = checked_renderer(scene).unwrap();
        let mut img = GrayImage::new(640, 480);
        let n = 600;
        let start = std::time::Instant::now();
        for k in 0..n {
            let lateral = 8.5 * (k as f64 * 0.05).sin();
            r.render_into(k, lateral, &mut img).unwrap();
        }
        let per = start.elapsed().as_secs_f64() / n as f64;
        println!("{name}: {:.3} ms per 640x480 frame", per * 1e3);
    }
    let start = std::time::Instant::now();
    let _ = checked_renderer(Scene::default()).unwrap();
    println!(
        "Renderer::new: {:.3} ms",
        start.elapsed().as_secs_f64() * 1e3
    );
}

#[test]
fn blurred_pixels_match_brute_force_integration() {
    // With blur, a pixel is the integral of the strip against its response
    // P(x, y) = p(x)p(y), p(x) = Φ((x + ½)/σ) − Φ((x − ½)/σ): brute force on a 1/48 px grid
    // (itself good to ~1e-4) around the tip, the end-face zone and the body next to it.
    use super::profile::normal_cdf;
    let sigma = DEFAULT_BLUR_SIGMA_PX;
    let g = StripGeometry::default();
    let h_mm = g.thickness_mm();
    let p = |x: f64| normal_cdf((x + 0.5) / sigma) - normal_cdf((x - 0.5) / sigma);
    let (n, half) = (48usize, 3.25_f64);
    let steps = (2.0 * half * n as f64) as usize;
    let offsets: Vec<f64> = (0..steps)
        .map(|k| -half + (k as f64 + 0.5) / n as f64)
        .collect();
    let weights: Vec<f64> = offsets.iter().map(|&o| p(o) / n as f64).collect();
    for (phi, clamp, lateral) in [
        (std::f64::consts::FRAC_PI_2, [320.0, 70.0], 0.4),
        (0.9, [200.3, 60.6], -9.7),
    ] {
        let scene = Scene {
            rest_angle_rad: phi,
            clamp_px: clamp,
            blur_sigma_px: sigma,
            supersample: 8,
            ..clean()
        };
        let mut r = checked_renderer(scene.clone()).unwrap();
        r.render(0, lateral).unwrap();
        let levels = r.levels_of_last_frame();
        let kappa = g.curvature_for_tip(lateral).unwrap();
        let tip = r.truth_tip(0, lateral).unwrap();
        let mut worst: f64 = 0.0;
        let mut count = 0;
        for dy in -9..=9 {
            for dx in -9..=9 {
                let (x, y) = (
                    tip.x_px.round() + f64::from(dx),
                    tip.y_px.round() + f64::from(dy),
                );
                let level = f64::from(levels[y as usize * 640 + x as usize]);
                let rendered = (185.0 - level) / 145.0;
                let mut brute = 0.0;
                for (oy, wy) in offsets.iter().zip(&weights) {
                    for (ox, wx) in offsets.iter().zip(&weights) {
                        let c = strip_coordinates(kappa, scene.strip_point_mm([x + ox, y + oy]));
                        if c.offset_mm.abs() <= 0.5 * h_mm
                            && (0.0..=g.length_mm()).contains(&c.arc_mm)
                        {
                            brute += wx * wy;
                        }
                    }
                }
                if rendered.max(brute) > 1e-3 {
                    if (rendered - brute).abs() > 1e-3 {
                        println!(
                            "dx {dx} dy {dy} rendered {rendered:.5} brute {brute:.5} err {:+.5}",
                            rendered - brute
                        );
                    }
                    count += 1;
                    worst = worst.max((rendered - brute).abs());
                }
            }
        }
        assert!(count > 40, "{count}");
        assert!(worst < 6e-4, "phi {phi} lateral {lateral}: worst {worst}");
    }
}

#[test]
fn end_face_quadrature_converges() {
    // 4 × 4 (the default) and 8 × 8 sub-cells against 16 × 16 around the tip, blurred.
    for (phi, clamp, lateral) in [
        (std::f64::consts::FRAC_PI_2, [320.0, 70.0], 0.4),
        (0.9, [200.3, 60.6], -9.7),
    ] {
        let render = |supersample: u32| {
            let scene = Scene {
                supersample,
                rest_angle_rad: phi,
                clamp_px: clamp,
                blur_sigma_px: DEFAULT_BLUR_SIGMA_PX,
                ..clean()
            };
            let mut r = checked_renderer(scene).unwrap();
            r.render(0, lateral).unwrap();
            (r.levels_of_last_frame(), r.truth_tip(0, lateral).unwrap())
        };
        let (fine, tip) = render(16);
        for (supersample, tolerance) in [(DEFAULT_SUPERSAMPLE, 3e-3), (8, 5e-4)] {
            let (coarse, _) = render(supersample);
            let mut worst: f64 = 0.0;
            for dy in -9..=9 {
                for dx in -9..=9 {
                    let x = tip.x_px.round() as i64 + dx;
                    let y = tip.y_px.round() as i64 + dy;
                    let i = y as usize * 640 + x as usize;
                    worst = worst.max(f64::from((coarse[i] - fine[i]).abs()) / 145.0);
                }
            }
            assert!(
                worst < tolerance,
                "{supersample}: lateral {lateral}: {worst}"
            );
        }
    }
}

#[test]
fn highlight_adds_a_gaussian_stripe_across_the_strip() {
    // A 25 px thick strip (0.01 mm/px) hanging down: t = x − 320 px across it.
    let highlight = Highlight::new(250.0, 0.1, 0.5).unwrap();
    let scene = Scene {
        mm_per_px: 0.01,
        highlight: Some(highlight),
        ..clean()
    }
    .with_rest_tip_px([320.0, 400.0]);
    let mut r = checked_renderer(scene.clone()).unwrap();
    r.render(0, 0.0).unwrap();
    let levels = r.levels_of_last_frame();
    let (sigma, centre) = (0.1 * 25.0, 0.5 * 12.5);
    for x in 309..=331 {
        let t = f64::from(x) - 320.0;
        let want = 40.0 + (250.0 - 40.0) * (-0.5 * ((t - centre) / sigma).powi(2)).exp();
        let got = f64::from(levels[200 * 640 + x as usize]);
        assert!((got - want).abs() < 2e-3, "x {x}: {got} against {want}");
    }
    // The peak is on the +lateral side (image right for the hanging strip).
    let row = &levels[200 * 640..201 * 640];
    let peak = (300..340)
        .max_by(|&a, &b| row[a].total_cmp(&row[b]))
        .unwrap();
    assert_eq!(peak, 326);
    // Edge pixels are weighted by their coverage: the strip's total darkness below the
    // background is unchanged far from the stripe (offset −1 moves it to the −lateral edge).
    for bad in [
        (250.0, 0.0, 0.5),
        (250.0, 1.5, 0.5),
        (250.0, 0.1, -1.2),
        (256.0, 0.1, 0.5),
        (f64::NAN, 0.1, 0.5),
    ] {
        let err = Highlight::new(bad.0, bad.1, bad.2).err();
        assert!(
            matches!(err, Some(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) if name.starts_with("highlight.")),
            "{bad:?}: {err:?}"
        );
    }
}

#[test]
fn gradient_scales_background_and_strip_linearly() {
    let scene = Scene {
        gradient: [0.2, -0.1],
        ..clean()
    };
    let mut r = checked_renderer(scene.clone()).unwrap();
    r.render(0, 0.0).unwrap();
    let levels = r.levels_of_last_frame();
    let gain = |x: f64, y: f64| 1.0 + 0.2 * (x - 319.5) / 320.0 - 0.1 * (y - 239.5) / 240.0;
    for (x, y) in [
        (0u32, 0u32),
        (639, 0),
        (0, 479),
        (639, 479),
        (100, 300),
        (500, 100),
    ] {
        let want = 185.0 * gain(f64::from(x), f64::from(y));
        let got = f64::from(levels[y as usize * 640 + x as usize]);
        assert!(
            (got - want).abs() < 1e-3,
            "({x}, {y}): {got} against {want}"
        );
    }
    // The strip is lit alike: its level scales with the same gain.
    let want = 40.0 * gain(320.0, 200.0);
    assert!((f64::from(levels[200 * 640 + 320]) - want).abs() < 1e-3);
    // 20 % at the frame's right edge (x = 639.5), the left edge 20 % darker.
    assert_abs_diff_eq!(gain(639.5, 239.5), 1.2, epsilon = 1e-12);
    assert_abs_diff_eq!(gain(-0.5, 239.5), 0.8, epsilon = 1e-12);
    for bad in [
        [0.6, 0.4],
        [-1.0, 0.0],
        [f64::NAN, 0.0],
        [0.0, f64::INFINITY],
    ] {
        assert!(matches!(
            checked_renderer(Scene {
                gradient: bad,
                ..Scene::default()
            })
            .err(),
            Some(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "gradient",
                ..
            }))
        ));
    }
}

#[test]
fn a_bright_strip_on_a_dark_background_has_its_area() {
    // Either polarity: Σ(background − level) is the area times (background − strip).
    let scene = Scene {
        background_level: 40.0,
        strip_level: 200.0,
        rest_angle_rad: 0.0,
        clamp_px: [170.3, 240.6],
        blur_sigma_px: 0.6,
        ..clean()
    };
    let mut r = checked_renderer(scene).unwrap();
    let mut img = GrayImage::new(1, 1);
    let area_px2 = 25.0 * 0.25 / (0.09 * 0.09);
    for lateral in [0.0, 3.3, -8.0] {
        r.render_into(0, lateral, &mut img).unwrap();
        let rel = total_darkness(&r, 40.0) / ((40.0 - 200.0) * area_px2) - 1.0;
        assert!(rel.abs() < 1e-3, "lateral {lateral}: {rel}");
    }
    // Straight, pointing right: bright 10 px inside the tip, dark 10 px beyond it.
    let t = r.render_into(0, 0.0, &mut img).unwrap();
    let y = t.y_px.round() as u32;
    assert!(img.get_pixel(t.x_px.round() as u32 - 10, y).0[0] > 180);
    assert_eq!(img.get_pixel(t.x_px.round() as u32 + 10, y).0[0], 40);
}

/// Brute-force blurred coverage of pixel (x, y): the inside test on a 1/48 px grid weighted
/// by the pixel's response (box ⊗ Gaussian of σ = `sigma`), as in
/// `blurred_pixels_match_brute_force_integration`.
fn brute_blurred_coverage(scene: &Scene, kappa: f64, x: f64, y: f64, sigma: f64) -> f64 {
    use super::profile::normal_cdf;
    let g = scene.geometry;
    let h_mm = g.thickness_mm();
    let p = |o: f64| normal_cdf((o + 0.5) / sigma) - normal_cdf((o - 0.5) / sigma);
    let n = 48usize;
    let half = 0.5 + 4.5 * sigma;
    let steps = (2.0 * half * n as f64).ceil() as usize;
    let offsets: Vec<f64> = (0..steps)
        .map(|k| -half + (k as f64 + 0.5) / n as f64)
        .collect();
    let weights: Vec<f64> = offsets.iter().map(|&o| p(o) / n as f64).collect();
    let mut brute = 0.0;
    for (oy, wy) in offsets.iter().zip(&weights) {
        for (ox, wx) in offsets.iter().zip(&weights) {
            let c = strip_coordinates(kappa, scene.strip_point_mm([x + ox, y + oy]));
            if c.offset_mm.abs() <= 0.5 * h_mm && (0.0..=g.length_mm()).contains(&c.arc_mm) {
                brute += wx * wy;
            }
        }
    }
    brute
}

#[test]
fn the_microscope_views_end_face_is_exact_at_any_angle() {
    // A 377 px wide end face, the strip entering from the top edge (rolled 0.2 rad: a face
    // within a few mrad of a pixel row would alias the brute force's 1/48 px grid), then
    // from a corner at 45° (the face cut into many quadrature tiles): pixels at the face's
    // centre, quarters and corners against brute-force integration.
    let sigma = DEFAULT_BLUR_SIGMA_PX;
    let quiet = Scene {
        noise_sigma: 0.0,
        texture_amplitude: 0.0,
        vignetting: 0.0,
        ..Scene::microscope()
    };
    let rolled = Scene {
        rest_angle_rad: std::f64::consts::FRAC_PI_2 + 0.2,
        ..quiet.clone()
    }
    .with_rest_tip_px([960.0, 648.0]);
    let diagonal = Scene {
        rest_angle_rad: std::f64::consts::FRAC_PI_4,
        ..quiet.clone()
    }
    .with_rest_tip_px([1100.0, 700.0]);
    // 0.5 µm/px: 400 px thick, 50 000 px long, no clamp block.
    let finest = Scene {
        mm_per_px: 0.0005,
        rest_angle_rad: std::f64::consts::FRAC_PI_2 + 0.5,
        ..quiet.clone()
    }
    .with_rest_tip_px([960.0, 540.0]);
    for (scene, lateral) in [(rolled, 0.0613), (diagonal, -0.0437), (finest, 0.071)] {
        let mut r = checked_renderer(scene.clone()).unwrap();
        let mut img = GrayImage::new(1, 1);
        let truth = r.render_into(0, lateral, &mut img).unwrap();
        assert_eq!(img.dimensions(), (1920, 1080));
        let levels = r.levels_of_last_frame();
        let g = scene.geometry;
        let kappa = g.curvature_for_tip(lateral).unwrap();
        // The face's direction across the strip at s = L.
        let (a, n) = scene.axes();
        let psi = kappa * g.length_mm();
        let e = [
            -psi.sin() * a[0] + psi.cos() * n[0],
            -psi.sin() * a[1] + psi.cos() * n[1],
        ];
        let h_px = 0.5 * g.thickness_mm() / scene.mm_per_px;
        let mut worst: f64 = 0.0;
        for f in [-1.0, -0.5, 0.0, 0.5, 1.0] {
            let c = [truth.x_px + f * h_px * e[0], truth.y_px + f * h_px * e[1]];
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let (x, y) = (c[0].round() + f64::from(dx), c[1].round() + f64::from(dy));
                    let brute = brute_blurred_coverage(&scene, kappa, x, y, sigma);
                    let level = f64::from(levels[y as usize * 1920 + x as usize]);
                    let rendered = (185.0 - level) / 145.0;
                    worst = worst.max((rendered - brute).abs());
                }
            }
        }
        // 4 × 4 sub-cells: 2.6e-3 at the corners, as in the default scene.
        assert!(worst < 3e-3, "phi {}: worst {worst}", scene.rest_angle_rad);
        // Deep inside the strip it is the strip; beyond the end the background.
        let at = |k: f64| {
            let x = (truth.x_px + k * a[0]).round() as usize;
            let y = (truth.y_px + k * a[1]).round() as usize;
            levels[y * 1920 + x]
        };
        assert_abs_diff_eq!(f64::from(at(-100.0)), 40.0, epsilon = 1e-3);
        assert_abs_diff_eq!(f64::from(at(100.0)), 185.0, epsilon = 1e-3);
        // The corner zones and the face's closed form against quadrature over the whole
        // face: no hole, and within the quadrature's own error (2.6e-3 of 145 levels).
        let mut one_box = checked_renderer(scene.clone()).unwrap();
        one_box.set_face_closed_form(false);
        one_box.render_into(0, lateral, &mut img).unwrap();
        let reference = one_box.levels_of_last_frame();
        let diff = levels
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            diff < 0.4,
            "phi {}: {diff} grey levels",
            scene.rest_angle_rad
        );
    }
}

#[test]
fn the_strip_can_enter_from_any_edge_with_or_without_a_clamp_block() {
    let base = Scene {
        noise_sigma: 0.0,
        ..Scene::microscope()
    };
    let centre = [960.0, 540.0];
    for phi in [
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::PI,
        -std::f64::consts::FRAC_PI_2,
        0.35,
    ] {
        let scene = Scene {
            rest_angle_rad: phi,
            ..base.clone()
        }
        .with_rest_tip_px(centre);
        let mut r = checked_renderer(scene.clone()).unwrap();
        let (img, t) = r.render(0, 0.0).unwrap();
        assert_abs_diff_eq!(t.x_px, centre[0], epsilon = 1e-6);
        assert_abs_diff_eq!(t.y_px, centre[1], epsilon = 1e-6);
        let (a, _) = scene.axes();
        let at = |k: f64| {
            img.get_pixel(
                (centre[0] + k * a[0]).round() as u32,
                (centre[1] + k * a[1]).round() as u32,
            )
            .0[0]
        };
        assert!(at(-150.0) < 60, "phi {phi}: inside {}", at(-150.0));
        assert!(at(150.0) > 150, "phi {phi}: beyond {}", at(150.0));
        // A clamp block 47 000 px away changes nothing.
        let with_block = Scene {
            clamp: Some(ClampBlock::default()),
            ..scene
        };
        let (img2, _) = checked_renderer(with_block)
            .unwrap()
            .render(0, 0.0)
            .unwrap();
        assert_eq!(img.as_raw(), img2.as_raw(), "phi {phi}");
    }
}

#[test]
fn wide_strips_render_the_same_run_by_run_as_pixel_by_pixel() {
    // The microscope view (straight-ish, and at 45°), and a short 40 px thick strip bent
    // hard with both ends in view: the body pass's runs change no pixel.
    let bent = Scene {
        mm_per_px: 0.00625,
        geometry: StripGeometry::new(2.0, 0.25).unwrap(),
        clamp_px: [150.3, 80.7],
        rest_angle_rad: 0.5,
        clamp: None,
        ..Scene::default()
    };
    let diagonal = Scene {
        rest_angle_rad: std::f64::consts::FRAC_PI_4,
        ..Scene::microscope()
    }
    .with_rest_tip_px([1100.0, 700.0]);
    for (scene, laterals) in [
        (Scene::microscope(), [0.0, 0.08, -0.05]),
        (diagonal, [0.0, 0.03, -0.08]),
        (bent, [0.0, 1.0, -1.35]),
    ] {
        let mut fast = checked_renderer(scene.clone()).unwrap();
        let mut slow = fast.clone();
        slow.set_body_runs(false);
        let (mut a, mut b) = (GrayImage::new(1, 1), GrayImage::new(1, 1));
        for lateral in laterals {
            fast.render_into(3, lateral, &mut a).unwrap();
            slow.render_into(3, lateral, &mut b).unwrap();
            assert!(
                fast.levels_of_last_frame() == slow.levels_of_last_frame(),
                "phi {} lateral {lateral}",
                scene.rest_angle_rad
            );
            assert_eq!(a.as_raw(), b.as_raw());
        }
    }
}

/// Release timing of the envelope's large scenes:
/// `cargo test -p ipmc-vision --release -- --ignored --nocapture envelope_render_time`.
#[test]
#[ignore = "timing, run in release"]
fn envelope_render_time_per_frame() {
    let diagonal = Scene {
        rest_angle_rad: std::f64::consts::FRAC_PI_4,
        ..Scene::microscope()
    }
    .with_rest_tip_px([1100.0, 700.0]);
    for (name, scene, lateral_mm) in [
        ("default 640x480", Scene::default(), 5.0),
        ("microscope, from the top", Scene::microscope(), 0.05),
        ("microscope, face at 45°", diagonal.clone(), 0.05),
        (
            "microscope, face at 45°, one quadrature box per face, pixel by pixel",
            diagonal,
            0.05,
        ),
        (
            "microscope, blur 2 px",
            Scene {
                blur_sigma_px: 2.0,
                ..Scene::microscope()
            },
            0.05,
        ),
        (
            "1920x1080 at 0.03 mm/px, highlight",
            Scene {
                width_px: 1920,
                height_px: 1080,
                mm_per_px: 0.03,
                clamp_px: [960.0, 150.0],
                highlight: Some(Highlight::new(235.0, 0.12, 0.2).unwrap()),
                ..Scene::default()
            },
            5.0,
        ),
        (
            "3840x2160 at 0.015 mm/px",
            Scene {
                width_px: 3840,
                height_px: 2160,
                mm_per_px: 0.015,
                clamp_px: [1920.0, 200.0],
                ..Scene::default()
            },
            2.5,
        ),
    ] {
        let start = std::time::Instant::now();
        let mut r = checked_renderer(scene).unwrap();
        let new_ms = start.elapsed().as_secs_f64() * 1e3;
        if name.contains("pixel by pixel") {
            // The renderer before the corner zones and the body runs, for comparison.
            r.set_face_closed_form(false);
            r.set_body_runs(false);
        }
        let mut img = GrayImage::new(1, 1);
        let n = 40;
        let start = std::time::Instant::now();
        for k in 0..n {
            let lateral = lateral_mm * (k as f64 * 0.15).sin();
            r.render_into(k, lateral, &mut img).unwrap();
        }
        let per = start.elapsed().as_secs_f64() / n as f64;
        println!(
            "{name}: {:.2} ms per frame (Renderer::new {new_ms:.1} ms)",
            per * 1e3
        );
    }
}

#[test]
fn the_scene_description_round_trips_and_describes_the_view() {
    let spec = SequenceOptions {
        duration_s: 7.0,
        scene: Scene {
            rest_angle_rad: 0.0,
            clamp_px: [170.0, 240.0],
            background_level: 40.0,
            strip_level: 200.0,
            highlight: Some(Highlight::new(250.0, 0.2, -0.3).unwrap()),
            ..Scene::hard()
        },
        ..SequenceOptions::default()
    };
    let d = SceneDescription::new(&spec).unwrap();
    assert_eq!(d.frames, 420 - 5);
    assert_eq!(d.dropped_frames, HARD_DROPPED_FRAMES);
    assert_eq!(d.polarity, Polarity::BrightStrip);
    assert_abs_diff_eq!(d.contrast_levels, 160.0);
    assert_abs_diff_eq!(d.outward[0], 1.0);
    assert_abs_diff_eq!(d.lateral[1], -1.0); // clamped on the left, +lateral is up
    assert!(d.clamp_in_view && d.clamp_block && d.bubble);
    assert_abs_diff_eq!(d.rest_tip_px[0], 170.0 + 25.0 / 0.09, epsilon = 1e-9);
    let dir = std::env::temp_dir().join(format!("ipmc-synth-scene-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(SCENE_JSON);
    d.save_json(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"polarity\": \"bright_strip\""), "{text}");
    assert_eq!(SceneDescription::load_json(&path).unwrap(), d);
    std::fs::write(&path, "{}").unwrap();
    assert!(matches!(
        SceneDescription::load_json(&path),
        Err(Error::Decode { .. })
    ));
    // A highlight out of its range is refused when read, as Highlight::new refuses it.
    assert!(text.contains("\"width_frac\": 0.2"), "{text}");
    std::fs::write(
        &path,
        text.replace("\"width_frac\": 0.2", "\"width_frac\": 1.5"),
    )
    .unwrap();
    let err = SceneDescription::load_json(&path).unwrap_err();
    assert!(
        matches!(err, Error::Decode { .. }) && err.to_string().contains("highlight.width_frac"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// [`Renderer::new`] after the check [`Scene`]'s builder makes (the tests build bad scenes
/// directly to see each refused).
fn checked_renderer(scene: Scene) -> crate::Result<Renderer> {
    scene.check()?;
    Renderer::new(scene)
}
