//! The closed loop: plant, controller, drive limit and sensor, one plant sample at a time —
//! the one engine behind plain simulation ([`simulate`]), the virtual camera experiment and the
//! rig ([`run`] with a [`Sensor`] of their own).
//!
//! At each plant sample `n` (period `ts_s`, time `t = n·ts_s`): the plant's output `y[n]` (it
//! is strictly proper, so `y[n]` exists before `u[n]`) is offered to the [`Sensor`]. When a
//! measurement is due — every sample, or at the sensor's rate such as a 60 fps camera — the
//! sensor measures, its reading joins a line of [`Sensor::latency`] readings in flight, the
//! controller computes `u[n]` from `r[n]` and the reading that leaves the line, and the limit
//! clamps it. Between measurements the controller is not run and the last command is held.
//! A missed measurement (`None`: a lost frame) repeats the last reading taken. The applied
//! voltage goes to the sensor ([`Sensor::drive`]: a camera that chooses its regions from the
//! drive current) and to the plant, which steps. Everything is recorded.
//!
//! **The reference** is given one value per plant sample; the controller reads `r[n]` at the
//! samples where it runs.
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
//!
//! A sensor of one's own — here one that misses every third measurement:
//!
//! ```
//! use ipmc_control::closed_loop::{LoopConfig, Sensor, SensorError, run};
//! use ipmc_control::pid::Pid;
//! use ipmc_plant::model;
//!
//! struct Flaky(usize);
//! impl Sensor for Flaky {
//!     fn rate_hz(&self) -> Option<f64> { Some(60.0) }
//!     fn measure(&mut self, _t_s: f64, y: f64) -> Result<Option<f64>, SensorError> {
//!         self.0 += 1;
//!         Ok((self.0 % 3 != 0).then_some(y))
//!     }
//! }
//! let mut plant = model::paper_model(1e-3)?.simulator();
//! let mut pid = Pid::paper(0.05, 30.0, 0.0, 1.0 / 60.0)?;
//! let trace = run(&mut plant, &mut pid, &mut Flaky(0), &vec![1.0; 3000], &LoopConfig::new(1e-3)?)?;
//! assert_eq!((trace.measurements, trace.missed), (180, 60));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use ipmc_plant::sensors::{GaussianNoise, Quantizer};
use ipmc_plant::{DiscreteSystem, Limit, PAPER_ALPHA};

use crate::controller::Controller;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// What a [`Sensor`] reports when it cannot measure for a reason of its own (a renderer or
/// tracker failure, a broken link): the loop stops with [`Error::Sensor`].
pub type SensorError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What the controller sees of the plant, and when.
///
/// The loop ([`run`]) owns the timing: it asks for a measurement at the sensor's rate, keeps the
/// [`latency`](Sensor::latency) line and holds the command in between. A sensor only measures.
pub trait Sensor {
    /// Measurements per second, or `None` for one at every plant sample (the default). The
    /// first is taken at `t = 0`; the controller runs only when one is taken.
    fn rate_hz(&self) -> Option<f64> {
        None
    }

    /// How many measurements late a reading reaches the controller (default 0: the reading
    /// taken now). A camera read one frame late has latency 1.
    fn latency(&self) -> usize {
        0
    }

    /// The reading at `t_s` of a plant whose true output is `y` (plant units), in plant units;
    /// `None` for a missed measurement (the loop repeats the last reading).
    ///
    /// # Errors
    /// Whatever stops the sensor for good; the loop ends with [`Error::Sensor`].
    fn measure(&mut self, t_s: f64, y: f64) -> std::result::Result<Option<f64>, SensorError>;

    /// The voltage applied to the plant over the coming sample, at every plant sample (for a
    /// sensor that follows the drive, such as a camera choosing its regions from the current).
    /// The default ignores it.
    fn drive(&mut self, u_v: f64) {
        let _ = u_v;
    }
}

