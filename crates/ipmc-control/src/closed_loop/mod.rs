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
//! use ipmc_control::closed_loop::{LoopOptions, simulate};
//! use ipmc_control::pid::Pid;
//! use ipmc_plant::{model, signals::Signal};
//!
//! let mut plant = model::paper_model_mm(1e-3)?.fixed_simulator::<2>()?;
//! let mut pid = Pid::paper(0.05, 30.0, 0.0, 1e-3)?;
//! let r = Signal::step(1.0, 0.0)?.sample(1e-3, 2.0)?;
//! let trace = simulate(&mut plant, &mut pid, &r, &LoopOptions::new(1e-3)?)?;
//! assert!((trace.e.last().unwrap()).abs() < 0.02); // within 2 % of the 1 mm setpoint
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A sensor of one's own — here one that misses every third measurement:
//!
//! ```
//! use ipmc_control::closed_loop::{LoopOptions, Sensor, SensorError, run};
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
//! let mut plant = model::paper_model_mm(1e-3)?.simulator();
//! let mut pid = Pid::paper(0.05, 30.0, 0.0, 1.0 / 60.0)?;
//! let trace = run(&mut plant, &mut pid, &mut Flaky(0), &vec![1.0; 3000], &LoopOptions::new(1e-3)?)?;
//! assert_eq!((trace.measurements, trace.missed), (180, 60));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod engine;
mod observer;
mod options;
mod sensor;
mod trace;

pub use observer::{Observer, Sample};
pub use options::{LoopOptions, LoopOptionsBuilder};
pub use sensor::{ModelSensor, ModelSensorBuilder, Sensor, SensorError};
pub use trace::Trace;

use ipmc_plant::{DiscreteSystem, InvalidParameter};

use crate::controller::Controller;
use crate::{Error, Result};

/// Runs the closed loop from rest with `config`'s modelled sensor ([`LoopOptionsBuilder::sensor`],
/// a fresh copy) over the reference `r`, one value per plant sample.
///
/// # Errors
/// As [`run`].
pub fn simulate<P, C>(
    plant: &mut P,
    controller: &mut C,
    r: &[f64],
    config: &LoopOptions,
) -> Result<Trace>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
{
    simulate_observed(plant, controller, r, config, &mut ())
}

