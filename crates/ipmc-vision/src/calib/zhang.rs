//! Zhang's planar calibration (Zhang 2000, "A flexible new technique for camera calibration"):
//! normalised-DLT homographies, closed-form intrinsics from B = K⁻ᵀK⁻¹, extrinsics per view,
//! then Levenberg–Marquardt on all parameters minimising the reprojection error.

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SVD, Vector3};

use super::{Calibration, CameraModel, Checkerboard, Pose};
use crate::{Error, Result};

/// Settings of [`calibrate_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrateOptions {
    /// Estimate the r⁶ radial term k3 too (default `false`: k3 fixed at 0, OpenCV's advice
    /// for ordinary lenses; k3 is poorly determined by a few board views).
    pub(crate) estimate_k3: bool,
    /// Levenberg–Marquardt iteration limit (default 200).
    pub(crate) max_iterations: usize,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            estimate_k3: false,
            max_iterations: 200,
        }
    }
}

impl CalibrateOptions {
    /// A builder from the defaults ([`CalibrateOptions::default`]).
    pub fn builder() -> CalibrateOptionsBuilder {
        CalibrateOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// Estimate the r⁶ radial term k3 too (default `false`: k3 fixed at 0, OpenCV's advice
    /// for ordinary lenses; k3 is poorly determined by a few board views).
    pub fn estimate_k3(&self) -> bool {
        self.estimate_k3
    }

    /// Levenberg–Marquardt iteration limit (default 200).
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }
}

/// Builds a [`CalibrateOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`CalibrateOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct CalibrateOptionsBuilder {
    inner: CalibrateOptions,
}

impl CalibrateOptionsBuilder {
    /// Sets [`CalibrateOptions::estimate_k3`].
    pub fn estimate_k3(mut self, value: bool) -> Self {
        self.inner.estimate_k3 = value;
        self
    }

