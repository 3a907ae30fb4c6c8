//! Dense linear algebra on nalgebra's `DMatrix<f64>`: the row-list serialisation of the
//! surrogate files, matrix-vector products on slices, and the factorisations the fits use
//! (thin SVD, least squares by QR, triangular solves) and the Lyapunov equation of the
//! stability-preserving POD projection ([`lyapunov`]).
//!
//! nalgebra is the matrix type; the two large factorisations of the fits, the thin SVD (POD
//! snapshots, the subspace ID's L32) and the QR of the subspace ID's Hankel matrix, go through
//! faer at this one boundary ([`thin_svd`], [`qr_r`]) because it is several times faster there:
//! on the BSM1 snapshot matrix (145 x 5376) the SVD takes 0.09 s with faer and 0.70 s with
//! nalgebra, singular values equal to 5e-16 relative; the QR of a 5357 x 860 Hankel matrix of
//! the BSM1 training data takes 1.0 s with faer and 5.2 s with nalgebra (measured 2026-12-17,
//! sequential, on the shared 2-core machine). The nalgebra routes are kept and cross-checked
//! against faer in the tests below.
//!
//! Every factorisation runs single-threaded, so results are reproducible bit for bit.
use anyhow::{bail, Result};
use nalgebra::{DMatrix, DVector};

/// A dense matrix of f64 (nalgebra, column-major in memory).
pub type Mat = DMatrix<f64>;

/// The matrix of a list of equally long rows.
///
/// ```
/// let m = mpc_compare::surrogate::linalg::from_rows(&[vec![1.0, 2.0], vec![3.0, 4.0]]).unwrap();
/// assert_eq!(m[(1, 0)], 3.0);
/// ```
pub fn from_rows(rows: &[Vec<f64>]) -> Result<Mat> {
    let cols = rows.first().map(|r| r.len()).unwrap_or(0);
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        bail!("matrix row {i} has {} values, row 0 has {cols}", r.len());
    }
    Ok(Mat::from_fn(rows.len(), cols, |i, j| rows[i][j]))
}

/// The 0 x 0 matrix (serde default of optional matrices).
pub fn empty() -> Mat {
    Mat::zeros(0, 0)
}

/// Whether a matrix has no entries (serde `skip_serializing_if` of optional matrices).
pub fn is_empty(m: &Mat) -> bool {
    m.is_empty()
}

/// The rows of a matrix.
pub fn to_rows(m: &Mat) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// M v for a slice v, as a Vec.
pub fn mul_vec(m: &Mat, v: &[f64]) -> Vec<f64> {
    (m * DVector::from_column_slice(v)).data.into()
}

/// Serde format of a matrix: a list of rows (`#[serde(with = "linalg::rows")]`).
pub mod rows {
    use super::Mat;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(m: &Mat, s: S) -> Result<S::Ok, S::Error> {
        super::to_rows(m).serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Mat, D::Error> {
        let r = Vec::<Vec<f64>>::deserialize(d)?;
        super::from_rows(&r).map_err(serde::de::Error::custom)
    }
}

/// Serde format of a list of matrices: a list of row lists.
pub mod rows_vec {
    use super::Mat;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(ms: &[Mat], s: S) -> Result<S::Ok, S::Error> {
        ms.iter()
            .map(super::to_rows)
            .collect::<Vec<_>>()
            .serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Mat>, D::Error> {
        let r = Vec::<Vec<Vec<f64>>>::deserialize(d)?;
        r.iter()
            .map(|m| super::from_rows(m).map_err(serde::de::Error::custom))
            .collect()
    }
}

/// Thin SVD M = U diag(s) V^T: (U, singular values non-increasing, V), by faer.
pub fn thin_svd(m: &Mat) -> Result<(Mat, Vec<f64>, Mat)> {
    thin_svd_faer(m)
}

/// Thin SVD by nalgebra (Golub-Kahan bidiagonalisation and implicit QR).
pub fn thin_svd_nalgebra(m: &Mat) -> Result<(Mat, Vec<f64>, Mat)> {
    let svd = match nalgebra::SVD::try_new(m.clone(), true, true, f64::EPSILON, 0) {
        Some(s) => s,
        None => bail!(
            "SVD of the {}x{} matrix did not converge",
            m.nrows(),
            m.ncols()
        ),
    };
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        bail!("SVD: singular vectors missing");
    };
    Ok((
        u,
        svd.singular_values.iter().copied().collect(),
        vt.transpose(),
    ))
}

/// Thin SVD by faer (sequential).
pub fn thin_svd_faer(m: &Mat) -> Result<(Mat, Vec<f64>, Mat)> {
    faer::set_global_parallelism(faer::Par::Seq);
    let f = faer::Mat::<f64>::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)]);
    let svd = f
        .thin_svd()
        .map_err(|e| anyhow::anyhow!("SVD did not converge: {e:?}"))?;
    let back = |x: faer::MatRef<'_, f64>| Mat::from_fn(x.nrows(), x.ncols(), |i, j| x[(i, j)]);
    let s = svd.S().column_vector().iter().copied().collect();
    Ok((back(svd.U()), s, back(svd.V())))
}

