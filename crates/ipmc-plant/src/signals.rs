//! Drive and reference signals for IPMC experiments and simulations.
//!
//! A [`Signal`] describes a waveform as a function of time: step, square, sine, linear and
//! logarithmic sweeps, a maximum-length pseudo-random binary sequence (PRBS), a constant, and
//! the composites sum ([`Signal::plus`], [`Signal::offset`]), scaling ([`Signal::scaled`]) and
//! concatenation ([`Signal::concat`]). Constructors validate their parameters, so a `Signal`
//! that exists can always be sampled.
//!
//! A signal is sampled at a sample period `ts_s`: sample `n` is at time `t = n·ts_s`.
//! [`Signal::iter`] gives an infinite [`SignalIter`], [`Signal::fill`] writes into a caller's
//! buffer without allocating, and [`Signal::sample`] returns [`sample_count`] samples in a
//! `Vec`. All three give bit-identical values. Signals can also be parsed from a compact text
//! spec (see the [`FromStr`] implementation of [`Signal`]), e.g. `"sine:1:0.5+const:0.2"`.
//!
//! ```
//! use ipmc_plant::signals::Signal;
//!
//! // A 1 Hz sine of amplitude 0.5 V on a 0.2 V offset, sampled at 100 Hz for 2 s.
//! let drive = Signal::sine(1.0, 0.5, 0.0)?.offset(0.2)?;
//! let u = drive.sample(0.01, 2.0)?;
//! assert_eq!(u.len(), 200);
//! assert!((u[25] - 0.7).abs() < 1e-12); // t = 0.25 s: the crest of the sine
//!
//! // The same signal from a command-line spec.
//! let parsed: Signal = "sine:1:0.5+const:0.2".parse()?;
//! assert_eq!(parsed, drive);
//!
//! // 2 s at rest, then a 7-bit PRBS of ±1 V with 50 ms bits for 6.35 s (one period).
//! let test = Signal::concat(vec![
//!     (Signal::constant(0.0)?, 2.0),
//!     (Signal::prbs(7, 1.0, 0.05, 1)?, 6.35),
//! ])?;
//! let mut buf = [0.0; 1000];
//! test.fill(0.01, &mut buf)?;
//! assert!(buf[..200].iter().all(|&u| u.abs() < 1e-12));
//! assert!(buf[200..835].iter().all(|&u| (u.abs() - 1.0).abs() < 1e-12));
//! assert!(buf[835..].iter().all(|&u| u.abs() < 1e-12)); // 0 after the last piece
//! # Ok::<(), ipmc_plant::Error>(())
//! ```

use std::f64::consts::TAU;
use std::iter::FusedIterator;
use std::str::FromStr;

use crate::InvalidParameter;
use crate::error::check_ts;
use crate::{Error, Result};

/// Smallest PRBS register length accepted by [`Signal::prbs`].
pub const PRBS_MIN_BITS: u32 = 2;
/// Largest PRBS register length accepted by [`Signal::prbs`].
pub const PRBS_MAX_BITS: u32 = 32;

/// Feedback taps of a maximum-length register, indexed by `bits - PRBS_MIN_BITS`.
/// From Xilinx XAPP052 ("Efficient Shift Registers, LFSR Counters, and Long Pseudo-Random
/// Sequence Generators"); every entry is checked to give period `2^bits − 1` by the tests.
const PRBS_TAPS: [&[u32]; 31] = [
    &[2, 1],
    &[3, 2],
    &[4, 3],
    &[5, 3],
    &[6, 5],
    &[7, 6],
    &[8, 6, 5, 4],
    &[9, 5],
    &[10, 7],
    &[11, 9],
    &[12, 6, 4, 1],
    &[13, 4, 3, 1],
    &[14, 5, 3, 1],
    &[15, 14],
    &[16, 15, 13, 4],
    &[17, 14],
    &[18, 11],
    &[19, 6, 2, 1],
    &[20, 17],
    &[21, 19],
    &[22, 21],
    &[23, 18],
    &[24, 23, 22, 17],
    &[25, 22],
    &[26, 6, 2, 1],
    &[27, 5, 2, 1],
    &[28, 25],
    &[29, 27],
    &[30, 6, 4, 1],
    &[31, 28],
    &[32, 22, 2, 1],
];

/// The feedback taps of the maximum-length PRBS register of length `bits`, or `None` outside
/// [`PRBS_MIN_BITS`]`..=`[`PRBS_MAX_BITS`].
///
/// Taps `[n, a, b, …]` stand for the primitive feedback polynomial `xⁿ + xᵃ + xᵇ + … + 1`.
/// The register is in Fibonacci form: stages `1..=n` shift towards stage `n`, whose bit is the
/// output, and stage 1 receives the XOR of the tapped stages. Any nonzero state then cycles
/// through all `2ⁿ − 1` nonzero states (the all-zero state is the one that locks up).
///
/// | bits | taps | bits | taps | bits | taps |
/// |-----:|:-----|-----:|:-----|-----:|:-----|
/// | 2 | 2, 1 | 13 | 13, 4, 3, 1 | 24 | 24, 23, 22, 17 |
/// | 3 | 3, 2 | 14 | 14, 5, 3, 1 | 25 | 25, 22 |
/// | 4 | 4, 3 | 15 | 15, 14 | 26 | 26, 6, 2, 1 |
/// | 5 | 5, 3 | 16 | 16, 15, 13, 4 | 27 | 27, 5, 2, 1 |
/// | 6 | 6, 5 | 17 | 17, 14 | 28 | 28, 25 |
/// | 7 | 7, 6 | 18 | 18, 11 | 29 | 29, 27 |
/// | 8 | 8, 6, 5, 4 | 19 | 19, 6, 2, 1 | 30 | 30, 6, 4, 1 |
/// | 9 | 9, 5 | 20 | 20, 17 | 31 | 31, 28 |
/// | 10 | 10, 7 | 21 | 21, 19 | 32 | 32, 22, 2, 1 |
/// | 11 | 11, 9 | 22 | 22, 21 | | |
/// | 12 | 12, 6, 4, 1 | 23 | 23, 18 | | |
///
/// (Taps from Xilinx application note XAPP052.)
pub fn prbs_taps(bits: u32) -> Option<&'static [u32]> {
    let index = bits.checked_sub(PRBS_MIN_BITS)?;
    PRBS_TAPS.get(usize::try_from(index).ok()?).copied()
}

/// The number of samples in `duration_s` at sample period `ts_s`: `round(duration_s / ts_s)`,
/// at times `0, ts_s, …, (n − 1)·ts_s`. A zero duration gives 0 samples.
///
/// # Errors
/// [`Error::InvalidSamplePeriod`] unless `ts_s` is finite and > 0;
/// [`Error::InvalidParameter`] (`"duration_s"`) if `duration_s` is negative, not finite, or
/// so long that the count does not fit in a `usize`.
pub fn sample_count(duration_s: f64, ts_s: f64) -> Result<usize> {
    check_ts(ts_s)?;
    InvalidParameter::check("duration_s", duration_s, "a finite duration >= 0 s", |d| {
        d >= 0.0
    })?;
    let n = (duration_s / ts_s).round();
    // `as` would saturate silently; a count this large is a mistake, not a request.
    if n >= usize::MAX as f64 {
        return Err(Error::InvalidParameter(crate::InvalidParameter {
            name: "duration_s",
            value: duration_s,
            expected: "a duration of fewer than usize::MAX samples",
        }));
    }
    Ok(n as usize)
}

/// A drive or reference signal: a waveform of time, sampled with [`Signal::iter`],
/// [`Signal::fill`] or [`Signal::sample`].
///
/// Build one with the validating constructors ([`Signal::step`], [`Signal::square`],
/// [`Signal::sine`], [`Signal::linear_sweep`], [`Signal::log_sweep`], [`Signal::prbs`],
/// [`Signal::constant`], [`Signal::concat`]), combine with [`Signal::plus`],
/// [`Signal::offset`] and [`Signal::scaled`], or parse a text spec with [`str::parse`].
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    repr: Repr,
}