/// The modelled sensor of [`simulate`]: the plant's true output with optional noise and
/// quantisation, at every plant sample or at a slower rate, and a latency. Made by
/// [`ModelSensor::builder`] (or [`ModelSensor::ideal`]).
#[derive(Debug, Clone, Default)]
pub struct ModelSensor {
    noise: Option<GaussianNoise>,
    quantizer: Option<Quantizer>,
    latency: usize,
    rate_hz: Option<f64>,
}

/// The settings of a [`ModelSensor`]: plain setters, checked by [`ModelSensorBuilder::build`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModelSensorBuilder {
    noise: Option<(f64, u64)>,
    quantization: Option<f64>,
    latency: usize,
    rate_hz: Option<f64>,
}

impl ModelSensorBuilder {
    /// Gaussian noise of standard deviation `sigma` (plant units), seeded.
    pub fn noise(mut self, sigma: f64, seed: u64) -> Self {
        self.noise = Some((sigma, seed));
        self
    }

    /// Quantises the measurement to multiples of `step` (plant units), e.g. one camera pixel.
    pub fn quantization(mut self, step: f64) -> Self {
        self.quantization = Some(step);
        self
    }

    /// The reading reaches the controller `measurements` measurements late (plant samples
    /// when the sensor reads every sample; frames at a camera's rate).
    pub fn latency(mut self, measurements: usize) -> Self {
        self.latency = measurements;
        self
    }

    /// The sensor (and so the controller) runs at `rate_hz` instead of every plant sample,
    /// e.g. 60 for the paper's camera; the last command is held in between.
    pub fn rate_hz(mut self, rate_hz: f64) -> Self {
        self.rate_hz = Some(rate_hz);
        self
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// As [`GaussianNoise::new`] and [`Quantizer::new`]; [`Error::InvalidParameter`] naming
    /// `rate_hz` unless finite and > 0.
    pub fn build(self) -> Result<ModelSensor> {
        let rate_hz = match self.rate_hz {
            Some(r) => Some(InvalidParameter::check("rate_hz", r, "a rate > 0", |r| {
                r > 0.0
            })?),
            None => None,
        };
        Ok(ModelSensor {
            noise: match self.noise {
                Some((sigma, seed)) => Some(GaussianNoise::new(sigma, seed)?),
                None => None,
            },
            quantizer: match self.quantization {
                Some(step) => Some(Quantizer::new(step)?),
                None => None,
            },
            latency: self.latency,
            rate_hz,
        })
    }
}

impl ModelSensor {
    /// A perfect sensor: the plant's output, at every sample, without delay.
    pub fn ideal() -> Self {
        Self::default()
    }

    /// The settings of a sensor, from a perfect one.
    pub fn builder() -> ModelSensorBuilder {
        ModelSensorBuilder::default()
    }
}

impl Sensor for ModelSensor {
    fn rate_hz(&self) -> Option<f64> {
        self.rate_hz
    }

    fn latency(&self) -> usize {
        self.latency
    }

    #[inline]
    fn measure(&mut self, _t_s: f64, y: f64) -> std::result::Result<Option<f64>, SensorError> {
        let mut measured = y;
        if let Some(noise) = self.noise.as_mut() {
            measured += noise.sample();
        }
        if let Some(q) = self.quantizer.as_ref() {
            measured = q.quantize(measured);
        }
        Ok(Some(measured))
    }
}

/// Settings of the loop ([`simulate`], [`run`]), made by [`LoopConfig::builder`].
#[derive(Debug, Clone)]
pub struct LoopConfig {
    ts_s: f64,
    limit: Limit,
    alpha: f64,
    sensor: ModelSensor,
    divergence: f64,
}

/// The settings of a [`LoopConfig`]: plain setters, checked by [`LoopConfigBuilder::build`].
#[derive(Debug, Clone)]
pub struct LoopConfigBuilder {
    config: LoopConfig,
}

impl LoopConfigBuilder {
    /// The drive limit (default the paper's ±3 V; [`Limit::none`] for its runs "without
    /// saturation").
    pub fn limit(mut self, limit: Limit) -> Self {
        self.config.limit = limit;
        self
    }

