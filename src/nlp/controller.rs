//! Tracking and economic MPC on a [`Horizon`]: built once, stepped with the current initial
//! condition, warm-started with the shifted previous primal and dual solution.
//!
//! - Tracking: sum_{j<N} |y_j - y_s|^2_Q + |u_j - u_s|^2_R + |y_N - y_s|^2_Pf over the tracked
//!   outputs (deviations divided by `y_norm` and inputs by `u_norm`, 1 for the alkylation study).
//! - Economic: sum_{j<N} l_e(y_j, u_j), the original plant's stage cost, and, with
//!   `limit_penalty`, the plant's output limits q_i(y_j) <= b_i (BSM1: the IWA effluent limits)
//!   at every stage j = 0..=N softened with an exact l1 penalty (slack t >= 0 per limit and
//!   stage, q_i(y_j) - t_ij <= b_i, weight `limit_penalty` per unit of violation and stage), so
//!   a model that cannot meet a limit keeps a feasible NLP; the slacks are zero whenever the
//!   limits can be met and the weight exceeds the limits' multipliers.
//! - Both: input bounds, and y >= 0 softened with an exact l1 penalty (slack s >= 0 per output
//!   and step, weight `penalty`), so a surrogate that predicts a negative concentration does not
//!   make the problem infeasible; the slacks stay zero whenever y >= 0 is satisfiable.
use anyhow::{anyhow, bail, Result};
use casadi_ffi::{
    ipopt_quiet_options, Expr, Function, Nlp, NlpInput, NlpSolution, NlpSolver, Options,
    SolveStatus, Sx,
};
use models::DynPlant;
use serde::{Deserialize, Serialize};

use super::backend::{Backend, Method, Solver};
use super::compiled::{self, CompileSettings};
use super::horizon::{
    Horizon, HorizonExpr, LtiForm, NnForm, Symbolic, TrackedForm, Transcription, WarmSimulation,
    WarmSimulator, WarmStates, WeightForm,
};
use super::rti::{ColdStart, Rti, RtiSettings};
use super::stagewise::{self, Layout, StagedNlp};

mod build;
mod methods;

use build::solvers;
use methods::rti_settings;
pub use methods::{check_rti_options, method_options, QP_HPIPM_REFUSED, QP_SOLVERS};

/// Which controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Objective {
    Tracking {
        /// Indices of the tracked outputs.
        outputs: Vec<usize>,
        q: Vec<f64>,
        r: Vec<f64>,
        pf: Vec<f64>,
        y_s: Vec<f64>,
        u_s: Vec<f64>,
        y_norm: Vec<f64>,
        u_norm: Vec<f64>,
    },
    Economic,
}

