//! The settings of the loop: [`LoopOptions`] and its builder.

use ipmc_plant::{InvalidParameter, Limit};

use super::ModelSensor;
use crate::Result;

/// Settings of the loop ([`simulate`](super::simulate), [`run`](super::run)), made by [`LoopOptions::builder`].
#[derive(Debug, Clone)]
pub struct LoopOptions {
    ts_s: f64,
    limit: Limit,
    sensor: ModelSensor,
    divergence: f64,
}

/// The settings of a [`LoopOptions`]: plain setters, checked by [`LoopOptionsBuilder::build`].
#[derive(Debug, Clone)]
pub struct LoopOptionsBuilder {
    config: LoopOptions,
}

impl LoopOptionsBuilder {
    /// The drive limit (default the paper's ±3 V; [`Limit::none`] for its runs "without
    /// saturation").
    pub fn limit(mut self, limit: Limit) -> Self {
        self.config.limit = limit;
        self
    }

    /// The modelled sensor [`simulate`](super::simulate) measures with (a fresh copy each run, so noise
    /// streams restart); [`run`](super::run) takes its sensor as an argument instead. Default ideal.
    pub fn sensor(mut self, sensor: ModelSensor) -> Self {
        self.config.sensor = sensor;
        self
    }

    /// `|y|` (mm) above which the loop is declared diverged (default 1e6 mm, a kilometre: far
    /// beyond any strip, far below overflow).
    pub fn divergence_limit(mut self, limit: f64) -> Self {
        self.config.divergence = limit;
        self
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming `ts_s` or `divergence_limit` unless
    /// finite and > 0.
    pub fn build(self) -> Result<LoopOptions> {
        let c = self.config;
        InvalidParameter::check("ts_s", c.ts_s, "a sample period > 0", |t| t > 0.0)?;
        InvalidParameter::check("divergence_limit", c.divergence, "a magnitude > 0", |l| {
            l > 0.0
        })?;
        Ok(c)
    }
}

impl LoopOptions {
    /// The settings of a loop at plant sample period `ts_s`: the paper's ±3 V limit, an ideal
    /// sensor.
    pub fn builder(ts_s: f64) -> LoopOptionsBuilder {
        LoopOptionsBuilder {
            config: Self {
                ts_s,
                limit: Limit::default(),
                sensor: ModelSensor::ideal(),
                divergence: 1e6,
            },
        }
    }

    /// Every default at `ts_s` ([`LoopOptions::builder`]).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `ts_s > 0`.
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

    /// The modelled sensor [`simulate`](super::simulate) measures with.
    pub fn sensor(&self) -> &ModelSensor {
        &self.sensor
    }

    /// `|y|` (mm) above which the loop is declared diverged.
    pub fn divergence_limit(&self) -> f64 {
        self.divergence
    }
}
