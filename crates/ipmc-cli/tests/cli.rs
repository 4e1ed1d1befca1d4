//! The `ipmc` binary end to end: outputs, JSON, and one-line errors.

use std::process::Command;

fn ipmc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args(args)
        .output()
        .expect("run ipmc")
}

/// A successful run's stdout, which must be exactly one JSON object.
fn json_of(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.trim().lines().count(), 1, "{stdout}");
    serde_json::from_str(stdout.trim()).unwrap()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ipmc-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn help_on_every_subcommand() {
    for args in [
        vec!["--help"],
        vec!["plant", "--help"],
        vec!["identify", "--help"],
    ] {
        let out = ipmc(&args);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage"));
    }
}

#[test]
fn plant_writes_csv_and_json() {
    let path = tmp("y.csv");
    let p = path.to_str().unwrap();
    let out = ipmc(&[
        "plant",
        "--model",
        "paper",
        "--input",
        "step:1",
        "--duration",
        "2",
        "--out",
        p,
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(stdout.trim().lines().count(), 1);
    assert_eq!(v["samples"], 2000);
    let csv = std::fs::read_to_string(&path).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t_s,u_v,y"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 2000);
    // Strictly proper: y[0] = 0; the last sample approaches 6 mm/V (0.006 m/V).
    assert!(rows[0].ends_with(",1,0"));
    let y_last: f64 = rows[1999].split(',').nth(2).unwrap().parse().unwrap();
    assert!((y_last - 0.006).abs() < 2e-4, "{y_last}");
}

#[test]
fn relaxing_model_with_limit() {
    let path = tmp("relax.csv");
    let out = ipmc(&[
        "plant",
        "--model",
        "relaxing",
        "--input",
        "square:0.1:5",
        "--duration",
        "1",
        "--limit",
        "3",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(&path).unwrap();
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.split(',').nth(1) == Some("3"))
    );
}

/// Non-zero exit, and exactly one `ipmc: …` cause line on stderr (progress lines may precede
/// it), naming `needle`.
fn assert_one_line_error(out: &std::process::Output, needle: &str) {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let causes: Vec<&str> = err.lines().filter(|l| l.starts_with("ipmc: ")).collect();
    assert_eq!(causes.len(), 1, "{err}");
    assert!(causes[0].contains(needle), "{err}");
}

#[test]
fn errors_are_one_line() {
    let p = tmp("e.csv");
    let p = p.to_str().unwrap();
    let bad_spec = ipmc(&[
        "plant",
        "--input",
        "square:x:1",
        "--duration",
        "1",
        "--out",
        p,
    ]);
    assert_one_line_error(&bad_spec, "\"x\"");
    let bad_ts = ipmc(&[
        "plant",
        "--input",
        "step:1",
        "--duration",
        "1",
        "--ts",
        "0",
        "--out",
        p,
    ]);
    assert_one_line_error(&bad_ts, "ts_s");
    let bad_dir = ipmc(&[
        "plant",
        "--input",
        "step:1",
        "--duration",
        "1",
        "--out",
        "/nonexistent/dir/y.csv",
    ]);
    assert_one_line_error(&bad_dir, "/nonexistent/dir/y.csv");
    let bad_beta = ipmc(&[
        "plant",
        "--model",
        "relaxing",
        "--beta",
        "2",
        "--input",
        "step:1",
        "--duration",
        "1",
        "--out",
        p,
    ]);
    assert_one_line_error(&bad_beta, "beta");
}

fn reference_csv(name: &str) -> String {
    format!(
        "{}/../ipmc-ident/tests/data/{name}.csv",
        env!("CARGO_MANIFEST_DIR")
    )
}

#[test]
fn identify_prints_one_json_object() {
    let csv = reference_csv("oe_prbs7");
    let out = ipmc(&[
        "identify",
        "--input",
        &csv,
        "--order",
        "2",
        "--reduce",
        "1",
        "--reduce-method",
        "truncate",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(stdout.trim().lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert!(v["fit_percent"].as_f64().unwrap() >= 93.86);
    assert_eq!(v["den"].as_array().unwrap().len(), 3);
    assert_eq!(v["ts_s"].as_f64(), Some(1.0));
    assert!(v["termination"].is_string());
    assert_eq!(v["reduced"]["den"].as_array().unwrap().len(), 2);
    assert!(v["reduced"]["hankel_singular_values"].is_array());
}

#[test]
fn identify_human_summary() {
    let csv = reference_csv("oe_prbs7");
    let out = ipmc(&["identify", "--input", &csv, "--order", "2"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("fit 93.86"), "{text}");
    assert!(text.contains("residual whiteness"));
}

#[test]
fn identify_errors_are_one_line() {
    let missing = ipmc(&["identify", "--input", "/no/such/file.csv"]);
    assert_one_line_error(&missing, "/no/such/file.csv");
    let csv = reference_csv("oe_prbs7");
    let renamed = ipmc(&["identify", "--input", &csv, "--output-column", "tip_mm"]);
    assert_one_line_error(&renamed, "tip_mm");
    let order0 = ipmc(&["identify", "--input", &csv, "--order", "0"]);
    assert_one_line_error(&order0, "order = 0");
    // The modal reduction will not split the complex pole pair of this 2nd-order model.
    let split = ipmc(&["identify", "--input", &csv, "--order", "2", "--reduce", "1"]);
    assert_one_line_error(&split, "complex pole pair");
    let bad = tmp("bad.csv");
    std::fs::write(&bad, "t_s,u,y\n0,1,0\n1,x,0.5\n").unwrap();
    let cell = ipmc(&["identify", "--input", bad.to_str().unwrap()]);
    assert_one_line_error(&cell, "line 3");
}

#[test]
fn simulate_reports_the_hold_time() {
    let path = tmp("sim.csv");
    let out = ipmc(&[
        "simulate",
        "--plant",
        "relaxing",
        "--kp",
        "0.5",
        "--ki",
        "20",
        "--reference",
        "step:5",
        "--duration",
        "20",
        "--out",
        path.to_str().unwrap(),
        "--json",
    ]);
    let v = json_of(&out);
    // The relaxing strip needs an ever-growing voltage: it saturates and lets go near 12.5 s.
    let hold = v["hold_time_s"].as_f64().unwrap();
    let sat = v["saturation_time_s"].as_f64().unwrap();
    assert!(hold > 10.0 && hold < 15.0 && sat <= hold, "{v}");
    let csv = std::fs::read_to_string(&path).unwrap();
    assert_eq!(csv.lines().next(), Some("t_s,r,y,e,u"));
    assert_eq!(csv.lines().count(), 20_001);
    // Without the limit the paper's plant holds to the end.
    let out = ipmc(&[
        "simulate",
        "--kp",
        "0.05",
        "--ki",
        "30",
        "--no-limit",
        "--reference",
        "step:1",
        "--duration",
        "5",
        "--json",
    ]);
    let v = json_of(&out);
    assert_eq!(v["hold_time_s"], serde_json::Value::Null);
    assert_eq!(v["held_to_end"], true);
}

#[test]
fn simulate_errors_are_one_line() {
    let bad_ref = ipmc(&[
        "simulate",
        "--kp",
        "1",
        "--reference",
        "ramp:1",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&bad_ref, "ramp");
    let bad_num = ipmc(&[
        "simulate",
        "--num",
        "1,x",
        "--den",
        "1,-0.5",
        "--reference",
        "step:1",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&bad_num, "\"x\"");
    let improper = ipmc(&[
        "simulate",
        "--num",
        "1,0.5",
        "--den",
        "1,-0.5",
        "--reference",
        "step:1",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&improper, "strictly proper");
    let nan_gain = ipmc(&[
        "simulate",
        "--kp",
        "NaN",
        "--reference",
        "step:1",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&nan_gain, "kp");
    let bad_limit = ipmc(&[
        "simulate",
        "--limit",
        "0",
        "--reference",
        "step:1",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&bad_limit, "limit_v");
    // An open-loop unstable plant is allowed, but a diverging loop is reported.
    let unstable = ipmc(&[
        "simulate",
        "--num",
        "1",
        "--den",
        "1,-1.5",
        "--kp",
        "0.0001",
        "--no-limit",
        "--reference",
        "step:1",
        "--duration",
        "100",
    ]);
    assert_one_line_error(&unstable, "diverged");
}

#[test]
fn simulate_mrac() {
    let out = ipmc(&[
        "simulate",
        "--controller",
        "mrac",
        "--gammas",
        "1e-3,1e-3,1e-3,1e-3",
        "--plant",
        "relaxing",
        "--reference",
        "step:5",
        "--duration",
        "20",
        "--json",
    ]);
    let v = json_of(&out);
    let hold = v["hold_time_s"].as_f64().unwrap();
    assert!(hold > 10.0 && hold < 15.0, "{v}");
    let three = ipmc(&[
        "simulate",
        "--controller",
        "mrac",
        "--gammas",
        "1,2,3",
        "--reference",
        "step:5",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&three, "expected 4 values");
}

#[test]
fn tune_prints_gains_and_the_sn_table() {
    let out = ipmc(&["tune", "--controller", "pid", "--iterations", "3", "--json"]);
    let v = json_of(&out);
    assert!(v["gains"]["kp"].is_number());
    assert!(v["cost"].as_f64().unwrap() > 10.0, "{v}");
    assert_eq!(v["sn_table"].as_array().unwrap().len(), 3);
    let human = ipmc(&[
        "tune",
        "--controller",
        "mrac",
        "--iterations",
        "1",
        "--duration",
        "5",
    ]);
    assert!(human.status.success());
    assert!(String::from_utf8_lossy(&human.stdout).contains("S/N table"));
    let bad = ipmc(&["tune", "--iterations", "0"]);
    assert_one_line_error(&bad, "iterations");
}