impl Objective {
    pub const NAMES: [&'static str; 2] = ["mpc", "empc"];

    /// Stage cost on f64 (for the accumulated closed-loop objective on the plant trajectory).
    pub fn stage_cost(&self, plant: &dyn DynPlant, y: &[f64], u: &[f64]) -> Result<f64> {
        match self {
            Objective::Tracking {
                outputs,
                q,
                r,
                y_s,
                u_s,
                y_norm,
                u_norm,
                ..
            } => {
                let mut c = 0.0;
                for (k, &i) in outputs.iter().enumerate() {
                    c += q[k] * ((y[i] - y_s[k]) / y_norm[k]).powi(2);
                }
                for j in 0..u.len() {
                    c += r[j] * ((u[j] - u_s[j]) / u_norm[j]).powi(2);
                }
                Ok(c)
            }
            Objective::Economic => Ok(plant.stage_cost_f64(y, u)?),
        }
    }
}

/// Iteration limit of warm-started solves: a warm solve that has not converged by then is
/// retried cold (see [`Controller::step`]) instead of running to the cold limit of 500.
pub const WARM_MAX_ITER: i64 = 100;

/// Options of a controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerOptions {
    pub horizon: usize,
    pub degree: usize,
    /// Weight of the l1 penalty on y >= 0 violations.
    pub penalty: f64,
    /// Economic objective only: weight of the exact l1 penalty on violations of the plant's
    /// output limits ([`models::plant::Plant::output_limits`]) per unit of violation and stage;
    /// `None`: the limits are not in the NLP. Plants without limits (alkylation) are unaffected.
    #[serde(default)]
    pub limit_penalty: Option<f64>,
    pub ipopt: Options,
    /// Extra options for warm-started solves (from the second step on).
    pub ipopt_warm: Options,
    /// Warm-start every step after the first with the shifted previous primal and dual
    /// solution (`false`: every step starts cold from the initial guess).
    pub warm_start: bool,
    /// With `warm_start`: also pass the shifted multipliers and IPOPT's warm-start options
    /// (`false`: shifted primal only, IPOPT's default initialisation of the duals).
    pub warm_duals: bool,
    /// Which IPOPT solves the NLPs (CasADi's nlpsol by default).
    #[serde(default)]
    pub backend: Backend,
    /// Evaluate the NLP functions from compiled C code (cached on disk; casadi backend only).
    #[serde(default)]
    pub compile: Option<CompileSettings>,
    /// How the subspace LTI model is transcribed (by default condensed when it has more states
    /// than inputs).
    #[serde(default)]
    pub lti_form: LtiForm,
    /// How single-piece TPWL/POD-TPWL models are transcribed (by default condensed for IPOPT
    /// when they have more states than inputs; the collocation form for the other methods).
    #[serde(default)]
    pub single_piece: LtiForm,
    /// How a warm step starts its states: the shifted inputs simulated from the new initial
    /// condition, or the shifted solution (by default simulated under IPOPT on horizons that
    /// read a disturbance forecast; [`WarmStates`]). Results files from before the option read
    /// as shifted.
    #[serde(default = "WarmStates::legacy")]
    pub warm_states: WarmStates,
    /// How the weights of blended-affine models enter the NLP (by default lifted).
    #[serde(default)]
    pub weights: WeightForm,
    /// How the NN predictor enters the NLP (by default lifted when its last hidden layer is
    /// narrower than the horizon's inputs).
    #[serde(default)]
    pub nn: NnForm,
    /// The CasADi graph of TPWL/POD-TPWL and NN horizons (by default chosen per model).
    #[serde(default)]
    pub graph: Transcription,
    /// How the tracking objective reads its tracked outputs (by default lifted on the dense
    /// blended-affine horizons, IPOPT only).
    #[serde(default)]
    pub tracked: TrackedForm,
    /// Offset-free prediction ([`OutputDisturbance`]); `None`: the model's outputs as they are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<OutputDisturbance>,
    /// The per-step method ([`Method`]; IPOPT by default). The IPOPT options above apply to
    /// IPOPT only; the other methods take [`ControllerOptions::solver_options`].
    #[serde(default)]
    pub solver: Method,
    /// Options of a non-IPOPT method, merged over its defaults ([`method_options`]): CasADi
    /// options of the fatrop nlpsol or of the QP solver (`qpsol` names the QP solver plugin of
    /// `qp` and `rti`: qpoases or hpipm).
    #[serde(default)]
    pub solver_options: Options,
}

/// An integrating output disturbance d (one value per output, constant over the horizon) added
/// to the predicted outputs: y_j = g(x_j, u_j) + d for j >= `first_output` (0 for state-space
/// models; 1 for the NN, whose y_0 is the measurement itself). The controller's parameters are
/// then p = [model initial condition; d] and, for tracking, also the input target u_s
/// (recomputed at each step from d by the target problem,
/// [`crate::nlp::steady_state::TargetProblem`]): p = [initial condition; d; u_s].
///
/// With `per_step` = Some(m) (the NN's per-step disturbance,
/// [`crate::surrogate::disturbance::PerStepDisturbanceFilter`]) d is m blocks d_1..d_m of one
/// value per output and y_j = NN_j + d_j for j = 1..N (N <= m; blocks past the horizon are
/// parameters the NLP does not use); the target problem takes d_1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutputDisturbance {
    pub first_output: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_step: Option<usize>,
}

impl OutputDisturbance {
    /// One d constant over the horizon from `first_output` on.
    pub fn constant(first_output: usize) -> Self {
        OutputDisturbance {
            first_output,
            per_step: None,
        }
    }

    /// The number of disturbance parameters for `ny` outputs.
    pub fn len(&self, ny: usize) -> usize {
        ny * self.per_step.unwrap_or(1).max(1)
    }

    /// The block of d added to the predicted output y_j (None before `first_output`).
    pub fn block(&self, j: usize) -> Option<usize> {
        let i = j.checked_sub(self.first_output)?;
        Some(match self.per_step {
            Some(m) => i.min(m.max(1) - 1),
            None => 0,
        })
    }
}

