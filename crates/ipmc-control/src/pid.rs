//! The paper's discrete PID (its Fig. 5), exactly, and the options a rig wants beyond it.
//!
//! [`Pid::paper`] is the paper's loop to the letter — the default, and what independent checks
//! compare against:
//!
//! ```text
//! e[n] = r[n] − y[n]                      (mm: the paper's α = 1000 is folded into the plant)
//! I[n] = I[n−1] + ts·e[n]
//! D[n] = (e[n] − e[n−1]) / ts,  D[0] = 0
//! u[n] = clamp(Kp·e[n] + Ki·I[n] + Kd·D[n], −3 V, +3 V)    (no anti-windup)
//! ```
//!
//! [`PidBuilder`] adds a first-order derivative filter, derivative on measurement,
//! anti-windup (clamping or back-calculation) and bumpless gain changes
//! ([`Pid::set_gains`]). A NaN measurement makes the controller hold its last (limited) output
//! without touching its state, and counts it ([`Pid::nan_measurements`]).
//!
//! ```
//! use ipmc_control::{Controller, pid::Pid};
//! let mut pid = Pid::paper(0.5, 20.0, 0.0, 1e-3)?;
//! // r = 1 mm, y = 0 mm: e = 1, I = 1e-3, u = 0.5 + 0.02.
//! assert!((pid.update(1.0, 0.0) - 0.52).abs() < 1e-12);
//! # Ok::<(), ipmc_control::Error>(())
//! ```

use ipmc_plant::{Limit, TransferFunction};

use crate::Result;
use crate::controller::Controller;
use ipmc_plant::InvalidParameter;

/// How the integrator is kept from winding up while the output is limited.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum AntiWindup {
    /// None: the paper's loop.
    #[default]
    None,
    /// Conditional integration: the integrator does not move when the output is at a limit and
    /// the error would push it further.
    Clamping,
    /// Back-calculation: the integrator is driven by `(u_limited − u)/tracking_time_s` as well.
    BackCalculation {
        /// Tracking time constant in seconds, > 0.
        tracking_time_s: f64,
    },
}

/// How far outside the unit circle (in |z|) a closed-loop pole may lie and count as marginal in
/// [`Pid::stabilizes`]: 1e-9, far above the rounding of a pole at z = 1 (measured ≤ 2e-12 on
/// the relaxing strips at 1 ms) and far below a real instability (a growth of at most
/// `e^(n·1e-9)` over n samples: 2 % over the longest run the CLI allows, 2·10⁷ samples).
pub const MARGINAL_POLE_TOLERANCE: f64 = 1e-9;

/// The PID's three gains, in the paper's units for a plant scaled to mm: V/mm, V/(mm·s) and
/// V·s/mm.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PidGains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain.
    pub kd: f64,
}

/// The PID gains for the paper's strip read by the laser at 1 kHz (its simulated step, Fig. 9,
/// and `ipmc run --feedback laser`): kp 0.010 V/mm, ki 3.16 V/(mm·s), kd 0.
///
/// The paper gives no values: "The optimization algorithm Taguchi is used to determine the
/// parameter values Kp, Ki, and Kd, \[18\]" (`paper.md`, section on the discrete PID, Fig. 5).
/// These are what `ipmc reproduce`'s Taguchi tune found for the relaxing strip at 1 kHz with τr
/// calibrated to 4.651 s (the reproduction now calibrates 4.610 s and tunes other gains of the
/// same hold: its stability test no longer refuses the strip's marginal z = 1 mode, see
/// [`Pid::stabilizes`]); they hold for 12.34 s, against the paper's "The output value remains at a constant value up to
/// 12.3 s" (Fig. 9). Listed in `ASSUMPTIONS.md` ("PID gains of `ipmc run`").
pub const LASER_GAINS: PidGains = PidGains {
    kp: 0.010,
    ki: 3.16,
    kd: 0.0,
};