#[derive(Debug, Clone, PartialEq)]
enum Repr {
    /// A stateless waveform, a pure function of time.
    Shape(Shape),
    Prbs(Prbs),
    /// Two or more terms, flattened so that long `+` chains do not nest deeply.
    Sum(Vec<Signal>),
    Scaled(Box<Signal>, f64),
    /// Pieces with their durations in seconds.
    Concat(Vec<(Signal, f64)>),
}

/// The stateless kinds. Parameters are validated by the constructors.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    Step {
        amplitude: f64,
        start_s: f64,
    },
    Square {
        frequency_hz: f64,
        amplitude: f64,
        duty: f64,
    },
    Sine {
        frequency_hz: f64,
        amplitude: f64,
        phase_rad: f64,
    },
    LinearSweep {
        f0_hz: f64,
        f1_hz: f64,
        duration_s: f64,
        amplitude: f64,
    },
    LogSweep {
        f0_hz: f64,
        f1_hz: f64,
        duration_s: f64,
        amplitude: f64,
    },
    Const(f64),
}

/// Edges (step, square switching, sweep end) closer than this fraction of a sample period
/// to a sample instant count as falling on it, so that `n·ts` rounding (e.g. `3 × 0.1 =
/// 0.30000000000000004`) does not move an edge by a whole sample.
const EDGE_TOL_SAMPLES: f64 = 1e-9;

/// Time tolerance in seconds for edge tests at time `t`: a fraction of a sample plus the
/// rounding error of the product `n·ts`, which grows with `t`.
fn edge_tol(t: f64, ts_s: f64) -> f64 {
    EDGE_TOL_SAMPLES * ts_s + 4.0 * f64::EPSILON * t.abs()
}

impl Shape {
    /// The value at time `t` (seconds); `ts_s` only sets the edge tolerance.
    fn value(&self, t: f64, ts_s: f64) -> f64 {
        match *self {
            Shape::Step { amplitude, start_s } => {
                if t >= start_s - edge_tol(t, ts_s) {
                    amplitude
                } else {
                    0.0
                }
            }
            Shape::Square {
                frequency_hz,
                amplitude,
                duty,
            } => {
                let cycles = t * frequency_hz;
                let tol = edge_tol(t, ts_s) * frequency_hz;
                // A sample just before a period boundary (by rounding) belongs to the next
                // period; `frac` may then be slightly negative, which still reads as "high".
                let frac = cycles - (cycles + tol).floor();
                if frac < duty - tol {
                    amplitude
                } else {
                    -amplitude
                }
            }
            Shape::Sine {
                frequency_hz,
                amplitude,
                phase_rad,
            } => {
                // Reducing to one cycle first keeps the phase accurate on long runs.
                amplitude * (TAU * (frequency_hz * t).fract() + phase_rad).sin()
            }
            Shape::LinearSweep {
                duration_s,
                amplitude,
                ..
            }
            | Shape::LogSweep {
                duration_s,
                amplitude,
                ..
            } => {
                if t < duration_s - edge_tol(t, ts_s) {
                    amplitude * self.sweep_phase(t).sin()
                } else {
                    0.0
                }
            }
            Shape::Const(value) => value,
        }
    }

    /// The phase in radians of a sweep at time `t` (0 for the other kinds).
    fn sweep_phase(&self, t: f64) -> f64 {
        match *self {
            Shape::LinearSweep {
                f0_hz,
                f1_hz,
                duration_s,
                ..
            } => TAU * (f0_hz * t + (f1_hz - f0_hz) * t * t / (2.0 * duration_s)),
            Shape::LogSweep {
                f0_hz,
                f1_hz,
                duration_s,
                ..
            } => {
                let k = (f1_hz / f0_hz).ln();
                if k == 0.0 {
                    // f0 = f1: the limit of the expression below is a plain sine.
                    TAU * f0_hz * t
                } else {
                    // exp_m1 keeps precision when f1 is close to f0 (k small).
                    TAU * f0_hz * duration_s / k * (k * t / duration_s).exp_m1()
                }
            }
            _ => 0.0,
        }
    }
}

/// A validated PRBS: register length, amplitude, bit period, seed and the feedback mask.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Prbs {
    bits: u32,
    amplitude: f64,
    bit_period_s: f64,
    seed: u32,
    /// Register bits fed back: stage `t` is register bit `bits − t` (bit 0 is the output).
    mask: u32,
}

impl Prbs {
    /// The generator state at the start of the sequence for sample period `ts_s`.
    fn start(&self, ts_s: f64) -> PrbsState {
        // `as` saturates, so an absurdly long bit just never ends; at least one sample per bit.
        let hold = ((self.bit_period_s / ts_s).round() as u64).max(1);
        PrbsState {
            reg: self.seed,
            mask: self.mask,
            top: self.bits - 1,
            amplitude: self.amplitude,
            hold,
            count: 0,
        }
    }
}

/// A running PRBS generator: the register, and how long the current bit has been held.
#[derive(Debug, Clone)]
struct PrbsState {
    reg: u32,
    mask: u32,
    /// Register bit that receives the feedback (stage 1), `bits − 1`.
    top: u32,
    amplitude: f64,
    /// Samples per bit.
    hold: u64,
    /// Samples of the current bit already emitted.
    count: u64,
}

impl PrbsState {
    /// Shifts the register once (Fibonacci form, XOR feedback).
    #[inline]
    fn shift(reg: u32, mask: u32, top: u32) -> u32 {
        let feedback = (reg & mask).count_ones() & 1;
        (reg >> 1) | (feedback << top)
    }

    /// The current sample, `±amplitude` from the output stage; then advances one sample.
    #[inline]
    fn next_value(&mut self) -> f64 {
        let value = if self.reg & 1 == 1 {
            self.amplitude
        } else {
            -self.amplitude
        };
        self.count += 1;
        if self.count >= self.hold {
            self.count = 0;
            self.reg = Self::shift(self.reg, self.mask, self.top);
        }
        value
    }
}

/// Sample index at which a concatenated piece starting at `start_s` begins. Both sampling
/// paths use this, so piece boundaries agree exactly.
fn boundary(start_s: f64, ts_s: f64) -> u64 {
    (start_s / ts_s).round() as u64
}

fn check_amplitude(amplitude: f64) -> Result<()> {
    InvalidParameter::check("amplitude", amplitude, "a finite value", |_| true)?;
    Ok(())
}

fn check_phase(phase_rad: f64) -> Result<()> {
    InvalidParameter::check("phase_rad", phase_rad, "a finite phase in rad", |_| true)?;
    Ok(())
}

impl Signal {
    fn shape(shape: Shape) -> Signal {
        Signal {
            repr: Repr::Shape(shape),
        }
    }

    /// A step: 0 before `start_s`, `amplitude` from `start_s` on.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `amplitude` is not finite (`"amplitude"`) or `start_s`
    /// is negative or not finite (`"start_s"`).
    pub fn step(amplitude: f64, start_s: f64) -> Result<Signal> {
        check_amplitude(amplitude)?;
        InvalidParameter::check("start_s", start_s, "a finite time >= 0 s", |s| s >= 0.0)?;
        Ok(Signal::shape(Shape::Step { amplitude, start_s }))
    }

    /// A symmetric square wave with duty 0.5: `+amplitude` for the first half of each
    /// period (starting at t = 0), `−amplitude` for the second. See
    /// [`Signal::square_with_duty`].
    ///
    /// # Errors
    /// As [`Signal::square_with_duty`].
    pub fn square(frequency_hz: f64, amplitude: f64) -> Result<Signal> {
        Signal::square_with_duty(frequency_hz, amplitude, 0.5)
    }