/// The upper-triangular factor R (min(m, n) x n) of the QR factorisation M = Q R, by faer.
pub fn qr_r(m: Mat) -> Mat {
    qr_r_faer(m)
}

/// R of M = Q R by nalgebra (Householder).
pub fn qr_r_nalgebra(m: Mat) -> Mat {
    m.qr().r()
}

/// R of M = Q R by faer (blocked Householder, sequential).
pub fn qr_r_faer(m: Mat) -> Mat {
    faer::set_global_parallelism(faer::Par::Seq);
    let f = faer::Mat::<f64>::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)]);
    let qr = f.qr();
    let r = qr.thin_R();
    Mat::from_fn(r.nrows(), r.ncols(), |i, j| r[(i, j)])
}

/// Least-squares solution X of A X = B (A tall, full column rank), by Householder QR:
/// A = Q R, X = R^-1 Q^T B.
pub fn lstsq(a: &Mat, b: &Mat) -> Result<Mat> {
    if a.nrows() < a.ncols() {
        bail!(
            "least squares needs a tall matrix, got {}x{}",
            a.nrows(),
            a.ncols()
        );
    }
    let qr = a.clone().qr();
    let rhs = qr.q().tr_mul(b);
    match qr.r().solve_upper_triangular(&rhs) {
        Some(x) => Ok(x),
        None => bail!(
            "least squares: the {}x{} matrix is rank deficient",
            a.nrows(),
            a.ncols()
        ),
    }
}

