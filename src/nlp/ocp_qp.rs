//! The RTI QP of the stage-wise NLP in HPIPM's optimal-control form, the collocation points
//! eliminated stage by stage (acados-style):
//!
//! ```text
//! stage k: variables X_k (state copy), U_k (inputs and slacks), D_k (collocation points,
//!          lifted values); rows E_k (collocation residuals, equalities), gap_k
//!          (X_{k+1} - P~_{k,d} = 0), O_k (output and limit slack rows, inequalities)
//! J_ED dD + J_EX dX + J_EU dU = r_E   =>   dD = Z_k [dX; dU] + z0,  Z_k = -J_ED^-1 [J_EX J_EU]
//! ```
//!
//! With T_k = [I; Z_k] (the stage's variables from [dX; dU]) the stage QP is
//! min 1/2 v' T' H_k T v + (T' (H_k t0 + grad_k))' v (t0 = [0; z0]), the gap row becomes
//! the dynamics dX_{k+1} = -(J_gap T) v - J_gap t0 + r_gap (HPIPM's x_{k+1} = A x_k + B u_k + b
//! with A, B from J_gap T), and O_k and the finitely bounded collocation points become HPIPM's
//! general rows C x_k + D u_k. HPIPM then solves the whole horizon by its Riccati recursion.
//! The collocation equalities never reach HPIPM (its interior point takes equality rows
//! only as dynamics: an equality among the general rows, lg = ug, leaves no interior).
//!
//! A bounded collocation point that the next stage copies (Radau's last point: its gap row
//! c_d dD + c_n dX_{k+1} = r reads no other variable of the stage) has its bound moved onto
//! X_{k+1}'s box: dD = a dX_{k+1} + b with a = -c_n / c_d, b = r / c_d, so lb <= dD <= ub is
//! a box on dX_{k+1} (exact; the state copies have no bounds of their own). A box multiplier m
//! of X_{k+1} maps back to the point's bound as m / a and adds m / c_n to the gap row's
//! multiplier, which leaves both stationarity rows as they were. On the alkylation original
//! rows this halves the general rows (50 -> 25 per stage, plus the output slack rows); on
//! BSM1's (degree 1) it removes them all.
//! The equality multipliers follow from the full QP's stationarity in D_k:
//! J_ED' lam_E = -(H_k dx_k + grad_k)_D - J_gap,D' lam_gap - J_O,D' lam_O - lam_x,D.
//!
//! Convexification. H_k is the stage's block of the Lagrangian Hessian, indefinite in general
//! (constraint curvature). Either its blocks come convexified (`convexify_at=full`: the about
//! 80 variables of an alkylation stage) or H_k comes as it is and the REDUCED stage Hessian is
//! convexified after the elimination (`convexify_at=reduced`, as acados does for condensed
//! stages; about 32 variables per alkylation stage):
//!
//! ```text
//! Hr_k = T' H_k T,   Hr~_k = convexify(Hr_k) = Hr_k + Delta_k,
//! H~_k = H_k + S' Delta_k S      (S selects [dX; dU] from the stage's variables: S T = I, S t0 = 0)
//! ```
//!
//! The QP solved is then exactly the full stage-wise QP with the Hessian H~_k in place of H_k:
//! T' H~_k T = Hr_k + (S T)' Delta_k (S T) = Hr~_k; its reduced gradient
//! T' (H~_k t0 + grad_k) = T' (H_k t0 + grad_k) + Delta_k S t0 = T' (H_k t0 + grad_k), so the
//! gradient is the one of H_k; and H~_k differs from H_k only in the rows of [dX; dU], so the
//! D_k rows of the stationarity, from which lam_E follows, read (H~_k dx)_D = (H_k dx)_D: the
//! multiplier recovery uses H_k as it is. On the null space of the stage's collocation
//! equations (dD = Z_k [dX; dU]) the curvature is Hr~_k >= min_eig; H~_k itself may stay
//! indefinite in the directions the equalities exclude, which the QP never sees.
use std::ops::Range;

use anyhow::{bail, Result};
use casadi_ffi::{Conic, ConicInput, NlpSolution, Options, Sparsity};

use super::rti::{convexify, Convexify};
use super::stagewise::StageMap;
use crate::surrogate::linalg::Mat;

/// Where a Jacobian nonzero goes: its stage, the row kind and local row, the local column.
#[derive(Debug, Clone, Copy)]
enum Slot {
    E(usize, usize, usize),
    Gap(usize, usize, usize),
    O(usize, usize, usize),
    /// The gap row's coefficient on X_{k+1} (stage k, gap index).
    Next(usize, usize),
}

#[derive(Debug, Clone)]
struct Stage {
    vars: Range<usize>,
    /// Local indices of X_k then U_k (the reduced variables), and of D_k.
    red: Vec<usize>,
    nxk: usize,
    dep: Vec<usize>,
    e_rows: Vec<usize>,
    gap_rows: Vec<usize>,
    o_rows: Vec<usize>,
    /// Positions in `dep` with a finite bound that stay general rows.
    bounded: Vec<usize>,
    /// Bounded positions in `dep` that are the next stage's state copy (the gap row i reads
    /// only that variable in this stage): (position in `dep`, i). Their bound goes onto
    /// X_{k+1,i}'s box (the module header).
    moved: Vec<(usize, usize)>,
    red_off: usize,
    row_off: usize,
}

impl Stage {
    fn n_rows(&self) -> usize {
        self.gap_rows.len() + self.o_rows.len() + self.bounded.len()
    }
}

/// The structure of the stage-wise QP in OCP form and its HPIPM solver.
pub struct StageQp {
    n: usize,
    ng: usize,
    stages: Vec<Stage>,
    slots: Vec<Slot>,
    h_order: Vec<usize>,
    a_order: Vec<usize>,
    nnz_h: usize,
    nnz_a: usize,
    n_red: usize,
    n_rows: usize,
    qp: Conic,
    /// Stage of every Hessian block.
    block_stage: Vec<usize>,
}

/// One linearisation's stage factors.
pub struct StageFactors {
    /// Each stage's J_ED factorised (solves with J_ED and, for the multipliers, J_ED').
    lu: Vec<StageLu>,
    /// Z_k (|D_k| x n_k), H_k (stage-local), J_gap and J_O (stage-local columns).
    z: Vec<Mat>,
    h: Vec<Mat>,
    jg: Vec<Mat>,
    jo: Vec<Mat>,
    /// Per stage and moved bound (`Stage::moved`), the gap row's coefficients on the
    /// collocation point and on the next state copy.
    moved: Vec<Vec<(f64, f64)>>,
    /// The QP's Hessian and row nonzeros.
    h_nz: Vec<f64>,
    a_nz: Vec<f64>,
    /// Seconds spent convexifying the reduced stage Hessians (0 without).
    pub t_convexify: f64,
}

