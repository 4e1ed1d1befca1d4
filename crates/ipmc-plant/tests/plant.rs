//! ipmc-plant's integration tests: independent numbers first: python-control / scipy reference vectors and exact
//! rational arithmetic.
//!
//! Tolerance: relative error ≤ 1e-9 (`TOL`), with two documented exceptions. For time responses
//! the error of each sample is measured relative to the peak magnitude of the trace (a pointwise
//! relative error is meaningless at the zero crossings of a chirp response).
//!
//! 1. `resonant_4th` time responses against python-control: `PYTHON_CONTROL_4TH_TOL` = 2e-7.
//!    Its poles lie within 2.5e-4 … 9e-3 of z = 1, and python-control's own floating-point
//!    simulation deviates from the exact (rational-arithmetic) response of the same
//!    coefficients by 1.56e-7 of the peak (`tests/data/gen_exact.py`). Against the exact
//!    response we hold `EXACT_4TH_TOL` = 4e-9: ours is 1.6e-9 off, bit-identical to scipy's
//!    `lfilter`; the direct form's rounding is amplified by the slow poles (a noise gain of
//!    order 1/(1 − p)).
//! 2. c2d coefficients that are the result of cancellation (Tustin's z³ numerator term is
//!    1.2e-8 against terms of 4.9e-5) are compared relative to the largest coefficient of
//!    their polynomial, at 1e-9, against exact rational arithmetic and python-control alike.

use approx::assert_relative_eq;
use ipmc_plant::{
    Complex64, ContinuousTf, DiscreteSystem, Discretization, StateSpace, TransferFunction,
};
use serde_json::Value;

const TOL: f64 = 1e-9;
const PYTHON_CONTROL_4TH_TOL: f64 = 2e-7;
const EXACT_4TH_TOL: f64 = 4e-9;

/// Reads a reference file. serde_json's `float_roundtrip` feature (set in the workspace) makes
/// every number parse to the exact double that was written: the clustered-root cases are so
/// ill-conditioned that a one-ulp parsing error moves a root by 1e-5.
fn load(name: &str) -> Value {
    let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn complex_of(v: &Value) -> Vec<Complex64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let p = vec_of(p);
            Complex64::new(p[0], p[1])
        })
        .collect()
}

fn case(name: &str) -> Value {
    load("lti_cases.json")["cases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap()
        .clone()
}

fn tf_of(c: &Value) -> TransferFunction {
    TransferFunction::new(
        vec_of(&c["num"]),
        vec_of(&c["den"]),
        c["ts_s"].as_f64().unwrap(),
    )
    .unwrap()
}

/// Max over samples of |ours − ref| / max|ref|.
fn trace_error(ours: &[f64], reference: &[f64]) -> f64 {
    assert_eq!(ours.len(), reference.len());
    let peak = reference.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    ours.iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs() / peak)
        .fold(0.0, f64::max)
}

fn assert_roots(ours: &[Complex64], reference: &[Complex64]) {
    assert_eq!(ours.len(), reference.len());
    for (a, b) in ours.iter().zip(reference) {
        assert!(
            (a - b).norm() <= TOL * b.norm(),
            "root {a} differs from reference {b}"
        );
    }
}

fn chirp(n: usize, ts: f64) -> Vec<f64> {
    let t_end = (n - 1) as f64 * ts;
    (0..n)
        .map(|k| {
            let t = k as f64 * ts;
            (2.0 * std::f64::consts::PI * (0.1 * t + 0.5 * (5.0 - 0.1) / t_end * t * t)).sin()
        })
        .collect()
}

