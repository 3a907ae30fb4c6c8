//! SQP real-time iterations (RTI) on a controller's NLP
//!
//! ```text
//! min_x f(x, p)   s.t.   lbx <= x <= ubx,   lbg <= g(x, p) <= ubg
//! ```
//!
//! Each step solves one QP of the linearisation at the warm start x_bar (the shifted previous
//! solution) with the shifted multipliers lam_bar:
//!
//! ```text
//! min_dx 1/2 dx' H dx + grad f(x_bar)' dx
//! s.t.   lbg - g(x_bar, p) <= J(x_bar) dx <= ubg - g(x_bar, p),  lbx - x_bar <= dx <= ubx - x_bar
//! ```
//!
//! with H the Hessian of the Lagrangian f + lam_bar' g made positive definite block by block
//! ([`convexify`]: the blocks are the connected components of its sparsity, the stages of the
//! stage-wise NLP; eigenvalues projected to >= `min_eig` or mirrored, as acados' PROJECT and
//! MIRROR). The step is x = x_bar + dx, the new multipliers the QP's.
//!
//! Preparation (before the measurement): H, J and grad f at x_bar and the previous step's
//! parameters, and the convexification. Feedback (after it): g(x_bar, p) at the measured p and
//! the QP solve. The first (cold) step iterates the same full-step SQP from the cold guess with
//! the measured p until max |dx| <= `tol` (or `max_iter`).
use std::cell::RefCell;
use std::time::Instant;

use anyhow::{bail, Result};
use casadi_ffi::{Expr, Function, Nlp, NlpInput, NlpSolution, NlpSolver, Options, SolveStatus, Sx};

use super::stagewise::StageMap;
use crate::surrogate::linalg::Mat;

/// How an indefinite Hessian block is made positive definite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convexify {
    /// Eigenvalues below `min_eig` raised to `min_eig` (acados PROJECT).
    Project,
    /// Eigenvalues replaced by max(|lambda|, min_eig) (acados MIRROR).
    Mirror,
}

impl Convexify {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "project" => Ok(Convexify::Project),
            "mirror" => Ok(Convexify::Mirror),
            other => bail!("unknown convexification '{other}'; valid: project, mirror"),
        }
    }
}

/// A symmetric block V diag(lambda) V' made positive definite: V diag(c(lambda)) V' with
/// c = max(lambda, min_eig) (project) or max(|lambda|, min_eig) (mirror). A block that is
/// already positive definite with every eigenvalue >= min_eig comes back unchanged (up to
/// round-off).
pub fn convexify(block: &Mat, how: Convexify, min_eig: f64) -> Mat {
    let eig = nalgebra::SymmetricEigen::new(block.clone());
    let lam = eig.eigenvalues.map(|l| match how {
        Convexify::Project => l.max(min_eig),
        Convexify::Mirror => l.abs().max(min_eig),
    });
    let v = &eig.eigenvectors;
    v * Mat::from_diagonal(&lam) * v.transpose()
}