/// A stage's J_ED by faer's partial-pivoting LU (about half of nalgebra's time for the
/// alkylation stages' 50 x 50 with 33 right-hand sides, and a transposed solve from the same
/// factors).
struct StageLu(faer::linalg::solvers::PartialPivLu<f64>);

impl StageLu {
    fn new(m: &Mat) -> Self {
        faer::set_global_parallelism(faer::Par::Seq);
        let f = faer::Mat::<f64>::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)]);
        StageLu(f.partial_piv_lu())
    }

    /// J^-1 b or, `transposed`, J^-T b; None if the result is not finite (J singular).
    fn solve(&self, b: &Mat, transposed: bool) -> Option<Mat> {
        use faer::linalg::solvers::Solve;
        let rhs = faer::Mat::<f64>::from_fn(b.nrows(), b.ncols(), |i, j| b[(i, j)]);
        let x = if transposed {
            self.0.solve_transpose(&rhs)
        } else {
            self.0.solve(&rhs)
        };
        let out = Mat::from_fn(x.nrows(), x.ncols(), |i, j| x[(i, j)]);
        out.iter().all(|v| v.is_finite()).then_some(out)
    }
}

/// HPIPM's dimensions per stage: (nx, nu, ng), N + 1 entries (nu of the last one is 0).
pub type Dims = Vec<(usize, usize, usize)>;

impl StageQp {
    /// The structure from the stage map, the Jacobian's nonzeros (row, col) in storage order,
    /// the Hessian blocks (each inside one stage), which stage-wise variables have a finite
    /// bound, and the QP solver's options (HPIPM's N, nx, nu, ng are added). With
    /// `move_bounds` the bound of a collocation point that the next stage's state copies goes
    /// onto that state's box instead of a general row (the module header).
    pub fn new(
        map: &StageMap,
        jac: &[(usize, usize)],
        blocks: &[Vec<usize>],
        bounded: &[bool],
        options: &Options,
        move_bounds: bool,
    ) -> Result<Self> {
        let n = map.x_src.len();
        let ng = map.g_src.len();
        let mut stage_of = vec![0usize; n];
        for (k, r) in map.stages.iter().enumerate() {
            for v in r.clone() {
                stage_of[v] = k;
            }
        }
        let mut row_stage = vec![usize::MAX; ng];
        for &(r, c) in jac {
            row_stage[r] = row_stage[r].min(stage_of[c]);
        }
        let mut stages: Vec<Stage> = map
            .stages
            .iter()
            .map(|r| {
                let mut x = vec![];
                let mut u = vec![];
                let mut dep = vec![];
                for (l, v) in r.clone().enumerate() {
                    if map.x_copy[v] {
                        x.push(l);
                    } else if map.free[v] {
                        u.push(l);
                    } else {
                        dep.push(l);
                    }
                }
                let nxk = x.len();
                x.extend(u);
                let bounded_d = (0..dep.len())
                    .filter(|&i| bounded[r.start + dep[i]])
                    .collect();
                Stage {
                    vars: r.clone(),
                    red: x,
                    nxk,
                    dep,
                    e_rows: vec![],
                    gap_rows: vec![],
                    o_rows: vec![],
                    bounded: bounded_d,
                    moved: vec![],
                    red_off: 0,
                    row_off: 0,
                }
            })
            .collect();
        let ns = stages.len();
        // Gap rows by the X_{k+1} entry they carry.
        let mut gap_index = vec![usize::MAX; ng];
        for &(r, c) in jac {
            let gap = map.equality[r] && map.g_src[r].is_none();
            if gap && stage_of[c] == row_stage[r] + 1 {
                let next = &map.stages[stage_of[c]];
                if !map.x_copy[c] {
                    bail!("gap row {r} reads a variable of the next stage that is no state copy");
                }
                gap_index[r] = c - next.start;
            }
        }
        for r in 0..ng {
            if row_stage[r] == usize::MAX {
                bail!("row {r} of the stage-wise NLP has no variable: no OCP structure");
            }
            let s = &mut stages[row_stage[r]];
            if map.equality[r] && map.g_src[r].is_none() {
                s.gap_rows.push(r);
            } else if map.equality[r] {
                s.e_rows.push(r);
            } else {
                s.o_rows.push(r);
            }
        }
        for k in 0..ns {
            let nx_next = if k + 1 < ns { stages[k + 1].nxk } else { 0 };
            let s = &mut stages[k];
            s.gap_rows.sort_by_key(|&r| gap_index[r]);
            if s.gap_rows.len() != nx_next
                || s.gap_rows
                    .iter()
                    .enumerate()
                    .any(|(i, &r)| gap_index[r] != i)
            {
                bail!(
                    "stage {k}: {} gap rows for {nx_next} states of the next stage: no OCP structure",
                    s.gap_rows.len()
                );
            }
            if s.e_rows.len() != s.dep.len() {
                bail!(
                    "stage {k}: {} equality rows for {} collocation variables: no OCP structure",
                    s.e_rows.len(),
                    s.dep.len()
                );
            }
            if k + 1 == ns && s.red.len() != s.nxk {
                bail!("the last stage has controls: no OCP structure");
            }
        }
        let mut local_row = vec![0usize; ng];
        for s in &stages {
            for (i, &r) in s.e_rows.iter().enumerate() {
                local_row[r] = i;
            }
            for (i, &r) in s.gap_rows.iter().enumerate() {
                local_row[r] = i;
            }
            for (i, &r) in s.o_rows.iter().enumerate() {
                local_row[r] = i;
            }
        }
        let mut slots = Vec::with_capacity(jac.len());
        for &(r, c) in jac {
            let (k, sc) = (row_stage[r], stage_of[c]);
            let s = &stages[k];
            let slot = if sc == k {
                let l = c - s.vars.start;
                let i = local_row[r];
                if map.equality[r] && map.g_src[r].is_none() {
                    Slot::Gap(k, i, l)
                } else if map.equality[r] {
                    Slot::E(k, i, l)
                } else {
                    Slot::O(k, i, l)
                }
            } else if gap_index[r] != usize::MAX && sc == k + 1 {
                Slot::Next(k, gap_index[r])
            } else {
                bail!("row {r} couples stages {k} and {sc}: no OCP structure");
            };
            slots.push(slot);
        }
        if move_bounds {
            // A gap row that reads one variable of its stage, a bounded collocation point,
            // makes it the next stage's state copy up to the row's coefficients: its bound
            // goes onto that copy's box (when the copy has none of its own).
            let mut in_stage: Vec<Vec<usize>> = vec![vec![]; ng];
            for (&(r, c), slot) in jac.iter().zip(&slots) {
                if let Slot::Gap(..) = slot {
                    in_stage[r].push(c);
                }
            }
            for k in 0..ns.saturating_sub(1) {
                let next = stages[k + 1].vars.start;
                let s = &mut stages[k];
                for (i, &r) in s.gap_rows.iter().enumerate() {
                    let &[c] = in_stage[r].as_slice() else {
                        continue;
                    };
                    let l = c - s.vars.start;
                    let Some(di) = s.dep.iter().position(|&d| d == l) else {
                        continue;
                    };
                    // Once per point (two gap rows reading one point would need their multipliers
                    // summed; Radau's gaps each copy their own).
                    if s.bounded.contains(&di)
                        && !bounded[next + i]
                        && !s.moved.iter().any(|m| m.0 == di)
                    {
                        s.moved.push((di, i));
                    }
                }
                let moved: Vec<usize> = s.moved.iter().map(|m| m.0).collect();
                s.bounded.retain(|di| !moved.contains(di));
            }
        }
        let mut block_stage = Vec::with_capacity(blocks.len());
        for b in blocks {
            let k = stage_of[b[0]];
            if b.iter().any(|&v| stage_of[v] != k) {
                bail!("a Hessian block spans two stages: no OCP structure");
            }
            block_stage.push(k);
        }
        let (mut red_off, mut row_off) = (0, 0);
        for s in stages.iter_mut() {
            s.red_off = red_off;
            s.row_off = row_off;
            red_off += s.red.len();
            row_off += s.n_rows();
        }
        let (n_red, n_rows) = (red_off, row_off);
        let mut ht = vec![];
        let mut at = vec![];
        for (k, s) in stages.iter().enumerate() {
            let nk = s.red.len();
            for j in 0..nk {
                for i in 0..nk {
                    ht.push((s.red_off + i, s.red_off + j));
                }
            }
            for j in 0..nk {
                for i in 0..s.n_rows() {
                    at.push((s.row_off + i, s.red_off + j));
                }
            }
            if k + 1 < ns {
                for i in 0..s.gap_rows.len() {
                    at.push((s.row_off + i, stages[k + 1].red_off + i));
                }
            }
        }
        let (hsp, h_order) = Sparsity::from_triplets(n_red, n_red, &ht);
        let (asp, a_order) = Sparsity::from_triplets(n_rows, n_red, &at);
        let dims: Vec<i64> = stages.iter().map(|s| s.nxk as i64).collect();
        let nus: Vec<i64> = stages
            .iter()
            .map(|s| (s.red.len() - s.nxk) as i64)
            .collect();
        let ngs: Vec<i64> = stages
            .iter()
            .map(|s| (s.o_rows.len() + s.bounded.len()) as i64)
            .collect();
        let opts = options
            .clone()
            .set("N", (ns - 1) as i64)
            .set("nx", dims)
            .set("nu", nus)
            .set("ng", ngs);
        let qp = Conic::new("rti_ocp_qp", "hpipm", &hsp, &asp, &opts)?;
        Ok(StageQp {
            n,
            ng,
            stages,
            slots,
            h_order,
            a_order,
            nnz_h: hsp.nnz(),
            nnz_a: asp.nnz(),
            n_red,
            n_rows,
            qp,
            block_stage,
        })
    }

