//! Bad input through the `ipmc` binary (issue 12): every case answers with exit 1 or 2 (never
//! a panic's 101), a one-line message naming the cause, and leaves every file that existed
//! before the run byte-identical.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn ipmc(args: &[&str]) -> Output {
    ipmc_stdin(args, None)
}

fn ipmc_stdin(args: &[&str], stdin: Option<&[u8]>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run ipmc");
    if let Some(bytes) = stdin {
        let mut pipe = child.stdin.take().expect("stdin");
        // The binary may stop reading early (that is the point): ignore a broken pipe.
        let _ = pipe.write_all(bytes);
    }
    child.wait_with_output().expect("wait")
}

/// A fresh directory for one test, removed when the test ends.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn dir(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("ipmc-bad-input-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    Scratch(d)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Every file under `root` with its bytes.
fn snapshot(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("ls") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let bytes = std::fs::read(&p).expect("read");
                out.push((p, bytes));
            }
        }
    }
    out.sort();
    out
}

/// Runs `args` (in `root`'s files' presence) and asserts: exit 1 or 2, one line on stderr
/// that contains every `needles` entry, and every file under `root` unchanged (none added,
/// none removed).
#[track_caller]
fn refused(root: &Path, args: &[&str], needles: &[&str]) {
    refused_stdin(root, args, None, needles);
}

#[track_caller]
fn refused_stdin(root: &Path, args: &[&str], stdin: Option<&[u8]>, needles: &[&str]) {
    let before = snapshot(root);
    let out = ipmc_stdin(args, stdin);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let code = out.status.code();
    assert!(
        matches!(code, Some(1 | 2)),
        "{args:?}: exit {code:?} (expected 1 or 2): {stderr}"
    );
    if code == Some(1) {
        // Logs may precede it; the cause is one line, the last.
        let causes: Vec<&str> = stderr.lines().filter(|l| l.starts_with("ipmc: ")).collect();
        assert_eq!(causes.len(), 1, "{args:?}: not one cause line: {stderr}");
        assert!(
            stderr.trim_end().ends_with(causes[0]),
            "{args:?}: the cause is not last: {stderr}"
        );
    }
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: {stderr:?} lacks {n:?}");
    }
    assert!(
        !stderr.contains("0000000000"),
        "{args:?}: a float printed with its zeros: {stderr}"
    );
    let after = snapshot(root);
    let names = |v: &[(PathBuf, Vec<u8>)]| v.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&before),
        names(&after),
        "{args:?}: files added or removed"
    );
    for ((p, a), (_, b)) in before.iter().zip(&after) {
        assert!(a == b, "{args:?}: {} changed", p.display());
    }
}

/// A precious file the runs must not touch.
fn precious(root: &Path, name: &str) -> PathBuf {
    let p = root.join(name);
    std::fs::write(&p, format!("{name}: the user's earlier results\n")).expect("write");
    p
}

/// `n` small gray frames (`w`×`h`, level `level`) as PNG files in `root/name`.
fn frames(root: &Path, name: &str, n: usize, w: u32, h: u32, level: u8) -> PathBuf {
    let d = root.join(name);
    std::fs::create_dir_all(&d).expect("dir");
    for i in 0..n {
        image::GrayImage::from_pixel(w, h, image::Luma([level]))
            .save(d.join(format!("frame_{i:05}.png")))
            .expect("png");
    }
    d
}

// ---------------------------------------------------------------------------------------------
// 2. Sizes the user controls