    /// The output scaling α used to report `e = r − α·y` (default [`PAPER_ALPHA`]).
    pub fn alpha(mut self, alpha: f64) -> Self {
        self.config.alpha = alpha;
        self
    }

    /// The modelled sensor [`simulate`] measures with (a fresh copy each run, so noise
    /// streams restart); [`run`] takes its sensor as an argument instead. Default ideal.
    pub fn sensor(mut self, sensor: ModelSensor) -> Self {
        self.config.sensor = sensor;
        self
    }

    /// `|α·y|` above which the loop is declared diverged (default 1e6, i.e. a kilometre
    /// for a plant in metres: far beyond any strip, far below overflow).
    pub fn divergence_limit(mut self, limit: f64) -> Self {
        self.config.divergence = limit;
        self
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `ts_s`, `alpha` or `divergence_limit` unless
    /// finite and > 0.
    pub fn build(self) -> Result<LoopConfig> {
        let c = self.config;
        InvalidParameter::check("ts_s", c.ts_s, "a sample period > 0", |t| t > 0.0)?;
        InvalidParameter::check("alpha", c.alpha, "a scaling > 0", |a| a > 0.0)?;
        InvalidParameter::check("divergence_limit", c.divergence, "a magnitude > 0", |l| {
            l > 0.0
        })?;
        Ok(c)
    }
}

impl LoopConfig {
    /// The settings of a loop at plant sample period `ts_s`: the paper's ±3 V limit,
    /// α = 1000, an ideal sensor.
    pub fn builder(ts_s: f64) -> LoopConfigBuilder {
        LoopConfigBuilder {
            config: Self {
                ts_s,
                limit: Limit::default(),
                alpha: PAPER_ALPHA,
                sensor: ModelSensor::ideal(),
                divergence: 1e6,
            },
        }
    }

    /// Every default at `ts_s` ([`LoopConfig::builder`]).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `ts_s > 0`.
    pub fn new(ts_s: f64) -> Result<Self> {
        Self::builder(ts_s).build()
    }

    /// The plant sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The drive limit.
    pub fn limit(&self) -> Limit {
        self.limit
    }

    /// The output scaling α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
}

/// Everything recorded by the loop, one entry per plant sample.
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
    /// What the controller last read (plant units; 0 before its first reading arrives).
    pub measured: Vec<f64>,
    /// The controller's adaptive parameters, `parameters().len()` values per sample
    /// (empty for fixed-gain controllers).
    pub parameters: Vec<f64>,
    /// Number of adaptive parameters per sample in [`Trace::parameters`].
    pub parameter_count: usize,
    /// Measurements the sensor was asked for (controller updates).
    pub measurements: usize,
    /// Of those, the ones it missed (`None`).
    pub missed: usize,
}

/// Runs the closed loop from rest with `config`'s modelled sensor ([`LoopConfigBuilder::sensor`],
/// a fresh copy) over the reference `r`, one value per plant sample.
///
/// # Errors
/// As [`run`].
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
    run(plant, controller, &mut config.sensor.clone(), r, config)
}

