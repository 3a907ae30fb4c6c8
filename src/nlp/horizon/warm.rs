//! Warm starts whose states are simulated from the new initial condition.
//!
//! The shifted previous solution satisfies the collocation equations of every interval but two:
//! the first, which starts from the new state estimate instead of the predicted one, and the
//! last, whose block repeats the one before it. [`WarmSimulator`] solves the dynamics rows of
//! g for the state variables of every block (collocation states and lifted distances), the
//! inputs held at their shifted values, so that IPOPT starts from a point that satisfies the
//! model: the shifted inputs simulated by the horizon's own discretisation from x_0.
//!
//! Newton's method on all intervals at once: the Jacobian of the dynamics in the state
//! variables is block lower triangular (interval k reads its own block and the state its
//! interval starts from), so each iteration is one evaluation of g and its Jacobian and one
//! LU per interval, by block forward substitution. The measurements behind the default are in
//! docs/performance.md P70.
use anyhow::{anyhow, bail, Result};
use casadi_ffi::{Expr, Function};
use serde::{Deserialize, Serialize};

use super::{Horizon, HorizonExpr, Symbolic};

/// Newton iterations before the simulation is given up (the shifted start is then kept).
pub const MAX_NEWTON: usize = 10;
/// Largest dynamics residual (scaled, as in g) at which the simulation has converged.
pub const NEWTON_TOL: f64 = 1e-9;

/// How a warm step starts its states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarmStates {
    /// Simulated under IPOPT on horizons that read a disturbance forecast (the BSM1 influent
    /// slots), shifted otherwise: under the other methods (which linearise at, or keep a
    /// working set from, the shifted point) and on the constant-disturbance horizons, where
    /// P70 measured no consistent gain (the alkylation rows 0.46-1.76x).
    #[default]
    Auto,
    /// The shifted inputs simulated from the new initial condition ([`WarmSimulator`]).
    Simulated,
    /// The previous solution shifted by one interval, the last block repeated.
    Shifted,
}

impl WarmStates {
    pub const NAMES: [&'static str; 3] = ["auto", "simulated", "shifted"];

    /// The value read from results files written before the option existed.
    pub fn legacy() -> Self {
        WarmStates::Shifted
    }

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(WarmStates::Auto),
            "simulated" => Ok(WarmStates::Simulated),
            "shifted" => Ok(WarmStates::Shifted),
            other => bail!(
                "unknown --warm-states '{other}' (expected one of: {})",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            WarmStates::Auto => "auto",
            WarmStates::Simulated => "simulated",
            WarmStates::Shifted => "shifted",
        }
    }
}

/// What a warm step's simulation did (recorded per step in the results files).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WarmSimulation {
    /// Newton iterations (Jacobian evaluations and block solves).
    pub newton_iterations: usize,
    /// False when Newton did not reach [`NEWTON_TOL`] in [`MAX_NEWTON`] iterations or met a
    /// singular block: the step then starts from the shifted solution.
    pub converged: bool,
    /// The largest dynamics residual of the point the step starts from.
    pub residual: f64,
    pub seconds: f64,
}

/// One Jacobian nonzero in a state column: the interval of its row, the row within that
/// interval, the block of its column and the column within that block's states.
#[derive(Debug, Clone, Copy)]
struct Entry {
    interval: usize,
    row: usize,
    block: usize,
    col: usize,
}

/// Newton on the dynamics rows of a collocation horizon in its state variables.
pub struct WarmSimulator {
    /// `[w, p] -> [g, dg/dw]`.
    fun: Function,
    /// Per nonzero of dg/dw: `None` for input columns (held fixed).
    entries: Vec<Option<Entry>>,
    n: usize,
    block: usize,
    inputs: usize,
    per: usize,
}