#[test]
fn sizes_are_bounded_before_they_are_allocated() {
    let root = dir("sizes");
    let out = precious(&root, "map.csv");
    let o = s(&out);
    refused(
        &root,
        &["hold-map", "--setpoints", "1:inf:1", "--out", o],
        &["--setpoints 1:inf:1", "finite"],
    );
    refused(
        &root,
        &["hold-map", "--setpoints", "1:1e9:1", "--out", o],
        &["1e9", "limit"],
    );
    refused(
        &root,
        &["hold-map", "--setpoints", "1:1e6:1", "--out", o],
        &["limit of 2000"],
    );
    refused(
        &root,
        &["hold-bound", "--horizon", "1e9", "--out", o],
        &["--horizon", "limit"],
    );
    let r = s(&root);
    refused(
        &root,
        &["render", "--out", r, "--seconds", "1e12"],
        &["--seconds 1e12", "limit"],
    );
    refused(
        &root,
        &[
            "simulate",
            "--controller",
            "mpc",
            "--horizon",
            "1e6",
            "--reference",
            "step:5",
            "--duration",
            "1",
            "--out",
            o,
        ],
        &["--horizon 1000000", "limit"],
    );
    refused(
        &root,
        &[
            "simulate",
            "--controller",
            "mpc",
            "--blocks",
            "100000",
            "--reference",
            "step:5",
            "--duration",
            "1",
        ],
        &["--blocks 100000", "limit"],
    );
    refused(
        &root,
        &[
            "plant",
            "--input",
            "step:1",
            "--duration",
            "1e9",
            "--out",
            o,
        ],
        &["samples", "limit"],
    );
    refused(
        &root,
        &["tune", "--iterations", "100000"],
        &["--iterations 100000", "limit"],
    );
    // A CSV "line" with no newline is not buffered without bound.
    let long = root.join("long.csv");
    std::fs::write(&long, vec![b'7'; 3 << 20]).expect("write");
    refused(
        &root,
        &["identify", "--input", s(&long)],
        &["long.csv", "line longer than"],
    );
    let frames_dir = frames(&root, "frames", 3, 64, 48, 100);
    refused(
        &root,
        &[
            "track",
            "--frames",
            s(&frames_dir),
            "--timestamps",
            s(&long),
            "--out",
            o,
        ],
        &["long.csv", "line longer than"],
    );
}

/// CRC-32 (PNG's), bit by bit: enough for a few header bytes.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 == 1 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A small PNG file that announces a `w`×`h` 8-bit gray image (its pixel data is cut short):
/// what a decoder would allocate for, if it trusted the header.
fn png_announcing(w: u32, h: u32) -> Vec<u8> {
    let chunk = |kind: &[u8], data: &[u8]| {
        let mut c = (data.len() as u32).to_be_bytes().to_vec();
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        c.extend_from_slice(&body);
        c.extend_from_slice(&crc32(&body).to_be_bytes());
        c
    };
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(b"IDAT", &[0x78, 0x9c, 0, 0]));
    png.extend(chunk(b"IEND", &[]));
    png
}

#[test]
fn frames_beyond_the_memory_budget_are_refused_before_decoding() {
    // 12 small files, each announcing 20000² px (400 MB decoded): refused from the header.
    let root = dir("huge_png");
    let out = precious(&root, "tip.csv");
    let huge = root.join("frames");
    std::fs::create_dir_all(&huge).expect("dir");
    for i in 0..12 {
        std::fs::write(
            huge.join(format!("f_{i:02}.png")),
            png_announcing(20_000, 20_000),
        )
        .expect("write");
    }
    refused(
        &root,
        &["track", "--frames", s(&huge), "--out", s(&out)],
        &["20000x20000", "memory budget"],
    );

    let root = dir("budget");
    let out = precious(&root, "tip.csv");
    let frames_dir = frames(&root, "frames", 3, 640, 480, 100);
    refused(
        &root,
        &[
            "track",
            "--frames",
            s(&frames_dir),
            "--memory-budget-mb",
            "1",
            "--out",
            s(&out),
        ],
        &["640x480", "memory budget", "--memory-budget-mb"],
    );
    // A stream announcing 8192² frames, with many decode threads: refused at its header.
    let header = b"YUV4MPEG2 W8192 H8192 F30:1 Cmono\n".to_vec();
    refused_stdin(
        &root,
        &[
            "track",
            "--frames",
            "-",
            "--decode-threads",
            "64",
            "--out",
            s(&out),
        ],
        Some(&header),
        &["8192x8192", "memory budget"],
    );
    refused(
        &root,
        &[
            "track",
            "--frames",
            s(&frames_dir),
            "--memory-budget-mb",
            "0",
            "--out",
            s(&out),
        ],
        &["--memory-budget-mb"],
    );
}

// ---------------------------------------------------------------------------------------------
// 3. Files lost or corrupted

