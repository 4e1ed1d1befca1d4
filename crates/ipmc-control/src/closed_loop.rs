//! Closed-loop simulation: plant, controller, drive limit and sensor, one sample at a time
//! ([`simulate`], [`LoopConfig`], [`Sensor`], [`Trace`]).
//!
//! At each plant sample `n` (period `ts_s`): the plant's output `y[n]` (it is strictly proper,
//! so `y[n]` exists before `u[n]`) goes through the [`Sensor`] (noise, quantisation, a latency
//! in samples, and an optional slower rate such as a 60 fps camera: between camera frames the
//! controller is not run and the last command is held); the controller computes `u[n]` from
//! `r[n]` and the measurement; the limit clamps it; the plant steps. Everything is recorded.
//!
//! ```
//! use ipmc_control::closed_loop::{LoopConfig, simulate};
//! use ipmc_control::pid::Pid;
//! use ipmc_plant::{model, signals::Signal};
//!
//! let mut plant = model::paper_model(1e-3)?.fixed_simulator::<2>()?;
//! let mut pid = Pid::paper(0.05, 30.0, 0.0, 1e-3)?;
//! let r = Signal::step(1.0, 0.0)?.sample(1e-3, 2.0)?;
//! let trace = simulate(&mut plant, &mut pid, &r, &LoopConfig::new(1e-3)?)?;
//! assert!((trace.e.last().unwrap()).abs() < 0.02); // within 2 % of the 1 mm setpoint
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use ipmc_plant::sensors::{GaussianNoise, Quantizer};
use ipmc_plant::{DiscreteSystem, PAPER_ALPHA, Saturation};

use crate::controller::Controller;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// What the controller sees of the plant's output.
#[derive(Debug, Clone, Default)]
pub struct Sensor {
    noise: Option<GaussianNoise>,
    quantizer: Option<Quantizer>,
    latency_samples: usize,
    rate_hz: Option<f64>,
}

impl Sensor {
    /// A perfect sensor: the plant's output, at every sample, without delay.
    pub fn ideal() -> Self {
        Self::default()
    }

    /// Adds Gaussian noise of standard deviation `sigma` (plant units), seeded.
    ///
    /// # Errors
    /// As [`GaussianNoise::new`].
    pub fn with_noise(mut self, sigma: f64, seed: u64) -> Result<Self> {
        self.noise = Some(GaussianNoise::new(sigma, seed)?);
        Ok(self)
    }

    /// Quantises the measurement to multiples of `step` (plant units), e.g. one camera pixel.
    ///
    /// # Errors
    /// As [`Quantizer::new`].
    pub fn with_quantization(mut self, step: f64) -> Result<Self> {
        self.quantizer = Some(Quantizer::new(step)?);
        Ok(self)
    }

    /// The measurement arrives `samples` plant samples late (processing time, transport).
    pub fn with_latency(mut self, samples: usize) -> Self {
        self.latency_samples = samples;
        self
    }

    /// The sensor (and so the controller) runs at `rate_hz` instead of every plant sample,
    /// e.g. 60 for the paper's camera; the last command is held in between.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `rate_hz > 0`.
    pub fn with_rate_hz(mut self, rate_hz: f64) -> Result<Self> {
        InvalidParameter::check("rate_hz", rate_hz, "a rate > 0", |r| r > 0.0)?;
        self.rate_hz = Some(rate_hz);
        Ok(self)
    }
}

/// Settings of [`simulate`].
#[derive(Debug, Clone)]
pub struct LoopConfig {
    ts_s: f64,
    limit: Saturation,
    alpha: f64,
    sensor: Sensor,
    divergence: f64,
}

impl LoopConfig {
    /// Plant sample period `ts_s`, the paper's ±3 V limit, α = 1000, an ideal sensor.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `ts_s > 0`.
    pub fn new(ts_s: f64) -> Result<Self> {
        InvalidParameter::check("ts_s", ts_s, "a sample period > 0", |t| t > 0.0)?;
        Ok(Self {
            ts_s,
            limit: Saturation::default(),
            alpha: PAPER_ALPHA,
            sensor: Sensor::ideal(),
            divergence: 1e6,
        })
    }

    /// The drive limit (use [`Saturation::none`] for the paper's runs "without saturation").
    pub fn with_limit(mut self, limit: Saturation) -> Self {
        self.limit = limit;
        self
    }

    /// The output scaling α used to report `e = r − α·y` (default 1000).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `alpha > 0`.
    pub fn with_alpha(mut self, alpha: f64) -> Result<Self> {
        self.alpha = InvalidParameter::check("alpha", alpha, "a scaling > 0", |a| a > 0.0)?;
        Ok(self)
    }