    /// HPIPM's stage dimensions (nx, nu, ng).
    pub fn dims(&self) -> Dims {
        self.stages
            .iter()
            .map(|s| (s.nxk, s.red.len() - s.nxk, s.o_rows.len() + s.bounded.len()))
            .collect()
    }

    /// Preparation: per stage Z_k by one LU, the reduced Hessian T' H T and rows J T, from the
    /// Jacobian's nonzeros and the Hessian blocks: convexified already (`reduced` None), or as
    /// they are, and then each stage's T' H T convexified by `reduced` = (how, min_eig) (the
    /// module header's algebra).
    pub fn factor(
        &self,
        jac: &[f64],
        blocks: &[(Vec<usize>, Mat)],
        reduced: Option<(Convexify, f64)>,
    ) -> Result<StageFactors> {
        let ns = self.stages.len();
        let mut h: Vec<Mat> = self
            .stages
            .iter()
            .map(|s| Mat::zeros(s.vars.len(), s.vars.len()))
            .collect();
        // Each block symmetrised as it is placed (the Hessian's two triangles may differ by
        // round-off; the elimination below uses H_rd for H_dr').
        for ((vars, b), &k) in blocks.iter().zip(&self.block_stage) {
            let st = self.stages[k].vars.start;
            for (j, &vj) in vars.iter().enumerate() {
                for (i, &vi) in vars.iter().enumerate() {
                    h[k][(vi - st, vj - st)] = 0.5 * (b[(i, j)] + b[(j, i)]);
                }
            }
        }
        let mut je: Vec<Mat> = self
            .stages
            .iter()
            .map(|s| Mat::zeros(s.e_rows.len(), s.vars.len()))
            .collect();
        let mut jg: Vec<Mat> = self
            .stages
            .iter()
            .map(|s| Mat::zeros(s.gap_rows.len(), s.vars.len()))
            .collect();
        let mut jo: Vec<Mat> = self
            .stages
            .iter()
            .map(|s| Mat::zeros(s.o_rows.len(), s.vars.len()))
            .collect();
        let mut next: Vec<Vec<f64>> = self
            .stages
            .iter()
            .map(|s| vec![0.0; s.gap_rows.len()])
            .collect();
        for (slot, &v) in self.slots.iter().zip(jac) {
            match *slot {
                Slot::E(k, i, l) => je[k][(i, l)] = v,
                Slot::Gap(k, i, l) => jg[k][(i, l)] = v,
                Slot::O(k, i, l) => jo[k][(i, l)] = v,
                Slot::Next(k, i) => next[k][i] = v,
            }
        }
        let mut h_nz = vec![0.0; self.nnz_h];
        let mut a_nz = vec![0.0; self.nnz_a];
        let (mut lu, mut zs) = (vec![], vec![]);
        let mut moved = Vec::with_capacity(ns);
        let (mut hi, mut ai) = (0, 0);
        let mut t_convexify = 0.0;
        for k in 0..ns {
            let s = &self.stages[k];
            let (nk, nd) = (s.red.len(), s.dep.len());
            let jed = je[k].select_columns(&s.dep);
            let jer = je[k].select_columns(&s.red);
            let f = StageLu::new(&jed);
            let z = if nd == 0 {
                Mat::zeros(0, nk)
            } else {
                match f.solve(&jer, false) {
                    Some(x) => -x,
                    None => bail!("stage {k}: the collocation equations are singular"),
                }
            };
            // T' H T with T = [I; Z] (rows `red`, `dep`): H_rr + H_rd Z + (H_rd Z)' + Z' H_dd Z.
            let hrd = h[k].select_rows(&s.red).select_columns(&s.dep);
            let hdd = h[k].select_rows(&s.dep).select_columns(&s.dep);
            let hrd_z = &hrd * &z;
            let hr = h[k].select_rows(&s.red).select_columns(&s.red)
                + &hrd_z
                + hrd_z.transpose()
                + z.transpose() * (&hdd * &z);
            let mut hr = (&hr + hr.transpose()) * 0.5;
            if let (Some((how, min_eig)), true) = (reduced, nk > 0) {
                let t0 = std::time::Instant::now();
                let c = convexify(&hr, how, min_eig);
                hr = (&c + c.transpose()) * 0.5;
                t_convexify += t0.elapsed().as_secs_f64();
            }
            for j in 0..nk {
                for i in 0..nk {
                    h_nz[self.h_order[hi]] = hr[(i, j)];
                    hi += 1;
                }
            }
            // J T for the (sparse) gap and output rows: row i of J T is the sum over the row's
            // nonzeros J_il of T's row l (a unit row for l in `red`, Z's row for l in `dep`).
            let rows_times_t = |j: &Mat| -> Mat {
                let mut out = Mat::zeros(j.nrows(), nk);
                for (ci, &l) in s.red.iter().enumerate() {
                    for i in 0..j.nrows() {
                        out[(i, ci)] += j[(i, l)];
                    }
                }
                for (di, &l) in s.dep.iter().enumerate() {
                    for i in 0..j.nrows() {
                        let v = j[(i, l)];
                        if v != 0.0 {
                            for c in 0..nk {
                                out[(i, c)] += v * z[(di, c)];
                            }
                        }
                    }
                }
                out
            };
            let rg = rows_times_t(&jg[k]);
            let ro = rows_times_t(&jo[k]);
            let ngap = s.gap_rows.len();
            let no = s.o_rows.len();
            for j in 0..nk {
                for i in 0..s.n_rows() {
                    let v = if i < ngap {
                        rg[(i, j)]
                    } else if i < ngap + no {
                        ro[(i - ngap, j)]
                    } else {
                        z[(s.bounded[i - ngap - no], j)]
                    };
                    a_nz[self.a_order[ai]] = v;
                    ai += 1;
                }
            }
            if k + 1 < ns {
                for &v in &next[k] {
                    a_nz[self.a_order[ai]] = v;
                    ai += 1;
                }
            }
            let mut mk = Vec::with_capacity(s.moved.len());
            for &(di, i) in &s.moved {
                let (cd, cn) = (jg[k][(i, s.dep[di])], next[k][i]);
                if cd == 0.0 || cn == 0.0 {
                    bail!("stage {k}: gap row {i} lost its coefficient on the state it copies");
                }
                mk.push((cd, cn));
            }
            moved.push(mk);
            lu.push(f);
            zs.push(z);
        }
        Ok(StageFactors {
            lu,
            z: zs,
            h,
            jg,
            jo,
            moved,
            h_nz,
            a_nz,
            t_convexify,
        })
    }

