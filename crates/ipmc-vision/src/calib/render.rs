//! Synthetic checkerboard views through a known camera, for tests and demos.

use image::GrayImage;
use ipmc_plant::sensors::GaussianNoise;
use nalgebra::{Rotation3, Vector3};

use super::{CameraModel, Checkerboard, Pose};
use crate::{Error, Result};

/// Grey level of the black squares.
const BLACK: u8 = 25;
/// Grey level of the white squares and the page.
const WHITE: u8 = 225;
/// Grey level of the table around the page.
const BACKGROUND: u8 = 90;
/// Subsamples per pixel side (8 × 8 = 64 per edge pixel).
const SUPERSAMPLE: usize = 8;

/// Multi-jittered subsample offsets within a pixel, in [0, 1)²: one per cell of an 8 × 8 grid,
/// and also one per row and per column of a 64 × 64 grid (Chiu, Shirley & Wang 1994), so an
/// edge at any angle — axis-aligned included — is resolved to 1/64 of a pixel, where a plain
/// 8 × 8 grid would quantise axis-aligned edges to 1/8 px.
const SUBSAMPLES: [(f64, f64); SUPERSAMPLE * SUPERSAMPLE] = {
    // Two permutations of 0..8 (any work; these spread the samples).
    const SX: [usize; 8] = [3, 6, 0, 5, 2, 7, 4, 1];
    const SY: [usize; 8] = [5, 2, 7, 0, 4, 1, 6, 3];
    let mut out = [(0.0, 0.0); SUPERSAMPLE * SUPERSAMPLE];
    let mut k = 0;
    while k < SUPERSAMPLE * SUPERSAMPLE {
        let (i, j) = (k % SUPERSAMPLE, k / SUPERSAMPLE);
        out[k] = (
            ((i * SUPERSAMPLE + SX[j]) as f64 + 0.5) / 64.0,
            ((j * SUPERSAMPLE + SY[i]) as f64 + 0.5) / 64.0,
        );
        k += 1;
    }
    out
};

/// The grey level at board-plane point (x, y) mm: squares on a white page with a one-square
/// margin, on a darker background.
fn shade(board: &Checkerboard, x: f64, y: f64) -> u8 {
    let s = board.square_mm();
    let (cols, rows) = (board.inner_cols() as f64, board.inner_rows() as f64);
    if x < -2.0 * s || y < -2.0 * s || x > (cols + 1.0) * s || y > (rows + 1.0) * s {
        return BACKGROUND;
    }
    if x < -s || y < -s || x >= cols * s || y >= rows * s {
        return WHITE;
    }
    let a = (x / s).floor() as i64 + 1;
    let b = (y / s).floor() as i64 + 1;
    if (a + b) % 2 == 0 { BLACK } else { WHITE }
}

/// Renders `board` seen by `camera` in `pose` into a `width` × `height` image: a white page
/// with a margin of one square around black and white squares (the outer square at corner 0
/// is black), on a grey background. Each pixel is the box-filtered (area-averaged) scene:
/// points are mapped through the inverse camera model ([`CameraModel::undistort_pixel`], so
/// distortion is exactly that of [`CameraModel::project`]) onto the board plane; pixels
/// crossed by an edge average 64 multi-jittered subsamples (edges resolved to 1/64 px at any
/// angle). Then Gaussian noise of `noise_sigma` grey levels (seeded by `seed`) is added and
/// the result rounded and clamped to 0–255.
///
/// # Errors
/// [`Error::ImageTooSmall`] for a zero size; an invalid `noise_sigma` (non-finite or < 0) as
/// the plant layer's [`ipmc_plant::Error::InvalidParameter`] naming `"sigma"`.
pub fn render_board(
    camera: &CameraModel,
    pose: &Pose,
    board: &Checkerboard,
    width: u32,
    height: u32,
    noise_sigma: f64,
    seed: u64,
) -> Result<GrayImage> {
    if width == 0 || height == 0 {
        return Err(Error::ImageTooSmall {
            what: "checkerboard rendering",
            width,
            height,
        });
    }
    let mut noise = GaussianNoise::new(noise_sigma, seed)?;
    let rt = pose.rotation_matrix().transpose();
    let centre = -(rt * Vector3::from(pose.translation_mm));
    let shade_at = |u: f64, v: f64| {
        let [xn, yn] = camera.undistort_pixel([u, v]);
        let dir = rt * Vector3::new(xn, yn, 1.0);
        let s = -centre.z / dir.z;
        if s > 0.0 && s.is_finite() {
            let p = centre + dir * s;
            shade(board, p.x, p.y)
        } else {
            BACKGROUND
        }
    };
    // Shades at the pixel corners (pixel centres are at integer coordinates, so pixel (x, y)
    // spans [x − 0.5, x + 0.5) × [y − 0.5, y + 0.5)). Squares are convex and far larger than a
    // pixel, so a pixel whose four corners agree lies in one region; only the others are
    // supersampled.
    let (wu, hu) = (width as usize, height as usize);
    let mut lattice = Vec::with_capacity((wu + 1) * (hu + 1));
    for y in 0..=hu {
        for x in 0..=wu {
            lattice.push(shade_at(x as f64 - 0.5, y as f64 - 0.5));
        }
    }
    let n2 = (SUPERSAMPLE * SUPERSAMPLE) as f64;
    let mut img = GrayImage::new(width, height);
    for (x, y, px) in img.enumerate_pixels_mut() {
        let (xu, yu) = (x as usize, y as usize);
        let c = lattice[yu * (wu + 1) + xu];
        let uniform = [
            lattice[yu * (wu + 1) + xu + 1],
            lattice[(yu + 1) * (wu + 1) + xu],
            lattice[(yu + 1) * (wu + 1) + xu + 1],
        ]
        .iter()
        .all(|&v| v == c);
        let mean = if uniform {
            f64::from(c)
        } else {
            let mut acc = 0.0;
            for (dx, dy) in SUBSAMPLES {
                acc += f64::from(shade_at(f64::from(x) - 0.5 + dx, f64::from(y) - 0.5 + dy));
            }
            acc / n2
        };
        let value = mean + noise.sample();
        px.0 = [value.round().clamp(0.0, 255.0) as u8];
    }
    Ok(img)
}

