//! Steps 1 and 2 of [`RouteLearner::finish`]: the strip's scale and polarity from the evidence
//! scan, then the free end's direction from the detector, on a ladder of strip widths.

use super::super::frames::LearningFrames;
use super::super::mask::MaskMoments;
use super::super::scan::{grow_window, peak_evidence, scan_in_tiles};
use super::super::stats::median;
use super::{LADDER_STEP, RouteLearner, Sweep};
use crate::detect::{Detector, DetectorOptions, Polarity, Window};
use crate::evidence::{EvidenceMap, EvidenceOptions};
use crate::{Error, Result};

/// What the evidence scan found (step 1).
pub(super) struct Scale {
    /// The polarity whose evidence stood out most.
    polarity: Polarity,
    /// About the strip's width: the smallest box reaching 70 % of the best signal-to-noise (px).
    box_px: u32,
    /// The largest box tried (px).
    max_box: u32,
    /// The window the scan looked in: the swept area grown by `max_box`.
    window: Window,
}

/// The free end found (step 2): the direction it points, the detector's settings, the window
/// it was found in.
pub(super) struct End {
    /// Unit vector the free end points along (in the image).
    pub(super) direction: [f64; 2],
    /// Provisional detector settings, with the winning polarity.
    pub(super) params: DetectorOptions,
    /// The detector's search window.
    pub(super) swept: Window,
}

/// The best direction and polarity of one rung: how many probe frames found an end that way.
struct Best {
    finds: usize,
    direction: [f64; 2],
    polarity: Polarity,
}

impl RouteLearner {
    /// Step 1, scale and polarity: the evidence filter's signal-to-noise on the moving pixels
    /// rises with its box until the box holds the strip's width, then levels off; the
    /// smallest box reaching 70 % of the best is about the strip's width.
    pub(super) fn scan_scale(
        &self,
        frames: &mut dyn LearningFrames,
        map: &mut EvidenceMap,
        sweep: &Sweep,
    ) -> Result<Scale> {
        let (w, h) = (self.width, self.height);
        let sigma = self.sigma;
        let max_box = (w.min(h) / 2).max(2);
        let boxes: Vec<u32> = std::iter::successors(Some(2u32), |b| Some(b * 2))
            .take_while(|&b| b <= max_box)
            .collect();
        let scan_window = grow_window(sweep.window, f64::from(max_box), w, h);
        let mut snr = vec![[Vec::new(), Vec::new()]; boxes.len()];
        frames.visit(sweep.step, &mut |_, f| {
            for (&b, per) in boxes.iter().zip(&mut snr) {
                let p = EvidenceOptions {
                    box_px: b,
                    threshold: 0.0,
                    polarity: Polarity::Dark,
                };
                // The filter's noise measured on the frame itself (pixel noise, texture and
                // vignetting alike), not assumed white.
                let (measured, [dark, bright]) = scan_in_tiles(
                    map,
                    f,
                    scan_window,
                    &p,
                    (&self.min, &self.max),
                    sweep.threshold,
                );
                let noise = measured.max(p.noise_of(sigma));
                per[0].push(dark / noise);
                per[1].push(bright / noise);
            }
        })?;
        let curve =
            |pol: usize| -> Vec<f64> { snr.iter().map(|per| median(per[pol].clone())).collect() };
        let (dark, bright) = (curve(0), curve(1));
        let best_of = |c: &[f64]| c.iter().copied().fold(0.0f64, f64::max);
        let (polarity, curve) = if best_of(&dark) >= best_of(&bright) {
            (Polarity::Dark, dark)
        } else {
            (Polarity::Bright, bright)
        };
        let top = best_of(&curve);
        let box_px = boxes
            .iter()
            .zip(&curve)
            .find(|(_, s)| **s >= 0.7 * top)
            .map_or(2, |(&b, _)| b);
        Ok(Scale {
            polarity,
            box_px,
            max_box,
            window: scan_window,
        })
    }

    /// The directions the free end may point: [`RouteOptions::outward`](super::RouteOptions)
    /// when set, else the swept area's principal axes and the image axes, both signs.
    pub(super) fn direction_candidates(&self, mask: &MaskMoments) -> Vec<[f64; 2]> {
        match self.config.outward {
            Some(o) => {
                let n = (o[0] * o[0] + o[1] * o[1]).sqrt();
                vec![[o[0] / n, o[1] / n]]
            }
            None => {
                let e1 = mask.principal_axis();
                let e2 = [-e1[1], e1[0]];
                vec![
                    e1,
                    [-e1[0], -e1[1]],
                    e2,
                    [-e2[0], -e2[1]],
                    [0.0, 1.0],
                    [0.0, -1.0],
                    [1.0, 0.0],
                    [-1.0, 0.0],
                ]
            }
        }
    }

