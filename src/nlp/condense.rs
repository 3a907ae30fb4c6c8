//! Condensing of the RTI QP on the stage-wise NLP ([`super::rti`]): the equality rows (gaps and
//! collocation residuals) determine the dependent variables (state copies, collocation points,
//! lifted TPWL distances) from the free ones (inputs, slacks), stage by stage:
//!
//! ```text
//! J_ED dx_D + J_EF dx_F = r_E   =>   dx_D = Z dx_F + z0,   Z = -J_ED^-1 J_EF,  z0 = J_ED^-1 r_E
//! ```
//!
//! J_ED is block lower triangular when its rows are grouped by the last stage whose dependent
//! variables they touch (the gap of stage k-1 and the residuals of stage k with the dependent
//! variables of stage k), each diagonal block square; so one LU per stage and a forward
//! substitution give Z and z0. The dense QP in dx_F alone has the Hessian T' H T (T = [Z; I]),
//! the gradient T' (H t0 + grad f) (t0 = [z0; 0]), the inequality rows J_I T and the finitely
//! bounded dependent variables as rows of Z. The multipliers of the equality rows, which the
//! next step's exact Hessian needs, follow from the stationarity of the full QP at its
//! solution by the transposed (backward) substitution.
use anyhow::{bail, Result};

use crate::surrogate::linalg::Mat;

/// Where a Jacobian nonzero goes.
#[derive(Debug, Clone, Copy)]
enum Entry {
    /// Diagonal block of a group: (group, local row, local column).
    Diag(usize, usize, usize),
    /// Below the diagonal: (group of the row, local row, dependent position of the column).
    Lower(usize, usize, usize),
    /// An equality row on a free variable: (group, local row, free position).
    EqFree(usize, usize, usize),
    /// An inequality row (its position among them) on a dependent / free variable.
    IneqDep(usize, usize),
    IneqFree(usize, usize),
}

/// One stage's equality rows and dependent variables.
#[derive(Debug, Clone)]
struct Group {
    rows: Vec<usize>,
    /// Positions in the dependent ordering (contiguous).
    cols: std::ops::Range<usize>,
}

/// The structure of the condensing, fixed at build.
#[derive(Debug, Clone)]
pub struct Structure {
    n: usize,
    pub free: Vec<usize>,
    pub dep: Vec<usize>,
    dep_pos: Vec<usize>,
    free_pos: Vec<usize>,
    groups: Vec<Group>,
    /// Non-equality rows of g.
    pub ineq: Vec<usize>,
    /// Dependent positions with a finite bound (rows of the reduced QP after `ineq`).
    pub bounded_dep: Vec<usize>,
    /// Per Jacobian nonzero (storage order), where it goes.
    entries: Vec<Entry>,
    /// The free positions that enter an equality row (the inputs; not the output slacks):
    /// Z's only nonzero columns, stored compactly; `drive_col[f]` is free position f's column
    /// there.
    drive: Vec<usize>,
    drive_col: Vec<usize>,
}

