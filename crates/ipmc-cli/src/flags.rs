//! Flags read into named types (instead of bare tuples and arrays).

use ipmc::control::pid::PidGains;

use crate::{CliError, parse_coefficients};

/// The PID's gains from `kp,ki,kd` given to `flag` (`--pid`).
pub(crate) fn parse_pid_gains(flag: &str, text: &str) -> Result<PidGains, CliError> {
    match parse_coefficients(flag, text)?[..] {
        [kp, ki, kd] => Ok(PidGains { kp, ki, kd }),
        _ => Err(CliError(format!("{flag}: expected kp,ki,kd"))),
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
            CliError(format!(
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
                .0
                .contains("expected kp,ki,kd")
        );
        assert!(
            parse_pid_gains("--pid", "1,x,2")
                .unwrap_err()
                .0
                .contains("\"x\"")
        );
        let m = MracGammas::parse("--gammas", "1,2,3,4").unwrap();
        assert_eq!(m.named()[3].0, "gamma4");
        assert!(
            MracGammas::parse("--gammas", "1,2,3")
                .unwrap_err()
                .0
                .contains("got 3")
        );
    }
}
