//! Checkerboard inner-corner detection: ChESS response → non-maximum suppression → grid growth
//! from a seed by neighbour prediction → ordering → `cornerSubPix`-style refinement.

use std::cmp::Ordering;
use std::collections::{HashMap, VecDeque};

use image::GrayImage;

use super::Checkerboard;
use crate::{Error, Result};

/// Radius of the ChESS sampling ring (px); squares need to be ≳ 12 px for it to sit inside the
/// four quadrants around a corner.
const RING_RADIUS: i32 = 5;

/// The 16-sample ChESS ring (Bennett & Lasenby 2014): sample n + 8 is opposite sample n and
/// n + 4 is at 90°.
const RING: [(i32, i32); 16] = [
    (5, 0),
    (5, 2),
    (4, 4),
    (2, 5),
    (0, 5),
    (-2, 5),
    (-4, 4),
    (-5, 2),
    (-5, 0),
    (-5, -2),
    (-4, -4),
    (-2, -5),
    (0, -5),
    (2, -5),
    (4, -4),
    (5, -2),
];

/// Smallest image side accepted (px).
const MIN_SIDE: u32 = 4 * RING_RADIUS as u32 + 4;

/// At most this many response peaks go into grid growth (keeps it linear in pixels).
const MAX_CANDIDATES: usize = 2000;

/// A float image, row-major.
pub(super) struct Plane {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) v: Vec<f32>,
}

impl Plane {
    fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }
}

fn gaussian_blur(src: &GrayImage, sigma: f32) -> Plane {
    let (w, h) = (src.width() as usize, src.height() as usize);
    let radius = (3.0 * sigma).ceil() as i64;
    let mut kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let raw = src.as_raw();
    let clamp = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (k, &kv) in kernel.iter().enumerate() {
                let xx = clamp(x as i64 + k as i64 - radius, w);
                acc += kv * f32::from(raw[y * w + xx]);
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (k, &kv) in kernel.iter().enumerate() {
                let yy = clamp(y as i64 + k as i64 - radius, h);
                acc += kv * tmp[yy * w + x];
            }
            out[y * w + x] = acc;
        }
    }
    Plane { w, h, v: out }
}

/// ChESS response: positive and peaked at X-junctions, ≤ 0 on edges, blobs and flat areas.
fn chess_response(img: &Plane) -> Plane {
    let (w, h) = (img.w, img.h);
    let mut out = vec![0.0f32; w * h];
    let r = RING_RADIUS as usize;
    let offs: Vec<isize> = RING
        .iter()
        .map(|&(dx, dy)| dy as isize * w as isize + dx as isize)
        .collect();
    for y in r..h - r {
        for x in r..w - r {
            let c = y * w + x;
            let mut s = [0.0f32; 16];
            for (sv, &o) in s.iter_mut().zip(&offs) {
                *sv = img.v[(c as isize + o) as usize];
            }
            let mut sum_resp = 0.0;
            for n in 0..4 {
                sum_resp += ((s[n] + s[n + 8]) - (s[n + 4] + s[n + 12])).abs();
            }
            let mut diff_resp = 0.0;
            for n in 0..8 {
                diff_resp += (s[n] - s[n + 8]).abs();
            }
            let ring_mean = s.iter().sum::<f32>() / 16.0;
            let local_mean =
                (img.v[c] + img.v[c - 1] + img.v[c + 1] + img.v[c - w] + img.v[c + w]) / 5.0;
            out[c] = sum_resp - diff_resp - 16.0 * (ring_mean - local_mean).abs();
        }
    }
    Plane { w, h, v: out }
}

/// Response peaks (sub-pixel by a parabola through the 3 × 3 neighbourhood), strongest first.
fn peaks(resp: &Plane) -> Vec<([f64; 2], f32)> {
    let (w, h) = (resp.w, resp.h);
    let max = resp.v.iter().copied().fold(0.0f32, f32::max);
    // A real corner of contrast C scores ≈ 8 C: demand ≥ 15 grey levels of contrast and a
    // fair share of the strongest corner, so noise on a blank page never qualifies.
    let threshold = (0.12 * max).max(8.0 * 15.0);
    let nms = 3usize;
    let border = RING_RADIUS as usize + nms;
    let mut out = Vec::new();
    if w <= 2 * border || h <= 2 * border {
        return out;
    }
    for y in border..h - border {
        for x in border..w - border {
            let v = resp.at(x, y);
            if v < threshold {
                continue;
            }
            let mut is_max = true;
            'win: for yy in y - nms..=y + nms {
                for xx in x - nms..=x + nms {
                    let q = resp.at(xx, yy);
                    // Ties go to the first pixel in scan order, so a plateau gives one peak.
                    if q.total_cmp(&v).then((y, x).cmp(&(yy, xx))) == Ordering::Greater {
                        is_max = false;
                        break 'win;
                    }
                }
            }
            if !is_max {
                continue;
            }
            let vertex = |a: f32, b: f32, c: f32| {
                let den = a - 2.0 * b + c;
                if den < 0.0 {
                    f64::from((0.5 * (a - c) / den).clamp(-0.5, 0.5))
                } else {
                    0.0
                }
            };
            let dx = vertex(resp.at(x - 1, y), v, resp.at(x + 1, y));
            let dy = vertex(resp.at(x, y - 1), v, resp.at(x, y + 1));
            out.push(([x as f64 + dx, y as f64 + dy], v));
        }
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out.truncate(MAX_CANDIDATES);
    out
}