impl Structure {
    /// `free`: the free variables (inputs, slacks); `stage_of`: each variable's stage;
    /// `equality`: which rows of g are equalities; `jac`: the Jacobian's nonzeros (row, col) in
    /// storage order; `bounded`: variables with a finite lower or upper bound. An error when
    /// the equality rows do not determine the dependent variables stage by stage.
    pub fn new(
        free: &[bool],
        stage_of: &[usize],
        equality: &[bool],
        jac: &[(usize, usize)],
        bounded: &[bool],
    ) -> Result<Self> {
        let n = free.len();
        let mut dep: Vec<usize> = (0..n).filter(|&v| !free[v]).collect();
        dep.sort_by_key(|&v| (stage_of[v], v));
        let free_v: Vec<usize> = (0..n).filter(|&v| free[v]).collect();
        let mut dep_pos = vec![usize::MAX; n];
        for (i, &v) in dep.iter().enumerate() {
            dep_pos[v] = i;
        }
        let mut free_pos = vec![usize::MAX; n];
        for (i, &v) in free_v.iter().enumerate() {
            free_pos[v] = i;
        }
        let n_stages = stage_of.iter().copied().max().map_or(0, |m| m + 1);
        // Each equality row's group: the last stage of the dependent variables it touches.
        let ng = equality.len();
        let mut row_stage: Vec<Option<usize>> = vec![None; ng];
        for &(r, c) in jac {
            if equality[r] && !free[c] {
                let s = stage_of[c];
                row_stage[r] = Some(row_stage[r].map_or(s, |t: usize| t.max(s)));
            }
        }
        let mut groups: Vec<Group> = Vec::with_capacity(n_stages);
        let mut start = 0;
        for s in 0..n_stages {
            let len = dep[start..]
                .iter()
                .take_while(|&&v| stage_of[v] == s)
                .count();
            groups.push(Group {
                rows: vec![],
                cols: start..start + len,
            });
            start += len;
        }
        let mut row_local = vec![(usize::MAX, usize::MAX); ng];
        for r in 0..ng {
            if !equality[r] {
                continue;
            }
            let Some(s) = row_stage[r] else {
                bail!("equality row {r} has no dependent variable: no condensing");
            };
            row_local[r] = (s, groups[s].rows.len());
            groups[s].rows.push(r);
        }
        for (s, g) in groups.iter().enumerate() {
            if g.rows.len() != g.cols.len() {
                bail!(
                    "stage {s}: {} equality rows for {} dependent variables: no condensing",
                    g.rows.len(),
                    g.cols.len()
                );
            }
        }
        let ineq: Vec<usize> = (0..ng).filter(|&r| !equality[r]).collect();
        let mut ineq_pos = vec![usize::MAX; ng];
        for (i, &r) in ineq.iter().enumerate() {
            ineq_pos[r] = i;
        }
        let mut entries = Vec::with_capacity(jac.len());
        for &(r, c) in jac {
            let e = if equality[r] {
                let (gr, lr) = row_local[r];
                if free[c] {
                    Entry::EqFree(gr, lr, free_pos[c])
                } else {
                    let gc = stage_of[c];
                    let dc = dep_pos[c];
                    if gc == gr {
                        Entry::Diag(gr, lr, dc - groups[gr].cols.start)
                    } else {
                        Entry::Lower(gr, lr, dc)
                    }
                }
            } else if free[c] {
                Entry::IneqFree(ineq_pos[r], free_pos[c])
            } else {
                Entry::IneqDep(ineq_pos[r], dep_pos[c])
            };
            entries.push(e);
        }
        let bounded_dep = (0..dep.len()).filter(|&i| bounded[dep[i]]).collect();
        let mut drive_col = vec![usize::MAX; free_v.len()];
        for e in &entries {
            if let Entry::EqFree(_, _, f) = *e {
                drive_col[f] = 0;
            }
        }
        let mut drive = Vec::new();
        for (f, c) in drive_col.iter_mut().enumerate() {
            if *c == 0 {
                *c = drive.len();
                drive.push(f);
            }
        }
        Ok(Structure {
            n,
            free: free_v,
            dep,
            dep_pos,
            free_pos,
            groups,
            ineq,
            bounded_dep,
            entries,
            drive,
            drive_col,
        })
    }

    pub fn n_free(&self) -> usize {
        self.free.len()
    }

    /// Rows of the reduced QP: the inequality rows, then the bounded dependent variables.
    pub fn n_rows(&self) -> usize {
        self.ineq.len() + self.bounded_dep.len()
    }
}

/// The condensing at one linearisation point (the preparation).
pub struct Factors {
    lu: Vec<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>,
    lu_t: Vec<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>,
    /// dx_D = Z dx_F + z0 with Z's nonzero columns (the driving free variables) only (rows:
    /// dependent positions).
    z: Mat,
    /// The reduced Hessian and constraint rows.
    pub hessian: Mat,
    pub rows: Mat,
    jac: Vec<f64>,
}

/// y = H v for H given as dense blocks over variable lists.
pub fn block_mul(blocks: &[(Vec<usize>, Mat)], v: &[f64], n: usize) -> Vec<f64> {
    let mut y = vec![0.0; n];
    for (vars, h) in blocks {
        for (j, &c) in vars.iter().enumerate() {
            let vc = v[c];
            if vc == 0.0 {
                continue;
            }
            for (i, &r) in vars.iter().enumerate() {
                y[r] += h[(i, j)] * vc;
            }
        }
    }
    y
}

