//! Annotated frames: the paper's "graphical display of the points".
//!
//! [`draw_overlay`] paints, over a grayscale frame: the learnt route's regions (dark grey), the
//! free end's path (blue), the window searched in this frame (yellow), the strip evidence found
//! there (cyan) and the tip (a green cross when measured, orange when predicted).
//!
//! ```
//! use image::{GrayImage, RgbImage};
//! # use ipmc_vision::detect::Window;
//! // (A route comes from `RouteLearner::finish`; see the crate docs.)
//! let frame = GrayImage::new(64, 48);
//! let mut out = RgbImage::new(1, 1);
//! ipmc_vision::overlay::gray_to_rgb_into(&frame, &mut out);
//! assert_eq!(out.dimensions(), (64, 48));
//! ```

use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_cross_mut, draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;

use crate::detect::Window;
use crate::route::Route;
use crate::tracker::{Status, TipMeasurement};

const REGION: Rgb<u8> = Rgb([90, 90, 90]);
const PATH: Rgb<u8> = Rgb([40, 90, 255]);
const SEARCHED: Rgb<u8> = Rgb([255, 220, 0]);
const EDGE: Rgb<u8> = Rgb([0, 230, 230]);
const TIP_OK: Rgb<u8> = Rgb([0, 220, 0]);
const TIP_PREDICTED: Rgb<u8> = Rgb([255, 140, 0]);

/// Copies a grayscale frame into an RGB image (resized if needed).
pub fn gray_to_rgb_into(frame: &GrayImage, out: &mut RgbImage) {
    if out.dimensions() != frame.dimensions() {
        *out = RgbImage::new(frame.width(), frame.height());
    }
    for (o, g) in out.pixels_mut().zip(frame.pixels()) {
        *o = Rgb([g[0], g[0], g[0]]);
    }
}

fn rect(w: Window) -> Option<Rect> {
    (!w.is_empty()).then(|| Rect::at(w.x0 as i32, w.y0 as i32).of_size(w.width(), w.height()))
}

/// Draws the annotated frame into `out` (see the module docs); the strip evidence drawn is the
/// route's detector's ([`crate::detect::DetectorOptions::evidence`]).
pub fn draw_overlay(
    frame: &GrayImage,
    route: &Route,
    measurement: &TipMeasurement,
    out: &mut RgbImage,
) {
    gray_to_rgb_into(frame, out);
    for r in route.regions() {
        if let Some(rc) = rect(r.window(frame.width(), frame.height())) {
            draw_hollow_rect_mut(out, rc, REGION);
        }
    }
    for pair in route.path().windows(2) {
        draw_line_segment_mut(
            out,
            (pair[0][0] as f32, pair[0][1] as f32),
            (pair[1][0] as f32, pair[1][1] as f32),
            PATH,
        );
    }
    let s = measurement.searched;
    if let Some(rc) = rect(s) {
        draw_hollow_rect_mut(out, rc, SEARCHED);
    }
    // Strip evidence in the searched window (bounded so a full-frame search stays readable):
    // the cells whose centre-surround evidence passes the detector's threshold.
    if s.area() <= 4_000_000 {
        let params = route.params();
        let e = crate::evidence::EvidenceOptions {
            polarity: params.polarity,
            ..params.evidence
        };
        let mut map = crate::evidence::EvidenceMap::new();
        map.compute(frame, s, &e);
        let (gw, gh) = map.grid();
        let (x0, y0, cell) = map.origin();
        let values = map.values();
        for gy in 0..gh.saturating_sub(1) {
            for gx in 0..gw.saturating_sub(1) {
                if f64::from(values[gy * gw + gx]) > e.threshold {
                    // The middle of the centre box.
                    let x = x0 + (gx as u32 + 1) * cell;
                    let y = y0 + (gy as u32 + 1) * cell;
                    if x < out.width() && y < out.height() {
                        out.put_pixel(x, y, EDGE);
                    }
                }
            }
        }
    }
    let colour = match measurement.status {
        Status::Ok => Some(TIP_OK),
        Status::Predicted => Some(TIP_PREDICTED),
        Status::Lost => None,
    };
    if let Some(c) = colour
        && measurement.x_px.is_finite()
        && measurement.y_px.is_finite()
    {
        {
            draw_cross_mut(
                out,
                c,
                measurement.x_px.round() as i32,
                measurement.y_px.round() as i32,
            );
        }
    }
}
