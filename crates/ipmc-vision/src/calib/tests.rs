//! Tests of the calibration module: the acceptance test on rendered views, the typed errors,
//! the camera model and the pixel scale.

use std::path::PathBuf;
use std::time::Instant;

use approx::{assert_abs_diff_eq, assert_relative_eq};
use image::GrayImage;

use super::*;

const W: u32 = 640;
const H: u32 = 480;

fn truth() -> CameraModel {
    CameraModel {
        fx: 800.0,
        fy: 805.0,
        cx: 322.5,
        cy: 238.0,
        k1: -0.20,
        k2: 0.05,
        k3: 0.0,
        p1: 0.0008,
        p2: -0.0005,
    }
}

fn board() -> Checkerboard {
    Checkerboard::parse("9x6", 2.0).unwrap()
}

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ipmc-vision-calib-{}-{name}", std::process::id()))
}

fn rms(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let ss: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
        .sum();
    (ss / a.len() as f64).sqrt()
}

#[test]
fn acceptance_rendered_views_calibrate() {
    let start = Instant::now();
    let (camera, board) = (truth(), board());
    let poses = standard_poses(&camera, &board, W, H);
    assert!(poses.len() >= 10);
    let obj = board.object_points();
    let mut views = Vec::new();
    let mut worst_detection = 0.0f64;
    let mut all_detected = Vec::new();
    let mut all_truth = Vec::new();
    for (i, pose) in poses.iter().enumerate() {
        let img = render_board(&camera, pose, &board, W, H, 2.0, 1000 + i as u64).unwrap();
        let corners = find_corners(&img, &board).unwrap_or_else(|e| panic!("view {i}: {e}"));
        let expected: Vec<[f64; 2]> = obj.iter().map(|&o| camera.project(pose, o)).collect();
        let view_rms = rms(&corners, &expected);
        worst_detection = worst_detection.max(view_rms);
        all_detected.extend_from_slice(&corners);
        all_truth.extend_from_slice(&expected);
        views.push(corners);
    }
    let detection_rms = rms(&all_detected, &all_truth);
    let render_detect = start.elapsed();
    let cal = calibrate(&views, &board, W, H).unwrap();
    let c = cal.camera;
    eprintln!(
        "calib acceptance: {} views; corners vs truth RMS {detection_rms:.4} px (worst view \
         {worst_detection:.4}); reprojection RMS {:.4} px; fx {:.3} ({:+.4} %), fy {:.3} \
         ({:+.4} %), cx {:.3} ({:+.3} px), cy {:.3} ({:+.3} px), k1 {:.4}, k2 {:.4}, p1 {:.5}, \
         p2 {:.5}; render+detect {:.2?}, total {:.2?}",
        views.len(),
        cal.rms_px,
        c.fx,
        100.0 * (c.fx / 800.0 - 1.0),
        c.fy,
        100.0 * (c.fy / 805.0 - 1.0),
        c.cx,
        c.cx - 322.5,
        c.cy,
        c.cy - 238.0,
        c.k1,
        c.k2,
        c.p1,
        c.p2,
        render_detect,
        start.elapsed()
    );
    assert!(
        detection_rms < 0.1,
        "corner detection RMS {detection_rms} px"
    );
    assert!(cal.rms_px <= 0.1, "reprojection RMS {} px", cal.rms_px);
    assert_eq!(cal.per_view_rms_px.len(), views.len());
    assert_relative_eq!(c.fx, 800.0, max_relative = 0.005);
    assert_relative_eq!(c.fy, 805.0, max_relative = 0.005);
    assert_abs_diff_eq!(c.cx, 322.5, epsilon = 1.0);
    assert_abs_diff_eq!(c.cy, 238.0, epsilon = 1.0);
    // The measurement plane: the corners of view 0 map back to the board's mm.
    for (m, o) in views[0].iter().zip(&obj) {
        let p = cal.plane_mm(*m);
        assert_abs_diff_eq!(p[0], o[0], epsilon = 0.02);
        assert_abs_diff_eq!(p[1], o[1], epsilon = 0.02);
    }
}

#[test]
fn too_few_views_is_a_typed_error() {
    let (camera, board) = (truth(), board());
    let poses = standard_poses(&camera, &board, W, H);
    let obj = board.object_points();
    let views: Vec<Vec<[f64; 2]>> = poses[..2]
        .iter()
        .map(|p| obj.iter().map(|&o| camera.project(p, o)).collect())
        .collect();
    match calibrate(&views, &board, W, H) {
        Err(Error::Calibration { reason }) => {
            assert!(reason.contains("at least 3 views"), "{reason}")
        }
        other => panic!("expected a calibration error, got {other:?}"),
    }
    let mut short = views.clone();
    short.push(views[0][..41].to_vec());
    match calibrate(&short, &board, W, H) {
        Err(Error::Calibration { reason }) => {
            assert!(reason.starts_with("view 2: 41 corners"), "{reason}")
        }
        other => panic!("expected a calibration error, got {other:?}"),
    }
    assert!(matches!(
        calibrate(&short, &board, 0, H),
        Err(Error::ImageTooSmall { .. })
    ));
}

