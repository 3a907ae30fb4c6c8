//! NLP solvers through CasADi's `nlpsol` (IPOPT by default, exact Hessian):
//!
//! ```text
//! min_x f(x, p)   s.t.   lbx <= x <= ubx,   lbg <= g(x, p) <= ubg
//! ```
//!
//! IPOPT's verdict is data ([`SolveStatus`] in the [`NlpSolution`]), never an `Err`: `Err` is
//! reserved for misuse (wrong lengths) and for CasADi exceptions.
use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{invalid, Result};
use crate::expr::{cstring, Expr};
use crate::function::Function;
use crate::options::Options;
use crate::sys;

/// The symbolic problem: decision variables `x`, objective `f` (1x1), constraints `g`, parameters `p`.
pub struct Nlp<'a, E: Expr> {
    pub x: &'a E,
    pub f: &'a E,
    pub g: Option<&'a E>,
    pub p: Option<&'a E>,
}

/// IPOPT's return status (`stats["return_status"]`), with unknown strings kept verbatim.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub enum SolveStatus {
    SolveSucceeded,
    SolvedToAcceptableLevel,
    InfeasibleProblemDetected,
    SearchDirectionBecomesTooSmall,
    DivergingIterates,
    UserRequestedStop,
    FeasiblePointFound,
    MaximumIterationsExceeded,
    RestorationFailed,
    ErrorInStepComputation,
    MaximumCpuTimeExceeded,
    MaximumWallTimeExceeded,
    NotEnoughDegreesOfFreedom,
    InvalidProblemDefinition,
    InvalidOption,
    InvalidNumberDetected,
    Other(String),
}

/// (IPOPT spelling, variant) for every known status.
fn known_statuses() -> [(&'static str, SolveStatus); 16] {
    use SolveStatus::*;
    [
        ("Solve_Succeeded", SolveSucceeded),
        ("Solved_To_Acceptable_Level", SolvedToAcceptableLevel),
        ("Infeasible_Problem_Detected", InfeasibleProblemDetected),
        (
            "Search_Direction_Becomes_Too_Small",
            SearchDirectionBecomesTooSmall,
        ),
        ("Diverging_Iterates", DivergingIterates),
        ("User_Requested_Stop", UserRequestedStop),
        ("Feasible_Point_Found", FeasiblePointFound),
        ("Maximum_Iterations_Exceeded", MaximumIterationsExceeded),
        ("Restoration_Failed", RestorationFailed),
        ("Error_In_Step_Computation", ErrorInStepComputation),
        ("Maximum_CpuTime_Exceeded", MaximumCpuTimeExceeded),
        ("Maximum_WallTime_Exceeded", MaximumWallTimeExceeded),
        ("Not_Enough_Degrees_Of_Freedom", NotEnoughDegreesOfFreedom),
        ("Invalid_Problem_Definition", InvalidProblemDefinition),
        ("Invalid_Option", InvalidOption),
        ("Invalid_Number_Detected", InvalidNumberDetected),
    ]
}

impl SolveStatus {
    /// IPOPT's own spelling, e.g. "Solve_Succeeded".
    pub fn as_str(&self) -> String {
        if let SolveStatus::Other(s) = self {
            return s.clone();
        }
        known_statuses()
            .into_iter()
            .find(|(_, v)| v == self)
            .map(|(n, _)| n.to_string())
            .unwrap_or_else(|| "Unknown".to_string())
    }
    /// Optimal, or acceptable by IPOPT's acceptable-level criteria.
    pub fn is_success(&self) -> bool {
        matches!(
            self,
            SolveStatus::SolveSucceeded | SolveStatus::SolvedToAcceptableLevel
        )
    }
}

impl From<String> for SolveStatus {
    fn from(s: String) -> Self {
        known_statuses()
            .into_iter()
            .find(|(n, _)| *n == s)
            .map(|(_, v)| v)
            .unwrap_or(SolveStatus::Other(s))
    }
}

impl From<SolveStatus> for String {
    fn from(s: SolveStatus) -> String {
        s.as_str()
    }
}

impl std::fmt::Display for SolveStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.as_str())
    }
}

