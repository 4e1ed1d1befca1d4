//! What the controller sees of the plant: the [`Sensor`] trait and the modelled [`ModelSensor`].

use ipmc_plant::InvalidParameter;
use ipmc_plant::sensors::{GaussianNoise, Quantizer};

use crate::Result;

/// What a [`Sensor`] reports when it cannot measure for a reason of its own (a renderer or
/// tracker failure, a broken link): the loop stops with [`Error::Sensor`](crate::Error::Sensor).
pub type SensorError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What the controller sees of the plant, and when.
///
/// The loop ([`run`](super::run)) owns the timing: it asks for a measurement at the sensor's rate, keeps the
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

    /// The reading at `t_s` of a plant whose true output is `y` (mm), in mm;
    /// `None` for a missed measurement (the loop repeats the last reading).
    ///
    /// # Errors
    /// Whatever stops the sensor for good; the loop ends with [`Error::Sensor`](crate::Error::Sensor).
    fn measure(&mut self, t_s: f64, y: f64) -> std::result::Result<Option<f64>, SensorError>;

    /// The voltage applied to the plant over the coming sample, at every plant sample (for a
    /// sensor that follows the drive, such as a camera choosing its regions from the current).
    /// The default ignores it.
    fn drive(&mut self, u_v: f64) {
        let _ = u_v;
    }
}

/// The modelled sensor of [`simulate`](super::simulate): the plant's true output with optional noise and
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
    /// Gaussian noise of standard deviation `sigma` (mm), seeded.
    pub fn noise(mut self, sigma: f64, seed: u64) -> Self {
        self.noise = Some((sigma, seed));
        self
    }

    /// Quantises the measurement to multiples of `step` (mm), e.g. one camera pixel.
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
    /// As [`GaussianNoise::new`] and [`Quantizer::new`]; [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming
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

impl ModelSensor {
    /// The sensor without its noise and quantisation when it has neither: it reads the true
    /// output, so the loop runs a copy of itself without them.
    pub(super) fn exact(&self) -> Option<Exact> {
        (self.noise.is_none() && self.quantizer.is_none()).then_some(Exact {
            rate_hz: self.rate_hz,
            latency: self.latency,
        })
    }
}

/// A [`ModelSensor`] without noise or quantisation: the true output at its rate and latency.
#[derive(Debug, Clone, Copy)]
pub(super) struct Exact {
    rate_hz: Option<f64>,
    latency: usize,
}

impl Sensor for Exact {
    fn rate_hz(&self) -> Option<f64> {
        self.rate_hz
    }

    fn latency(&self) -> usize {
        self.latency
    }

    #[inline(always)]
    fn measure(&mut self, _t_s: f64, y: f64) -> std::result::Result<Option<f64>, SensorError> {
        Ok(Some(y))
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