/// The solution P of the continuous Lyapunov equation A^T P + P A = -Q (A stable, Q symmetric;
/// P symmetric, and positive definite when Q is), by Bartels-Stewart on the complex Schur form.
///
/// A = Z T Z^H (Z unitary, T upper triangular; nalgebra's Schur decomposition of A as a complex
/// matrix, so the 2x2 blocks of the real Schur form are split). With Y = Z^H P Z the equation is
/// T^H Y + Y T = -Z^H Q Z =: C, solved entry by entry, columns left to right and each column top
/// to bottom:
///
/// ```text
/// (conj(t_ii) + t_jj) y_ij = c_ij - sum_{k<i} conj(t_ki) y_kj - sum_{k<j} y_ik t_kj
/// ```
///
/// then P = Re(Z Y Z^H), symmetrised. The divisor conj(lambda_i) + lambda_j vanishes only when
/// two eigenvalues of A sum to zero, never for a stable A: an error then, as is a relative
/// residual |A^T P + P A + Q|_F / (2 |A|_F |P|_F + |Q|_F) above 1e-9. O(n^3); for n = 145 a
/// few hundredths of a second.
///
/// ```
/// use mpc_compare::surrogate::linalg::{lyapunov, Mat};
/// // A = -1: -2 p = -1, p = 1/2.
/// let p = lyapunov(&Mat::from_element(1, 1, -1.0), &Mat::identity(1, 1)).unwrap();
/// assert!((p[(0, 0)] - 0.5).abs() < 1e-15);
/// ```
pub fn lyapunov(a: &Mat, q: &Mat) -> Result<Mat> {
    use nalgebra::Complex;
    let n = a.nrows();
    if a.ncols() != n || q.shape() != (n, n) {
        bail!(
            "Lyapunov equation: A is {}x{} and Q {}x{}, both must be n x n",
            a.nrows(),
            a.ncols(),
            q.nrows(),
            q.ncols()
        );
    }
    if !a.iter().chain(q.iter()).all(|v| v.is_finite()) {
        bail!("Lyapunov equation: A or Q has a non-finite entry");
    }
    if n == 0 {
        return Ok(Mat::zeros(0, 0));
    }
    let ac = a.map(|v| Complex::new(v, 0.0));
    let Some(schur) = nalgebra::Schur::try_new(ac, f64::EPSILON, 1000 * n) else {
        bail!("Lyapunov equation: the Schur decomposition of the {n}x{n} matrix did not converge");
    };
    let (z, t) = schur.unpack();
    let qc = q.map(|v| Complex::new(v, 0.0));
    let c = -(z.adjoint() * qc * &z);
    let mut y = nalgebra::DMatrix::<Complex<f64>>::zeros(n, n);
    let scale = t.iter().map(|v| v.norm()).fold(0.0, f64::max);
    for j in 0..n {
        for i in 0..n {
            let mut s = c[(i, j)];
            for k in 0..i {
                s -= t[(k, i)].conj() * y[(k, j)];
            }
            for k in 0..j {
                s -= y[(i, k)] * t[(k, j)];
            }
            let den = t[(i, i)].conj() + t[(j, j)];
            if den.norm() <= 1e-14 * scale {
                bail!(
                    "Lyapunov equation: eigenvalues {:.3e} and {:.3e} of A sum to zero (A is not stable)",
                    t[(i, i)],
                    t[(j, j)]
                );
            }
            y[(i, j)] = s / den;
        }
    }
    let pc = &z * y * z.adjoint();
    let p = Mat::from_fn(n, n, |i, j| 0.5 * (pc[(i, j)].re + pc[(j, i)].re));
    let res = (a.transpose() * &p + &p * a + q).norm();
    let rel = res / (2.0 * a.norm() * p.norm() + q.norm());
    if !rel.is_finite() || rel > 1e-9 {
        bail!("Lyapunov equation: relative residual {rel:.2e} exceeds 1e-9 (A badly conditioned)");
    }
    Ok(p)
}