/// Runs the closed loop from rest with the caller's `sensor` (a camera and tracker, a rig's
/// measurement) over the reference `r`, one value per plant sample. The modelled sensor in
/// `config` is not used.
///
/// The loop allocates only the trace and the latency line, before it starts; each step is a
/// plant step, at most one measurement and one controller update.
///
/// # Errors
/// [`Error::InvalidParameter`] for an empty or non-finite reference (naming the first bad
/// sample's value) or a sensor rate that is not finite and > 0; [`Error::Diverged`] when
/// `|α·y|` exceeds the divergence limit (reported, not left to overflow); [`Error::Sensor`]
/// when the sensor fails.
pub fn run<P, C, S>(
    plant: &mut P,
    controller: &mut C,
    sensor: &mut S,
    r: &[f64],
    config: &LoopConfig,
) -> Result<Trace>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
    S: Sensor + ?Sized,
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
    let period_s = match sensor.rate_hz() {
        None => None,
        Some(rate) => {
            Some(1.0 / InvalidParameter::check("sensor rate_hz", rate, "a rate > 0", |r| r > 0.0)?)
        }
    };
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
        measured: Vec::with_capacity(n),
        parameters: Vec::with_capacity(n * k),
        parameter_count: k,
        measurements: 0,
        missed: 0,
    };
    // The latency line: the last `latency + 1` readings (zero before the first).
    let mut in_flight = vec![0.0; sensor.latency().saturating_add(1).min(n + 1)];
    let mut head = 0;
    let mut last_reading = 0.0;
    let mut seen = 0.0;
    let mut next_read_s = 0.0;
    let mut u_applied = 0.0;
    let mut saturated = false;
    let (mut measurements, mut missed) = (0, 0);
    for (i, &ri) in r.iter().enumerate() {
        let t = i as f64 * config.ts_s;
        let y = plant.output();
        if !(config.alpha * y).is_finite() || (config.alpha * y).abs() > config.divergence {
            return Err(Error::Diverged {
                t_s: t,
                magnitude: (config.alpha * y).abs(),
            });
        }
        let due = match period_s {
            None => true,
            // Half a plant sample of slack absorbs rounding in the frame times.
            Some(period) if t + 0.5 * config.ts_s >= next_read_s => {
                next_read_s += period;
                true
            }
            Some(_) => false,
        };
        if due {
            measurements += 1;
            match sensor.measure(t, y) {
                Ok(Some(reading)) => last_reading = reading,
                Ok(None) => missed += 1,
                Err(e) => return Err(Error::Sensor(e)),
            }
            in_flight[head] = last_reading;
            // A wrap-around instead of `%`: a division per sample costs more than the plant.
            head += 1;
            if head == in_flight.len() {
                head = 0;
            }
            // After the write, `head` is the oldest entry: the one `latency` readings back.
            seen = in_flight[head];
            let command = controller.update(ri, seen);
            saturated = config.limit.is_saturated(command);
            u_applied = config.limit.apply(command);
        }
        sensor.drive(u_applied);
        plant.step(u_applied);
        trace.t_s.push(t);
        trace.y.push(y);
        trace.e.push(ri - config.alpha * y);
        trace.u.push(u_applied);
        trace.saturated.push(saturated);
        trace.measured.push(seen);
        trace.parameters.extend_from_slice(controller.parameters());
    }
    trace.measurements = measurements;
    trace.missed = missed;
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
        let config = LoopConfig::builder(ts)
            .sensor(
                ModelSensor::builder()
                    .rate_hz(60.0)
                    .latency(17)
                    .build()
                    .unwrap(),
            )
            .build()
            .unwrap();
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
            .limit(Limit::none())
            .build()
            .unwrap();
        let config = LoopConfig::builder(ts)
            .limit(Limit::none())
            .build()
            .unwrap();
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
        assert!(LoopConfig::builder(1e-3).alpha(f64::NAN).build().is_err());
        assert!(
            LoopConfig::builder(1e-3)
                .divergence_limit(0.0)
                .build()
                .is_err()
        );
        assert!(ModelSensor::builder().rate_hz(-60.0).build().is_err());
        assert!(ModelSensor::builder().noise(-1.0, 1).build().is_err());
        assert!(ModelSensor::builder().quantization(0.0).build().is_err());
    }

    #[test]
    fn noise_and_quantization_reach_the_controller_only() {
        let ts = 1e-3;
        let mut plant = model::paper_model(ts).unwrap().simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let sensor = ModelSensor::builder()
            .noise(2e-5, 3)
            .quantization(9e-5)
            .build()
            .unwrap();
        let config = LoopConfig::builder(ts).sensor(sensor).build().unwrap();
        let trace = simulate(&mut plant, &mut pid, &vec![1.0; 3000], &config).unwrap();
        // The loop still holds the setpoint on average within the quantum (0.09 mm).
        let tail: f64 = trace.e[2000..].iter().sum::<f64>() / 1000.0;
        assert!(tail.abs() < 0.09, "{tail}");
    }
}