/// A coarse spatial hash of the candidates, so neighbour queries do not scan them all.
struct Buckets {
    cell: f64,
    map: HashMap<(i64, i64), Vec<usize>>,
}

impl Buckets {
    fn new(pts: &[[f64; 2]], cell: f64) -> Self {
        let mut map: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in pts.iter().enumerate() {
            map.entry(Self::key(p, cell)).or_default().push(i);
        }
        Self { cell, map }
    }

    fn key(p: &[f64; 2], cell: f64) -> (i64, i64) {
        ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64)
    }

    /// Indices of points within `radius` of `q`.
    fn within(&self, pts: &[[f64; 2]], q: [f64; 2], radius: f64) -> Vec<usize> {
        let (kx0, ky0) = Self::key(&[q[0] - radius, q[1] - radius], self.cell);
        let (kx1, ky1) = Self::key(&[q[0] + radius, q[1] + radius], self.cell);
        let mut out = Vec::new();
        for ky in ky0..=ky1 {
            for kx in kx0..=kx1 {
                if let Some(v) = self.map.get(&(kx, ky)) {
                    out.extend(v.iter().copied().filter(|&i| dist(pts[i], q) <= radius));
                }
            }
        }
        out
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}

/// The lattice grown from one seed: grid index → candidate index.
type Lattice = HashMap<(i32, i32), usize>;

/// The two lattice steps at the seed: its nearest neighbour, and the nearest one clearly not
/// along the same line.
fn seed_axes(pts: &[[f64; 2]], seed: usize) -> Option<([f64; 2], [f64; 2])> {
    let p = pts[seed];
    let mut near: Vec<(f64, usize)> = pts
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != seed)
        .map(|(i, &q)| (dist(p, q), i))
        .filter(|&(d, _)| d > 2.0)
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    near.truncate(8);
    let &(du, iu) = near.first()?;
    let u = sub(pts[iu], p);
    let &(_, iv) = near.iter().skip(1).find(|&&(d, i)| {
        let v = sub(pts[i], p);
        let cos = (u[0] * v[0] + u[1] * v[1]) / (du * d);
        cos.abs() < 0.8 && d < 2.5 * du
    })?;
    Some((u, sub(pts[iv], p)))
}

/// Breadth-first growth of the lattice from `seed`: each neighbour is predicted by continuing
/// the step from the node behind (which follows perspective), or by a parallel step of a
/// neighbouring row, and accepted when a candidate lies within 35 % of the step.
fn grow(pts: &[[f64; 2]], buckets: &Buckets, seed: usize, limit: usize) -> Option<Lattice> {
    let (u, v) = seed_axes(pts, seed)?;
    let mut grid: Lattice = HashMap::new();
    let mut used = vec![false; pts.len()];
    grid.insert((0, 0), seed);
    used[seed] = true;
    let mut queue = VecDeque::from([(0i32, 0i32)]);
    let dirs = [(1, 0), (-1, 0), (0, 1), (0, -1)];
    while let Some((i, j)) = queue.pop_front() {
        let p = pts[grid[&(i, j)]];
        for (di, dj) in dirs {
            let next = (i + di, j + dj);
            if grid.contains_key(&next) {
                continue;
            }
            let behind = grid.get(&(i - di, j - dj)).map(|&k| sub(p, pts[k]));
            let (pi, pj) = (dj, di); // perpendicular direction
            let parallel = [1, -1].iter().find_map(|&s| {
                let a = grid.get(&(i + s * pi, j + s * pj))?;
                let b = grid.get(&(i + s * pi + di, j + s * pj + dj))?;
                Some(sub(pts[*b], pts[*a]))
            });
            let default = if di != 0 {
                [u[0] * di as f64, u[1] * di as f64]
            } else {
                [v[0] * dj as f64, v[1] * dj as f64]
            };
            let step = behind.or(parallel).unwrap_or(default);
            let predicted = add(p, step);
            let radius = 0.35 * norm(step);
            let best = buckets
                .within(pts, predicted, radius)
                .into_iter()
                .filter(|&k| !used[k])
                .min_by(|&a, &b| dist(pts[a], predicted).total_cmp(&dist(pts[b], predicted)));
            if let Some(k) = best {
                used[k] = true;
                grid.insert(next, k);
                queue.push_back(next);
                if grid.len() > limit {
                    return Some(grid);
                }
            }
        }
    }
    Some(grid)
}

