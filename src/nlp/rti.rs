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
//! Preparation (before the measurement): H and J at x_bar and the previous step's
//! parameters, the convexification and, on the stage-wise NLP, the condensing onto the inputs
//! and slacks ([`super::condense`]) or, with `qpsol=hpipm`, the per-stage elimination of the
//! collocation points into HPIPM's optimal-control form ([`super::ocp_qp`]). Feedback (after
//! it): g(x_bar, p) and grad f(x_bar, p) at the measured p, and the QP solve. The gradient
//! belongs to the feedback wherever the objective depends on p: the NN's outputs on its past
//! window, the LTI model's y_0 on its state, so on the LTI models the RTI's QP is the exact
//! QP of the step (the gradient at the previous step's p drifted their loops 15 % from the
//! QP's over 20 alkylation subspace MPC steps, docs/performance.md P65).
//!
//! With `sqp_iter=K` (K > 1) a warm step goes on after that first QP: up to K - 1 more SQP
//! iterations, each re-linearised at the iterate with the measured p (their whole time is
//! feedback: they wait for the measurement), stopping early once max |dx| <= `sqp_tol`; the
//! step length is chosen by backtracking on the l1 merit function f + mu |viol|_1
//! ([`LineSearch::Merit`], the default with K > 1: full steps oscillated on the blended TPWL
//! models, docs/performance.md P60). The step's `iterations` counts the QPs. A QP that fails
//! after the first keeps the iterate reached so far. With `sqp_fallback=ipopt` (and a positive
//! `sqp_tol`) a warm step that ends without max |dx| <= `sqp_tol` is unconverged instead, and the
//! controller re-solves it with IPOPT from the same shifted start (P63: on the blended
//! alkylation rows this gives IPOPT's closed loop, at IPOPT's cost or more).
//!
//! The first (cold) step is IPOPT's on the flat NLP by default
//! ([`ColdStart::Ipopt`], built by the controller); with [`ColdStart::Sqp`] it iterates the
//! same full-step SQP from the cold guess with the measured p until max |dx| <= `tol` (or
//! `max_iter`).
use std::cell::RefCell;
use std::time::Instant;

use anyhow::{bail, Result};
use casadi_ffi::{
    Conic, ConicInput, Expr, Function, Nlp, NlpInput, NlpSolution, Options, SolveStatus, Sparsity,
    Sx,
};

use super::condense::{Factors, Structure};
use super::ocp_qp::{StageFactors, StageQp};
use super::stagewise::StageMap;
use crate::surrogate::linalg::Mat;

mod convexify;
mod settings;

pub use convexify::convexify;
use convexify::{components, convexify_costs};
pub use settings::{
    Blasfeo, ColdStart, Convexify, ConvexifyAt, Hessian, LineSearch, RtiSettings, SqpIter,
};

/// Which of the `nx` stage-wise variables carry a finite bound, given the flat bounds.
fn bounded_staged(m: &StageMap, nx: usize, lbx: &[f64], ubx: &[f64]) -> Vec<bool> {
    let staged = m.to_staged(&NlpInput {
        x0: vec![],
        p: vec![],
        lbx: lbx.to_vec(),
        ubx: ubx.to_vec(),
        lbg: vec![],
        ubg: vec![],
        lam_x0: None,
        lam_g0: None,
    });
    (0..nx)
        .map(|v| {
            staged.lbx.get(v).is_some_and(|b| b.is_finite())
                || staged.ubx.get(v).is_some_and(|b| b.is_finite())
        })
        .collect()
}

/// The condensed QP's solver options: PIQP factors its KKT system densely
/// (`kkt_solver=dense_cholesky`) unless told otherwise. Measured 2026-12-17 with CasADi-Python
/// on a random dense QP of the condensed BSM1 size (470 variables, 300 dense rows): 0.59 s with
/// the dense Cholesky against 2.48 s with PIQP's default sparse LDL' (same cost to 1e-15);
/// qpOASES took 18.5 s.
fn dense_qp_options(qpsol: &str, o: &Options) -> Options {
    let mut o = o.clone();
    if qpsol == "piqp" {
        let mut piqp = match o.0.remove("piqp") {
            Some(casadi_ffi::OptValue::Dict(d)) => d,
            _ => Options::new(),
        };
        if piqp.get("kkt_solver").is_none() {
            piqp.insert("kkt_solver", "dense_cholesky");
        }
        o.insert("piqp", casadi_ffi::OptValue::Dict(piqp));
    }
    o
}