impl ControllerOptions {
    pub fn new(horizon: usize) -> Self {
        ControllerOptions {
            horizon,
            degree: 3,
            penalty: 1e4,
            limit_penalty: None,
            ipopt: ipopt_quiet_options()
                .set("ipopt.tol", 1e-8)
                .set("ipopt.max_iter", 500)
                .set("ipopt.linear_solver", "mumps")
                // MUMPS' AMD ordering instead of its automatic choice, which is made from the
                // matrix values at every IPOPT call: on an exported warm alkylation TPWL-5 MPC
                // step (lifted weights) a numeric factorisation took about 55 ms with the
                // automatic choice and 15-20 ms with AMD, same 16 iterations;
                // `bench` (quick lengths, both runs side by side): sum of the 28 row medians
                // 8.82 -> 5.50 s, alkylation TPWL-5 MPC 1.22 -> 0.14 s, TPWL-3 EMPC 1.69 ->
                // 0.63 s, the other rows within +-15 %. An earlier measurement against it (the
                // cold alkylation POD-TPWL-3 MPC step needing 1025 iterations instead of 72)
                // was made while the POD coordinates were scaled by 1e-6 (see
                // [`super::state_scale`]).
                .set("ipopt.mumps_pivot_order", 0),
            // Adaptive barrier updates for warm starts: on exported warm-started steps of every
            // model family the same optimum in 1.1-4x less time (alkylation original MPC 18 ->
            // 7 iterations, BSM1 subspace EMPC 246 -> 56); cold solves keep the monotone
            // strategy, where adaptive was mixed (BSM1 original EMPC 50 -> 63 iterations).
            ipopt_warm: Options::new()
                .set("ipopt.mu_strategy", "adaptive")
                .set("ipopt.max_iter", WARM_MAX_ITER)
                .set("ipopt.warm_start_init_point", "yes")
                .set("ipopt.warm_start_bound_push", 1e-8)
                .set("ipopt.warm_start_mult_bound_push", 1e-8)
                .set("ipopt.mu_init", 1e-5),
            warm_start: true,
            warm_duals: true,
            backend: Backend::Casadi,
            lti_form: LtiForm::Auto,
            single_piece: LtiForm::Auto,
            warm_states: WarmStates::Auto,
            weights: WeightForm::Auto,
            nn: NnForm::Auto,
            graph: Transcription::Auto,
            tracked: TrackedForm::Auto,
            compile: None,
            disturbance: None,
            solver: Method::Ipopt,
            solver_options: Options::new(),
        }
    }
}

/// One solve's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepOutcome {
    pub u: Vec<f64>,
    pub objective: f64,
    pub status: SolveStatus,
    pub iterations: i64,
    pub solve_seconds: f64,
    pub function_seconds: f64,
    /// True when IPOPT failed and the fallback input was applied.
    pub fallback: bool,
    /// The warm solve's status when it failed and the step was re-solved cold (`status`,
    /// `iterations` and the times then cover both attempts).
    #[serde(default)]
    pub retried_after: Option<SolveStatus>,
    /// A warm step whose states were simulated from the new initial condition
    /// ([`WarmStates::Simulated`]): what the simulation did; its time is part of
    /// `solve_seconds`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_simulation: Option<WarmSimulation>,
    /// RTI only: the step's preparation (linearisation at the shifted point, convexification)
    /// and feedback (residuals at the measurement, QP) wall times; `solve_seconds` is their sum.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preparation_seconds: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback_seconds: Option<f64>,
    /// RTI only: the preparation split into the evaluation of the derivatives (gradient,
    /// Jacobian, Hessian), their convexification and the condensing (seconds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preparation_split: Option<[f64; 3]>,
    /// RTI only: the part of the feedback spent in the QP solver's own call (seconds; the rest
    /// of the feedback is the residuals at the measurement, the QP data and, on HPIPM's OCP
    /// route, the recovery of the eliminated variables and multipliers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qp_seconds: Option<f64>,
}

impl StepOutcome {
    /// The outcome of solve `sol` applying input `u`.
    fn of(
        sol: &NlpSolution,
        u: Vec<f64>,
        fallback: bool,
        retried_after: Option<SolveStatus>,
    ) -> Self {
        StepOutcome {
            u,
            objective: sol.f,
            status: sol.status.clone(),
            iterations: sol.iterations,
            solve_seconds: sol.t_wall_total,
            function_seconds: sol.t_wall_functions(),
            fallback,
            retried_after,
            warm_simulation: None,
            preparation_seconds: sol.t_wall.get("rti_preparation").copied(),
            feedback_seconds: sol.t_wall.get("rti_feedback").copied(),
            preparation_split: match (
                sol.t_wall.get("rti_derivative_evaluation"),
                sol.t_wall.get("rti_convexification"),
                sol.t_wall.get("rti_condensing"),
            ) {
                (Some(a), Some(b), Some(c)) => Some([*a, *b, *c]),
                _ => None,
            },
            qp_seconds: sol.t_wall.get("rti_qp_solve").copied(),
        }
    }
}

