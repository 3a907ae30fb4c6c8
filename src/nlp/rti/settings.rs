//! The options of the real-time iterations ([`RtiSettings`], parsed from `--solver-option`
//! by the controller): the QP's Hessian and its convexification, the cold step, the SQP
//! iterations per warm step and their globalisation.
use anyhow::{bail, Result};
use std::path::PathBuf;

use casadi_ffi::{HpipmSource, Options};

use crate::nlp::compiled::CompileSettings;

/// How an indefinite Hessian block is made positive definite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convexify {
    /// Eigenvalues below `min_eig` raised to `min_eig` (acados PROJECT).
    Project,
    /// Eigenvalues replaced by max(|lambda|, min_eig) (acados MIRROR).
    Mirror,
    /// The block shifted by delta I, delta = max(0, min_eig - lambda_min): every eigenvalue
    /// moves by the same delta, so the block keeps the Hessian's sparsity (with its diagonal)
    /// and the sparse QP its size; more damping than `project` on a strongly indefinite block.
    Shift,
}

impl Convexify {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "project" => Ok(Convexify::Project),
            "mirror" => Ok(Convexify::Mirror),
            "shift" => Ok(Convexify::Shift),
            other => bail!("unknown convexification '{other}'; valid: project, mirror, shift"),
        }
    }
}

/// Where the Lagrangian Hessian is convexified on HPIPM's OCP route ([`super::ocp_qp`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvexifyAt {
    /// Each block of the stage-wise Hessian (a whole stage: state copy, inputs, slacks,
    /// collocation points and lifted values), before the elimination.
    Full,
    /// Each stage's reduced Hessian T' H T over the state copy, inputs and slacks, after the
    /// elimination of the collocation points (only on the OCP route).
    Reduced,
}

impl ConvexifyAt {
    /// `full`, `reduced`, or `auto` (None: the route's default, see [`RtiSettings`]).
    pub fn parse(name: &str) -> Result<Option<Self>> {
        match name {
            "full" => Ok(Some(ConvexifyAt::Full)),
            "reduced" => Ok(Some(ConvexifyAt::Reduced)),
            "auto" => Ok(None),
            other => bail!("unknown rti convexify_at '{other}'; valid: full, reduced, auto"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ConvexifyAt::Full => "full",
            ConvexifyAt::Reduced => "reduced",
        }
    }
}

/// The QP's Hessian.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hessian {
    /// The Hessian of the Lagrangian f + lam' g, block by block made positive definite.
    Exact,
    /// Gauss-Newton for a least-squares objective f = |r(x)|^2 + (linear terms): 2 J_r' J_r
    /// (positive semidefinite; no constraint curvature), its blocks convexified the same way
    /// (which only lifts zero eigenvalues to `min_eig`).
    GaussNewton,
}

impl Hessian {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "exact" => Ok(Hessian::Exact),
            "gauss-newton" => Ok(Hessian::GaussNewton),
            other => bail!("unknown rti hessian '{other}'; valid: exact, gauss-newton"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Hessian::Exact => "exact",
            Hessian::GaussNewton => "gauss-newton",
        }
    }
}

/// How the first (cold) step is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColdStart {
    /// IPOPT on the flat NLP (converged to its tolerance), then RTI from its solution.
    Ipopt,
    /// Full-step SQP iterations of the RTI's QP from the cold guess (no globalisation: on
    /// alkylation TPWL-3 EMPC at horizon 15 they did not converge in 50 iterations).
    Sqp,
}

impl ColdStart {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "ipopt" => Ok(ColdStart::Ipopt),
            "sqp" => Ok(ColdStart::Sqp),
            other => bail!("unknown rti cold start '{other}'; valid: ipopt, sqp"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ColdStart::Ipopt => "ipopt",
            ColdStart::Sqp => "sqp",
        }
    }
}

/// How many SQP iterations a warm step takes: up to `max` QPs, the first linearised at the
/// previous step's parameters (the preparation before the measurement), every later one
/// re-linearised at the iterate and the measured parameters; the iterations stop early once
/// the step max |dx| is at most `tol` (0: always `max`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpIter {
    pub max: usize,
    pub tol: f64,
    /// Globalisation of the warm iterations.
    pub line_search: LineSearch,
    /// `sqp_fallback=ipopt`: a warm step whose iterations end without max |dx| <= `tol`
    /// (after `max` QPs, or at a failed QP) reports itself unconverged, and the controller
    /// re-solves it with IPOPT from the same shifted primal-dual start with the warm-start
    /// options (`Controller::step`), as IPOPT's own failed warm solves are retried; `false`
    /// (`none`, the default): the iterate reached is the step.
    pub ipopt_fallback: bool,
}