/// |viol(x)|_1: the violations of lbg <= g <= ubg and lbx <= x <= ubx summed (an empty bound
/// vector is no bound).
fn violation_l1(x: &[f64], g: &[f64], input: &NlpInput) -> f64 {
    let side = |v: &[f64], lb: &[f64], ub: &[f64]| -> f64 {
        v.iter()
            .enumerate()
            .map(|(i, &vi)| {
                let l = lb.get(i).copied().unwrap_or(f64::NEG_INFINITY);
                let u = ub.get(i).copied().unwrap_or(f64::INFINITY);
                (l - vi).max(0.0) + (vi - u).max(0.0)
            })
            .sum()
    };
    side(g, &input.lbg, &input.ubg) + side(x, &input.lbx, &input.ubx)
}

/// The condensed QP: its structure and its solver (built once the bounds are known).
struct Condensed {
    st: Structure,
    qp: Conic,
}

/// The sparse QP: its solver, the Hessian entries it takes (variable pairs) and, per entry,
/// its nonzero in the QP Hessian's sparsity.
struct SparseQp {
    qp: Conic,
    entries: Vec<(usize, usize)>,
    h_order: Vec<usize>,
    nnz_h: usize,
}

/// The QP data of one linearisation (the gradient is the feedback's, at the measured p).
enum Prepared {
    /// The sparse QP's Hessian (nonzeros of its sparsity) and Jacobian nonzeros.
    Sparse(Vec<f64>, Vec<f64>),
    /// The condensing and the convexified Hessian blocks.
    Condensed(Box<Factors>, HessianBlocks),
    /// HPIPM's OCP form: the stage factors.
    Ocp(Box<StageFactors>),
}

/// One feedback's QP solution and the gradient of f it used (at the measured p).
struct Feedback {
    sol: NlpSolution,
    grad: Vec<f64>,
}

/// Dense Hessian blocks over their variables.
type HessianBlocks = Vec<(Vec<usize>, Mat)>;

/// A built RTI solver.
pub struct Rti {
    derivs: Function,
    fg: Function,
    /// `[x, p] -> [g, grad f]`: the feedback's data at the measured p.
    fb: Function,
    /// The sparse QP (when not condensed).
    qp: RefCell<Option<SparseQp>>,
    /// Why the QP is not condensed, when condensing was asked for.
    cond_refused: RefCell<Option<String>>,
    /// The condensing's structure (without bounds) when it applies, and the condensed QP.
    cond_structure: Option<(Vec<bool>, Vec<usize>, Vec<bool>)>,
    cond: RefCell<Option<Condensed>>,
    /// With HPIPM on the stage-wise NLP: the QP in OCP form (built by `set_bounds`).
    ocp_route: bool,
    /// Convexify each stage's reduced Hessian (OCP route) instead of the stage-wise blocks.
    reduced: bool,
    ocp: RefCell<Option<StageQp>>,
    j_entries: Vec<(usize, usize)>,
    /// Hessian nonzeros of the derivative Function in storage order: (row, col).
    h_entries: Vec<(usize, usize)>,
    /// The Hessian blocks (connected components of its sparsity).
    blocks: Vec<Vec<usize>>,
    /// The Jacobian's sparsity (rows of g by the variables).
    jsp: Sparsity,
    nx: usize,
    settings: RtiSettings,
    map: Option<StageMap>,
    p_prev: RefCell<Option<Vec<f64>>>,
    /// The current solve's preparation times: derivatives, convexification, condensing.
    prep_times: RefCell<[f64; 3]>,
    options: Options,
}