#[test]
fn exact_corners_recover_the_camera() {
    // Noise-free corners: the solver itself must be exact.
    let (camera, board) = (truth(), board());
    let obj = board.object_points();
    let views: Vec<Vec<[f64; 2]>> = standard_poses(&camera, &board, W, H)
        .iter()
        .map(|p| obj.iter().map(|&o| camera.project(p, o)).collect())
        .collect();
    let cal = calibrate(&views, &board, W, H).unwrap();
    assert!(cal.rms_px < 1e-6, "rms {}", cal.rms_px);
    assert_relative_eq!(cal.camera.fx, camera.fx, max_relative = 1e-6);
    assert_relative_eq!(cal.camera.fy, camera.fy, max_relative = 1e-6);
    assert_abs_diff_eq!(cal.camera.cx, camera.cx, epsilon = 1e-4);
    assert_abs_diff_eq!(cal.camera.cy, camera.cy, epsilon = 1e-4);
    assert_abs_diff_eq!(cal.camera.k1, camera.k1, epsilon = 1e-5);
    assert_abs_diff_eq!(cal.camera.k2, camera.k2, epsilon = 1e-4);
    assert_abs_diff_eq!(cal.camera.p1, camera.p1, epsilon = 1e-6);
    assert_abs_diff_eq!(cal.camera.p2, camera.p2, epsilon = 1e-6);
    // With k3 free, the fit stays exact.
    let options = CalibrateOptions {
        estimate_k3: true,
        ..CalibrateOptions::default()
    };
    let cal3 = calibrate_with(&views, &board, W, H, &options).unwrap();
    assert!(cal3.rms_px < 1e-4, "rms {}", cal3.rms_px);
}

#[test]
fn blank_and_occluded_images_say_how_many_corners() {
    let board = board();
    let mut blank = GrayImage::from_pixel(W, H, image::Luma([200]));
    // Noise alone must not produce corners.
    let noisy = render_board(
        &truth(),
        &Pose {
            rotation: [0.0; 3],
            translation_mm: [0.0, 0.0, -10.0], // board behind the camera: all background
        },
        &board,
        W,
        H,
        2.0,
        7,
    )
    .unwrap();
    for img in [&blank, &noisy] {
        match find_corners(img, &board) {
            Err(Error::Calibration { reason }) => {
                assert!(reason.contains("found 0 of 54 corners"), "{reason}")
            }
            other => panic!("expected a calibration error, got {other:?}"),
        }
    }
    // Cover the right third of a frontal view: some corners remain.
    let camera = truth();
    let pose = standard_poses(&camera, &board, W, H)[0];
    let mut img = render_board(&camera, &pose, &board, W, H, 2.0, 3).unwrap();
    for y in 0..H {
        for x in 2 * W / 3..W {
            img.put_pixel(x, y, image::Luma([128]));
        }
    }
    let err = find_corners_in_views(&[img], &board).unwrap_err();
    let Error::Calibration { reason } = err else {
        panic!("expected a calibration error, got {err:?}")
    };
    assert!(reason.starts_with("view 0: found "), "{reason}");
    let found: usize = reason["view 0: found ".len()..]
        .split(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(found > 0 && found < 54, "{reason}");
    // Too small to search.
    blank = GrayImage::new(10, 10);
    assert!(matches!(
        find_corners(&blank, &board),
        Err(Error::ImageTooSmall {
            width: 10,
            height: 10,
            ..
        })
    ));
}

#[test]
fn board_specs() {
    let b: Checkerboard = "9x6".parse().unwrap();
    assert_eq!(
        (b.inner_cols(), b.inner_rows(), b.corner_count()),
        (9, 6, 54)
    );
    let b = Checkerboard::parse(" 7X5 ", 2.5).unwrap();
    assert_eq!((b.inner_cols(), b.inner_rows()), (7, 5));
    assert_abs_diff_eq!(b.square_mm(), 2.5);
    let pts = b.object_points();
    assert_eq!(pts.len(), 35);
    // Row 1, column 1.
    for (got, want) in pts[8].iter().zip([2.5, 2.5, 0.0]) {
        assert_abs_diff_eq!(*got, want);
    }
    for bad in ["9x", "0x6", "x6", "9x6x2", "9*6", "", "1x6", "-3x6"] {
        assert!(
            matches!(
                bad.parse::<Checkerboard>(),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "board inner corners",
                    ..
                }))
            ),
            "{bad:?} accepted"
        );
    }
    for square in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Checkerboard::parse("9x6", square),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "square_mm",
                ..
            }))
        ));
    }
    assert!(matches!(
        Checkerboard::new(1, 6, 1.0),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "inner_cols",
            ..
        }))
    ));
}

