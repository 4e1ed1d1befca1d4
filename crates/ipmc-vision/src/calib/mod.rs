//! Camera calibration: pixels to millimetres.
//!
//! Two ways to turn the tracker's pixels into millimetres:
//!
//! - [`PixelScale`]: one number, mm per px, from a reference of known length seen in a rest
//!   frame (e.g. the strip between clamp and tip). This is what the paper does implicitly; its
//!   setup gives [`PAPER_MM_PER_PX`].
//! - A full calibration from photographs of a [`Checkerboard`]: [`find_corners`] detects the
//!   inner corners of each view with sub-pixel accuracy, [`calibrate`] estimates a
//!   [`CameraModel`] (pinhole + Brown–Conrady distortion, as OpenCV) and one [`Pose`] per view
//!   by Zhang's method refined by Levenberg–Marquardt, and the resulting [`Calibration`] maps a
//!   pixel to millimetres on the plane of the first view ([`Calibration::plane_mm`]) — lay the
//!   board in the strip's plane for view 0.
//!
//! [`render_board`] draws a synthetic view of a board through a known camera (anti-aliased,
//! with noise) and [`standard_poses`] gives a varied set of board poses, for tests and demos.
//!
//! ```
//! use ipmc_vision::calib::{
//!     calibrate, find_corners, render_board, standard_poses, CameraModel, Checkerboard,
//! };
//!
//! let camera = CameraModel {
//!     k1: -0.2,
//!     k2: 0.05,
//!     ..CameraModel::pinhole(800.0, 805.0, 322.5, 238.0)
//! };
//! let board = Checkerboard::parse("9x6", 2.0)?;
//! let mut views = Vec::new();
//! for (i, pose) in standard_poses(&camera, &board, 640, 480).iter().take(10).enumerate() {
//!     let image = render_board(&camera, pose, &board, 640, 480, 2.0, i as u64)?;
//!     views.push(find_corners(&image, &board)?);
//! }
//! let calibration = calibrate(&views, &board, 640, 480)?;
//! assert!(calibration.rms_px < 0.1);
//! assert!((calibration.camera.fx - 800.0).abs() < 4.0);
//! // Millimetres on the board plane of view 0 (the plane of the strip).
//! let [x_mm, y_mm] = calibration.plane_mm([320.0, 240.0]);
//! assert!(x_mm.is_finite() && y_mm.is_finite());
//! # Ok::<(), ipmc_vision::Error>(())
//! ```
//!
//! # Why our own code
//!
//! The issue asked to evaluate the pure-Rust crates first (checked on crates.io with
//! `cargo info`):
//!
//! - `vision-calibration` 0.12 (MIT, calibration-rs): a full toolbox split over seven
//!   sub-crates (core, dataset, detect, optim, pipeline, mvg, …). It pins nalgebra 0.34, so it
//!   would put a second nalgebra next to the 0.35 that imageproc uses, and it is far more than a
//!   planar-board calibration needs.
//! - `calib-targets` 0.16 (MIT/Apache-2.0): chessboard, ChArUco, ArUco and "puzzleboard"
//!   detectors on top of `chess-corners`; seven sub-crates and clap, tracing and
//!   tracing-subscriber in its default features, and it needs Rust 1.91 (the workspace
//!   promises 1.89).
//! - `chess-corners` 2.1 (MIT): the ChESS corner detector with pyramids; pure Rust and
//!   light, but it needs Rust 1.91 and gives corners only (no grid ordering, no calibration).
//!
//! None adds a system library, and all three are young, fast-moving crates by one author. None
//! fits without an MSRV bump or a duplicated nalgebra, so this module implements the few
//! hundred lines needed on nalgebra: a ChESS response, grid growth, `cornerSubPix`-style
//! refinement, normalised DLT, Zhang's closed form and Levenberg–Marquardt.

mod corners;
mod render;
mod zhang;

#[cfg(test)]
mod tests;

use std::path::Path;
use std::str::FromStr;

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::io_error;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