impl Structure {
    /// Z, the reduced Hessian and rows from the Jacobian's nonzeros and the (convexified)
    /// Hessian blocks.
    pub fn factor(&self, jac: &[f64], blocks: &[(Vec<usize>, Mat)]) -> Result<Factors> {
        let nf = self.free.len();
        let nd = self.dep.len();
        let m = self.drive.len();
        let mut diag: Vec<Mat> = self
            .groups
            .iter()
            .map(|g| Mat::zeros(g.rows.len(), g.rows.len()))
            .collect();
        let mut rhs: Vec<Mat> = self
            .groups
            .iter()
            .map(|g| Mat::zeros(g.rows.len(), m))
            .collect();
        let mut lower: Vec<Vec<(usize, usize, f64)>> = vec![vec![]; self.groups.len()];
        for (k, e) in self.entries.iter().enumerate() {
            let v = jac[k];
            match *e {
                Entry::Diag(g, r, c) => diag[g][(r, c)] = v,
                Entry::Lower(g, r, dc) => lower[g].push((r, dc, v)),
                Entry::EqFree(g, r, f) => rhs[g][(r, self.drive_col[f])] = -v,
                _ => {}
            }
        }
        let mut z = Mat::zeros(nd, m);
        let (mut lu, mut lu_t) = (Vec::new(), Vec::new());
        for (gi, g) in self.groups.iter().enumerate() {
            let mut b = std::mem::replace(&mut rhs[gi], Mat::zeros(0, 0));
            for &(r, dc, v) in &lower[gi] {
                for c in 0..m {
                    b[(r, c)] -= v * z[(dc, c)];
                }
            }
            let d = std::mem::replace(&mut diag[gi], Mat::zeros(0, 0));
            let f = d.clone().lu();
            let Some(x) = f.solve(&b) else {
                bail!("condensing: the equality rows of stage {gi} are singular");
            };
            z.rows_mut(g.cols.start, g.cols.len()).copy_from(&x);
            lu.push(f);
            lu_t.push(d.transpose().lu());
        }
        // The reduced Hessian sum_b T_b' H_b T_b, T = [Z; I]. A free variable that drives no
        // equality row and is alone in its block (an output slack) only adds its own diagonal
        // entry; the rest is one product T_A' (H T_A) over the other columns A and the rows of
        // the blocks that touch them (a product per block cost more than the whole product
        // with thousands of one-variable blocks: BSM1 TPWL-1 MPC, 471 free variables, most of
        // a 3.4 s condensing).
        let mut hr = Mat::zeros(nf, nf);
        let mut in_a = vec![false; nf];
        for &f in &self.drive {
            in_a[f] = true;
        }
        for (vars, _) in blocks {
            if vars.len() > 1 {
                for &v in vars {
                    if self.free_pos[v] != usize::MAX {
                        in_a[self.free_pos[v]] = true;
                    }
                }
            }
        }
        let a_cols: Vec<usize> = (0..nf).filter(|&f| in_a[f]).collect();
        let mut a_col = vec![usize::MAX; nf];
        for (i, &f) in a_cols.iter().enumerate() {
            a_col[f] = i;
        }
        let na = a_cols.len();
        let touches = |vars: &[usize]| {
            vars.iter().any(|&v| {
                self.dep_pos[v] != usize::MAX
                    || (self.free_pos[v] != usize::MAX && in_a[self.free_pos[v]])
            })
        };
        let nb: usize = blocks
            .iter()
            .filter(|(v, _)| touches(v))
            .map(|(v, _)| v.len())
            .sum();
        let mut t = Mat::zeros(nb, na);
        let mut ht = Mat::zeros(nb, na);
        let mut at = 0;
        for (vars, h) in blocks {
            if !touches(vars) {
                let f = self.free_pos[vars[0]];
                hr[(f, f)] += h[(0, 0)];
                continue;
            }
            let len = vars.len();
            let mut tb = Mat::zeros(len, na);
            for (i, &v) in vars.iter().enumerate() {
                if self.dep_pos[v] != usize::MAX {
                    let zr = z.row(self.dep_pos[v]);
                    for (c, &f) in self.drive.iter().enumerate() {
                        tb[(i, a_col[f])] = zr[c];
                    }
                } else {
                    tb[(i, a_col[self.free_pos[v]])] = 1.0;
                }
            }
            if len == 1 {
                ht.row_mut(at).copy_from(&(tb.row(0) * h[(0, 0)]));
            } else {
                ht.rows_mut(at, len).copy_from(&(h * &tb));
            }
            t.rows_mut(at, len).copy_from(&tb);
            at += len;
        }
        let ha = t.transpose() * ht;
        for (i, &fi) in a_cols.iter().enumerate() {
            for (j, &fj) in a_cols.iter().enumerate() {
                hr[(fi, fj)] += 0.5 * (ha[(i, j)] + ha[(j, i)]);
            }
        }
        let mut rows = Mat::zeros(self.n_rows(), nf);
        for (k, e) in self.entries.iter().enumerate() {
            match *e {
                Entry::IneqDep(i, dc) => {
                    for (c, &f) in self.drive.iter().enumerate() {
                        rows[(i, f)] += jac[k] * z[(dc, c)];
                    }
                }
                Entry::IneqFree(i, f) => rows[(i, f)] += jac[k],
                _ => {}
            }
        }
        for (j, &dc) in self.bounded_dep.iter().enumerate() {
            for (c, &f) in self.drive.iter().enumerate() {
                rows[(self.ineq.len() + j, f)] = z[(dc, c)];
            }
        }
        Ok(Factors {
            lu,
            lu_t,
            z,
            hessian: hr,
            rows,
            jac: jac.to_vec(),
        })
    }