/// Numerical data of one solve. Empty bound vectors mean "unbounded"; empty `p` is allowed only
/// for problems without parameters; multipliers are optional (warm start).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NlpInput {
    pub x0: Vec<f64>,
    pub p: Vec<f64>,
    pub lbx: Vec<f64>,
    pub ubx: Vec<f64>,
    pub lbg: Vec<f64>,
    pub ubg: Vec<f64>,
    pub lam_x0: Option<Vec<f64>>,
    pub lam_g0: Option<Vec<f64>>,
}

/// The solution and IPOPT's statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpSolution {
    pub x: Vec<f64>,
    pub f: f64,
    pub g: Vec<f64>,
    pub lam_x: Vec<f64>,
    pub lam_g: Vec<f64>,
    pub lam_p: Vec<f64>,
    pub status: SolveStatus,
    /// IPOPT iterations (`iter_count`).
    pub iterations: i64,
    /// Wall-clock seconds of the whole solve as measured by CasADi (`t_wall_total`).
    pub t_wall_total: f64,
    /// Wall-clock seconds of the call as measured on the Rust side (includes data marshalling).
    pub t_wall_call: f64,
    /// CPU seconds of the whole solve (`t_proc_total`).
    pub t_proc_total: f64,
    /// Wall-clock seconds per function class (`t_wall_nlp_f`, `t_wall_nlp_hess_l`, ...).
    pub t_wall: BTreeMap<String, f64>,
    /// Call counts per function class (`n_call_nlp_f`, ...).
    pub n_call: BTreeMap<String, i64>,
}

impl NlpSolution {
    /// Wall time spent in function evaluations (all `t_wall_nlp_*` entries).
    pub fn t_wall_functions(&self) -> f64 {
        self.t_wall
            .iter()
            .filter(|(k, _)| k.starts_with("nlp_"))
            .map(|(_, v)| *v)
            .sum()
    }
}

/// `v`, or `n` copies of `default` when `v` is empty; any other length is an error naming `what`
/// (shared by both IPOPT routes: empty bounds mean unbounded, empty multipliers mean zero).
pub(crate) fn filled(v: &[f64], n: usize, default: f64, what: &str) -> Result<Vec<f64>> {
    if v.is_empty() {
        Ok(vec![default; n])
    } else if v.len() == n {
        Ok(v.to_vec())
    } else {
        invalid(format!(
            "NLP {what}: {} values given, {n} expected",
            v.len()
        ))
    }
}

/// A built solver (build once, solve many times with new data). A clone shares the CasADi
/// Function and so its memory (e.g. a QP solver's working set for the next hot start).
#[derive(Debug, Clone)]
pub struct NlpSolver {
    func: Function,
    nx: usize,
    ng: usize,
    np: usize,
    idx_in: [usize; 8],
    idx_out: [usize; 6],
    options: Options,
}

const IN_NAMES: [&str; 8] = ["x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0"];
const OUT_NAMES: [&str; 6] = ["x", "f", "g", "lam_x", "lam_g", "lam_p"];

impl NlpSolver {
    /// Build `nlpsol(name, solver, nlp, options)`. `error_on_fail` is forced to false so that
    /// IPOPT failures come back as a status.
    pub fn new<E: Expr>(
        name: &str,
        solver: &str,
        nlp: &Nlp<'_, E>,
        options: &Options,
    ) -> Result<Self> {
        Self::build(name, solver, nlp, options, false)
    }