pub use corners::{find_corners, find_corners_in_views};
pub use render::{render_board, standard_poses};
pub use zhang::{CalibrateOptions, CalibrateOptionsBuilder, calibrate, calibrate_with};

/// The paper's scale, mm per px: "Experimental results show 1 pixel deviation between the
/// marked and real point of interest. The image resolution of 640 × 480 pixels indicates a
/// position error of about ±0.09 mm for this experimental setup" (Tsiakmakis et al. 2023,
/// §2), i.e. 1 px accuracy (±0.09 mm).
pub const PAPER_MM_PER_PX: f64 = 0.09;

/// A uniform image scale, mm per px, for a camera looking square-on at the strip's plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelScale {
    mm_per_px: f64,
}

impl PixelScale {
    /// A scale of `mm_per_px` millimetres per pixel.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `"mm_per_px"` unless it is finite and > 0.
    pub fn new(mm_per_px: f64) -> Result<Self> {
        InvalidParameter::check("mm_per_px", mm_per_px, "a finite value > 0", |v| v > 0.0)?;
        Ok(Self { mm_per_px })
    }

    /// The paper's scale, [`PAPER_MM_PER_PX`].
    pub fn paper() -> Self {
        Self {
            mm_per_px: PAPER_MM_PER_PX,
        }
    }

    /// The scale from a reference of known length `length_mm` whose ends are seen at pixels
    /// `p0_px` and `p1_px` (x, y) — e.g. the strip from clamp to tip in a rest frame.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `"length_mm"` unless it is finite and > 0,
    /// `"reference point (px)"` for a non-finite coordinate, and `"reference length (px)"`
    /// when the two points coincide.
    pub fn from_reference(length_mm: f64, p0_px: [f64; 2], p1_px: [f64; 2]) -> Result<Self> {
        InvalidParameter::check("length_mm", length_mm, "a finite value > 0", |v| v > 0.0)?;
        for &c in p0_px.iter().chain(p1_px.iter()) {
            InvalidParameter::check("reference point (px)", c, "finite coordinates", |_| true)?;
        }
        let d_px = (p1_px[0] - p0_px[0]).hypot(p1_px[1] - p0_px[1]);
        InvalidParameter::check(
            "reference length (px)",
            d_px,
            "two distinct reference points (> 1e-9 px apart)",
            |d| d > 1e-9,
        )?;
        Self::new(length_mm / d_px)
    }

    /// Millimetres per pixel.
    pub fn mm_per_px(&self) -> f64 {
        self.mm_per_px
    }

    /// A distance in pixels converted to millimetres.
    pub fn to_mm(&self, px_distance: f64) -> f64 {
        px_distance * self.mm_per_px
    }

    /// A distance in millimetres converted to pixels.
    pub fn to_px(&self, mm_distance: f64) -> f64 {
        mm_distance / self.mm_per_px
    }
}

impl Default for PixelScale {
    /// The paper's scale, [`PAPER_MM_PER_PX`].
    fn default() -> Self {
        Self::paper()
    }
}

/// A planar checkerboard target, described by its **inner** corners (OpenCV's convention: a
/// board of 10 × 7 squares has 9 × 6 inner corners, written `"9x6"`).
///
/// Object points are in millimetres on the board plane (z = 0): inner corner (column `c`,
/// row `r`) is at (`c · square_mm`, `r · square_mm`, 0), listed row-major (index
/// `r · inner_cols + c`). The outer square next to corner 0 (at x, y < 0) is black.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Checkerboard {
    inner_cols: usize,
    inner_rows: usize,
    square_mm: f64,
}