    /// Sets [`CalibrateOptions::max_iterations`].
    pub fn max_iterations(mut self, value: usize) -> Self {
        self.inner.max_iterations = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<CalibrateOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl CalibrateOptions {
    /// Checks every setting (any value is valid: 0 iterations keeps the closed-form estimate).
    pub(crate) fn check(&self) -> Result<()> {
        Ok(())
    }
}

/// Calibrates a camera from the detected corners of ≥ 3 views of `board` (each in the order
/// of [`Checkerboard::object_points`], e.g. from [`super::find_corners`]) in images of
/// `width` × `height` px, with the default [`CalibrateOptions`] (k1, k2, p1, p2 estimated,
/// k3 = 0).
///
/// # Errors
/// As [`calibrate_with`].
pub fn calibrate(
    views: &[Vec<[f64; 2]>],
    board: &Checkerboard,
    width: u32,
    height: u32,
) -> Result<Calibration> {
    calibrate_with(views, board, width, height, &CalibrateOptions::default())
}

/// [`calibrate`] with explicit options.
///
/// # Errors
/// [`Error::ImageTooSmall`] for a zero image size; [`Error::Calibration`] for fewer than 3
/// views, a view whose corner count differs from the board's or holds non-finite
/// coordinates (naming the view), degenerate views (no homography), or a refinement that
/// does not give a valid camera.
pub fn calibrate_with(
    views: &[Vec<[f64; 2]>],
    board: &Checkerboard,
    width: u32,
    height: u32,
    options: &CalibrateOptions,
) -> Result<Calibration> {
    if width == 0 || height == 0 {
        return Err(Error::ImageTooSmall {
            what: "camera calibration",
            width,
            height,
        });
    }
    let fail = |reason: String| Error::Calibration { reason };
    if views.len() < 3 {
        return Err(fail(format!(
            "need at least 3 views of the board, got {}",
            views.len()
        )));
    }
    let n = board.corner_count();
    for (i, v) in views.iter().enumerate() {
        if v.len() != n {
            return Err(fail(format!(
                "view {i}: {} corners, the {}x{} board has {n}",
                v.len(),
                board.inner_cols(),
                board.inner_rows()
            )));
        }
        if v.iter().flatten().any(|c| !c.is_finite()) {
            return Err(fail(format!("view {i}: non-finite corner coordinates")));
        }
    }
    let obj = board.object_points();
    let obj2: Vec<[f64; 2]> = obj.iter().map(|p| [p[0], p[1]]).collect();
    let homs = views
        .iter()
        .enumerate()
        .map(|(i, v)| {
            homography(&obj2, v)
                .ok_or_else(|| fail(format!("view {i}: degenerate corners (no homography)")))
        })
        .collect::<Result<Vec<_>>>()?;

    let (w, h) = (f64::from(width), f64::from(height));
    let reasonable = |k: &Matrix3<f64>| {
        let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
        let ok = |f: f64| f.is_finite() && f > 0.05 * w.max(h) && f < 100.0 * w.max(h);
        ok(fx) && ok(fy) && k[(0, 2)].is_finite() && k[(1, 2)].is_finite()
    };
    // A near-degenerate set of views (all nearly parallel) can make the closed form fail:
    // start instead from a generic guess and let the refinement find the focal length.
    let k = zhang_intrinsics(&homs)
        .filter(reasonable)
        .unwrap_or_else(|| {
            Matrix3::new(
                w.max(h),
                0.0,
                w / 2.0,
                0.0,
                w.max(h),
                h / 2.0,
                0.0,
                0.0,
                1.0,
            )
        });
    let mut camera = CameraModel::pinhole(k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]);
    let mut poses = homs
        .iter()
        .enumerate()
        .map(|(i, hm)| extrinsics(&k, hm).ok_or_else(|| fail(format!("view {i}: degenerate pose"))))
        .collect::<Result<Vec<_>>>()?;

    refine(&mut camera, &mut poses, &obj, views, options);

    if !camera.is_valid()
        || poses.iter().any(|p| {
            p.rotation
                .iter()
                .chain(&p.translation_mm)
                .any(|v| !v.is_finite())
        })
    {
        return Err(fail(
            "refinement diverged (are the views varied enough?)".into(),
        ));
    }
    let per_view: Vec<f64> = views
        .iter()
        .zip(&poses)
        .map(|(v, pose)| {
            let ss: f64 = v
                .iter()
                .zip(&obj)
                .map(|(m, o)| {
                    let p = camera.project(pose, *o);
                    (p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2)
                })
                .sum();
            ss / n as f64
        })
        .collect();
    let rms_px = (per_view.iter().sum::<f64>() / per_view.len() as f64).sqrt();
    if !rms_px.is_finite() {
        return Err(fail("board behind the camera after refinement".into()));
    }
    Ok(Calibration {
        camera,
        board: *board,
        views: poses,
        rms_px,
        per_view_rms_px: per_view.iter().map(|ms| ms.sqrt()).collect(),
        image_width: width,
        image_height: height,
    })
}

/// Hartley normalisation: centroid to the origin, mean distance √2.
fn normaliser(pts: &[[f64; 2]]) -> Matrix3<f64> {
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0] / n, b + p[1] / n));
    let md = pts
        .iter()
        .map(|p| (p[0] - mx).hypot(p[1] - my))
        .sum::<f64>()
        / n;
    let s = if md > 0.0 {
        std::f64::consts::SQRT_2 / md
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
}

/// The homography taking board (x, y, 1) to image (u, v, 1), by normalised DLT.
pub(super) fn homography(obj: &[[f64; 2]], img: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    if obj.len() < 4 || obj.len() != img.len() {
        return None;
    }
    let (to, ti) = (normaliser(obj), normaliser(img));
    let mut a = DMatrix::<f64>::zeros(2 * obj.len(), 9);
    for (k, (o, m)) in obj.iter().zip(img).enumerate() {
        let p = to * Vector3::new(o[0], o[1], 1.0);
        let q = ti * Vector3::new(m[0], m[1], 1.0);
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r0 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r1 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for c in 0..9 {
            a[(2 * k, c)] = r0[c];
            a[(2 * k + 1, c)] = r1[c];
        }
    }
    let hv = null_vector(a)?;
    let hn = Matrix3::from_row_slice(hv.as_slice());
    let hm = ti.try_inverse()? * hn * to;
    let s = hm[(2, 2)];
    if s.is_nan() || s.abs() <= 1e-300 || hm.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(hm / s)
}