    /// A square wave between `+amplitude` and `−amplitude`: `+amplitude` for the first
    /// fraction `duty` of each period `1/frequency_hz`, starting at t = 0, `−amplitude` for
    /// the rest.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `frequency_hz` is not finite and > 0 (a 0 Hz square
    /// wave has no period), `amplitude` is not finite, or `duty` is not in (0, 1).
    pub fn square_with_duty(frequency_hz: f64, amplitude: f64, duty: f64) -> Result<Signal> {
        InvalidParameter::check(
            "frequency_hz",
            frequency_hz,
            "a finite frequency > 0 Hz",
            |f| f > 0.0,
        )?;
        check_amplitude(amplitude)?;
        InvalidParameter::check("duty", duty, "a fraction strictly between 0 and 1", |d| {
            d > 0.0 && d < 1.0
        })?;
        Ok(Signal::shape(Shape::Square {
            frequency_hz,
            amplitude,
            duty,
        }))
    }

    /// A sine `amplitude·sin(2π·frequency_hz·t + phase_rad)`. At 0 Hz this is the constant
    /// `amplitude·sin(phase_rad)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `frequency_hz` is negative or not finite, or
    /// `amplitude` or `phase_rad` is not finite.
    pub fn sine(frequency_hz: f64, amplitude: f64, phase_rad: f64) -> Result<Signal> {
        InvalidParameter::check(
            "frequency_hz",
            frequency_hz,
            "a finite frequency >= 0 Hz",
            |f| f >= 0.0,
        )?;
        check_amplitude(amplitude)?;
        check_phase(phase_rad)?;
        Ok(Signal::shape(Shape::Sine {
            frequency_hz,
            amplitude,
            phase_rad,
        }))
    }

    /// A phase-continuous linear sweep (chirp) from `f0_hz` to `f1_hz` over `duration_s`:
    /// `amplitude·sin(φ(t))` with `φ(t) = 2π(f0·t + (f1 − f0)·t²/(2T))`, so the
    /// instantaneous frequency is `f0 + (f1 − f0)·t/T`. It is 0 from `t = T` on.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `f0_hz` or `f1_hz` is negative or not finite,
    /// `duration_s` is not finite and > 0, or `amplitude` is not finite.
    pub fn linear_sweep(f0_hz: f64, f1_hz: f64, duration_s: f64, amplitude: f64) -> Result<Signal> {
        InvalidParameter::check("f0_hz", f0_hz, "a finite frequency >= 0 Hz", |f| f >= 0.0)?;
        InvalidParameter::check("f1_hz", f1_hz, "a finite frequency >= 0 Hz", |f| f >= 0.0)?;
        InvalidParameter::check("duration_s", duration_s, "a finite duration > 0 s", |d| {
            d > 0.0
        })?;
        check_amplitude(amplitude)?;
        Ok(Signal::shape(Shape::LinearSweep {
            f0_hz,
            f1_hz,
            duration_s,
            amplitude,
        }))
    }

    /// A phase-continuous logarithmic (exponential) sweep from `f0_hz` to `f1_hz` over
    /// `duration_s`: `amplitude·sin(φ(t))` with
    /// `φ(t) = 2π·f0·T/ln(f1/f0)·(exp(t·ln(f1/f0)/T) − 1)`, so the instantaneous frequency
    /// is `f0·(f1/f0)^(t/T)`: equal time per octave. It is 0 from `t = T` on.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `f0_hz` or `f1_hz` is not finite and > 0,
    /// `duration_s` is not finite and > 0, or `amplitude` is not finite.
    pub fn log_sweep(f0_hz: f64, f1_hz: f64, duration_s: f64, amplitude: f64) -> Result<Signal> {
        InvalidParameter::check("f0_hz", f0_hz, "a finite frequency > 0 Hz", |f| f > 0.0)?;
        InvalidParameter::check("f1_hz", f1_hz, "a finite frequency > 0 Hz", |f| f > 0.0)?;
        InvalidParameter::check("duration_s", duration_s, "a finite duration > 0 s", |d| {
            d > 0.0
        })?;
        check_amplitude(amplitude)?;
        Ok(Signal::shape(Shape::LogSweep {
            f0_hz,
            f1_hz,
            duration_s,
            amplitude,
        }))
    }

    /// A maximum-length pseudo-random binary sequence of `±amplitude` from a `bits`-long
    /// shift register (taps in [`prbs_taps`]) started at `seed`.
    ///
    /// The sequence repeats every `2^bits − 1` bits, of which `2^(bits−1)` are
    /// `+amplitude`. Each bit is held for `round(bit_period_s / ts_s)` samples, at least
    /// one, so the bit period is quantised to the sample period.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `bits` is outside
    /// [`PRBS_MIN_BITS`]`..=`[`PRBS_MAX_BITS`] (`"register_bits"`), `amplitude` is not
    /// finite, `bit_period_s` is not finite and > 0, or `seed` is 0 or has bits set above
    /// the register (`"seed"`).
    pub fn prbs(bits: u32, amplitude: f64, bit_period_s: f64, seed: u32) -> Result<Signal> {
        let taps = prbs_taps(bits).ok_or(Error::InvalidParameter(crate::InvalidParameter {
            name: "register_bits",
            value: f64::from(bits),
            expected: "a register length in 2..=32",
        }))?;
        check_amplitude(amplitude)?;
        InvalidParameter::check(
            "bit_period_s",
            bit_period_s,
            "a finite bit period > 0 s",
            |p| p > 0.0,
        )?;
        // bits is in 2..=32 here, so the shift is in 0..=30.
        let register = u32::MAX >> (32 - bits);
        if seed == 0 || seed & !register != 0 {
            return Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "seed",
                value: f64::from(seed),
                expected: "a nonzero integer below 2^register_bits",
            }));
        }
        let mask = taps.iter().fold(0, |mask, &tap| mask | 1 << (bits - tap));
        Ok(Signal {
            repr: Repr::Prbs(Prbs {
                bits,
                amplitude,
                bit_period_s,
                seed,
                mask,
            }),
        })
    }

    /// A constant `value`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`"value"`) if `value` is not finite.
    pub fn constant(value: f64) -> Result<Signal> {
        InvalidParameter::check("value", value, "a finite value", |_| true)?;
        Ok(Signal::shape(Shape::Const(value)))
    }

    /// Pieces played one after another: `(signal, duration_s)`, each signal's own time (and
    /// PRBS register) starting afresh at the beginning of its piece; 0 after the last piece.
    ///
    /// Piece boundaries are rounded to the nearest sample: the piece starting at
    /// `S = d₀ + … + dᵢ₋₁` begins at sample `round(S / ts_s)`, and its first sample is at its
    /// own time 0. A piece of zero duration is skipped.
    ///
    /// # Errors
    /// [`Error::Empty`] if `pieces` is empty; [`Error::InvalidParameter`] (`"duration_s"`)
    /// if a duration is negative or not finite.
    pub fn concat(pieces: Vec<(Signal, f64)>) -> Result<Signal> {
        if pieces.is_empty() {
            return Err(Error::Empty {
                what: "concat pieces",
            });
        }
        for &(_, duration_s) in &pieces {
            InvalidParameter::check("duration_s", duration_s, "a finite duration >= 0 s", |d| {
                d >= 0.0
            })?;
        }
        Ok(Signal {
            repr: Repr::Concat(pieces),
        })
    }

    /// The sum of `self` and `other`, sample by sample.
    pub fn plus(self, other: Signal) -> Signal {
        let mut terms = match self.repr {
            Repr::Sum(terms) => terms,
            repr => vec![Signal { repr }],
        };
        match other.repr {
            Repr::Sum(more) => terms.extend(more),
            repr => terms.push(Signal { repr }),
        }
        Signal {
            repr: Repr::Sum(terms),
        }
    }

    /// `self` plus the constant `value` (same as `self.plus(Signal::constant(value)?)`).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`"value"`) if `value` is not finite.
    pub fn offset(self, value: f64) -> Result<Signal> {
        Ok(self.plus(Signal::constant(value)?))
    }

    /// `self` multiplied by `factor`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`"factor"`) if `factor` is not finite.
    pub fn scaled(self, factor: f64) -> Result<Signal> {
        InvalidParameter::check("factor", factor, "a finite value", |_| true)?;
        Ok(Signal {
            repr: Repr::Scaled(Box::new(self), factor),
        })
    }

    /// An infinite iterator over the samples at period `ts_s`, starting at t = 0.
    ///
    /// Creating it allocates once for composite signals; each sample is then computed
    /// without allocation. PRBS registers live in the iterator, so iterators are independent.
    ///
    /// # Errors
    /// [`Error::InvalidSamplePeriod`] unless `ts_s` is finite and > 0.
    pub fn iter(&self, ts_s: f64) -> Result<SignalIter> {
        check_ts(ts_s)?;
        Ok(SignalIter {
            cursor: Cursor::new(self, ts_s),
            ts_s,
        })
    }

    /// Writes the first `out.len()` samples at period `ts_s` into `out`, without allocating.
    /// The values are identical to those of [`Signal::iter`].
    ///
    /// # Errors
    /// [`Error::InvalidSamplePeriod`] unless `ts_s` is finite and > 0 (`out` is untouched).
    pub fn fill(&self, ts_s: f64, out: &mut [f64]) -> Result<()> {
        check_ts(ts_s)?;
        out.fill(0.0);
        self.accumulate(ts_s, 1.0, out);
        Ok(())
    }

    /// The [`sample_count`]`(duration_s, ts_s)` samples at times `0, ts_s, …`.
    ///
    /// # Errors
    /// As [`sample_count`]; [`Error::InvalidParameter`] (`"duration_s"`) also if the buffer
    /// cannot be allocated.
    pub fn sample(&self, ts_s: f64, duration_s: f64) -> Result<Vec<f64>> {
        let n = sample_count(duration_s, ts_s)?;
        let mut out = Vec::new();
        out.try_reserve_exact(n).map_err(|_| {
            Error::InvalidParameter(crate::InvalidParameter {
                name: "duration_s",
                value: duration_s,
                expected: "a duration whose samples fit in memory",
            })
        })?;
        out.resize(n, 0.0);
        self.fill(ts_s, &mut out)?;
        Ok(out)
    }

    /// Adds `scale × self` into `out`, sample 0 at `out[0]`.
    ///
    /// Each output element receives its terms in the same order and with the same products
    /// as [`Cursor::step`], which is what makes `fill` and `iter` bit-identical.
    fn accumulate(&self, ts_s: f64, scale: f64, out: &mut [f64]) {
        match &self.repr {
            Repr::Shape(shape) => {
                for (n, x) in out.iter_mut().enumerate() {
                    *x += scale * shape.value(n as f64 * ts_s, ts_s);
                }
            }
            Repr::Prbs(prbs) => {
                let mut state = prbs.start(ts_s);
                for x in out.iter_mut() {
                    *x += scale * state.next_value();
                }
            }
            Repr::Sum(terms) => {
                for term in terms {
                    term.accumulate(ts_s, scale, out);
                }
            }
            Repr::Scaled(inner, factor) => inner.accumulate(ts_s, scale * factor, out),
            Repr::Concat(pieces) => {
                let len = out.len() as u64;
                let mut start_s = 0.0;
                let mut start = boundary(start_s, ts_s);
                for (piece, duration_s) in pieces {
                    start_s += duration_s;
                    let end = boundary(start_s, ts_s);
                    // Both bounds are clamped to `out.len()`, so the casts are lossless.
                    let (a, b) = (start.min(len) as usize, end.min(len) as usize);
                    if a < b {
                        piece.accumulate(ts_s, scale, &mut out[a..b]);
                    }
                    start = end;
                }
            }
        }
    }
}

