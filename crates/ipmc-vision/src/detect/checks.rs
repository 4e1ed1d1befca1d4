//! The checks a located end must pass.

use image::GrayImage;

use super::rect::for_each_in_rect;
use super::{DetectorOptions, Miss, TipFit};
use crate::lsq::NormalEquations;

/// The checks a located end must pass (see [`Miss`]).
pub(super) fn validate(
    img: &GrayImage,
    params: &DetectorOptions,
    fit: &TipFit,
) -> Result<(), Miss> {
    // Flanks: noise plus a little texture; a bubble rim or another object adds far more.
    let clutter_limit = params
        .flank_rms_limit
        .unwrap_or(2.0 * params.noise_sigma + 0.06 * params.contrast);
    if fit.flank_rms > clutter_limit {
        return Err(Miss::Clutter);
    }
    if let Some(expected) = params.mass_ratio {
        let ratio = fit.mass_ratio();
        if (ratio - expected).abs() > params.mass_tolerance * expected {
            return Err(Miss::Mass);
        }
    }
    // Mass beyond the end (from the blur's reach past it to the box edge) must be noise only.
    let gap = params.end_gap_px;
    let (beyond, samples) = mass_in_box(img, params, fit, gap, params.beyond_px + gap);
    // Half a pixel's length of strip (a twentieth of the box's depth for a wide strip's deep
    // box), or 4σ of the sum's own noise when the strip is faint.
    let noise = params.noise_sigma * samples.sqrt();
    let length = 0.5f64.max(0.05 * params.beyond_px);
    if beyond > (length * fit.mass_per_px).max(4.0 * noise) {
        return Err(Miss::Beyond);
    }
    Ok(())
}

/// Darkness (background = the fit's level) in the band between s_a and s_b past the end, and
/// the number of pixels summed.
fn mass_in_box(
    img: &GrayImage,
    params: &DetectorOptions,
    fit: &TipFit,
    s_a: f64,
    s_b: f64,
) -> (f64, f64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw().as_slice();
    let pol = params.polarity.sign();
    let (mut mass, mut n) = (0.0, 0.0);
    let tip = [fit.x_px, fit.y_px];
    let hb = params.half_band_px;
    // The background: for a wide strip's box (hundreds of pixels across, read on a stride), a
    // plane (1, s, t) through the box's own flanks, so vignetting and a gradient do not pass
    // for mass; else (and where the flanks are out of view) the fit's level.
    let mut eq = NormalEquations::<3>::new();
    for_each_in_rect(
        tip,
        fit.axis,
        [s_a, s_b],
        hb + params.flank_px,
        (w, h, 1, s_a),
        |k, s, t, _| {
            if t.abs() <= hb {
                return;
            }
            eq.add([1.0, s, t], f64::from(raw[k]), 1.0);
        },
    );
    let plane = if params.stride_px > 1 && eq.weight() >= 12.0 {
        eq.solve().unwrap_or([fit.background, 0.0, 0.0])
    } else {
        [fit.background, 0.0, 0.0]
    };
    // Past the end every pixel is read (the box is the end's own).
    for_each_in_rect(
        tip,
        fit.axis,
        [s_a, s_b],
        hb,
        (w, h, 1, s_a),
        |k, s, t, _| {
            let bg = plane[0] + plane[1] * s + plane[2] * t;
            mass += pol * (bg - f64::from(raw[k]));
            n += 1.0;
        },
    );
    (mass, n)
}