    /// Step 2, direction and polarity: the pair with which the detector finds a strip end
    /// pointing that way in the most probe frames. Other moving things (a bubble's trail) do
    /// not produce strip ends, so they cannot win. A strip far wider than the scan's box (its
    /// edges look like thin strips to small boxes) finds no end at that scale: the next larger
    /// boxes are tried.
    pub(super) fn find_end(
        &self,
        frames: &mut dyn LearningFrames,
        map: &mut EvidenceMap,
        detector: &mut Detector,
        sweep: &Sweep,
        scale: &Scale,
        candidates: &[[f64; 2]],
    ) -> Result<End> {
        let mut ladder = box_ladder(scale.box_px, scale.max_box);
        let mut rung = 0;
        // Widths of the ends found on a rung that did not win: a strip far wider than the box
        // (a microscope view) is found now and then, and its width says which box to try.
        let mut widths_seen: Vec<f64> = Vec::new();
        let mut jumps = 0;
        let mut probed = 0usize;
        while rung < ladder.len() {
            let b = ladder[rung];
            rung += 1;
            let mut params = self.rung_params(frames, map, (sweep, scale), b)?;
            let swept = self.search_window(sweep.window, &params);
            let best;
            (best, probed) = probe_directions(
                frames,
                detector,
                sweep.step,
                (&params, swept),
                candidates,
                &mut widths_seen,
            )?;
            if best.finds >= 3 {
                params.polarity = best.polarity;
                return Ok(End {
                    direction: best.direction,
                    params,
                    swept,
                });
            }
            // Ends found, too few, and wider than this rung's strip: next, the box their width
            // asks for (at most three such jumps), unless a rung tried is it.
            if jumps < 3
                && !widths_seen.is_empty()
                && let Some(b_new) = wider_rung(
                    std::mem::take(&mut widths_seen),
                    b,
                    scale.max_box,
                    &ladder[..rung],
                )
            {
                jumps += 1;
                ladder.insert(rung, b_new);
            }
            widths_seen.clear();
        }
        Err(Error::RouteLearning {
            reason: format!(
                "no strip end found in {probed} probe frames (looked in every direction, dark \
                 and bright strips, strips {} to {} px wide)",
                scale.box_px, scale.max_box
            ),
        })
    }

    /// Provisional detector settings for a strip about `b` px wide: the filter's noise and the
    /// strip's evidence at this box, measured on the middle learning frame (the scan's figures
    /// belong to its own boxes).
    fn rung_params(
        &self,
        frames: &mut dyn LearningFrames,
        map: &mut EvidenceMap,
        (sweep, scale): (&Sweep, &Scale),
        b: u32,
    ) -> Result<DetectorOptions> {
        let (mut noise_b, mut peak_b) = (0.0f64, 0.0f64);
        let pol_index = usize::from(scale.polarity == Polarity::Bright);
        frames.visit(self.count / 2, &mut |i, f| {
            if i > 0 {
                let e = EvidenceOptions {
                    box_px: b,
                    threshold: 0.0,
                    polarity: Polarity::Dark,
                };
                map.compute(f, scale.window, &e);
                // The white-noise figure: the measured spread of a map over a wide strip
                // is the strip itself, not noise.
                noise_b = e.noise_of(self.sigma);
                let rows = 0..map.grid().1;
                let (min, max) = (&self.min, &self.max);
                peak_b = peak_evidence(map, min, max, sweep.threshold, self.width, rows)[pol_index];
            }
        })?;
        Ok(self.provisional(
            f64::from(b),
            scale.polarity,
            peak_b / noise_b.max(1e-9),
            noise_b,
        ))
    }
}

/// Box widths from the scan's `box_px` up to `max_box` in steps of [`LADDER_STEP`] (a wide
/// strip's band must hold it), even and at least 2 px.
fn box_ladder(box_px: u32, max_box: u32) -> Vec<u32> {
    std::iter::successors(Some(f64::from(box_px)), |b| Some(b * LADDER_STEP))
        .map(|b| (b.round() as u32 / 2 * 2).max(2))
        .take_while(|&b| b <= max_box)
        .collect()
}

/// The box the ends' `widths` ask for, if it is wider than this rung's `b` and no rung
/// `tried` is it (within 10 %).
fn wider_rung(widths: Vec<f64>, b: u32, max_box: u32, tried: &[u32]) -> Option<u32> {
    let wanted = median(widths) / LADDER_STEP;
    let b_new = ((wanted.round() as u32) / 2 * 2).clamp(2, max_box);
    let near = |t: u32| (f64::from(t) / f64::from(b_new)).ln().abs() < 0.1;
    (b_new > b && !tried.iter().any(|&t| near(t))).then_some(b_new)
}

/// Every candidate direction and both polarities tried on every `step`-th learning frame
/// with `params` in `swept`: the pair that found an end pointing its way (within 45°) most
/// often, and the number of frames probed. The widths of the ends found go to `widths_seen`.
fn probe_directions(
    frames: &mut dyn LearningFrames,
    detector: &mut Detector,
    step: usize,
    (params, swept): (&DetectorOptions, Window),
    candidates: &[[f64; 2]],
    widths_seen: &mut Vec<f64>,
) -> Result<(Best, usize)> {
    let pols = [Polarity::Dark, Polarity::Bright];
    let mut found = vec![[0usize; 2]; candidates.len()];
    let mut probed = 0usize;
    frames.visit(step, &mut |_, f| {
        probed += 1;
        for (&d, count) in candidates.iter().zip(&mut found) {
            for (pol, c) in pols.iter().zip(count.iter_mut()) {
                let p = DetectorOptions {
                    polarity: *pol,
                    ..*params
                };
                // The end must point the candidate way (within 45°).
                if let Ok(fit) = detector.detect(f, &p, swept, d, None, None)
                    && fit.axis[0] * d[0] + fit.axis[1] * d[1] > std::f64::consts::FRAC_1_SQRT_2
                {
                    *c += 1;
                    widths_seen.push(fit.width_px);
                }
            }
        }
    })?;
    let mut best = Best {
        finds: 0,
        direction: [0.0, 1.0],
        polarity: Polarity::Dark,
    };
    for (&d, count) in candidates.iter().zip(&found) {
        for (&pol, &c) in pols.iter().zip(count) {
            if c > best.finds {
                best = Best {
                    finds: c,
                    direction: d,
                    polarity: pol,
                };
            }
        }
    }
    Ok((best, probed))
}
