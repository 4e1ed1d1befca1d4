//! The facade crate end to end: the re-exports fit together the way the later crates will use
//! them (a plant driven through the limit, its tip seen by the laser and the drive current).

use ipmc::plant::geometry::StripGeometry;
use ipmc::plant::sensors::{DriveCircuit, DriveCurrent, LaserSensor};
use ipmc::plant::signals::Signal;
use ipmc::plant::{DiscreteSystem, IpmcModel, PAPER_ALPHA, Saturation, model};

#[test]
fn a_sine_through_the_strip_seen_by_laser_and_current() {
    let ts_s = model::DEFAULT_TS_S;
    // The paper's Fig. 15 drive: a 0.5 V sinusoid (we take 0.1 Hz, "low frequency").
    let u = Signal::sine(0.1, 0.5, 0.0)
        .unwrap()
        .sample(ts_s, 20.0)
        .unwrap();
    let plant = IpmcModel::builder().beta(0.3).build().unwrap();
    let mut sim = plant
        .discretize(ts_s)
        .unwrap()
        .fixed_simulator::<2>()
        .unwrap();
    let mut current = DriveCurrent::new(DriveCircuit::default(), ts_s).unwrap();
    let (sat, strip, laser) = (
        Saturation::default(),
        StripGeometry::default(),
        LaserSensor::default(),
    );
    let (mut peak_tip_mm, mut peak_laser_mm, mut peak_ma) = (0.0_f64, 0.0_f64, 0.0_f64);
    for &v in &u {
        let tip_mm = sim.output() * PAPER_ALPHA;
        let reading = laser.read_mm(&strip, tip_mm).unwrap();
        assert!(reading.abs() <= tip_mm.abs() + 1e-12);
        peak_tip_mm = peak_tip_mm.max(tip_mm.abs());
        peak_laser_mm = peak_laser_mm.max(reading.abs());
        peak_ma = peak_ma.max(current.step(v).abs());
        sim.step(sat.apply(v));
    }
    // A few mm of bending; the laser, closer to the clamp, reads less (Fig. 15's remark).
    assert!(peak_tip_mm > 1.0 && peak_tip_mm < 5.0, "{peak_tip_mm}");
    assert!(peak_laser_mm < peak_tip_mm);
    // The current leads the voltage through the double layer: bounded by V/R_s = 25 mA.
    assert!(
        peak_ma > 0.0 && peak_ma <= 0.5 / 20.0 * 1000.0 + 1e-9,
        "{peak_ma}"
    );
}

#[test]
fn re_exports_are_the_same_types() {
    let h = ipmc::plant::model::paper_model(1e-3).unwrap();
    let e: ipmc::ident::Error = ipmc::plant::Error::ZeroLeadingDenominator.into();
    assert!(e.to_string().contains("leading denominator"));
    assert_eq!(h.order(), 2);
}

#[test]
fn experiment_rejects_bad_settings_and_references() {
    use ipmc::control::pid::Pid;
    use ipmc::experiment::{Error, ExperimentConfig, Feedback, run};
    let strip = ipmc::plant::IpmcModel::default();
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
    use ipmc::control::pid::Pid;
    use ipmc::experiment::{CameraSensor, ExperimentConfig, Feedback, run};
    let strip = ipmc::plant::IpmcModel::builder()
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
