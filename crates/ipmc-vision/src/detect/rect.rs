//! Visiting the pixels of a rectangle aligned with the strip.

/// Calls `f(index, s, t, weight)` for every pixel of a `w`-wide, `h`-high image whose centre
/// lies in the rectangle `s ∈ [s_range]`, `|t| ≤ t_max` of the frame at `tip` with axis `u` (s
/// along it, t across: n = (−u_y, u_x)). Rows are cut to the rectangle's span, so no pixel
/// outside it is visited; s and t advance by one addition per pixel.
///
/// With `stride` > 1, pixels with `s < dense_s` are visited only on every `stride`-th line
/// across the strip — image rows `y ≡ 0 (mod stride)` when the strip runs closer to vertical,
/// columns `x ≡ 0` otherwise — with weight `stride`; those with `s ≥ dense_s` (the end's box)
/// all, with weight 1. Each line visited crosses the strip pixel by pixel, so its edges (its
/// centreline) stay sub-pixel, and so does the end; the weighted sums estimate the full ones
/// without bias, and the lattice is the same in every frame.
#[inline(always)]
pub(super) fn for_each_in_rect(
    tip: [f64; 2],
    u: [f64; 2],
    s_range: [f64; 2],
    t_max: f64,
    (w, h, stride, dense_s): (usize, usize, u32, f64),
    mut f: impl FnMut(usize, f64, f64, f64),
) {
    let [s_lo, s_hi] = s_range;
    let (u0, u1) = (u[0], u[1]);
    let stride = stride.max(1) as usize;
    let vertical = u1.abs() >= u0.abs();
    let reach = s_lo.abs().max(s_hi.abs()) + t_max;
    let ya = (tip[1] - reach).ceil().max(0.0) as usize;
    let yb = ((tip[1] + reach).floor().max(0.0) as usize).min(h.saturating_sub(1));
    // The dx interval where a·dx + b lies in [lo, hi].
    let span = |a: f64, b: f64, lo: f64, hi: f64| -> (f64, f64) {
        if a.abs() < 1e-12 {
            if (lo..=hi).contains(&b) {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (1.0, -1.0)
            }
        } else {
            let (p, q) = ((lo - b) / a, (hi - b) / a);
            (p.min(q), p.max(q))
        }
    };
    // Pixel columns [xa, xb] of a dx interval, clipped to the image (xa > xb when empty).
    let columns = |lo: f64, hi: f64| -> (i64, i64) {
        if lo > hi {
            return (1, 0);
        }
        let xa = (tip[0] + lo).ceil().max(0.0) as i64;
        let xb = ((tip[0] + hi).floor() as i64).min(w as i64 - 1);
        (xa, xb)
    };
    let sparse_w = stride as f64;
    for y in ya..=yb {
        let dy = y as f64 - tip[1];
        // s = u0·dx + u1·dy, t = −u1·dx + u0·dy.
        let (a0, a1) = span(u0, u1 * dy, s_lo, s_hi);
        let (b0, b1) = span(-u1, u0 * dy, -t_max, t_max);
        let (lo, hi) = (a0.max(b0), a1.min(b1));
        if lo > hi {
            continue;
        }
        let (xa, xb) = columns(lo, hi);
        if xa > xb {
            continue;
        }
        let row = y * w;
        let mut visit = |from: i64, to: i64, step: usize, weight: f64| {
            let mut x = from;
            if step > 1 {
                x = (x + step as i64 - 1).div_euclid(step as i64) * step as i64;
            }
            if x > to {
                return;
            }
            let dx = x as f64 - tip[0];
            let mut s = u0 * dx + u1 * dy;
            let mut t = -u1 * dx + u0 * dy;
            let (ds, dt) = (u0 * step as f64, -u1 * step as f64);
            while x <= to {
                f(row + x as usize, s, t, weight);
                s += ds;
                t += dt;
                x += step as i64;
            }
        };
        if stride == 1 {
            visit(xa, xb, 1, 1.0);
            continue;
        }
        // The dense columns (s ≥ dense_s) of this row, then the sparse ones either side.
        let (d0, d1) = span(u0, u1 * dy, dense_s, f64::INFINITY);
        let (da, db) = columns(lo.max(d0), hi.min(d1));
        let (da, db) = (da.max(xa), db.min(xb));
        let sparse_row = !vertical || y % stride == 0;
        let step = if vertical { 1 } else { stride };
        if da > db {
            if sparse_row {
                visit(xa, xb, step, sparse_w);
            }
            continue;
        }
        if sparse_row {
            visit(xa, da - 1, step, sparse_w);
        }
        visit(da, db, 1, 1.0);
        if sparse_row {
            visit(db + 1, xb, step, sparse_w);
        }
    }
}
