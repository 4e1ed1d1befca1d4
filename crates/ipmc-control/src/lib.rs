//! # ipmc-control: holding an IPMC tip under the ±3 V limit
//!
//! The paper's central control question: how long can the tip be held at a setpoint before the
//! drive voltage reaches ±3 V, above which the strip is destroyed? This crate has the pieces to
//! ask it of any plant:
//!
//! - [`Controller`]: one `update(r, y)` per sample, `reset`, no allocation.
//! - [`pid::Pid`]: the paper's discrete PID (Fig. 5) exactly — `e = r − y` (mm; its α = 1000 folded
//!   into the plant, [`ipmc_plant::model::paper_model_mm`]), output
//!   clamped to ±3 V, no anti-windup — plus derivative filter, derivative on measurement,
//!   anti-windup and bumpless gain changes.
//! - [`closed_loop::simulate`]: plant (any [`ipmc_plant::DiscreteSystem`]), controller, limit
//!   and a [`closed_loop::Sensor`] (modelled: noise, quantisation, latency, a 60 fps camera rate; or the caller's own, through [`closed_loop::run`]),
//!   recorded into a [`closed_loop::Trace`]; a diverging loop is reported, not left to
//!   overflow.
//! - [`metrics::hold_time`]: settled into ±2 % for ≥ 1 s, then the first exit — and when the
//!   command first reached the limit; [`metrics::summarize`]: IAE, ISE, MSE, overshoot,
//!   settling time, effort.
//!
//! ```
//! use ipmc_control::{closed_loop::{LoopOptions, simulate}, metrics, pid::Pid};
//! use ipmc_plant::IpmcModel;
//!
//! // A fully relaxing strip (β = 1, τr = 4.8 s) held at 5 mm by the paper's PID at 1 kHz.
//! let strip = IpmcModel::default().discretize(1e-3)?;
//! let mut plant = strip.fixed_simulator::<2>()?;
//! let mut pid = Pid::paper(0.5, 20.0, 0.0, 1e-3)?;
//! let r = vec![5.0; 20_000];
//! let trace = simulate(&mut plant, &mut pid, &r, &LoopOptions::new(1e-3)?)?;
//! let hold = metrics::hold_time(&trace, metrics::Band::PAPER, metrics::DEFAULT_DWELL_S);
//! // The voltage climbs as (r/K)(1 + t/τr) until it saturates, and the tip lets go.
//! let t = hold.hold_time_s.unwrap();
//! assert!(t > 11.0 && t < 14.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! - [`taguchi`]: orthogonal arrays L9/L18/L27, S/N ratios, main effects and iterative range
//!   refinement ([`taguchi::TaguchiSearch`]), rows evaluated in parallel.
//!
//! - [`mrac::Mrac`]: a model-reference adaptive controller with four parameters and one
//!   adaptation gain each (MIT rule, or a normalised law that stays bounded for any gain), the
//!   reference model and the projection documented in the module.
//!
//! - [`tune`]: Taguchi tuning of the PID gains and the MRAC's γ against the MSE, the hold time
//!   or a saturation-penalised MSE, on closed-loop runs (linearly unstable PID gains rejected).
//!
//! - [`bound::hold_bound`]: beyond the paper, the longest *any* controller can hold a setpoint
//!   within a band under the limit — a least-peak-voltage LP per horizon on clarabel, closed
//!   on by regula falsi — with the optimal input; `None` when the setpoint cannot be held.
//!
//! - [`mpc::Mpc`]: a constrained MPC (hard input limits, soft band, move blocking, the QP set
//!   up once) whose cost is the peak voltage after settling: it reaches the bound to < 1 %.
//!   Its QP is solved by a warm-started dense interior-point path, KKT-checked each sample
//!   with clarabel as the fallback: ~0.1 ms a step at 60 Hz and at 1 kHz.
//!
//! `crates/ipmc-paper/examples/paper_control.rs` reproduces the paper's simulated findings — and shows that
//! eq. (2) as printed cannot saturate — with the figures drawn by `ipmc_paper::figure`.

pub mod bound;
pub mod closed_loop;
pub mod controller;
mod error;
pub mod metrics;
pub mod mpc;
mod mpc_qp;
pub mod mrac;
pub mod pid;
mod realization;
mod sparse;
pub mod taguchi;
pub mod tune;

pub use controller::Controller;
pub use error::{Error, Result};
pub use ipmc_plant;