    /// The sensor model.
    pub fn with_sensor(mut self, sensor: Sensor) -> Self {
        self.sensor = sensor;
        self
    }

    /// `|α·y|` above which the loop is declared diverged (default 1e6, i.e. a kilometre
    /// for a plant in metres: far beyond any strip, far below overflow).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `limit > 0`.
    pub fn with_divergence_limit(mut self, limit: f64) -> Result<Self> {
        self.divergence =
            InvalidParameter::check("divergence_limit", limit, "a magnitude > 0", |l| l > 0.0)?;
        Ok(self)
    }

    /// The plant sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The drive limit.
    pub fn limit(&self) -> Saturation {
        self.limit
    }

    /// The output scaling α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
}

/// Everything recorded by [`simulate`], one entry per plant sample.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// Sample period in seconds.
    pub ts_s: f64,
    /// The scaling α used for `e`.
    pub alpha: f64,
    /// Time in seconds.
    pub t_s: Vec<f64>,
    /// Reference.
    pub r: Vec<f64>,
    /// Plant output (plant units: metres for the paper's model).
    pub y: Vec<f64>,
    /// Error `r − α·y` (of the true output, not the measurement).
    pub e: Vec<f64>,
    /// The applied (limited) voltage.
    pub u: Vec<f64>,
    /// True where the controller's command was at or beyond the limit.
    pub saturated: Vec<bool>,
    /// The controller's adaptive parameters, `parameters().len()` values per sample
    /// (empty for fixed-gain controllers).
    pub parameters: Vec<f64>,
    /// Number of adaptive parameters per sample in [`Trace::parameters`].
    pub parameter_count: usize,
}