/// The running state of a signal being sampled: one node per signal node.
#[derive(Debug, Clone)]
enum Cursor {
    Shape {
        shape: Shape,
        /// Index of the next sample in the shape's own time.
        n: u64,
    },
    Prbs(PrbsState),
    Sum(Vec<Cursor>),
    Scaled(Box<Cursor>, f64),
    Concat {
        /// Each piece's cursor with its length in samples.
        pieces: Vec<(Cursor, u64)>,
        current: usize,
        /// Samples of the current piece already emitted.
        local: u64,
    },
}

impl Cursor {
    fn new(signal: &Signal, ts_s: f64) -> Cursor {
        match &signal.repr {
            Repr::Shape(shape) => Cursor::Shape {
                shape: *shape,
                n: 0,
            },
            Repr::Prbs(prbs) => Cursor::Prbs(prbs.start(ts_s)),
            Repr::Sum(terms) => Cursor::Sum(terms.iter().map(|t| Cursor::new(t, ts_s)).collect()),
            Repr::Scaled(inner, factor) => {
                Cursor::Scaled(Box::new(Cursor::new(inner, ts_s)), *factor)
            }
            Repr::Concat(pieces) => {
                let mut start_s = 0.0;
                let mut start = boundary(start_s, ts_s);
                let pieces = pieces
                    .iter()
                    .map(|(piece, duration_s)| {
                        start_s += duration_s;
                        let end = boundary(start_s, ts_s);
                        let len = end.saturating_sub(start);
                        start = end;
                        (Cursor::new(piece, ts_s), len)
                    })
                    .collect();
                Cursor::Concat {
                    pieces,
                    current: 0,
                    local: 0,
                }
            }
        }
    }

    /// Adds `scale ×` the current sample to `acc` and advances one sample.
    fn step(&mut self, ts_s: f64, scale: f64, acc: &mut f64) {
        match self {
            Cursor::Shape { shape, n } => {
                *acc += scale * shape.value(*n as f64 * ts_s, ts_s);
                *n = n.saturating_add(1);
            }
            Cursor::Prbs(state) => *acc += scale * state.next_value(),
            Cursor::Sum(terms) => {
                for term in terms {
                    term.step(ts_s, scale, acc);
                }
            }
            Cursor::Scaled(inner, factor) => inner.step(ts_s, scale * *factor, acc),
            Cursor::Concat {
                pieces,
                current,
                local,
            } => {
                // Skip finished (and zero-length) pieces; past the last one the signal is 0.
                while pieces.get(*current).is_some_and(|&(_, len)| *local >= len) {
                    *current += 1;
                    *local = 0;
                }
                if let Some((piece, _)) = pieces.get_mut(*current) {
                    piece.step(ts_s, scale, acc);
                    *local += 1;
                }
            }
        }
    }
}

/// An infinite iterator over the samples of a [`Signal`], from [`Signal::iter`].
///
/// It never returns `None`; take as many samples as needed, e.g. with
/// [`Iterator::take`].
#[derive(Debug, Clone)]
pub struct SignalIter {
    cursor: Cursor,
    ts_s: f64,
}

impl SignalIter {
    /// The sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }
}

impl Iterator for SignalIter {
    type Item = f64;

    #[inline]
    fn next(&mut self) -> Option<f64> {
        let mut acc = 0.0;
        self.cursor.step(self.ts_s, 1.0, &mut acc);
        Some(acc)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (usize::MAX, None)
    }
}

impl FusedIterator for SignalIter {}

/// The kinds accepted by the text parser, for error messages.
const KNOWN_KINDS: &str = "step, square, sine, sweep, logsweep, prbs, const";

fn parse_error(input: &str, reason: impl Into<String>) -> Error {
    Error::Parse {
        input: input.to_string(),
        reason: reason.into(),
    }
}

/// Parses one numeric field; `name` is the parameter it feeds.
fn number(token: &str, name: &str) -> Result<f64> {
    token
        .parse()
        .map_err(|_| parse_error(token, format!("{name} must be a number")))
}

/// Whether the `+` at byte `i` of `spec` joins two terms, rather than being the sign of a
/// number (`const:+1`) or of an exponent (`sine:1e+3:1`).
fn is_term_separator(spec: &str, i: usize) -> bool {
    let before = &spec.as_bytes()[..i];
    match before {
        [.., b':'] => false,
        [.., digit, b'e' | b'E'] if digit.is_ascii_digit() || *digit == b'.' => false,
        _ => true,
    }
}

