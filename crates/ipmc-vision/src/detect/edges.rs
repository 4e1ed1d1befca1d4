//! Feature edges: the gradient search of the first version, and an edge region's axis.

use image::GrayImage;

use crate::moments::Moments;
use crate::pixels::Window;

#[inline]
fn at(raw: &[u8], stride: usize, x: usize, y: usize) -> i32 {
    i32::from(raw[y * stride + x])
}

/// L1 gradient at an interior pixel.
#[inline]
fn grad_l1(raw: &[u8], stride: usize, x: usize, y: usize) -> i32 {
    (at(raw, stride, x + 1, y) - at(raw, stride, x - 1, y)).abs()
        + (at(raw, stride, x, y + 1) - at(raw, stride, x, y - 1)).abs()
}

/// The feature edge pixel farthest along `outward` in `window`, as (column, row).
///
/// Feature edges: interior pixels whose L1 gradient exceeds `threshold` (grey levels) and that
/// have at least two such pixels among their 8 neighbours. `outward` need not be normalised.
/// Does not allocate; cost ≈ one gradient per pixel of the window.
pub fn find_extreme_edge(
    img: &GrayImage,
    window: Window,
    threshold: i32,
    outward: [f64; 2],
) -> Option<(u32, u32)> {
    // One candidate with an unbounded merge radius: the most outward edge of all.
    let mut one = [(0, 0)];
    (find_extreme_edges(img, window, threshold, outward, f64::INFINITY, &mut one) == 1)
        .then_some(one[0])
}

/// The most outward feature edge pixel of each separate structure in `window`: up to
/// `out.len()` candidates (column, row), most outward first; returns how many were found.
///
/// Edge pixels within `merge_px` of a candidate belong to its structure (the candidate moves to
/// the most outward of them); a new structure replaces the least outward candidate when the
/// list is full. Same cost as [`find_extreme_edge`] and no allocation.
pub fn find_extreme_edges(
    img: &GrayImage,
    window: Window,
    threshold: i32,
    outward: [f64; 2],
    merge_px: f64,
    out: &mut [(u32, u32)],
) -> usize {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let k_max = out.len();
    if w < 3 || h < 3 || k_max == 0 {
        return 0;
    }
    let raw = img.as_raw().as_slice();
    let x0 = (window.x0 as usize).max(1);
    let y0 = (window.y0 as usize).max(1);
    let x1 = (window.x1 as usize).min(w - 1);
    let y1 = (window.y1 as usize).min(h - 1);
    let merge2 = merge_px * merge_px;
    let mut proj = [f64::NEG_INFINITY; 16];
    let k_max = k_max.min(proj.len());
    let mut count = 0usize;
    for y in y0..y1 {
        let row = &raw[y * w..(y + 1) * w];
        let up = &raw[(y - 1) * w..y * w];
        let down = &raw[(y + 1) * w..(y + 2) * w];
        let py = outward[1] * y as f64;
        for x in x0..x1 {
            let g = (i32::from(row[x + 1]) - i32::from(row[x - 1])).abs()
                + (i32::from(down[x]) - i32::from(up[x])).abs();
            if g <= threshold {
                continue;
            }
            let p = outward[0] * x as f64 + py;
            // Worst kept candidate: a pixel below it (list full) cannot matter.
            let worst = (0..count).min_by(|&a, &b| proj[a].total_cmp(&proj[b]));
            if count == k_max && worst.is_some_and(|i| p <= proj[i]) {
                // It may still extend a structure whose candidate is better: only if more
                // outward than that candidate, which then is > worst too — handled below.
                let near = (0..count).find(|&i| {
                    let (cx, cy) = (f64::from(out[i].0), f64::from(out[i].1));
                    (cx - x as f64).powi(2) + (cy - y as f64).powi(2) <= merge2
                });
                if near.is_none_or(|i| p <= proj[i]) {
                    continue;
                }
            }
            let near = (0..count).find(|&i| {
                let (cx, cy) = (f64::from(out[i].0), f64::from(out[i].1));
                (cx - x as f64).powi(2) + (cy - y as f64).powi(2) <= merge2
            });
            if let Some(i) = near {
                if p <= proj[i] || edge_neighbours(raw, w, h, x, y, threshold) < 2 {
                    continue;
                }
                out[i] = (x as u32, y as u32);
                proj[i] = p;
            } else {
                if edge_neighbours(raw, w, h, x, y, threshold) < 2 {
                    continue;
                }
                if count < k_max {
                    out[count] = (x as u32, y as u32);
                    proj[count] = p;
                    count += 1;
                } else if let Some(i) = worst {
                    out[i] = (x as u32, y as u32);
                    proj[i] = p;
                }
            }
        }
    }
    // Most outward first.
    for i in 1..count {
        let mut j = i;
        while j > 0 && proj[j] > proj[j - 1] {
            proj.swap(j, j - 1);
            out.swap(j, j - 1);
            j -= 1;
        }
    }
    count
}

/// Number of the 8 neighbours of (x, y) that are edge pixels (interior pixels only).
fn edge_neighbours(raw: &[u8], w: usize, h: usize, x: usize, y: usize, threshold: i32) -> u32 {
    let mut n = 0;
    for dy in [-1i64, 0, 1] {
        for dx in [-1i64, 0, 1] {
            if dx == 0 && dy == 0 {
                continue;
            }
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx < 1 || ny < 1 || nx as usize >= w - 1 || ny as usize >= h - 1 {
                continue;
            }
            if grad_l1(raw, w, nx as usize, ny as usize) > threshold {
                n += 1;
            }
        }
    }
    n
}

/// The strip's direction at the coarse tip `(cx, cy)`: the principal axis of the feature edges
/// within `radius_px`, signed to point along `outward`. `None` if fewer than 4 edges.
///
/// Used when there is no previous direction (first detection, re-acquisition): the two long
/// sides of the strip dominate the edge cloud, so its axis is the strip's whatever corner of
/// the end face the coarse tip is.
pub fn edge_axis(
    img: &GrayImage,
    tip: (u32, u32),
    radius_px: f64,
    threshold: i32,
    outward: [f64; 2],
) -> Option<[f64; 2]> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w < 3 || h < 3 {
        return None;
    }
    let raw = img.as_raw().as_slice();
    let r = radius_px.ceil().max(1.0) as i64;
    let (cx, cy) = (i64::from(tip.0), i64::from(tip.1));
    let mut m = Moments::default();
    for y in (cy - r).max(1)..=(cy + r).min(h as i64 - 2) {
        for x in (cx - r).max(1)..=(cx + r).min(w as i64 - 2) {
            let (dx, dy) = ((x - cx) as f64, (y - cy) as f64);
            if dx * dx + dy * dy > radius_px * radius_px {
                continue;
            }
            if grad_l1(raw, w, x as usize, y as usize) > threshold {
                m.add(dx, dy);
            }
        }
    }
    (m.count() >= 4.0).then(|| m.major_axis_along(outward))
}
