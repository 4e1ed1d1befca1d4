//! The virtual experiment end to end: bad settings refused, the camera loop against the
//! frame-rate model and the laser.

use ipmc_control::closed_loop::run;
use ipmc_control::pid::Pid;
use ipmc_paper::experiment::{CameraSensor, Error, ExperimentOptions, LaserFeedback};

#[test]
fn experiment_rejects_bad_settings() {
    let strip = ipmc_plant::IpmcModel::default();
    for fps in [0.0, f64::NAN, 5000.0] {
        let err = ExperimentOptions::builder(strip)
            .fps(fps)
            .build()
            .expect_err("fps");
        assert!(
            matches!(
                err,
                Error::InvalidParameter(ipmc_plant::InvalidParameter { name: "fps", .. })
            ),
            "{err}"
        );
    }
    let err = ExperimentOptions::builder(strip)
        .plant_ts_s(-1.0)
        .build()
        .expect_err("plant_ts_s");
    assert!(
        matches!(
            err,
            Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "plant_ts_s",
                ..
            })
        ),
        "{err}"
    );
    let options = ExperimentOptions::builder(strip)
        .fps(30.0)
        .delay_frames(2)
        .build()
        .expect("valid");
    assert_eq!((options.fps(), options.delay_frames()), (30.0, 2));
}

#[test]
fn camera_in_the_loop_matches_the_frame_rate_model() {
    let strip = ipmc_plant::IpmcModel::builder()
        .tau_r_s(4.64)
        .build()
        .expect("strip");
    let config = ExperimentOptions::builder(strip).build().expect("options");
    let r = config.reference_mm(5.0, 3.0);
    let loop_x = config.loop_config().expect("loop");
    let mut camera = CameraSensor::learn(&config).expect("route");
    let mut pid = Pid::paper(0.013, 3.53, 0.0008, 1.0 / 60.0).expect("pid");
    let mut plant = config.plant().expect("plant");
    let cam = run(&mut plant, &mut pid, &mut camera, &r, &loop_x).expect("camera loop");
    let mut pid = Pid::paper(0.013, 3.53, 0.0008, 1.0 / 60.0).expect("pid");
    let mut model_camera = config.model_camera().expect("model camera");
    let mut plant = config.plant().expect("plant");
    let model = run(&mut plant, &mut pid, &mut model_camera, &r, &loop_x).expect("model loop");
    assert_eq!((cam.measurements, cam.missed), (180, 0));
    assert_eq!(camera.counts().frames, 180);
    assert_eq!(camera.counts().lost, 0);
    // The tracker's error (~0.005 mm) barely moves the loop: tips agree to a few µm.
    let worst = cam
        .y
        .iter()
        .zip(&model.y)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "camera and model loops differ by {worst} mm");
    // What the controller read is the camera's measurement, one frame behind the tip.
    assert!((cam.measured[2999] - cam.y[2999 - 17]).abs() < 0.05);
    // The laser, 20 mm out on a 25 mm strip, reads about (20/25)² of the tip.
    let mut pid = Pid::paper(0.013, 3.53, 0.0, 1e-3).expect("pid");
    let mut plant = config.plant().expect("plant");
    let r = config.reference_mm(2.0, 2.0);
    let laser = run(
        &mut plant,
        &mut pid,
        &mut LaserFeedback::new(&config),
        &r,
        &loop_x,
    )
    .expect("laser");
    let (tip, spot) = (laser.y[1999], config.laser_mm(&laser)[1999]);
    assert!((spot / tip - 0.64).abs() < 0.03, "{spot} / {tip}");
    assert!((laser.measured[1999] - spot).abs() < 1e-9);
}
