//! The stage-wise form of a horizon with state blocks (Radau collocation of continuous models,
//! the sparse LTI form): the same NLP with its variables and constraints ordered by stage, as
//! structure-exploiting solvers detect it (fatrop, HPIPM: variables [x_0 u_0 x_1 u_1 ... x_N],
//! constraints [gap_0 lincon_0 gap_1 lincon_1 ...], gap_k: x_{k+1} = F_k(x_k, u_k), lincon_k a
//! function of (x_k, u_k) only).
//!
//! In the flat NLP the state at the start of interval k is the last collocation point
//! P~_{k-1,d} = [Z~, V] of block k-1 (V its lifted TPWL distances, if any, which the output
//! y_k reads), so interval k's residuals and output couple two blocks; and the output slacks
//! follow all blocks. Here each interval k >= 1 gets a state copy X_k of the whole point with
//! the gap X_k - P~_{k-1,d} = 0, interval k's residuals and output y_k use X_k, and stage k's
//! "controls" are block k, the output slacks s_k (and limit slacks t_k) of y_k; y_N (a function
//! of block N-1 only) and its slacks belong to stage N-1; stage 0 has no state (x_0 = p), stage
//! N only X_N. The optimum is the flat NLP's (X_k equals P~_{k-1,d}); [`StageMap`] carries
//! points and multipliers between the two layouts.
use anyhow::{bail, Result};
use casadi_ffi::{Expr, NlpInput, NlpSolution};

use super::horizon::{Horizon, Symbolic};

/// The block layout of a horizon with state blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub n: usize,
    pub nu: usize,
    /// Collocation points per interval (1 for the sparse LTI form).
    pub degree: usize,
    /// States per point (the first nx entries of a point; X_k has nx + nl entries).
    pub nx: usize,
    /// Lifted values per point after its state.
    pub nl: usize,
    /// Residual rows of g per interval.
    pub rows: usize,
}

impl Layout {
    /// The layout of `h`, or why it has no stage structure.
    pub fn of(h: &Horizon) -> Result<Self> {
        if h.nn_lift.is_some() || h.states_per_block == 0 {
            bail!(
                "this horizon has no state variables per interval (the NN predictor and the \
                 condensed LTI form couple every input with every output), so it has no stage \
                 structure"
            );
        }
        let nx = h.state_scale.len();
        let nl = h
            .lift
            .as_ref()
            .map_or(0, |l| l.l0.len() * if l.weights { 2 } else { 1 });
        let point = nx + nl;
        if point == 0 || !h.states_per_block.is_multiple_of(point) || !h.ng.is_multiple_of(h.n) {
            bail!("the horizon's blocks do not split into collocation points");
        }
        Ok(Layout {
            n: h.n,
            nu: h.u_scale.len(),
            degree: h.states_per_block / point,
            nx,
            nl,
            rows: h.ng / h.n,
        })
    }

    fn block(&self) -> usize {
        self.nu + self.degree * (self.nx + self.nl)
    }

    /// Index in w of entry `i` of point `j`'s state in block `k`.
    fn z_index(&self, k: usize, j: usize, i: usize) -> usize {
        k * self.block() + self.nu + j * (self.nx + self.nl) + i
    }
}

/// The horizon's expressions rewritten on stage-wise symbols.
pub struct Staged<E: Expr> {
    /// Block k's symbols in w order: the input, then per point its state and lifted values.
    pub blocks: Vec<Vec<E>>,
    /// X_1..X_N, each the state and the lifted values of a collocation point.
    pub states: Vec<E>,
    /// Physical inputs u_0..u_{N-1}, outputs y_0..y_N and every interval's residuals, on the
    /// new symbols (interval k >= 1 and y_k, 1 <= k < N, on X_k).
    pub u: Vec<E>,
    pub y: Vec<E>,
    pub res: Vec<E>,
    /// The gaps X_{k+1} - P~_{k,d}, k = 0..N-1 (fatrop needs the form x_{k+1} - F(x_k, u_k)).
    pub gaps: Vec<E>,
}

