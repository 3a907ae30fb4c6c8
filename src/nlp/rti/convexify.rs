//! Making the QP's Hessian positive definite: the eigenvalue projection, mirroring or shift
//! of a symmetric block, where it is cheaper on HPIPM's OCP route, and the Hessian's blocks
//! (the connected components of its sparsity).
use super::Convexify;
use crate::nlp::stagewise::StageMap;
use crate::surrogate::linalg::Mat;

/// A symmetric block V diag(lambda) V' made positive definite: V diag(c(lambda)) V' with
/// c = max(lambda, min_eig) (project) or max(|lambda|, min_eig) (mirror). A block that is
/// already positive definite with every eigenvalue >= min_eig comes back unchanged (up to
/// round-off).
pub fn convexify(block: &Mat, how: Convexify, min_eig: f64) -> Mat {
    if how == Convexify::Shift {
        let n = block.nrows();
        let low = if n == 1 {
            block[(0, 0)]
        } else {
            block.clone().symmetric_eigenvalues().min()
        };
        let delta = (min_eig - low).max(0.0);
        return block + Mat::identity(n, n) * delta;
    }
    // A block whose eigenvalues are all above min_eig is returned as it is (B - min_eig I has
    // a Cholesky factor): no eigen-decomposition, and no round-off from V diag V'.
    let n = block.nrows();
    if n == 1 {
        let l = block[(0, 0)];
        let c = match how {
            Convexify::Mirror => l.abs().max(min_eig),
            _ => l.max(min_eig),
        };
        return Mat::from_element(1, 1, c);
    }
    if (block - Mat::identity(n, n) * min_eig).cholesky().is_some() {
        return block.clone();
    }
    let eig = nalgebra::SymmetricEigen::new(block.clone());
    let lam = eig.eigenvalues.map(|l| match how {
        Convexify::Project | Convexify::Shift => l.max(min_eig),
        Convexify::Mirror => l.abs().max(min_eig),
    });
    let v = &eig.eigenvectors;
    v * Mat::from_diagonal(&lam) * v.transpose()
}

/// The eigen-decompositions' sizes cubed, summed: over the Hessian blocks of more than one
/// variable (full) and over the stages' reduced Hessians, the state copy, inputs and slacks of
/// each stage (reduced). The cheaper place to convexify on HPIPM's OCP route.
pub(super) fn convexify_costs(m: &StageMap, blocks: &[Vec<usize>]) -> (f64, f64) {
    let cube = |n: usize| (n as f64).powi(3);
    let full = blocks
        .iter()
        .filter(|b| b.len() > 1)
        .map(|b| cube(b.len()))
        .sum();
    let reduced = m
        .stages
        .iter()
        .map(|r| cube(r.clone().filter(|&v| m.x_copy[v] || m.free[v]).count()))
        .sum();
    (full, reduced)
}

/// The connected components of a symmetric sparsity (variables linked by a nonzero), each
/// sorted; variables without any entry are components of their own.
pub(super) fn components(n: usize, entries: &[(usize, usize)]) -> Vec<Vec<usize>> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for &(r, c) in entries {
        let (a, b) = (find(&mut parent, r), find(&mut parent, c));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for i in 0..n {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    groups.into_values().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [[1, 2], [2, 1]] has eigenvalues 3 (v = (1, 1)/sqrt 2) and -1 (w = (1, -1)/sqrt 2). By
    /// hand: projected, 3 vv' + 1e-6 ww' = [[1.5 + 5e-7, 1.5 - 5e-7], [1.5 - 5e-7, 1.5 + 5e-7]];
    /// mirrored, 3 vv' + ww' = [[2, 1], [1, 2]]. A positive definite block is unchanged.
    #[test]
    fn negative_curvature_is_projected_or_mirrored() {
        let h = Mat::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let p = convexify(&h, Convexify::Project, 1e-6);
        let want = Mat::from_row_slice(2, 2, &[1.5 + 5e-7, 1.5 - 5e-7, 1.5 - 5e-7, 1.5 + 5e-7]);
        assert!((&p - &want).amax() < 1e-12, "{p}");
        let m = convexify(&h, Convexify::Mirror, 1e-6);
        let want = Mat::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 2.0]);
        assert!((&m - &want).amax() < 1e-12, "{m}");
        let pd = Mat::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        assert!((convexify(&pd, Convexify::Project, 1e-6) - &pd).amax() < 1e-12);
        // Shifted: lambda_min = -1, delta = 1 + 1e-6 on the diagonal, off-diagonals kept;
        // a diagonal block stays diagonal (its zeros are not filled).
        let sh = convexify(&h, Convexify::Shift, 1e-6);
        let want = Mat::from_row_slice(2, 2, &[2.0 + 1e-6, 2.0, 2.0, 2.0 + 1e-6]);
        assert!((&sh - &want).amax() < 1e-12, "{sh}");
        let d = Mat::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -2.0]);
        let sd = convexify(&d, Convexify::Shift, 1e-6);
        let want = Mat::from_row_slice(2, 2, &[3.0 + 1e-6, 0.0, 0.0, 1e-6]);
        assert!((&sd - &want).amax() < 1e-12 && sd[(0, 1)] == 0.0, "{sd}");
        assert!((convexify(&pd, Convexify::Shift, 1e-6) - &pd).amax() < 1e-12);
    }

    /// Two stages [u, d, d'] and [X, u']: reduced sizes 1 and 2 (1 + 8 = 9); blocks {0, 1, 2}
    /// and {3, 4} (27 + 8 = 35); a one-variable block costs no eigen-decomposition.
    #[test]
    fn convexify_costs_by_hand() {
        let m = StageMap {
            x_src: (0..6).collect(),
            x_copy: vec![false, false, false, true, false, false],
            g_src: vec![],
            nx_flat: 6,
            ng_flat: 0,
            stages: vec![0..3, 3..6],
            free: vec![true, false, false, false, true, false],
            equality: vec![],
        };
        let blocks = vec![vec![0, 1, 2], vec![3, 4], vec![5]];
        assert_eq!(convexify_costs(&m, &blocks), (35.0, 9.0));
    }

    /// Components: {0, 2} linked, {1} alone, {3, 4} linked.
    #[test]
    fn hessian_blocks_are_connected_components() {
        let c = components(5, &[(0, 2), (2, 0), (3, 4), (4, 4)]);
        assert_eq!(c, vec![vec![0, 2], vec![1], vec![3, 4]]);
    }
}
