//! Closed-loop metrics: the hold time ([`hold_time`]) and the usual figures of a step
//! response ([`summarize`]).
//!
//! # Hold time
//! The paper: "The output value remains at a constant value up to 12.3 s" before the voltage
//! saturates. Made precise: the output (the tip, mm) has *settled* once it has been inside a
//! band around the reference — default ±2 % of `|r|` ([`Band::PAPER`]) — continuously for at
//! least [`DEFAULT_DWELL_S`] = 1 s; the *hold time* is the instant, after settling, at which it
//! first leaves the band. Reported beside it: the instant the command first reaches the limit.
//! Times are from the start of the run, as the paper's figures read.

use crate::Result;
use crate::closed_loop::Trace;
use ipmc_plant::InvalidParameter;

/// The hold band: how far from the reference the output (mm) may be and still count
/// as held. The one band type of every API — the metrics here, the bound
/// ([`crate::bound::HoldProblemBuilder::band`]), the MPC ([`crate::mpc::MpcBuilder::band`])
/// and the CLI's `--band` — given either relative to the reference or in millimetres; its unit
/// is named where it is made and where it is read ([`Band::half_width_mm`]).
///
/// ```
/// use ipmc_control::metrics::Band;
/// assert_eq!(Band::default(), Band::PAPER); // ±2 % of |r|
/// assert!((Band::percent(2.0)?.half_width_mm(5.0) - 0.1).abs() < 1e-15);
/// assert!((Band::mm(0.1)?.half_width_mm(-7.0) - 0.1).abs() < 1e-15);
/// assert!(Band::percent(-1.0).is_err() && Band::mm(f64::NAN).is_err());
/// # Ok::<(), ipmc_control::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band(Width);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Width {
    /// A fraction of |r|.
    OfReference(f64),
    /// Millimetres.
    Mm(f64),
}

impl Band {
    /// The paper's band, ±2 % of |r|.
    pub const PAPER: Self = Self(Width::OfReference(0.02));

    /// ±`percent` % of |r|.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming `band_percent` unless finite and > 0.
    pub fn percent(percent: f64) -> Result<Self> {
        InvalidParameter::check("band_percent", percent, "a finite value > 0 (%)", |v| {
            v > 0.0
        })?;
        Ok(Self(Width::OfReference(percent / 100.0)))
    }

    /// ±`fraction`·|r|.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming `band_fraction` unless finite and > 0.
    pub fn fraction(fraction: f64) -> Result<Self> {
        InvalidParameter::check("band_fraction", fraction, "a finite value > 0", |v| v > 0.0)?;
        Ok(Self(Width::OfReference(fraction)))
    }

    /// ±`half_width_mm` whatever the reference.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming `band_mm` unless finite and > 0.
    pub fn mm(half_width_mm: f64) -> Result<Self> {
        InvalidParameter::check("band_mm", half_width_mm, "a finite value > 0 (mm)", |v| {
            v > 0.0
        })?;
        Ok(Self(Width::Mm(half_width_mm)))
    }

    /// The half-width in mm around the reference `r_mm`.
    #[inline]
    pub fn half_width_mm(&self, r_mm: f64) -> f64 {
        match self.0 {
            Width::OfReference(f) => f * r_mm.abs(),
            Width::Mm(mm) => mm,
        }
    }

    /// The half-width in mm, for a band given in mm (`None` for one relative to |r|).
    pub fn absolute_mm(&self) -> Option<f64> {
        match self.0 {
            Width::OfReference(_) => None,
            Width::Mm(mm) => Some(mm),
        }
    }
}

impl Default for Band {
    /// [`Band::PAPER`].
    fn default() -> Self {
        Self::PAPER
    }
}

impl std::fmt::Display for Band {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Width::OfReference(x) => write!(f, "±{} %", ipmc_plant::Num(100.0 * x)),
            Width::Mm(mm) => write!(f, "±{} mm", ipmc_plant::Num(mm)),
        }
    }
}

/// Default time the output must stay in the band to count as settled, in seconds.
pub const DEFAULT_DWELL_S: f64 = 1.0;

/// When the tip was held, and when the drive saturated.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct HoldTime {
    /// When the output entered the band for good (≥ dwell), or `None` if it never settled.
    pub settled_at_s: Option<f64>,
    /// When, after settling, it first left the band: the hold time. `None` if it never
    /// settled, or stayed in the band to the end of the run ([`HoldTime::held_to_end`]).
    pub hold_time_s: Option<f64>,
    /// True when it settled and never left the band before the run ended.
    pub held_to_end: bool,
    /// The first instant *after settling* that the command was at or beyond the limit (the
    /// saturation that ends a hold), if ever; without settling, the first instant overall.
    pub saturation_time_s: Option<f64>,
    /// The first instant the command was at or beyond the limit at all (e.g. during the
    /// initial transient), if ever.
    pub first_saturation_s: Option<f64>,
}