/// A built controller.
pub struct Controller {
    pub horizon: Horizon,
    /// `[w, p] -> [g, y]` of the horizon, to start the output slacks consistently.
    outputs: Function,
    /// `nlp(x, p) -> (f, g)` and its expression kind, for exporting instances.
    nlp_fun: Function,
    nlp_kind: &'static str,
    /// The last solve: its input, options and solution (for exports).
    last: Option<(NlpInput, Options, NlpSolution)>,
    cold: Solver,
    warm: Solver,
    nw: usize,
    ny: usize,
    lbx: Vec<f64>,
    ubx: Vec<f64>,
    lbg: Vec<f64>,
    ubg: Vec<f64>,
    prev: Option<NlpSolution>,
    /// Length of the parameter vector p (the horizon's, plus d and u_s with a disturbance).
    np: usize,
    /// With a disturbance: its first output index (d is added to y_j, j >= it).
    disturbance: Option<OutputDisturbance>,
    /// With output limits: `y_j -> q(y_j)` of one stage (to start the limit slacks
    /// consistently) and the limits b.
    limits: Option<(Function, Vec<f64>)>,
    /// With lifted tracked outputs ([`TrackedForm::Lifted`]): their indices in y (their
    /// variables start at the outputs' values).
    tracked: Option<Vec<usize>>,
    warm_start: bool,
    warm_duals: bool,
    /// With [`WarmStates::Simulated`] (and state blocks): the warm start's simulation.
    warm_simulator: Option<WarmSimulator>,
    backend: Backend,
    /// The per-step method; IPOPT retries a failed warm solve (and RTI with `sqp_fallback=ipopt`
    /// an unconverged one).
    method: Method,
    /// Options of the retry after a failed warm solve (built on first use).
    retry_options: Options,
    /// The compiled NLP functions the solvers use, if any.
    library: Option<std::path::PathBuf>,
    retry: Option<Solver>,
    /// `--solver rti` with `sqp_fallback=ipopt`: an unconverged warm RTI step is retried by
    /// IPOPT with the warm-start options (`retry_options`).
    rti_ipopt_fallback: bool,
    pub build_seconds: f64,
}

