//! Sparse matrices assembled column by column for clarabel (compressed sparse columns): the
//! one assembly the hold-time bound's LP and the MPC's QP share.

use clarabel::algebra::CscMatrix;

/// A `rows × (columns so far)` matrix in compressed sparse columns, built in column order.
pub(crate) struct Columns {
    rows: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
}

impl Columns {
    /// An empty matrix with `rows` rows, room for `columns` columns and `nonzeros` entries.
    pub(crate) fn new(rows: usize, columns: usize, nonzeros: usize) -> Self {
        let mut colptr = Vec::with_capacity(columns + 1);
        colptr.push(0);
        Self {
            rows,
            colptr,
            rowval: Vec::with_capacity(nonzeros),
            nzval: Vec::with_capacity(nonzeros),
        }
    }

    /// `value` at `row` of the current column (rows in increasing order within a column).
    pub(crate) fn push(&mut self, row: usize, value: f64) {
        self.rowval.push(row);
        self.nzval.push(value);
    }

    /// `value` at `row` and `−value` at `row + 1`: the pair of rows of a two-sided bound
    /// `lo ≤ aᵀx ≤ hi` written as `aᵀx ≤ hi`, `−aᵀx ≤ −lo`.
    pub(crate) fn push_pair(&mut self, row: usize, value: f64) {
        self.push(row, value);
        self.push(row + 1, -value);
    }

    /// Closes the current column (possibly empty) and opens the next.
    pub(crate) fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }

    /// The matrix of the closed columns.
    pub(crate) fn build(self) -> CscMatrix<f64> {
        let cols = self.colptr.len() - 1;
        CscMatrix::new(self.rows, cols, self.colptr, self.rowval, self.nzval)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_assemble_as_clarabel_expects() {
        // [[1, 0], [-1, 0], [0, 2]]
        let mut a = Columns::new(3, 2, 3);
        a.push_pair(0, 1.0);
        a.end_column();
        a.push(2, 2.0);
        a.end_column();
        let m = a.build();
        assert_eq!((m.m, m.n), (3, 2));
        assert_eq!(m.colptr, vec![0, 2, 3]);
        assert_eq!(m.rowval, vec![0, 1, 2]);
        assert_eq!(m.nzval, vec![1.0, -1.0, 2.0]);
        assert!(m.check_format().is_ok());
    }
}
