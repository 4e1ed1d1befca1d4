//! Hardware in the loop across processes: `ipmc rig emulate` on a pseudo-terminal, its
//! camera through a FIFO, and `ipmc run` on them — the same programs a lab runs.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// One scenario at a time: each runs two real-time processes (a 60 fps renderer and a
/// tracker), and on a 2-core machine several at once would measure the machine, not the rig.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A scratch directory for one scenario.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ipmc-rig-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `ipmc rig emulate` with its link and video FIFO in `dir`, and `faults`.
pub fn emulate(dir: &Path, faults: &[&str]) -> Child {
    let fifo = dir.join("camera.y4m");
    // A FIFO, as a lab's `ffmpeg … -f yuv4mpegpipe FIFO` writes one.
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(made.success(), "mkfifo {}", fifo.display());
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ipmc"));
    cmd.args(["rig", "emulate", "--json", "--duration", "60", "--link"])
        .arg(dir.join("rig"))
        .arg("--video")
        .arg(&fifo);
    for f in faults {
        cmd.args(["--fault", f]);
    }
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ipmc rig emulate starts")
}

/// `ipmc run` on the emulator in `dir`, with `args`; returns its output and summary.
pub fn run(dir: &Path, args: &[&str]) -> (Output, serde_json::Value) {
    let out = Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args(["run", "--json", "--drive"])
        .arg(format!("serial:{}", dir.join("rig").display()))
        .arg("--camera")
        .arg(dir.join("camera.y4m"))
        .arg("--log")
        .arg(dir.join("log.csv"))
        .args(args)
        .output()
        .expect("ipmc run starts");
    let text = String::from_utf8_lossy(&out.stdout);
    let summary = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "ipmc run's stdout is not one JSON object ({e}): {text}\nstderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out, summary)
}

/// Waits for the emulator (it ends when its camera's reader leaves) and returns its report.
pub fn finish(emulator: Child) -> serde_json::Value {
    let out = emulator.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "the emulator's stdout is not one JSON object ({e}): {text}\nstderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// The log's rows as (column → value) maps.
pub fn log(dir: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(dir.join("log.csv")).unwrap();
    let headers = r.headers().unwrap().clone();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            headers
                .iter()
                .map(str::to_owned)
                .zip(rec.iter().map(str::to_owned))
                .collect()
        })
        .collect()
}
