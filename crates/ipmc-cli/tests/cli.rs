//! The `ipmc` binary end to end: outputs, JSON, and one-line errors.

use std::process::Command;

fn ipmc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args(args)
        .output()
        .expect("run ipmc")
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ipmc-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn help_on_every_subcommand() {
    for args in [vec!["--help"], vec!["plant", "--help"]] {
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

fn assert_one_line_error(out: &std::process::Output, needle: &str) {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains(needle), "{err}");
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