/// The PID gains for the paper's strip filmed at 60 fps, the reading one frame late (its
/// camera experiment, Fig. 16, and `ipmc run --feedback camera`): kp 0.013 V/mm,
/// ki 3.53 V/(mm·s), kd 0.0008 V·s/mm.
///
/// The paper gives no values: "The Taguchi-method optimized parameter values Kp, Ki, and Kd
/// are different from the values set in the simulation" (`paper.md`, results, after Fig. 16).
/// These are what `ipmc reproduce` re-tuned for the 60 fps loop on the strip of [`LASER_GAINS`]
/// (τr 4.651 s); they hold for 12.29 s,
/// against the paper's "The output value remains at a constant value up to 12.2 s" (Fig. 16).
/// Listed in `ASSUMPTIONS.md` ("PID gains of `ipmc run`").
pub const CAMERA_GAINS: PidGains = PidGains {
    kp: 0.013,
    ki: 3.53,
    kd: 0.0008,
};

/// Builder of [`Pid`]; [`build`](Self::build) validates every setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidBuilder {
    kp: f64,
    ki: f64,
    kd: f64,
    ts_s: f64,
    limit: Limit,
    derivative_filter_s: f64,
    derivative_on_measurement: bool,
    anti_windup: AntiWindup,
}

impl PidBuilder {
    /// Proportional, integral and derivative gains (volts per mm, per mm·s, per mm/s).
    pub fn gains(mut self, kp: f64, ki: f64, kd: f64) -> Self {
        (self.kp, self.ki, self.kd) = (kp, ki, kd);
        self
    }
    /// The output limit (default ±3 V; [`Limit::none`] for the paper's unlimited runs).
    pub fn limit(mut self, limit: Limit) -> Self {
        self.limit = limit;
        self
    }
    /// A first-order filter on the derivative, time constant in seconds (0 = none, the paper).
    pub fn derivative_filter_s(mut self, tf_s: f64) -> Self {
        self.derivative_filter_s = tf_s;
        self
    }
    /// Differentiate `−y` instead of `e` (no derivative kick on setpoint steps).
    pub fn derivative_on_measurement(mut self, on: bool) -> Self {
        self.derivative_on_measurement = on;
        self
    }
    /// The anti-windup scheme (default none, the paper).
    pub fn anti_windup(mut self, scheme: AntiWindup) -> Self {
        self.anti_windup = scheme;
        self
    }
    /// Checks every setting.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] for a NaN/infinite gain, `ts_s ≤ 0`, a
    /// negative filter time or a non-positive tracking time.
    pub fn build(self) -> Result<Pid> {
        let any = |_: f64| true;
        InvalidParameter::check("kp", self.kp, "a finite gain", any)?;
        InvalidParameter::check("ki", self.ki, "a finite gain", any)?;
        InvalidParameter::check("kd", self.kd, "a finite gain", any)?;
        InvalidParameter::check("ts_s", self.ts_s, "a sample period > 0", |t| t > 0.0)?;
        InvalidParameter::check(
            "derivative_filter_s",
            self.derivative_filter_s,
            "a time >= 0",
            |t| t >= 0.0,
        )?;
        if let AntiWindup::BackCalculation { tracking_time_s } = self.anti_windup {
            InvalidParameter::check("tracking_time_s", tracking_time_s, "a time > 0", |t| {
                t > 0.0
            })?;
        }
        Ok(Pid {
            cfg: self,
            integral: 0.0,
            derivative: 0.0,
            last_d_input: None,
            last_output: 0.0,
            nan_measurements: 0,
            inv_ts: 1.0 / self.ts_s,
        })
    }
}

/// The discrete PID of the paper's Fig. 5 (see the module docs), with optional extras.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    cfg: PidBuilder,
    integral: f64,
    derivative: f64,
    /// The previous input of the derivative (e, or −y); `None` before the first sample.
    last_d_input: Option<f64>,
    last_output: f64,
    nan_measurements: usize,
    /// `1/ts`, so that the per-sample derivative multiplies instead of divides.
    inv_ts: f64,
}