impl HoldTime {
    /// The hold in seconds, as one number: the hold time if the output left the band after
    /// settling, the whole run (`run_s`, its length in seconds) if it was held to the end, and
    /// 0 if it never settled.
    ///
    /// ```
    /// use ipmc_control::closed_loop::Trace;
    /// use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, hold_time};
    ///
    /// // 20 s at 10 ms on a 5 mm setpoint.
    /// let n = 2000;
    /// let run = |e: Vec<f64>| {
    ///     let trace = Trace::of_errors(0.01, vec![5.0; n], e, vec![false; n]);
    ///     hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S)
    /// };
    /// // Never in the band: 0.
    /// assert_eq!(run(vec![5.0; n]).seconds(20.0), 0.0);
    /// // On the setpoint throughout: held to the end, the whole run.
    /// let held = run(vec![0.0; n]);
    /// assert!(held.held_to_end);
    /// assert_eq!(held.seconds(20.0), 20.0);
    /// // In the band, then out from 12 s: the hold time.
    /// let left = run((0..n).map(|k| if k < 1200 { 0.0 } else { 1.0 }).collect());
    /// assert_eq!(left.seconds(20.0), left.hold_time_s.unwrap());
    /// assert!(left.seconds(20.0) > 11.0 && left.seconds(20.0) < 12.5);
    /// ```
    #[must_use]
    pub fn seconds(&self, run_s: f64) -> f64 {
        match (self.hold_time_s, self.held_to_end) {
            (Some(t), _) => t,
            (None, true) => run_s,
            (None, false) => 0.0,
        }
    }
}

/// The hold as the hold-time bound ([`crate::bound`]) counts it: the last instant the output is
/// within the `band` of the reference on every sample from the settling allowance `settle_s`
/// on (0 if it is out at that instant; the run's end if it never leaves). Use it to set a
/// controller beside the bound; [`hold_time`] is the paper-style measure.
pub fn held_in_band_s(trace: &Trace, band: Band, settle_s: f64) -> f64 {
    let k_s = (settle_s / trace.ts_s - 1e-9).ceil().max(0.0) as usize;
    match (k_s..trace.e.len()).find(|&k| trace.e[k].abs() > band.half_width_mm(trace.r[k])) {
        Some(k) if k > k_s => (k - 1) as f64 * trace.ts_s,
        Some(_) => 0.0,
        None => trace.e.len().saturating_sub(1) as f64 * trace.ts_s,
    }
}

/// The hold time of `trace` within `band` and a settling dwell of `dwell_s` seconds.
pub fn hold_time(trace: &Trace, band: Band, dwell_s: f64) -> HoldTime {
    let dwell = (dwell_s / trace.ts_s).ceil().max(1.0) as usize;
    let inside = |i: usize| trace.e[i].abs() <= band.half_width_mm(trace.r[i]);
    let mut run = 0;
    let mut settled_at = None;
    let mut left_at = None;
    for i in 0..trace.e.len() {
        match settled_at {
            None => {
                run = if inside(i) { run + 1 } else { 0 };
                if run >= dwell {
                    settled_at = Some(i + 1 - run);
                }
            }
            Some(_) => {
                if !inside(i) {
                    left_at = Some(i);
                    break;
                }
            }
        }
    }
    let t = |i: usize| i as f64 * trace.ts_s;
    let from = settled_at.unwrap_or(0);
    HoldTime {
        settled_at_s: settled_at.map(t),
        hold_time_s: left_at.map(t),
        held_to_end: settled_at.is_some() && left_at.is_none(),
        saturation_time_s: trace.saturated[from..]
            .iter()
            .position(|&s| s)
            .map(|i| t(from + i)),
        first_saturation_s: trace.saturated.iter().position(|&s| s).map(t),
    }
}

/// The usual figures of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Summary {
    /// Integral of |e| dt (mm·s).
    pub iae: f64,
    /// Integral of e² dt (mm²·s).
    pub ise: f64,
    /// Mean of e² (mm²): the paper's eq. (1) applied to the loop.
    pub mse: f64,
    /// Largest excursion of the output `y` beyond the final reference, in % of `|r|` (0 if none).
    pub overshoot_percent: f64,
    /// The last instant `|e|` was outside the band ([`Band::PAPER`]); `None` if it
    /// never settled before the end.
    pub settling_time_s: Option<f64>,
    /// Integral of u² dt (V²·s): the drive's effort.
    pub control_effort: f64,
    /// Largest |u| applied (V).
    pub peak_voltage_v: f64,
}