/// Rewrite a horizon on stage-wise symbols.
pub fn transform<E: Expr>(h: &Symbolic<E>, l: &Layout) -> Result<Staged<E>> {
    let mut blocks = Vec::with_capacity(l.n);
    let mut last_z = Vec::with_capacity(l.n);
    let mut last_v = Vec::with_capacity(l.n);
    for k in 0..l.n {
        let mut b = vec![E::sym(&format!("u{k}"), l.nu, 1)?];
        for j in 0..l.degree {
            let z = E::sym(&format!("z{k}_{j}"), l.nx, 1)?;
            if j + 1 == l.degree {
                last_z.push(z.clone());
            }
            b.push(z);
            if l.nl > 0 {
                let v = E::sym(&format!("v{k}_{j}"), l.nl, 1)?;
                if j + 1 == l.degree {
                    last_v.push(v.clone());
                }
                b.push(v);
            }
        }
        blocks.push(b);
    }
    let w_new = E::vertcat(&blocks.concat())?;
    // X_k: the state and, with lifted values, V_k (the lifted values the output y_k reads at
    // the interval's start), so that no expression couples two blocks.
    let state_z: Vec<E> = (1..=l.n)
        .map(|k| E::sym(&format!("x{k}"), l.nx, 1))
        .collect::<casadi_ffi::Result<_>>()?;
    let state_v: Vec<E> = (1..=l.n)
        .map(|k| E::sym(&format!("xv{k}"), l.nl, 1))
        .collect::<casadi_ffi::Result<_>>()?;
    let states: Vec<E> = (0..l.n)
        .map(|k| {
            if l.nl > 0 {
                E::vertcat(&[state_z[k].clone(), state_v[k].clone()])
            } else {
                Ok(state_z[k].clone())
            }
        })
        .collect::<casadi_ffi::Result<_>>()?;
    let on_new = |e: &E| e.substitute(&h.w, &w_new);
    // Interval k >= 1 starts from X_k instead of the point P~_{k-1,d} = [Z~, V].
    let from_state = |e: E, k: usize| -> Result<E> {
        if k == 0 {
            return Ok(e);
        }
        let e = e.substitute(&last_z[k - 1], &state_z[k - 1])?;
        if l.nl > 0 {
            Ok(e.substitute(&last_v[k - 1], &state_v[k - 1])?)
        } else {
            Ok(e)
        }
    };
    let u = h.u.iter().map(on_new).collect::<casadi_ffi::Result<_>>()?;
    let mut y = Vec::with_capacity(l.n + 1);
    for (k, yk) in h.y.iter().enumerate() {
        let e = on_new(yk)?;
        y.push(if k < l.n { from_state(e, k)? } else { e });
    }
    let mut res = Vec::with_capacity(l.n);
    for k in 0..l.n {
        let e = on_new(&h.g.rows_range(k * l.rows..(k + 1) * l.rows)?)?;
        res.push(from_state(e, k)?);
    }
    let gaps = (0..l.n)
        .map(|k| {
            let last = if l.nl > 0 {
                E::vertcat(&[last_z[k].clone(), last_v[k].clone()])?
            } else {
                last_z[k].clone()
            };
            Ok(states[k].clone() - last)
        })
        .collect::<Result<_>>()?;
    Ok(Staged {
        blocks,
        states,
        u,
        y,
        res,
        gaps,
    })
}

/// Where every entry of the stage-wise x and g comes from in the flat NLP's x = [w, s, t] and
/// g = [residuals, y + s, q(y) - t].
#[derive(Debug, Clone, PartialEq)]
pub struct StageMap {
    /// Flat index of every stage-wise variable; a state copy X_k points at P~_{k-1,d}.
    pub x_src: Vec<usize>,
    pub x_copy: Vec<bool>,
    /// Flat row of every stage-wise constraint; `None` for a gap.
    pub g_src: Vec<Option<usize>>,
    pub nx_flat: usize,
    pub ng_flat: usize,
    /// The stage-wise variables of each stage (contiguous ranges, stage 0 first).
    pub stages: Vec<std::ops::Range<usize>>,
    /// Free stage-wise variables (inputs and slacks; the others, state copies, collocation
    /// points and lifted values, are determined by the equality rows given these).
    pub free: Vec<bool>,
    /// Equality rows of the stage-wise g.
    pub equality: Vec<bool>,
}

/// The stage-wise NLP: x, g (equality flags), and the map to the flat layout.
pub struct StagedNlp<E: Expr> {
    pub x: E,
    pub g: E,
    pub f: E,
    pub equality: Vec<bool>,
    pub map: StageMap,
}