/// The largest real part of the eigenvalues of a square matrix (nalgebra's real Schur form);
/// `f64::NAN` when the decomposition does not converge.
pub fn max_real_eigenvalue(a: &Mat) -> f64 {
    if a.is_empty() {
        return f64::NEG_INFINITY;
    }
    match nalgebra::Schur::try_new(a.clone(), f64::EPSILON, 1000 * a.nrows()) {
        Some(s) => s
            .complex_eigenvalues()
            .iter()
            .map(|e| e.re)
            .fold(f64::NEG_INFINITY, f64::max),
        None => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::rng::Stream;

    fn random(rows: usize, cols: usize, seed: u64) -> Mat {
        let mut rng = Stream::new(seed);
        Mat::from_fn(rows, cols, |_, _| rng.normal())
    }

    /// faer and nalgebra give the same SVD of a wide random matrix: singular values to 1e-13
    /// relative, and U diag(s) V^T reproduces M.
    #[test]
    fn faer_and_nalgebra_svd_agree() {
        let m = random(12, 300, 5);
        let (uf, sf, vf) = thin_svd(&m).unwrap();
        let (_, sn, _) = thin_svd_nalgebra(&m).unwrap();
        assert_eq!(
            (uf.shape(), vf.shape(), sf.len()),
            ((12, 12), (300, 12), 12)
        );
        for (a, b) in sf.iter().zip(&sn) {
            assert!((a - b).abs() < 1e-13 * sf[0], "{a} vs {b}");
        }
        assert!(sf.windows(2).all(|w| w[0] >= w[1]));
        let back = &uf * Mat::from_diagonal(&DVector::from_vec(sf)) * vf.transpose();
        assert!((back - &m).amax() < 1e-12 * m.amax());
    }

    /// The R factors of faer and nalgebra agree up to the signs of their rows (QR of a full-rank
    /// tall matrix is unique up to those), and R^T R = M^T M.
    #[test]
    fn faer_and_nalgebra_qr_agree() {
        let m = random(200, 15, 9);
        let (rf, rn) = (qr_r(m.clone()), qr_r_nalgebra(m.clone()));
        assert_eq!(rf.shape(), (15, 15));
        for i in 0..15 {
            let sign = (rf[(i, i)] * rn[(i, i)]).signum();
            for j in 0..15 {
                assert!((rf[(i, j)] - sign * rn[(i, j)]).abs() < 1e-12 * rf.amax());
            }
        }
        assert!(
            (rf.transpose() * &rf - m.transpose() * &m).amax()
                < 1e-11 * (m.transpose() * &m).amax()
        );
    }

    /// Least squares on a consistent system recovers X; the row-list serde round trip; a ragged
    /// list is an error.
    #[test]
    fn lstsq_rows_and_ragged_input() {
        let a = random(30, 4, 2);
        let x = random(4, 2, 3);
        let got = lstsq(&a, &(&a * &x)).unwrap();
        assert!((got - &x).amax() < 1e-12);
        let json = serde_json::to_string(&to_rows(&x)).unwrap();
        let back: Vec<Vec<f64>> = serde_json::from_str(&json).unwrap();
        assert_eq!(from_rows(&back).unwrap(), x);
        let err = from_rows(&[vec![1.0, 2.0], vec![3.0]])
            .unwrap_err()
            .to_string();
        assert_eq!(err, "matrix row 1 has 1 values, row 0 has 2");
    }

    /// A 2x2 Lyapunov equation solved by hand: A = [[-1, 2], [0, -3]], Q = I. The three
    /// distinct entries of A^T P + P A = -I give -2 p11 = -1, 2 p11 - 4 p12 = 0,
    /// 4 p12 - 6 p22 = -1: p11 = 1/2, p12 = 1/4, p22 = 1/3.
    #[test]
    fn lyapunov_2x2_by_hand() {
        let a = from_rows(&[vec![-1.0, 2.0], vec![0.0, -3.0]]).unwrap();
        let p = lyapunov(&a, &Mat::identity(2, 2)).unwrap();
        let want = from_rows(&[vec![0.5, 0.25], vec![0.25, 1.0 / 3.0]]).unwrap();
        assert!((&p - &want).amax() < 1e-14, "{p}");
    }

    /// A stable random 50x50 matrix with complex eigenvalues (M - (rho + 1) I, rho the spectral
    /// radius bound |M|_F): the residual of A^T P + P A = -Q is at rounding level, P is
    /// symmetric positive definite, and a complex pair by hand ([[-1, 5], [-5, -1]], P = I/2).
    #[test]
    fn lyapunov_residual_on_a_random_stable_matrix() {
        let m = random(50, 50, 11);
        let shift = m.norm() + 1.0;
        let a = &m - Mat::identity(50, 50) * shift;
        let q = {
            let r = random(50, 50, 12);
            r.transpose() * r + Mat::identity(50, 50)
        };
        let t = std::time::Instant::now();
        let p = lyapunov(&a, &q).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let res = (a.transpose() * &p + &p * &a + &q).norm() / q.norm();
        assert!(res < 1e-12, "relative residual {res:e}");
        assert!((&p - p.transpose()).amax() == 0.0);
        assert!(p.clone().cholesky().is_some(), "P > 0");
        assert!(secs < 5.0, "{secs} s");
        let rot = from_rows(&[vec![-1.0, 5.0], vec![-5.0, -1.0]]).unwrap();
        let p = lyapunov(&rot, &Mat::identity(2, 2)).unwrap();
        assert!((p - Mat::identity(2, 2) * 0.5).amax() < 1e-14);
    }

    /// An unstable A with eigenvalues summing to zero (+1 and -1) has no unique solution: a
    /// one-line error, as is a shape mismatch.
    #[test]
    fn lyapunov_rejects_singular_and_misshaped_input() {
        let a = from_rows(&[vec![1.0, 0.0], vec![0.0, -1.0]]).unwrap();
        let err = lyapunov(&a, &Mat::identity(2, 2)).unwrap_err().to_string();
        assert!(err.contains("sum to zero"), "{err}");
        let err = lyapunov(&a, &Mat::identity(3, 3)).unwrap_err().to_string();
        assert!(
            err.contains("both must be n x n") && !err.contains('\n'),
            "{err}"
        );
    }
}