impl Checkerboard {
    /// A board of `inner_cols` × `inner_rows` inner corners and squares of side `square_mm`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `"inner_cols"` / `"inner_rows"` unless each is 2 to
    /// 1000, and `"square_mm"` unless it is finite and > 0.
    pub fn new(inner_cols: usize, inner_rows: usize, square_mm: f64) -> Result<Self> {
        let ok = |n: f64| (2.0..=1000.0).contains(&n);
        InvalidParameter::check(
            "inner_cols",
            inner_cols as f64,
            "2 to 1000 inner corners",
            ok,
        )?;
        InvalidParameter::check(
            "inner_rows",
            inner_rows as f64,
            "2 to 1000 inner corners",
            ok,
        )?;
        InvalidParameter::check("square_mm", square_mm, "a finite value > 0", |v| v > 0.0)?;
        Ok(Self {
            inner_cols,
            inner_rows,
            square_mm,
        })
    }

    /// A board from a spec `"COLSxROWS"` of inner corners (e.g. `"9x6"`) and the square side
    /// `square_mm`.
    ///
    /// # Errors
    /// As [`Checkerboard::new`], and [`Error::InvalidParameter`] naming
    /// `"board inner corners"` for a spec that is not two integers joined by `x`.
    pub fn parse(spec: &str, square_mm: f64) -> Result<Self> {
        let board: Self = spec.parse()?;
        Self::new(board.inner_cols, board.inner_rows, square_mm)
    }

    /// Inner corners per row (along the board's x axis).
    pub fn inner_cols(&self) -> usize {
        self.inner_cols
    }

    /// Inner corners per column (along the board's y axis).
    pub fn inner_rows(&self) -> usize {
        self.inner_rows
    }

    /// Side of one square (mm).
    pub fn square_mm(&self) -> f64 {
        self.square_mm
    }

    /// The same board with squares of side `square_mm`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `"square_mm"` unless it is finite and > 0.
    pub fn with_square_mm(self, square_mm: f64) -> Result<Self> {
        Self::new(self.inner_cols, self.inner_rows, square_mm)
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        self.inner_cols * self.inner_rows
    }

    /// The inner corners on the board plane (mm, z = 0), row-major.
    pub fn object_points(&self) -> Vec<[f64; 3]> {
        let mut pts = Vec::with_capacity(self.corner_count());
        for r in 0..self.inner_rows {
            for c in 0..self.inner_cols {
                pts.push([c as f64 * self.square_mm, r as f64 * self.square_mm, 0.0]);
            }
        }
        pts
    }
}

impl FromStr for Checkerboard {
    type Err = Error;

    /// Parses `"COLSxROWS"` (inner corners, also `X` or `×`), with 1 mm squares; set the
    /// square with [`Checkerboard::with_square_mm`] or use [`Checkerboard::parse`].
    fn from_str(s: &str) -> Result<Self> {
        let bad = |value: f64| {
            Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "board inner corners",
                value,
                expected: "COLSxROWS inner corners, e.g. 9x6, each 2 to 1000",
            })
        };
        let mut parts = s.trim().split(['x', 'X', '×']);
        let (Some(a), Some(b), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(bad(f64::NAN));
        };
        let parse = |t: &str| t.trim().parse::<usize>().map_err(|_| bad(f64::NAN));
        let (cols, rows) = (parse(a)?, parse(b)?);
        for n in [cols, rows] {
            if !(2..=1000).contains(&n) {
                return Err(bad(n as f64));
            }
        }
        Self::new(cols, rows, 1.0)
    }
}

/// The position of a board (or any rigid frame) relative to the camera: a point `X` in the
/// board frame (mm) is at `R(rotation) · X + translation_mm` in the camera frame (x right,
/// y down, z forward along the optical axis).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation as a Rodrigues vector: axis × angle (rad), as OpenCV's `rvec`.
    pub rotation: [f64; 3],
    /// Translation (mm), as OpenCV's `tvec`.
    pub translation_mm: [f64; 3],
}

impl Pose {
    /// The rotation matrix R.
    pub fn rotation_matrix(&self) -> Rotation3<f64> {
        Rotation3::new(Vector3::from(self.rotation))
    }

