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
        vec!["track", "--help"],
        vec!["render", "--help"],
        vec!["calibrate", "--help"],
        vec!["reproduce", "--help"],
        vec!["run", "--help"],
        vec!["rig", "--help"],
        vec!["rig", "emulate", "--help"],
        vec!["rig", "check", "--help"],
        vec!["rig", "replay", "--help"],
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
    // Strictly proper: y[0] = 0; the last sample approaches 6 mm/V (the tip in mm).
    assert!(rows[0].ends_with(",1,0"));
    let y_last: f64 = rows[1999].split(',').nth(2).unwrap().parse().unwrap();
    assert!((y_last - 6.0).abs() < 0.2, "{y_last}");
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

/// `--no-limit` is no clamp at all; the MPC cannot run without one and says so (it used to get
/// a silent 1000 V bound).
#[test]
fn no_limit_is_refused_for_the_mpc() {
    let out = ipmc(&[
        "simulate",
        "--controller",
        "mpc",
        "--plant",
        "relaxing",
        "--no-limit",
        "--reference",
        "step:5",
        "--duration",
        "1",
    ]);
    assert_one_line_error(&out, "--no-limit with --controller mpc");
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

/// A rendered 2 s scene (shared by the vision tests; rendered once per test binary).
fn scene() -> &'static std::path::Path {
    static SCENE: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    SCENE.get_or_init(|| {
        let dir = tmp("scene");
        let out = ipmc(&[
            "render",
            "--out",
            dir.to_str().unwrap(),
            "--seconds",
            "2",
            "--json",
        ]);
        let v = json_of(&out);
        assert_eq!(v["frames"], 120);
        dir
    })
}

#[test]
fn render_exposes_the_scene_knobs_and_describes_the_scene() {
    // The microscope view: 1920×1080, a 377 px strip entering from the top edge.
    let dir = tmp("microscope");
    let v = json_of(&ipmc(&[
        "render",
        "--out",
        dir.to_str().unwrap(),
        "--preset",
        "microscope",
        "--seconds",
        "0.1",
        "--json",
    ]));
    assert_eq!(
        (v["frames"].as_u64(), v["width_px"].as_u64()),
        (Some(6), Some(1920))
    );
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("scene.json")).unwrap()).unwrap();
    assert!((scene["outward"][1].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!((scene["thickness_px"].as_f64().unwrap() - 377.36).abs() < 0.01);
    assert_eq!(scene["clamp_in_view"], false);
    assert_eq!(scene["clamp_block"], false);
    let frame = image::open(dir.join("frames/frame_00005.png")).unwrap();
    assert_eq!((frame.width(), frame.height()), (1920, 1080));

    // A small bright strip on a dark background, clamped on the left, the camera rolled.
    let dir = tmp("knobs");
    let v = json_of(&ipmc(&[
        "render",
        "--out",
        dir.to_str().unwrap(),
        "--width",
        "320",
        "--height",
        "240",
        "--mm-per-px",
        "0.17",
        "--clamp",
        "left",
        "--roll-deg",
        "-15",
        "--background-level",
        "50",
        "--strip-level",
        "200",
        "--gradient",
        "0.1,-0.1",
        "--highlight",
        "240,0.2",
        "--blur",
        "1",
        "--no-clamp-block",
        "--seconds",
        "0.5",
        "--json",
    ]));
    assert_eq!(v["frames"], 30);
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("scene.json")).unwrap()).unwrap();
    assert_eq!(scene["polarity"], "bright_strip");
    assert!((scene["rest_angle_rad"].as_f64().unwrap() + 15f64.to_radians()).abs() < 1e-12);
    assert_eq!(scene["clamp_px"][0].as_f64(), Some(85.0));
    assert_eq!(scene["highlight"]["width_frac"].as_f64(), Some(0.2));
    assert_eq!(scene["highlight"]["offset_frac"].as_f64(), Some(0.0));
    assert_eq!(scene["blur_sigma_px"].as_f64(), Some(1.0));
    let frame = image::open(dir.join("frames/frame_00000.png"))
        .unwrap()
        .to_luma8();
    assert_eq!(frame.dimensions(), (320, 240));
    // Bright at the strip's end at rest, dark beyond it.
    let tip = [
        scene["rest_tip_px"][0].as_f64().unwrap(),
        scene["rest_tip_px"][1].as_f64().unwrap(),
    ];
    let out = [
        scene["outward"][0].as_f64().unwrap(),
        scene["outward"][1].as_f64().unwrap(),
    ];
    let at = |k: f64| {
        frame
            .get_pixel(
                (tip[0] + k * out[0]).round() as u32,
                (tip[1] + k * out[1]).round() as u32,
            )
            .0[0]
    };
    // (1.5 px thick under a 1 px blur: its peak is ~55 % of the contrast above the dark.)
    assert!(
        at(-10.0) > 110 && at(10.0) < 80,
        "{} {}",
        at(-10.0),
        at(10.0)
    );

    // Bad values: one-line typed errors.
    let bad = |extra: &[&str], needle: &str| {
        let dir = tmp("bad-render");
        let mut args = vec!["render", "--out", dir.to_str().unwrap(), "--seconds", "0.1"];
        args.extend_from_slice(extra);
        assert_one_line_error(&ipmc(&args), needle);
    };
    bad(&["--gradient", "0.7,0.5"], "gradient");
    bad(&["--gradient", "0.7"], "--gradient");
    bad(&["--highlight", "200,0.1,0.2,4"], "--highlight");
    bad(&["--highlight", "200,0"], "highlight.width_frac");
    bad(&["--blur", "-1"], "blur_sigma_px");
    bad(&["--clamp-px", "1,x"], "--clamp-px");
    bad(&["--mm-per-px", "0.01"], "outside the 640x480 frame");
    bad(&["--thickness-mm", "30"], "thickness_mm");
}