/// Extent of a lattice: (min i, min j, columns along i, rows along j).
fn extent(grid: &Lattice) -> (i32, i32, usize, usize) {
    let (mut i0, mut i1, mut j0, mut j1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for &(i, j) in grid.keys() {
        i0 = i0.min(i);
        i1 = i1.max(i);
        j0 = j0.min(j);
        j1 = j1.max(j);
    }
    (i0, j0, (i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize)
}

/// Orders a complete lattice row-major along the board. Of the eight ways to map lattice
/// axes onto board axes, keep those with the board's handedness (board x → y turns clockwise
/// in the image, as for a board seen from the front) and the board's dimensions, then pick the
/// one whose board x axis points most nearly along the image's +x.
fn order(pts: &[[f64; 2]], grid: &Lattice, board: &Checkerboard) -> Option<Vec<[f64; 2]>> {
    let (i0, j0, na, nb) = extent(grid);
    let (cols, rows) = (board.inner_cols(), board.inner_rows());
    let at = |a: usize, b: usize| -> Option<[f64; 2]> {
        grid.get(&(i0 + a as i32, j0 + b as i32)).map(|&k| pts[k])
    };
    let mut best: Option<(f64, Vec<[f64; 2]>)> = None;
    for transpose in [false, true] {
        let (dim_c, dim_r) = if transpose { (nb, na) } else { (na, nb) };
        if dim_c != cols || dim_r != rows {
            continue;
        }
        for flip_c in [false, true] {
            for flip_r in [false, true] {
                let lattice_of = |c: usize, r: usize| {
                    let c = if flip_c { cols - 1 - c } else { c };
                    let r = if flip_r { rows - 1 - r } else { r };
                    if transpose { (r, c) } else { (c, r) }
                };
                let mut ordered = Vec::with_capacity(cols * rows);
                for r in 0..rows {
                    for c in 0..cols {
                        let (a, b) = lattice_of(c, r);
                        ordered.push(at(a, b)?);
                    }
                }
                let dc = sub(ordered[cols - 1], ordered[0]);
                let dr = sub(ordered[(rows - 1) * cols], ordered[0]);
                if dc[0] * dr[1] - dc[1] * dr[0] <= 0.0 {
                    continue;
                }
                let score = dc[0] / norm(dc);
                if best.as_ref().is_none_or(|(s, _)| score > *s) {
                    best = Some((score, ordered));
                }
            }
        }
    }
    best.map(|(_, o)| o)
}

/// Gradient-orthogonality refinement (OpenCV's `cornerSubPix`): at the corner q, every
/// gradient g_p in the window is orthogonal to p − q, so q solves Σ w g gᵀ q = Σ w g gᵀ p.
fn refine(gx: &Plane, gy: &Plane, start: [f64; 2], half: i32) -> Option<[f64; 2]> {
    let mut q = start;
    let sigma2 = (0.6 * f64::from(half)).powi(2);
    for _ in 0..30 {
        let (xc, yc) = (q[0].round() as i64, q[1].round() as i64);
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (xc + i64::from(dx), yc + i64::from(dy));
                if x < 1 || y < 1 || x >= gx.w as i64 - 1 || y >= gx.h as i64 - 1 {
                    continue;
                }
                let (px, py) = (x as f64, y as f64);
                let wgt = (-((px - q[0]).powi(2) + (py - q[1]).powi(2)) / (2.0 * sigma2)).exp();
                let (u, v) = (
                    f64::from(gx.at(x as usize, y as usize)),
                    f64::from(gy.at(x as usize, y as usize)),
                );
                let (uu, uv, vv) = (wgt * u * u, wgt * u * v, wgt * v * v);
                a += uu;
                b += uv;
                c += vv;
                bx += uu * px + uv * py;
                by += uv * px + vv * py;
            }
        }
        let det = a * c - b * b;
        if !det.is_finite() || det <= 1e-9 * (a + c) * (a + c) {
            return None;
        }
        let next = [(c * bx - b * by) / det, (a * by - b * bx) / det];
        if dist(next, start) > f64::from(half) {
            return None;
        }
        let moved = dist(next, q);
        q = next;
        if moved < 1e-4 {
            break;
        }
    }
    Some(q)
}

