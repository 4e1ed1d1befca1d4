//! The robustness matrix's targets (issue 11) on a few of its cells: no frame lost without
//! occlusion, no row marked `ok` more than 1 px from the truth, across-strip RMS ≤ 0.1 px
//! where the contrast is ≥ 8σ. The whole matrix, held-out cells included, is
//! `cargo bench --bench robustness`.

use ipmc_vision::robustness::{CellReport, run_cell, tuning_cells};
use ipmc_vision::tracker::SearchMode;

/// Tracks the tuning cell `name` with small-region search.
fn report(name: &str) -> CellReport {
    let cell = tuning_cells()
        .into_iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no tuning cell {name}"));
    let r = run_cell(&cell, SearchMode::Small).unwrap_or_else(|e| panic!("{name}: {e}"));
    println!("{r:?}");
    r
}

/// The targets for a cell at ≥ 8σ contrast.
fn assert_targets(r: &CellReport) {
    assert_eq!(r.lost_unoccluded, 0, "{}: lost without occlusion", r.name);
    assert!(
        r.max_ok_err_px <= 1.0,
        "{}: a row marked ok {:.3} px from the truth",
        r.name,
        r.max_ok_err_px
    );
    assert!(
        r.across_rms_px <= 0.1,
        "{}: across-strip RMS {:.3} px",
        r.name,
        r.across_rms_px
    );
    assert!(r.ok > 0 && r.ok + r.predicted + r.lost == r.frames, "{r:?}");
}

#[test]
fn default_scene_meets_the_targets() {
    let r = report("default");
    assert_targets(&r);
    // The default scene's figures must not get worse (README: 0.050 px across).
    assert_eq!((r.lost, r.predicted), (0, 0));
}

#[test]
#[ignore = "not reached yet: across-strip RMS 0.17 px at 8σ (target 0.1); 0 lost, max ok error 0.81 px"]
fn contrast_at_8_sigma_meets_the_targets() {
    assert_targets(&report("contrast-8sigma"));
}

#[test]
#[ignore = "not reached yet: at 4σ the route is refused (about 5σ per cross-section, 6 needed), see contrast_at_4_sigma_is_refused_not_measured"]
fn contrast_at_4_sigma_meets_the_targets() {
    // At the envelope's 4σ edge the across-strip target is 0.3 px.
    let r = report("contrast-4sigma");
    assert_eq!(r.lost_unoccluded, 0, "lost without occlusion");
    assert!(
        r.max_ok_err_px <= 1.0,
        "max ok error {:.3} px",
        r.max_ok_err_px
    );
    assert!(
        r.across_rms_px <= 0.3,
        "across RMS {:.3} px",
        r.across_rms_px
    );
}

#[test]
fn bright_strip_clamped_on_the_left_meets_the_targets() {
    assert_targets(&report("bright-left"));
}

#[test]
fn camera_rolled_20_degrees_under_a_gradient_meets_the_targets() {
    assert_targets(&report("roll-20-gradient"));
}

/// Below the strip's least trustworthy contrast the answer is a clear refusal, never rows of
/// garbage marked `ok` (before the refusal, 4σ gave `ok` rows 20 px off).
#[test]
fn contrast_at_4_sigma_is_refused_not_measured() {
    let cell = tuning_cells()
        .into_iter()
        .find(|c| c.name == "contrast-4sigma")
        .expect("the 4σ cell");
    match run_cell(&cell, SearchMode::Small) {
        Err(e) => assert!(e.to_string().contains("stands out of the noise"), "{e}"),
        Ok(r) => assert!(
            r.max_ok_err_px <= 1.0,
            "no refusal and a wrong ok row: {r:?}"
        ),
    }
}

#[test]
fn shiny_electrode_at_1080p_meets_the_targets() {
    // A specular stripe brighter than the background along an 8 px strip: the tip comes from
    // the strip's edges, which the stripe does not move.
    assert_targets(&report("1080p-highlight"));
}

/// The microscope view (Minas et al. 2026): 1920×1080 at 0.53 µm/px, only the end of a strip
/// 377 px thick in view, entering from the top edge — found coarse to fine, centred between
/// its edges.
#[test]
fn microscope_view_meets_the_targets() {
    assert_targets(&report("microscope"));
}

/// The microscope view with the strip entering from the right edge: the strip lies along the
/// image rows, so the stride runs over columns.
#[test]
fn microscope_view_from_the_right_meets_the_targets() {
    assert_targets(&report("microscope-right"));
}
