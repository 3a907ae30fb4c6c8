//! Sparsity patterns in compressed column storage (CasADi's own layout).

/// A `rows x cols` pattern: the nonzeros of column `j` are at rows `row[colind[j]..colind[j+1]]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sparsity {
    pub rows: usize,
    pub cols: usize,
    pub colind: Vec<usize>,
    pub row: Vec<usize>,
}

impl Sparsity {
    pub(crate) fn from_ccs(rows: usize, cols: usize, colind: Vec<i64>, row: Vec<i64>) -> Self {
        Sparsity {
            rows,
            cols,
            colind: colind.into_iter().map(|v| v as usize).collect(),
            row: row.into_iter().map(|v| v as usize).collect(),
        }
    }

    /// A dense pattern.
    pub fn dense(rows: usize, cols: usize) -> Self {
        Sparsity {
            rows,
            cols,
            colind: (0..=cols).map(|j| j * rows).collect(),
            row: (0..cols).flat_map(|_| 0..rows).collect(),
        }
    }

    /// The pattern of the given (row, col) positions (duplicates merged); `order` maps each
    /// input position to its nonzero index in storage order (column-major, rows ascending).
    pub fn from_triplets(
        rows: usize,
        cols: usize,
        entries: &[(usize, usize)],
    ) -> (Self, Vec<usize>) {
        let mut sorted: Vec<(usize, usize)> = entries.iter().map(|&(r, c)| (c, r)).collect();
        sorted.sort_unstable();
        sorted.dedup();
        let mut colind = vec![0usize; cols + 1];
        for &(c, _) in &sorted {
            colind[c + 1] += 1;
        }
        for j in 0..cols {
            colind[j + 1] += colind[j];
        }
        let row = sorted.iter().map(|&(_, r)| r).collect();
        let order = entries
            .iter()
            .map(|&(r, c)| sorted.binary_search(&(c, r)).expect("entry present"))
            .collect();
        (
            Sparsity {
                rows,
                cols,
                colind,
                row,
            },
            order,
        )
    }

    /// Number of structural nonzeros.
    pub fn nnz(&self) -> usize {
        self.row.len()
    }

    /// The (row, col) position of every nonzero, in storage order.
    pub fn triplets(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::with_capacity(self.nnz());
        for j in 0..self.cols {
            for k in self.colind[j]..self.colind[j + 1] {
                out.push((self.row[k], j));
            }
        }
        out
    }

    /// Scatter nonzeros into a dense row-major `rows x cols` matrix (Vec of rows).
    pub fn to_dense(&self, nz: &[f64]) -> Vec<Vec<f64>> {
        let mut m = vec![vec![0.0; self.cols]; self.rows];
        for (k, (i, j)) in self.triplets().into_iter().enumerate() {
            m[i][j] = nz[k];
        }
        m
    }

    /// True if every element is structurally nonzero.
    pub fn is_dense(&self) -> bool {
        self.nnz() == self.rows * self.cols
    }
}