    /// Build `qpsol(name, solver, qp, options)`: the same problem form, with `f` quadratic and
    /// `g` affine in `x` (CasADi checks and refuses otherwise), solved by a QP solver plugin
    /// (`qpoases`, `hpipm`, `osqp`, ...). CasADi itself does not check the form (it would
    /// solve the expansion at x = 0), so a Hessian of `f` or a Jacobian of `g` that depends on
    /// `x` is refused here. The solver Function has nlpsol's inputs and outputs, so
    /// [`NlpSolver::solve`] applies unchanged; the QP solver's `success` flag becomes
    /// [`SolveStatus::SolveSucceeded`], a failure keeps its own status text.
    pub fn qp<E: Expr>(
        name: &str,
        solver: &str,
        qp: &Nlp<'_, E>,
        options: &Options,
    ) -> Result<Self> {
        if qp.f.hessian(qp.x)?.depends_on(qp.x)? {
            return invalid("qpsol: the objective is not quadratic in x");
        }
        if let Some(g) = qp.g {
            if g.jacobian(qp.x)?.depends_on(qp.x)? {
                return invalid("qpsol: the constraints are not affine in x");
            }
        }
        Self::build(name, solver, qp, options, true)
    }

    fn build<E: Expr>(
        name: &str,
        solver: &str,
        nlp: &Nlp<'_, E>,
        options: &Options,
        conic: bool,
    ) -> Result<Self> {
        let options = options.clone().set("error_on_fail", false);
        if conic && solver == "hpipm" {
            crate::plugins::hpipm_for_conic();
        }
        if solver == "fatrop" && crate::plugins::hpipm_from_dir() {
            return invalid(
                "fatrop would run on the BLASFEO loaded for HPIPM from its directory in this \
                 process (glibc binds libblasfeo.so.0 to the one loaded); run it in its own process",
            );
        }
        let cname = cstring(name)?;
        let csolver = cstring(solver)?;
        let raw = options.to_raw()?;
        let mut out = std::ptr::null_mut();
        let g = nlp.g.map(|g| g.handle()).unwrap_or(std::ptr::null());
        let p = nlp.p.map(|p| p.handle()).unwrap_or(std::ptr::null());
        // Safety: x and f are live handles, g/p live or null, strings and dict outlive the call.
        let s = unsafe {
            let build = if conic { E::ffi_qpsol } else { E::ffi_nlpsol };
            build(
                cname.as_ptr(),
                csolver.as_ptr(),
                nlp.x.handle(),
                nlp.f.handle(),
                g,
                p,
                raw.as_ptr(),
                &mut out,
            )
        };
        let func = Function::from_status(s, out)?;
        Self::from_function(func, options)
    }

    /// Wrap an existing solver Function (e.g. one loaded from a file).
    pub fn from_function(func: Function, options: Options) -> Result<Self> {
        let mut idx_in = [0usize; 8];
        for (k, n) in IN_NAMES.iter().enumerate() {
            idx_in[k] = func.index_in(n)?;
        }
        let mut idx_out = [0usize; 6];
        for (k, n) in OUT_NAMES.iter().enumerate() {
            idx_out[k] = func.index_out(n)?;
        }
        let nx = func.nnz_in(idx_in[0]);
        let np = func.nnz_in(idx_in[1]);
        let ng = func.nnz_in(idx_in[4]);
        Ok(NlpSolver {
            func,
            nx,
            ng,
            np,
            idx_in,
            idx_out,
            options,
        })
    }

    /// The C code of this solver's NLP functions (the oracle `nlp` and its derivatives
    /// `nlp_f`, `nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`, ...), what CasADi's
    /// `generate_dependencies` writes; `name` must be a C identifier. Compiled into a shared
    /// library, it is loaded by [`NlpSolver::from_library`].
    pub fn generate_code(&self, name: &str) -> Result<String> {
        let cname = cstring(name)?;
        let mut out = std::ptr::null_mut();
        // Safety: live handle, NUL-terminated name, out-pointer.
        let s = unsafe { sys::cffi_nlpsol_codegen(self.func.raw(), cname.as_ptr(), &mut out) };
        crate::function::take_string(s, out)
    }