#[test]
fn render_then_track_small_and_full() {
    let dir = scene();
    let frames = dir.join("frames");
    let signals = dir.join("signals.csv");
    assert!(frames.join("frame_00119.png").exists());
    for search in ["small", "full"] {
        let csv = tmp(&format!("tip_{search}.csv"));
        let out = ipmc(&[
            "track",
            "--frames",
            frames.to_str().unwrap(),
            "--signals",
            signals.to_str().unwrap(),
            "--search",
            search,
            "--out",
            csv.to_str().unwrap(),
            "--json",
        ]);
        let v = json_of(&out);
        assert_eq!(v["frames"], 120);
        assert_eq!(v["lost"], 0);
        assert!(v["median_ms_per_frame"].as_f64().unwrap() > 0.0);
        assert!(v["decode_ms_per_frame"].as_f64().unwrap() > 0.0);
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("frame,t_s,tip_x_px,tip_y_px,displacement_mm,status,quality")
        );
        let first: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!((first[0], first[4], first[5]), ("0", "0", "ok"));
        // Against the renderer's truth: every row within half a pixel.
        let truth = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
        for (row, t) in text.lines().skip(1).zip(truth.lines().skip(1)) {
            let r: Vec<f64> = row.split(',').take(4).map(|v| v.parse().unwrap()).collect();
            let t: Vec<f64> = t.split(',').take(4).map(|v| v.parse().unwrap()).collect();
            assert!((r[2] - t[2]).hypot(r[3] - t[3]) < 0.5, "{row} vs {t:?}");
        }
    }
}