/// [`simulate`] with an [`Observer`] called after every sample (progress, early stop).
///
/// # Errors
/// As [`run`].
pub fn simulate_observed<P, C, O>(
    plant: &mut P,
    controller: &mut C,
    r: &[f64],
    config: &LoopOptions,
    observer: &mut O,
) -> Result<Trace>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
    O: Observer + ?Sized,
{
    // A sensor without noise or quantisation reads the true output: its own copy of the loop.
    match config.sensor().exact() {
        Some(mut exact) => run_observed(plant, controller, &mut exact, r, config, observer),
        None => run_observed(
            plant,
            controller,
            &mut config.sensor().clone(),
            r,
            config,
            observer,
        ),
    }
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
/// `|y|` exceeds the divergence limit (reported, not left to overflow); [`Error::Sensor`]
/// when the sensor fails.
pub fn run<P, C, S>(
    plant: &mut P,
    controller: &mut C,
    sensor: &mut S,
    r: &[f64],
    config: &LoopOptions,
) -> Result<Trace>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
    S: Sensor + ?Sized,
{
    run_observed(plant, controller, sensor, r, config, &mut ())
}

/// [`run`] with an [`Observer`] called after every sample, once it is recorded: it sees the
/// loop's progress and may stop it (the trace then ends with that sample). With `&mut ()` it
/// is [`run`], at the same speed.
///
/// # Errors
/// As [`run`].
pub fn run_observed<P, C, S, O>(
    plant: &mut P,
    controller: &mut C,
    sensor: &mut S,
    r: &[f64],
    config: &LoopOptions,
    observer: &mut O,
) -> Result<Trace>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
    S: Sensor + ?Sized,
    O: Observer + ?Sized,
{
    if r.is_empty() {
        return Err(Error::InvalidParameter(InvalidParameter {
            name: "reference length",
            value: 0.0,
            expected: "at least one sample",
        }));
    }
    if let Some(bad) = r.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter(InvalidParameter {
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
    let mut trace = Trace::for_run(config, r, controller.parameters().len());
    let delayed = sensor.latency() > 0;
    let parts = engine::Parts {
        plant,
        controller,
        sensor,
        observer,
    };
    let t = &mut trace;
    match (period_s, delayed) {
        (None, false) => engine::samples::<_, _, _, _, false, false>(parts, r, config, 0.0, t),
        (None, true) => engine::samples::<_, _, _, _, false, true>(parts, r, config, 0.0, t),
        (Some(p), false) => engine::samples::<_, _, _, _, true, false>(parts, r, config, p, t),
        (Some(p), true) => engine::samples::<_, _, _, _, true, true>(parts, r, config, p, t),
    }?;
    Ok(trace)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pid::Pid;
    use approx::assert_relative_eq;
    use ipmc_plant::{Limit, model};

    #[test]
    fn pid_on_the_paper_plant_matches_a_hand_loop() {
        let ts = 1e-3;
        let h = model::paper_model_mm(ts).unwrap();
        let r = vec![1.0; 3000];
        let mut plant = h.fixed_simulator::<2>().unwrap();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let trace = simulate(&mut plant, &mut pid, &r, &LoopOptions::new(ts).unwrap()).unwrap();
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
        let mut plant = model::paper_model_mm(ts).unwrap().simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let config = LoopOptions::builder(ts)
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
        let mut plant = model::paper_model_mm(ts).unwrap().simulator();
        // Positive feedback: a negative proportional gain and no limit.
        let mut pid = Pid::builder(ts)
            .gains(-50.0, 0.0, 0.0)
            .limit(Limit::none())
            .build()
            .unwrap();
        let config = LoopOptions::builder(ts)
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
        let mut plant = model::paper_model_mm(1e-3).unwrap().simulator();
        let mut pid = Pid::paper(0.1, 1.0, 0.0, 1e-3).unwrap();
        let config = LoopOptions::new(1e-3).unwrap();
        assert!(simulate(&mut plant, &mut pid, &[], &config).is_err());
        assert!(simulate(&mut plant, &mut pid, &[1.0, f64::NAN], &config).is_err());
        assert!(LoopOptions::new(0.0).is_err());
        assert!(
            LoopOptions::builder(1e-3)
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
        let mut plant = model::paper_model_mm(ts).unwrap().simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let sensor = ModelSensor::builder()
            .noise(0.02, 3)
            .quantization(0.09)
            .build()
            .unwrap();
        let config = LoopOptions::builder(ts).sensor(sensor).build().unwrap();
        let trace = simulate(&mut plant, &mut pid, &vec![1.0; 3000], &config).unwrap();
        // The loop still holds the setpoint on average within the quantum (0.09 mm).
        let tail: f64 = trace.e[2000..].iter().sum::<f64>() / 1000.0;
        assert!(tail.abs() < 0.09, "{tail}");
    }

    #[test]
    fn an_observer_sees_every_sample_and_stops_the_loop() {
        let ts = 1e-3;
        let h = model::paper_model_mm(ts).unwrap();
        let config = LoopOptions::new(ts).unwrap();
        let r = vec![1.0; 2000];
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let full = simulate(&mut h.simulator(), &mut pid, &r, &config).unwrap();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let mut seen = Vec::new();
        let mut first_hundred = |s: &Sample| {
            seen.push((s.index, s.u_v, s.e));
            s.index < 99
        };
        let part = simulate_observed(
            &mut h.simulator(),
            &mut pid,
            &r,
            &config,
            &mut first_hundred,
        )
        .unwrap();
        assert_eq!(part.e.len(), 100);
        assert_eq!(part.r.len(), 100);
        assert_eq!(part.measurements, 100);
        assert_eq!(part.u[..], full.u[..100]);
        assert_eq!(seen.len(), 100);
        for (i, &(index, u, e)) in seen.iter().enumerate() {
            assert_eq!(index, i);
            assert_eq!(u.to_bits(), full.u[i].to_bits());
            assert_eq!(e.to_bits(), full.e[i].to_bits());
        }
    }

    #[test]
    fn the_exact_copy_of_the_loop_matches_the_modelled_sensor() {
        // A sensor with a zero-width quantiser would be exact too; compare the exact copy of
        // the loop with the general one through a sensor of the caller's, at a rate and a
        // latency.
        struct Plain(ModelSensor);
        impl Sensor for Plain {
            fn rate_hz(&self) -> Option<f64> {
                self.0.rate_hz()
            }
            fn latency(&self) -> usize {
                self.0.latency()
            }
            fn measure(
                &mut self,
                t_s: f64,
                y: f64,
            ) -> std::result::Result<Option<f64>, SensorError> {
                self.0.measure(t_s, y)
            }
        }
        let ts = 1e-3;
        let h = model::paper_model_mm(ts).unwrap();
        let r = vec![1.0; 1500];
        for (rate, latency) in [(None, 0), (None, 3), (Some(60.0), 0), (Some(60.0), 2)] {
            let mut sensor = ModelSensor::builder().latency(latency);
            if let Some(rate) = rate {
                sensor = sensor.rate_hz(rate);
            }
            let sensor = sensor.build().unwrap();
            let config = LoopOptions::builder(ts)
                .sensor(sensor.clone())
                .build()
                .unwrap();
            let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
            let fast = simulate(&mut h.simulator(), &mut pid, &r, &config).unwrap();
            let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
            let general = run(
                &mut h.simulator(),
                &mut pid,
                &mut Plain(sensor),
                &r,
                &config,
            )
            .unwrap();
            assert_eq!(fast, general, "{rate:?} {latency}");
        }
    }

    #[cfg(feature = "serde")]
    #[test]
    fn the_trace_and_its_hold_serialize() {
        let ts = 1e-3;
        let mut plant = model::paper_model_mm(ts).unwrap().simulator();
        let mut pid = Pid::paper(0.05, 30.0, 0.0, ts).unwrap();
        let trace = simulate(
            &mut plant,
            &mut pid,
            &[1.0; 10],
            &LoopOptions::new(ts).unwrap(),
        )
        .unwrap();
        let json = serde_json::to_value(&trace).unwrap();
        assert_eq!(json["e"].as_array().unwrap().len(), 10);
        let hold = crate::metrics::hold_time(&trace, crate::metrics::Band::PAPER, 1.0);
        assert!(
            serde_json::to_value(hold)
                .unwrap()
                .get("held_to_end")
                .is_some()
        );
    }
}