/// Assemble the stage-wise NLP from `st` with output slacks `s_j` (ny each) and, with limits,
/// limit slacks `t_j` (nb each) and the limit expressions q_j of y_j; `f` the objective (on
/// `st`'s symbols, the slacks' penalties included).
pub fn assemble<E: Expr>(
    st: &Staged<E>,
    l: &Layout,
    ny: usize,
    s: &[E],
    limits: Option<(&[E], &[E], usize)>,
    f: E,
) -> Result<StagedNlp<E>> {
    let n = l.n;
    let nw = n * l.block();
    let nb = limits.map_or(0, |(_, _, nb)| nb);
    let (mut xs, mut gs) = (Vec::new(), Vec::new());
    let (mut x_src, mut x_copy, mut g_src, mut equality) = (vec![], vec![], vec![], vec![]);
    let mut stages = Vec::with_capacity(n + 1);
    let mut ng_res = 0;
    let ng_flat_res = n * l.rows;
    // Slack j's variables and its constraint rows.
    let mut free = Vec::new();
    let slack_stage = |j: usize,
                       xs: &mut Vec<E>,
                       gs: &mut Vec<E>,
                       x_src: &mut Vec<usize>,
                       x_copy: &mut Vec<bool>,
                       free: &mut Vec<bool>,
                       g_src: &mut Vec<Option<usize>>,
                       equality: &mut Vec<bool>|
     -> Result<()> {
        xs.push(s[j].clone());
        gs.push(st.y[j].clone() + s[j].clone());
        for i in 0..ny {
            x_src.push(nw + j * ny + i);
            x_copy.push(false);
            free.push(true);
            g_src.push(Some(ng_flat_res + j * ny + i));
            equality.push(false);
        }
        if let Some((t, q, nb)) = limits {
            xs.push(t[j].clone());
            gs.push(q[j].clone() - t[j].clone());
            for i in 0..nb {
                x_src.push(nw + (n + 1) * ny + j * nb + i);
                x_copy.push(false);
                free.push(true);
                g_src.push(Some(ng_flat_res + (n + 1) * ny + j * nb + i));
                equality.push(false);
            }
        }
        Ok(())
    };
    for k in 0..n {
        let start = x_src.len();
        if k > 0 {
            xs.push(st.states[k - 1].clone());
            for i in 0..l.nx + l.nl {
                x_src.push(l.z_index(k - 1, l.degree - 1, i));
                x_copy.push(true);
                free.push(false);
            }
        }
        xs.extend(st.blocks[k].iter().cloned());
        for i in 0..l.block() {
            x_src.push(k * l.block() + i);
            x_copy.push(false);
            free.push(i < l.nu);
        }
        // gap_k, then lincon_k: the residuals, the slacks' rows (y_N's too at the last stage).
        gs.push(st.gaps[k].clone());
        g_src.extend(std::iter::repeat_n(None, l.nx + l.nl));
        equality.extend(std::iter::repeat_n(true, l.nx + l.nl));
        gs.push(st.res[k].clone());
        for i in 0..l.rows {
            g_src.push(Some(k * l.rows + i));
            equality.push(true);
        }
        ng_res += l.rows;
        slack_stage(
            k,
            &mut xs,
            &mut gs,
            &mut x_src,
            &mut x_copy,
            &mut free,
            &mut g_src,
            &mut equality,
        )?;
        if k + 1 == n {
            slack_stage(
                n,
                &mut xs,
                &mut gs,
                &mut x_src,
                &mut x_copy,
                &mut free,
                &mut g_src,
                &mut equality,
            )?;
        }
        stages.push(start..x_src.len());
    }
    let start = x_src.len();
    xs.push(st.states[n - 1].clone());
    for i in 0..l.nx + l.nl {
        x_src.push(l.z_index(n - 1, l.degree - 1, i));
        x_copy.push(true);
        free.push(false);
    }
    stages.push(start..x_src.len());
    debug_assert_eq!(ng_res, ng_flat_res);
    let map = StageMap {
        nx_flat: nw + (n + 1) * (ny + nb),
        ng_flat: ng_flat_res + (n + 1) * (ny + nb),
        x_src,
        x_copy,
        g_src,
        stages,
        free,
        equality: equality.clone(),
    };
    Ok(StagedNlp {
        x: E::vertcat(&xs)?,
        g: E::vertcat(&gs)?,
        f,
        equality,
        map,
    })
}

impl StageMap {
    /// A flat solve's data in the stage-wise layout: the state copies start at their point's
    /// value, unbounded, with zero multipliers; the gaps are equalities with zero multipliers.
    pub fn to_staged(&self, input: &NlpInput) -> NlpInput {
        let pick = |v: &[f64], copy: f64| -> Vec<f64> {
            if v.is_empty() {
                return vec![];
            }
            self.x_src
                .iter()
                .zip(&self.x_copy)
                .map(|(&i, &c)| if c { copy } else { v[i] })
                .collect()
        };
        let rows = |v: &[f64], gap: f64| -> Vec<f64> {
            if v.is_empty() {
                return vec![];
            }
            self.g_src.iter().map(|r| r.map_or(gap, |i| v[i])).collect()
        };
        let x0 = if input.x0.is_empty() {
            vec![]
        } else {
            self.x_src.iter().map(|&i| input.x0[i]).collect()
        };
        NlpInput {
            x0,
            p: input.p.clone(),
            lbx: pick(&input.lbx, f64::NEG_INFINITY),
            ubx: pick(&input.ubx, f64::INFINITY),
            lbg: rows(&input.lbg, 0.0),
            ubg: rows(&input.ubg, 0.0),
            lam_x0: input.lam_x0.as_deref().map(|v| pick(v, 0.0)),
            lam_g0: input.lam_g0.as_deref().map(|v| rows(v, 0.0)),
        }
    }

    /// A stage-wise solution in the flat layout (the state copies and gaps dropped).
    pub fn to_flat(&self, mut sol: NlpSolution) -> NlpSolution {
        let back = |v: &[f64]| -> Vec<f64> {
            let mut out = vec![0.0; self.nx_flat];
            for ((&i, &c), x) in self.x_src.iter().zip(&self.x_copy).zip(v) {
                if !c {
                    out[i] = *x;
                }
            }
            out
        };
        let back_g = |v: &[f64]| -> Vec<f64> {
            let mut out = vec![0.0; self.ng_flat];
            for (r, x) in self.g_src.iter().zip(v) {
                if let Some(i) = r {
                    out[*i] = *x;
                }
            }
            out
        };
        sol.x = back(&sol.x);
        sol.lam_x = back(&sol.lam_x);
        sol.g = back_g(&sol.g);
        sol.lam_g = back_g(&sol.lam_g);
        sol
    }
}
