//! Which IPOPT drives an NLP: CasADi's `nlpsol("ipopt")` (the default; the casadi wheel's
//! Ipopt 3.14) or Debian's Ipopt 3.11 driven from Rust ([`casadi_ffi::debian_ipopt`]). Both take the
//! same symbolic problem and the same [`Options`], and return an [`NlpSolution`].
use std::rc::Rc;

use anyhow::{bail, Result};
use casadi_ffi::{Expr, Function, Mx, Nlp, NlpInput, NlpSolution, NlpSolver, Options, Sx};
use serde::{Deserialize, Serialize};

use casadi_ffi::debian_ipopt::{self, DebianSolver, Derivatives};

/// An NLP backend.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    #[default]
    Casadi,
    IpoptDebian,
}

impl Backend {
    pub const NAMES: [&'static str; 2] = ["casadi", "ipopt-debian"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "casadi" => Ok(Backend::Casadi),
            "ipopt-debian" => Ok(Backend::IpoptDebian),
            other => bail!(
                "unknown backend '{other}'; valid backends: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The IPOPT version behind this backend.
    pub fn ipopt_version(self) -> &'static str {
        match self {
            Backend::Casadi => casadi_ffi::BUNDLED_IPOPT_VERSION,
            Backend::IpoptDebian => debian_ipopt::version(),
        }
    }
}

/// The per-step method of a controller (`--solver`): IPOPT (the default and the reference of
/// the paper's tables), fatrop (CasADi's structure-exploiting interior-point nlpsol on the
/// stage-wise reordering of the same NLP, [`super::stagewise`]), `qp` (the same NLP solved as
/// a QP when it is one: the subspace LTI models with a quadratic or linear objective) and
/// `rti` (SQP real-time iterations, [`super::rti`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    #[default]
    Ipopt,
    Fatrop,
    Qp,
    Rti,
}

impl Method {
    pub const NAMES: [&'static str; 4] = ["ipopt", "fatrop", "qp", "rti"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "ipopt" => Ok(Method::Ipopt),
            "fatrop" => Ok(Method::Fatrop),
            "qp" => Ok(Method::Qp),
            "rti" => Ok(Method::Rti),
            other => bail!(
                "unknown solver '{other}'; valid solvers: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// Whether this method takes the output-disturbance estimator's parameters (ipopt and qp;
    /// fatrop's stage-wise form and rti do not carry them).
    pub fn takes_output_disturbance(self) -> bool {
        matches!(self, Method::Ipopt | Method::Qp)
    }

    /// Whether this method applies to a model, by the model's name (`original`, `tpwl-3`,
    /// `subspace`, `nn`, ...): `qp` to the subspace (LTI) model only, IPOPT, fatrop and `rti`
    /// to all (`rti` on the subspace model for its economic MPC, whose objective is not
    /// quadratic; on its tracking MPC it solves the same QP as `qp`). The error names what
    /// works.
    pub fn check_model(self, model: &str) -> Result<()> {
        let lti = model == "subspace" || model.starts_with("subspace-");
        match self {
            Method::Qp if !lti => bail!(
                "--solver qp applies to the subspace (LTI) model only, not '{model}'; \
                 use ipopt, fatrop or rti"
            ),
            _ => Ok(()),
        }
    }
}

/// A built solver of either backend.
pub enum Solver {
    Casadi(NlpSolver),
    Debian(DebianSolver),
    /// A CasADi solver of the stage-wise form of the NLP ([`super::stagewise`]), called with and
    /// returning the flat layout.
    Staged(NlpSolver, super::stagewise::StageMap),
    /// SQP real-time iterations ([`super::rti`]); cold and warm share it (it keeps the
    /// previous step's parameters for the next preparation).
    Rti(Rc<super::rti::Rti>),
}

impl Solver {
    /// One solver per (name, options), all on the same problem (the Debian backend builds the
    /// derivative Functions once and shares them).
    pub fn build<E: Expr>(
        backend: Backend,
        nlp: &Nlp<E>,
        option_sets: &[(&str, &Options)],
    ) -> Result<Vec<Solver>> {
        match backend {
            Backend::Casadi => option_sets
                .iter()
                .map(|(name, o)| Ok(Solver::Casadi(NlpSolver::new(name, "ipopt", nlp, o)?)))
                .collect(),
            Backend::IpoptDebian => {
                let empty = E::zeros(0, 1)?;
                let d = Rc::new(Derivatives::new(
                    nlp.x,
                    nlp.p.unwrap_or(&empty),
                    nlp.f,
                    nlp.g.unwrap_or(&empty),
                )?);
                option_sets
                    .iter()
                    .map(|(_, o)| Ok(Solver::Debian(DebianSolver::new(d.clone(), o)?)))
                    .collect()
            }
        }
    }

    /// A solver on a Function `nlp(x, p) -> (f, g)` called on fresh symbols of its kind
    /// ("SX": the same expressions again; "MX": a call node), e.g. a loaded NLP instance.
    pub fn from_function(
        backend: Backend,
        fun: &Function,
        kind: &str,
        name: &str,
        options: &Options,
    ) -> Result<Solver> {
        fn on<E: Expr>(
            backend: Backend,
            fun: &Function,
            name: &str,
            options: &Options,
        ) -> Result<Solver> {
            let x = E::sym("x", fun.nnz_in(0), 1)?;
            let p = E::sym("p", fun.nnz_in(1), 1)?;
            let mut fg = fun.call(&[&x, &p])?;
            let g = fg.remove(1);
            let f = fg.remove(0);
            let nlp = Nlp {
                x: &x,
                f: &f,
                g: Some(&g),
                p: Some(&p),
            };
            let mut one = Solver::build(backend, &nlp, &[(name, options)])?;
            Ok(one.pop().expect("one solver"))
        }
        if fun.n_in() != 2 || fun.n_out() != 2 {
            bail!("an NLP Function must be nlp(x, p) -> (f, g)");
        }
        match kind {
            "SX" => on::<Sx>(backend, fun, name, options),
            "MX" => on::<Mx>(backend, fun, name, options),
            other => bail!("unknown NLP Function kind '{other}' (SX or MX)"),
        }
    }

    pub fn backend(&self) -> Backend {
        match self {
            Solver::Casadi(_) | Solver::Staged(..) | Solver::Rti(_) => Backend::Casadi,
            Solver::Debian(_) => Backend::IpoptDebian,
        }
    }

    pub fn options(&self) -> &Options {
        match self {
            Solver::Casadi(s) | Solver::Staged(s, _) => s.options(),
            Solver::Rti(s) => s.options(),
            Solver::Debian(s) => s.options(),
        }
    }

    pub fn solve(&self, input: &NlpInput) -> Result<NlpSolution> {
        match self {
            Solver::Casadi(s) => Ok(s.solve(input)?),
            Solver::Debian(s) => Ok(s.solve(input)?),
            Solver::Staged(s, map) => Ok(map.to_flat(s.solve(&map.to_staged(input))?)),
            Solver::Rti(s) => s.solve(input),
        }
    }
}