#[test]
fn a_failed_track_leaves_the_previous_results() {
    let root = dir("track_fail");
    let out = precious(&root, "tip.csv");
    let o = s(&out);
    let good = frames(&root, "good", 4, 64, 48, 120);
    refused(
        &root,
        &["track", "--frames", s(&good), "--fps", "0", "--out", o],
        &["--fps 0"],
    );
    refused(
        &root,
        &["track", "--frames", s(&good), "--fps", "-1", "--out", o],
        &["--fps -1"],
    );
    let single = frames(&root, "single", 1, 64, 48, 120);
    refused(
        &root,
        &["track", "--frames", s(&single), "--out", o],
        &["route"],
    );
    let black = frames(&root, "black", 30, 64, 48, 0);
    refused(
        &root,
        &["track", "--frames", s(&black), "--out", o],
        &["route"],
    );
    let mixed = frames(&root, "mixed", 6, 64, 48, 120);
    image::GrayImage::new(32, 24)
        .save(mixed.join("frame_00003.png"))
        .expect("png");
    refused(
        &root,
        &["track", "--frames", s(&mixed), "--out", o],
        &["frame_00003.png"],
    );
    let truncated = frames(&root, "truncated", 6, 64, 48, 120);
    let victim = truncated.join("frame_00002.png");
    let bytes = std::fs::read(&victim).expect("read");
    std::fs::write(&victim, &bytes[..bytes.len() / 2]).expect("write");
    refused(
        &root,
        &["track", "--frames", s(&truncated), "--out", o],
        &["frame_00002.png"],
    );
    // Standard input ending in the middle of a frame.
    let mut y4m = b"YUV4MPEG2 W64 H48 F60:1 Cmono\n".to_vec();
    for _ in 0..3 {
        y4m.extend_from_slice(b"FRAME\n");
        y4m.extend(std::iter::repeat_n(90u8, 64 * 48));
    }
    y4m.extend_from_slice(b"FRAME\n");
    y4m.extend(std::iter::repeat_n(90u8, 100));
    refused_stdin(
        &root,
        &["track", "--frames", "-", "--out", o],
        Some(&y4m),
        &["-"],
    );
    // --json with --out -: both on stdout.
    refused(
        &root,
        &["track", "--frames", s(&good), "--out", "-", "--json"],
        &["--json and --out -"],
    );
}

#[test]
fn an_output_that_is_an_input_is_refused() {
    let root = dir("in_out");
    let good = frames(&root, "frames", 4, 64, 48, 120);
    let signals = precious(&root, "signals.csv");
    let times = precious(&root, "times.csv");
    let calib = precious(&root, "calib.json");
    let f = s(&good);
    refused(
        &root,
        &[
            "track",
            "--frames",
            f,
            "--signals",
            s(&signals),
            "--out",
            s(&signals),
        ],
        &["--out", "--signals"],
    );
    refused(
        &root,
        &[
            "track",
            "--frames",
            f,
            "--timestamps",
            s(&times),
            "--out",
            s(&times),
        ],
        &["--out", "--timestamps"],
    );
    refused(
        &root,
        &[
            "track",
            "--frames",
            f,
            "--calibration",
            s(&calib),
            "--out",
            s(&calib),
        ],
        &["--out", "--calibration"],
    );
    // The same file under another name (a hard link) is the same input.
    let link = root.join("alias.csv");
    std::fs::hard_link(&signals, &link).expect("link");
    refused(
        &root,
        &[
            "track",
            "--frames",
            f,
            "--signals",
            s(&signals),
            "--out",
            s(&link),
        ],
        &["--signals"],
    );
    // An overlay directory inside the frames directory would add frames.
    refused(
        &root,
        &[
            "track",
            "--frames",
            f,
            "--overlay",
            f,
            "--out",
            s(&root.join("t.csv")),
        ],
        &["--overlay", "inside the --frames directory"],
    );
    let sub = good.join("overlays");
    refused(
        &root,
        &[
            "track",
            "--frames",
            f,
            "--overlay",
            s(&sub),
            "--out",
            s(&root.join("t.csv")),
        ],
        &["--overlay"],
    );
    // calibrate --out over one of its board images.
    let boards = frames(&root, "boards", 2, 64, 48, 200);
    refused(
        &root,
        &[
            "calibrate",
            "--images",
            s(&boards),
            "--board",
            "9x6",
            "--square-mm",
            "2",
            "--out",
            s(&boards.join("frame_00000.png")),
        ],
        &["--out", "frame_00000.png"],
    );
}