fn gradients(img: &Plane) -> (Plane, Plane) {
    let (w, h) = (img.w, img.h);
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let c = y * w + x;
            gx[c] = 0.5 * (img.v[c + 1] - img.v[c - 1]);
            gy[c] = 0.5 * (img.v[c + w] - img.v[c - w]);
        }
    }
    (Plane { w, h, v: gx }, Plane { w, h, v: gy })
}

/// Detects the inner corners of `board` in `image`, with sub-pixel accuracy, in the board's
/// row-major order (matching [`Checkerboard::object_points`]).
///
/// Pixel centres are at integer coordinates (OpenCV's convention). Corners are found as peaks
/// of the ChESS response of the lightly blurred image, grown into a lattice from a seed by
/// neighbour prediction, and refined by the gradient-orthogonality method of OpenCV's
/// `cornerSubPix` in a window of about a third of the local square size.
///
/// **Order:** the board's x axis (corner 0 → corner `inner_cols − 1`) is taken as the lattice
/// direction pointing most nearly along the image's +x, with the handedness of a board seen
/// from the front; so for boards rotated in the image by less than ±90° (±45° for square
/// boards), corner 0 is the one at the board's top-left as seen, and the order matches the
/// object points consistently across views.
///
/// Squares should be at least ~12 px across and the whole board (with its white margin) in
/// the frame.
///
/// # Errors
/// [`Error::ImageTooSmall`] for an image under 24 px a side; [`Error::Calibration`] saying
/// how many of the corners were found when the full board is not.
pub fn find_corners(image: &GrayImage, board: &Checkerboard) -> Result<Vec<[f64; 2]>> {
    let (w, h) = image.dimensions();
    if w < MIN_SIDE || h < MIN_SIDE {
        return Err(Error::ImageTooSmall {
            what: "checkerboard corner detection",
            width: w,
            height: h,
        });
    }
    let total = board.corner_count();
    let blurred = gaussian_blur(image, 1.0);
    let candidates = peaks(&chess_response(&blurred));
    let pts: Vec<[f64; 2]> = candidates.iter().map(|c| c.0).collect();
    let not_found = |found: usize| Error::Calibration {
        reason: format!(
            "found {found} of {total} corners of the {}x{} board",
            board.inner_cols(),
            board.inner_rows()
        ),
    };
    if pts.len() < total {
        return Err(not_found(pts.len()));
    }
    let cell = 16.0;
    let buckets = Buckets::new(&pts, cell);
    let mut best_found = 0;
    // Seeds: the strongest peaks first; a spurious seed grows a small lattice and is skipped.
    for seed in 0..pts.len().min(12) {
        let Some(grid) = grow(&pts, &buckets, seed, total) else {
            continue;
        };
        best_found = best_found.max(grid.len().min(total));
        if grid.len() != total {
            continue;
        }
        let Some(ordered) = order(&pts, &grid, board) else {
            continue;
        };
        let (gx, gy) = gradients(&blurred);
        let cols = board.inner_cols();
        let mut refined = Vec::with_capacity(total);
        for (k, &p) in ordered.iter().enumerate() {
            let (c, r) = (k % cols, k / cols);
            // Window: a third of the shortest step to a lattice neighbour, so it never
            // reaches the next corner's edges.
            let mut step = f64::INFINITY;
            for (dc, dr) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                if cc >= 0 && rr >= 0 && (cc as usize) < cols && (rr as usize) < board.inner_rows()
                {
                    step = step.min(dist(p, ordered[rr as usize * cols + cc as usize]));
                }
            }
            let half = (step / 3.0).clamp(2.0, 15.0).round() as i32;
            let q = refine(&gx, &gy, p, half).ok_or_else(|| Error::Calibration {
                reason: format!(
                    "corner (column {c}, row {r}) near ({:.1}, {:.1}) px could not be refined",
                    p[0], p[1]
                ),
            })?;
            refined.push(q);
        }
        return Ok(refined);
    }
    Err(not_found(best_found))
}

/// [`find_corners`] on each image, with errors naming the view (`"view 3: found 41 of 54
/// corners …"`).
///
/// # Errors
/// As [`find_corners`], with the reason prefixed by the view index.
pub fn find_corners_in_views(
    images: &[GrayImage],
    board: &Checkerboard,
) -> Result<Vec<Vec<[f64; 2]>>> {
    images
        .iter()
        .enumerate()
        .map(|(i, img)| {
            find_corners(img, board).map_err(|e| match e {
                Error::Calibration { reason } => Error::Calibration {
                    reason: format!("view {i}: {reason}"),
                },
                other => other,
            })
        })
        .collect()
}