/// Splits `spec` at the `+` signs that join terms.
fn split_terms(spec: &str) -> Vec<&str> {
    let mut terms = Vec::new();
    let mut start = 0;
    for (i, c) in spec.char_indices() {
        if c == '+' && is_term_separator(spec, i) {
            terms.push(&spec[start..i]);
            start = i + 1;
        }
    }
    terms.push(&spec[start..]);
    terms
}

/// Parses a single `KIND:VALUES` term.
fn parse_term(term: &str) -> Result<Signal> {
    let mut fields = term.split(':').map(str::trim);
    let kind = fields.next().unwrap_or_default();
    let values: Vec<&str> = fields.collect();
    // Checks the number of values against the forms a kind accepts.
    let arity = |allowed: &[usize], usage: &str| -> Result<()> {
        if allowed.contains(&values.len()) {
            Ok(())
        } else {
            Err(parse_error(
                term,
                format!("expected {usage}, got {} value(s)", values.len()),
            ))
        }
    };
    let num = |i: usize, name: &str| number(values[i], name);
    match kind.to_ascii_lowercase().as_str() {
        "step" => {
            arity(&[1, 2], "step:A or step:A:T0")?;
            let start_s = if values.len() == 2 {
                num(1, "start_s")?
            } else {
                0.0
            };
            Signal::step(num(0, "amplitude")?, start_s)
        }
        "square" => {
            arity(&[2, 3], "square:F:A or square:F:A:DUTY")?;
            let duty = if values.len() == 3 {
                num(2, "duty")?
            } else {
                0.5
            };
            Signal::square_with_duty(num(0, "frequency_hz")?, num(1, "amplitude")?, duty)
        }
        "sine" => {
            arity(&[2, 3], "sine:F:A or sine:F:A:PHASE")?;
            let phase_rad = if values.len() == 3 {
                num(2, "phase_rad")?
            } else {
                0.0
            };
            Signal::sine(num(0, "frequency_hz")?, num(1, "amplitude")?, phase_rad)
        }
        "sweep" | "logsweep" => {
            arity(&[4], &format!("{kind}:F0:F1:T:A"))?;
            let (f0, f1) = (num(0, "f0_hz")?, num(1, "f1_hz")?);
            let (duration_s, amplitude) = (num(2, "duration_s")?, num(3, "amplitude")?);
            if kind.eq_ignore_ascii_case("sweep") {
                Signal::linear_sweep(f0, f1, duration_s, amplitude)
            } else {
                Signal::log_sweep(f0, f1, duration_s, amplitude)
            }
        }
        "prbs" => {
            arity(&[3], "prbs:BITS:A:BIT_PERIOD_S")?;
            let bits = values[0].parse().map_err(|_| {
                parse_error(values[0], "register_bits must be a whole number in 2..=32")
            })?;
            Signal::prbs(bits, num(1, "amplitude")?, num(2, "bit_period_s")?, 1)
        }
        "const" => {
            arity(&[1], "const:A")?;
            Signal::constant(num(0, "value")?)
        }
        _ => Err(parse_error(
            kind,
            format!("unknown signal kind; expected one of {KNOWN_KINDS}"),
        )),
    }
}

/// Parses a command-line signal spec: colon-separated terms, joined with `+` to sum them.
///
/// | spec | signal |
/// |:-----|:-------|
/// | `step:A`, `step:A:T0` | [`Signal::step`] of `A` at `T0` s (default 0) |
/// | `square:F:A`, `square:F:A:DUTY` | [`Signal::square_with_duty`] (duty default 0.5) |
/// | `sine:F:A`, `sine:F:A:PHASE` | [`Signal::sine`] (phase in rad, default 0) |
/// | `sweep:F0:F1:T:A` | [`Signal::linear_sweep`] |
/// | `logsweep:F0:F1:T:A` | [`Signal::log_sweep`] |
/// | `prbs:BITS:A:BIT_PERIOD_S` | [`Signal::prbs`] with seed 1 |
/// | `const:A` | [`Signal::constant`] |
///
/// Kinds are case-insensitive and whitespace around fields and `+` is ignored, e.g.
/// `"sine:1:0.5 + const:0.2"`. A `+` right after `:` or in an exponent (`1e+3`) is part of
/// the number.
///
/// # Errors
/// [`Error::Parse`] naming the offending token: an empty spec or term, an unknown kind
/// (listing the known ones), a wrong number of values, or a value that is not a number.
/// Numbers that parse but are out of range give the constructor's
/// [`Error::InvalidParameter`].
impl FromStr for Signal {
    type Err = Error;