/// Twelve varied poses of `board` in front of `camera` for `width` × `height` images: one
/// frontal (view 0), then tilts of up to ±30° about the board's axes, in-plane turns up to
/// ±20°, distances varying by ±20 % around the one at which the page spans ~60 % of the
/// frame, and offsets of up to ±25 % of the half field of view. Each pose is pushed back
/// along its line of sight until the whole page (board and margin) projects at least 8 px
/// inside the frame.
pub fn standard_poses(
    camera: &CameraModel,
    board: &Checkerboard,
    width: u32,
    height: u32,
) -> Vec<Pose> {
    // (tilt about x °, tilt about y °, in-plane turn °, offset x, offset y, distance scale)
    const SET: [(f64, f64, f64, f64, f64, f64); 12] = [
        (0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        (25.0, 0.0, 5.0, 0.1, -0.1, 1.0),
        (-25.0, 0.0, -5.0, -0.1, 0.1, 1.05),
        (0.0, 28.0, 10.0, 0.2, 0.05, 1.1),
        (0.0, -28.0, -10.0, -0.2, -0.05, 0.95),
        (20.0, 20.0, 0.0, -0.15, 0.2, 1.15),
        (-20.0, 20.0, 15.0, 0.15, -0.2, 0.9),
        (20.0, -20.0, -15.0, 0.25, 0.15, 1.2),
        (-20.0, -20.0, 5.0, -0.25, -0.15, 1.0),
        (30.0, 10.0, 0.0, 0.0, 0.2, 1.1),
        (-10.0, -30.0, 0.0, 0.05, -0.2, 1.05),
        (12.0, 15.0, 20.0, -0.1, 0.0, 0.85),
    ];
    let s = board.square_mm();
    let (cols, rows) = (board.inner_cols() as f64, board.inner_rows() as f64);
    let (w, h) = (f64::from(width), f64::from(height));
    let centre_board = Vector3::new((cols - 1.0) * s / 2.0, (rows - 1.0) * s / 2.0, 0.0);
    let (page_w, page_h) = ((cols + 3.0) * s, (rows + 3.0) * s);
    let z0 = (camera.fx * page_w / (0.6 * w)).max(camera.fy * page_h / (0.6 * h));
    // Points along the page border (distortion bends its edges).
    let (x0, y0, x1, y1) = (-2.0 * s, -2.0 * s, (cols + 1.0) * s, (rows + 1.0) * s);
    let mut border = Vec::new();
    for k in 0..=16 {
        let t = f64::from(k) / 16.0;
        border.push([x0 + t * (x1 - x0), y0, 0.0]);
        border.push([x0 + t * (x1 - x0), y1, 0.0]);
        border.push([x0, y0 + t * (y1 - y0), 0.0]);
        border.push([x1, y0 + t * (y1 - y0), 0.0]);
    }
    let margin = 8.0;
    SET.iter()
        .map(|&(ax, ay, az, ox, oy, zs)| {
            let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), az.to_radians())
                * Rotation3::from_axis_angle(&Vector3::y_axis(), ay.to_radians())
                * Rotation3::from_axis_angle(&Vector3::x_axis(), ax.to_radians());
            let rv = rot.scaled_axis();
            let line_of_sight =
                Vector3::new(ox * (w / 2.0) / camera.fx, oy * (h / 2.0) / camera.fy, 1.0);
            let at = |z: f64| {
                let t = line_of_sight * z - rot * centre_board;
                Pose {
                    rotation: [rv.x, rv.y, rv.z],
                    translation_mm: [t.x, t.y, t.z],
                }
            };
            let mut z = z0 * zs;
            let mut pose = at(z);
            for _ in 0..60 {
                let inside = border.iter().all(|&p| {
                    let [u, v] = camera.project(&pose, p);
                    u >= margin && v >= margin && u <= w - 1.0 - margin && v <= h - 1.0 - margin
                });
                if inside {
                    break;
                }
                z *= 1.05;
                pose = at(z);
            }
            pose
        })
        .collect()
}