#[test]
fn track_reads_y4m_from_stdin() {
    use std::io::Write as _;
    let dir = scene();
    let mut y4m = b"YUV4MPEG2 W640 H480 F60:1 Ip A1:1 Cmono\n".to_vec();
    for i in 0..90 {
        let img = image::open(dir.join(format!("frames/frame_{i:05}.png")))
            .unwrap()
            .into_luma8();
        y4m.extend_from_slice(b"FRAME\n");
        y4m.extend_from_slice(img.as_raw());
    }
    let csv = tmp("tip_y4m.csv");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args([
            "track",
            "--frames",
            "-",
            "--out",
            csv.to_str().unwrap(),
            "--json",
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&y4m).unwrap();
    let out = child.wait_with_output().unwrap();
    let v = json_of(&out);
    assert_eq!(v["frames"], 90);
    assert_eq!(v["lost"], 0);
}

#[test]
fn track_decode_threads_and_spool_dir_change_no_row() {
    let dir = scene();
    let frames = dir.join("frames");
    let spool_dir = tmp("spool");
    std::fs::create_dir_all(&spool_dir).unwrap();
    let mut csvs = Vec::new();
    for threads in ["1", "3"] {
        let csv = tmp(&format!("tip_threads_{threads}.csv"));
        let out = ipmc(&[
            "track",
            "--frames",
            frames.to_str().unwrap(),
            "--decode-threads",
            threads,
            "--spool-dir",
            spool_dir.to_str().unwrap(),
            "--out",
            csv.to_str().unwrap(),
            "--json",
        ]);
        let v = json_of(&out);
        assert_eq!(v["decode_threads"].to_string(), threads);
        assert!(v["frames_per_s"].as_f64().unwrap() > 0.0);
        csvs.push(std::fs::read_to_string(&csv).unwrap());
    }
    assert_eq!(csvs[0], csvs[1]);
    // The learning frames' spool is gone with the run.
    assert_eq!(std::fs::read_dir(&spool_dir).unwrap().count(), 0);

    let csv = tmp("tip_threads_bad.csv");
    let zero = ipmc(&[
        "track",
        "--frames",
        frames.to_str().unwrap(),
        "--decode-threads",
        "0",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(!zero.status.success());
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--decode-threads"));
    let missing = ipmc(&[
        "track",
        "--frames",
        frames.to_str().unwrap(),
        "--spool-dir",
        "/no/such/dir",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert_one_line_error(&missing, "/no/such/dir");
    assert_one_line_error(&missing, "--spool-dir");
}

#[test]
fn track_errors_name_the_file() {
    let dir = scene();
    let frames = dir.join("frames");
    let out_csv = tmp("err.csv");
    let out_csv = out_csv.to_str().unwrap();
    let missing = ipmc(&["track", "--frames", "/no/such/dir", "--out", out_csv]);
    assert_one_line_error(&missing, "/no/such/dir");
    let empty = tmp("empty_frames");
    std::fs::create_dir_all(&empty).unwrap();
    let none = ipmc(&[
        "track",
        "--frames",
        empty.to_str().unwrap(),
        "--out",
        out_csv,
    ]);
    assert_one_line_error(&none, "no image files");
    // Signals with a row missing.
    let text = std::fs::read_to_string(dir.join("signals.csv")).unwrap();
    let short: Vec<&str> = text.lines().take(100).collect();
    let short_path = tmp("short_signals.csv");
    std::fs::write(&short_path, short.join("\n")).unwrap();
    let mismatch = ipmc(&[
        "track",
        "--frames",
        frames.to_str().unwrap(),
        "--signals",
        short_path.to_str().unwrap(),
        "--out",
        out_csv,
    ]);
    assert_one_line_error(&mismatch, "short_signals.csv has 99 rows for 120 frames");
    // A truncated frame and a frame of another size, in copies of the sequence.
    for (name, bad) in [("truncated", 0), ("resized", 1)] {
        let copy = tmp(&format!("frames_{name}"));
        std::fs::create_dir_all(&copy).unwrap();
        for i in 0..30 {
            let f = format!("frame_{i:05}.png");
            std::fs::copy(frames.join(&f), copy.join(&f)).unwrap();
        }
        let victim = copy.join("frame_00020.png");
        if bad == 0 {
            let bytes = std::fs::read(&victim).unwrap();
            std::fs::write(&victim, &bytes[..bytes.len() / 2]).unwrap();
        } else {
            image::GrayImage::new(320, 240).save(&victim).unwrap();
        }
        let out = ipmc(&[
            "track",
            "--frames",
            copy.to_str().unwrap(),
            "--out",
            out_csv,
        ]);
        assert_one_line_error(&out, "frame_00020.png");
    }
}

#[test]
fn calibrate_rendered_checkerboards() {
    use ipmc::vision::calib::{CameraModel, Checkerboard, render_board, standard_poses};
    let camera = CameraModel {
        k1: -0.2,
        k2: 0.05,
        p1: 0.0008,
        p2: -0.0005,
        ..CameraModel::pinhole(800.0, 805.0, 322.5, 238.0)
    };
    let board = Checkerboard::parse("9x6", 2.0).unwrap();
    let dir = tmp("boards");
    std::fs::create_dir_all(&dir).unwrap();
    for (i, pose) in standard_poses(&camera, &board, 640, 480).iter().enumerate() {
        render_board(&camera, pose, &board, 640, 480, 2.0, i as u64)
            .unwrap()
            .save(dir.join(format!("view_{i}.png")))
            .unwrap();
    }
    let calib = tmp("calib.json");
    let out = ipmc(&[
        "calibrate",
        "--images",
        dir.to_str().unwrap(),
        "--board",
        "9x6",
        "--square-mm",
        "2",
        "--out",
        calib.to_str().unwrap(),
        "--json",
    ]);
    let v = json_of(&out);
    assert!(v["rms_px"].as_f64().unwrap() < 0.1, "{v}");
    assert!(
        (v["fx"].as_f64().unwrap() / 800.0 - 1.0).abs() < 0.005,
        "{v}"
    );
    // The calibration drives the tracker's mm column.
    let scene = scene();
    let csv = tmp("tip_calib.csv");
    let out = ipmc(&[
        "track",
        "--frames",
        scene.join("frames").to_str().unwrap(),
        "--calibration",
        calib.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bad = ipmc(&[
        "calibrate",
        "--images",
        dir.to_str().unwrap(),
        "--board",
        "9x",
        "--square-mm",
        "2",
    ]);
    assert_one_line_error(&bad, "board");
}

#[test]
fn reproduce_quick_writes_the_report_and_figures() {
    let dir = tmp("reproduce");
    let out = ipmc(&[
        "reproduce",
        "--quick",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    let v = json_of(&out);
    let num = |k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("{k} missing in {v}"))
    };
    // The paper's headline numbers, reproduced within reason (the quick run is shorter).
    assert!((11.0..14.0).contains(&num("pid_hold_s")), "{v}");
    assert!((10.0..14.0).contains(&num("mrac_hold_s")), "{v}");
    assert!((10.0..14.0).contains(&num("camera_pid_hold_s")), "{v}");
    assert!(num("laser_mrac_hold_s") > 0.0, "{v}");
    assert!(
        num("tip_rms_x_px") < 0.1 && num("tip_rms_y_px") < 0.3,
        "{v}"
    );
    assert!(num("time_saved_percent") > 17.0, "{v}");
    assert!((0.5..0.8).contains(&num("laser_to_tip_peak_ratio")), "{v}");
    assert!(num("ident_fit_4th_percent") > 95.0, "{v}");
    assert!(num("camera_model_fit_percent") > 90.0, "{v}");
    // The strip's τr identified from the virtual camera's step, against the one simulated.
    assert!(
        (num("greybox_tau_r_s") / num("tau_r_s") - 1.0).abs() < 0.01,
        "{v}"
    );
    assert!(v["greybox_covered"].as_u64().unwrap() >= 3, "{v}");
    // Beyond the paper: the bound exceeds every controller, and the MPC comes within 1 %.
    let bound = num("bound_s");
    assert!(
        bound > num("pid_hold_s") && bound > num("camera_pid_hold_s"),
        "{v}"
    );
    assert!(
        num("mpc_hold_s") >= 0.99 * bound && num("mpc_hold_s") <= bound + 1e-9,
        "{v}"
    );
    assert!(num("camera_mpc_hold_s") > num("camera_pid_hold_s"), "{v}");
    let report = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
    for needle in [
        "12.3 s",
        "13.8 s",
        "12.2 s",
        "13.5 s",
        "17 %",
        "±0.09 mm",
        "Assumptions",
        "(figures/frf_bode.png)",
        "(figures/greybox_camera_step.png)",
    ] {
        assert!(report.contains(needle), "{needle} missing from REPORT.md");
    }
    for fig in [
        "fig04_identification",
        "fig09_pid_step_limit",
        "fig14_mrac_step_limit",
        "fig15_camera_vs_laser",
        "fig16_camera_pid_step",
        "fig17_laser_mrac_step",
        "fig18_camera_pid_square",
        "hold_map",
        "mpc_camera_step",
        "frf_bode",
        "greybox_camera_step",
    ] {
        assert!(dir.join(format!("figures/{fig}.png")).exists(), "{fig}.png");
        assert!(dir.join(format!("figures/{fig}.svg")).exists(), "{fig}.svg");
    }
    assert!(dir.join("data/fig16_camera_pid_step.csv").exists());
}

#[test]
fn hold_bound_json_and_errors() {
    let v = json_of(&ipmc(&[
        "hold-bound",
        "--reference",
        "step:5",
        "--band",
        "2",
        "--json",
    ]));
    approx::assert_abs_diff_eq!(v["bound_s"].as_f64().unwrap(), 14.41, epsilon = 1e-9);
    assert_eq!(v["held_to_horizon"], false);
    // The evidence: a witness within the limit, a certificate for the next sample above it.
    assert_eq!(v["certified"], true);
    assert!(v["witness_peak_v"].as_f64().unwrap() <= 3.0, "{v}");
    assert_eq!(v["certificate_samples"].as_u64(), Some(1442));
    assert!(
        v["certificate_peak_lower_bound_v"].as_f64().unwrap() > 3.0,
        "{v}"
    );
    // 3 V × 6 mm/V = 18 mm: 20 mm cannot be held at all — a clear null, not a zero.
    let v = json_of(&ipmc(&["hold-bound", "--reference", "step:20", "--json"]));
    assert!(v["bound_s"].is_null(), "{v}");
    assert!(
        v["certificate_peak_lower_bound_v"].as_f64().unwrap() > 3.0,
        "{v}"
    );
    // The MPC's band in percent is checked like the bound's (it used to become 1e-6 mm).
    for band in ["--band=-1", "--band=NaN"] {
        assert_one_line_error(
            &ipmc(&[
                "simulate",
                "--controller",
                "mpc",
                "--reference",
                "step:5",
                "--duration",
                "0.1",
                "--ts",
                "0.01",
                band,
            ]),
            "band",
        );
    }
    assert_one_line_error(&ipmc(&["hold-bound", "--band", "0"]), "band");
    assert_one_line_error(
        &ipmc(&["hold-bound", "--reference", "sine:1:5"]),
        "constant setpoint",
    );
    let csv = tmp("map.csv");
    let out = ipmc(&[
        "hold-map",
        "--setpoints",
        "4:6:1",
        "--bands",
        "2",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 4, "{text}");
    assert!(text.contains("5,2,14.41"), "{text}");
}

#[test]
fn identify_greybox_reads_uneven_time_stamps() {
    use ipmc::ident::greybox::simulate;
    use ipmc::plant::IpmcModel;
    // A camera-like step: 60 fps with every 40th frame missing, from rest, plus a small noise.
    let truth = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.6)
        .tau_r_s(4.0)
        .build()
        .unwrap();
    let t: Vec<f64> = (0..1200)
        .filter(|k| k % 40 != 17)
        .map(|k| k as f64 / 60.0)
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
        .collect();
    let y = simulate(&truth, &t, &u).unwrap();
    let mut csv = String::from("t_s,u,y\n");
    for k in 0..t.len() {
        // A deterministic ±1 µm "noise" so that the residual variance is not zero.
        let wiggle = if k % 3 == 0 { 1e-6 } else { -5e-7 };
        csv.push_str(&format!("{},{},{}\n", t[k], u[k], y[k] + wiggle));
    }
    let path = tmp("camera_step.csv");
    std::fs::write(&path, csv).unwrap();
    let out = ipmc(&[
        "identify",
        "--model",
        "greybox",
        "--input",
        path.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    for (name, value) in [
        ("gain", 0.006),
        ("tau1_s", 0.114),
        ("beta", 0.6),
        ("tau_r_s", 4.0),
    ] {
        let p = &j["parameters"][name];
        let ci = p["ci95"].as_array().unwrap();
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(
            (p["value"].as_f64().unwrap() - value).abs() < 1e-2 * value,
            "{name}: {p}"
        );
        assert!(lo < hi, "{name}: {p}");
    }
    // The uniform-sampling path still refuses it, naming the gap.
    let out = ipmc(&[
        "identify",
        "--input",
        path.to_str().unwrap(),
        "--order",
        "2",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("non-uniform sampling"));
    // --drift belongs to the grey box.
    let out = ipmc(&["identify", "--input", path.to_str().unwrap(), "--drift"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--model greybox"));
}

#[test]
fn identify_greybox_fits_a_resonance_and_a_delay() {
    use ipmc::ident::greybox::simulate_delayed;
    use ipmc::plant::IpmcModel;
    // A resonant strip filmed at 60 fps (every 50th frame missing) with 25 ms of dead time.
    let truth = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.1)
        .beta(0.5)
        .tau_r_s(3.0)
        .resonance(6.0, 0.2)
        .build()
        .unwrap();
    let t: Vec<f64> = (0..1200)
        .filter(|k| k % 50 != 21)
        .map(|k| k as f64 / 60.0)
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&t| if (0.5..10.5).contains(&t) { 1.0 } else { 0.0 })
        .collect();
    let y = simulate_delayed(&truth, 0.025, &t, &u).unwrap();
    let mut csv = String::from("t_s,u,y\n");
    for k in 0..t.len() {
        let wiggle = if k % 3 == 0 { 1e-6 } else { -5e-7 };
        csv.push_str(&format!("{},{},{}\n", t[k], u[k], y[k] + wiggle));
    }
    let path = tmp("resonant_step.csv");
    std::fs::write(&path, csv).unwrap();
    let args = [
        "identify",
        "--model",
        "greybox",
        "--resonance",
        "--fit-delay",
        "--input",
        path.to_str().unwrap(),
    ];
    let mut with_json = args.to_vec();
    with_json.push("--json");
    let out = ipmc(&with_json);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    for (name, value) in [
        ("gain", 0.006),
        ("tau1_s", 0.1),
        ("beta", 0.5),
        ("tau_r_s", 3.0),
        ("resonance_hz", 6.0),
        ("damping", 0.2),
        ("delay_s", 0.025),
    ] {
        let p = &j["parameters"][name];
        assert!(
            (p["value"].as_f64().unwrap() - value).abs() < 1e-2 * value,
            "{name}: {p}"
        );
    }
    let human = ipmc(&args);
    let text = String::from_utf8_lossy(&human.stdout);
    assert!(
        text.contains("resonance (Hz)") && text.contains("delay (s)"),
        "{text}"
    );
    // --max-delay-s without --fit-delay, and grey-box flags on the black box, are refused.
    let out = ipmc(&[
        "identify",
        "--model",
        "greybox",
        "--max-delay-s",
        "0.1",
        "--input",
        path.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fit-delay"));
    let out = ipmc(&["identify", "--input", path.to_str().unwrap(), "--resonance"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--model greybox"));
    let out = ipmc(&[
        "identify",
        "--model",
        "greybox",
        "--fit-delay",
        "--max-delay-s",
        "-1",
        "--input",
        path.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("max_delay_s"));
}

#[test]
fn a_camera_recording_from_plant_identifies_through_its_pixels() {
    // `ipmc plant --camera-fps` records the strip as the paper's camera would (1 % of frames
    // lost, 0.02 mm noise, 0.09 mm pixels, a drift); `ipmc identify` reads its `u_v` column
    // by itself and, told the pixel, covers the strip it was made from.
    let path = tmp("plant_camera.csv");
    let out = ipmc(&[
        "plant",
        "--model",
        "relaxing",
        "--gain",
        "6",
        "--tau1",
        "0.114",
        "--beta",
        "0.5",
        "--tau-r",
        "4",
        "--input",
        "step:1:0.5",
        "--duration",
        "20",
        "--camera-fps",
        "60",
        "--drop",
        "0.01",
        "--noise",
        "0.02",
        "--quantum",
        "0.09",
        "--drift",
        "0.005",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert!((1170..1200).contains(&rows.len()), "{} frames", rows.len());
    let out = ipmc(&[
        "identify",
        "--model",
        "greybox",
        "--drift",
        "--quantum",
        "0.09",
        "--input",
        path.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    for (name, value) in [
        ("gain", 6.0),
        ("tau1_s", 0.114),
        ("beta", 0.5),
        ("tau_r_s", 4.0),
    ] {
        let ci = j["parameters"][name]["ci95"].as_array().unwrap().clone();
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(
            lo <= value && value <= hi,
            "{name}: [{lo}, {hi}] misses {value}"
        );
    }
    assert_eq!(j["quantum"], 0.09);
    // Camera flags need --camera-fps, which needs the grey-box strip; a bad pixel is named.
    let out = ipmc(&[
        "plant",
        "--input",
        "step:1",
        "--duration",
        "1",
        "--noise",
        "0.1",
        "--out",
        "-",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--camera-fps"));
    let out = ipmc(&[
        "plant",
        "--input",
        "step:1",
        "--duration",
        "1",
        "--camera-fps",
        "60",
        "--out",
        "-",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--model relaxing"));
    let out = ipmc(&[
        "plant",
        "--model",
        "relaxing",
        "--input",
        "step:1",
        "--duration",
        "1",
        "--camera-fps",
        "60",
        "--drop",
        "1",
        "--out",
        "-",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("drop_probability"));
    let out = ipmc(&[
        "identify",
        "--model",
        "greybox",
        "--quantum",
        "0",
        "--input",
        path.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("quantum"));
}

#[test]
fn identify_ct_reads_a_step_at_uneven_time_stamps() {
    use ipmc::ident::ct::{CtModel, Section};
    // 2 (0.05 s + 1)/((1.5 s + 1)(0.114 s + 1)): a 1 V step at 0.5 s, 60 fps, every 40th frame
    // missing, plus a deterministic ±1e-5 wiggle so the residual variance is not zero.
    let truth = CtModel::new(
        2.0,
        vec![Section::from_real_poles(1.5, 0.114).unwrap()],
        vec![0.05],
        0.0,
    )
    .unwrap();
    let t: Vec<f64> = (0..1200)
        .filter(|k| k % 40 != 17)
        .map(|k| k as f64 / 60.0)
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
        .collect();
    let y = truth.simulate(&t, &u).unwrap();
    let mut csv = String::from("t_s,u,y\n");
    for k in 0..t.len() {
        let wiggle = if k % 3 == 0 { 1e-5 } else { -5e-6 };
        csv.push_str(&format!("{},{},{}\n", t[k], u[k], y[k] + wiggle));
    }
    let path = tmp("ct_step.csv");
    std::fs::write(&path, csv).unwrap();
    let p = path.to_str().unwrap();
    let j = json_of(&ipmc(&[
        "identify", "--model", "ct", "--poles", "2", "--zeros", "1", "--input", p, "--json",
    ]));
    assert_eq!(j["model"], "ct");
    for (name, value) in [
        ("gain", 2.0),
        ("tau_s[0]", 1.5),
        ("tau_s[1]", 0.114),
        ("zero_tau_s[0]", 0.05),
    ] {
        let e = &j["parameters"][name];
        let ci = e["ci95"].as_array().unwrap();
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(
            (e["value"].as_f64().unwrap() - value).abs() < 1e-3 * value,
            "{name}: {e}"
        );
        assert!(lo < value && value < hi, "{name}: {e}");
        assert!(e["std_err"].as_f64().unwrap() > 0.0, "{name}: {e}");
    }
    // The human summary, with a fitted delay (the truth has none: ~0 within its interval).
    let out = ipmc(&[
        "identify",
        "--model",
        "ct",
        "--poles",
        "2",
        "--zeros",
        "1",
        "--fit-delay",
        "--input",
        p,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("delay (s)") && text.contains("95 % intervals"),
        "{text}"
    );
}

#[test]
fn identify_tf_accepts_a_single_step_from_rest() {
    use ipmc::plant::{ContinuousTf, Discretization};
    // A uniform 60 fps step from rest at the first sample: the ARX start's regressors are
    // rank deficient; the continuous-time start takes over.
    let truth = ContinuousTf::new(vec![0.1, 2.0], vec![0.05, 0.6, 1.0])
        .unwrap()
        .discretize(1.0 / 60.0, Discretization::ZeroOrderHold)
        .unwrap();
    let u = vec![1.0; 600];
    let y = truth.forced_response(&u).unwrap();
    let mut csv = String::from("t_s,u,y\n");
    for k in 0..u.len() {
        csv.push_str(&format!("{},{},{}\n", k as f64 / 60.0, u[k], y[k]));
    }
    let path = tmp("tf_step.csv");
    std::fs::write(&path, csv).unwrap();
    let p = path.to_str().unwrap();
    let j = json_of(&ipmc(&["identify", "--input", p, "--order", "2", "--json"]));
    assert_eq!(j["start"], "continuous_time");
    assert!(j["fit_percent"].as_f64().unwrap() > 99.99, "{j}");
    let den: Vec<f64> = j["den"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in den.iter().zip(truth.den()) {
        assert!((a - b).abs() < 1e-6, "{den:?} vs {:?}", truth.den());
    }
}

#[test]
fn identify_ct_refuses_bad_flags() {
    let path = tmp("ct_flags.csv");
    let mut csv = String::from("t_s,u,y\n");
    for k in 0..100 {
        csv.push_str(&format!(
            "{},1,{}\n",
            k as f64 * 0.01,
            1.0 - (-(k as f64) * 0.05).exp()
        ));
    }
    std::fs::write(&path, csv).unwrap();
    let p = path.to_str().unwrap();
    let stderr_of = |args: &[&str]| {
        let out = ipmc(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    assert!(stderr_of(&["identify", "--model", "ct", "--input", p]).contains("--poles"));
    let e = stderr_of(&[
        "identify", "--model", "ct", "--poles", "2", "--zeros", "2", "--input", p,
    ]);
    assert!(e.contains("n_zeros = 2"), "{e}");
    let e = stderr_of(&["identify", "--model", "ct", "--poles", "9", "--input", p]);
    assert!(e.contains("n_poles = 9"), "{e}");
    let e = stderr_of(&["identify", "--poles", "2", "--input", p]);
    assert!(e.contains("--model ct"), "{e}");
    let e = stderr_of(&[
        "identify",
        "--model",
        "ct",
        "--poles",
        "1",
        "--fit-delay",
        "--delay-s",
        "0.1",
        "--input",
        p,
    ]);
    assert!(e.contains("cannot be used with"), "{e}");
    let e = stderr_of(&[
        "identify",
        "--model",
        "ct",
        "--poles",
        "1",
        "--delay-s",
        "-0.1",
        "--input",
        p,
    ]);
    assert!(e.contains("delay_s"), "{e}");
    // The grey box's own flags are refused on ct.
    let e = stderr_of(&[
        "identify",
        "--model",
        "ct",
        "--poles",
        "1",
        "--quantum",
        "0.1",
        "--input",
        p,
    ]);
    assert!(e.contains("--model greybox"), "{e}");
}

/// A resonance at 2 Hz (ζ = 0.2) behind an 8 Hz lag, ZOH at 100 Hz, driven by white noise
/// for 200 s, with 1 % output noise: written as `t_s,u,y`; the model returned.
fn white_noise_recording(path: &std::path::Path) -> ipmc::plant::TransferFunction {
    use ipmc::plant::sensors::GaussianNoise;
    use ipmc::plant::{ContinuousTf, Discretization};
    let wn = 2.0 * std::f64::consts::PI * 2.0;
    let den = ipmc::plant::poly::mul(&[1.0, 2.0 * 0.2 * wn, wn * wn], &[0.02, 1.0]);
    let tf = ContinuousTf::new(vec![wn * wn], den)
        .unwrap()
        .discretize(0.01, Discretization::ZeroOrderHold)
        .unwrap();
    let mut g = GaussianNoise::new(1.0, 5).unwrap();
    let u: Vec<f64> = (0..20_000).map(|_| g.sample()).collect();
    let y = tf.forced_response(&u).unwrap();
    let mut e = GaussianNoise::new(0.01, 6).unwrap();
    let mut csv = String::from("t_s,u,y\n");
    for k in 0..u.len() {
        csv.push_str(&format!(
            "{},{},{}\n",
            k as f64 * 0.01,
            u[k],
            y[k] + e.sample()
        ));
    }
    std::fs::write(path, csv).unwrap();
    tf
}

#[test]
fn identify_frf_prints_one_json_object_and_draws_the_bode_figure() {
    let path = tmp("white.csv");
    let plant = white_noise_recording(&path);
    let csv = path.to_str().unwrap();
    let stem = tmp("bode");
    let out = ipmc(&[
        "identify",
        "--input",
        csv,
        "--order",
        "3",
        "--frf",
        "--json",
        "--plot",
        stem.to_str().unwrap(),
    ]);
    let v = json_of(&out);
    let arr = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (f, mag, phase, coh) = (
        arr("frequency_hz"),
        arr("magnitude"),
        arr("phase_deg"),
        arr("coherence"),
    );
    // 20 000 samples: segments of 4096 (8 averages), 2048 frequencies up to Nyquist.
    assert_eq!(v["segment_len"].as_u64(), Some(4096));
    assert_eq!(v["n_averages"].as_u64(), Some(8));
    assert_eq!(f.len(), 2048);
    assert!((f[0] - 100.0 / 4096.0).abs() < 1e-12);
    assert!(mag.len() == f.len() && phase.len() == f.len() && coh.len() == f.len());
    assert!(coh.iter().all(|c| (0.0..=1.0).contains(c)));
    // Where the coherence is high the estimate is the model's response to within its
    // scatter (γ² ≥ 0.999 up to 10 Hz: σ(|H|)/|H| ≤ 0.8 %).
    let truth = plant.freq_response(&f).unwrap();
    let mut checked = 0;
    for k in 0..f.len() {
        if f[k] <= 10.0 && coh[k] >= 0.999 {
            checked += 1;
            let rel = (mag[k] - truth[k].norm()).abs() / truth[k].norm();
            assert!(rel < 0.03, "{} Hz: {} vs {}", f[k], mag[k], truth[k].norm());
        }
    }
    assert!(checked >= 100, "{checked}");
    // The fitted model's response over the same grid, and the fit's summary.
    let model = &v["models"][0];
    assert_eq!(model["magnitude"].as_array().unwrap().len(), f.len());
    // At the noise floor: MSE ≈ σ² = 1e-4 is 97.4 % of this output's spread.
    assert!(v["fit"]["fit_percent"].as_f64().unwrap() > 97.0);
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("frequency (Hz)") && svg.contains("coherence"));
}

#[test]
fn identify_frf_table_and_the_frequency_domain_fit() {
    let csv = reference_csv("ipmc_sweep_step");
    let out = ipmc(&[
        "identify",
        "--input",
        &csv,
        "--order",
        "4",
        "--frf",
        "--segment",
        "2000",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.lines().next().unwrap().contains("f (Hz)"), "{text}");
    // A non-power-of-two segment: 1000 frequencies (0.5 Hz apart), one line each.
    assert_eq!(text.lines().count(), 1 + 1000);
    let prbs = reference_csv("oe_prbs7");
    let out = ipmc(&[
        "identify",
        "--input",
        &prbs,
        "--order",
        "2",
        "--fit-domain",
        "frequency",
        "--json",
    ]);
    let v = json_of(&out);
    assert_eq!(v["domain"], "frequency");
    assert_eq!(v["den"].as_array().unwrap().len(), 3);
    // The time-domain optimum is 93.87 % (scipy, SIPPY): the frequency fit comes near it.
    let fit = v["fit_percent"].as_f64().unwrap();
    assert!(fit > 90.0 && fit <= 93.9, "{fit}");
    assert!(v["stable"].as_bool().unwrap());
}

#[test]
fn identify_frf_refusals_are_one_line() {
    let uneven = tmp("uneven.csv");
    let mut text = String::from("t_s,u,y\n");
    for k in 0..500 {
        let t = if k < 250 { k as f64 } else { k as f64 + 0.5 } * 0.01;
        text.push_str(&format!("{t},{},{}\n", (k % 7) as f64, (k % 5) as f64));
    }
    std::fs::write(&uneven, text).unwrap();
    let u = uneven.to_str().unwrap();
    let out = ipmc(&["identify", "--input", u, "--frf"]);
    assert_one_line_error(&out, "--model greybox");
    let csv = reference_csv("oe_prbs7");
    let long = ipmc(&["identify", "--input", &csv, "--frf", "--segment", "100000"]);
    assert_one_line_error(&long, "segment length 100000");
    let grey = ipmc(&[
        "identify",
        "--input",
        &csv,
        "--model",
        "greybox",
        "--fit-domain",
        "frequency",
    ]);
    assert_one_line_error(&grey, "--model tf");
    let plot_alone = ipmc(&["identify", "--input", &csv, "--plot", "/tmp/x"]);
    assert!(!plot_alone.status.success());
}

#[test]
fn design_multisine_and_prbs_write_csv_within_the_limit() {
    let path = tmp("ms.csv");
    let p = path.to_str().unwrap();
    let out = ipmc(&[
        "design",
        "multisine",
        "--band",
        "0.1:5",
        "--duration",
        "20",
        "--ts",
        "0.001",
        "--limit",
        "2.5",
        "--out",
        p,
        "--json",
    ]);
    let v = json_of(&out);
    assert_eq!(v["lines"].as_u64(), Some(99)); // 0.1, 0.15, …, 5 Hz
    let cf = v["crest_factor"].as_f64().unwrap();
    assert!(cf < 1.6 && cf < v["schroeder_crest_factor"].as_f64().unwrap());
    assert!(String::from_utf8_lossy(&out.stderr).contains("crest factor"));
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t_s,u"));
    let u: Vec<f64> = lines
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(u.len(), 20_000);
    let max = u.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    assert!(max <= 2.5 && max > 2.49, "{max}");
    let prbs = tmp("prbs.csv");
    let out = ipmc(&[
        "design",
        "prbs",
        "--band",
        "0.1:5",
        "--duration",
        "12",
        "--out",
        prbs.to_str().unwrap(),
        "--json",
    ]);
    let v = json_of(&out);
    assert_eq!(v["bits"].as_u64(), Some(7));
    assert_eq!(v["samples_per_bit"].as_u64(), Some(88));
    let text = std::fs::read_to_string(&prbs).unwrap();
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.ends_with(",3") || l.ends_with(",-3"))
    );
}

#[test]
fn design_refusals_are_one_line_and_keep_the_old_file() {
    let path = tmp("keep.csv");
    std::fs::write(&path, "old").unwrap();
    let p = path.to_str().unwrap();
    let run = |band: &str, extra: &[&str]| {
        let mut args = vec!["design", "multisine", "--band", band, "--out", p];
        if !extra.contains(&"--duration") {
            args.extend_from_slice(&["--duration", "10"]);
        }
        args.extend_from_slice(extra);
        ipmc(&args)
    };
    assert_one_line_error(&run("0.1:5", &["--limit", "3.5"]), "above the strip's 3 V");
    assert_one_line_error(&run("0.1:5", &["--limit", "0"]), "limit_v");
    assert_one_line_error(&run("5:1", &[]), "0 < f_lo < f_hi");
    assert_one_line_error(&run("0.1", &[]), "F_LO:F_HI");
    assert_one_line_error(&run("0.1:600", &[]), "Nyquist");
    assert_one_line_error(&run("0.01:0.05", &[]), "no line");
    assert_one_line_error(&run("0.1:5", &["--period", "20"]), "longer than --duration");
    assert_one_line_error(&run("0.1:5", &["--duration", "1e9"]), "over the limit");
    let prbs = ipmc(&[
        "design",
        "prbs",
        "--band",
        "0.1:450",
        "--duration",
        "10",
        "--out",
        p,
    ]);
    assert_one_line_error(&prbs, "0.443/ts");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
    let help = ipmc(&["design", "--help"]);
    assert!(help.status.success());
}
