//! The virtual experiment end to end: bad settings refused, the camera loop against the
//! frame-rate model and the laser.

#[test]
fn experiment_rejects_bad_settings_and_references() {
    use ipmc_control::pid::Pid;
    use ipmc_paper::experiment::{Error, ExperimentConfig, Feedback, run};
    let strip = ipmc_plant::IpmcModel::default();
    let mut pid = Pid::paper(0.01, 3.0, 0.0, 1.0 / 60.0).expect("pid");
    let mut config = ExperimentConfig::new(strip);
    let err = run(&config, &mut pid, &[], Feedback::TrueTipAtFrameRate).expect_err("empty");
    assert!(
        matches!(
            err,
            Error::InvalidParameter {
                name: "reference",
                ..
            }
        ),
        "{err}"
    );
    let err = run(&config, &mut pid, &[f64::NAN], Feedback::Laser).expect_err("nan");
    assert!(
        matches!(
            err,
            Error::InvalidParameter {
                name: "reference",
                ..
            }
        ),
        "{err}"
    );
    config.fps = 0.0;
    let err = run(&config, &mut pid, &[5.0], Feedback::TrueTipAtFrameRate).expect_err("fps");
    assert!(
        matches!(err, Error::InvalidParameter { name: "fps", .. }),
        "{err}"
    );
    config.fps = 5000.0;
    let err = run(&config, &mut pid, &[5.0], Feedback::TrueTipAtFrameRate).expect_err("fps");
    assert!(
        matches!(err, Error::InvalidParameter { name: "fps", .. }),
        "{err}"
    );
}

#[test]
fn camera_in_the_loop_matches_the_frame_rate_model() {
    use ipmc_control::pid::Pid;
    use ipmc_paper::experiment::{CameraSensor, ExperimentConfig, Feedback, run};
    let strip = ipmc_plant::IpmcModel::builder()
        .tau_r_s(4.64)
        .build()
        .expect("strip");
    let config = ExperimentConfig::new(strip);
    let r = vec![5.0; 3 * 60];
    let mut camera = CameraSensor::learn(&config).expect("route");
    let mut pid = Pid::paper(0.013, 3.53, 0.0008, 1.0 / 60.0).expect("pid");
    let cam = run(&config, &mut pid, &r, Feedback::Camera(&mut camera)).expect("camera loop");
    let mut pid = Pid::paper(0.013, 3.53, 0.0008, 1.0 / 60.0).expect("pid");
    let model = run(&config, &mut pid, &r, Feedback::TrueTipAtFrameRate).expect("model loop");
    assert_eq!(cam.frames, 180);
    assert_eq!(cam.lost_frames, 0);
    // The tracker's error (~0.005 mm) barely moves the loop: tips agree to a few µm.
    let worst = cam
        .trace
        .y
        .iter()
        .zip(&model.trace.y)
        .map(|(a, b)| (a - b).abs() * 1e3)
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "camera and model loops differ by {worst} mm");
    // The laser, 20 mm out on a 25 mm strip, reads about (20/25)² of the tip.
    let mut pid = Pid::paper(0.013, 3.53, 0.0, 1e-3).expect("pid");
    let laser = run(&config, &mut pid, &vec![2.0; 2000], Feedback::Laser).expect("laser");
    let (tip, spot) = (laser.trace.y[1999] * 1e3, laser.laser_mm[1999]);
    assert!((spot / tip - 0.64).abs() < 0.03, "{spot} / {tip}");
}