    /// Feedback: the QP at the stage-wise point `x` with g(x, p) = `g` at the measured p, the
    /// gradient `grad` and the stage-wise bounds; its solution (dx, lam_x, lam_g, status) in
    /// the stage-wise layout.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &self,
        f: &StageFactors,
        x: &[f64],
        g: &[f64],
        grad: &[f64],
        (lbx, ubx): (&[f64], &[f64]),
        (lbg, ubg): (&[f64], &[f64]),
    ) -> Result<NlpSolution> {
        let b = |v: &[f64], i: usize, d: f64| v.get(i).copied().unwrap_or(d);
        let (ninf, pinf) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut q = vec![0.0; self.n_red];
        let (mut lba, mut uba) = (vec![0.0; self.n_rows], vec![0.0; self.n_rows]);
        let (mut qlb, mut qub) = (vec![0.0; self.n_red], vec![0.0; self.n_red]);
        let mut z0s = Vec::with_capacity(self.stages.len());
        for (k, s) in self.stages.iter().enumerate() {
            let st = s.vars.start;
            let r_e = Mat::from_iterator(
                s.e_rows.len(),
                1,
                s.e_rows.iter().map(|&r| b(lbg, r, 0.0) - g[r]),
            );
            let z0 = if s.dep.is_empty() {
                nalgebra::DVector::zeros(0)
            } else {
                match f.lu[k].solve(&r_e, false) {
                    Some(z) => z.column(0).into_owned(),
                    None => bail!("stage {k}: the collocation equations are singular"),
                }
            };
            let mut t0 = nalgebra::DVector::zeros(s.vars.len());
            for (i, &l) in s.dep.iter().enumerate() {
                t0[l] = z0[i];
            }
            let gl =
                nalgebra::DVector::from_iterator(s.vars.len(), s.vars.clone().map(|v| grad[v]));
            let qf = &f.h[k] * &t0 + gl;
            for (j, &l) in s.red.iter().enumerate() {
                let mut v = qf[l];
                for (i, _) in s.dep.iter().enumerate() {
                    v += f.z[k][(i, j)] * qf[s.dep[i]];
                }
                q[s.red_off + j] = v;
                qlb[s.red_off + j] = b(lbx, st + l, ninf) - x[st + l];
                qub[s.red_off + j] = b(ubx, st + l, pinf) - x[st + l];
            }
            let og = &f.jg[k] * &t0;
            let oo = &f.jo[k] * &t0;
            for (i, &r) in s.gap_rows.iter().enumerate() {
                let v = b(lbg, r, 0.0) - g[r] - og[i];
                lba[s.row_off + i] = v;
                uba[s.row_off + i] = v;
            }
            let ngap = s.gap_rows.len();
            for (i, &r) in s.o_rows.iter().enumerate() {
                lba[s.row_off + ngap + i] = b(lbg, r, ninf) - g[r] - oo[i];
                uba[s.row_off + ngap + i] = b(ubg, r, pinf) - g[r] - oo[i];
            }
            let off = s.row_off + ngap + s.o_rows.len();
            for (j, &di) in s.bounded.iter().enumerate() {
                let v = st + s.dep[di];
                lba[off + j] = b(lbx, v, ninf) - x[v] - z0[di];
                uba[off + j] = b(ubx, v, pinf) - x[v] - z0[di];
            }
            z0s.push(z0);
        }
        // The moved bounds: c_d dD + c_n dX_{k+1} = r (the gap row), so dD = a dX_{k+1} + b
        // with a = -c_n / c_d, b = r / c_d, and the point's box becomes X_{k+1}'s.
        for (k, s) in self.stages.iter().enumerate() {
            for (&(di, i), &(cd, cn)) in s.moved.iter().zip(&f.moved[k]) {
                let r = s.gap_rows[i];
                let (a, b0) = (-cn / cd, (b(lbg, r, 0.0) - g[r]) / cd);
                let v = s.vars.start + s.dep[di];
                let lo = (b(lbx, v, ninf) - x[v] - b0) / a;
                let hi = (b(ubx, v, pinf) - x[v] - b0) / a;
                let (lo, hi) = if a > 0.0 { (lo, hi) } else { (hi, lo) };
                let copy = self.stages[k + 1].vars.start + i;
                if b(lbx, copy, ninf).is_finite() || b(ubx, copy, pinf).is_finite() {
                    bail!(
                        "stage {}: state copy {i} got a bound of its own after the QP was built \
                         (its point's bound is on its box)",
                        k + 1
                    );
                }
                let j = self.stages[k + 1].red_off + i;
                qlb[j] = qlb[j].max(lo);
                qub[j] = qub[j].min(hi);
            }
        }
        let sol = self.qp.solve(&ConicInput {
            h: &f.h_nz,
            g: &q,
            a: &f.a_nz,
            lba: &lba,
            uba: &uba,
            lbx: &qlb,
            ubx: &qub,
            ..Default::default()
        })?;
        let mut dx = vec![0.0; self.n];
        let mut lam_x = vec![0.0; self.n];
        let mut lam_g = vec![0.0; self.ng];
        for (k, s) in self.stages.iter().enumerate() {
            let st = s.vars.start;
            let v = nalgebra::DVector::from_iterator(
                s.red.len(),
                (0..s.red.len()).map(|j| sol.x[s.red_off + j]),
            );
            let dz = &f.z[k] * &v + &z0s[k];
            let mut dxl = nalgebra::DVector::zeros(s.vars.len());
            for (j, &l) in s.red.iter().enumerate() {
                dxl[l] = v[j];
                lam_x[st + l] = sol.lam_x[s.red_off + j];
            }
            for (i, &l) in s.dep.iter().enumerate() {
                dxl[l] = dz[i];
            }
            for l in 0..s.vars.len() {
                dx[st + l] = dxl[l];
            }
            let ngap = s.gap_rows.len();
            let mut lg = nalgebra::DVector::zeros(ngap);
            for (i, &r) in s.gap_rows.iter().enumerate() {
                lam_g[r] = sol.lam_g[s.row_off + i];
                lg[i] = lam_g[r];
            }
            // A moved bound's multiplier m (on X_{k+1}'s box) in the NLP's layout: the point's
            // bound m / a and the gap row's m / c_n more (both stationarity rows unchanged).
            for (&(di, i), &(cd, cn)) in s.moved.iter().zip(&f.moved[k]) {
                let m = sol.lam_x[self.stages[k + 1].red_off + i];
                lam_x[st + s.dep[di]] = -m * cd / cn;
                lam_g[s.gap_rows[i]] += m / cn;
                lg[i] = lam_g[s.gap_rows[i]];
            }
            let mut lo = nalgebra::DVector::zeros(s.o_rows.len());
            for (i, &r) in s.o_rows.iter().enumerate() {
                lam_g[r] = sol.lam_g[s.row_off + ngap + i];
                lo[i] = lam_g[r];
            }
            let off = s.row_off + ngap + s.o_rows.len();
            for (j, &di) in s.bounded.iter().enumerate() {
                lam_x[st + s.dep[di]] = sol.lam_g[off + j];
            }
            if s.dep.is_empty() || !sol.status.is_success() {
                continue;
            }
            let gl =
                nalgebra::DVector::from_iterator(s.vars.len(), s.vars.clone().map(|v| grad[v]));
            let stat = &f.h[k] * &dxl + gl + f.jg[k].tr_mul(&lg) + f.jo[k].tr_mul(&lo);
            let rhs = Mat::from_iterator(
                s.dep.len(),
                1,
                s.dep.iter().map(|&l| -stat[l] - lam_x[st + l]),
            );
            let Some(le) = f.lu[k].solve(&rhs, true) else {
                bail!("stage {k}: the collocation equations are singular");
            };
            for (i, &r) in s.e_rows.iter().enumerate() {
                lam_g[r] = le[(i, 0)];
            }
        }
        for (k, s) in self.stages.iter().enumerate() {
            for &(_, i) in &s.moved {
                lam_x[self.stages[k + 1].vars.start + i] = 0.0;
            }
        }
        Ok(NlpSolution {
            x: dx,
            lam_x,
            lam_g,
            ..sol
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Stage 0 [u0, d0], stage 1 [X1, u1, d1], stage 2 [X2] (the variables 0..6); rows 0 and
    /// 2 collocation residuals, 1 and 3 gaps, 4 an inequality.
    fn three_stage_map() -> StageMap {
        StageMap {
            x_src: (0..6).collect(),
            x_copy: vec![false, false, true, false, false, true],
            g_src: vec![Some(0), None, Some(1), None, Some(2)],
            nx_flat: 6,
            ng_flat: 3,
            stages: vec![0..2, 2..5, 5..6],
            free: vec![true, false, false, true, false, false],
            equality: vec![true, true, true, true, false],
        }
    }

    /// The QP data on [`three_stage_map`]: the Jacobian's pattern and values (the first gap row
    /// with the coefficients `gap` on d0 and X1, every other entry +-1), one Hessian block per
    /// variable with the curvatures `hd` (the zero ones raised to 1e-6, as RTI's convexification
    /// does).
    struct ThreeStage {
        jac: Vec<(usize, usize)>,
        vals: Vec<f64>,
        blocks: Vec<Vec<usize>>,
        mats: Vec<(Vec<usize>, Mat)>,
        hd: [f64; 6],
    }

    fn three_stage(gap: (f64, f64)) -> ThreeStage {
        let jac_t = [
            (0, 0, -1.0),
            (0, 1, 1.0),
            (1, 1, gap.0),
            (1, 2, gap.1),
            (2, 2, -1.0),
            (2, 3, -1.0),
            (2, 4, 1.0),
            (3, 4, -1.0),
            (3, 5, 1.0),
            (4, 2, 1.0),
            (4, 3, 1.0),
        ];
        let jac = jac_t.iter().map(|&(r, c, _)| (r, c)).collect();
        let vals = jac_t.iter().map(|t| t.2).collect();
        let blocks: Vec<Vec<usize>> = (0..6).map(|v| vec![v]).collect();
        let hd = [1.0, 1e-6, 1e-6, 1.0, 1e-6, 1.0];
        let mats = blocks
            .iter()
            .map(|b| (b.clone(), Mat::from_element(1, 1, hd[b[0]])))
            .collect();
        ThreeStage {
            jac,
            vals,
            blocks,
            mats,
            hd,
        }
    }

    /// HPIPM with tight tolerances and `inf` as the controller sets it (with CasADi's default
    /// 1e8 HPIPM stops at its iteration limit on these QPs).
    fn tight_hpipm() -> Options {
        let tight = Options::new()
            .set("res_g_max", 1e-10)
            .set("res_b_max", 1e-10)
            .set("res_d_max", 1e-10)
            .set("res_m_max", 1e-10)
            .set("iter_max", 200);
        Options::new().set("inf", 1e4).set("hpipm", tight)
    }

    /// The bounds of collocation points that the next stage copies, d0 <= 0.15 and
    /// d1 <= 0.4, on the map of [`stage_permutation_by_hand`] with the first gap scaled,
    /// 2 X1 - 4 d0 = 0 (X1 = 2 u0): moved onto X1's and X2's boxes or kept as general rows,
    /// the same QP. By hand (objective 1/2 u0^2 + 1/2 u1^2 + 1/2 (X2 - 1)^2, X2 = 2 u0 + u1):
    /// X2 <= 0.4 and u0 <= 0.15 are active, u0 = 0.15, u1 = 0.1, with multipliers 0.05 (d0)
    /// and 0.5 (d1): dF/du1 = u1 + X2 - 1 = -0.5, dF/du0 = u0 + 2 (X2 - 1) = -1.05, which is
    /// -2 * 0.5 - 0.05. HPIPM's ng: (0, 1, 0) moved against (1, 2, 0) as rows. The hand values
    /// to 1e-5: they are of the unregularised QP, which the 1e-6 curvatures move by about 1e-7.
    #[test]
    fn a_copied_points_bound_moves_to_the_state_box() {
        let map = three_stage_map();
        let ThreeStage {
            jac,
            vals,
            blocks,
            mats,
            hd: _,
        } = three_stage((-4.0, 2.0));
        let bounded = [false, true, false, false, true, false];
        let (ninf, inf) = (f64::NEG_INFINITY, f64::INFINITY);
        let lbx = [ninf; 6];
        let ubx = [inf, 0.15, inf, inf, 0.4, inf];
        let (lbg, ubg) = ([0.0, 0.0, 0.0, 0.0, ninf], [0.0, 0.0, 0.0, 0.0, 0.5]);
        let grad = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        let solve = |moving: bool| {
            let qp = StageQp::new(&map, &jac, &blocks, &bounded, &tight_hpipm(), moving).unwrap();
            let f = qp.factor(&vals, &mats, None).unwrap();
            let sol = qp
                .solve(&f, &[0.0; 6], &[0.0; 5], &grad, (&lbx, &ubx), (&lbg, &ubg))
                .unwrap();
            assert!(sol.status.is_success(), "{:?}", sol.status);
            (qp.dims(), sol)
        };
        let (dims, moved) = solve(true);
        assert_eq!(dims, vec![(0, 1, 0), (1, 1, 1), (1, 0, 0)]);
        let (dims, rows) = solve(false);
        assert_eq!(dims, vec![(0, 1, 1), (1, 1, 2), (1, 0, 0)]);
        let want_x = [0.15, 0.15, 0.3, 0.1, 0.4, 0.4];
        for (a, b) in moved.x.iter().zip(want_x) {
            assert!((a - b).abs() < 1e-5, "x {:?}", moved.x);
        }
        let want_lx = [0.0, 0.05, 0.0, 0.0, 0.5, 0.0];
        for (a, b) in moved.lam_x.iter().zip(want_lx) {
            assert!((a - b).abs() < 1e-5, "lam_x {:?}", moved.lam_x);
        }
        // Two interior-point solves of two forms of one QP: the multipliers to 1e-7 (2e-8 apart
        // when written).
        let same = |moved: &NlpSolution, rows: &NlpSolution| {
            for (name, a, b) in [
                ("x", &moved.x, &rows.x),
                ("lam_x", &moved.lam_x, &rows.lam_x),
                ("lam_g", &moved.lam_g, &rows.lam_g),
            ] {
                for (u, v) in a.iter().zip(b.iter()) {
                    assert!((u - v).abs() < 1e-7, "{name}: moved {a:?} rows {b:?}");
                }
            }
        };
        same(&moved, &rows);
        // Away from x = 0: the first gap 3 d0 + 2 X1 (a = -2/3 < 0, d0's lower bound becomes an
        // upper bound on dX1), nonzero x and residuals g, d0 >= 0.25 and d1 <= 0.3 active. The
        // reference: qpOASES on the unpermuted six-variable QP through CasADi-Python (the same
        // H, A, bounds), computed when written: dx = (0.06, 0.05, -0.065, -0.005, -0.1, -0.1),
        // lam_x = (0, -0.2025, 0, 0, 1.205, 0), lam_g = (0.36, -0.0525, -0.105, 1.1, 0).
        let vals = three_stage((3.0, 2.0)).vals;
        let x = [0.1, 0.2, -0.3, 0.05, 0.4, 0.1];
        let g = [0.01, -0.02, 0.03, 0.0, 0.2];
        let grad = [0.3, 0.0, 0.0, -0.1, 0.0, -1.0];
        let mut lbx = [ninf; 6];
        lbx[1] = 0.25;
        let ubx = [inf, inf, inf, inf, 0.3, inf];
        let solve = |moving: bool| {
            let qp = StageQp::new(&map, &jac, &blocks, &bounded, &tight_hpipm(), moving).unwrap();
            let f = qp.factor(&vals, &mats, None).unwrap();
            let sol = qp
                .solve(&f, &x, &g, &grad, (&lbx, &ubx), (&lbg, &ubg))
                .unwrap();
            assert!(sol.status.is_success(), "{:?}", sol.status);
            sol
        };
        let (moved, rows) = (solve(true), solve(false));
        same(&moved, &rows);
        let want = [
            (
                &moved.x,
                [0.06, 0.05, -0.065, -0.005, -0.1, -0.1].as_slice(),
            ),
            (&moved.lam_x, &[0.0, -0.2025, 0.0, 0.0, 1.205, 0.0]),
            (&moved.lam_g, &[0.36, -0.0525, -0.105, 1.1, 0.0]),
        ];
        for (got, w) in want {
            for (a, b) in got.iter().zip(w) {
                assert!((a - b).abs() < 1e-5, "{got:?} against {w:?}");
            }
        }
    }

    /// Three stages by hand: stage 0 [u0, d0], stage 1 [X1, u1, d1], stage 2 [X2]; rows
    /// d0 - u0 = 0 (residual), X1 - d0 = 0 (gap), d1 - X1 - u1 = 0 (residual), X2 - d1 = 0
    /// (gap), X1 + u1 <= 0.5; objective 1/2 u0^2 + 1/2 u1^2 + 1/2 (X2 - 1)^2 at x = 0.
    /// By hand: X2 = u0 + u1 and X1 + u1 = u0 + u1 <= 0.5 is active (unconstrained 2/3), so
    /// u0 = u1 = 1/4, d0 = X1 = 1/4, d1 = X2 = 1/2; stationarity grad f + J' lam = 0 gives
    /// lam = (1/4, 1/4, 1/2, 1/2, 1/4). HPIPM dimensions: nx (0, 1, 1), nu (1, 1, 0), ng
    /// (0, 1, 0). PIQP on the unpermuted six-variable QP (the same 1e-6 curvatures) gives the
    /// same to 1e-8.
    #[test]
    fn stage_permutation_by_hand() {
        let map = three_stage_map();
        let ThreeStage {
            jac,
            vals,
            blocks,
            mats,
            hd,
        } = three_stage((-1.0, 1.0));
        let opts = tight_hpipm();
        let qp = StageQp::new(&map, &jac, &blocks, &[false; 6], &opts, true).unwrap();
        assert_eq!(qp.dims(), vec![(0, 1, 0), (1, 1, 1), (1, 0, 0)]);
        let f = qp.factor(&vals, &mats, None).unwrap();
        let grad = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        let (ninf, inf) = (f64::NEG_INFINITY, f64::INFINITY);
        let lbg = [0.0, 0.0, 0.0, 0.0, ninf];
        let ubg = [0.0, 0.0, 0.0, 0.0, 0.5];
        let sol = qp
            .solve(&f, &[0.0; 6], &[0.0; 5], &grad, (&[], &[]), (&lbg, &ubg))
            .unwrap();
        assert!(sol.status.is_success(), "{:?}", sol.status);
        let want_x = [0.25, 0.25, 0.25, 0.25, 0.5, 0.5];
        let want_l = [0.25, 0.25, 0.5, 0.5, 0.25];
        // The hand solution is of the unregularised QP: 1e-5 (the 1e-6 curvatures move it).
        for (a, b) in sol.x.iter().zip(want_x) {
            assert!((a - b).abs() < 1e-5, "x {:?}", sol.x);
        }
        for (a, b) in sol.lam_g.iter().zip(want_l) {
            assert!((a - b).abs() < 1e-5, "lam_g {:?}", sol.lam_g);
        }
        // The unpermuted QP by PIQP.
        let diag: Vec<(usize, usize)> = (0..6).map(|i| (i, i)).collect();
        let (hsp, _) = Sparsity::from_triplets(6, 6, &diag);
        let (asp, order) = Sparsity::from_triplets(5, 6, &jac);
        let mut a = vec![0.0; asp.nnz()];
        for (k, &o) in order.iter().enumerate() {
            a[o] = vals[k];
        }
        let piqp = Conic::new(
            "full",
            "piqp",
            &hsp,
            &asp,
            &Options::new().set(
                "piqp",
                Options::new()
                    .set("eps_abs", 1e-11)
                    .set("eps_rel", 1e-12)
                    .set("verbose", false),
            ),
        )
        .unwrap();
        let full = piqp
            .solve(&ConicInput {
                h: &hd,
                g: &grad,
                a: &a,
                lba: &lbg,
                uba: &ubg,
                lbx: &[ninf; 6],
                ubx: &[inf; 6],
                ..Default::default()
            })
            .unwrap();
        for (a, b) in sol.x.iter().zip(&full.x) {
            assert!(
                (a - b).abs() < 1e-8,
                "HPIPM {:?} vs PIQP {:?}",
                sol.x,
                full.x
            );
        }
        for (a, b) in sol.lam_g.iter().zip(&full.lam_g) {
            assert!(
                (a - b).abs() < 1e-8,
                "HPIPM {:?} vs PIQP {:?}",
                sol.lam_g,
                full.lam_g
            );
        }
    }

    /// Each stage's reduced Hessian as HPIPM gets it (the nonzeros in `new`'s order).
    fn reduced_hessians(qp: &StageQp, f: &StageFactors) -> Vec<Mat> {
        let mut idx = 0;
        qp.stages
            .iter()
            .map(|s| {
                let nk = s.red.len();
                let mut m = Mat::zeros(nk, nk);
                for j in 0..nk {
                    for i in 0..nk {
                        m[(i, j)] = f.h_nz[qp.h_order[idx]];
                        idx += 1;
                    }
                }
                m
            })
            .collect()
    }

    /// Two stages: stage 0 the inputs `nu` then one collocation variable d, stage 1 the state
    /// copy X1; rows d - sum(u) = 0 (residual) and X1 - d = 0 (gap); one Hessian block per
    /// stage. Solved at x = 0 with tight HPIPM tolerances.
    fn two_stage(nu: usize) -> (StageQp, Vec<f64>, Vec<Vec<usize>>) {
        let n = nu + 2;
        let map = StageMap {
            x_src: (0..n).collect(),
            x_copy: (0..n).map(|v| v == nu + 1).collect(),
            g_src: vec![Some(0), None],
            nx_flat: n,
            ng_flat: 1,
            stages: vec![0..nu + 1, nu + 1..n],
            free: (0..n).map(|v| v < nu).collect(),
            equality: vec![true, true],
        };
        let mut jac_t: Vec<(usize, usize, f64)> = (0..nu).map(|v| (0, v, -1.0)).collect();
        jac_t.extend([(0, nu, 1.0), (1, nu, -1.0), (1, nu + 1, 1.0)]);
        let jac: Vec<(usize, usize)> = jac_t.iter().map(|&(r, c, _)| (r, c)).collect();
        let vals = jac_t.iter().map(|t| t.2).collect();
        let blocks = vec![(0..=nu).collect(), vec![nu + 1]];
        let qp = StageQp::new(&map, &jac, &blocks, &vec![false; n], &tight_hpipm(), true).unwrap();
        (qp, vals, blocks)
    }

    fn solve_two_stage(qp: &StageQp, f: &StageFactors, grad: &[f64]) -> NlpSolution {
        let n = grad.len();
        let sol = qp
            .solve(
                f,
                &vec![0.0; n],
                &[0.0; 2],
                grad,
                (&[], &[]),
                (&[0.0; 2], &[0.0; 2]),
            )
            .unwrap();
        assert!(sol.status.is_success(), "{:?}", sol.status);
        sol
    }

    /// Full Hessian indefinite, reduced one positive definite. Stage 0 [u, d] with
    /// H_0 = diag(1, -1/2) (eigenvalue -1/2), d = u: T = [1; 1], T' H_0 T = 1/2 > 0, so the
    /// reduced route leaves it as it is; stage 1 H_1 = [1]. With grad = (-1, 0, 0) the QP
    /// min 1/4 u^2 + 1/2 u^2 - u has u = d = X1 = 2/3 and, from grad + H dx + J' lam = 0,
    /// lam = (u - 1, -X1) = (-1/3, -2/3) (the d row: -1/3 - 1/3 + 2/3 = 0): the NLP's own QP.
    /// The full route projects H_0 to diag(1, 1e-6) first: reduced 1 + 1e-6, u = 1 / (2 + 1e-6).
    #[test]
    fn reduced_convexification_keeps_a_positive_definite_reduced_hessian() {
        let (qp, vals, blocks) = two_stage(1);
        let raw = [
            Mat::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -0.5]),
            Mat::from_element(1, 1, 1.0),
        ];
        let grad = [-1.0, 0.0, 0.0];
        let mats: Vec<(Vec<usize>, Mat)> = blocks.iter().cloned().zip(raw.clone()).collect();
        let f = qp
            .factor(&vals, &mats, Some((Convexify::Project, 1e-6)))
            .unwrap();
        let hr = reduced_hessians(&qp, &f);
        assert!((hr[0][(0, 0)] - 0.5).abs() < 1e-14, "{}", hr[0]);
        assert!((hr[1][(0, 0)] - 1.0).abs() < 1e-14, "{}", hr[1]);
        let sol = solve_two_stage(&qp, &f, &grad);
        for (a, b) in sol.x.iter().zip([2.0 / 3.0; 3]) {
            assert!((a - b).abs() < 1e-8, "x {:?}", sol.x);
        }
        for (a, b) in sol.lam_g.iter().zip([-1.0 / 3.0, -2.0 / 3.0]) {
            assert!((a - b).abs() < 1e-8, "lam_g {:?}", sol.lam_g);
        }
        // The full route: the blocks convexified before the elimination.
        let full: Vec<(Vec<usize>, Mat)> = blocks
            .iter()
            .cloned()
            .zip(raw.iter().map(|m| convexify(m, Convexify::Project, 1e-6)))
            .collect();
        let f = qp.factor(&vals, &full, None).unwrap();
        let hr = reduced_hessians(&qp, &f);
        assert!((hr[0][(0, 0)] - (1.0 + 1e-6)).abs() < 1e-14, "{}", hr[0]);
        let sol = solve_two_stage(&qp, &f, &grad);
        assert!(
            (sol.x[0] - 1.0 / (2.0 + 1e-6)).abs() < 1e-8,
            "x {:?}",
            sol.x
        );
    }

    /// Reduced Hessian indefinite. Stage 0 [ua, ub, d] with H_0 = diag(1, 1, -1) and
    /// d = ua + ub: T = [I; 1 1], T' H_0 T = I - [1 1; 1 1] = [0 -1; -1 0], eigenvalues -1
    /// ((1, 1)/sqrt 2) and 1 ((1, -1)/sqrt 2). Projected to min_eig 1e-6:
    /// 1 ww' + 1e-6 vv' = [1/2 + e, -1/2 + e; -1/2 + e, 1/2 + e] (e = 5e-7), eigenvalues 1
    /// and 1e-6. With H_1 = [1] (X1 = ua + ub) and grad = (-1, 0, 0, 0) the reduced QP has the
    /// Hessian [3/2 + e, 1/2 + e; 1/2 + e, 3/2 + e] and gradient (-1, 0): by Cramer's rule
    /// ua = (3/2 + e) / (2 + 2e), ub = -(1/2 + e) / (2 + 2e). The multipliers satisfy the full
    /// QP's stationarity with H~ = H + S' Delta S, Delta = Hr~ - Hr on (ua, ub) only (the
    /// module header's algebra).
    #[test]
    fn reduced_convexification_clips_an_indefinite_reduced_hessian() {
        let (qp, vals, blocks) = two_stage(2);
        let h0 = Mat::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 1.0, -1.0]));
        let raw = [h0.clone(), Mat::from_element(1, 1, 1.0)];
        let mats: Vec<(Vec<usize>, Mat)> = blocks.iter().cloned().zip(raw.clone()).collect();
        let f = qp
            .factor(&vals, &mats, Some((Convexify::Project, 1e-6)))
            .unwrap();
        let hr = reduced_hessians(&qp, &f);
        let e = 5e-7;
        let want = Mat::from_row_slice(2, 2, &[0.5 + e, -0.5 + e, -0.5 + e, 0.5 + e]);
        assert!((&hr[0] - &want).amax() < 1e-12, "{}", hr[0]);
        let mut eig: Vec<f64> = hr[0]
            .clone()
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        eig.sort_by(f64::total_cmp);
        assert!(
            (eig[0] - 1e-6).abs() < 1e-12 && (eig[1] - 1.0).abs() < 1e-12,
            "{eig:?}"
        );
        let grad = [-1.0, 0.0, 0.0, 0.0];
        let sol = solve_two_stage(&qp, &f, &grad);
        let (ua, ub) = ((1.5 + e) / (2.0 + 2.0 * e), -(0.5 + e) / (2.0 + 2.0 * e));
        let want_x = [ua, ub, ua + ub, ua + ub];
        for (a, b) in sol.x.iter().zip(want_x) {
            assert!((a - b).abs() < 1e-8, "x {:?} vs {want_x:?}", sol.x);
        }
        // Stationarity of the full QP with H~: grad + H~ dx + J' lam_g = 0 in every variable.
        let mut ht = Mat::zeros(4, 4);
        ht.view_mut((0, 0), (3, 3)).copy_from(&h0);
        ht[(3, 3)] = 1.0;
        let delta = &want - Mat::from_row_slice(2, 2, &[0.0, -1.0, -1.0, 0.0]);
        let mut hd = ht.view_mut((0, 0), (2, 2));
        hd += &delta;
        let j = Mat::from_row_slice(2, 4, &[-1.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 1.0]);
        let dx = nalgebra::DVector::from_column_slice(&sol.x);
        let lam = nalgebra::DVector::from_column_slice(&sol.lam_g);
        let res = &ht * dx + nalgebra::DVector::from_column_slice(&grad) + j.transpose() * lam;
        assert!(res.amax() < 1e-8, "stationarity {res}");
        // The full route clips H_0 to diag(1, 1, 1e-6) instead: reduced I + 1e-6 [1 1; 1 1].
        let full: Vec<(Vec<usize>, Mat)> = blocks
            .iter()
            .cloned()
            .zip(raw.iter().map(|m| convexify(m, Convexify::Project, 1e-6)))
            .collect();
        let f = qp.factor(&vals, &full, None).unwrap();
        let hr = reduced_hessians(&qp, &f);
        let want = Mat::from_row_slice(2, 2, &[1.0 + 1e-6, 1e-6, 1e-6, 1.0 + 1e-6]);
        assert!((&hr[0] - &want).amax() < 1e-12, "{}", hr[0]);
    }
}
