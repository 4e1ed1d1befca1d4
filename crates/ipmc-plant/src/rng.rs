//! The workspace's seeded, deterministic random numbers: SplitMix64 and the two xoshiro256
//! generators seeded by it.
//!
//! Every stream is fixed by its seed, on every platform, and documented exactly so that a run
//! can be reproduced outside Rust:
//!
//! - [`splitmix64`] (Steele, Lea & Flood 2014) advances its 64-bit state by the golden-ratio
//!   increment `0x9e37_79b9_7f4a_7c15` and returns that state through the finaliser
//!   `z ^= z >> 30; z *= 0xbf58_476d_1ce4_e5b9; z ^= z >> 27; z *= 0x94d0_49bb_1331_11eb;
//!   z ^= z >> 31` (all arithmetic wrapping). [`mix64`] is the same step as a stateless hash.
//! - [`Xoshiro256StarStar`] and [`Xoshiro256PlusPlus`] (Blackman & Vigna 2018) share their
//!   256-bit state and its linear update; they differ only in the output scrambler (`**`:
//!   `rotl(s1 · 5, 7) · 9`; `++`: `rotl(s0 + s3, 23) + s0`). Both are seeded as their authors
//!   recommend: the four state words are the first four outputs of [`splitmix64`] started
//!   from the `u64` seed.
//!
//! Uniform floats take the top bits of one 64-bit output: [`Xoshiro256StarStar::next_f64`]
//! gives `(x >> 11) · 2⁻⁵³` in \[0, 1) (53 random bits), `next_f32_nonzero` gives
//! `((x >> 40) + ½) · 2⁻²⁴` computed in `f32`, in (0, 1\] (24 random bits; never 0, but the
//! `+ ½` rounds away above 2²³, so 1 itself can occur).
//!
//! The plant's sensor noise ([`crate::sensors::GaussianNoise`]) draws from the `**` variant,
//! the synthetic camera frames of `ipmc-vision` from the `++` variant; each keeps the stream
//! (and so the reference values and golden images) it always had.
//!
//! ```
//! use ipmc_plant::rng::{Xoshiro256PlusPlus, Xoshiro256StarStar};
//!
//! let mut a = Xoshiro256StarStar::new(42);
//! assert_eq!(a.next_u64(), 1_546_998_764_402_558_742);
//! let mut b = Xoshiro256PlusPlus::new(42);
//! assert_eq!(b.next_u64(), 15_021_278_609_987_233_951);
//! let u = a.next_f64();
//! assert!((0.0..1.0).contains(&u));
//! ```

/// The golden-ratio increment of SplitMix64.
const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64: advances `state` by the golden-ratio increment and returns the mixed new state.
///
/// ```
/// let mut state = 0;
/// assert_eq!(ipmc_plant::rng::splitmix64(&mut state), 0xe220_a839_7b1d_cdaf);
/// assert_eq!(state, 0x9e37_79b9_7f4a_7c15);
/// ```
#[inline]
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(GOLDEN_GAMMA);
    finalise(*state)
}

/// One SplitMix64 step as a stateless hash: `mix64(z)` is what [`splitmix64`] returns from the
/// state `z`. A bijection of `u64` with good avalanche, for deriving independent seeds from
/// (seed, stream, index) tuples.
///
/// ```
/// let mut state = 1_234_567;
/// let first = ipmc_plant::rng::mix64(state);
/// assert_eq!(ipmc_plant::rng::splitmix64(&mut state), first);
/// ```
#[inline]
#[must_use]
pub fn mix64(z: u64) -> u64 {
    finalise(z.wrapping_add(GOLDEN_GAMMA))
}