    /// `nlpsol(name, solver, library, options)`: the NLP functions loaded from a shared library
    /// compiled from [`NlpSolver::generate_code`]. `error_on_fail` is forced to false.
    pub fn from_library(
        name: &str,
        solver: &str,
        library: &Path,
        options: &Options,
    ) -> Result<Self> {
        let options = options.clone().set("error_on_fail", false);
        let cname = cstring(name)?;
        let csolver = cstring(solver)?;
        let clib = cstring(&library.to_string_lossy())?;
        let raw = options.to_raw()?;
        let mut out = std::ptr::null_mut();
        // Safety: NUL-terminated strings and a dict that outlive the call, out-pointer.
        let s = unsafe {
            sys::cffi_nlpsol_library(
                cname.as_ptr(),
                csolver.as_ptr(),
                clib.as_ptr(),
                raw.as_ptr(),
                &mut out,
            )
        };
        let func = Function::from_status(s, out)?;
        Self::from_function(func, options)
    }

    /// Load a solver saved with [`NlpSolver::save`].
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_function(Function::load(path)?, Options::new())
    }

    /// Save the solver (CasADi serialization) for other processes (cross-checks).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.func.save(path)
    }

    pub fn nx(&self) -> usize {
        self.nx
    }
    pub fn ng(&self) -> usize {
        self.ng
    }
    pub fn np(&self) -> usize {
        self.np
    }
    /// The options the solver was built with.
    pub fn options(&self) -> &Options {
        &self.options
    }
    /// The underlying CasADi Function.
    pub fn function(&self) -> &Function {
        &self.func
    }

    /// Solve once. Lengths are checked; empty bound vectors mean -inf/+inf.
    pub fn solve(&self, input: &NlpInput) -> Result<NlpSolution> {
        let x0 = filled(&input.x0, self.nx, 0.0, "x0")?;
        if input.p.len() != self.np {
            return invalid(format!(
                "NLP p: {} values given, {} expected",
                input.p.len(),
                self.np
            ));
        }
        let lbx = filled(&input.lbx, self.nx, f64::NEG_INFINITY, "lbx")?;
        let ubx = filled(&input.ubx, self.nx, f64::INFINITY, "ubx")?;
        let lbg = filled(&input.lbg, self.ng, f64::NEG_INFINITY, "lbg")?;
        let ubg = filled(&input.ubg, self.ng, f64::INFINITY, "ubg")?;
        let lam_x0 = filled(
            input.lam_x0.as_deref().unwrap_or(&[]),
            self.nx,
            0.0,
            "lam_x0",
        )?;
        let lam_g0 = filled(
            input.lam_g0.as_deref().unwrap_or(&[]),
            self.ng,
            0.0,
            "lam_g0",
        )?;

        let mut args: Vec<&[f64]> = vec![&[]; 8];
        let data: [&[f64]; 8] = [&x0, &input.p, &lbx, &ubx, &lbg, &ubg, &lam_x0, &lam_g0];
        for (k, d) in data.iter().enumerate() {
            args[self.idx_in[k]] = d;
        }
        let started = std::time::Instant::now();
        let res = self.func.eval(&args)?;
        let t_wall_call = started.elapsed().as_secs_f64();
        let out = |k: usize| res[self.idx_out[k]].clone();
        let (status, iterations, t_wall_total, t_proc_total, t_wall, n_call) =
            solve_stats(&self.func, t_wall_call)?;
        Ok(NlpSolution {
            x: out(0),
            f: res[self.idx_out[1]].first().copied().unwrap_or(f64::NAN),
            g: out(2),
            lam_x: out(3),
            lam_g: out(4),
            lam_p: out(5),
            status,
            iterations,
            t_wall_total,
            t_wall_call,
            t_proc_total,
            t_wall,
            n_call,
        })
    }
}

/// The status, iteration count and timings of a solver Function's last call, from its stats.
type Stats = (
    SolveStatus,
    i64,
    f64,
    f64,
    BTreeMap<String, f64>,
    BTreeMap<String, i64>,
);