#[test]
fn a_bad_scale_is_named_with_or_without_hard_mode() {
    let root = dir("render_scale");
    let out = root.join("seq");
    for scale in ["nan", "0", "-1"] {
        for hard in [false, true] {
            let mut args = vec![
                "render",
                "--out",
                s(&out),
                "--seconds",
                "0.1",
                "--mm-per-px",
                scale,
            ];
            if hard {
                args.push("--hard");
            }
            refused(&root, &args, &["mm_per_px"]);
        }
    }
}

#[test]
fn rendering_over_frames_needs_force() {
    let root = dir("render");
    let out = root.join("seq");
    let o = s(&out);
    let small = [
        "--width",
        "160",
        "--height",
        "120",
        "--mm-per-px",
        "0.36",
        "--fps",
        "20",
        "--noise",
        "1",
    ];
    let render = |seconds: &str, extra: &[&str]| {
        let mut args = vec!["render", "--out", o, "--seconds", seconds];
        args.extend_from_slice(&small);
        args.extend_from_slice(extra);
        ipmc(&args)
    };
    let first = render("0.5", &[]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let count = || std::fs::read_dir(out.join("frames")).expect("ls").count();
    assert_eq!(count(), 10);
    let mut args = vec!["render", "--out", o, "--seconds", "0.2"];
    args.extend_from_slice(&small);
    refused(&root, &args, &["already holds 10 frames", "--force"]);
    let forced = render("0.2", &["--force"]);
    assert!(
        forced.status.success(),
        "{}",
        String::from_utf8_lossy(&forced.stderr)
    );
    assert_eq!(count(), 4, "the stale frames are gone");
    let rows = std::fs::read_to_string(out.join("signals.csv"))
        .expect("read")
        .lines()
        .count();
    assert_eq!(rows, 5, "a header and one row per frame");
    // Zero frames and a file as the directory.
    let mut args = vec!["render", "--out", o, "--seconds", "0.001", "--force"];
    args.extend_from_slice(&small);
    refused(&root, &args, &["no frames"]);
    let file = precious(&root, "not_a_dir");
    refused(
        &root,
        &["render", "--out", s(&file), "--seconds", "0.5"],
        &["not_a_dir"],
    );
}

#[test]
fn hold_map_checks_every_output_before_working() {
    let root = dir("hold_map");
    let out = precious(&root, "map.csv");
    let plot = root.join("missing/dir/map");
    refused(
        &root,
        &[
            "hold-map",
            "--setpoints",
            "1:2:1",
            "--bands",
            "2",
            "--out",
            s(&out),
            "--plot",
            s(&plot),
        ],
        &["--plot", "does not exist"],
    );
    let fresh = root.join("fresh.csv");
    refused(
        &root,
        &[
            "hold-map",
            "--setpoints",
            "1:2:1",
            "--out",
            s(&fresh),
            "--plot",
            s(&plot),
        ],
        &["--plot"],
    );
    assert!(!fresh.exists());
    refused(
        &root,
        &["hold-bound", "--out", s(&root.join("nodir/b.csv"))],
        &["does not exist"],
    );
    refused(
        &root,
        &["hold-bound", "--out", s(&root)],
        &["is a directory"],
    );
}

// ---------------------------------------------------------------------------------------------
// 4. Nonsense written as data

/// A calibration JSON: a pinhole camera 300 mm in front of the board, with `pose` for view 0.
fn calibration(rotation: [f64; 3], translation: [f64; 3], fx: f64) -> String {
    serde_json::json!({
        "camera": {"fx": fx, "fy": 800.0, "cx": 320.0, "cy": 240.0,
                   "k1": 0.0, "k2": 0.0, "k3": 0.0, "p1": 0.0, "p2": 0.0},
        "board": {"inner_cols": 9, "inner_rows": 6, "square_mm": 2.0},
        "views": [{"rotation": rotation, "translation_mm": translation}],
        "rms_px": 0.1,
        "per_view_rms_px": [0.1],
        "image_width": 640,
        "image_height": 480,
    })
    .to_string()
}

#[test]
fn impossible_calibrations_and_scales_are_refused() {
    let root = dir("calib");
    let out = precious(&root, "tip.csv");
    let good = frames(&root, "frames", 4, 64, 48, 120);
    let half_pi = std::f64::consts::FRAC_PI_2;
    let cases: [(&str, String, &str); 5] = [
        (
            "in_plane",
            calibration([0.0; 3], [0.0, 0.0, 0.0], 800.0),
            "behind or beside",
        ),
        (
            "behind",
            calibration([0.0; 3], [0.0, 0.0, -300.0], 800.0),
            "behind",
        ),
        (
            "edge_on",
            calibration([half_pi, 0.0, 0.0], [0.0, 0.0, 300.0], 800.0),
            "edge-on",
        ),
        (
            "huge_pose",
            calibration([0.0; 3], [1e308, 0.0, 300.0], 800.0),
            "1e308",
        ),
        (
            "huge_camera",
            calibration([0.0; 3], [0.0, 0.0, 300.0], 1e308),
            "1e308",
        ),
    ];
    // The same calibration with a sane pose loads (the check is not a blanket refusal).
    let sane = root.join("sane.json");
    std::fs::write(&sane, calibration([0.0; 3], [0.0, 0.0, 300.0], 800.0)).expect("write");
    ipmc::vision::calib::Calibration::load_json(&sane).expect("a sane calibration loads");
    for (name, text, needle) in cases {
        let path = root.join(format!("{name}.json"));
        std::fs::write(&path, text).expect("write");
        refused(
            &root,
            &[
                "track",
                "--frames",
                s(&good),
                "--calibration",
                s(&path),
                "--out",
                s(&out),
            ],
            &[&format!("{name}.json"), needle],
        );
    }
    for scale in ["1e308", "0", "-1", "nan", "1e-300"] {
        refused(
            &root,
            &[
                "track",
                "--frames",
                s(&good),
                "--mm-per-px",
                scale,
                "--out",
                s(&out),
            ],
            &["--mm-per-px"],
        );
    }
}

#[test]
fn non_finite_or_empty_results_are_errors() {
    let root = dir("nonsense");
    let out = precious(&root, "y.csv");
    let o = s(&out);
    refused(
        &root,
        &[
            "plant",
            "--input",
            "step:1e308+step:1e308",
            "--duration",
            "1",
            "--out",
            o,
        ],
        &["step:1e308+step:1e308", "not finite"],
    );
    refused(
        &root,
        &[
            "plant",
            "--input",
            "step:1",
            "--duration",
            "1",
            "--ts",
            "10",
            "--out",
            o,
        ],
        &["no samples"],
    );
    refused(
        &root,
        &[
            "simulate",
            "--reference",
            "step:1e308",
            "--kp",
            "1e308",
            "--no-limit",
            "--duration",
            "0.1",
            "--out",
            o,
        ],
        &["diverged"],
    );
    refused(
        &root,
        &[
            "simulate",
            "--controller",
            "mpc",
            "--band",
            "-1",
            "--reference",
            "step:5",
            "--duration",
            "1",
        ],
        &["--band -1"],
    );
    // 100 mm is out of the strip's reach under ±3 V (6 mm/V): no run holds it.
    refused(
        &root,
        &["tune", "--iterations", "1", "--reference", "step:100"],
        &["no gains to choose"],
    );
}

#[test]
fn json_and_stdout_csv_conflict_everywhere() {
    let root = dir("json");
    for args in [
        vec![
            "plant",
            "--input",
            "step:1",
            "--duration",
            "1",
            "--out",
            "-",
            "--json",
        ],
        vec![
            "simulate",
            "--reference",
            "step:5",
            "--duration",
            "1",
            "--out",
            "-",
            "--json",
        ],
        vec!["hold-bound", "--out", "-", "--json"],
        vec!["hold-map", "--setpoints", "1:2:1", "--out", "-", "--json"],
    ] {
        refused(&root, &args, &["--json and --out -"]);
    }
}

#[test]
fn negative_numbers_reach_the_validation() {
    let root = dir("negative");
    let csv = precious(&root, "rec.csv");
    refused(
        &root,
        &["identify", "--input", s(&csv), "--order", "-1"],
        &["'-1'", "--order"],
    );
    refused(&root, &["hold-bound", "--band", "-2"], &["-2"]);
    refused(
        &root,
        &[
            "plant",
            "--input",
            "step:1",
            "--duration",
            "-1",
            "--out",
            s(&root.join("p.csv")),
        ],
        &["-1"],
    );
    refused(
        &root,
        &["render", "--out", s(&root.join("r")), "--fps", "-60"],
        &["--fps -60"],
    );
}

#[test]
fn floats_print_readably() {
    let root = dir("floats");
    refused(&root, &["hold-bound", "--band", "1e308"], &["1e308"]);
    refused(
        &root,
        &[
            "plant",
            "--input",
            "step:1",
            "--duration",
            "1",
            "--ts",
            "-1e300",
            "--out",
            s(&root.join("p.csv")),
        ],
        &["-1e300"],
    );
    // Written CSV numbers read back exactly and are short.
    let p = root.join("ok.csv");
    let run = ipmc(&[
        "plant",
        "--input",
        "step:1e-7",
        "--duration",
        "0.01",
        "--out",
        s(&p),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = std::fs::read_to_string(&p).expect("read");
    assert!(text.lines().all(|l| l.len() < 80), "{text}");
    assert!(text.contains("1e-7"), "{text}");
}

#[test]
fn the_rig_refuses_what_it_cannot_do_safely() {
    let root = dir("rig");
    let r = s(&root);
    let missing = format!("serial:{r}/no-such-port");
    // Above ±3 V only with the strip's own rating, and never above it.
    refused(
        &root,
        &[
            "run",
            "--drive",
            "emulate",
            "--duration",
            "1",
            "--limit",
            "5",
        ],
        &["above ±3 V", "rating"],
    );
    refused(
        &root,
        &[
            "run",
            "--drive",
            "emulate",
            "--duration",
            "1",
            "--limit",
            "5",
            "--strip-rating",
            "4",
        ],
        &["above the strip's rating"],
    );
    refused(
        &root,
        &[
            "run",
            "--drive",
            "emulate",
            "--duration",
            "1",
            "--limit",
            "nan",
        ],
        &["limit"],
    );
    // Addresses and specs that do not parse.
    refused(
        &root,
        &["run", "--drive", "usb:0", "--duration", "1"],
        &["serial:PATH"],
    );
    refused(
        &root,
        &["run", "--drive", "serial:/dev/x@9", "--duration", "1"],
        &["baud"],
    );
    refused(
        &root,
        &[
            "run",
            "--drive",
            "emulate",
            "--duration",
            "1",
            "--fault",
            "melt@1",
        ],
        &["unknown kind"],
    );
    refused(
        &root,
        &[
            "run",
            "--drive",
            "emulate",
            "--duration",
            "1",
            "--fault",
            "unplug",
        ],
        &["'@'"],
    );
    refused(
        &root,
        &[
            "run",
            "--drive",
            &missing,
            "--duration",
            "1",
            "--fault",
            "unplug@1",
        ],
        &["--fault needs --drive emulate"],
    );
    refused(
        &root,
        &["run", "--drive", "emulate", "--duration", "-1"],
        &["--duration"],
    );
    refused(
        &root,
        &["run", "--drive", "emulate", "--duration", "1e9"],
        &["--duration"],
    );
    refused(
        &root,
        &[
            "run",
            "--drive",
            "emulate",
            "--duration",
            "1",
            "--out",
            &format!("{r}/rec.csv"),
        ],
        &["--open-loop"],
    );
    // A port that is not there: a clear refusal after the wait, not a hang.
    refused(
        &root,
        &["rig", "check", "--drive", &missing],
        &["cannot open serial port"],
    );
    refused(&root, &["rig", "emulate", "--json"], &["--video"]);
}

/// A first-order response to a square wave, `t_s,u,y`, `rows` rows at 10 ms.
fn first_order_csv(rows: usize) -> String {
    let mut text = String::from("t_s,u,y\n");
    let mut y = 0.0;
    for k in 0..rows {
        let u = if (k / 25) % 2 == 0 { 1.0 } else { -1.0 };
        text.push_str(&format!("{},{u},{y}\n", k as f64 * 0.01));
        y = 0.9 * y + 0.1 * u;
    }
    text
}

/// Runs `ipmc ARGS` where one argument is `fifo`, a FIFO that a thread writes `bytes` into
/// once: the command must read it once, front to back (a second open would wait for a writer
/// that never comes). Bounded: a hang is a failure, not a stuck test.
#[cfg(unix)]
fn run_with_fifo(fifo: &Path, bytes: Vec<u8>, args: &[&str]) -> Output {
    let made = Command::new("mkfifo").arg(fifo).status().expect("mkfifo");
    assert!(made.success(), "mkfifo failed");
    let writer = {
        let fifo = fifo.to_path_buf();
        std::thread::spawn(move || {
            // Blocks until the reader opens the FIFO; a broken pipe is the run's to report.
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .open(&fifo)
                .expect("open fifo");
            let _ = f.write_all(&bytes);
        })
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_ipmc"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run ipmc");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while child.try_wait().expect("wait").is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            // Unblock the writer if the reader never opened the FIFO.
            let _ = std::fs::File::open(fifo);
            panic!("{args:?} on a FIFO did not end within 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    writer.join().expect("writer");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{args:?}: exit {:?}: {stderr}",
        out.status
    );
    out
}

#[cfg(unix)]
#[test]
fn a_fifo_input_is_read_once() {
    let root = dir("fifo");
    let fifo = root.join("rec.fifo");
    let out = run_with_fifo(
        &fifo,
        first_order_csv(400).into_bytes(),
        &["identify", "--input", s(&fifo), "--order", "1", "--json"],
    );
    let json: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
    // y[k+1] = 0.9 y[k] + 0.1 u[k], noise-free: the whole recording arrived and was fitted.
    let den = json["den"].as_array().expect("den");
    let num = json["num"].as_array().expect("num");
    let pole = den[1].as_f64().expect("a number");
    let gain = num[0].as_f64().expect("a number");
    assert!((pole + 0.9).abs() < 1e-6, "{json}");
    assert!((gain - 0.1).abs() < 1e-6, "{json}");

    // `ipmc track --signals` on a FIFO: the rendered clip's signals, one row per frame.
    let clip = root.join("clip");
    let rendered = ipmc(&["render", "--out", s(&clip), "--seconds", "0.5"]);
    assert!(rendered.status.success(), "render: {rendered:?}");
    let signals = std::fs::read(clip.join("signals.csv")).expect("signals.csv");
    let fifo = root.join("signals.fifo");
    let track = root.join("track.csv");
    run_with_fifo(
        &fifo,
        signals,
        &[
            "track",
            "--frames",
            s(&clip.join("frames")),
            "--signals",
            s(&fifo),
            "--out",
            s(&track),
        ],
    );
    let rows = std::fs::read_to_string(&track)
        .expect("track.csv")
        .lines()
        .count();
    assert_eq!(rows, 31, "a header and one row per frame (30 at 60 fps)");
}

#[test]
fn degenerate_recordings_and_references_are_refused_before_any_fit() {
    let root = dir("degenerate");
    let rec = root.join("rec.csv");
    std::fs::write(&rec, first_order_csv(200)).expect("write");
    let r = s(&rec);
    // The output named as the input: a fit of a signal to itself.
    for model in [&["tf"][..], &["greybox"], &["ct", "--poles", "1"]] {
        let mut args = vec!["identify", "--input", r, "--output-column", "u", "--model"];
        args.extend_from_slice(model);
        refused(&root, &args, &["same column \"u\""]);
    }
    refused(
        &root,
        &["identify", "--input", r, "--time-column", "y"],
        &["the time and the output are the same column"],
    );
    // One signal under two names.
    let mut twice = String::from("t_s,u,y\n");
    for k in 0..200 {
        let u = if (k / 25) % 2 == 0 { 1.0 } else { 0.0 };
        twice.push_str(&format!("{},{u},{u}\n", k as f64 * 0.01));
    }
    let twice_path = root.join("twice.csv");
    std::fs::write(&twice_path, twice).expect("write");
    for model in ["tf", "greybox"] {
        refused(
            &root,
            &["identify", "--input", s(&twice_path), "--model", model],
            &["equals the input column"],
        );
    }
    // A zero setpoint: nothing to tune for (it printed a delta of 666684 dB and exit 0).
    refused(
        &root,
        &["tune", "--reference", "step:0", "--iterations", "1"],
        &["no setpoint to tune for"],
    );
}