impl WarmSimulator {
    /// The simulator of `h`; `None` when the horizon has no state blocks to simulate (the NN,
    /// the condensed LTI and single-piece forms) or variables outside its interval blocks.
    pub fn of(h: &Horizon) -> Result<Option<Self>> {
        let n = h.n;
        if h.states_per_block == 0 || n == 0 || h.nn_lift.is_some() || h.nw != n * h.block {
            return Ok(None);
        }
        let per = h.states_per_block;
        if h.ng != n * per {
            bail!(
                "warm-start simulation: {} dynamics rows for {n} intervals of {per} states",
                h.ng
            );
        }
        fn make<E: Expr>(s: &Symbolic<E>) -> Result<Function> {
            let j = s.g.jacobian(&s.w)?;
            Ok(Function::new(
                "warm_simulation",
                &[("w", &s.w), ("p", &s.p)],
                &[("g", &s.g), ("j", &j)],
            )?)
        }
        let fun = match &h.expr {
            HorizonExpr::Sx(s) => make(s)?,
            HorizonExpr::Mx(s) => make(s)?,
        };
        let inputs = h.block - per;
        let mut entries = Vec::new();
        for (r, c) in fun.sparsity_out(1)?.triplets() {
            let (interval, block) = (r / per, c / h.block);
            let col = c % h.block;
            if col < inputs {
                entries.push(None);
                continue;
            }
            if block > interval {
                bail!(
                    "warm-start simulation: the dynamics of interval {interval} read the states \
                     of interval {block}"
                );
            }
            entries.push(Some(Entry {
                interval,
                row: r % per,
                block,
                col: col - inputs,
            }));
        }
        Ok(Some(WarmSimulator {
            fun,
            entries,
            n,
            block: h.block,
            inputs,
            per,
        }))
    }

    /// Replace the states of `w` by the simulation of its inputs from the initial condition
    /// in `p` (the horizon's parameters). When Newton does not converge, `w` is left as it was.
    pub fn simulate(&self, w: &mut [f64], p: &[f64]) -> Result<WarmSimulation> {
        use faer::linalg::solvers::Solve;
        let started = std::time::Instant::now();
        faer::set_global_parallelism(faer::Par::Seq);
        let (n, per) = (self.n, self.per);
        let start = w.to_vec();
        let max_abs = |g: &[f64]| g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut iterations = 0;
        let mut converged = false;
        let mut residual;
        loop {
            let out = self.fun.eval(&[&*w, p])?;
            let (g, jac) = (&out[0], &out[1]);
            residual = max_abs(g);
            if !residual.is_finite() {
                break;
            }
            if residual <= NEWTON_TOL {
                converged = true;
                break;
            }
            if iterations == MAX_NEWTON {
                break;
            }
            iterations += 1;
            let mut diag = vec![faer::Mat::<f64>::zeros(per, per); n];
            let mut off: Vec<Vec<(Entry, f64)>> = vec![Vec::new(); n];
            for (e, &v) in self.entries.iter().zip(jac) {
                if let Some(e) = e {
                    if e.block == e.interval {
                        diag[e.interval][(e.row, e.col)] = v;
                    } else {
                        off[e.interval].push((*e, v));
                    }
                }
            }
            let mut dx: Vec<faer::Mat<f64>> = Vec::with_capacity(n);
            let mut singular = false;
            for k in 0..n {
                let mut rhs = faer::Mat::<f64>::from_fn(per, 1, |i, _| -g[k * per + i]);
                for (e, v) in &off[k] {
                    rhs[(e.row, 0)] -= v * dx[e.block][(e.col, 0)];
                }
                let step = diag[k].partial_piv_lu().solve(&rhs);
                if !(0..per).all(|i| step[(i, 0)].is_finite()) {
                    singular = true;
                    break;
                }
                dx.push(step);
            }
            if singular {
                residual = f64::INFINITY;
                break;
            }
            for (k, d) in dx.iter().enumerate() {
                let at = k * self.block + self.inputs;
                for i in 0..per {
                    w[at + i] += d[(i, 0)];
                }
            }
        }
        if !converged {
            w.copy_from_slice(&start);
            let g = self
                .fun
                .eval(&[&*w, p])?
                .into_iter()
                .next()
                .ok_or_else(|| anyhow!("warm_simulation has no outputs"))?;
            residual = max_abs(&g);
        }
        Ok(WarmSimulation {
            newton_iterations: iterations,
            converged,
            residual,
            seconds: started.elapsed().as_secs_f64(),
        })
    }
}