impl Controller {
    /// Build the NLP. `cost_plant` provides l_e for the economic objective.
    pub fn new(
        horizon: Horizon,
        objective: &Objective,
        cost_plant: &dyn DynPlant,
        opts: &ControllerOptions,
    ) -> Result<Self> {
        let started = std::time::Instant::now();
        let n = horizon.n;
        let ny = horizon.ny;
        let nw = horizon.nw;
        if opts.solver != Method::Ipopt {
            if opts.backend != Backend::Casadi {
                bail!(
                    "--backend {} applies to --solver ipopt only",
                    opts.backend.name()
                );
            }
            if opts.compile.is_some() && opts.solver != Method::Rti {
                bail!("compiled NLP functions (--jit) apply to --solver ipopt and rti only");
            }
        }
        if opts.solver == Method::Qp && !horizon.affine {
            bail!(
                "--solver qp applies to the subspace (LTI) model only (this horizon is not affine \
                 in its variables); use ipopt, fatrop or rti"
            );
        }
        let constant = constant_derivative_options(&horizon, objective, cost_plant)?;
        let opts = &ControllerOptions {
            ipopt: linear_solver_defaults(&horizon, opts.ipopt.clone()).merged(&constant),
            ..opts.clone()
        };
        if opts.compile.is_some() && opts.backend != Backend::Casadi {
            bail!("compiled NLP functions (--jit) apply to the casadi backend only");
        }
        let limits = match (objective, opts.limit_penalty) {
            (Objective::Economic, Some(w)) => {
                if !(w.is_finite() && w > 0.0) {
                    bail!("the output-limit penalty must be positive and finite, got {w}");
                }
                let ys = Sx::sym("y", ny, 1)?;
                let pairs = cost_plant.output_limits_sx(&ys)?;
                if pairs.is_empty() {
                    None
                } else {
                    let q: Vec<Sx> = pairs.iter().map(|(q, _)| q.clone()).collect();
                    let b: Vec<f64> = pairs.iter().map(|(_, b)| *b).collect();
                    let f =
                        Function::new("output_limits", &[("y", &ys)], &[("q", &Sx::vertcat(&q)?)])?;
                    Some((f, b, w))
                }
            }
            _ => None,
        };
        let layout = match opts.solver {
            Method::Fatrop => Some(Layout::of(&horizon).map_err(|e| {
                anyhow!("--solver fatrop needs a stage structure, but {e}; use ipopt or rti")
            })?),
            // RTI uses the stage-wise layout where there is one (Hessian blocks = stages),
            // the flat NLP otherwise (the NN).
            Method::Rti => Layout::of(&horizon).ok(),
            _ => None,
        };
        // The tracked outputs lifted (IPOPT's tracking NLP; [`TrackedForm`]).
        let tracked = match (objective, opts.tracked) {
            (Objective::Tracking { outputs, .. }, form) => {
                let lift = match form {
                    TrackedForm::Lifted => true,
                    TrackedForm::Inline => false,
                    TrackedForm::Auto => {
                        opts.solver == Method::Ipopt
                            && matches!(horizon.expr, HorizonExpr::Mx(_))
                            && horizon.states_per_block > 0
                    }
                };
                lift.then(|| outputs.clone())
            }
            (Objective::Economic, _) => None,
        };
        let lift = tracked.is_some();
        let (mut cold, mut warm, nlp_fun) = match &horizon.expr {
            HorizonExpr::Sx(sym) => solvers(
                sym,
                layout.as_ref(),
                objective,
                cost_plant,
                opts,
                limits.as_ref(),
                lift,
            )?,
            HorizonExpr::Mx(sym) => solvers(
                sym,
                layout.as_ref(),
                objective,
                cost_plant,
                opts,
                limits.as_ref(),
                lift,
            )?,
        };
        let library = match (&opts.compile, &cold) {
            (Some(settings), Solver::Casadi(interpreted)) if opts.solver == Method::Ipopt => {
                let lib = compiled::library(interpreted, settings)?;
                cold = Solver::Casadi(compiled::solver("mpc_cold", &lib, cold.options())?);
                warm = Solver::Casadi(compiled::solver("mpc_warm", &lib, warm.options())?);
                Some(lib)
            }
            _ => None,
        };
        let nlp_kind = match &horizon.expr {
            HorizonExpr::Sx(_) => "SX",
            HorizonExpr::Mx(_) => "MX",
        };
        let ng_dyn = horizon.ng;
        let mut lbx = horizon.lbw.clone();
        let mut ubx = horizon.ubw.clone();
        lbx.extend(vec![0.0; ny * (n + 1)]);
        ubx.extend(vec![f64::INFINITY; ny * (n + 1)]);
        let mut lbg = vec![0.0; ng_dyn];
        let mut ubg = vec![0.0; ng_dyn];
        lbg.extend(vec![0.0; ny * (n + 1)]);
        ubg.extend(vec![f64::INFINITY; ny * (n + 1)]);
        if let Some((_, b, _)) = &limits {
            lbx.extend(vec![0.0; b.len() * (n + 1)]);
            ubx.extend(vec![f64::INFINITY; b.len() * (n + 1)]);
            lbg.extend(vec![f64::NEG_INFINITY; b.len() * (n + 1)]);
            for _ in 0..=n {
                ubg.extend_from_slice(b);
            }
        }
        if let Some(tr) = &tracked {
            let nz = tr.len() * (n + 1);
            lbx.extend(vec![f64::NEG_INFINITY; nz]);
            ubx.extend(vec![f64::INFINITY; nz]);
            lbg.extend(vec![0.0; nz]);
            ubg.extend(vec![0.0; nz]);
        }
        if let Solver::Rti(r) = &warm {
            // The condensed QP's rows include the bounded dependent variables.
            r.set_bounds(&lbx, &ubx)?;
        }
        // `sqp_fallback=ipopt`, as parsed into the RTI's settings.
        let rti_ipopt_fallback = matches!(&warm, Solver::Rti(r) if r.ipopt_fallback());
        let warm_simulator = match (opts.warm_states, opts.solver) {
            (WarmStates::Shifted, _) => None,
            // Measured (P70): 0.53-0.95 of the solve time on the BSM1 dry-weather rows, mixed
            // on the alkylation rows (0.46-1.76; Newton unconverged on 7-12 of 19 warm steps of
            // its blended models).
            (WarmStates::Auto, m) if m != Method::Ipopt || horizon.disturbance.is_none() => None,
            (WarmStates::Simulated, m) if m != Method::Ipopt => bail!(
                "--warm-states simulated applies to --solver ipopt (--solver {} starts from the \
                 shifted point); use --warm-states shifted or auto",
                m.name()
            ),
            _ => WarmSimulator::of(&horizon)?,
        };
        let outputs = horizon.expr.function()?;
        let np = horizon.np
            + match (opts.disturbance, objective) {
                (None, _) => 0,
                (Some(od), Objective::Tracking { u_s, .. }) => od.len(ny) + u_s.len(),
                (Some(od), Objective::Economic) => od.len(ny),
            };
        Ok(Controller {
            np,
            disturbance: opts.disturbance,
            outputs,
            nlp_fun,
            nlp_kind,
            last: None,
            horizon,
            cold,
            warm,
            nw,
            ny,
            lbx,
            ubx,
            lbg,
            ubg,
            prev: None,
            limits: limits.map(|(f, b, _)| (f, b)),
            tracked,
            warm_start: opts.warm_start,
            warm_duals: opts.warm_duals,
            warm_simulator,
            backend: opts.backend,
            method: opts.solver,
            retry_options: retry_options(opts, rti_ipopt_fallback),
            rti_ipopt_fallback,
            retry: None,
            library,
            build_seconds: started.elapsed().as_secs_f64(),
        })
    }

