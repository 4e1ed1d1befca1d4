//! [`Num`]: a float printed readably and exactly.

/// Displays an `f64` in its shortest form that reads back to the same value, in positional
/// notation from 10⁻⁵ up to 10⁹ (`0.001`, `14.41`, `120`) and in scientific notation otherwise
/// (`1e308`, `2.5e-9`, `1e11`), never with hundreds of zeros as `{}` prints `1e308`.
///
/// ```
/// use ipmc_plant::Num;
/// assert_eq!(Num(14.41).to_string(), "14.41");
/// assert_eq!(Num(1e308).to_string(), "1e308");
/// assert_eq!(Num(-2.5e-9).to_string(), "-2.5e-9");
/// assert_eq!(Num(f64::NAN).to_string(), "NaN");
/// assert_eq!(Num(2e7).to_string(), "20000000");
/// let v = 0.1 + 0.2;
/// assert_eq!(Num(v).to_string().parse::<f64>().unwrap(), v);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        let a = v.abs();
        if !v.is_finite() || a == 0.0 || (1e-5..1e9).contains(&a) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}