#[test]
fn project_and_undistort_round_trip() {
    let camera = truth();
    let pose = Pose {
        rotation: [0.2, -0.3, 0.1],
        translation_mm: [-5.0, 3.0, 60.0],
    };
    for &p in &[
        [0.0, 0.0, 0.0],
        [10.0, -8.0, 0.0],
        [-20.0, 15.0, 5.0],
        [30.0, 20.0, -4.0],
    ] {
        let px = camera.project(&pose, p);
        let [x, y] = camera.undistort_pixel(px);
        let c = pose.to_camera(p);
        assert_abs_diff_eq!(x, c[0] / c[2], epsilon = 1e-12);
        assert_abs_diff_eq!(y, c[1] / c[2], epsilon = 1e-12);
    }
    // Over the whole frame, undistort ∘ distort is the identity.
    for v in (0..=480).step_by(40) {
        for u in (0..=640).step_by(40) {
            let n = camera.undistort_pixel([f64::from(u), f64::from(v)]);
            let back = camera.normalised_to_pixel(n);
            assert_abs_diff_eq!(back[0], f64::from(u), epsilon = 1e-9);
            assert_abs_diff_eq!(back[1], f64::from(v), epsilon = 1e-9);
        }
    }
    // Distortion-free: the pinhole.
    let pin = CameraModel::pinhole(800.0, 800.0, 320.0, 240.0);
    let px = pin.project(
        &Pose {
            rotation: [0.0; 3],
            translation_mm: [0.0, 0.0, 100.0],
        },
        [10.0, 5.0, 0.0],
    );
    assert_abs_diff_eq!(px[0], 400.0, epsilon = 1e-12);
    assert_abs_diff_eq!(px[1], 280.0, epsilon = 1e-12);
    // Behind the camera: NaN, not a mirrored pixel.
    assert!(
        pin.project(
            &Pose {
                rotation: [0.0; 3],
                translation_mm: [0.0, 0.0, -1.0]
            },
            [0.0; 3]
        )[0]
        .is_nan()
    );
}

#[test]
fn plane_mm_and_local_scale() {
    // A frontal board at 50 mm under a pinhole: 800 px per unit → 50/800 mm per px.
    let cal = Calibration {
        camera: CameraModel::pinhole(800.0, 800.0, 320.0, 240.0),
        board: board(),
        views: vec![Pose {
            rotation: [0.0; 3],
            translation_mm: [-8.0, -5.0, 50.0],
        }],
        rms_px: 0.0,
        per_view_rms_px: vec![0.0],
        image_width: W,
        image_height: H,
    };
    let p = cal.plane_mm([320.0, 240.0]);
    assert_abs_diff_eq!(p[0], 8.0, epsilon = 1e-12);
    assert_abs_diff_eq!(p[1], 5.0, epsilon = 1e-12);
    assert_abs_diff_eq!(
        cal.mm_per_px_at([100.0, 50.0]),
        50.0 / 800.0,
        epsilon = 1e-9
    );
    let px = cal.plane_to_px([3.0, -2.0]);
    let back = cal.plane_mm(px);
    assert_abs_diff_eq!(back[0], 3.0, epsilon = 1e-9);
    assert_abs_diff_eq!(back[1], -2.0, epsilon = 1e-9);
    // A distorted, tilted camera: plane_mm inverts plane_to_px.
    let tilted = Calibration {
        camera: truth(),
        views: vec![Pose {
            rotation: [0.3, -0.2, 0.1],
            translation_mm: [-8.0, -5.0, 50.0],
        }],
        ..cal.clone()
    };
    for q in [[0.0, 0.0], [16.0, 10.0], [-2.0, 11.0]] {
        let back = tilted.plane_mm(tilted.plane_to_px(q));
        assert_abs_diff_eq!(back[0], q[0], epsilon = 1e-9);
        assert_abs_diff_eq!(back[1], q[1], epsilon = 1e-9);
    }
    let no_views = Calibration {
        views: Vec::new(),
        ..cal
    };
    assert!(no_views.plane_mm([1.0, 1.0])[0].is_nan());
}