    /// Solve for initial-condition parameters `p`; `guess` is used when there is no previous
    /// solution. A failed warm solve is retried once from the same warm start with the monotone
    /// barrier strategy; if that fails too (or a cold solve fails), the fallback is the previous plan's second
    /// input (shifted plan), or `u_hold` when there is none.
    pub fn step(&mut self, p: &[f64], guess: &[f64], u_hold: &[f64]) -> Result<StepOutcome> {
        if p.len() != self.np {
            bail!(
                "controller parameters: {} values given, {} expected",
                p.len(),
                self.np
            );
        }
        let ns = self.ny * (self.horizon.n + 1);
        let prev = if self.warm_start {
            self.prev.as_ref()
        } else {
            None
        };
        // Warm: the shifted primal (and, with `warm_duals`, the shifted multipliers and IPOPT's
        // warm-start options); cold: the initial guess.
        let (w, lams) = match prev {
            Some(prev) => {
                let w = self.horizon.shift(&prev.x[..self.nw]);
                let (w_head, g_head) = self.horizon.blocked_lengths();
                let lams = self.warm_duals.then(|| {
                    let mut lam_g = self.shift_multipliers(&prev.lam_g, g_head);
                    // The lifted tracked outputs' rows (the last block of g, step by step):
                    // shifted by one step like the horizon's own, the last step repeated.
                    if let Some(tr) = &self.tracked {
                        let (nt, n) = (tr.len(), self.horizon.n);
                        let start = lam_g.len() - nt * (n + 1);
                        let tail = shift_multipliers(&lam_g[start..], nt * (n + 1), n + 1);
                        lam_g[start..].copy_from_slice(&tail);
                    }
                    (self.shift_multipliers(&prev.lam_x, w_head), lam_g)
                });
                (w, lams)
            }
            None => (guess.to_vec(), None),
        };
        let mut w = w;
        self.horizon.complete(&mut w, &p[..self.horizon.np])?;
        // A warm step's states simulated from the new initial condition (the inputs shifted).
        let warm_simulation = match (&self.warm_simulator, prev.is_some()) {
            (Some(sim), true) => Some(sim.simulate(&mut w, &p[..self.horizon.np])?),
            _ => None,
        };
        let solver = if lams.is_some() {
            &self.warm
        } else {
            &self.cold
        };
        // Slacks start where y + s >= 0 holds: s = max(0, -y) at the starting point.
        let np_model = self.horizon.np;
        let mut y0 = self.outputs.eval(&[&w, &p[..np_model]])?.remove(1);
        if let Some(od) = self.disturbance {
            let d = &p[np_model..np_model + od.len(self.ny)];
            for (i, v) in y0.iter_mut().enumerate() {
                if let Some(b) = od.block(i / self.ny) {
                    *v += d[b * self.ny + i % self.ny];
                }
            }
        }
        let mut x0 = w;
        x0.extend(y0.iter().map(|v| (-v).max(0.0)));
        debug_assert_eq!(y0.len(), ns);
        // Limit slacks start where q(y) - t <= b holds: t = max(0, q(y) - b).
        if let Some((f, b)) = &self.limits {
            for yj in y0.chunks(self.ny) {
                let q = f.eval(&[yj])?.remove(0);
                x0.extend(q.iter().zip(b).map(|(q, b)| (q - b).max(0.0)));
            }
        }
        // Lifted tracked outputs start at the outputs' values.
        if let Some(tr) = &self.tracked {
            for yj in y0.chunks(self.ny) {
                x0.extend(tr.iter().map(|&i| yj[i]));
            }
        }
        let (lam_x0, lam_g0) = match &lams {
            Some((lx, lg)) => (Some(lx.clone()), Some(lg.clone())),
            None => (None, None),
        };
        let input = NlpInput {
            x0,
            p: p.to_vec(),
            lbx: self.lbx.clone(),
            ubx: self.ubx.clone(),
            lbg: self.lbg.clone(),
            ubg: self.ubg.clone(),
            lam_x0,
            lam_g0,
        };
        let finite = |sol: &NlpSolution| sol.x.iter().all(|v| v.is_finite());
        let mut sol = solver.solve(&input)?;
        let mut options = solver.options().clone();
        let mut retried = None;
        if (self.method == Method::Ipopt || self.rti_ipopt_fallback)
            && lams.is_some()
            && !(sol.status.is_success() && finite(&sol))
        {
            // With `--solver rti` and `sqp_fallback=ipopt`: an unconverged warm RTI step is
            // solved by IPOPT from the same shifted primal-dual start with the warm options.
            // Documented retry: a failed warm solve (adaptive barrier) is repeated once from
            // the same shifted primal and dual point with the monotone barrier strategy and
            // the cold iteration limit; its iterations and time are added to the step's.
            if self.retry.is_none() {
                self.retry = Some(match &self.library {
                    Some(lib) => {
                        Solver::Casadi(compiled::solver("mpc_retry", lib, &self.retry_options)?)
                    }
                    None => Solver::from_function(
                        self.backend,
                        &self.nlp_fun,
                        self.nlp_kind,
                        "mpc_retry",
                        &self.retry_options,
                    )?,
                });
            }
            let retry = self.retry.as_ref().expect("built above");
            let first = sol;
            sol = retry.solve(&input)?;
            sol.iterations += first.iterations;
            sol.t_wall_total += first.t_wall_total;
            for (k, v) in &first.t_wall {
                *sol.t_wall.entry(k.clone()).or_insert(0.0) += v;
            }
            options = retry.options().clone();
            retried = Some(first.status);
        }
        self.last = Some((input, options, sol.clone()));
        let ok = sol.status.is_success() && finite(&sol);
        let mut outcome = if ok {
            StepOutcome::of(&sol, self.horizon.first_input(&sol.x), false, retried)
        } else {
            let u = match &self.prev {
                Some(prev) => self
                    .horizon
                    .first_input(&self.horizon.shift(&prev.x[..self.nw])),
                None => u_hold.to_vec(),
            };
            StepOutcome::of(&sol, u, true, retried)
        };
        if let Some(ws) = warm_simulation {
            outcome.solve_seconds += ws.seconds;
            outcome.warm_simulation = Some(ws);
        }
        if ok {
            self.prev = Some(sol);
        } else if let Some(prev) = &mut self.prev {
            // Keep the shifted plan as the next warm start.
            let shifted = self.horizon.shift(&prev.x[..self.nw]);
            prev.x[..self.nw].copy_from_slice(&shifted);
        }
        Ok(outcome)
    }