impl Rti {
    /// Build on the NLP `nlp` (the stage-wise one with `map`, or the flat one). An MX NLP is
    /// first evaluated on SX symbols (its graph expanded into scalar operations), so the
    /// derivatives are SX Functions: measured on alkylation POD-TPWL-3 EMPC (horizon 5) with
    /// the derivatives taken in MX, 197 s to build and 0.26 s per step.
    ///
    /// `residuals`: the least-squares residuals r(x, p) of the objective (on the NLP's symbols),
    /// required by [`Hessian::GaussNewton`].
    pub fn new<E: Expr>(
        nlp: &Nlp<'_, E>,
        residuals: Option<&E>,
        map: Option<StageMap>,
        settings: RtiSettings,
    ) -> Result<Self> {
        let empty = E::zeros(0, 1)?;
        let r_in = match (settings.hessian, residuals) {
            (Hessian::GaussNewton, Some(r)) => r,
            (Hessian::GaussNewton, None) => bail!(
                "rti hessian=gauss-newton needs a least-squares objective (the tracking MPC);                  use hessian=exact"
            ),
            (Hessian::Exact, _) => &empty,
        };
        let fun = Function::new(
            "rti_nlp",
            &[("x", nlp.x), ("p", nlp.p.unwrap_or(&empty))],
            &[("f", nlp.f), ("g", nlp.g.unwrap_or(&empty)), ("r", r_in)],
        )?;
        let x = &Sx::sym("x", fun.nnz_in(0), 1)?;
        let p = &Sx::sym("p", fun.nnz_in(1), 1)?;
        let mut fg = fun.call(&[x, p])?;
        let r = &fg.remove(2);
        let g = &fg.remove(1);
        let f = &fg.remove(0);
        let nx = x.rows();
        let lam = Sx::sym("lam_g", g.rows(), 1)?;
        let hess = match settings.hessian {
            Hessian::Exact => (f.clone() + lam.dot(g)?).hessian(x)?,
            Hessian::GaussNewton => {
                let j = r.jacobian(x)?;
                j.t().mtimes(&j)? * 2.0
            }
        };
        let derivs = Function::new(
            "rti_derivs",
            &[("x", x), ("p", p), ("lam_g", &lam)],
            &[("jac_g", &g.jacobian(x)?), ("hess_l", &hess)],
        )?;
        let fg = Function::new("rti_fg", &[("x", x), ("p", p)], &[("f", f), ("g", g)])?;
        let fb = Function::new(
            "rti_feedback",
            &[("x", x), ("p", p)],
            &[("g", g), ("grad_f", &f.gradient(x)?)],
        )?;
        let (derivs, fg, fb) = match &settings.compile {
            None => (derivs, fg, fb),
            Some(c) => {
                let mut f = super::compiled::functions(&[&derivs, &fg, &fb], c)?.into_iter();
                let mut next = || f.next().expect("three compiled functions");
                (next(), next(), next())
            }
        };
        let jsp = derivs.sparsity_out(0)?;
        let hsp = derivs.sparsity_out(1)?;
        let h_entries = hsp.triplets();
        let blocks = components(nx, &h_entries);
        let j_entries = jsp.triplets();
        // Condensing applies when the equality rows determine the dependent variables stage
        // by stage (checked here without bounds; the QP is built by `set_bounds`).
        let mut cond_note = "off".to_string();
        if settings.qpsol == "hpipm" && map.is_none() {
            // Without the stage-wise layout CasADi's HPIPM finds no OCP in the flat QP: it
            // refused the alkylation NN EMPC at its construction and failed every QP of the
            // alkylation NN MPC and the BSM1 NN and condensed subspace loops (P65).
            bail!(
                "rti qpsol=hpipm needs a stage-wise NLP (HPIPM's optimal-control form), and this \
                 horizon has none (the NN and the condensed LTI form couple every input with \
                 every output); use qpsol=piqp"
            );
        }
        let ocp_route = settings.qpsol == "hpipm" && map.is_some();
        if ocp_route {
            cond_note = "per stage (HPIPM's OCP form)".to_string();
        }
        let convexify_at = match (settings.convexify_at, ocp_route) {
            (Some(ConvexifyAt::Reduced), false) => bail!(
                "rti convexify_at=reduced needs qpsol=hpipm on a stage-wise NLP (the OCP form); use convexify_at=full"
            ),
            (Some(at), _) => at,
            (None, true) => {
                let m = map.as_ref().expect("the OCP route has a stage map");
                let (full, reduced) = convexify_costs(m, &blocks);
                if reduced < full {
                    ConvexifyAt::Reduced
                } else {
                    ConvexifyAt::Full
                }
            }
            (None, false) => ConvexifyAt::Full,
        };
        let cond_structure = match (&map, settings.condense && !ocp_route) {
            (Some(m), true) => {
                let mut stage_of = vec![0; nx];
                for (k, r) in m.stages.iter().enumerate() {
                    for v in r.clone() {
                        stage_of[v] = k;
                    }
                }
                match Structure::new(
                    &m.free,
                    &stage_of,
                    &m.equality,
                    &j_entries,
                    &vec![false; nx],
                ) {
                    Ok(st) => {
                        cond_note = format!("applicable ({} free variables)", st.n_free());
                        Some((m.free.clone(), stage_of, m.equality.clone()))
                    }
                    Err(e) => {
                        cond_note = format!("not applicable ({e})");
                        None
                    }
                }
            }
            _ => None,
        };
        let qp = if cond_structure.is_some() || ocp_route {
            None
        } else {
            Some(Self::sparse_qp(&blocks, &h_entries, &jsp, nx, &settings)?)
        };
        let options = settings
            .qp_options
            .clone()
            .set("qpsol", settings.qpsol.as_str())
            .set("hessian", settings.hessian.name())
            .set("cold", settings.cold.name())
            .set("condensed", cond_note)
            .set(
                "largest_hessian_block",
                blocks.iter().map(Vec::len).max().unwrap_or(0),
            )
            .set(
                "convexify",
                match settings.convexify {
                    Convexify::Project => "project",
                    Convexify::Mirror => "mirror",
                    Convexify::Shift => "shift",
                },
            )
            .set("convexify_at", convexify_at.name())
            .set("compiled", settings.compile.is_some())
            .set("min_eig", settings.min_eig)
            .set("tol", settings.tol)
            .set("max_iter", settings.max_iter)
            .set("sqp_iter", settings.sqp_iter.max)
            .set("sqp_tol", settings.sqp_iter.tol)
            .set("line_search", settings.sqp_iter.line_search.name())
            .set(
                "sqp_fallback",
                if settings.sqp_iter.ipopt_fallback {
                    "ipopt"
                } else {
                    "none"
                },
            );
        // HPIPM's BLASFEO, where HPIPM is the QP solver (PIQP and qpOASES use none).
        let options = if settings.qpsol == "hpipm" {
            options.set("blasfeo", settings.blasfeo.name())
        } else {
            options
        };
        Ok(Rti {
            derivs,
            fg,
            fb,
            qp: RefCell::new(qp),
            cond_refused: RefCell::new(None),
            cond_structure,
            cond: RefCell::new(None),
            ocp_route,
            reduced: convexify_at == ConvexifyAt::Reduced,
            ocp: RefCell::new(None),
            j_entries,
            h_entries,
            blocks,
            jsp,
            nx,
            settings,
            map,
            p_prev: RefCell::new(None),
            prep_times: RefCell::new([0.0; 3]),
            options,
        })
    }