/// IAE, ISE, MSE, overshoot, settling time and control effort of `trace`.
pub fn summarize(trace: &Trace) -> Summary {
    let ts = trace.ts_s;
    let n = trace.e.len().max(1) as f64;
    let iae = trace.e.iter().map(|e| e.abs()).sum::<f64>() * ts;
    let ise = trace.e.iter().map(|e| e * e).sum::<f64>() * ts;
    let r_final = trace.r.last().copied().unwrap_or(0.0);
    let overshoot_percent = if r_final != 0.0 {
        trace
            .y
            .iter()
            .map(|y| (y - r_final) * r_final.signum())
            .fold(0.0, f64::max)
            / r_final.abs()
            * 100.0
    } else {
        0.0
    };
    let outside = trace
        .e
        .iter()
        .zip(&trace.r)
        .rposition(|(e, r)| e.abs() > Band::PAPER.half_width_mm(*r));
    let settling_time_s = match outside {
        Some(i) if i + 1 == trace.e.len() => None,
        Some(i) => Some((i + 1) as f64 * ts),
        None => Some(0.0),
    };
    Summary {
        iae,
        ise,
        mse: ise / ts / n,
        overshoot_percent,
        settling_time_s,
        control_effort: trace.u.iter().map(|u| u * u).sum::<f64>() * ts,
        peak_voltage_v: trace.u.iter().fold(0.0, |m, u| m.max(u.abs())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_in_band_counts_from_the_settling_instant() {
        let e = [3.0, 1.0, 0.05, 0.0, -0.08, 0.2, 0.0];
        let trace = Trace {
            ts_s: 0.5,
            t_s: (0..e.len()).map(|k| 0.5 * k as f64).collect(),
            r: vec![5.0; e.len()],
            y: vec![0.0; e.len()],
            e: e.to_vec(),
            u: vec![0.0; e.len()],
            saturated: vec![false; e.len()],
            ..Trace::default()
        };
        // In the band on samples 2..=4, out at 5: held until 4 × 0.5 s.
        approx::assert_abs_diff_eq!(held_in_band_s(&trace, Band::mm(0.1).unwrap(), 1.0), 2.0);
        // Out at the settling instant itself: no hold.
        assert_eq!(
            held_in_band_s(&trace, Band::mm(0.1).unwrap(), 0.5).to_bits(),
            0.0f64.to_bits()
        );
        // Never out after settling: the run's end.
        approx::assert_abs_diff_eq!(held_in_band_s(&trace, Band::mm(1.0).unwrap(), 0.5), 3.0);
    }
    use approx::assert_relative_eq;

    fn trace(e: Vec<f64>, u: Vec<f64>, limit: f64) -> Trace {
        let n = e.len();
        Trace {
            ts_s: 0.1,
            t_s: (0..n).map(|i| i as f64 * 0.1).collect(),
            r: vec![5.0; n],
            y: e.iter().map(|e| 5.0 - e).collect(),
            saturated: u.iter().map(|u: &f64| u.abs() >= limit).collect(),
            e,
            u,
            ..Trace::default()
        }
    }

    #[test]
    fn hold_time_is_the_first_exit_after_settling() {
        // 1 s outside, 3 s inside (settles at 1.0 s), then out at 4.0 s.
        let mut e = vec![1.0; 10];
        e.extend(vec![0.05; 30]);
        e.extend(vec![0.5; 10]);
        let u: Vec<f64> = (0..50).map(|i| i as f64 * 0.07).collect();
        let h = hold_time(&trace(e, u, 3.0), Band::PAPER, DEFAULT_DWELL_S);
        assert_relative_eq!(h.settled_at_s.unwrap(), 1.0);
        assert_relative_eq!(h.hold_time_s.unwrap(), 4.0);
        assert!(!h.held_to_end);
        // u = 0.07 i reaches 3 V at i = 43.
        assert_relative_eq!(h.saturation_time_s.unwrap(), 4.3, max_relative = 1e-12);
    }

    #[test]
    fn never_settling_and_holding_to_the_end() {
        let h = hold_time(&trace(vec![1.0; 50], vec![0.0; 50], 3.0), Band::PAPER, 1.0);
        assert_eq!(h.settled_at_s, None);
        assert_eq!(h.hold_time_s, None);
        assert!(!h.held_to_end);
        let h = hold_time(&trace(vec![0.0; 50], vec![0.0; 50], 3.0), Band::PAPER, 1.0);
        assert!(h.held_to_end);
        assert_eq!(h.hold_time_s, None);
        assert_eq!(h.saturation_time_s, None);
    }

    #[test]
    fn summary_figures() {
        // e = 1 for 1 s then 0: IAE = 1, ISE = 1, overshoot 0.
        let mut e = vec![1.0; 10];
        e.extend(vec![0.0; 10]);
        let s = summarize(&trace(e, vec![2.0; 20], 3.0));
        assert_relative_eq!(s.iae, 1.0, max_relative = 1e-12);
        assert_relative_eq!(s.ise, 1.0, max_relative = 1e-12);
        assert_relative_eq!(s.mse, 0.5, max_relative = 1e-12);
        assert_relative_eq!(s.overshoot_percent, 0.0);
        assert_relative_eq!(s.settling_time_s.unwrap(), 1.0, max_relative = 1e-12);
        assert_relative_eq!(s.control_effort, 8.0, max_relative = 1e-12);
        assert_relative_eq!(s.peak_voltage_v, 2.0);
        // An excursion to y = 5.5 is a 10 % overshoot.
        let s = summarize(&trace(vec![-0.5, 0.0, 0.0], vec![0.0; 3], 3.0));
        assert_relative_eq!(s.overshoot_percent, 10.0, max_relative = 1e-9);
    }
}