    /// [`shift_multipliers`] with this controller's horizon length.
    fn shift_multipliers(&self, lam: &[f64], head: usize) -> Vec<f64> {
        shift_multipliers(lam, head, self.horizon.n)
    }

    /// The warm steps' solver's options as built (for RTI with its Hessian kind, condensing
    /// and the size of its largest Hessian block).
    pub fn solver_options(&self) -> &Options {
        self.warm.options()
    }

    /// The last step's NLP solved again by the warm solver from that step's own primal and
    /// dual solution: the cost of a solve that has nothing left to do (IPOPT's set-up, the
    /// symbolic and first numeric factorisations, the iterations its warm start needs to
    /// re-establish the barrier problem). No warm-started step can be cheaper, so this bounds
    /// from below what any better initialisation could give on this NLP with these options.
    pub fn floor(&self) -> Result<StepOutcome> {
        let Some((input, _, sol)) = &self.last else {
            bail!("no solve to re-solve: the controller has not solved yet");
        };
        if !sol.status.is_success() {
            bail!(
                "the last solve failed ({}); it has no solution to start from",
                sol.status
            );
        }
        let at_solution = NlpInput {
            x0: sol.x.clone(),
            lam_x0: Some(sol.lam_x.clone()),
            lam_g0: Some(sol.lam_g.clone()),
            ..input.clone()
        };
        let again = self.warm.solve(&at_solution)?;
        Ok(StepOutcome::of(
            &again,
            self.horizon.first_input(&again.x),
            false,
            None,
        ))
    }

    /// Forget the previous solution (the next step starts cold).
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// Export the last solve as an NLP instance `<dir>/<name>.{json,casadi}` and our result as
    /// `<dir>/<name>.result.json` (the cross-check schemas of [`crate::crosscheck`]).
    pub fn export_last(&self, dir: &std::path::Path, name: &str) -> Result<std::path::PathBuf> {
        let Some((input, options, sol)) = &self.last else {
            bail!("nothing to export: the controller has not solved yet");
        };
        // The instance is for IPOPT (`nlp-solve`): with another method, IPOPT's options of the
        // retry (the warm options, monotone barrier); the result names the method.
        let options = if self.method == Method::Ipopt {
            options
        } else {
            &self.retry_options
        };
        let path = crate::crosscheck::export_instance(
            dir,
            name,
            &self.nlp_fun,
            self.nlp_kind,
            input,
            options,
        )?;
        let backend = match (self.cold.backend(), self.method) {
            (Backend::Casadi, Method::Ipopt) => "mpc-compare".to_string(),
            (Backend::IpoptDebian, _) => "ipopt-debian".to_string(),
            (Backend::Casadi, m) => format!("mpc-compare-{}", m.name()),
        };
        let res = crate::crosscheck::result_from_solution(&backend, name, input, sol);
        crate::io::write_json(&dir.join(format!("{name}.result.json")), &res)?;
        Ok(path)
    }