    /// A board-frame point (mm) in the camera frame (mm).
    pub fn to_camera(&self, point_mm: [f64; 3]) -> [f64; 3] {
        let p =
            self.rotation_matrix() * Vector3::from(point_mm) + Vector3::from(self.translation_mm);
        [p.x, p.y, p.z]
    }

    /// Where the camera ray through normalised image point (x, y) (z = 1) meets this pose's
    /// board plane (z = 0 in the board frame), in board mm; `None` when the ray is parallel to
    /// the plane or meets it behind the camera.
    pub fn intersect_plane(&self, normalised: [f64; 2]) -> Option<[f64; 2]> {
        let rt = self.rotation_matrix().transpose();
        let centre = -(rt * Vector3::from(self.translation_mm));
        let dir = rt * Vector3::new(normalised[0], normalised[1], 1.0);
        if dir.z.abs() < 1e-12 {
            return None;
        }
        let s = -centre.z / dir.z;
        if !(s > 0.0 && s.is_finite()) {
            return None;
        }
        let p = centre + dir * s;
        Some([p.x, p.y])
    }
}

/// A pinhole camera with Brown–Conrady distortion, exactly OpenCV's model with
/// `(k1, k2, p1, p2, k3)`: a camera-frame point (X, Y, Z) goes to normalised (x, y) =
/// (X/Z, Y/Z), is distorted by [`CameraModel::distort`], and lands at pixel
/// (fx · x_d + cx, fy · y_d + cy). Pixel centres are at integer coordinates (OpenCV's
/// convention): pixel (0, 0) covers [−0.5, 0.5)².
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point, x (px).
    pub cx: f64,
    /// Principal point, y (px).
    pub cy: f64,
    /// Radial distortion, r² term.
    pub k1: f64,
    /// Radial distortion, r⁴ term.
    pub k2: f64,
    /// Radial distortion, r⁶ term.
    pub k3: f64,
    /// Tangential distortion p1.
    pub p1: f64,
    /// Tangential distortion p2.
    pub p2: f64,
}

impl CameraModel {
    /// A distortion-free camera.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            fx,
            fy,
            cx,
            cy,
            k1: 0.0,
            k2: 0.0,
            k3: 0.0,
            p1: 0.0,
            p2: 0.0,
        }
    }

    /// The pixel (x, y) of a board point `point_mm` seen in `pose`; NaN when the point is not
    /// in front of the camera.
    pub fn project(&self, pose: &Pose, point_mm: [f64; 3]) -> [f64; 2] {
        let [x, y, z] = pose.to_camera(point_mm);
        if z.is_nan() || z <= 0.0 {
            return [f64::NAN; 2];
        }
        self.normalised_to_pixel([x / z, y / z])
    }

    /// An undistorted normalised point (x, y) mapped to its pixel (x, y).
    pub fn normalised_to_pixel(&self, normalised: [f64; 2]) -> [f64; 2] {
        let [xd, yd] = self.distort(normalised);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// Brown–Conrady distortion of a normalised point:
    /// x_d = x·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²), and
    /// y_d = y·(…) + p1 (r² + 2y²) + 2 p2 x y, with r² = x² + y².
    pub fn distort(&self, normalised: [f64; 2]) -> [f64; 2] {
        let [x, y] = normalised;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        [
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        ]
    }

    /// The inverse of [`CameraModel::distort`], by Newton's method from the distorted point
    /// (converges in a few steps for any lens whose distortion is monotonic over the image).
    pub fn undistort_normalised(&self, distorted: [f64; 2]) -> [f64; 2] {
        let [xd, yd] = distorted;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
            let fx = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x) - xd;
            let fy = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y - yd;
            let a = radial + 2.0 * x * x * dradial + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let b = 2.0 * x * y * dradial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let d = radial + 2.0 * y * y * dradial + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = a * d - b * b;
            if det.is_nan() || det.abs() <= 1e-12 {
                break;
            }
            let dx = (d * fx - b * fy) / det;
            let dy = (a * fy - b * fx) / det;
            x -= dx;
            y -= dy;
            if dx.abs() + dy.abs() < 1e-15 {
                break;
            }
        }
        [x, y]
    }

    /// The undistorted normalised coordinates (x, y) = (X/Z, Y/Z) of the ray seen at pixel
    /// `px` (x, y).
    pub fn undistort_pixel(&self, px: [f64; 2]) -> [f64; 2] {
        self.undistort_normalised([(px[0] - self.cx) / self.fx, (px[1] - self.cy) / self.fy])
    }

    fn is_valid(&self) -> bool {
        let all = [
            self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.k3, self.p1, self.p2,
        ];
        all.iter().all(|v| v.is_finite()) && self.fx > 0.0 && self.fy > 0.0
    }
}

