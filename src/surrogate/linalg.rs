//! Dense matrices stored row-major for serialisation, with conversions to `faer` for the
//! factorisations (SVD, QR). faer runs sequentially (`Par::Seq`) so results are reproducible.
use faer::Mat;
use serde::{Deserialize, Serialize};

/// A dense row-major matrix (serialises as a list of rows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "Vec<Vec<f64>>", into = "Vec<Vec<f64>>")]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl From<Vec<Vec<f64>>> for Matrix {
    fn from(r: Vec<Vec<f64>>) -> Self {
        let rows = r.len();
        let cols = r.first().map(|v| v.len()).unwrap_or(0);
        let data = r.into_iter().flatten().collect::<Vec<_>>();
        // A ragged list is kept as-is in length and caught by `check`.
        Matrix { rows, cols, data }
    }
}

impl From<Matrix> for Vec<Vec<f64>> {
    fn from(m: Matrix) -> Self {
        (0..m.rows).map(|i| m.row(i).to_vec()).collect()
    }
}

impl Matrix {
    /// The entries in column-major order (CasADi's dense layout).
    pub fn col_major(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.data.len());
        for j in 0..self.cols {
            for i in 0..self.rows {
                v.push(self.get(i, j));
            }
        }
        v
    }
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Matrix {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }
    pub fn identity(n: usize) -> Self {
        let mut m = Self::zeros(n, n);
        for i in 0..n {
            m.data[i * n + i] = 1.0;
        }
        m
    }
    pub fn from_fn(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Matrix { rows, cols, data }
    }
    /// Shape and finiteness check (after deserialisation).
    pub fn check(&self, rows: usize, cols: usize, what: &str) -> anyhow::Result<()> {
        if self.rows != rows || self.cols != cols || self.data.len() != rows * cols {
            anyhow::bail!(
                "{what}: expected a {rows}x{cols} matrix, found {}x{} with {} values",
                self.rows,
                self.cols,
                self.data.len()
            );
        }
        if let Some(v) = self.data.iter().find(|v| !v.is_finite()) {
            anyhow::bail!("{what}: contains {v}");
        }
        Ok(())
    }
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
    pub fn mul_vec(&self, v: &[f64]) -> Vec<f64> {
        (0..self.rows)
            .map(|i| self.row(i).iter().zip(v).map(|(a, b)| a * b).sum())
            .collect()
    }
    pub fn matmul(&self, o: &Matrix) -> Matrix {
        let mut out = Matrix::zeros(self.rows, o.cols);
        for i in 0..self.rows {
            for k in 0..self.cols {
                let a = self.get(i, k);
                if a != 0.0 {
                    for j in 0..o.cols {
                        out.data[i * o.cols + j] += a * o.get(k, j);
                    }
                }
            }
        }
        out
    }
    pub fn transpose(&self) -> Matrix {
        Matrix::from_fn(self.cols, self.rows, |i, j| self.get(j, i))
    }
    pub fn to_faer(&self) -> Mat<f64> {
        Mat::from_fn(self.rows, self.cols, |i, j| self.get(i, j))
    }
    pub fn from_faer(m: faer::MatRef<'_, f64>) -> Matrix {
        Matrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
    }
    /// Columns c0..c1.
    pub fn cols_range(&self, c0: usize, c1: usize) -> Matrix {
        Matrix::from_fn(self.rows, c1 - c0, |i, j| self.get(i, c0 + j))
    }
    /// Rows r0..r1.
    pub fn rows_range(&self, r0: usize, r1: usize) -> Matrix {
        Matrix::from_fn(r1 - r0, self.cols, |i, j| self.get(r0 + i, j))
    }
    /// Max |a_ij - b_ij|.
    pub fn max_abs_diff(&self, o: &Matrix) -> f64 {
        self.data
            .iter()
            .zip(&o.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }
}

/// Make faer deterministic (single-threaded); call once before factorisations.
pub fn sequential() {
    faer::set_global_parallelism(faer::Par::Seq);
}

/// Thin SVD: (U, singular values, V) with singular values non-increasing.
pub fn thin_svd(m: &Matrix) -> anyhow::Result<(Matrix, Vec<f64>, Matrix)> {
    sequential();
    let f = m.to_faer();
    let svd = f
        .thin_svd()
        .map_err(|e| anyhow::anyhow!("SVD did not converge: {e:?}"))?;
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    Ok((Matrix::from_faer(svd.U()), s, Matrix::from_faer(svd.V())))
}

/// Least-squares solution X of A X = B (A tall, full column rank), by Householder QR.
pub fn lstsq(a: &Matrix, b: &Matrix) -> Matrix {
    use faer::linalg::solvers::SolveLstsq;
    sequential();
    let qr = a.to_faer().col_piv_qr();
    let x = qr.solve_lstsq(b.to_faer());
    Matrix::from_faer(x.as_ref())
}

/// Moore-Penrose pseudo-inverse by SVD with relative cut-off `rcond`.
pub fn pinv(m: &Matrix, rcond: f64) -> anyhow::Result<Matrix> {
    let (u, s, v) = thin_svd(m)?;
    let cut = rcond * s.first().copied().unwrap_or(0.0);
    let mut out = Matrix::zeros(m.cols, m.rows);
    for (k, &sk) in s.iter().enumerate() {
        if sk > cut {
            for i in 0..m.cols {
                for j in 0..m.rows {
                    out.data[i * m.rows + j] += v.get(i, k) * u.get(j, k) / sk;
                }
            }
        }
    }
    Ok(out)
}
