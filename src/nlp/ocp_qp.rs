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
        // The stage LUs run sequentially (a global setting of faer's, as linalg's SVD sets it).
        faer::set_global_parallelism(faer::Par::Seq);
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
mod tests;