impl Pid {
    /// The paper's PID (its α folded into the plant, [`ipmc_plant::model::paper_model_mm`]): output clamped to ±3 V, no filter, no anti-windup.
    ///
    /// # Errors
    /// As [`PidBuilder::build`].
    pub fn paper(kp: f64, ki: f64, kd: f64, ts_s: f64) -> Result<Self> {
        Self::builder(ts_s).gains(kp, ki, kd).build()
    }

    /// A builder starting from the paper's settings.
    pub fn builder(ts_s: f64) -> PidBuilder {
        PidBuilder {
            kp: 0.0,
            ki: 0.0,
            kd: 0.0,
            ts_s,
            limit: Limit::default(),
            derivative_filter_s: 0.0,
            derivative_on_measurement: false,
            anti_windup: AntiWindup::None,
        }
    }

    /// The sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.cfg.ts_s
    }

    /// The output limit.
    pub fn limit(&self) -> Limit {
        self.cfg.limit
    }

    /// The derivative filter's time constant in seconds (0: none).
    pub fn derivative_filter_s(&self) -> f64 {
        self.cfg.derivative_filter_s
    }

    /// Whether the derivative acts on `−y` instead of `e`.
    pub fn derivative_on_measurement(&self) -> bool {
        self.cfg.derivative_on_measurement
    }

    /// The anti-windup scheme.
    pub fn anti_windup(&self) -> AntiWindup {
        self.cfg.anti_windup
    }

    /// The gains.
    pub fn gains(&self) -> PidGains {
        PidGains {
            kp: self.cfg.kp,
            ki: self.cfg.ki,
            kd: self.cfg.kd,
        }
    }

    /// Changes the gains without a bump: the integrator is rescaled so that `Ki·I` — the
    /// integral part of the output — is unchanged.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] for a NaN/infinite gain.
    pub fn set_gains(&mut self, kp: f64, ki: f64, kd: f64) -> Result<()> {
        let any = |_: f64| true;
        InvalidParameter::check("kp", kp, "a finite gain", any)?;
        InvalidParameter::check("ki", ki, "a finite gain", any)?;
        InvalidParameter::check("kd", kd, "a finite gain", any)?;
        let integral_part = self.cfg.ki * self.integral;
        self.integral = if ki != 0.0 { integral_part / ki } else { 0.0 };
        (self.cfg.kp, self.cfg.ki, self.cfg.kd) = (kp, ki, kd);
        Ok(())
    }

    /// The linear part of the law as a transfer function from `e` to `u` (no limit):
    /// `C(z) = Kp + Ki·ts·z/(z − 1) + Kd·(z − 1)/(ts·z)` (without a derivative filter). It
    /// assumes `e[−1] = 0` where the paper sets `D[0] = 0`; the two differ only in the first
    /// sample's derivative term.
    ///
    /// # Errors
    /// As [`TransferFunction::new`].
    pub fn transfer_function(&self) -> Result<TransferFunction> {
        let (kp, ki, kd, ts) = (self.cfg.kp, self.cfg.ki, self.cfg.kd, self.cfg.ts_s);
        let num = vec![kp * ts + ki * ts * ts + kd, -kp * ts - 2.0 * kd, kd];
        Ok(TransferFunction::new(num, vec![ts, -ts, 0.0], ts)?)
    }

    /// True when the loop `C(z)·G(z)` in unity negative feedback is stable *without* the
    /// limit: the limit should not be what keeps a loop stable. A closed-loop pole within
    /// [`MARGINAL_POLE_TOLERANCE`] of the unit circle counts as marginal, not unstable: on a
    /// fully relaxing strip (β = 1) the plant's zero at z = 1 cancels the integrator, which
    /// leaves a closed-loop pole at z = 1 (the drive's ramp, `u ≈ (r/K)(1 + t/τr)`) that
    /// rounding puts on either side of the circle.
    ///
    /// # Errors
    /// [`crate::Error::Plant`] for a sample-period mismatch or a failed root computation.
    pub fn stabilizes(&self, plant: &TransferFunction) -> Result<bool> {
        let open = self.transfer_function()?.series(plant)?;
        let unity = TransferFunction::new(vec![1.0], vec![1.0], plant.ts_s())?;
        let closed = open.feedback(&unity, ipmc_plant::FeedbackSign::Negative)?;
        Ok(closed
            .poles()?
            .iter()
            .all(|p| p.norm() < 1.0 + MARGINAL_POLE_TOLERANCE))
    }

    /// How many NaN (or infinite) measurements were met and held through.
    pub fn nan_measurements(&self) -> usize {
        self.nan_measurements
    }

    /// The integrator state `I[n]` (mm·s).
    pub fn integral(&self) -> f64 {
        self.integral
    }
}