fn check_case(name: &str, trace_tol: f64) {
    let c = case(name);
    let h = tf_of(&c);
    let ts = h.ts_s();
    assert_roots(&h.poles().unwrap(), &complex_of(&c["poles"]));
    assert_roots(&h.zeros().unwrap(), &complex_of(&c["zeros"]));
    match c["dc_gain"].as_f64() {
        Some(g) => assert_relative_eq!(h.dc_gain().unwrap(), g, max_relative = TOL),
        None => assert!(h.dc_gain().is_none()),
    }
    let step = vec_of(&c["step_response_first_3000"]);
    let e = trace_error(&h.step_response(step.len()), &step);
    assert!(e <= trace_tol, "{name} step error {e:e}");
    let imp = vec_of(&c["impulse_response_first_3000"]);
    let ours: Vec<f64> = h
        .impulse_response(imp.len())
        .iter()
        .map(|v| v / ts)
        .collect();
    let e = trace_error(&ours, &imp);
    assert!(e <= trace_tol, "{name} impulse error {e:e}");
    let chirp_ref = vec_of(&c["chirp_response_first_3000"]);
    let e = trace_error(
        &h.forced_response(&chirp(chirp_ref.len(), ts)).unwrap(),
        &chirp_ref,
    );
    assert!(e <= trace_tol, "{name} chirp error {e:e}");
    // The state-space simulator agrees with the transfer-function one.
    let mut sim = h.to_state_space().simulator();
    let ss_step: Vec<f64> = (0..step.len()).map(|_| sim.step(1.0)).collect();
    let e = trace_error(&ss_step, &step);
    assert!(e <= trace_tol, "{name} state-space step error {e:e}");
    let freqs = vec_of(&c["freq_hz"]);
    let mag = vec_of(&c["freq_response_mag"]);
    let phase = vec_of(&c["freq_response_phase_rad"]);
    for ((resp, m), p) in h
        .freq_response(&freqs)
        .unwrap()
        .iter()
        .zip(&mag)
        .zip(&phase)
    {
        let reference = Complex64::from_polar(*m, *p);
        assert!(
            (resp - reference).norm() <= TOL * m,
            "{name}: H = {resp} vs {reference}"
        );
    }
}

#[test]
fn paper_eq2_matches_python_control() {
    check_case("paper_eq2", TOL);
}

#[test]
fn resonant_4th_matches_python_control() {
    check_case("resonant_4th", PYTHON_CONTROL_4TH_TOL);
}

#[test]
fn state_space_round_trip() {
    for name in ["paper_eq2", "resonant_4th"] {
        let h = tf_of(&case(name));
        let back = h.to_state_space().to_tf().unwrap();
        for (a, b) in back.den().iter().zip(h.den()) {
            assert_relative_eq!(a, b, max_relative = 1e-12);
        }
        for (a, b) in back.num().iter().zip(h.num()) {
            assert_relative_eq!(a, b, max_relative = 1e-9);
        }
        let ss = StateSpace::from_tf(&h);
        assert_roots(&ss.poles().unwrap(), &h.poles().unwrap());
    }
}

/// Each coefficient within `tol` relative to the largest coefficient of the polynomial.
fn assert_coeffs(ours: &[f64], reference: &[f64], tol: f64, what: &str) {
    assert_eq!(ours.len(), reference.len(), "{what}: length");
    let scale = reference.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    for (a, b) in ours.iter().zip(reference) {
        assert!((a - b).abs() <= tol * scale, "{what}: {a:e} vs {b:e}");
    }
}

#[test]
fn c2d_matches_python_control() {
    let r = load("c2d.json");
    let g = ContinuousTf::new(vec_of(&r["continuous_num"]), vec_of(&r["continuous_den"])).unwrap();
    let ts = r["ts_s"].as_f64().unwrap();
    for (key, method) in [
        ("zoh", Discretization::ZeroOrderHold),
        ("bilinear", Discretization::Tustin { prewarp_hz: None }),
        ("matched", Discretization::Matched),
    ] {
        let h = g.discretize(ts, method).unwrap();
        let m = &r["methods"][key];
        assert_coeffs(h.den(), &vec_of(&m["den"]), TOL, key);
        assert_coeffs(h.num(), &vec_of(&m["num"]), TOL, key);
    }
}

/// The grey-box family reproduces the `resonant_4th` reference plant: K = 9, β = 1/3, τr = 4
/// is the note's K·(tz s + 1)/(tp s + 1) with K = 6, tz = 6, tp = 4, rewritten in our form.
#[test]
fn grey_box_family_matches_resonant_4th() {
    let r = load("c2d.json");
    let model = ipmc_plant::IpmcModel::builder()
        .gain(9.0)
        .tau1_s(0.114)
        .beta(1.0 / 3.0)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .unwrap();
    let g = model.continuous();
    let reference =
        ContinuousTf::new(vec_of(&r["continuous_num"]), vec_of(&r["continuous_den"])).unwrap();
    assert_coeffs(g.den(), reference.den(), 1e-12, "continuous den");
    assert_coeffs(g.num(), reference.num(), 1e-12, "continuous num");
    let h = model.discretize(1e-3).unwrap();
    let zoh = &r["methods"]["zoh"];
    assert_coeffs(h.den(), &vec_of(&zoh["den"]), TOL, "family zoh den");
    assert_coeffs(h.num(), &vec_of(&zoh["num"]), TOL, "family zoh num");
    assert_relative_eq!(model.static_gain(), 6.0, max_relative = 1e-12);
}