fn solve_stats(func: &Function, t_wall_call: f64) -> Result<Stats> {
    let stats = func.stats()?;
    let mut status = stats
        .get("return_status")
        .map(|v| {
            v.as_str()
                .map(String::from)
                .unwrap_or_else(|| v.to_string())
        })
        .map(SolveStatus::from)
        .unwrap_or_else(|| SolveStatus::Other("no return_status in stats".into()));
    // Other plugins (QP solvers, fatrop) speak their own status text; their `success`
    // flag says whether it is a solution.
    if matches!(status, SolveStatus::Other(_))
        && stats.get("success").and_then(|v| v.as_bool()) == Some(true)
    {
        status = SolveStatus::SolveSucceeded;
    }
    let num = |k: &str| stats.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let mut t_wall = BTreeMap::new();
    let mut n_call = BTreeMap::new();
    if let Some(obj) = stats.as_object() {
        for (k, v) in obj {
            if let Some(name) = k.strip_prefix("t_wall_") {
                if name != "total" {
                    if let Some(x) = v.as_f64() {
                        t_wall.insert(name.to_string(), x);
                    }
                }
            } else if let Some(name) = k.strip_prefix("n_call_") {
                if let Some(x) = v.as_i64() {
                    n_call.insert(name.to_string(), x);
                }
            }
        }
    }
    let iterations = stats
        .get("iter_count")
        .and_then(|v| v.as_i64())
        .unwrap_or(-1);
    // QP solvers record no total: their own phases (pre-processing, solver,
    // post-processing) summed, or the call's time when they record none (OSQP).
    let t_wall_total = if stats.get("t_wall_total").is_some() {
        num("t_wall_total")
    } else {
        let phases: f64 = t_wall.values().sum();
        if phases > 0.0 {
            phases
        } else {
            t_wall_call
        }
    };
    Ok((
        status,
        iterations,
        t_wall_total,
        num("t_proc_total"),
        t_wall,
        n_call,
    ))
}

/// A QP solver on fixed sparsities (CasADi's `conic`), with the data as numbers:
///
/// ```text
/// min_x 1/2 x' H x + g' x   s.t.   lba <= A x <= uba,   lbx <= x <= ubx
/// ```
///
/// Unlike [`NlpSolver::qp`] no symbolic Hessian or Jacobian is taken at build (on a dense
/// 100-variable Hessian given as parameters that took minutes in CasADi's star colouring).
#[derive(Debug, Clone)]
pub struct Conic {
    func: Function,
    h: crate::Sparsity,
    a: crate::Sparsity,
    options: Options,
}

/// Numerical data of one [`Conic`] solve: H and A as nonzeros of their sparsities; empty bounds
/// mean unbounded, empty starts zero.
#[derive(Debug, Clone, Default)]
pub struct ConicInput<'a> {
    pub h: &'a [f64],
    pub g: &'a [f64],
    pub a: &'a [f64],
    pub lba: &'a [f64],
    pub uba: &'a [f64],
    pub lbx: &'a [f64],
    pub ubx: &'a [f64],
    pub x0: &'a [f64],
    pub lam_x0: &'a [f64],
    pub lam_a0: &'a [f64],
}

impl Conic {
    /// `conic(name, solver, {h, a}, options)`; `error_on_fail` is forced to false (a failure is
    /// a status). `h` is the full symmetric pattern (both triangles).
    pub fn new(
        name: &str,
        solver: &str,
        h: &crate::Sparsity,
        a: &crate::Sparsity,
        options: &Options,
    ) -> Result<Self> {
        let n = h.rows;
        if h.cols != n || a.cols != n {
            return invalid(format!(
                "conic: H is {}x{} and A {}x{}; H must be n x n and A m x n",
                h.rows, h.cols, a.rows, a.cols
            ));
        }
        let options = options.clone().set("error_on_fail", false);
        if solver == "hpipm" {
            crate::plugins::hpipm_for_conic();
        }
        let cname = cstring(name)?;
        let csolver = cstring(solver)?;
        let raw = options.to_raw()?;
        let ci = |v: &[usize]| v.iter().map(|&i| i as i64).collect::<Vec<i64>>();
        let (hc, hr, ac, ar) = (ci(&h.colind), ci(&h.row), ci(&a.colind), ci(&a.row));
        let mut out = std::ptr::null_mut();
        // Safety: NUL-terminated strings, CCS arrays of the stated sizes and a dict that
        // outlive the call, out-pointer.
        let s = unsafe {
            sys::cffi_conic(
                cname.as_ptr(),
                csolver.as_ptr(),
                n as i64,
                hc.as_ptr(),
                hr.as_ptr(),
                a.rows as i64,
                ac.as_ptr(),
                ar.as_ptr(),
                raw.as_ptr(),
                &mut out,
            )
        };
        let func = Function::from_status(s, out)?;
        Ok(Conic {
            func,
            h: h.clone(),
            a: a.clone(),
            options,
        })
    }