    fn from_str(spec: &str) -> Result<Signal> {
        if spec.trim().is_empty() {
            return Err(parse_error(
                spec,
                "empty signal spec; expected KIND:VALUES, e.g. \"sine:1:0.5+const:0.2\"",
            ));
        }
        let mut sum: Option<Signal> = None;
        for term in split_terms(spec) {
            let term = term.trim();
            if term.is_empty() {
                return Err(parse_error(
                    spec,
                    "empty term; expected KIND:VALUES terms joined by '+'",
                ));
            }
            let signal = parse_term(term)?;
            sum = Some(match sum {
                Some(acc) => acc.plus(signal),
                None => signal,
            });
        }
        // Not reachable (a nonblank spec has a term), but an error beats a panic.
        sum.ok_or_else(|| parse_error(spec, "no terms"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::{assert_abs_diff_eq, assert_relative_eq};

    const TS: f64 = 0.01;

    fn first(signal: &Signal, ts_s: f64, n: usize) -> Vec<f64> {
        signal.iter(ts_s).unwrap().take(n).collect()
    }

    fn shape_of(signal: &Signal) -> Shape {
        match signal.repr {
            Repr::Shape(shape) => shape,
            _ => panic!("not a shape: {signal:?}"),
        }
    }

    fn assert_invalid(result: Result<Signal>, param: &str) {
        match result {
            Err(Error::InvalidParameter(crate::InvalidParameter { name, .. })) => {
                assert_eq!(name, param)
            }
            other => panic!("expected InvalidParameter({param}), got {other:?}"),
        }
    }

    fn assert_parse_error(spec: &str, token: &str, reason_contains: &str) {
        match spec.parse::<Signal>() {
            Err(Error::Parse { input, reason }) => {
                assert_eq!(input, token, "spec {spec:?}");
                assert!(
                    reason.contains(reason_contains),
                    "spec {spec:?}: reason {reason:?} lacks {reason_contains:?}"
                );
            }
            other => panic!("spec {spec:?}: expected Parse error, got {other:?}"),
        }
    }

    /// Period of the register's state sequence from `seed`, walking at most `limit` steps.
    fn register_period(bits: u32, seed: u32, limit: u64) -> u64 {
        let Repr::Prbs(prbs) = Signal::prbs(bits, 1.0, 1.0, seed).unwrap().repr else {
            panic!("not a PRBS");
        };
        let mut state = prbs.start(1.0);
        for steps in 1..=limit {
            state.reg = PrbsState::shift(state.reg, state.mask, state.top);
            if state.reg == seed {
                return steps;
            }
        }
        0
    }

    #[test]
    fn step_values() {
        let s = Signal::step(2.0, 0.3).unwrap();
        assert_eq!(first(&s, 0.1, 6), [0.0, 0.0, 0.0, 2.0, 2.0, 2.0]);
        let at_zero = first(&Signal::step(-1.5, 0.0).unwrap(), TS, 3);
        assert_eq!(at_zero, [-1.5; 3]);
        // 3 × 0.3 = 0.8999999999999999 < 0.9: the edge tolerance keeps the step at n = 3.
        let rounded = first(&Signal::step(1.0, 0.9).unwrap(), 0.3, 5);
        assert_eq!(rounded, [0.0, 0.0, 0.0, 1.0, 1.0]);
        // Between samples, the step shows at the next one.
        let between = first(&Signal::step(1.0, 0.25).unwrap(), 0.1, 4);
        assert_eq!(between, [0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn square_values() {
        let s = Signal::square(1.0, 2.0).unwrap();
        let u = first(&s, 0.1, 21);
        for (n, &x) in u.iter().enumerate() {
            let expected = if n % 10 < 5 { 2.0 } else { -2.0 };
            assert_abs_diff_eq!(x, expected);
        }
        let d = Signal::square_with_duty(2.0, 1.0, 0.25).unwrap();
        let u = first(&d, 0.05, 20);
        // Period 0.5 s = 10 samples, the first 2.5 of them high.
        for (n, &x) in u.iter().enumerate() {
            let expected = if n % 10 < 3 { 1.0 } else { -1.0 };
            assert_abs_diff_eq!(x, expected);
        }
    }

    #[test]
    fn square_is_symmetric_about_zero() {
        let u = Signal::square(3.0, 0.7).unwrap().sample(1e-3, 1.0).unwrap();
        let mean = u.iter().sum::<f64>() / u.len() as f64;
        assert_abs_diff_eq!(mean, 0.0, epsilon = 1e-12);
        assert!(u.iter().all(|&x| (x.abs() - 0.7).abs() < 1e-15));
    }

    #[test]
    fn sine_values() {
        let s = Signal::sine(1.0, 3.0, 0.0).unwrap();
        let u = s.sample(TS, 1.0).unwrap();
        assert_abs_diff_eq!(u[0], 0.0);
        assert_relative_eq!(u[25], 3.0, epsilon = 1e-12);
        assert_abs_diff_eq!(u[50], 0.0, epsilon = 1e-12);
        assert_relative_eq!(u[75], -3.0, epsilon = 1e-12);
        let c = Signal::sine(2.0, 1.0, std::f64::consts::FRAC_PI_2).unwrap();
        let u = c.sample(TS, 0.5).unwrap();
        assert_relative_eq!(u[0], 1.0, epsilon = 1e-12);
        assert_relative_eq!(u[25], -1.0, epsilon = 1e-12);
        for (n, &x) in u.iter().enumerate() {
            let t = n as f64 * TS;
            assert_abs_diff_eq!(x, (TAU * 2.0 * t).cos(), epsilon = 1e-12);
        }
    }

    #[test]
    fn sine_at_zero_hz_is_constant() {
        let u = Signal::sine(0.0, 2.0, 0.5)
            .unwrap()
            .sample(TS, 1.0)
            .unwrap();
        for &x in &u {
            assert_relative_eq!(x, 2.0 * 0.5_f64.sin(), epsilon = 1e-15);
        }
    }

    #[test]
    fn linear_sweep_values_and_end() {
        let s = Signal::linear_sweep(1.0, 5.0, 2.0, 0.5).unwrap();
        let u = s.sample(TS, 3.0).unwrap();
        for (n, &x) in u.iter().enumerate().take(200) {
            let t = n as f64 * TS;
            let phase = TAU * (t + 4.0 * t * t / 4.0);
            assert_abs_diff_eq!(x, 0.5 * phase.sin(), epsilon = 1e-12);
        }
        // Zero from t = T on, including the sample at exactly T.
        assert!(u[200..].iter().all(|&x| x.abs() < 1e-15));
    }

    #[test]
    fn linear_sweep_instantaneous_frequency() {
        let (f0, f1, duration) = (0.5, 20.0, 4.0);
        let shape = shape_of(&Signal::linear_sweep(f0, f1, duration, 1.0).unwrap());
        let h = 1e-6;
        for t in [0.0, 0.5, 1.0, 2.0, 3.9] {
            let f = (shape.sweep_phase(t + h) - shape.sweep_phase(t - h)) / (2.0 * h) / TAU;
            assert_relative_eq!(f, f0 + (f1 - f0) * t / duration, max_relative = 1e-6);
        }
        // Downward sweeps are fine too.
        let down = shape_of(&Signal::linear_sweep(10.0, 0.0, 1.0, 1.0).unwrap());
        let f = (down.sweep_phase(0.5 + h) - down.sweep_phase(0.5 - h)) / (2.0 * h) / TAU;
        assert_relative_eq!(f, 5.0, max_relative = 1e-6);
    }

    #[test]
    fn log_sweep_values_and_instantaneous_frequency() {
        let (f0, f1, duration) = (0.1, 10.0, 5.0);
        let s = Signal::log_sweep(f0, f1, duration, 2.0).unwrap();
        let shape = shape_of(&s);
        let h = 1e-6;
        for t in [0.0, 1.0, 2.5, 4.9] {
            let f = (shape.sweep_phase(t + h) - shape.sweep_phase(t - h)) / (2.0 * h) / TAU;
            assert_relative_eq!(f, f0 * (f1 / f0).powf(t / duration), max_relative = 1e-6);
        }
        let u = s.sample(TS, 6.0).unwrap();
        let k = (f1 / f0).ln();
        for (n, &x) in u.iter().enumerate().take(500) {
            let t = n as f64 * TS;
            let phase = TAU * f0 * duration / k * ((t * k / duration).exp() - 1.0);
            assert_abs_diff_eq!(x, 2.0 * phase.sin(), epsilon = 1e-9);
        }
        assert!(u[500..].iter().all(|&x| x.abs() < 1e-15));
    }

    #[test]
    fn log_sweep_with_equal_frequencies_is_a_sine() {
        let sweep = Signal::log_sweep(3.0, 3.0, 1.0, 1.0).unwrap();
        let sine = Signal::sine(3.0, 1.0, 0.0).unwrap();
        let (a, b) = (
            sweep.sample(TS, 1.0).unwrap(),
            sine.sample(TS, 1.0).unwrap(),
        );
        for (x, y) in a.iter().zip(&b) {
            assert_abs_diff_eq!(x, y, epsilon = 1e-12);
        }
    }

    #[test]
    fn prbs_period_and_balance() {
        for bits in [3, 7, 10] {
            let period = (1usize << bits) - 1;
            // Bit period = sample period: one sample per bit.
            let u = first(&Signal::prbs(bits, 0.5, TS, 1).unwrap(), TS, 2 * period);
            assert!(u.iter().all(|&x| (x.abs() - 0.5).abs() < 1e-15));
            assert_eq!(&u[..period], &u[period..], "bits {bits}");
            let ones = u[..period].iter().filter(|&&x| x > 0.0).count();
            assert_eq!(ones, 1 << (bits - 1), "bits {bits}");
            // No shorter period: the period of an m-sequence has no proper divisor that works.
            for d in (1..period).filter(|&d| period.is_multiple_of(d)) {
                assert_ne!(&u[..period - d], &u[d..period], "bits {bits}, period {d}");
            }
        }
    }

    #[test]
    fn prbs_register_periods_up_to_20_bits() {
        for bits in PRBS_MIN_BITS..=20 {
            let full = (1u64 << bits) - 1;
            assert_eq!(register_period(bits, 1, full), full, "bits {bits}");
        }
    }

    /// Every table entry up to 32 bits; ~2·10¹⁰ register steps, so run it in release mode:
    /// `cargo test --release -p ipmc-plant --lib -- --ignored prbs_register_periods_all`.
    #[test]
    #[ignore]
    fn prbs_register_periods_all() {
        for bits in PRBS_MIN_BITS..=PRBS_MAX_BITS {
            let full = (1u64 << bits) - 1;
            assert_eq!(register_period(bits, 1, full), full, "bits {bits}");
        }
    }

    #[test]
    fn prbs_taps_table() {
        for bits in PRBS_MIN_BITS..=PRBS_MAX_BITS {
            let taps = prbs_taps(bits).unwrap();
            assert_eq!(taps[0], bits);
            assert!(taps.windows(2).all(|w| w[0] > w[1] && w[1] >= 1));
        }
        assert_eq!(prbs_taps(1), None);
        assert_eq!(prbs_taps(33), None);
        assert_eq!(prbs_taps(0), None);
    }

    #[test]
    fn prbs_bit_hold_and_seed() {
        // 25 ms bits at 10 ms sampling: round(2.5) = 3 samples per bit.
        let held = first(&Signal::prbs(5, 1.0, 0.025, 1).unwrap(), TS, 93);
        let bits = first(&Signal::prbs(5, 1.0, TS, 1).unwrap(), TS, 31);
        for (n, &x) in held.iter().enumerate() {
            assert_abs_diff_eq!(x, bits[n / 3]);
        }
        // Bits shorter than a sample still last one sample.
        let fast = first(&Signal::prbs(5, 1.0, 1e-6, 1).unwrap(), TS, 31);
        assert_eq!(fast, bits);
        // The seed is the initial register: its low bit is the first output.
        let seeded = first(&Signal::prbs(5, 1.0, TS, 0b10110).unwrap(), TS, 1);
        assert_abs_diff_eq!(seeded[0], -1.0);
        let seeded = first(&Signal::prbs(32, 1.0, TS, u32::MAX).unwrap(), TS, 1);
        assert_abs_diff_eq!(seeded[0], 1.0);
    }

    #[test]
    fn prbs_iterators_are_independent() {
        let s = Signal::prbs(7, 1.0, TS, 3).unwrap();
        let reference = s.sample(TS, 0.2).unwrap();
        let mut a = s.iter(TS).unwrap();
        let head: Vec<f64> = a.by_ref().take(10).collect();
        // A second iterator starts from the seed, whatever the first has consumed...
        assert_eq!(first(&s, TS, 20), reference);
        // ...and the first carries on where it stopped.
        let tail: Vec<f64> = a.take(10).collect();
        assert_eq!([head, tail].concat(), reference);
    }

    #[test]
    fn constant_offset_scaled_plus() {
        let c = Signal::constant(0.25).unwrap();
        assert_eq!(first(&c, TS, 3), [0.25; 3]);
        let s = Signal::step(1.0, 0.02).unwrap().offset(0.5).unwrap();
        let u = first(&s.scaled(-2.0).unwrap(), TS, 4);
        assert_eq!(u, [-1.0, -1.0, -3.0, -3.0]);
        let sum = Signal::sine(1.0, 1.0, 0.0)
            .unwrap()
            .plus(Signal::square(1.0, 1.0).unwrap());
        let u = sum.sample(TS, 1.0).unwrap();
        assert_relative_eq!(u[25], 2.0, epsilon = 1e-12);
        assert_relative_eq!(u[75], -2.0, epsilon = 1e-12);
        // Sums flatten, whichever side is the sum.
        let a = Signal::constant(1.0).unwrap();
        let nested = a.clone().plus(a.clone().plus(a.clone()));
        assert!(matches!(&nested.repr, Repr::Sum(terms) if terms.len() == 3));
        assert_abs_diff_eq!(first(&nested, TS, 1)[0], 3.0);
    }

    #[test]
    fn concat_timing() {
        let s = Signal::concat(vec![
            (Signal::constant(1.0).unwrap(), 0.03),
            (Signal::step(2.0, 0.02).unwrap(), 0.05),
            (Signal::sine(5.0, 1.0, 0.0).unwrap(), 0.1),
        ])
        .unwrap();
        let u = first(&s, TS, 25);
        assert_eq!(&u[..3], &[1.0; 3]);
        // The step's own time starts at 0 when its piece does (sample 3).
        assert_eq!(&u[3..8], &[0.0, 0.0, 2.0, 2.0, 2.0]);
        // So does the sine's: it starts at sin(0) at sample 8.
        for (m, &x) in u[8..18].iter().enumerate() {
            assert_abs_diff_eq!(x, (TAU * 5.0 * m as f64 * TS).sin(), epsilon = 1e-12);
        }
        // After the last piece, 0.
        assert!(u[18..].iter().all(|&x| x.abs() < 1e-15));
    }

    #[test]
    fn concat_restarts_prbs_and_rounds_boundaries() {
        let p = Signal::prbs(4, 1.0, TS, 1).unwrap();
        // 0.044 s → 4 samples, then the boundary at 0.088 s → sample 9 (5 samples).
        let s = Signal::concat(vec![(p.clone(), 0.044), (p.clone(), 0.044)]).unwrap();
        let u = first(&s, TS, 12);
        let fresh = first(&p, TS, 5);
        assert_eq!(&u[..4], &fresh[..4]);
        assert_eq!(&u[4..9], &fresh[..]);
        assert_eq!(&u[9..], &[0.0; 3]);
        // Zero-length pieces are skipped.
        let z = Signal::concat(vec![
            (Signal::constant(5.0).unwrap(), 0.0),
            (p.clone(), 0.02),
        ])
        .unwrap();
        assert_eq!(first(&z, TS, 3), [fresh[0], fresh[1], 0.0]);
    }

    #[test]
    fn iter_fill_and_sample_agree() {
        let piece = Signal::prbs(6, 0.3, 0.03, 5)
            .unwrap()
            .plus(Signal::log_sweep(0.5, 8.0, 1.5, 0.2).unwrap())
            .scaled(1.7)
            .unwrap();
        let s = Signal::concat(vec![
            (Signal::square_with_duty(2.0, 1.0, 0.3).unwrap(), 0.5),
            (piece, 2.0),
            (Signal::linear_sweep(1.0, 3.0, 1.0, 1.0).unwrap(), 1.0),
        ])
        .unwrap()
        .plus(Signal::sine(0.7, 0.1, 0.2).unwrap())
        .offset(-0.05)
        .unwrap()
        .scaled(0.9)
        .unwrap();
        let n = sample_count(4.0, 1e-3).unwrap();
        let from_iter: Vec<f64> = s.iter(1e-3).unwrap().take(n).collect();
        let mut from_fill = vec![f64::NAN; n];
        s.fill(1e-3, &mut from_fill).unwrap();
        let from_sample = s.sample(1e-3, 4.0).unwrap();
        // Same operations in the same order: bit-identical, not just close.
        assert_eq!(from_iter, from_fill);
        assert_eq!(from_iter, from_sample);
        assert!(from_iter.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn sample_count_rounds() {
        assert_eq!(sample_count(1.0, 0.01).unwrap(), 100);
        assert_eq!(sample_count(0.0, 0.01).unwrap(), 0);
        assert_eq!(sample_count(0.026, 0.01).unwrap(), 3);
        assert_eq!(sample_count(0.024, 0.01).unwrap(), 2);
        assert!(
            Signal::constant(1.0)
                .unwrap()
                .sample(0.1, 0.0)
                .unwrap()
                .is_empty()
        );
        for bad in [-1.0, f64::NAN, f64::INFINITY, 1e300] {
            assert!(matches!(
                sample_count(bad, 1e-3),
                Err(Error::InvalidParameter(crate::InvalidParameter {
                    name: "duration_s",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn parse_round_trips() {
        let cases: Vec<(&str, Signal)> = vec![
            ("step:1.5", Signal::step(1.5, 0.0).unwrap()),
            ("step:-2:0.5", Signal::step(-2.0, 0.5).unwrap()),
            ("square:2:1", Signal::square(2.0, 1.0).unwrap()),
            (
                "square:2:1:0.25",
                Signal::square_with_duty(2.0, 1.0, 0.25).unwrap(),
            ),
            ("sine:1:0.5", Signal::sine(1.0, 0.5, 0.0).unwrap()),
            ("sine:0:1:-0.25", Signal::sine(0.0, 1.0, -0.25).unwrap()),
            (
                "sweep:0.1:10:5:2",
                Signal::linear_sweep(0.1, 10.0, 5.0, 2.0).unwrap(),
            ),
            (
                "logsweep:0.1:10:5:2",
                Signal::log_sweep(0.1, 10.0, 5.0, 2.0).unwrap(),
            ),
            ("prbs:7:1:0.05", Signal::prbs(7, 1.0, 0.05, 1).unwrap()),
            ("const:0.2", Signal::constant(0.2).unwrap()),
            ("const:+0.2", Signal::constant(0.2).unwrap()),
            ("sine:1e+3:1", Signal::sine(1e3, 1.0, 0.0).unwrap()),
            (
                "sine:1:0.5+const:0.2",
                Signal::sine(1.0, 0.5, 0.0).unwrap().offset(0.2).unwrap(),
            ),
            (
                " SINE : 1 : 0.5 + const:1.5E+0 + step:1:2 ",
                Signal::sine(1.0, 0.5, 0.0)
                    .unwrap()
                    .plus(Signal::constant(1.5).unwrap())
                    .plus(Signal::step(1.0, 2.0).unwrap()),
            ),
        ];
        for (spec, expected) in cases {
            let parsed: Signal = spec.parse().unwrap_or_else(|e| panic!("{spec:?}: {e}"));
            assert_eq!(parsed, expected, "spec {spec:?}");
        }
    }

    #[test]
    fn negative_frequency_is_rejected() {
        assert_invalid(Signal::sine(-1.0, 1.0, 0.0), "frequency_hz");
        assert_invalid(Signal::square(-1.0, 1.0), "frequency_hz");
        assert_invalid(Signal::linear_sweep(-1.0, 1.0, 1.0, 1.0), "f0_hz");
        assert_invalid(Signal::linear_sweep(1.0, -1.0, 1.0, 1.0), "f1_hz");
        assert_invalid(Signal::log_sweep(1.0, -1.0, 1.0, 1.0), "f1_hz");
        assert_invalid("sine:-2:1".parse(), "frequency_hz");
    }

    #[test]
    fn nan_frequency_is_rejected() {
        assert_invalid(Signal::sine(f64::NAN, 1.0, 0.0), "frequency_hz");
        assert_invalid(Signal::square(f64::INFINITY, 1.0), "frequency_hz");
    }

    #[test]
    fn zero_frequency_square_and_log_sweep_are_rejected() {
        assert_invalid(Signal::square(0.0, 1.0), "frequency_hz");
        assert_invalid(Signal::log_sweep(0.0, 10.0, 1.0, 1.0), "f0_hz");
    }

    #[test]
    fn nan_amplitude_is_rejected() {
        assert_invalid(Signal::step(f64::NAN, 0.0), "amplitude");
        assert_invalid(Signal::square(1.0, f64::NAN), "amplitude");
        assert_invalid(Signal::sine(1.0, f64::NAN, 0.0), "amplitude");
        assert_invalid(Signal::linear_sweep(1.0, 2.0, 1.0, f64::NAN), "amplitude");
        assert_invalid(Signal::log_sweep(1.0, 2.0, 1.0, f64::INFINITY), "amplitude");
        assert_invalid(Signal::prbs(7, f64::NAN, 0.1, 1), "amplitude");
        assert_invalid(Signal::constant(f64::NAN), "value");
        assert_invalid(Signal::constant(1.0).unwrap().offset(f64::NAN), "value");
        assert_invalid(Signal::constant(1.0).unwrap().scaled(f64::NAN), "factor");
        assert_invalid("const:nan".parse(), "value");
    }

    #[test]
    fn non_finite_phase_is_rejected() {
        assert_invalid(Signal::sine(1.0, 1.0, f64::INFINITY), "phase_rad");
    }

    #[test]
    fn duty_zero_and_one_are_rejected() {
        assert_invalid(Signal::square_with_duty(1.0, 1.0, 0.0), "duty");
        assert_invalid(Signal::square_with_duty(1.0, 1.0, 1.0), "duty");
        assert_invalid(Signal::square_with_duty(1.0, 1.0, f64::NAN), "duty");
        assert_invalid("square:1:1:1".parse(), "duty");
    }

    #[test]
    fn bad_times_are_rejected() {
        assert_invalid(Signal::step(1.0, -0.1), "start_s");
        assert_invalid(Signal::linear_sweep(1.0, 2.0, 0.0, 1.0), "duration_s");
        assert_invalid(Signal::log_sweep(1.0, 2.0, f64::NAN, 1.0), "duration_s");
        assert_invalid(Signal::prbs(7, 1.0, 0.0, 1), "bit_period_s");
        let c = Signal::constant(1.0).unwrap();
        assert_invalid(Signal::concat(vec![(c.clone(), -1.0)]), "duration_s");
        assert_invalid(Signal::concat(vec![(c, f64::INFINITY)]), "duration_s");
    }

    #[test]
    fn non_positive_sample_period_is_rejected() {
        let s = Signal::sine(1.0, 1.0, 0.0).unwrap();
        for ts in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            assert!(matches!(s.iter(ts), Err(Error::InvalidSamplePeriod { .. })));
            let mut buf = [7.0; 4];
            assert!(matches!(
                s.fill(ts, &mut buf),
                Err(Error::InvalidSamplePeriod { .. })
            ));
            assert!(
                buf.iter().all(|&x| x.to_bits() == 7.0_f64.to_bits()),
                "fill must not touch the buffer on error"
            );
            assert!(matches!(
                s.sample(ts, 1.0),
                Err(Error::InvalidSamplePeriod { .. })
            ));
            assert!(matches!(
                sample_count(1.0, ts),
                Err(Error::InvalidSamplePeriod { .. })
            ));
        }
    }

    #[test]
    fn register_length_1_and_33_are_rejected() {
        assert_invalid(Signal::prbs(1, 1.0, 0.1, 1), "register_bits");
        assert_invalid(Signal::prbs(33, 1.0, 0.1, 1), "register_bits");
        assert_invalid(Signal::prbs(0, 1.0, 0.1, 1), "register_bits");
        assert_invalid("prbs:33:1:0.1".parse(), "register_bits");
    }

    #[test]
    fn bad_seed_is_rejected() {
        assert_invalid(Signal::prbs(7, 1.0, 0.1, 0), "seed");
        assert_invalid(Signal::prbs(7, 1.0, 0.1, 128), "seed");
        assert!(Signal::prbs(7, 1.0, 0.1, 127).is_ok());
    }

    #[test]
    fn empty_concat_is_rejected() {
        assert!(matches!(
            Signal::concat(Vec::new()),
            Err(Error::Empty {
                what: "concat pieces"
            })
        ));
    }

    #[test]
    fn bad_spec_tokens_are_parse_errors() {
        assert_parse_error("square:x:1", "x", "frequency_hz must be a number");
        assert_parse_error("sine:1:abc", "abc", "amplitude must be a number");
        assert_parse_error("sine:1:1:ph", "ph", "phase_rad must be a number");
        assert_parse_error("step:1:soon", "soon", "start_s must be a number");
        assert_parse_error("sweep:1:2:x:1", "x", "duration_s must be a number");
        assert_parse_error(
            "prbs:7.5:1:0.1",
            "7.5",
            "register_bits must be a whole number",
        );
        assert_parse_error(
            "prbs:-3:1:0.1",
            "-3",
            "register_bits must be a whole number",
        );
        assert_parse_error("sine::1", "", "frequency_hz must be a number");
    }

    #[test]
    fn wrong_arity_is_a_parse_error() {
        assert_parse_error("sine:1", "sine:1", "sine:F:A or sine:F:A:PHASE");
        assert_parse_error("const", "const", "const:A");
        assert_parse_error("sweep:1:2:3", "sweep:1:2:3", "sweep:F0:F1:T:A");
        assert_parse_error("step:1:2:3", "step:1:2:3", "got 3 value(s)");
    }

    #[test]
    fn empty_spec_or_term_is_a_parse_error() {
        assert_parse_error("", "", "empty signal spec");
        assert_parse_error("   ", "   ", "empty signal spec");
        assert_parse_error("sine:1:1+", "sine:1:1+", "empty term");
        assert_parse_error("+const:1", "+const:1", "empty term");
        assert_parse_error("const:1++const:2", "const:1++const:2", "empty term");
    }

    #[test]
    fn unknown_kind_is_a_parse_error() {
        assert_parse_error("triangle:1:1", "triangle", "unknown signal kind");
        assert_parse_error("sine:1:1+noise:1", "noise", KNOWN_KINDS);
    }
}
