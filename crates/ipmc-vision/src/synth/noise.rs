//! Deterministic randomness for the renderer: a fast seeded generator, a ziggurat normal
//! sampler, hashing of (seed, index) pairs and the smooth value-noise background texture.

use ipmc_plant::rng::mix64;

/// The renderer's generator: xoshiro256++ seeded by SplitMix64 ([`ipmc_plant::rng`]).
pub(crate) type Xoshiro = ipmc_plant::rng::Xoshiro256PlusPlus;

/// A hash of `(seed, stream, index)`: distinct streams (noise, flicker, texture) never share
/// values for the same seed and index.
pub(crate) fn hash3(seed: u64, stream: u64, index: u64) -> u64 {
    mix64(seed ^ mix64(stream.wrapping_mul(0xd6e8_feb8_6659_fd93) ^ mix64(index)))
}

/// A uniform value in [0, 1) from a hash (53 random bits).
pub(crate) fn unit_from_hash(h: u64) -> f64 {
    ipmc_plant::rng::unit_f64(h)
}

/// Number of ziggurat layers (a power of two: the layer index is 8 bits).
const LAYERS: usize = 256;

/// Right edge of the base layer for 256 layers (Marsaglia & Tsang 2000; as in `rand_distr`).
const ZIG_R: f64 = 3.654_152_885_361_009;

/// Common area of the 256 layers.
const ZIG_V: f64 = 0.004_928_673_233_99;

/// The Marsaglia–Tsang ziggurat for the standard normal, 256 layers, in `f32`.
///
/// Exact in distribution (up to the 24-bit resolution of its uniforms): rectangles accepted on
/// the fast path (~99 % of draws: one 32-bit word, a multiply and a compare), the wedges by
/// rejection against the density, the base layer's tail by Marsaglia's exponential method.
/// The layer index and the uniform come from disjoint bits of the word, avoiding the
/// index/value correlation of the original 2000 code (Doornik 2005).
#[derive(Debug, Clone)]
pub(crate) struct Ziggurat {
    /// Layer right edges, decreasing: `x[0] = V/f(R)` (the base layer's virtual width),
    /// `x[1] = R`, …, `x[256] = 0`.
    x: [f32; LAYERS + 1],
    /// The density `exp(−x²/2)` at `x[i]`.
    f: [f32; LAYERS + 1],
}