    /// Save the cold-start solver (CasADi serialization), for cross-checks.
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        match &self.cold {
            Solver::Casadi(s) => Ok(s.save(path)?),
            Solver::Debian(_) | Solver::Staged(..) | Solver::Rti(_) => {
                bail!(
                    "only flat CasADi nlpsol solvers can be saved; export the NLP instance instead"
                )
            }
        }
    }
}

/// Shift the block-structured head (length `head`, `n` blocks) of a multiplier vector by one
/// block (drop block 0, repeat the last); the rest (slack bounds, output constraints) is kept
/// as is. A head that is empty or not a multiple of `n` is returned unchanged.
#[doc(hidden)]
pub fn shift_multipliers(lam: &[f64], head: usize, n: usize) -> Vec<f64> {
    if head == 0 || !head.is_multiple_of(n) {
        return lam.to_vec();
    }
    let b = head / n;
    let mut out = lam[b..head].to_vec();
    out.extend_from_slice(&lam[head - b..head]);
    out.extend_from_slice(&lam[head..]);
    out
}

/// IPOPT's `jac_c_constant`, `jac_d_constant` and `hessian_constant` where they hold by
/// construction: the constraints (dynamics and y + s >= 0) are linear when the horizon is
/// affine in w (the LTI model); the Hessian of the Lagrangian is then constant when the
/// objective is quadratic: always for tracking, for the economic objective when the plant's
/// stage cost has a constant Hessian in (y, u) (checked on its SX expression). IPOPT then
/// evaluates the Jacobian and the Hessian once per solve instead of once per iteration.
/// Measured on exported BSM1 subspace steps (dense order-48 model): function evaluations
/// 0.90 -> 0.05 s of a 1.76 s warm MPC solve, same iterates.
pub fn constant_derivative_options(
    horizon: &Horizon,
    objective: &Objective,
    cost_plant: &dyn DynPlant,
) -> Result<Options> {
    let mut o = Options::new();
    if !horizon.affine {
        return Ok(o);
    }
    o.insert("ipopt.jac_c_constant", "yes");
    o.insert("ipopt.jac_d_constant", "yes");
    let quadratic = match objective {
        Objective::Tracking { .. } => true,
        Objective::Economic => {
            let nu = horizon.u_scale.len();
            let (y, u) = (Sx::sym("y", horizon.ny, 1)?, Sx::sym("u", nu, 1)?);
            let yu = Sx::vertcat(&[y.clone(), u.clone()])?;
            let l = cost_plant.stage_cost_sx(&y, &u)?;
            !l.hessian(&yu)?.depends_on(&yu)?
        }
    };
    if quadratic {
        o.insert("ipopt.hessian_constant", "yes");
    }
    Ok(o)
}

/// MUMPS without its permuting scaling (MC64 and the compressed ordering it selects) on the
/// horizons of dense blended pieces in MX that read a disturbance forecast (the BSM1
/// POD-TPWL-influent rows on a dynamic influent), unless the options set it: there the same
/// iterations in 0.71-0.78 of the time on all four dry-weather rows, where on the alkylation
/// POD-TPWL rows, the BSM1 original and NN rows it costs 5-40 % (docs/performance.md P70,
/// P11).
pub fn linear_solver_defaults(horizon: &Horizon, ipopt: Options) -> Options {
    const KEY: &str = "ipopt.mumps_permuting_scaling";
    let dense_blended = matches!(horizon.expr, HorizonExpr::Mx(_))
        && horizon.lift.is_some()
        && horizon.states_per_block > 0
        && horizon.disturbance.is_some();
    if dense_blended && ipopt.get(KEY).is_none() {
        ipopt.set(KEY, 0)
    } else {
        ipopt
    }
}

/// The retry's options: the warm options with the monotone barrier strategy and the cold
/// iteration limit (what warm solves used before the adaptive strategy was adopted).
fn retry_options(opts: &ControllerOptions, rti_ipopt_fallback: bool) -> Options {
    let mut o = opts.ipopt.clone().merged(&opts.ipopt_warm);
    if rti_ipopt_fallback {
        // The RTI's fallback is IPOPT's own warm solve (adaptive barrier, its limit).
        return o;
    }
    o.insert("ipopt.mu_strategy", "monotone");
    match opts.ipopt.get("ipopt.max_iter") {
        Some(v) => o.insert("ipopt.max_iter", v.clone()),
        None => {
            o.0.remove("ipopt.max_iter");
        }
    }
    o
}