impl Controller for Pid {
    #[inline]
    fn update(&mut self, r: f64, y: f64) -> f64 {
        let c = &self.cfg;
        if !y.is_finite() || !r.is_finite() {
            // A lost measurement: hold the last limited output, leave the state alone.
            self.nan_measurements += 1;
            return self.last_output;
        }
        let e = r - y;
        if c.derivative_filter_s == 0.0
            && !c.derivative_on_measurement
            && c.anti_windup == AntiWindup::None
        {
            // The paper's law regrouped so that one multiply-add separates the measurement
            // from the command: u = g₀·e + (Kᵢ·I[n−1] − K_d·e[n−1]/ts) with
            // g₀ = Kp + Kᵢ·ts + K_d/ts (the last term absent at n = 0, where D[0] = 0). The
            // closed loop's speed is this chain's latency; the result equals the literal
            // formula to rounding (tested to 1e-12).
            let (g0, carry) = match self.last_d_input {
                Some(prev) => (
                    c.kp + c.ki * c.ts_s + c.kd * self.inv_ts,
                    c.ki * self.integral - c.kd * self.inv_ts * prev,
                ),
                None => (c.kp + c.ki * c.ts_s, c.ki * self.integral),
            };
            let limited = c.limit.apply(g0 * e + carry);
            if let Some(prev) = self.last_d_input {
                self.derivative = (e - prev) * self.inv_ts;
            }
            self.integral += c.ts_s * e;
            self.last_d_input = Some(e);
            self.last_output = limited;
            return limited;
        }
        let d_input = if c.derivative_on_measurement { -y } else { e };
        let raw_derivative = match self.last_d_input {
            Some(prev) => (d_input - prev) * self.inv_ts,
            None => 0.0, // D[0] = 0
        };
        self.derivative = if c.derivative_filter_s > 0.0 {
            // Backward-Euler first-order filter: stable for any ts.
            (c.derivative_filter_s * self.derivative + c.ts_s * raw_derivative)
                / (c.derivative_filter_s + c.ts_s)
        } else {
            raw_derivative
        };
        self.last_d_input = Some(d_input);
        let candidate_integral = self.integral + c.ts_s * e;
        let unlimited = c.kp * e + c.ki * candidate_integral + c.kd * self.derivative;
        let limited = c.limit.apply(unlimited);
        self.integral = match c.anti_windup {
            AntiWindup::None => candidate_integral,
            AntiWindup::Clamping => {
                let pushing_out = (unlimited > c.limit.max_v() && e * c.ki > 0.0)
                    || (unlimited < c.limit.min_v() && e * c.ki < 0.0);
                if pushing_out {
                    self.integral
                } else {
                    candidate_integral
                }
            }
            AntiWindup::BackCalculation { tracking_time_s } => {
                let correction = if c.ki != 0.0 {
                    c.ts_s * (limited - unlimited) / (tracking_time_s * c.ki)
                } else {
                    0.0
                };
                candidate_integral + correction
            }
        };
        self.last_output = limited;
        limited
    }