/// The step length of an SQP iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineSearch {
    /// The full step x + dx, the QP's multipliers.
    None,
    /// Backtracking on the l1 merit function phi(x) = f(x, p) + mu |viol(x)|_1 (Nocedal and
    /// Wright, Numerical Optimization, 2nd ed., section 18.3): the step length a halved from 1
    /// until phi(x + a dx) <= phi(x) + 1e-4 a D, D = grad f' dx - mu |viol(x)|_1 the directional
    /// derivative of phi along the QP step (which satisfies the linearised constraints), mu
    /// twice the largest QP multiplier (kept from one iteration to the next within a step, never
    /// lowered), at most 10 halvings (the last length taken if none is accepted); the
    /// multipliers move by the same fraction towards the QP's.
    Merit,
}

impl LineSearch {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "none" => Ok(LineSearch::None),
            "merit" => Ok(LineSearch::Merit),
            other => bail!("unknown rti line_search '{other}'; valid: none, merit"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            LineSearch::None => "none",
            LineSearch::Merit => "merit",
        }
    }
}

/// Which BLASFEO HPIPM's Riccati recursion runs on (`blasfeo`). The casadi wheel's is its
/// generic build (no AVX); `haswell` is acados' AVX2/FMA build of the same library (the wheel's
/// matrix layout and API), which `scripts/setup.sh` puts beside copies of the wheel's HPIPM
/// plugin and libhpipm.so. The same QPs in the same iterations; on the alkylation original
/// EMPC's QPs 2.5x less time in HPIPM (docs/performance.md P67). The choice is the process's
/// ([`casadi_ffi::select_hpipm`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blasfeo {
    Wheel,
    Haswell,
}

impl Blasfeo {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "wheel" => Ok(Blasfeo::Wheel),
            "haswell" => Ok(Blasfeo::Haswell),
            other => bail!("unknown rti blasfeo '{other}'; valid: wheel, haswell"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Blasfeo::Wheel => "wheel",
            Blasfeo::Haswell => "haswell",
        }
    }

    /// The directory `scripts/setup.sh` fills for `haswell`: `MPC_COMPARE_HPIPM_HASWELL`, or
    /// `~/.local/share/mpc-compare/hpipm-haswell` (an error without either).
    pub fn haswell_dir() -> Result<PathBuf> {
        crate::nlp::setup_dir::located(
            "MPC_COMPARE_HPIPM_HASWELL",
            "hpipm-haswell",
            "rti blasfeo=haswell",
        )
    }

    /// Load HPIPM with this BLASFEO for the process (before its first QP).
    pub fn select(self) -> Result<()> {
        let source = match self {
            Blasfeo::Wheel => HpipmSource::Wheel,
            Blasfeo::Haswell => {
                #[cfg(target_arch = "x86_64")]
                let cpu = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
                #[cfg(not(target_arch = "x86_64"))]
                let cpu = false;
                if !cpu {
                    bail!("rti blasfeo=haswell needs an x86-64 CPU with AVX2 and FMA; use blasfeo=wheel");
                }
                let dir = Self::haswell_dir()?;
                crate::nlp::setup_dir::check_stamp(&dir, "rti blasfeo=haswell", "HPIPM")?;
                HpipmSource::Dir(dir)
            }
        };
        casadi_ffi::select_hpipm(source)
            .map_err(|e| anyhow::anyhow!("rti blasfeo={}: {e}", self.name()))
    }
}

/// Settings of the real-time iterations.
#[derive(Debug, Clone)]
pub struct RtiSettings {
    pub cold: ColdStart,
    pub hessian: Hessian,
    pub convexify: Convexify,
    /// Where to convexify: None (`auto`) is the route's default: on HPIPM's OCP form the
    /// cheaper of the two by the sizes of the eigen-decompositions (`convexify_costs`:
    /// reduced on the alkylation original rows, about 33 variables per stage against blocks
    /// of about 80; full on BSM1's, whose reduced stages of the 145 states are larger than
    /// its blocks; docs/performance.md P54), full elsewhere; `Reduced` off the OCP route is
    /// refused.
    pub convexify_at: Option<ConvexifyAt>,
    pub min_eig: f64,
    /// The cold step's SQP: stop at max |dx| <= tol (scaled variables) or after max_iter.
    pub tol: f64,
    pub max_iter: usize,
    /// SQP iterations per warm step: at most `sqp_iter.max` QPs, stopping early once
    /// max |dx| <= `sqp_iter.tol` (1 is the real-time iteration proper).
    pub sqp_iter: SqpIter,
    /// Condense the stage-wise QP onto the inputs and slacks ([`super::condense`]) when its
    /// equality rows determine the other variables stage by stage.
    pub condense: bool,
    /// QP solver plugin and its options.
    pub qpsol: String,
    /// HPIPM's BLASFEO (qpsol=hpipm only).
    pub blasfeo: Blasfeo,
    pub qp_options: Options,
    /// Evaluate the derivative, feedback and merit functions from compiled C code (`--jit`).
    pub compile: Option<CompileSettings>,
}