#[test]
fn responses_match_exact_arithmetic() {
    let exact = load("exact_responses.json");
    for (name, tol) in [("paper_eq2", TOL), ("resonant_4th", EXACT_4TH_TOL)] {
        let h = tf_of(&case(name));
        let e = &exact["cases"][name];
        let step = vec_of(&e["step_response"]);
        let err = trace_error(&h.step_response(step.len()), &step);
        assert!(err <= tol, "{name} step vs exact {err:e}");
        let chirp_exact = vec_of(&e["chirp_response"]);
        let u = chirp(chirp_exact.len(), h.ts_s());
        let err = trace_error(&h.forced_response(&u).unwrap(), &chirp_exact);
        assert!(err <= tol, "{name} chirp vs exact {err:e}");
    }
}

#[test]
fn tustin_matches_exact_arithmetic() {
    let r = load("c2d.json");
    let exact = load("exact_responses.json");
    let g = ContinuousTf::new(vec_of(&r["continuous_num"]), vec_of(&r["continuous_den"])).unwrap();
    let h = g
        .discretize(1e-3, Discretization::Tustin { prewarp_hz: None })
        .unwrap();
    assert_coeffs(
        h.num(),
        &vec_of(&exact["bilinear"]["num"]),
        TOL,
        "exact tustin num",
    );
    assert_coeffs(
        h.den(),
        &vec_of(&exact["bilinear"]["den"]),
        TOL,
        "exact tustin den",
    );
}

mod properties {
    use super::*;
    use ipmc_plant::Limit;
    use proptest::prelude::*;

    /// A stable second-order system from two real poles in (−0.99, 0.99) and a gain.
    fn stable_2nd() -> impl Strategy<Value = TransferFunction> {
        (-0.99..0.99f64, -0.99..0.99f64, 0.1..10.0f64, -0.9..0.9f64).prop_map(|(p1, p2, k, z)| {
            TransferFunction::new(vec![k, -k * z], vec![1.0, -(p1 + p2), p1 * p2], 0.01).unwrap()
        })
    }

    proptest! {
        #[test]
        fn saturation_never_leaves_its_limits(u in proptest::num::f64::ANY, l in 1e-3..1e3f64) {
            let s = Limit::symmetric(l).unwrap();
            let v = s.apply(u);
            prop_assert!((-l..=l).contains(&v));
        }

        #[test]
        fn state_space_round_trip_preserves_the_response(h in stable_2nd()) {
            let back = h.to_state_space().to_tf().unwrap();
            let (a, b) = (h.step_response(50), back.step_response(50));
            let peak = a.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            prop_assert!(trace_error(&b, &a) <= 1e-10 * peak.max(1.0));
        }

        #[test]
        fn series_multiplies_dc_gains(g in stable_2nd(), h in stable_2nd()) {
            let s = g.series(&h).unwrap();
            let want = g.dc_gain().unwrap() * h.dc_gain().unwrap();
            prop_assert!((s.dc_gain().unwrap() - want).abs() <= 1e-9 * want.abs().max(1e-12));
        }

        #[test]
        fn simulate_into_equals_stepping(h in stable_2nd(), u in proptest::collection::vec(-5.0..5.0f64, 1..200)) {
            let mut f = h.simulator();
            let stepped: Vec<f64> = u.iter().map(|&x| f.step(x)).collect();
            prop_assert_eq!(stepped, h.forced_response(&u).unwrap());
        }
    }
}

/// Roots clustered next to z = 1 (and next to 0) against 60-digit roots of the same stored
/// coefficients (`tests/data/gen_clustered_roots.py`). Error relative to the root's distance
/// from the nearer of 0 and 1, the quantity a time constant is computed from.
#[test]
fn clustered_roots_match_high_precision() {
    let data = load("clustered_roots.json");
    for (name, case) in data.as_object().unwrap() {
        let coeffs = vec_of(&case["coeffs"]);
        let exact = complex_of(&case["roots"]);
        let ours = ipmc_plant::poly::roots(&coeffs).unwrap();
        assert_eq!(ours.len(), exact.len(), "{name}");
        for (a, b) in ours.iter().zip(&exact) {
            let scale = (b - Complex64::new(1.0, 0.0)).norm().min(b.norm());
            let err = (a - b).norm() / scale;
            assert!(err <= 1e-9, "{name}: {a} vs {b}: relative error {err:e}");
        }
    }
}