    /// z0 = J_ED^-1 r_E for the equality rows' right-hand sides `r` (indexed by row of g).
    pub fn particular(&self, f: &Factors, r: &[f64]) -> Result<Vec<f64>> {
        let mut z0 = vec![0.0; self.dep.len()];
        let mut lower_acc: Vec<Vec<f64>> = self
            .groups
            .iter()
            .map(|g| g.rows.iter().map(|&row| r[row]).collect())
            .collect();
        // Lower entries subtract the earlier stages' solution: gather them per group.
        let mut lower: Vec<Vec<(usize, usize, f64)>> = vec![vec![]; self.groups.len()];
        for (k, e) in self.entries.iter().enumerate() {
            if let Entry::Lower(g, rr, dc) = *e {
                lower[g].push((rr, dc, f.jac[k]));
            }
        }
        for (gi, g) in self.groups.iter().enumerate() {
            for &(rr, dc, v) in &lower[gi] {
                lower_acc[gi][rr] -= v * z0[dc];
            }
            let b = nalgebra::DVector::from_vec(std::mem::take(&mut lower_acc[gi]));
            let Some(x) = f.lu[gi].solve(&b) else {
                bail!("condensing: the equality rows of stage {gi} are singular");
            };
            z0[g.cols.clone()].copy_from_slice(x.as_slice());
        }
        Ok(z0)
    }

    /// The full step from the reduced one: dx_D = Z dv + z0, dx_F = dv.
    pub fn expand(&self, f: &Factors, dv: &[f64], z0: &[f64]) -> Vec<f64> {
        let mut dx = vec![0.0; self.n];
        let zd = &f.z
            * nalgebra::DVector::from_iterator(self.drive.len(), self.drive.iter().map(|&c| dv[c]));
        for (i, &v) in self.dep.iter().enumerate() {
            dx[v] = zd[i] + z0[i];
        }
        for (i, &v) in self.free.iter().enumerate() {
            dx[v] = dv[i];
        }
        dx
    }

    /// The reduced gradient T' q for the full QP gradient q at t0.
    pub fn reduce_gradient(&self, f: &Factors, q: &[f64]) -> Vec<f64> {
        let qd = nalgebra::DVector::from_iterator(self.dep.len(), self.dep.iter().map(|&v| q[v]));
        let zq = f.z.tr_mul(&qd);
        let mut g: Vec<f64> = self.free.iter().map(|&v| q[v]).collect();
        for (c, &fp) in self.drive.iter().enumerate() {
            g[fp] += zq[c];
        }
        g
    }