    /// The sparse QP over dx on fixed sparsities (CasADi's conic: no symbolic derivatives at
    /// build): H the dense blocks, A the Jacobian of g.
    /// With `shift` the Hessian keeps its own sparsity (and the diagonal); otherwise every
    /// block is dense.
    fn sparse_qp(
        blocks: &[Vec<usize>],
        h_entries: &[(usize, usize)],
        jsp: &Sparsity,
        nx: usize,
        settings: &RtiSettings,
    ) -> Result<SparseQp> {
        let mut entries = Vec::new();
        if settings.convexify == Convexify::Shift {
            entries.extend_from_slice(h_entries);
            entries.extend((0..nx).map(|i| (i, i)));
            entries.sort_unstable();
            entries.dedup();
        } else {
            for b in blocks {
                for &c in b {
                    for &r in b {
                        entries.push((r, c));
                    }
                }
            }
        }
        let (hsp, h_order) = Sparsity::from_triplets(nx, nx, &entries);
        let qp = Conic::new("rti_qp", &settings.qpsol, &hsp, jsp, &settings.qp_options)?;
        Ok(SparseQp {
            qp,
            entries,
            h_order,
            nnz_h: hsp.nnz(),
        })
    }

    /// With condensing: the structure with the bounds of the (flat) variables, and the dense
    /// QP over the free variables, P = [reduced Hessian, reduced rows (both column-major),
    /// reduced gradient]. Called by the controller once its bounds are known (otherwise by
    /// the first solve); without condensing nothing to do.
    pub fn set_bounds(&self, lbx: &[f64], ubx: &[f64]) -> Result<()> {
        if let (true, Some(m)) = (self.ocp_route, &self.map) {
            let bounded = bounded_staged(m, self.nx, lbx, ubx);
            let qp = StageQp::new(
                m,
                &self.j_entries,
                &self.blocks,
                &bounded,
                &self.settings.qp_options,
                true,
            )?;
            *self.ocp.borrow_mut() = Some(qp);
            return Ok(());
        }
        let (Some((free, stage_of, equality)), Some(m)) = (&self.cond_structure, &self.map) else {
            return Ok(());
        };
        let bounded = bounded_staged(m, self.nx, lbx, ubx);
        let st = Structure::new(free, stage_of, equality, &self.j_entries, &bounded)?;
        let (nf, nr) = (st.n_free(), st.n_rows());
        if st.bounded_dep.len() > nf {
            // Every bounded dependent variable is a dense row of the condensed QP: with more
            // of them than free variables (the original plants' x >= 0 at every collocation
            // point: 750 rows at horizon 15) the sparse QP is cheaper (measured on alkylation
            // original MPC at horizon 15: condensed, 93 s to build and 0.64 s per step).
            *self.cond_refused.borrow_mut() = Some(format!(
                "{} bounded dependent variables > {nf} free ones",
                st.bounded_dep.len()
            ));
            *self.qp.borrow_mut() = Some(Self::sparse_qp(
                &self.blocks,
                &self.h_entries,
                &self.jsp,
                self.nx,
                &self.settings,
            )?);
            return Ok(());
        }
        // The dense QP over the free variables, on fixed dense sparsities: its data (reduced
        // Hessian and rows, column-major) are the nonzeros as they are.
        let qp = Conic::new(
            "rti_condensed_qp",
            &self.settings.qpsol,
            &Sparsity::dense(nf, nf),
            &Sparsity::dense(nr, nf),
            &dense_qp_options(&self.settings.qpsol, &self.settings.qp_options),
        )?;
        *self.cond.borrow_mut() = Some(Condensed { st, qp });
        Ok(())
    }

