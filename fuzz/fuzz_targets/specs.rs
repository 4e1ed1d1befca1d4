//! The signal, reference and setpoint specs (`--input`, `--reference`, `--drive`, the PID's
//! `kp,ki,kd`): any text parses to a signal whose samples over a bounded run are computed
//! without a panic (finite unless its parameters overflow), or a typed error naming it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use ipmc_plant::signals::Signal;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(signal) = text.parse::<Signal>() {
        // A bounded run: 2 s at 10 ms, also through the streaming iterator.
        if let Ok(v) = signal.sample(0.01, 2.0) {
            assert_eq!(v.len(), 200);
            let it: Vec<f64> = signal.iter(0.01).expect("iter").take(200).collect();
            for (a, b) in v.iter().zip(&it) {
                assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{a} vs {b}");
            }
        }
    }
    // Coefficient lists as the CLI splits them.
    for tok in text.split([',', ':']) {
        let _ = tok.trim().parse::<f64>();
    }
});
