use super::detector::block_mean_into;
use super::*;
use approx::assert_abs_diff_eq;
use image::GrayImage;

/// A bar from the top edge down to `end_y` (exclusive pixel coverage computed exactly for an
/// axis-aligned bar x ∈ [xa, xb], y ≤ end_y) on a flat background.
fn bar(width: u32, height: u32, xa: f64, xb: f64, end_y: f64) -> GrayImage {
    GrayImage::from_fn(width, height, |x, y| {
        let cov_x = ((x as f64 + 0.5).min(xb) - (x as f64 - 0.5).max(xa)).clamp(0.0, 1.0);
        let cov_y = ((y as f64 + 0.5).min(end_y) - (y as f64 - 0.5)).clamp(0.0, 1.0);
        let v = 200.0 - 160.0 * cov_x * cov_y;
        image::Luma([v.round() as u8])
    })
}

/// A strip 300 px wide (read on a stride of lines) from a start 6 px beside it and an
/// axis tilted by 0.01 rad: found to a few hundredths of a pixel, and coarse to fine by the
/// detector from the whole frame.
#[test]
fn wide_strip_is_found_to_sub_pixel_from_a_poor_start() {
    let (xa, end) = (150.3, 240.6);
    // Blurred as optics blur (σ = 0.8 px): a sharp step's half-maximum crossing,
    // interpolated linearly between two pixels, would be off by up to 0.1 px.
    let img = image::imageops::blur(&bar(640, 300, xa, xa + 300.0, end), 0.8);
    let mut params = DetectorOptions::for_strip(300.0, 0.6, 1.0);
    params.core_half_px = 150.5;
    assert!(params.stride_px > 1);
    let truth = [xa + 150.0, end];
    let fit = refine_tip_from(
        &img,
        &params,
        [truth[0] + 6.0, truth[1] - 3.0],
        [0.01, 1.0],
        Capture::coarse(&params),
    )
    .expect("fit");
    assert_abs_diff_eq!(fit.x_px, truth[0], epsilon = 0.05);
    assert_abs_diff_eq!(fit.y_px, truth[1], epsilon = 0.05);
    assert!(fit.axis[0].abs() < 1e-3, "{:?}", fit.axis);
    let fit = Detector::new()
        .detect(&img, &params, Window::full(&img), [0.0, 1.0], None, None)
        .expect("coarse to fine");
    assert_abs_diff_eq!(fit.x_px, truth[0], epsilon = 0.05);
    assert_abs_diff_eq!(fit.y_px, truth[1], epsilon = 0.05);
}

#[test]
fn coarse_level_keeps_the_strip_24_to_48_px_wide() {
    assert_eq!(coarse_factor(3.0), 1);
    assert_eq!(coarse_factor(47.9), 1);
    assert_eq!(coarse_factor(48.0), 2);
    assert_eq!(coarse_factor(377.0), 8);
    for w in [48.0, 60.0, 100.0, 377.0, 1000.0] {
        let k = f64::from(coarse_factor(w));
        assert!((24.0..48.0).contains(&(w / k)), "{w}: {k}");
    }
    let img = GrayImage::from_fn(9, 5, |x, y| image::Luma([(x + 10 * y) as u8]));
    let mut out = GrayImage::new(1, 1);
    block_mean_into(&img, 2, &mut out);
    assert_eq!(out.dimensions(), (4, 2));
    // (0+1+10+11)/4 = 5.5 → 6 (rounded half up).
    assert_eq!(out.get_pixel(0, 0).0[0], 6);
}

#[test]
fn axis_aligned_bar_sub_pixel() {
    for (xa, end) in [(18.3, 30.2), (18.75, 30.9), (19.1, 31.45)] {
        let img = bar(40, 48, xa, xa + 2.8, end);
        let params = DetectorOptions::default();
        let (cx, cy) = find_extreme_edge(&img, Window::full(&img), 40, [0.0, 1.0]).expect("edge");
        let fit =
            refine_tip(&img, &params, [f64::from(cx), f64::from(cy)], [0.0, 1.0]).expect("fit");
        // 8-bit rounding of the coverage limits the accuracy to ~0.01 px here.
        assert_abs_diff_eq!(fit.x_px, xa + 1.4, epsilon = 0.03);
        assert_abs_diff_eq!(fit.y_px, end, epsilon = 0.02);
        assert_abs_diff_eq!(fit.mass_per_px, 160.0 * 2.8, epsilon = 3.0);
    }
}

#[test]
fn empty_image_has_no_edges() {
    let img = GrayImage::from_pixel(32, 32, image::Luma([128]));
    assert!(find_extreme_edge(&img, Window::full(&img), 40, [0.0, 1.0]).is_none());
    let tiny = GrayImage::new(2, 2);
    assert!(find_extreme_edge(&tiny, Window::full(&tiny), 40, [0.0, 1.0]).is_none());
}

#[test]
fn flat_image_is_no_strip_and_edges_out_of_frame_are_reported() {
    let img = GrayImage::from_pixel(64, 64, image::Luma([128]));
    let params = DetectorOptions::default();
    assert_eq!(
        refine_tip(&img, &params, [32.0, 32.0], [0.0, 1.0]),
        Err(Miss::NoStrip)
    );
    assert_eq!(
        refine_tip(&img, &params, [1.0, 32.0], [0.0, 1.0]),
        Err(Miss::OutOfFrame)
    );
}

#[test]
fn window_geometry() {
    let w = Window::centred([10.0, 10.0], 8.0, 100, 100);
    assert_eq!((w.x0, w.y0, w.x1, w.y1), (6, 6, 14, 14));
    let clipped = Window::centred([2.0, 98.0], 8.0, 100, 100);
    assert_eq!((clipped.x0, clipped.y1), (0, 100));
    assert_eq!(w.union(&clipped).area(), 14 * 94);
    assert!(w.contains([10.0, 10.0]) && !w.contains([20.0, 10.0]));
}
