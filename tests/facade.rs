//! The facade crate end to end: the re-exports fit together the way the later crates will use
//! them (a plant driven through the limit, its tip seen by the laser and the drive current).

use ipmc::plant::geometry::StripGeometry;
use ipmc::plant::sensors::{DriveCircuit, DriveCurrent, LaserSensor};
use ipmc::plant::signals::Signal;
use ipmc::plant::{DiscreteSystem, IpmcModel, Limit, model};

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
        Limit::default(),
        StripGeometry::default(),
        LaserSensor::default(),
    );
    let (mut peak_tip_mm, mut peak_laser_mm, mut peak_ma) = (0.0_f64, 0.0_f64, 0.0_f64);
    for &v in &u {
        let tip_mm = sim.output();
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