/// Runs the closed loop over the reference `r` (one value per plant sample) from rest.
///
/// The loop allocates only the trace, before it starts; each step is a plant step, a sensor
/// read and a controller update.
///
/// # Errors
/// [`Error::InvalidParameter`] for an empty or non-finite reference (naming the first bad
/// sample's value); [`Error::Diverged`] when `|α·y|` exceeds the divergence limit (reported,
/// not left to overflow).
pub fn simulate<P, C>(
    plant: &mut P,
    controller: &mut C,
    r: &[f64],
    config: &LoopConfig,
) -> Result<Trace>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
{
    if r.is_empty() {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "reference length",
            value: 0.0,
            expected: "at least one sample",
        }));
    }
    if let Some(bad) = r.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "reference",
            value: *bad,
            expected: "finite samples",
        }));
    }
    let n = r.len();
    let k = controller.parameters().len();
    let mut trace = Trace {
        ts_s: config.ts_s,
        alpha: config.alpha,
        t_s: Vec::with_capacity(n),
        r: r.to_vec(),
        y: Vec::with_capacity(n),
        e: Vec::with_capacity(n),
        u: Vec::with_capacity(n),
        saturated: Vec::with_capacity(n),
        parameters: Vec::with_capacity(n * k),
        parameter_count: k,
    };
    let mut sensor = config.sensor.clone();
    // The latency line: measurements taken `latency` samples ago (zero before the start).
    let mut delay_line = vec![0.0; sensor.latency_samples + 1];
    let mut head = 0;
    let mut next_read_s = 0.0;
    let mut u_applied = 0.0;
    let mut saturated = false;
    for (i, &ri) in r.iter().enumerate() {
        let t = i as f64 * config.ts_s;
        let y = plant.output();
        if !(config.alpha * y).is_finite() || (config.alpha * y).abs() > config.divergence {
            return Err(Error::Diverged {
                t_s: t,
                magnitude: (config.alpha * y).abs(),
            });
        }
        let mut measured = y;
        if let Some(noise) = sensor.noise.as_mut() {
            measured += noise.sample();
        }
        if let Some(q) = sensor.quantizer.as_ref() {
            measured = q.quantize(measured);
        }
        delay_line[head] = measured;
        // A wrap-around instead of `%`: a division per sample costs more than the plant.
        head += 1;
        if head == delay_line.len() {
            head = 0;
        }
        // After the write, `head` is the oldest entry: the one `latency` samples back.
        let delayed = delay_line[head];
        let run_controller = match sensor.rate_hz {
            None => true,
            Some(rate) => {
                // Half a plant sample of slack absorbs rounding in the frame times.
                if t + 0.5 * config.ts_s >= next_read_s {
                    next_read_s += 1.0 / rate;
                    true
                } else {
                    false
                }
            }
        };
        if run_controller {
            let command = controller.update(ri, delayed);
            saturated = config.limit.is_saturated(command);
            u_applied = config.limit.apply(command);
        }
        plant.step(u_applied);
        trace.t_s.push(t);
        trace.y.push(y);
        trace.e.push(ri - config.alpha * y);
        trace.u.push(u_applied);
        trace.saturated.push(saturated);
        trace.parameters.extend_from_slice(controller.parameters());
    }
    Ok(trace)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pid::Pid;
    use approx::assert_relative_eq;
    use ipmc_plant::model;

    #[test]
    fn pid_on_the_paper_plant_matches_a_hand_loop() {
        let ts = 1e-3;
        let h = model::paper_model(ts).unwrap();
        let r = vec![1.0; 3000];
        let mut plant = h.fixed_simulator::<2>().unwrap();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let trace = simulate(&mut plant, &mut pid, &r, &LoopConfig::new(ts).unwrap()).unwrap();
        // The same loop written out: y = plant output, u = PID, plant step.
        let mut plant = h.simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        for n in 0..3000 {
            let y = plant.output();
            let u = pid.update(1.0, y);
            plant.step(u);
            assert_relative_eq!(trace.y[n], y, max_relative = 1e-12, epsilon = 1e-15);
            assert_relative_eq!(trace.u[n], u, max_relative = 1e-12, epsilon = 1e-15);
        }
        // Held within 2 % of the 1 mm setpoint after 3 s, with u ≈ 0.167 V (see the issue).
        assert!(trace.e[2999].abs() < 0.02);
        assert!((trace.u[2999] - 0.1667).abs() < 0.02, "{}", trace.u[2999]);
    }

    #[test]
    fn camera_rate_holds_the_command_between_frames() {
        let ts = 1e-3;
        let mut plant = model::paper_model(ts).unwrap().simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let config = LoopConfig::new(ts)
            .unwrap()
            .with_sensor(Sensor::ideal().with_rate_hz(60.0).unwrap().with_latency(17));
        let trace = simulate(&mut plant, &mut pid, &vec![1.0; 1000], &config).unwrap();
        let changes = trace
            .u
            .windows(2)
            .filter(|w| (w[0] - w[1]).abs() > 0.0)
            .count();
        // 60 updates per second: about 60 changes of command in one second.
        assert!((55..=61).contains(&changes), "{changes}");
    }

    #[test]
    fn divergence_is_reported() {
        let ts = 1e-3;
        let mut plant = model::paper_model(ts).unwrap().simulator();
        // Positive feedback: a negative proportional gain and no limit.
        let mut pid = Pid::builder(ts)
            .gains(-50.0, 0.0, 0.0)
            .limit(Saturation::none())
            .build()
            .unwrap();
        let config = LoopConfig::new(ts).unwrap().with_limit(Saturation::none());
        assert!(matches!(
            simulate(&mut plant, &mut pid, &vec![1.0; 200_000], &config),
            Err(Error::Diverged { .. })
        ));
    }

    #[test]
    fn bad_references_and_settings() {
        let mut plant = model::paper_model(1e-3).unwrap().simulator();
        let mut pid = Pid::paper(0.1, 1.0, 0.0, 1e-3).unwrap();
        let config = LoopConfig::new(1e-3).unwrap();
        assert!(simulate(&mut plant, &mut pid, &[], &config).is_err());
        assert!(simulate(&mut plant, &mut pid, &[1.0, f64::NAN], &config).is_err());
        assert!(LoopConfig::new(0.0).is_err());
        assert!(LoopConfig::new(1e-3).unwrap().with_alpha(f64::NAN).is_err());
        assert!(Sensor::ideal().with_rate_hz(-60.0).is_err());
        assert!(Sensor::ideal().with_noise(-1.0, 1).is_err());
    }

    #[test]
    fn noise_and_quantization_reach_the_controller_only() {
        let ts = 1e-3;
        let mut plant = model::paper_model(ts).unwrap().simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let sensor = Sensor::ideal()
            .with_noise(2e-5, 3)
            .unwrap()
            .with_quantization(9e-5)
            .unwrap();
        let config = LoopConfig::new(ts).unwrap().with_sensor(sensor);
        let trace = simulate(&mut plant, &mut pid, &vec![1.0; 3000], &config).unwrap();
        // The loop still holds the setpoint on average within the quantum (0.09 mm).
        let tail: f64 = trace.e[2000..].iter().sum::<f64>() / 1000.0;
        assert!(tail.abs() < 0.09, "{tail}");
    }
}
