//! The options of the non-IPOPT methods: the QP solvers of `qp` and `rti` with their defaults,
//! fatrop's, and RTI's settings parsed from `--solver-option`.
use anyhow::{bail, Result};
use casadi_ffi::{OptValue, Options};

use crate::nlp::backend::Method;
use crate::nlp::rti::{
    Blasfeo, ColdStart, Convexify, ConvexifyAt, Hessian, LineSearch, RtiSettings, SqpIter,
};

/// The QP solver plugins `qp` (and `rti`) can use, chosen with the solver option `qpsol`; the
/// first is the default. Measured 2026-12-17 on an exported alkylation subspace MPC step
/// (sparse LTI form, 151 variables, 46 constraints; `scripts`-free CasADi-Python loop of 20
/// solves from the same start, busy machine, one run): PIQP 2.8 ms (objective equal to
/// qpOASES' to 1e-8 relative), qpOASES 11.9 ms even when its hot start needs 0 working-set
/// changes, IPOPT 30.6 ms, OSQP 2.7 ms but 3.7 % off in the objective at its default
/// tolerances; HPIPM refuses the flat NLP's layout (the output slacks follow all stages
/// instead of sitting in their stage, so its structure detection finds no OCP); `rti` on the
/// stage-wise NLP gives it the OCP form with the collocation points eliminated per stage.
pub const QP_SOLVERS: [&str; 3] = ["piqp", "qpoases", "hpipm"];

/// Why `--solver qp` does not take `qpsol=hpipm`: CasADi's HPIPM finds no optimal-control
/// structure in the LTI model's flat QP (it refused the alkylation subspace MPC at its
/// construction, P53, and failed every QP of the condensed BSM1 form, 48 of 48 steps, P66).
pub const QP_HPIPM_REFUSED: &str = "--solver qp with qpsol=hpipm: HPIPM needs the \
    optimal-control form, which the LTI model's QP does not have; use qpsol=piqp or qpoases, \
    or --solver rti --solver-option qpsol=hpipm";

/// The plugin and CasADi options of a non-IPOPT method: its defaults with `extra` merged over
/// them (`qpsol` picks the QP solver and is not passed on).
///
/// - `fatrop`: structure detection `auto` on the stage-wise NLP with its equality flags,
///   expanded to SX, tolerance 1e-8 (IPOPT's), 500 iterations, quiet.
/// - `qp` and `rti`: PIQP by default (sparse proximal interior point) at eps_abs 1e-9, eps_rel
///   1e-10; qpOASES (dense active set; CasADi's interface hot-starts every solve after the
///   first from the previous working set), quiet; HPIPM (Riccati; needs a stage-wise layout:
///   `rti` poses its QP in HPIPM's OCP form, `nlp::ocp_qp`) with its residual tolerances
///   (res_g/b/d/m_max) at 1e-8 (P66) and `inf` 1e4: CasADi's interface gives HPIPM a box on every
///   variable and both sides of every row, an infinite side replaced by `inf`; with its default
///   1e8 every alkylation original-model QP stopped at the iteration limit, with 1e3-1e6 each
///   converged to PIQP's inputs; on the BSM1 original MPC and EMPC 1e6 stopped at the limit,
///   1e3 and 1e4 converged (measured 2026-12-17, `solve --plant P --controller C --steps 3
///   --solver rti --solver-option qpsol=hpipm --solver-option inf=X`, load 7-10;
///   docs/performance.md P48).
pub fn method_options(method: Method, extra: &Options) -> Result<(String, Options)> {
    let mut extra = extra.clone();
    let plugin = match extra.0.remove("qpsol") {
        None => QP_SOLVERS[0].to_string(),
        Some(OptValue::Str(s)) if QP_SOLVERS.contains(&s.as_str()) => s,
        Some(v) => bail!("unknown QP solver {v:?}; valid: {}", QP_SOLVERS.join(", ")),
    };
    let base = match method {
        Method::Qp | Method::Rti => match plugin.as_str() {
            "piqp" => Options::new().set(
                "piqp",
                Options::new()
                    .set("eps_abs", 1e-9)
                    .set("eps_rel", 1e-10)
                    .set("verbose", false),
            ),
            "qpoases" => Options::new().set("printLevel", "none"),
            // HPIPM's residual tolerances at 1e-8 (P66: at 1e-10 the alkylation subspace and
            // original MPC's QPs took 15 interior-point iterations, at 1e-8 13, the closed loops
            // within 1e-10 of each other).
            _ => Options::new().set("inf", 1e4).set(
                "hpipm",
                Options::new()
                    .set("res_g_max", 1e-8)
                    .set("res_b_max", 1e-8)
                    .set("res_d_max", 1e-8)
                    .set("res_m_max", 1e-8)
                    .set("iter_max", 200),
            ),
        },
        Method::Fatrop => Options::new()
            .set("structure_detection", "auto")
            .set("expand", true)
            .set("print_time", false)
            .set("record_time", true)
            .set(
                "fatrop",
                Options::new()
                    .set("print_level", 0)
                    .set("tol", 1e-8)
                    .set("max_iter", 500),
            ),
        Method::Ipopt => Options::new(),
    };
    Ok((plugin, base.merged(&extra)))
}

/// Parse RTI's options up front (`solve`, `bench`), before any model is built: every error
/// of [`rti_settings`], and with qpsol=hpipm the process's HPIPM loaded (its BLASFEO checked).
pub fn check_rti_options(extra: &Options) -> Result<()> {
    let (plugin, o) = method_options(Method::Rti, extra)?;
    rti_settings(plugin, o).map(|_| ())
}