    pub fn options(&self) -> &Options {
        &self.options
    }

    /// Solve once: x, lam_x and lam_a (as `lam_g`) in an [`NlpSolution`] whose `f` is the QP's
    /// cost and `g` is empty; the status from the solver's `success` flag.
    pub fn solve(&self, d: &ConicInput) -> Result<NlpSolution> {
        let n = self.h.rows;
        let m = self.a.rows;
        if d.h.len() != self.h.nnz() || d.a.len() != self.a.nnz() {
            return invalid(format!(
                "conic: {} H and {} A nonzeros given, {} and {} expected",
                d.h.len(),
                d.a.len(),
                self.h.nnz(),
                self.a.nnz()
            ));
        }
        let g = filled(d.g, n, 0.0, "g")?;
        let lbx = filled(d.lbx, n, f64::NEG_INFINITY, "lbx")?;
        let ubx = filled(d.ubx, n, f64::INFINITY, "ubx")?;
        let lba = filled(d.lba, m, f64::NEG_INFINITY, "lba")?;
        let uba = filled(d.uba, m, f64::INFINITY, "uba")?;
        let x0 = filled(d.x0, n, 0.0, "x0")?;
        let lam_x0 = filled(d.lam_x0, n, 0.0, "lam_x0")?;
        let lam_a0 = filled(d.lam_a0, m, 0.0, "lam_a0")?;
        let names = [
            "h", "g", "a", "lba", "uba", "lbx", "ubx", "x0", "lam_x0", "lam_a0",
        ];
        let data: [&[f64]; 10] = [d.h, &g, d.a, &lba, &uba, &lbx, &ubx, &x0, &lam_x0, &lam_a0];
        let mut args: Vec<&[f64]> = vec![&[]; self.func.n_in()];
        for (name, v) in names.iter().zip(data) {
            args[self.func.index_in(name)?] = v;
        }
        let started = std::time::Instant::now();
        let res = self.func.eval(&args)?;
        let t_wall_call = started.elapsed().as_secs_f64();
        let (status, iterations, t_wall_total, t_proc_total, t_wall, n_call) =
            solve_stats(&self.func, t_wall_call)?;
        let out = |name: &str| -> Result<Vec<f64>> { Ok(res[self.func.index_out(name)?].clone()) };
        Ok(NlpSolution {
            x: out("x")?,
            f: out("cost")?.first().copied().unwrap_or(f64::NAN),
            g: vec![],
            lam_x: out("lam_x")?,
            lam_g: out("lam_a")?,
            lam_p: vec![],
            status,
            iterations,
            t_wall_total,
            t_wall_call,
            t_proc_total,
            t_wall,
            n_call,
        })
    }
}

/// Quiet IPOPT defaults used across the project: exact Hessian, no console output, timings
/// recorded in the stats (`record_time`).
pub fn ipopt_quiet_options() -> Options {
    Options::new()
        .set("ipopt.print_level", 0)
        .set("ipopt.sb", "yes")
        .set("print_time", false)
        .set("record_time", true)
        .set("ipopt.hessian_approximation", "exact")
}