/// The connected components of a symmetric sparsity (variables linked by a nonzero), each
/// sorted; variables without any entry are components of their own.
fn components(n: usize, entries: &[(usize, usize)]) -> Vec<Vec<usize>> {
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

/// Settings of the real-time iterations.
#[derive(Debug, Clone)]
pub struct RtiSettings {
    pub convexify: Convexify,
    pub min_eig: f64,
    /// The cold step's SQP: stop at max |dx| <= tol (scaled variables) or after max_iter.
    pub tol: f64,
    pub max_iter: usize,
    /// QP solver plugin and its options.
    pub qpsol: String,
    pub qp_options: Options,
}

/// A built RTI solver.
pub struct Rti {
    derivs: Function,
    fg: Function,
    qp: NlpSolver,
    /// Hessian nonzeros of the derivative Function in storage order: (row, col).
    h_entries: Vec<(usize, usize)>,
    /// The blocks and, per block, the QP Hessian parameter offset (dense blocks, column-major).
    blocks: Vec<Vec<usize>>,
    nh_qp: usize,
    nj: usize,
    nx: usize,
    settings: RtiSettings,
    map: Option<StageMap>,
    p_prev: RefCell<Option<Vec<f64>>>,
    options: Options,
}

impl Rti {
    /// Build on the NLP `nlp` (the stage-wise one with `map`, or the flat one). An MX NLP is
    /// first evaluated on SX symbols (its graph expanded into scalar operations), so the
    /// derivatives are SX Functions: measured on alkylation POD-TPWL-3 EMPC (horizon 5) with
    /// the derivatives taken in MX, 197 s to build and 0.26 s per step.
    pub fn new<E: Expr>(
        nlp: &Nlp<'_, E>,
        map: Option<StageMap>,
        settings: RtiSettings,
    ) -> Result<Self> {
        let empty = E::zeros(0, 1)?;
        let fun = Function::new(
            "rti_nlp",
            &[("x", nlp.x), ("p", nlp.p.unwrap_or(&empty))],
            &[("f", nlp.f), ("g", nlp.g.unwrap_or(&empty))],
        )?;
        let x = &Sx::sym("x", fun.nnz_in(0), 1)?;
        let p = &Sx::sym("p", fun.nnz_in(1), 1)?;
        let mut fg = fun.call(&[x, p])?;
        let g = &fg.remove(1);
        let f = &fg.remove(0);
        let nx = x.rows();
        let lam = Sx::sym("lam_g", g.rows(), 1)?;
        let lag = f.clone() + lam.dot(g)?;
        let derivs = Function::new(
            "rti_derivs",
            &[("x", x), ("p", p), ("lam_g", &lam)],
            &[
                ("grad_f", &f.gradient(x)?),
                ("jac_g", &g.jacobian(x)?),
                ("hess_l", &lag.hessian(x)?),
            ],
        )?;
        let fg = Function::new("rti_fg", &[("x", x), ("p", p)], &[("f", f), ("g", g)])?;
        let jsp = derivs.sparsity_out(1)?;
        let hsp = derivs.sparsity_out(2)?;
        let h_entries = hsp.triplets();
        let blocks = components(nx, &h_entries);
        let nh_qp: usize = blocks.iter().map(|b| b.len() * b.len()).sum();
        let nj = jsp.nnz();
        // The QP over dx with its data as parameters: P = [H blocks (dense, column-major),
        // J nonzeros, grad f].
        let dx = Sx::sym("dx", nx, 1)?;
        let pp = Sx::sym("P", nh_qp + nj + nx, 1)?;
        let (d, pe) = (dx.elements()?, pp.elements()?);
        let mut terms = Vec::with_capacity(nh_qp + nx);
        let mut off = 0;
        for b in &blocks {
            for (cj, &c) in b.iter().enumerate() {
                for (ri, &r) in b.iter().enumerate() {
                    terms.push(
                        pe[off + cj * b.len() + ri].clone() * d[r].clone() * d[c].clone() * 0.5,
                    );
                }
            }
            off += b.len() * b.len();
        }
        for i in 0..nx {
            terms.push(pe[nh_qp + nj + i].clone() * d[i].clone());
        }
        let fq = Sx::vertcat(&terms)?.sum();
        let mut rows: Vec<Vec<Sx>> = vec![Vec::new(); g.rows()];
        for (k, (r, c)) in jsp.triplets().into_iter().enumerate() {
            rows[r].push(pe[nh_qp + k].clone() * d[c].clone());
        }
        let gq: Vec<Sx> = rows
            .into_iter()
            .map(|t| {
                if t.is_empty() {
                    Ok(Sx::constant(0.0))
                } else {
                    Ok(Sx::vertcat(&t)?.sum())
                }
            })
            .collect::<Result<_>>()?;
        let gq = if gq.is_empty() {
            Sx::zeros(0, 1)?
        } else {
            Sx::vertcat(&gq)?
        };
        let qp = NlpSolver::qp(
            "rti_qp",
            &settings.qpsol,
            &Nlp {
                x: &dx,
                f: &fq,
                g: Some(&gq),
                p: Some(&pp),
            },
            &settings.qp_options,
        )?;
        let options = settings
            .qp_options
            .clone()
            .set("qpsol", settings.qpsol.as_str())
            .set(
                "convexify",
                match settings.convexify {
                    Convexify::Project => "project",
                    Convexify::Mirror => "mirror",
                },
            )
            .set("min_eig", settings.min_eig)
            .set("tol", settings.tol)
            .set("max_iter", settings.max_iter);
        Ok(Rti {
            derivs,
            fg,
            qp,
            h_entries,
            blocks,
            nh_qp,
            nj,
            nx,
            settings,
            map,
            p_prev: RefCell::new(None),
            options,
        })
    }

    pub fn options(&self) -> &Options {
        &self.options
    }

    /// The largest Hessian block (variables), for reports.
    pub fn largest_block(&self) -> usize {
        self.blocks.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Preparation at (x, p_lin, lam_g): the QP parameters except nothing of the measurement.
    fn prepare(&self, x: &[f64], p_lin: &[f64], lam_g: &[f64]) -> Result<Vec<f64>> {
        let out = self.derivs.eval(&[x, p_lin, lam_g])?;
        let (grad, jac, hess) = (&out[0], &out[1], &out[2]);
        let mut pos = vec![usize::MAX; self.nx];
        let mut which = vec![0usize; self.nx];
        for (bi, b) in self.blocks.iter().enumerate() {
            for (i, &v) in b.iter().enumerate() {
                pos[v] = i;
                which[v] = bi;
            }
        }
        let mut dense: Vec<Mat> = self
            .blocks
            .iter()
            .map(|b| Mat::zeros(b.len(), b.len()))
            .collect();
        for (k, &(r, c)) in self.h_entries.iter().enumerate() {
            dense[which[r]][(pos[r], pos[c])] = hess[k];
        }
        let mut par = Vec::with_capacity(self.nh_qp + self.nj + self.nx);
        for m in dense {
            let sym = (&m + m.transpose()) * 0.5;
            let c = convexify(&sym, self.settings.convexify, self.settings.min_eig);
            par.extend_from_slice(c.as_slice());
        }
        par.extend_from_slice(jac);
        par.extend_from_slice(grad);
        Ok(par)
    }

    /// Feedback: the QP at x with the measured p; its solution is (dx, lam_x, lam_g, status).
    fn feedback(&self, x: &[f64], par: &[f64], input: &NlpInput) -> Result<NlpSolution> {
        let g = self.fg.eval(&[x, &input.p])?.remove(1);
        let shift = |b: &[f64], at: &[f64], inf: f64| -> Vec<f64> {
            if b.is_empty() {
                vec![inf; at.len()]
            } else {
                b.iter().zip(at).map(|(b, a)| b - a).collect()
            }
        };
        let qin = NlpInput {
            x0: vec![0.0; self.nx],
            p: par.to_vec(),
            lbx: shift(&input.lbx, x, f64::NEG_INFINITY),
            ubx: shift(&input.ubx, x, f64::INFINITY),
            lbg: shift(&input.lbg, &g, f64::NEG_INFINITY),
            ubg: shift(&input.ubg, &g, f64::INFINITY),
            lam_x0: None,
            lam_g0: None,
        };
        Ok(self.qp.solve(&qin)?)
    }

    /// One RTI step (warm: `input` carries multipliers) or the cold step's SQP (no
    /// multipliers), on the flat layout.
    pub fn solve(&self, input: &NlpInput) -> Result<NlpSolution> {
        let staged;
        let input = match &self.map {
            Some(m) => {
                staged = m.to_staged(input);
                &staged
            }
            None => input,
        };
        let ng = self.fg.nnz_out(1);
        let mut x = if input.x0.is_empty() {
            vec![0.0; self.nx]
        } else {
            input.x0.clone()
        };
        let warm = input.lam_g0.is_some();
        let mut lam_g = input
            .lam_g0
            .clone()
            .filter(|l| l.len() == ng)
            .unwrap_or_else(|| vec![0.0; ng]);
        let mut lam_x = vec![0.0; self.nx];
        let (mut t_prep, mut t_fb, mut t_fun) = (0.0, 0.0, 0.0);
        let mut iterations = 0i64;
        let mut status = SolveStatus::MaximumIterationsExceeded;
        let p_lin = if warm {
            self.p_prev
                .borrow()
                .clone()
                .unwrap_or_else(|| input.p.clone())
        } else {
            input.p.clone()
        };
        let limit = if warm { 1 } else { self.settings.max_iter };
        for it in 0..limit {
            let lin = if it == 0 { &p_lin } else { &input.p };
            let t0 = Instant::now();
            let par = self.prepare(&x, lin, &lam_g)?;
            let t1 = Instant::now();
            let q = self.feedback(&x, &par, input)?;
            let (dx, lx, lg, qs) = (q.x, q.lam_x, q.lam_g, q.status);
            let t2 = Instant::now();
            t_prep += (t1 - t0).as_secs_f64();
            t_fb += (t2 - t1).as_secs_f64();
            t_fun += (t1 - t0).as_secs_f64();
            iterations += 1;
            if !qs.is_success() || dx.iter().any(|v| !v.is_finite()) {
                status = qs;
                break;
            }
            let step = dx.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for (xi, d) in x.iter_mut().zip(&dx) {
                *xi += d;
            }
            lam_g = lg;
            lam_x = lx;
            if warm || step <= self.settings.tol {
                status = SolveSucceeded;
                break;
            }
        }
        *self.p_prev.borrow_mut() = Some(input.p.clone());
        let fg = self.fg.eval(&[&x, &input.p])?;
        let mut t_wall = std::collections::BTreeMap::new();
        t_wall.insert("rti_preparation".to_string(), t_prep);
        t_wall.insert("rti_feedback".to_string(), t_fb);
        t_wall.insert("nlp_derivatives".to_string(), t_fun);
        let sol = NlpSolution {
            x,
            f: fg[0][0],
            g: fg[1].clone(),
            lam_x,
            lam_g,
            lam_p: vec![],
            status,
            iterations,
            t_wall_total: t_prep + t_fb,
            t_wall_call: t_prep + t_fb,
            t_proc_total: f64::NAN,
            t_wall,
            n_call: Default::default(),
        };
        Ok(match &self.map {
            Some(m) => m.to_flat(sol),
            None => sol,
        })
    }
}

use SolveStatus::SolveSucceeded;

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
    }

    /// Components: {0, 2} linked, {1} alone, {3, 4} linked.
    #[test]
    fn hessian_blocks_are_connected_components() {
        let c = components(5, &[(0, 2), (2, 0), (3, 4), (4, 4)]);
        assert_eq!(c, vec![vec![0, 2], vec![1], vec![3, 4]]);
    }
}