/// RTI's settings from its options: `convexify` (project, mirror or shift, default project),
/// `convexify_at` (full, reduced or auto, the default: the cheaper on HPIPM's OCP form, full
/// elsewhere),
/// `min_eig` (1e-6), `tol` and `max_iter` of the cold step's SQP (1e-8, 50), `sqp_iter` (QPs
/// per warm step, default 1: the real-time iteration), `sqp_tol` (stop a warm step's iterations
/// at max |dx| <= sqp_tol; default 0: always `sqp_iter`), `line_search` (none or merit; default
/// none with one QP per step, merit with more); the rest are the QP solver's options.
pub(super) fn rti_settings(qpsol: String, mut o: Options) -> Result<RtiSettings> {
    let mut take_f = |k: &str, d: f64| -> Result<f64> {
        match o.0.remove(k) {
            None => Ok(d),
            Some(OptValue::Float(v)) => Ok(v),
            Some(OptValue::Int(v)) => Ok(v as f64),
            Some(v) => bail!("rti option {k}: a number expected, got {v:?}"),
        }
    };
    let min_eig = take_f("min_eig", 1e-6)?;
    let tol = take_f("tol", 1e-8)?;
    let max_iter = take_f("max_iter", 50.0)?;
    let sqp_tol = take_f("sqp_tol", 0.0)?;
    if !(sqp_tol >= 0.0 && sqp_tol.is_finite()) {
        bail!("rti option sqp_tol: a number >= 0 expected, got {sqp_tol}");
    }
    if !(min_eig > 0.0 && tol > 0.0 && max_iter >= 1.0) {
        bail!("rti options: min_eig and tol must be positive, max_iter at least 1");
    }
    let hessian = match o.0.remove("hessian") {
        None => Hessian::Exact,
        Some(OptValue::Str(s)) => Hessian::parse(&s)?,
        Some(v) => bail!("rti option hessian: exact or gauss-newton, got {v:?}"),
    };
    let cold = match o.0.remove("cold") {
        None => ColdStart::Ipopt,
        Some(OptValue::Str(s)) => ColdStart::parse(&s)?,
        Some(v) => bail!("rti option cold: ipopt or sqp, got {v:?}"),
    };
    let condense = match o.0.remove("condense") {
        None => true,
        Some(OptValue::Bool(b)) => b,
        Some(OptValue::Str(s)) if s == "true" || s == "false" => s == "true",
        Some(v) => bail!("rti option condense: true or false, got {v:?}"),
    };
    let convexify = match o.0.remove("convexify") {
        None => Convexify::Project,
        Some(OptValue::Str(s)) => Convexify::parse(&s)?,
        Some(v) => bail!("rti option convexify: project, mirror or shift, got {v:?}"),
    };
    let convexify_at = match o.0.remove("convexify_at") {
        None => None,
        Some(OptValue::Str(s)) => ConvexifyAt::parse(&s)?,
        Some(v) => bail!("rti option convexify_at: full, reduced or auto, got {v:?}"),
    };
    let sqp_iter = match o.0.remove("sqp_iter") {
        None => 1,
        Some(OptValue::Int(k)) if k >= 1 => k as usize,
        Some(OptValue::Str(s)) if s.parse::<usize>().is_ok_and(|k| k >= 1) => {
            s.parse().expect("checked")
        }
        Some(v) => bail!(
            "rti option sqp_iter: an integer >= 1 (SQP iterations per warm step) expected, got {v:?}"
        ),
    };
    let line_search = match o.0.remove("line_search") {
        None if sqp_iter > 1 => LineSearch::Merit,
        None => LineSearch::None,
        Some(OptValue::Str(s)) => LineSearch::parse(&s)?,
        Some(v) => bail!("rti option line_search: none or merit, got {v:?}"),
    };
    let ipopt_fallback = match o.0.remove("sqp_fallback") {
        None => false,
        Some(OptValue::Str(s)) if s == "none" => false,
        Some(OptValue::Str(s)) if s == "ipopt" => true,
        Some(v) => bail!("rti option sqp_fallback: none or ipopt, got {v:?}"),
    };
    let blasfeo = match o.0.remove("blasfeo") {
        None => Blasfeo::Wheel,
        Some(OptValue::Str(s)) => Blasfeo::parse(&s)?,
        Some(v) => bail!("rti option blasfeo: wheel or haswell, got {v:?}"),
    };
    if blasfeo != Blasfeo::Wheel && qpsol != "hpipm" {
        bail!(
            "rti option blasfeo={} is HPIPM's; add qpsol=hpipm",
            blasfeo.name()
        );
    }
    if qpsol == "hpipm" {
        // Fixes the process's HPIPM before its first QP (a bad setting fails here, up front).
        blasfeo.select()?;
    }
    if ipopt_fallback && sqp_tol <= 0.0 {
        bail!(
            "rti option sqp_fallback=ipopt needs sqp_tol > 0 (the step size that counts as converged), e.g. sqp_tol=1e-6"
        );
    }
    Ok(RtiSettings {
        sqp_iter: SqpIter {
            max: sqp_iter,
            tol: sqp_tol,
            line_search,
            ipopt_fallback,
        },
        cold,
        condense,
        hessian,
        convexify,
        convexify_at,
        min_eig,
        tol,
        max_iter: max_iter as usize,
        qpsol,
        blasfeo,
        qp_options: o,
        compile: None,
    })
}