    /// J_I,D z0 for every inequality row.
    pub fn ineq_offset(&self, f: &Factors, z0: &[f64]) -> Vec<f64> {
        let mut a = vec![0.0; self.ineq.len()];
        for (k, e) in self.entries.iter().enumerate() {
            if let Entry::IneqDep(i, dc) = *e {
                a[i] += f.jac[k] * z0[dc];
            }
        }
        a
    }

    /// The equality rows' multipliers from the full QP's stationarity
    /// J_ED' lam_E = -(H dx + grad f)_D - J_ID' lam_I - lam_x,D, by backward substitution;
    /// `grad_q` is H dx + grad f, `lam_g` holds lam_I on the inequality rows (filled here on the
    /// equality rows), `lam_x` the bound multipliers.
    pub fn equality_multipliers(
        &self,
        f: &Factors,
        grad_q: &[f64],
        lam_x: &[f64],
        lam_g: &mut [f64],
    ) -> Result<()> {
        let nd = self.dep.len();
        let mut s: Vec<f64> = self.dep.iter().map(|&v| -grad_q[v] - lam_x[v]).collect();
        for (k, e) in self.entries.iter().enumerate() {
            if let Entry::IneqDep(i, dc) = *e {
                s[dc] -= f.jac[k] * lam_g[self.ineq[i]];
            }
        }
        let mut lower: Vec<Vec<(usize, usize, f64)>> = vec![vec![]; self.groups.len()];
        for (k, e) in self.entries.iter().enumerate() {
            if let Entry::Lower(g, rr, dc) = *e {
                lower[g].push((rr, dc, f.jac[k]));
            }
        }
        let mut acc = vec![0.0; nd];
        for gi in (0..self.groups.len()).rev() {
            let g = &self.groups[gi];
            let b = nalgebra::DVector::from_iterator(
                g.cols.len(),
                g.cols.clone().map(|c| s[c] - acc[c]),
            );
            let Some(lam) = f.lu_t[gi].solve(&b) else {
                bail!("condensing: the equality rows of stage {gi} are singular");
            };
            for (i, &row) in g.rows.iter().enumerate() {
                lam_g[row] = lam[i];
            }
            for &(rr, dc, v) in &lower[gi] {
                acc[dc] += v * lam[rr];
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-stage chain: variables [u0 (free), a (stage 0), u1 (free), b (stage 1)],
    /// equalities a - 2 u0 = 1 (stage 0) and b - 3 a - u1 = 0 (stage 1), H = I, grad = 0, no
    /// inequalities. By hand: a = 2 u0 + 1, b = 6 u0 + u1 + 3, so Z = [[2, 0], [6, 1]],
    /// z0 = (1, 3), the reduced Hessian I + Z'Z = [[41, 6], [6, 2]], and at the reduced optimum
    /// the full QP's multipliers satisfy J' lam = -(H dx) on the dependent variables.
    #[test]
    fn condensing_a_two_stage_chain_by_hand() {
        let free = [true, false, true, false];
        let stage = [0, 0, 1, 1];
        let eq = [true, true];
        // Jacobian nonzeros in storage (column) order.
        let jac_sp = [(0, 0), (0, 1), (1, 1), (1, 2), (1, 3)];
        let jac = [-2.0, 1.0, -3.0, -1.0, 1.0];
        let s = Structure::new(&free, &stage, &eq, &jac_sp, &[false; 4]).unwrap();
        let blocks = vec![(vec![0, 1, 2, 3], Mat::identity(4, 4))];
        let f = s.factor(&jac, &blocks).unwrap();
        let want = Mat::from_row_slice(2, 2, &[41.0, 6.0, 6.0, 2.0]);
        assert!((&f.hessian - &want).amax() < 1e-12, "{}", f.hessian);
        let z0 = s.particular(&f, &[1.0, 0.0]).unwrap();
        assert!(
            (z0[0] - 1.0).abs() < 1e-12 && (z0[1] - 3.0).abs() < 1e-12,
            "{z0:?}"
        );
        // Reduced optimum: Hr dv = -T' H t0 with t0 = (0, 1, 0, 3): T' t0 = (2*1 + 6*3, 3).
        let q = block_mul(&blocks, &s.expand(&f, &[0.0, 0.0], &z0), 4);
        let g = s.reduce_gradient(&f, &q);
        assert!(
            (g[0] - 20.0).abs() < 1e-12 && (g[1] - 3.0).abs() < 1e-12,
            "{g:?}"
        );
        let dv = f
            .hessian
            .clone()
            .lu()
            .solve(&-nalgebra::DVector::from_vec(g))
            .unwrap();
        let dx = s.expand(&f, dv.as_slice(), &z0);
        // The constraints hold.
        assert!((dx[1] - 2.0 * dx[0] - 1.0).abs() < 1e-12);
        assert!((dx[3] - 3.0 * dx[1] - dx[2]).abs() < 1e-12);
        let hq = block_mul(&blocks, &dx, 4);
        let mut lam_g = vec![0.0; 2];
        s.equality_multipliers(&f, &hq, &[0.0; 4], &mut lam_g)
            .unwrap();
        // Stationarity on every variable: H dx + J' lam = 0.
        let mut r = hq.clone();
        for (k, &(row, col)) in jac_sp.iter().enumerate() {
            r[col] += jac[k] * lam_g[row];
        }
        assert!(r.iter().all(|v| v.abs() < 1e-10), "{r:?}");
    }

    /// The chain above with an output slack s (free, in no equality row, its own block with
    /// curvature 5) and an inequality row a + s: variables [u0, a, s, u1, b]. By hand, with
    /// T = [Z; I] over the free (u0, s, u1): Z = [[2, 0, 0], [6, 0, 1]], T'HT = [[41, 0, 6],
    /// [0, 5, 0], [6, 0, 2]], the reduced row J_I T = (2, 1, 0); Z has two stored columns (the
    /// driving inputs).
    #[test]
    fn a_slack_outside_the_equalities_adds_its_diagonal_only() {
        let free = [true, false, true, true, false];
        let stage = [0, 0, 0, 1, 1];
        let eq = [true, true, false];
        let jac_sp = [(0, 0), (0, 1), (1, 1), (2, 1), (2, 2), (1, 3), (1, 4)];
        let jac = [-2.0, 1.0, -3.0, 1.0, 1.0, -1.0, 1.0];
        let s = Structure::new(&free, &stage, &eq, &jac_sp, &[false; 5]).unwrap();
        assert_eq!(s.drive, vec![0, 2]);
        let blocks = vec![
            (vec![0, 1, 3, 4], Mat::identity(4, 4)),
            (vec![2], Mat::from_element(1, 1, 5.0)),
        ];
        let f = s.factor(&jac, &blocks).unwrap();
        assert_eq!(f.z.ncols(), 2);
        let want = Mat::from_row_slice(3, 3, &[41.0, 0.0, 6.0, 0.0, 5.0, 0.0, 6.0, 0.0, 2.0]);
        assert!((&f.hessian - &want).amax() < 1e-12, "{}", f.hessian);
        let want = Mat::from_row_slice(1, 3, &[2.0, 1.0, 0.0]);
        assert!((&f.rows - &want).amax() < 1e-12, "{}", f.rows);
        let z0 = s.particular(&f, &[1.0, 0.0, 0.0]).unwrap();
        let dx = s.expand(&f, &[1.0, 7.0, 2.0], &z0);
        // a = 2 + 1, b = 3 a + 2; the slack is its own value.
        let want = [1.0, 3.0, 7.0, 2.0, 11.0];
        assert!(
            dx.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
            "{dx:?}"
        );
        // T' q for q = e_b (the last variable): (6, 0, 1).
        let g = s.reduce_gradient(&f, &[0.0, 0.0, 0.0, 0.0, 1.0]);
        assert!((g[0] - 6.0).abs() < 1e-12 && g[1] == 0.0 && (g[2] - 1.0).abs() < 1e-12);
    }

    /// Two equalities on one stage's single dependent variable: not condensable.
    #[test]
    fn non_square_stages_are_refused() {
        let e = Structure::new(
            &[true, false],
            &[0, 0],
            &[true, true],
            &[(0, 1), (1, 1)],
            &[false; 2],
        )
        .unwrap_err();
        assert!(e.to_string().contains("no condensing"), "{e}");
    }
}
