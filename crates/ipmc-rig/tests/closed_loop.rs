//! The executor against the emulator in one process (real pseudo-terminal, real pipe).

use ipmc_control::pid::Pid;
use ipmc_rig::camera::LiveCamera;
use ipmc_rig::drive::{SafeDrive, SerialDrive};
use ipmc_rig::emulator::{Emulator, EmulatorOptions};
use ipmc_rig::experiment::{self, Feedback, Row, RunOptions, StopReason, Task};
use std::time::Duration;

#[test]
fn pid_step_with_camera_feedback() {
    let (emulator, video) = Emulator::spawn(EmulatorOptions::default()).unwrap();
    let link = SerialDrive::open(emulator.link_path(), 500_000, Duration::from_secs(1)).unwrap();
    let mut drive = SafeDrive::new(link, 3.0, None).unwrap();
    let mut camera = LiveCamera::from_reader(video, "emulator").unwrap();
    let mut pid = Pid::paper(0.013, 3.53, 0.0008, 1.0 / 60.0).unwrap();
    let config = RunOptions::builder(4.0, Feedback::Camera).build().unwrap();
    let mut rows: Vec<Row> = Vec::new();
    let summary = experiment::run(
        &mut drive,
        Some(&mut camera),
        Task::Closed {
            controller: &mut pid,
            reference: "step:5".parse().unwrap(),
        },
        &config,
        &mut rows,
    )
    .unwrap();
    eprintln!("{summary:#?}");
    for r in rows.iter().step_by(20) {
        eprintln!("{r:?}");
    }
    assert_eq!(summary.stop, StopReason::Completed);
    drop(emulator);
}
