//! The identification recording reader (`ipmc identify --input`): any bytes give a dataset
//! whose samples are finite and evenly spaced, or a typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let columns = ipmc_ident::dataset::Columns::default();
    if let Ok(d) = ipmc_ident::dataset::Dataset::from_csv_reader(data, &columns) {
        assert!(d.ts_s().is_finite() && d.ts_s() > 0.0);
        assert!(d.u().iter().chain(d.y()).all(|v| v.is_finite()));
        assert_eq!(d.u().len(), d.y().len());
        let _ = d.remove_offset();
    }
});
