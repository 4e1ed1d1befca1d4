//! Flags read into library values in one place: named types instead of bare tuples, the
//! plant and the controller the flags describe, and the limits on sizes a user controls.

use clap::ValueEnum;
use ipmc::control::pid::PidGains;
use ipmc::control::{Controller, metrics::Band, mpc::Mpc, mrac::Mrac, pid::Pid};
use ipmc::plant::{IpmcModel, Limit, Num, TransferFunction, model};

use crate::CliError;

/// The PID's gains from `kp,ki,kd` given to `flag` (`--pid`).
pub(crate) fn parse_pid_gains(flag: &str, text: &str) -> Result<PidGains, CliError> {
    match parse_coefficients(flag, text)?[..] {
        [kp, ki, kd] => Ok(PidGains { kp, ki, kd }),
        _ => Err(CliError::Message(format!("{flag}: expected kp,ki,kd"))),
    }
}

/// The gains with their names, in the order `kp, ki, kd`.
pub(crate) fn named(g: &PidGains) -> [(&'static str, f64); 3] {
    [("kp", g.kp), ("ki", g.ki), ("kd", g.kd)]
}

/// The MRAC's four adaptation gains γ1…γ4: `--gammas` or `--mrac γ1,γ2,γ3,γ4`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MracGammas(pub(crate) [f64; 4]);

impl MracGammas {
    /// Parses `γ1,γ2,γ3,γ4` given to `flag`.
    pub(crate) fn parse(flag: &str, text: &str) -> Result<Self, CliError> {
        let g = parse_coefficients(flag, text)?;
        let gammas: [f64; 4] = g.as_slice().try_into().map_err(|_| {
            CliError::Message(format!(
                "{flag}: expected 4 values γ1,γ2,γ3,γ4, got {}",
                g.len()
            ))
        })?;
        Ok(Self(gammas))
    }

    /// The gains with their names, `gamma1` … `gamma4`.
    pub(crate) fn named(&self) -> [(&'static str, f64); 4] {
        let g = self.0;
        [
            ("gamma1", g[0]),
            ("gamma2", g[1]),
            ("gamma3", g[2]),
            ("gamma4", g[3]),
        ]
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ControllerKind {
    /// The paper's discrete PID (Fig. 5): e = r − y (mm), no anti-windup.
    Pid,
    /// Model-reference adaptive control with four adaptation gains (see --gammas).
    Mrac,
    /// Constrained model-predictive control that spends the least voltage the band allows
    /// (see --horizon, --blocks, --band, --settle); it approaches the hold-time bound.
    Mpc,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ModelKind {
    /// The paper's reduced model, eq. (2), the tip in mm (its α = 1000 folded in).
    Paper,
    /// The grey-box relaxing strip K/(τ1 s+1)·(τr s+1−β)/(τr s+1), ZOH-discretised.
    Relaxing,
}

/// A plant given by its coefficients: `--num`/`--den` (descending powers of z) in the plant's
/// own output unit, and `--to-mm`, the factor from that unit to mm (1000 for metres).
#[derive(Debug, Clone, Copy)]
pub(crate) struct PlantCoefficients<'a> {
    pub(crate) num: &'a str,
    pub(crate) den: &'a str,
    pub(crate) to_mm: f64,
}

/// `--num --den --to-mm`, the flags of a plant given by its coefficients.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct CoefficientFlags {
    /// Plant numerator, descending powers of z, comma-separated.
    #[arg(long, requires = "den", allow_hyphen_values = true)]
    num: Option<String>,
    /// Plant denominator, descending powers of z, comma-separated.
    #[arg(long, requires = "num", allow_hyphen_values = true)]
    den: Option<String>,
    /// With --num/--den: the factor from their output unit to mm (1: they are in mm/V; 1000
    /// for a plant in metres, the paper's α).
    #[arg(long, requires = "num", default_value_t = 1.0)]
    to_mm: f64,
}

impl CoefficientFlags {
    /// The coefficients when both are given (clap requires them together).
    pub(crate) fn coefficients(&self) -> Option<PlantCoefficients<'_>> {
        Some(PlantCoefficients {
            num: self.num.as_deref()?,
            den: self.den.as_deref()?,
            to_mm: self.to_mm,
        })
    }
}

/// The plant the flags name, the tip in mm per volt: the coefficients when given (their unit
/// folded into mm), else the model `kind` (eq. (2) with the paper's α folded in, or the
/// relaxing strip), at sample period `ts_s`.
pub(crate) fn plant_tf(
    kind: ModelKind,
    coefficients: Option<PlantCoefficients<'_>>,
    ts_s: f64,
) -> Result<TransferFunction, CliError> {
    Ok(match coefficients {
        Some(c) => TransferFunction::new(
            parse_coefficients("--num", c.num)?,
            parse_coefficients("--den", c.den)?,
            ts_s,
        )?
        .scaled(c.to_mm)?,
        None => match kind {
            ModelKind::Paper => model::paper_model_mm(ts_s)?,
            ModelKind::Relaxing => IpmcModel::default().discretize(ts_s)?,
        },
    })
}

/// The MPC's settings from its flags (`--horizon --blocks`; the band and the settling
/// allowance as the command decides); `None`: the MPC's default.
#[derive(Debug, Clone)]
pub(crate) struct MpcFlags {
    /// The plant the MPC predicts with.
    pub(crate) plant: TransferFunction,
    /// `--horizon` (s).
    pub(crate) horizon_s: Option<f64>,
    /// `--blocks`.
    pub(crate) blocks: Option<usize>,
    /// The hold band.
    pub(crate) band: Band,
    /// The settling allowance (s).
    pub(crate) settle_s: Option<f64>,
}

/// Which controller the flags ask for, with its gains.
#[derive(Debug, Clone)]
pub(crate) enum ControllerFlags {
    /// `--controller pid` with its gains.
    Pid(PidGains),
    /// `--controller mrac` with `--gammas`.
    Mrac(MracGammas),
    /// `--controller mpc`.
    Mpc(MpcFlags),
}

/// The controller of `flags` at sample period `ts_s`, clamped to `limit`.
pub(crate) fn controller(
    flags: ControllerFlags,
    ts_s: f64,
    limit: Limit,
) -> Result<Box<dyn Controller>, CliError> {
    Ok(match flags {
        ControllerFlags::Pid(g) => Box::new(
            Pid::builder(ts_s)
                .gains(g.kp, g.ki, g.kd)
                .limit(limit)
                .build()?,
        ),
        ControllerFlags::Mrac(MracGammas(gammas)) => {
            Box::new(Mrac::builder(ts_s).gammas(gammas).limit(limit).build()?)
        }
        ControllerFlags::Mpc(m) => {
            let mut b = Mpc::builder(m.plant).band(m.band).limit(limit);
            if let (Some(horizon_s), Some(blocks)) = (m.horizon_s, m.blocks) {
                check_mpc_size(horizon_s, blocks, ts_s)?;
                b = b.horizon_s(horizon_s).blocks(blocks);
            }
            if let Some(s) = m.settle_s {
                b = b.settle_s(s);
            }
            Box::new(b.build()?)
        }
    })
}

/// The most samples a run may have (2·10⁷: 5.5 h at 1 ms), so that a mistyped duration or
/// sample period is an error, not an exhausted memory.
pub(crate) const MAX_SAMPLES: f64 = 2e7;

/// Checks that `duration_s / ts_s` samples is at least one and at most [`MAX_SAMPLES`].
pub(crate) fn check_samples(duration_s: f64, ts_s: f64) -> Result<usize, CliError> {
    let n = ipmc::plant::signals::sample_count(duration_s, ts_s)?;
    if n == 0 {
        return Err(CliError::Message(format!(
            "--duration {} at --ts {} gives no samples: the duration must be at least one \
             sample period",
            Num(duration_s),
            Num(ts_s)
        )));
    }
    if n as f64 > MAX_SAMPLES {
        return Err(CliError::Message(format!(
            "--duration {} at --ts {} is {} samples, over the limit of {}",
            Num(duration_s),
            Num(ts_s),
            Num(n as f64),
            Num(MAX_SAMPLES)
        )));
    }
    Ok(n)
}

/// Parses `b0,b1,…`, naming the offending token.
pub(crate) fn parse_coefficients(flag: &str, text: &str) -> Result<Vec<f64>, CliError> {
    text.split(',')
        .map(|tok| {
            tok.trim().parse::<f64>().map_err(|_| {
                CliError::Message(format!("{flag}: cannot parse {:?} as a number", tok.trim()))
            })
        })
        .collect()
}

/// Longest MPC prediction horizon (samples): its programs grow with it.
pub(crate) const MAX_MPC_HORIZON_SAMPLES: f64 = 20_000.0;

/// Most MPC input blocks.
pub(crate) const MAX_MPC_BLOCKS: usize = 500;

/// Checks the MPC's horizon (s at `ts`) and blocks against their limits.
pub(crate) fn check_mpc_size(horizon_s: f64, blocks: usize, ts: f64) -> Result<(), CliError> {
    if !(horizon_s.is_finite() && horizon_s > 0.0) {
        return Err(CliError::Message(format!(
            "--horizon {}: expected a finite horizon > 0 s",
            Num(horizon_s)
        )));
    }
    let n = (horizon_s / ts).round();
    if n > MAX_MPC_HORIZON_SAMPLES {
        return Err(CliError::Message(format!(
            "--horizon {} s at --ts {} is {} samples, over the MPC's limit of {} samples",
            Num(horizon_s),
            Num(ts),
            Num(n),
            Num(MAX_MPC_HORIZON_SAMPLES)
        )));
    }
    if blocks > MAX_MPC_BLOCKS {
        return Err(CliError::Message(format!(
            "--blocks {blocks}: over the MPC's limit of {MAX_MPC_BLOCKS} blocks"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_parse_and_name_their_parts() {
        let g = parse_pid_gains("--pid", "0.5, 20,0").unwrap();
        assert_eq!(named(&g).map(|(n, _)| n), ["kp", "ki", "kd"]);
        assert!(
            named(&g)
                .iter()
                .zip([0.5, 20.0, 0.0])
                .all(|((_, a), b)| (a - b).abs() < 1e-15)
        );
        assert!(
            parse_pid_gains("--pid", "1,2")
                .unwrap_err()
                .to_string()
                .contains("expected kp,ki,kd")
        );
        assert!(
            parse_pid_gains("--pid", "1,x,2")
                .unwrap_err()
                .to_string()
                .contains("\"x\"")
        );
        let m = MracGammas::parse("--gammas", "1,2,3,4").unwrap();
        assert_eq!(m.named()[3].0, "gamma4");
        assert!(
            MracGammas::parse("--gammas", "1,2,3")
                .unwrap_err()
                .to_string()
                .contains("got 3")
        );
    }
}