/// The result of [`calibrate`]: the camera, the board and its pose in every view, and the
/// reprojection errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct Calibration {
    /// The estimated camera.
    pub camera: CameraModel,
    /// The board used.
    pub board: Checkerboard,
    /// The board's pose in each view, in the order given. View 0 defines the measurement
    /// plane of [`Calibration::plane_mm`].
    pub views: Vec<Pose>,
    /// Root-mean-square reprojection error over all corners, √(mean ‖projected − detected‖²)
    /// (px).
    pub rms_px: f64,
    /// The same per view (px).
    pub per_view_rms_px: Vec<f64>,
    /// Width of the calibration images (px).
    pub image_width: u32,
    /// Height of the calibration images (px).
    pub image_height: u32,
}

impl Calibration {
    /// Writes the calibration as pretty JSON to `path`.
    ///
    /// # Errors
    /// [`Error::Io`] naming `path` if it cannot be written.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::error::save_json_atomic(path.as_ref(), self)
    }

    /// Reads a calibration written by [`Calibration::save_json`].
    ///
    /// # Errors
    /// [`Error::Io`] naming `path` if it cannot be read; [`Error::Decode`] naming it if it is
    /// not a valid calibration (bad JSON, missing fields, invalid board or camera).
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
        let decode = |message: String| Error::Decode {
            path: path.to_path_buf(),
            message,
        };
        let cal: Self = serde_json::from_str(&text).map_err(|e| decode(e.to_string()))?;
        let b = cal.board;
        Checkerboard::new(b.inner_cols, b.inner_rows, b.square_mm)
            .map_err(|e| decode(format!("invalid board: {e}")))?;
        if !cal.camera.is_valid() {
            return Err(decode(
                "invalid camera: parameters must be finite, fx and fy > 0".into(),
            ));
        }
        if cal.views.is_empty() {
            return Err(decode(
                "no views: view 0 defines the measurement plane".into(),
            ));
        }
        cal.check_geometry().map_err(decode)?;
        Ok(cal)
    }

    /// Whether the calibration describes a camera that can measure in view 0's plane: every
    /// number of moderate size (|v| ≤ 1e9, so products cannot overflow), every view's board
    /// in front of the camera, view 0's plane not seen edge-on (its normal within 85° of the
    /// optical axis), and the image centre and corners landing on that plane at a finite,
    /// positive scale.
    fn check_geometry(&self) -> std::result::Result<(), String> {
        const MAX_MAGNITUDE: f64 = 1e9;
        let cam = &self.camera;
        let camera = [
            cam.fx, cam.fy, cam.cx, cam.cy, cam.k1, cam.k2, cam.k3, cam.p1, cam.p2,
        ];
        if let Some(v) = camera.iter().find(|v| v.abs() > MAX_MAGNITUDE) {
            return Err(format!(
                "invalid camera: parameter {} is beyond ±{MAX_MAGNITUDE:e}",
                ipmc_plant::Num(*v)
            ));
        }
        if self.image_width == 0 || self.image_height == 0 {
            return Err(format!(
                "invalid image size {}x{} px",
                self.image_width, self.image_height
            ));
        }
        for (i, pose) in self.views.iter().enumerate() {
            let values = pose.rotation.iter().chain(&pose.translation_mm);
            if let Some(v) = values
                .clone()
                .find(|v| !v.is_finite() || v.abs() > MAX_MAGNITUDE)
            {
                return Err(format!(
                    "view {i}: pose entry {} is not a finite number within ±{MAX_MAGNITUDE:e}",
                    ipmc_plant::Num(*v)
                ));
            }
            // The board's origin in the camera frame must lie in front of the camera.
            if pose.translation_mm[2] <= 0.0 {
                return Err(format!(
                    "view {i}: the board lies behind or beside the camera (its origin at z = {} mm; \
                     expected z > 0)",
                    ipmc_plant::Num(pose.translation_mm[2])
                ));
            }
        }
        let pose = self.views[0];
        let r = pose.rotation_matrix();
        // The plane's normal in the camera frame, against the optical axis.
        let normal_z = r.matrix()[(2, 2)];
        let min_cos = 5f64.to_radians().sin();
        if normal_z.is_nan() || normal_z.abs() < min_cos {
            return Err(format!(
                "view 0: the board plane is seen edge-on (its normal {:.1}° from the optical \
                 axis; at most 85° measures)",
                normal_z.abs().min(1.0).acos().to_degrees()
            ));
        }
        let t = nalgebra::Vector3::from(pose.translation_mm);
        let distance = (r.matrix().column(2).dot(&t)).abs();
        if distance.is_nan() || distance <= 1e-6 * t.norm().max(1.0) {
            return Err(
                "view 0: the camera lies in the board's plane (it cannot see the plane)".into(),
            );
        }
        let (w, h) = (
            f64::from(self.image_width) - 1.0,
            f64::from(self.image_height) - 1.0,
        );
        for px in [[cam.cx, cam.cy], [0.0, 0.0], [w, 0.0], [0.0, h], [w, h]] {
            let p = self.plane_mm(px);
            let scale = self.mm_per_px_at(px);
            if !(p.iter().all(|v| v.is_finite()) && scale.is_finite() && scale > 0.0) {
                return Err(format!(
                    "view 0: pixel ({:.1}, {:.1}) does not land on the board plane in front of \
                     the camera (the camera looks past or behind the plane)",
                    px[0], px[1]
                ));
            }
        }
        Ok(())
    }

    /// The point (mm, board frame x and y) on the board plane of view 0 seen at pixel `px`:
    /// the pixel is undistorted and its ray intersected with that plane. Lay the board in the
    /// strip's plane for the first calibration image, and this is the strip plane in mm. NaN
    /// when the ray misses the plane (parallel, or behind the camera).
    pub fn plane_mm(&self, px: [f64; 2]) -> [f64; 2] {
        let Some(pose) = self.views.first() else {
            return [f64::NAN; 2];
        };
        pose.intersect_plane(self.camera.undistort_pixel(px))
            .unwrap_or([f64::NAN; 2])
    }

    /// The local scale at pixel `px` on the plane of view 0 (mm per px): the mean of the
    /// plane distances spanned by one pixel step along x and along y. NaN where
    /// [`Calibration::plane_mm`] is.
    pub fn mm_per_px_at(&self, px: [f64; 2]) -> f64 {
        let dist = |a: [f64; 2], b: [f64; 2]| {
            let (p, q) = (self.plane_mm(a), self.plane_mm(b));
            (p[0] - q[0]).hypot(p[1] - q[1])
        };
        let [x, y] = px;
        0.5 * (dist([x - 0.5, y], [x + 0.5, y]) + dist([x, y - 0.5], [x, y + 0.5]))
    }

    /// The pixel where a point of view 0's plane (mm, board frame) is seen (the inverse of
    /// [`Calibration::plane_mm`]).
    pub fn plane_to_px(&self, point_mm: [f64; 2]) -> [f64; 2] {
        match self.views.first() {
            Some(pose) => self.camera.project(pose, [point_mm[0], point_mm[1], 0.0]),
            None => [f64::NAN; 2],
        }
    }
}