/// The right singular vector of the smallest singular value (unit norm).
fn null_vector(a: DMatrix<f64>) -> Option<DVector<f64>> {
    let svd = SVD::new(a, false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(vt.row(imin).transpose())
}

/// Zhang's closed form, with the skew constrained to zero (the model has none).
fn zhang_intrinsics(homs: &[Matrix3<f64>]) -> Option<Matrix3<f64>> {
    let vij = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut v = DMatrix::<f64>::zeros(2 * homs.len() + 1, 6);
    for (k, h) in homs.iter().enumerate() {
        // Scale each homography so that rows weigh alike.
        let h = h / h.column(0).norm().max(h.column(1).norm());
        let (v12, v11, v22) = (vij(&h, 0, 1), vij(&h, 0, 0), vij(&h, 1, 1));
        for c in 0..6 {
            v[(2 * k, c)] = v12[c];
            v[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    // Zero skew: B12 = 0, weighted strongly.
    v[(2 * homs.len(), 1)] = 1e3;
    let b = null_vector(v)?;
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha = (lambda / b11).sqrt();
    let beta = (lambda * b11 / den).sqrt();
    let gamma = -b12 * alpha * alpha * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha * alpha / lambda;
    let k = Matrix3::new(alpha, 0.0, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
    k.iter().all(|x| x.is_finite()).then_some(k)
}

/// The pose from K and a homography: [r1 r2 t] = λ K⁻¹ H, made a proper rotation.
fn extrinsics(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<Pose> {
    let m = k.try_inverse()? * h;
    let mut lambda = 1.0 / m.column(0).norm();
    if m[(2, 2)] * lambda < 0.0 {
        lambda = -lambda; // the board is in front of the camera: t_z > 0
    }
    let r1 = m.column(0) * lambda;
    let r2 = m.column(1) * lambda;
    let t = m.column(2) * lambda;
    let r3 = r1.cross(&r2);
    let q = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = q.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        r = -r;
    }
    let rot = Rotation3::from_matrix(&r);
    let rv = rot.scaled_axis();
    let pose = Pose {
        rotation: [rv.x, rv.y, rv.z],
        translation_mm: [t.x, t.y, t.z],
    };
    pose.rotation
        .iter()
        .chain(&pose.translation_mm)
        .all(|v| v.is_finite())
        .then_some(pose)
}

/// Intrinsic parameter vector: fx, fy, cx, cy, k1, k2, p1, p2, k3.
fn camera_from(x: &[f64]) -> CameraModel {
    CameraModel {
        fx: x[0],
        fy: x[1],
        cx: x[2],
        cy: x[3],
        k1: x[4],
        k2: x[5],
        p1: x[6],
        p2: x[7],
        k3: x[8],
    }
}

fn pose_from(x: &[f64]) -> Pose {
    Pose {
        rotation: [x[0], x[1], x[2]],
        translation_mm: [x[3], x[4], x[5]],
    }
}

/// Levenberg–Marquardt (Marquardt's diagonal scaling) over intrinsics, distortion and all
/// poses. The normal equations are assembled point by point from each point's 2 × 15 Jacobian
/// (central differences), so the cost is linear in the number of points.
fn refine(
    camera: &mut CameraModel,
    poses: &mut [Pose],
    obj: &[[f64; 3]],
    views: &[Vec<[f64; 2]>],
    options: &CalibrateOptions,
) {
    const NI: usize = 9; // intrinsic slots (k3 last, frozen unless estimated)
    let n_intr = if options.estimate_k3 { 9 } else { 8 };
    let np = NI + 6 * poses.len();
    let mut x = vec![0.0; np];
    x[..NI].copy_from_slice(&[
        camera.fx, camera.fy, camera.cx, camera.cy, camera.k1, camera.k2, camera.p1, camera.p2,
        camera.k3,
    ]);
    for (v, p) in poses.iter().enumerate() {
        x[NI + 6 * v..NI + 6 * v + 3].copy_from_slice(&p.rotation);
        x[NI + 6 * v + 3..NI + 6 * v + 6].copy_from_slice(&p.translation_mm);
    }
    let cost = |x: &[f64]| -> f64 {
        let cam = camera_from(&x[..NI]);
        let mut s = 0.0;
        for (v, view) in views.iter().enumerate() {
            let pose = pose_from(&x[NI + 6 * v..NI + 6 * v + 6]);
            for (m, o) in view.iter().zip(obj) {
                let p = cam.project(&pose, *o);
                s += (p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2);
            }
        }
        if s.is_finite() { s } else { f64::INFINITY }
    };
    // Active parameters: intrinsics (without k3 unless asked) then the poses.
    let active: Vec<usize> = (0..n_intr).chain(NI..np).collect();
    let na = active.len();
    let mut current = cost(&x);
    let mut lambda = 1e-3;
    for _ in 0..options.max_iterations {
        let mut jtj = DMatrix::<f64>::zeros(na, na);
        let mut jtr = DVector::<f64>::zeros(na);
        for (v, view) in views.iter().enumerate() {
            // Local parameters of this view: the active intrinsics, then its pose.
            let mut local: Vec<(usize, usize)> = (0..n_intr).map(|i| (i, i)).collect();
            local.extend((0..6).map(|k| (NI + 6 * v + k, n_intr + 6 * v + k)));
            for (m, o) in view.iter().zip(obj) {
                let eval = |xx: &[f64]| {
                    camera_from(&xx[..NI]).project(&pose_from(&xx[NI + 6 * v..NI + 6 * v + 6]), *o)
                };
                let p0 = eval(&x);
                let r = [p0[0] - m[0], p0[1] - m[1]];
                let mut jac = [[0.0; 2]; 15];
                let mut xx = x.clone();
                for (slot, &(gi, _)) in local.iter().enumerate() {
                    let h = 1e-6 * x[gi].abs().max(1e-2);
                    xx[gi] = x[gi] + h;
                    let pp = eval(&xx);
                    xx[gi] = x[gi] - h;
                    let pm = eval(&xx);
                    xx[gi] = x[gi];
                    jac[slot] = [(pp[0] - pm[0]) / (2.0 * h), (pp[1] - pm[1]) / (2.0 * h)];
                }
                for (s1, &(_, a1)) in local.iter().enumerate() {
                    jtr[a1] += jac[s1][0] * r[0] + jac[s1][1] * r[1];
                    for (s2, &(_, a2)) in local.iter().enumerate().skip(s1) {
                        let val = jac[s1][0] * jac[s2][0] + jac[s1][1] * jac[s2][1];
                        jtj[(a1, a2)] += val;
                        if a1 != a2 {
                            jtj[(a2, a1)] += val;
                        }
                    }
                }
            }
        }
        if jtr.iter().any(|v| !v.is_finite()) || jtj.iter().any(|v| !v.is_finite()) {
            break;
        }
        let mut improved = false;
        while lambda < 1e12 {
            let mut a = jtj.clone();
            for i in 0..na {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-&jtr));
            let mut trial = x.clone();
            for (k, &gi) in active.iter().enumerate() {
                trial[gi] += delta[k];
            }
            let c = cost(&trial);
            if c < current {
                let gain = (current - c) / current.max(1e-300);
                x = trial;
                current = c;
                lambda = (lambda / 3.0).max(1e-12);
                improved = gain > 1e-13;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    *camera = camera_from(&x[..NI]);
    for (v, p) in poses.iter_mut().enumerate() {
        *p = pose_from(&x[NI + 6 * v..NI + 6 * v + 6]);
    }
}