    fn reset(&mut self) {
        self.integral = 0.0;
        self.derivative = 0.0;
        self.last_d_input = None;
        self.last_output = 0.0;
        self.nan_measurements = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The paper's equations written out independently, for comparison to 1e-12.
    fn reference(kp: f64, ki: f64, kd: f64, ts: f64, r: &[f64], y: &[f64]) -> Vec<f64> {
        let (mut i, mut e_prev) = (0.0, 0.0);
        r.iter()
            .zip(y)
            .enumerate()
            .map(|(n, (&r, &y))| {
                let e = r - y;
                i += ts * e;
                let d = if n == 0 { 0.0 } else { (e - e_prev) / ts };
                e_prev = e;
                (kp * e + ki * i + kd * d).clamp(-3.0, 3.0)
            })
            .collect()
    }

    #[test]
    fn matches_the_papers_equations() {
        let (kp, ki, kd, ts) = (0.3, 12.0, 0.002, 1e-3);
        let r: Vec<f64> = (0..500).map(|k| if k < 250 { 1.0 } else { 5.0 }).collect();
        let y: Vec<f64> = (0..500).map(|k| (k as f64 * 0.01).sin()).collect();
        let want = reference(kp, ki, kd, ts, &r, &y);
        let mut pid = Pid::paper(kp, ki, kd, ts).unwrap();
        for ((&r, &y), w) in r.iter().zip(&y).zip(&want) {
            assert_relative_eq!(pid.update(r, y), *w, epsilon = 1e-12, max_relative = 1e-12);
        }
    }

    #[test]
    fn nan_measurement_holds_the_last_output() {
        let mut pid = Pid::paper(1.0, 10.0, 0.0, 1e-3).unwrap();
        let u1 = pid.update(1.0, 0.0);
        let i1 = pid.integral();
        assert_relative_eq!(pid.update(1.0, f64::NAN), u1);
        assert_relative_eq!(pid.integral(), i1);
        assert_eq!(pid.nan_measurements(), 1);
    }

    #[test]
    fn anti_windup_keeps_the_integrator_bounded() {
        let mut plain = Pid::paper(0.1, 100.0, 0.0, 1e-3).unwrap();
        let mut clamped = Pid::builder(1e-3)
            .gains(0.1, 100.0, 0.0)
            .anti_windup(AntiWindup::Clamping)
            .build()
            .unwrap();
        let mut back = Pid::builder(1e-3)
            .gains(0.1, 100.0, 0.0)
            .anti_windup(AntiWindup::BackCalculation {
                tracking_time_s: 0.05,
            })
            .build()
            .unwrap();
        for _ in 0..5000 {
            plain.update(10.0, 0.0);
            clamped.update(10.0, 0.0);
            back.update(10.0, 0.0);
        }
        assert!(plain.integral() > 40.0);
        assert!(clamped.integral() < 0.1);
        assert!(back.integral() < 1.0);
    }

    #[test]
    fn bumpless_gain_change() {
        let mut pid = Pid::paper(0.0, 10.0, 0.0, 1e-3).unwrap();
        for _ in 0..100 {
            pid.update(1.0, 0.0);
        }
        let before = 10.0 * pid.integral();
        pid.set_gains(0.0, 40.0, 0.0).unwrap();
        assert_relative_eq!(40.0 * pid.integral(), before, max_relative = 1e-12);
    }

    #[test]
    fn derivative_filter_and_measurement_derivative() {
        let mut kick = Pid::paper(0.0, 0.0, 1.0, 1e-3).unwrap();
        let mut smooth = Pid::builder(1e-3)
            .gains(0.0, 0.0, 1.0)
            .derivative_on_measurement(true)
            .limit(Limit::none())
            .build()
            .unwrap();
        kick.update(0.0, 0.0);
        smooth.update(0.0, 0.0);
        // A setpoint step: the paper's derivative kicks to the limit, on-measurement does not.
        assert_relative_eq!(kick.update(1.0, 0.0), 3.0);
        assert_relative_eq!(smooth.update(1.0, 0.0), 0.0);
        let mut filtered = Pid::builder(1e-3)
            .gains(0.0, 0.0, 1.0)
            .derivative_filter_s(0.01)
            .limit(Limit::none())
            .build()
            .unwrap();
        filtered.update(0.0, 0.0);
        let u = filtered.update(1.0, 0.0);
        assert!(u > 0.0 && u < 1000.0 / 10.0);
    }

    #[test]
    fn transfer_function_matches_the_recursion() {
        let mut pid = Pid::builder(1e-3)
            .gains(0.3, 12.0, 0.002)
            .limit(Limit::none())
            .build()
            .unwrap();
        let c = pid.transfer_function().unwrap();
        // e[0] = 0: the paper's D[0] = 0 convention equals the transfer function's e[−1] = 0
        // only when the first error is zero; from then on the two are the same law.
        let e: Vec<f64> = (0..50)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    ((k * 13) % 7) as f64 - 3.0
                }
            })
            .collect();
        let want = c.forced_response(&e).unwrap();
        for (ek, w) in e.iter().zip(&want) {
            // y = 0 so that e = r.
            assert_relative_eq!(
                pid.update(*ek, 0.0),
                *w,
                epsilon = 1e-9,
                max_relative = 1e-9
            );
        }
    }

    #[test]
    fn stability_of_the_linear_loop() {
        let plant = ipmc_plant::model::paper_model_mm(1e-3).unwrap();
        assert!(
            Pid::paper(0.05, 30.0, 0.0, 1e-3)
                .unwrap()
                .stabilizes(&plant)
                .unwrap()
        );
        // A huge derivative gain at 1 kHz destabilises the unlimited loop.
        assert!(
            !Pid::paper(0.05, 30.0, 1.0, 1e-3)
                .unwrap()
                .stabilizes(&plant)
                .unwrap()
        );
    }

    #[test]
    fn the_relaxing_strips_pole_at_one_is_marginal_not_unstable() {
        // β = 1: the strip's zero at z = 1 cancels the integrator; the closed loop keeps a pole
        // at z = 1 to rounding. These gains hold 5 mm for ~12 s on this strip (the reproduction's
        // calibration), and rounding put that pole 1e-13 outside the circle.
        let strip = ipmc_plant::IpmcModel::builder()
            .tau_r_s(4.672588288784027)
            .build()
            .unwrap()
            .discretize(1e-3)
            .unwrap();
        let pid = Pid::paper(0.027384196342643632, 7.104974114426783, 0.0140625, 1e-3).unwrap();
        assert!(pid.stabilizes(&strip).unwrap());
        // A real instability stays one: a large derivative at 1 kHz.
        assert!(
            !Pid::paper(0.1, 3.16, 0.05, 1e-3)
                .unwrap()
                .stabilizes(&strip)
                .unwrap()
        );
    }

    #[test]
    fn rejects_bad_settings() {
        use crate::Error;
        for pid in [
            Pid::paper(f64::NAN, 0.0, 0.0, 1e-3),
            Pid::paper(0.0, f64::INFINITY, 0.0, 1e-3),
            Pid::paper(0.0, 0.0, 0.0, 0.0),
            Pid::builder(1e-3).derivative_filter_s(-0.1).build(),
            Pid::builder(1e-3)
                .anti_windup(AntiWindup::BackCalculation {
                    tracking_time_s: 0.0,
                })
                .build(),
        ] {
            assert!(matches!(pid, Err(Error::InvalidParameter(_))));
        }
        let mut p = Pid::paper(1.0, 1.0, 0.0, 1e-3).unwrap();
        assert!(p.set_gains(f64::NAN, 0.0, 0.0).is_err());
    }
}