#[test]
fn json_round_trip_and_errors() {
    let (camera, board) = (truth(), board());
    let obj = board.object_points();
    let views: Vec<Vec<[f64; 2]>> = standard_poses(&camera, &board, W, H)[..4]
        .iter()
        .map(|p| obj.iter().map(|&o| camera.project(p, o)).collect())
        .collect();
    let cal = calibrate(&views, &board, W, H).unwrap();
    let path = temp_path("round-trip.json");
    cal.save_json(&path).unwrap();
    let back = Calibration::load_json(&path).unwrap();
    assert_eq!(back, cal);
    std::fs::write(&path, "{\"camera\": {\"fx\": 800.0").unwrap();
    match Calibration::load_json(&path) {
        Err(Error::Decode { path: p, .. }) => assert_eq!(p, path),
        other => panic!("expected a decode error, got {other:?}"),
    }
    let _ = std::fs::remove_file(&path);
    let missing = temp_path("missing.json");
    match Calibration::load_json(&missing) {
        Err(Error::Io { path: p, .. }) => assert_eq!(p, missing),
        other => panic!("expected an I/O error, got {other:?}"),
    }
    let dir = temp_path("no-such-dir").join("out.json");
    assert!(matches!(cal.save_json(&dir), Err(Error::Io { .. })));
}

#[test]
fn pixel_scale() {
    let s = PixelScale::new(0.05).unwrap();
    assert_abs_diff_eq!(s.mm_per_px(), 0.05);
    assert_abs_diff_eq!(s.to_mm(20.0), 1.0, epsilon = 1e-12);
    assert_abs_diff_eq!(s.to_px(1.0), 20.0, epsilon = 1e-12);
    assert_abs_diff_eq!(PixelScale::default().mm_per_px(), PAPER_MM_PER_PX);
    // A 25 mm strip spanning a 3-4-5 triangle of 300 × 400 px: 500 px.
    let r = PixelScale::from_reference(25.0, [10.0, 20.0], [310.0, 420.0]).unwrap();
    assert_abs_diff_eq!(r.mm_per_px(), 0.05, epsilon = 1e-15);
    for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            PixelScale::new(bad),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "mm_per_px",
                ..
            }))
        ));
    }
    assert!(matches!(
        PixelScale::from_reference(25.0, [1.0, 2.0], [1.0, 2.0]),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "reference length (px)",
            ..
        }))
    ));
    assert!(matches!(
        PixelScale::from_reference(25.0, [f64::NAN, 2.0], [1.0, 2.0]),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "reference point (px)",
            ..
        }))
    ));
    assert!(matches!(
        PixelScale::from_reference(0.0, [0.0, 0.0], [1.0, 2.0]),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "length_mm",
            ..
        }))
    ));
}

#[test]
fn render_errors_and_poses_in_frame() {
    let (camera, board) = (truth(), board());
    let pose = standard_poses(&camera, &board, W, H)[0];
    assert!(matches!(
        render_board(&camera, &pose, &board, 0, H, 0.0, 0),
        Err(Error::ImageTooSmall { .. })
    ));
    assert!(render_board(&camera, &pose, &board, W, H, -1.0, 0).is_err());
    // Every corner of every standard pose is well inside the frame.
    for p in standard_poses(&camera, &board, W, H) {
        for o in board.object_points() {
            let [u, v] = camera.project(&p, o);
            assert!(u > 20.0 && v > 20.0 && u < 620.0 && v < 460.0, "({u}, {v})");
        }
    }
    // Noise-free rendering is deterministic and two-toned on the board.
    let a = render_board(&camera, &pose, &board, W, H, 0.0, 1).unwrap();
    let b = render_board(&camera, &pose, &board, W, H, 0.0, 2).unwrap();
    assert_eq!(a, b);
}

#[test]
fn corner_order_follows_the_image_not_the_board() {
    // The board turned upside down (160° in the image): corner 0 is still the one at the
    // top-left as seen, i.e. the board's last object point.
    let (camera, board) = (truth(), board());
    let base = standard_poses(&camera, &board, W, H)[0];
    let centre = nalgebra::Vector3::new(8.0, 5.0, 0.0);
    let rot =
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 160f64.to_radians());
    let t = nalgebra::Vector3::from(base.translation_mm) + centre - rot * centre;
    let rv = rot.scaled_axis();
    let pose = Pose {
        rotation: [rv.x, rv.y, rv.z],
        translation_mm: [t.x, t.y, t.z],
    };
    let img = render_board(&camera, &pose, &board, W, H, 2.0, 11).unwrap();
    let corners = find_corners(&img, &board).unwrap();
    let mut expected: Vec<[f64; 2]> = board
        .object_points()
        .iter()
        .map(|&o| camera.project(&pose, o))
        .collect();
    expected.reverse();
    assert!(
        rms(&corners, &expected) < 0.05,
        "rms {}",
        rms(&corners, &expected)
    );
}