/// The SplitMix64 output finaliser (Stafford's variant 13).
#[inline]
fn finalise(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The xoshiro256 state seeded from `seed`: the first four SplitMix64 outputs.
fn seed_state(seed: u64) -> [u64; 4] {
    let mut sm = seed;
    [
        splitmix64(&mut sm),
        splitmix64(&mut sm),
        splitmix64(&mut sm),
        splitmix64(&mut sm),
    ]
}

/// The xoshiro256 linear state update, shared by both scramblers.
#[inline(always)]
fn advance(s: &mut [u64; 4]) {
    let t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = s[3].rotate_left(45);
}

/// `(x >> 11) · 2⁻⁵³`: a uniform in \[0, 1) from the top 53 bits of `x` (a generator's output
/// or a [`mix64`] hash).
///
/// ```
/// assert_eq!(ipmc_plant::rng::unit_f64(0), 0.0);
/// assert_eq!(ipmc_plant::rng::unit_f64(1 << 63), 0.5);
/// ```
#[inline]
#[must_use]
pub fn unit_f64(x: u64) -> f64 {
    (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `((x >> 40) + ½) · 2⁻²⁴` in `f32`: a uniform in (0, 1\] from the top 24 bits. Never 0; the
/// `+ ½` is lost to rounding (ties to even) when `x >> 40 ≥ 2²³`, so 1 can occur.
#[inline]
fn nonzero_unit_f32(x: u64) -> f32 {
    ((x >> 40) as f32 + 0.5) * (1.0 / 16_777_216.0)
}

macro_rules! xoshiro256 {
    ($(#[$doc:meta])* $name:ident, |$s:ident| $scramble:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Eq)]
        pub struct $name {
            s: [u64; 4],
        }

        impl $name {
            /// The generator seeded from `seed` (its state: the first four [`splitmix64`]
            /// outputs from `seed`). The same seed always gives the same stream.
            #[must_use]
            pub fn new(seed: u64) -> Self {
                Self {
                    s: seed_state(seed),
                }
            }

            /// The next 64 random bits.
            #[inline(always)]
            pub fn next_u64(&mut self) -> u64 {
                let $s = &self.s;
                let result = $scramble;
                advance(&mut self.s);
                result
            }

            /// A uniform sample in \[0, 1) with 53 random bits: `(next_u64() >> 11) · 2⁻⁵³`.
            #[inline]
            pub fn next_f64(&mut self) -> f64 {
                unit_f64(self.next_u64())
            }

            /// A uniform sample in (0, 1\] with 24 random bits: `((next_u64() >> 40) + ½) · 2⁻²⁴`
            /// in `f32`. Never 0, so its logarithm is finite; 1 can occur (the `+ ½` rounds
            /// away above 2²³).
            #[inline]
            pub fn next_f32_nonzero(&mut self) -> f32 {
                nonzero_unit_f32(self.next_u64())
            }
        }
    };
}

xoshiro256!(
    /// xoshiro256** (Blackman & Vigna): output `rotl(s1 · 5, 7) · 9`, state seeded by
    /// SplitMix64 (see the [module documentation](self)). The generator of the plant's
    /// [`GaussianNoise`](crate::sensors::GaussianNoise).
    Xoshiro256StarStar,
    |s| s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9)
);

xoshiro256!(
    /// xoshiro256++ (Blackman & Vigna): output `rotl(s0 + s3, 23) + s0`, state seeded by
    /// SplitMix64 (see the [module documentation](self)). The generator of `ipmc-vision`'s
    /// synthetic frames.
    Xoshiro256PlusPlus,
    |s| s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0])
);

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values from an independent Python implementation of SplitMix64 and of
    // SplitMix64-seeded xoshiro256** / xoshiro256++.

    #[test]
    fn splitmix64_reference_values() {
        let mut x = 1_234_567;
        assert_eq!(splitmix64(&mut x), 6_457_827_717_110_365_317);
        assert_eq!(splitmix64(&mut x), 3_203_168_211_198_807_973);
        assert_eq!(splitmix64(&mut x), 9_817_491_932_198_370_423);
        let mut zero = 0;
        assert_eq!(splitmix64(&mut zero), 0xe220_a839_7b1d_cdaf);
        assert_eq!(mix64(0), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn xoshiro256_star_star_reference_values() {
        let mut r = Xoshiro256StarStar::new(42);
        assert_eq!(r.next_u64(), 1_546_998_764_402_558_742);
        assert_eq!(r.next_u64(), 6_990_951_692_964_543_102);
        assert_eq!(r.next_u64(), 12_544_586_762_248_559_009);
        let mut r = Xoshiro256StarStar::new(42);
        assert_eq!(
            r.next_f64().to_bits(),
            0.083_862_971_059_882_16_f64.to_bits()
        );
        assert_eq!(
            r.next_f64().to_bits(),
            0.378_980_250_662_668_6_f64.to_bits()
        );
    }

    #[test]
    fn xoshiro256_plus_plus_reference_values() {
        let mut r = Xoshiro256PlusPlus::new(42);
        assert_eq!(r.next_u64(), 15_021_278_609_987_233_951);
        assert_eq!(r.next_u64(), 5_881_210_131_331_364_753);
        assert_eq!(r.next_u64(), 18_149_643_915_985_481_100);
        let mut r = Xoshiro256PlusPlus::new(0);
        assert_eq!(r.next_u64(), 5_987_356_902_031_041_503);
        assert_eq!(r.next_u64(), 7_051_070_477_665_621_255);
        assert_eq!(r.next_u64(), 6_633_766_593_972_829_180);
    }

    #[test]
    fn uniforms_stay_in_range() {
        assert_eq!(unit_f64(0).to_bits(), 0);
        assert!(unit_f64(u64::MAX) < 1.0);
        assert!(nonzero_unit_f32(0) > 0.0);
        assert!(nonzero_unit_f32(u64::MAX) <= 1.0);
        let mut r = Xoshiro256PlusPlus::new(7);
        for _ in 0..10_000 {
            let u = r.next_f32_nonzero();
            assert!(u > 0.0 && u <= 1.0);
            let v = r.next_f64();
            assert!((0.0..1.0).contains(&v));
        }
    }
}
