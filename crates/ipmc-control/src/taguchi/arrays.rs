//! The orthogonal arrays: [`L9`], [`L18`], [`L27`] and [`Array`] that names them.

use std::fmt;

/// Number of levels of every factor: low (0), middle (1), high (2).
pub const LEVELS: usize = 3;

/// The standard L9(3⁴) orthogonal array: 9 runs, 4 three-level columns (levels 0, 1, 2).
pub const L9: [[u8; 4]; 9] = [
    [0, 0, 0, 0],
    [0, 1, 1, 1],
    [0, 2, 2, 2],
    [1, 0, 1, 2],
    [1, 1, 2, 0],
    [1, 2, 0, 1],
    [2, 0, 2, 1],
    [2, 1, 0, 2],
    [2, 2, 1, 0],
];

/// The standard L18(2¹×3⁷) orthogonal array: 18 runs; column 0 has two levels (0, 1), columns
/// 1…7 three levels (0, 1, 2). A [`TaguchiSearch`](super::TaguchiSearch) uses only the seven 3-level columns
/// (columns 2…8 in the usual 1-based numbering), as every [`Factor`](super::Factor) has three levels.
pub const L18: [[u8; 8]; 18] = [
    [0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 1, 1, 1, 1, 1, 1],
    [0, 0, 2, 2, 2, 2, 2, 2],
    [0, 1, 0, 0, 1, 1, 2, 2],
    [0, 1, 1, 1, 2, 2, 0, 0],
    [0, 1, 2, 2, 0, 0, 1, 1],
    [0, 2, 0, 1, 0, 2, 1, 2],
    [0, 2, 1, 2, 1, 0, 2, 0],
    [0, 2, 2, 0, 2, 1, 0, 1],
    [1, 0, 0, 2, 2, 1, 1, 0],
    [1, 0, 1, 0, 0, 2, 2, 1],
    [1, 0, 2, 1, 1, 0, 0, 2],
    [1, 1, 0, 1, 2, 0, 2, 1],
    [1, 1, 1, 2, 0, 1, 0, 2],
    [1, 1, 2, 0, 1, 2, 1, 0],
    [1, 2, 0, 2, 1, 2, 0, 1],
    [1, 2, 1, 0, 2, 0, 1, 2],
    [1, 2, 2, 1, 0, 1, 2, 0],
];

/// The standard L27(3¹³) orthogonal array: 27 runs, 13 three-level columns (levels 0, 1, 2).
///
/// With a, b, c the base-3 digits of the run index, the columns are a, b, a+b, 2a+b, c, a+c,
/// 2a+c, b+c, a+b+c, 2a+b+c, 2b+c, a+2b+c, 2a+2b+c (mod 3): Taguchi's table.
pub const L27: [[u8; 13]; 27] = [
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    [0, 0, 0, 0, 2, 2, 2, 2, 2, 2, 2, 2, 2],
    [0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 2, 2, 2],
    [0, 1, 1, 1, 1, 1, 1, 2, 2, 2, 0, 0, 0],
    [0, 1, 1, 1, 2, 2, 2, 0, 0, 0, 1, 1, 1],
    [0, 2, 2, 2, 0, 0, 0, 2, 2, 2, 1, 1, 1],
    [0, 2, 2, 2, 1, 1, 1, 0, 0, 0, 2, 2, 2],
    [0, 2, 2, 2, 2, 2, 2, 1, 1, 1, 0, 0, 0],
    [1, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2],
    [1, 0, 1, 2, 1, 2, 0, 1, 2, 0, 1, 2, 0],
    [1, 0, 1, 2, 2, 0, 1, 2, 0, 1, 2, 0, 1],
    [1, 1, 2, 0, 0, 1, 2, 1, 2, 0, 2, 0, 1],
    [1, 1, 2, 0, 1, 2, 0, 2, 0, 1, 0, 1, 2],
    [1, 1, 2, 0, 2, 0, 1, 0, 1, 2, 1, 2, 0],
    [1, 2, 0, 1, 0, 1, 2, 2, 0, 1, 1, 2, 0],
    [1, 2, 0, 1, 1, 2, 0, 0, 1, 2, 2, 0, 1],
    [1, 2, 0, 1, 2, 0, 1, 1, 2, 0, 0, 1, 2],
    [2, 0, 2, 1, 0, 2, 1, 0, 2, 1, 0, 2, 1],
    [2, 0, 2, 1, 1, 0, 2, 1, 0, 2, 1, 0, 2],
    [2, 0, 2, 1, 2, 1, 0, 2, 1, 0, 2, 1, 0],
    [2, 1, 0, 2, 0, 2, 1, 1, 0, 2, 2, 1, 0],
    [2, 1, 0, 2, 1, 0, 2, 2, 1, 0, 0, 2, 1],
    [2, 1, 0, 2, 2, 1, 0, 0, 2, 1, 1, 0, 2],
    [2, 2, 1, 0, 0, 2, 1, 2, 1, 0, 1, 0, 2],
    [2, 2, 1, 0, 1, 0, 2, 0, 2, 1, 2, 1, 0],
    [2, 2, 1, 0, 2, 1, 0, 1, 0, 2, 0, 2, 1],
];

/// An orthogonal array for 3-level factors. Factors are assigned to its 3-level columns in
/// order; an array with more columns than factors uses the first ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Array {
    /// [`L9`]: 9 runs, up to 4 factors (enough for the PID's Kp, Ki, Kd and for γ1…γ4).
    #[default]
    L9,
    /// [`L18`]: 18 runs, up to 7 factors (its 2-level column is not used).
    L18,
    /// [`L27`]: 27 runs, up to 13 factors.
    L27,
}

impl Array {
    /// All arrays, smallest first.
    pub const ALL: [Self; 3] = [Self::L9, Self::L18, Self::L27];

    /// The usual name: `"L9"`, `"L18"`, `"L27"`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::L9 => "L9",
            Self::L18 => "L18",
            Self::L27 => "L27",
        }
    }

    /// Number of runs (rows).
    #[must_use]
    pub const fn runs(self) -> usize {
        match self {
            Self::L9 => L9.len(),
            Self::L18 => L18.len(),
            Self::L27 => L27.len(),
        }
    }

    /// Number of 3-level columns: the most factors the array can take (4, 7, 13).
    #[must_use]
    pub const fn columns(self) -> usize {
        match self {
            Self::L9 => 4,
            Self::L18 => 7,
            Self::L27 => 13,
        }
    }

    /// The 3-level columns of run `run` (levels 0, 1, 2), or `None` past the last run. For
    /// [`Array::L18`] the 2-level first column is left out.
    #[must_use]
    pub fn row(self, run: usize) -> Option<&'static [u8]> {
        match self {
            Self::L9 => L9.get(run).map(|r| &r[..]),
            Self::L18 => L18.get(run).map(|r| &r[1..]),
            Self::L27 => L27.get(run).map(|r| &r[..]),
        }
    }
}

impl fmt::Display for Array {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
