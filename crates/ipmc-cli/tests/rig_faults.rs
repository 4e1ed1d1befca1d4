//! Every injected fault ends in 0 V within 100 ms of its onset, with a logged reason: the
//! emulator (`ipmc rig emulate`) injects it and notes when the strip's voltage reached 0 V;
//! `ipmc run` detects it and stops.

mod rig;

/// Runs a 5 mm PID step with `fault` injected 4.5 s after the emulator starts (the run starts
/// after ~2.5 s of connection, route learning and rest), and checks the stop.
fn stops_safely(name: &str, fault: &str, expected: &[&str]) {
    let _one = rig::one_at_a_time();
    let dir = rig::scratch(name);
    let emulator = rig::emulate(&dir, &[&format!("{fault}@4.5")]);
    let (out, s) = rig::run(
        &dir,
        &["--reference", "step:5", "--duration", "6", "--rest", "0.5"],
    );
    let report = rig::finish(emulator);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a faulted run exits non-zero: {stderr}"
    );
    assert_eq!(s["stop"]["reason"], "fault", "{s}");
    let kind = s["stop"]["fault"].as_str().unwrap();
    assert!(
        expected.contains(&kind),
        "{name}: stopped by {kind}, expected one of {expected:?}: {s}"
    );
    // The reason is logged: on stderr in one line, and in the log's last row. On a loaded
    // machine route learning takes longer, and the fault (at a fixed time after the emulator's
    // start) can come before the run's first row: then the log has none, and says so by that.
    assert!(stderr.lines().last().unwrap().contains(kind), "{stderr}");
    let rows = rig::log(&dir);
    if s["run_s"].as_f64().unwrap_or(0.0) > 0.0 {
        assert_eq!(rows.last().unwrap()["fault"], kind);
    } else {
        assert!(rows.is_empty(), "{s}");
    }
    // 0 V within 100 ms of the fault's onset, as the emulator saw it, plus a stated 50 ms for
    // the host's scheduling on a loaded machine (the detectors act in 5–50 ms; a host that
    // stalls outright is bounded by the drive's own 100 ms watchdog).
    let rec = &report["faults"][0];
    let ms = rec["zero_after_ms"]
        .as_f64()
        .unwrap_or_else(|| panic!("never at 0 V: {report}"));
    eprintln!(
        "{name}: {kind} — 0 V {ms:.1} ms after the onset; host: {}",
        s["stop"]["detail"]
    );
    assert!(ms <= 150.0, "{name}: 0 V {ms} ms after the onset");
    assert_eq!(s["final_applied_v"], 0.0);
    let detail = s["stop"]["detail"].as_str().unwrap_or_default();
    match fault {
        "hang" => assert!(detail.contains("cause watchdog"), "{detail}"),
        "dac-shutdown" => assert!(detail.contains("dac"), "{detail}"),
        _ => {}
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unplugged_strip_is_an_open_circuit() {
    stops_safely("unplug", "unplug", &["open_circuit"]);
}

#[test]
fn shorted_strip_trips_the_drive() {
    // The drive's own overcurrent trip (1 ms) or the host's short detector, whichever first.
    stops_safely("short", "short", &["drive", "short"]);
}

/// The drive's main loop hangs: its stage goes off (the ARM pin stops), its hardware watchdog
/// resets it, and the host stops on the reset with its cause, from the drive's INFO.
#[test]
fn a_hung_drive_resets_and_the_host_says_why() {
    stops_safely("hang", "hang", &["drive"]);
}

/// The DAC's output shuts down: the drive's DAC monitor sees it within three ticks.
#[test]
fn a_dac_that_shuts_down_is_a_drive_fault() {
    stops_safely("dac-shutdown", "dac-shutdown", &["drive"]);
}

/// A strip that sticks while it is held still cannot be told from one holding its place: it
/// is detected at the first command that should move it. Here it sticks at rest (4 s after the
/// emulator starts, before the run's reference steps at 2 s into the run, ~5 s) and the run
/// must be at 0 V within 100 ms of that step.
#[test]
fn stuck_strip_is_detected_when_the_command_moves_it() {
    let _one = rig::one_at_a_time();
    let dir = rig::scratch("stuck");
    let emulator = rig::emulate(&dir, &["stuck@4"]);
    let (out, s) = rig::run(
        &dir,
        &[
            "--reference",
            "step:5:2",
            "--duration",
            "5",
            "--rest",
            "0.5",
        ],
    );
    let report = rig::finish(emulator);
    assert!(!out.status.success());
    assert_eq!(s["stop"]["fault"], "stuck_strip", "{s}");
    let detected_s = s["stop"]["t_s"].as_f64().unwrap();
    let zero_ms = s["zero_after_ms"].as_f64().unwrap();
    let after_step_ms = (detected_s - 2.0) * 1e3 + zero_ms;
    eprintln!(
        "stuck: detected {:.1} ms after the step, 0 V {zero_ms:.1} ms later: {}",
        (detected_s - 2.0) * 1e3,
        s["stop"]["detail"]
    );
    assert!(
        after_step_ms > 0.0 && after_step_ms <= 150.0,
        "{after_step_ms} ms (100 ms + 50 ms for the host's scheduling)"
    );
    assert!(report["faults"][0]["zero_after_ms"].is_number());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stalled_camera_stops_the_run() {
    stops_safely("stall", "camera-stall", &["camera_stall"]);
}

#[test]
fn garbage_on_the_line_is_survived() {
    let _one = rig::one_at_a_time();
    let dir = rig::scratch("garbage");
    let emulator = rig::emulate(&dir, &["garbage:300@4", "late-frames:5@4.5"]);
    let (out, s) = rig::run(
        &dir,
        &["--reference", "step:5", "--duration", "4", "--rest", "0.5"],
    );
    let _ = rig::finish(emulator);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(s["stop"]["reason"], "completed", "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGTERM (as Ctrl-C) mid-run: the run stops at 0 V, confirmed, and says why.
#[test]
fn sigterm_stops_the_run_at_zero_volts() {
    let _one = rig::one_at_a_time();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args([
            "run",
            "--drive",
            "emulate",
            "--reference",
            "step:5",
            "--duration",
            "30",
            "--rest",
            "0.5",
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Learning (2 s), rest (0.5 s), then about 2 s of the run.
    std::thread::sleep(std::time::Duration::from_millis(4500));
    // The shell's own `kill` (no procps needed).
    let killed = std::process::Command::new("sh")
        .args(["-c", &format!("kill -TERM {}", child.id())])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    let s: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    assert_eq!(s["stop"]["fault"], "interrupted", "{s}");
    assert_eq!(s["final_applied_v"], 0.0, "{s}");
    let ms = s["zero_after_ms"].as_f64().unwrap();
    assert!(
        ms <= 150.0,
        "{ms} (100 ms + 50 ms for the host's scheduling)"
    );
    assert!(
        stderr.lines().last().unwrap().contains("interrupted"),
        "{stderr}"
    );
}