impl Ziggurat {
    pub(crate) fn new() -> Self {
        let pdf = |x: f64| (-0.5 * x * x).exp();
        let mut x = [0.0_f64; LAYERS + 1];
        x[0] = ZIG_V / pdf(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..LAYERS - 1 {
            x[i + 1] = (-2.0 * (ZIG_V / x[i] + pdf(x[i])).ln()).sqrt();
        }
        x[LAYERS] = 0.0;
        let mut xf = [0.0_f32; LAYERS + 1];
        let mut ff = [0.0_f32; LAYERS + 1];
        for i in 0..=LAYERS {
            xf[i] = x[i] as f32;
            ff[i] = pdf(x[i]) as f32;
        }
        Self { x: xf, f: ff }
    }

    /// A standard normal sample from the 32-bit word `bits`, drawing more words from `rng`
    /// only when the fast path rejects.
    #[inline(always)]
    pub(crate) fn sample(&self, bits: u32, rng: &mut Xoshiro) -> f32 {
        let i = (bits & 0xff) as usize;
        // 24 bits → a uniform in (−1, 1), symmetric and exact in f32.
        let u = ((bits >> 8) as f32 - 8_388_607.5) * (1.0 / 8_388_608.0);
        let x = u * self.x[i];
        if x.abs() < self.x[i + 1] {
            return x;
        }
        self.slow(i, x, u, rng)
    }

    #[cold]
    fn slow(&self, mut i: usize, mut x: f32, mut u: f32, rng: &mut Xoshiro) -> f32 {
        loop {
            if i == 0 {
                // The tail beyond R (Marsaglia 1964).
                loop {
                    let a = rng.next_f32_nonzero().ln() / ZIG_R as f32;
                    let b = rng.next_f32_nonzero().ln();
                    if -2.0 * b >= a * a {
                        let r = ZIG_R as f32 - a;
                        return if u < 0.0 { -r } else { r };
                    }
                }
            }
            // Wedge of layer i: a uniform height between f(x[i]) and f(x[i+1]).
            let y = self.f[i + 1] + (self.f[i] - self.f[i + 1]) * rng.next_f32_nonzero();
            if y < (-0.5 * x * x).exp() {
                return x;
            }
            let bits = (rng.next_u64() >> 32) as u32;
            i = (bits & 0xff) as usize;
            u = ((bits >> 8) as f32 - 8_388_607.5) * (1.0 / 8_388_608.0);
            x = u * self.x[i];
            if x.abs() < self.x[i + 1] {
                return x;
            }
        }
    }
}

/// Smooth value noise in [−1, 1]: uniform random values on a square lattice of spacing
/// `feature_px`, blended with the quintic fade (C² continuous), deterministic from `seed`.
///
/// Writes `width × height` values, row-major, into `out` (resized).
pub(crate) fn value_noise(
    width: usize,
    height: usize,
    feature_px: f64,
    seed: u64,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.resize(width * height, 0.0);
    let gw = (width as f64 / feature_px).ceil() as usize + 2;
    let gh = (height as f64 / feature_px).ceil() as usize + 2;
    let lattice: Vec<f64> = (0..gw * gh)
        .map(|k| 2.0 * unit_from_hash(hash3(seed, 3, k as u64)) - 1.0)
        .collect();
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    for y in 0..height {
        let gy = y as f64 / feature_px;
        let iy = (gy.floor() as usize).min(gh - 2);
        let fy = fade(gy - iy as f64);
        for x in 0..width {
            let gx = x as f64 / feature_px;
            let ix = (gx.floor() as usize).min(gw - 2);
            let fx = fade(gx - ix as f64);
            let v00 = lattice[iy * gw + ix];
            let v10 = lattice[iy * gw + ix + 1];
            let v01 = lattice[(iy + 1) * gw + ix];
            let v11 = lattice[(iy + 1) * gw + ix + 1];
            let top = v00 + (v10 - v00) * fx;
            let bottom = v01 + (v11 - v01) * fx;
            out[y * width + x] = (top + (bottom - top) * fy) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ziggurat_is_standard_normal() {
        let zig = Ziggurat::new();
        let mut rng = Xoshiro::new(7);
        let n = 2_000_000;
        let (mut s1, mut s2, mut s4) = (0.0_f64, 0.0_f64, 0.0_f64);
        let (mut beyond1, mut beyond2, mut beyond3, mut beyond4) = (0usize, 0usize, 0usize, 0usize);
        let mut below_half = 0usize;
        for k in 0..n {
            let bits = if k % 2 == 0 {
                rng.next_u64() as u32
            } else {
                (rng.next_u64() >> 32) as u32
            };
            let z = f64::from(zig.sample(bits, &mut rng));
            s1 += z;
            s2 += z * z;
            s4 += z * z * z * z;
            let a = z.abs();
            beyond1 += usize::from(a > 1.0);
            beyond2 += usize::from(a > 2.0);
            beyond3 += usize::from(a > 3.0);
            beyond4 += usize::from(a > 3.8);
            below_half += usize::from(z < 0.5);
        }
        let nf = n as f64;
        let mean = s1 / nf;
        let var = s2 / nf - mean * mean;
        assert!(mean.abs() < 3e-3, "mean {mean}");
        assert!((var - 1.0).abs() < 4e-3, "variance {var}");
        assert!((s4 / nf - 3.0).abs() < 0.03, "kurtosis {}", s4 / nf);
        // Two-sided tail probabilities of N(0, 1), checked to a few standard errors.
        let p = |c: usize| c as f64 / nf;
        assert!((p(beyond1) - 0.317_310_5).abs() < 1.5e-3);
        assert!((p(beyond2) - 0.045_500_3).abs() < 6e-4);
        assert!((p(beyond3) - 0.002_699_8).abs() < 1.5e-4);
        // Beyond R = 3.65 the tail algorithm takes over: P(|z| > 3.8) = 1.447e-4.
        assert!((p(beyond4) - 1.447e-4).abs() < 4e-5, "{}", p(beyond4));
        assert!((p(below_half) - 0.691_462_5).abs() < 1.5e-3);
    }

    #[test]
    fn value_noise_is_bounded_smooth_and_seeded() {
        let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
        value_noise(64, 48, 30.0, 1, &mut a);
        value_noise(64, 48, 30.0, 1, &mut b);
        value_noise(64, 48, 30.0, 2, &mut c);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|v| v.abs() <= 1.0));
        // Neighbouring pixels differ by at most the steepest slope of the fade (15/8 per
        // lattice spacing) times the value range: smooth at a 30 px scale.
        for y in 0..48 {
            for x in 1..64 {
                assert!((a[y * 64 + x] - a[y * 64 + x - 1]).abs() <= 2.0 * 1.875 / 30.0 + 1e-6);
            }
        }
    }
}