    pub fn options(&self) -> &Options {
        &self.options
    }

    /// Whether the QP is condensed (after [`Rti::set_bounds`]), or why not.
    pub fn condensed(&self) -> std::result::Result<(), String> {
        match (&*self.cond.borrow(), &*self.cond_refused.borrow()) {
            (Some(_), _) => Ok(()),
            (None, Some(why)) => Err(why.clone()),
            (None, None) => Err("not applicable or not asked for".into()),
        }
    }

    /// Whether an unconverged warm step is to be re-solved by IPOPT (`sqp_fallback=ipopt`).
    pub fn ipopt_fallback(&self) -> bool {
        self.settings.sqp_iter.ipopt_fallback
    }

    /// The largest Hessian block (variables), for reports.
    pub fn largest_block(&self) -> usize {
        self.blocks.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Preparation at (x, p_lin, lam_g): the QP data, nothing of the measurement.
    fn prepare(&self, x: &[f64], p_lin: &[f64], lam_g: &[f64]) -> Result<Prepared> {
        let t0 = Instant::now();
        let out = self.derivs.eval(&[x, p_lin, lam_g])?;
        let t1 = Instant::now();
        let (jac, hess) = (&out[0], &out[1]);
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
        // With the reduced convexification the blocks go to the elimination as they are (it
        // symmetrises them as it places them and convexifies each stage's T' H T).
        let reduced = self.reduced && self.ocp.borrow().is_some();
        let how = (self.settings.convexify, self.settings.min_eig);
        let convexified: Vec<Mat> = if reduced {
            dense
        } else {
            dense
                .into_iter()
                .map(|m| convexify(&((&m + m.transpose()) * 0.5), how.0, how.1))
                .collect()
        };
        let t2 = Instant::now();
        {
            let mut t = self.prep_times.borrow_mut();
            t[0] += (t1 - t0).as_secs_f64();
            t[1] += (t2 - t1).as_secs_f64();
        }
        if let Some(o) = self.ocp.borrow().as_ref() {
            let blocks: Vec<(Vec<usize>, Mat)> =
                self.blocks.iter().cloned().zip(convexified).collect();
            let f = o.factor(jac, &blocks, reduced.then_some(how))?;
            let mut t = self.prep_times.borrow_mut();
            t[1] += f.t_convexify;
            t[2] += t2.elapsed().as_secs_f64() - f.t_convexify;
            return Ok(Prepared::Ocp(Box::new(f)));
        }
        if let Some(c) = self.cond.borrow().as_ref() {
            let blocks: Vec<(Vec<usize>, Mat)> =
                self.blocks.iter().cloned().zip(convexified).collect();
            let f = c.st.factor(jac, &blocks)?;
            self.prep_times.borrow_mut()[2] += t2.elapsed().as_secs_f64();
            return Ok(Prepared::Condensed(Box::new(f), blocks));
        }
        let qp = self.qp.borrow();
        let Some(qp) = qp.as_ref() else {
            bail!("the RTI's sparse QP was not built");
        };
        let mut h = vec![0.0; qp.nnz_h];
        for (k, &(r, c)) in qp.entries.iter().enumerate() {
            h[qp.h_order[k]] = convexified[which[r]][(pos[r], pos[c])];
        }
        Ok(Prepared::Sparse(h, jac.clone()))
    }

    /// Feedback on the condensed QP: z0 from the equality rows at the measured p, the reduced
    /// QP, the full step and the multipliers of every row.
    fn feedback_condensed(
        &self,
        c: &Condensed,
        x: &[f64],
        (f, blocks): (&Factors, &HessianBlocks),
        (g, grad): (&[f64], &[f64]),
        input: &NlpInput,
    ) -> Result<NlpSolution> {
        let st = &c.st;
        let ng = g.len();
        let bound = |b: &[f64], i: usize, inf: f64| b.get(i).copied().unwrap_or(inf);
        let r: Vec<f64> = (0..ng).map(|i| bound(&input.lbg, i, 0.0) - g[i]).collect();
        let z0 = st.particular(f, &r)?;
        let q = {
            let mut t0 = vec![0.0; self.nx];
            for (i, &v) in st.dep.iter().enumerate() {
                t0[v] = z0[i];
            }
            let mut q = super::condense::block_mul(blocks, &t0, self.nx);
            for (qi, gi) in q.iter_mut().zip(grad) {
                *qi += gi;
            }
            q
        };
        let gr = st.reduce_gradient(f, &q);
        let a = st.ineq_offset(f, &z0);
        let (ninf, pinf) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut lbg = Vec::with_capacity(st.n_rows());
        let mut ubg = Vec::with_capacity(st.n_rows());
        for (i, &row) in st.ineq.iter().enumerate() {
            lbg.push(bound(&input.lbg, row, ninf) - g[row] - a[i]);
            ubg.push(bound(&input.ubg, row, pinf) - g[row] - a[i]);
        }
        for &dc in &st.bounded_dep {
            let v = st.dep[dc];
            lbg.push(bound(&input.lbx, v, ninf) - x[v] - z0[dc]);
            ubg.push(bound(&input.ubx, v, pinf) - x[v] - z0[dc]);
        }
        let lbx: Vec<f64> = st
            .free
            .iter()
            .map(|&v| bound(&input.lbx, v, ninf) - x[v])
            .collect();
        let ubx: Vec<f64> = st
            .free
            .iter()
            .map(|&v| bound(&input.ubx, v, pinf) - x[v])
            .collect();
        let sol = c.qp.solve(&ConicInput {
            h: f.hessian.as_slice(),
            g: &gr,
            a: f.rows.as_slice(),
            lba: &lbg,
            uba: &ubg,
            lbx: &lbx,
            ubx: &ubx,
            ..Default::default()
        })?;
        let dx = st.expand(f, &sol.x, &z0);
        let mut lam_x = vec![0.0; self.nx];
        for (i, &v) in st.free.iter().enumerate() {
            lam_x[v] = sol.lam_x[i];
        }
        for (j, &dc) in st.bounded_dep.iter().enumerate() {
            lam_x[st.dep[dc]] = sol.lam_g[st.ineq.len() + j];
        }
        let mut lam_g = vec![0.0; ng];
        for (i, &row) in st.ineq.iter().enumerate() {
            lam_g[row] = sol.lam_g[i];
        }
        if sol.status.is_success() {
            let mut gq = super::condense::block_mul(blocks, &dx, self.nx);
            for (qi, gi) in gq.iter_mut().zip(grad) {
                *qi += gi;
            }
            st.equality_multipliers(f, &gq, &lam_x, &mut lam_g)?;
        }
        Ok(NlpSolution {
            x: dx,
            lam_x,
            lam_g,
            ..sol
        })
    }

    /// Feedback: the QP at x with the measured p; its solution is (dx, lam_x, lam_g, status).
    fn feedback(&self, x: &[f64], prep: &Prepared, input: &NlpInput) -> Result<Feedback> {
        let mut out = self.fb.eval(&[x, &input.p])?;
        let grad = out.remove(1);
        let g = out.remove(0);
        let sol = self.feedback_qp(x, prep, (&g, &grad), input)?;
        Ok(Feedback { sol, grad })
    }

    /// The QP of `prep` at x with the constraint values g and the gradient grad at the
    /// measured p.
    fn feedback_qp(
        &self,
        x: &[f64],
        prep: &Prepared,
        (g, grad): (&[f64], &[f64]),
        input: &NlpInput,
    ) -> Result<NlpSolution> {
        let (h, jac) = match prep {
            Prepared::Sparse(h, jac) => (h, jac),
            Prepared::Condensed(f, blocks) => {
                let c = self.cond.borrow();
                let c = c.as_ref().expect("condensed QP built with the factors");
                return self.feedback_condensed(c, x, (f, blocks), (g, grad), input);
            }
            Prepared::Ocp(f) => {
                let o = self.ocp.borrow();
                let o = o.as_ref().expect("OCP QP built with the factors");
                return o.solve(
                    f,
                    x,
                    g,
                    grad,
                    (&input.lbx, &input.ubx),
                    (&input.lbg, &input.ubg),
                );
            }
        };
        let qp = self.qp.borrow();
        let Some(qp) = qp.as_ref() else {
            bail!("the RTI's sparse QP was not built");
        };
        let shift = |b: &[f64], at: &[f64], inf: f64| -> Vec<f64> {
            if b.is_empty() {
                vec![inf; at.len()]
            } else {
                b.iter().zip(at).map(|(b, a)| b - a).collect()
            }
        };
        let (lbx, ubx) = (
            shift(&input.lbx, x, f64::NEG_INFINITY),
            shift(&input.ubx, x, f64::INFINITY),
        );
        let (lba, uba) = (
            shift(&input.lbg, g, f64::NEG_INFINITY),
            shift(&input.ubg, g, f64::INFINITY),
        );
        Ok(qp.qp.solve(&ConicInput {
            h,
            g: grad,
            a: jac,
            lba: &lba,
            uba: &uba,
            lbx: &lbx,
            ubx: &ubx,
            ..Default::default()
        })?)
    }

    /// The step length along dx from x by backtracking on the l1 merit function
    /// ([`LineSearch::Merit`]).
    fn merit_step(
        &self,
        x: &[f64],
        dx: &[f64],
        grad: &[f64],
        mu: f64,
        input: &NlpInput,
    ) -> Result<f64> {
        let phi = |x: &[f64]| -> Result<f64> {
            let fg = self.fg.eval(&[x, &input.p])?;
            Ok(fg[0][0] + mu * violation_l1(x, &fg[1], input))
        };
        let fg = self.fg.eval(&[x, &input.p])?;
        let viol = violation_l1(x, &fg[1], input);
        let phi0 = fg[0][0] + mu * viol;
        let slope = grad.iter().zip(dx).map(|(g, d)| g * d).sum::<f64>() - mu * viol;
        let mut alpha = 1.0;
        let mut trial = vec![0.0; x.len()];
        for _ in 0..10 {
            for ((t, xi), d) in trial.iter_mut().zip(x).zip(dx) {
                *t = xi + alpha * d;
            }
            let p = phi(&trial)?;
            if p.is_finite() && p <= phi0 + 1e-4 * alpha * slope.min(0.0) {
                return Ok(alpha);
            }
            alpha *= 0.5;
        }
        Ok(alpha * 2.0)
    }

    /// One RTI step (warm: `input` carries multipliers) or the cold step's SQP (no
    /// multipliers), on the flat layout.
    pub fn solve(&self, input: &NlpInput) -> Result<NlpSolution> {
        if (self.cond_structure.is_some() || self.ocp_route)
            && self.cond.borrow().is_none()
            && self.ocp.borrow().is_none()
            && self.qp.borrow().is_none()
        {
            self.set_bounds(&input.lbx, &input.ubx)?;
        }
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
        let (mut t_prep, mut t_fb, mut t_fun, mut t_qp) = (0.0, 0.0, 0.0, 0.0);
        let mut iterations = 0i64;
        let mut mu = 0.0f64;
        let mut status = SolveStatus::MaximumIterationsExceeded;
        let p_lin = if warm {
            self.p_prev
                .borrow()
                .clone()
                .unwrap_or_else(|| input.p.clone())
        } else {
            input.p.clone()
        };
        let (limit, tol) = if warm {
            (self.settings.sqp_iter.max, self.settings.sqp_iter.tol)
        } else {
            (self.settings.max_iter, self.settings.tol)
        };
        for it in 0..limit {
            let lin = if it == 0 { &p_lin } else { &input.p };
            let t0 = Instant::now();
            let par = self.prepare(&x, lin, &lam_g)?;
            let t1 = Instant::now();
            let Feedback { sol: q, grad } = self.feedback(&x, &par, input)?;
            t_qp += q.t_wall_call;
            let (dx, lx, lg, qs) = (q.x, q.lam_x, q.lam_g, q.status);
            let t2 = Instant::now();
            // The first linearisation is the preparation (before the measurement); every
            // later warm iteration waits for the measurement, so it is feedback time (the cold
            // step's iterations are split as they come).
            if it == 0 || !warm {
                t_prep += (t1 - t0).as_secs_f64();
                t_fb += (t2 - t1).as_secs_f64();
            } else {
                t_fb += (t2 - t0).as_secs_f64();
            }
            t_fun += (t1 - t0).as_secs_f64();
            iterations += 1;
            if !qs.is_success() || dx.iter().any(|v| !v.is_finite()) {
                // A later warm QP that fails leaves the iterate of the ones before (at least
                // the real-time iteration's); a failed first QP is the step's failure. With
                // the IPOPT fallback the step is unconverged either way.
                let fallback = warm && self.settings.sqp_iter.ipopt_fallback;
                status = if warm && it > 0 && !fallback {
                    SolveSucceeded
                } else if qs.is_success() {
                    SolveStatus::MaximumIterationsExceeded
                } else {
                    qs
                };
                break;
            }
            let step = dx.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let alpha = match self.settings.sqp_iter.line_search {
                LineSearch::Merit if warm => {
                    let lam_max = lg.iter().chain(&lx).fold(0.0f64, |a, v| a.max(v.abs()));
                    mu = mu.max(2.0 * lam_max);
                    let t = Instant::now();
                    let a = self.merit_step(&x, &dx, &grad, mu, input)?;
                    t_fb += t.elapsed().as_secs_f64();
                    a
                }
                _ => 1.0,
            };
            for (xi, d) in x.iter_mut().zip(&dx) {
                *xi += alpha * d;
            }
            if alpha == 1.0 {
                lam_g = lg;
                lam_x = lx;
            } else {
                for (l, q) in lam_g.iter_mut().zip(&lg) {
                    *l += alpha * (q - *l);
                }
                for (l, q) in lam_x.iter_mut().zip(&lx) {
                    *l += alpha * (q - *l);
                }
            }
            if step <= tol || (warm && it + 1 == limit && !self.settings.sqp_iter.ipopt_fallback) {
                status = SolveSucceeded;
                break;
            }
        }
        *self.p_prev.borrow_mut() = Some(input.p.clone());
        let fg = self.fg.eval(&[&x, &input.p])?;
        let mut t_wall = std::collections::BTreeMap::new();
        t_wall.insert("rti_preparation".to_string(), t_prep);
        t_wall.insert("rti_feedback".to_string(), t_fb);
        t_wall.insert("rti_qp_solve".to_string(), t_qp);
        t_wall.insert("nlp_derivatives".to_string(), t_fun);
        let pt = std::mem::take(&mut *self.prep_times.borrow_mut());
        t_wall.insert("rti_derivative_evaluation".to_string(), pt[0]);
        t_wall.insert("rti_convexification".to_string(), pt[1]);
        t_wall.insert("rti_condensing".to_string(), pt[2]);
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
