//! The transcription choices of a horizon ([`Forms`]): which CasADi graph carries it, and how
//! the subspace LTI model, the TPWL weights and the NN enter the NLP; each with the
//! measurements behind its default.
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

/// Pieces whose matrices have at least this fraction of non-zeros are transcribed in MX.
///
/// Measured (`solve --steps 3`, build / mean solve per step): BSM1 POD-TPWL-4 (dense 47 x 47
/// pieces) SX 63 s / 0.31 s, MX 1.3 s / 0.25 s; BSM1 TPWL-1 (sparse 145 x 145 Jacobian) SX
/// 0.75 s / 0.21 s, MX 5.3 s / 2.0 s. SX exploits the sparsity of a scalar graph, MX the
/// density of matrix products; CasADi's SX derivatives of dense products cost O(n^2) nodes per
/// direction.
pub const MX_DENSITY: f64 = 0.5;

/// ... and at least this many entries in the stacked A_i (s * nx^2): for small models SX's
/// scalar graph evaluates faster. Measured (20 steps, build / mean EMPC solve): alkylation
/// POD-TPWL-3 (3 x 15^2 = 675 entries) SX 10.8 s / 0.61 s, MX 1.5 s / 1.57 s; BSM1
/// POD-TPWL-1 (47^2 = 2209; 3 steps) SX 8.5 s / 0.10 s, MX 0.34 s / 0.11 s; BSM1 POD-TPWL-4
/// (4 x 47^2 = 8836) as above.
pub const MX_MIN_ENTRIES: usize = 2000;

/// Subspace models of at least this order are transcribed in MX (dense A, B, C, D as matrix
/// products). Measured (`solve --steps 3`): BSM1 (order 48) build 8.4 s in SX, 0.36 s in MX
/// at a similar time per step; alkylation (order 2) 0.008 s per step in SX, 0.012 s in MX.
pub const LTI_MX_ORDER: usize = 10;

/// The inline NN is built in MX from this many weights on ([`Transcription::Auto`]).
/// Measured (`solve --model nn --nn inline --graph sx|mx`, mean s per step): BSM1 (53,120
/// weights; 12 steps) MPC 0.281 -> 0.211, EMPC 0.256 -> 0.167, builds 5.4 -> 0.09 s, same
/// objectives; alkylation (3,455 weights; 20 steps) MPC 0.034 -> 0.041, EMPC 0.019 -> 0.023.
pub const NN_MX_MIN_WEIGHTS: usize = 10_000;

/// Which CasADi graph carries the horizon of blended-affine models (TPWL, POD-TPWL) and of the
/// NN; the original plants and the subspace model are always SX.
///
/// NN (inline; the lifted NN is SX only): on BSM1's 878 -> 40 -> 40 -> 410 network the
/// outputs, their Jacobian in the 20 inputs and the Hessian of a weighted sum of them are
/// 1,089,980 SX instructions (2.0 s to build, 3.6 ms per evaluation) against 3,398 MX nodes
/// (0.14 s, 1.6 ms), the same values to 1e-16 (`scripts/nn_graph_sizes.py` on the cached
/// surrogate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transcription {
    /// Blended-affine models: MX when the pieces are dense ([`MX_DENSITY`]), SX otherwise;
    /// the NN: MX inline when it has [`NN_MX_MIN_WEIGHTS`] weights or more, else SX.
    #[default]
    Auto,
    Sx,
    Mx,
}

impl Transcription {
    pub const NAMES: [&'static str; 3] = ["auto", "sx", "mx"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(Transcription::Auto),
            "sx" => Ok(Transcription::Sx),
            "mx" => Ok(Transcription::Mx),
            other => bail!(
                "unknown graph '{other}' (expected one of: {})",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Transcription::Auto => "auto",
            Transcription::Sx => "sx",
            Transcription::Mx => "mx",
        }
    }
}

/// How the subspace LTI model enters the NLP.
///
/// Measured (`solve --model subspace --lti condensed|sparse`, whole closed loops, mean s per
/// step): BSM1 (order 48, 2 inputs; dense A, so the sparse form's KKT systems carry 48 x 48
/// blocks per interval) MPC 0.300 -> 0.048, EMPC 0.268 -> 0.055 condensed; alkylation
/// (order 2, 7 inputs) MPC 0.009 -> 0.015, EMPC 0.005 -> 0.007 condensed (the condensed
/// Hessian couples all 105 inputs). Hence `Auto`: condensed when the order exceeds the number
/// of inputs. Both forms describe the same optimisation problem (same accumulated objectives;
/// `tests/controllers.rs` checks the first tracking step, a convex QP, agrees).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LtiForm {
    /// Condensed when the model has more states than inputs, sparse otherwise.
    #[default]
    Auto,
    /// w = the inputs only; predicted states are expressions of x_0 and the inputs.
    Condensed,
    /// w = inputs and states; x_{k+1} = A x_k + B u_k as equality constraints.
    Sparse,
}

impl LtiForm {
    pub const NAMES: [&'static str; 3] = ["auto", "condensed", "sparse"];

    /// Whether a model of `order` states and `inputs` inputs is condensed (`Auto`: when the
    /// order exceeds the inputs).
    pub fn condenses(self, order: usize, inputs: usize) -> bool {
        match self {
            LtiForm::Auto => order > inputs,
            LtiForm::Condensed => true,
            LtiForm::Sparse => false,
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(LtiForm::Auto),
            "condensed" => Ok(LtiForm::Condensed),
            "sparse" => Ok(LtiForm::Sparse),
            other => bail!(
                "unknown LTI transcription '{other}' (expected one of: {})",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            LtiForm::Auto => "auto",
            LtiForm::Condensed => "condensed",
            LtiForm::Sparse => "sparse",
        }
    }
}

/// How the softmax weights of a blended-affine model (TPWL, POD-TPWL with several pieces) enter
/// the NLP.
///
/// The weights are a softmax of the relative distances rho = L x + l0, affine in the state
/// (see [`crate::surrogate::tpwl`]). Inline, the weights are expressions of the collocation
/// states, so every state couples with every other through them: dense nx x nx blocks in the
/// constraint Jacobian and the Hessian at every collocation point. Lifted, rho is a decision
/// variable at every collocation point (scaled by the softmax sharpness, so a unit step moves
/// the weights by O(1)), defined by the linear constraints rho = L x + l0: the model is then
/// bilinear in (x, weights), the Hessian has no state-state block and the Jacobian only the
/// union of the A_i's sparsity plus s columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightForm {
    /// Lifted when the model has more than one piece.
    #[default]
    Auto,
    /// The weights as expressions of the states.
    Inline,
    /// The relative distances as decision variables with their defining linear constraints.
    Lifted,
    /// The relative distances and the weights as decision variables: rho = L x + l0 and
    /// w = softmax(rho) as constraints, the model sum_i w_i (A_i x + B_i u + e_i) bilinear in
    /// (w, x, u), so the second derivatives through the weights are those of the softmax alone.
    /// Not the default (measured at collocation degree 3): per collocation point of alkylation
    /// POD-TPWL-5 (15 states, 5 pieces)
    /// CasADi's SX Hessian has 5,373 instructions instead of 22,495, but the KKT system grows;
    /// measured (`solve --plant alkylation --weights lifted|lifted-weights`, 20 steps, mean s
    /// per step): POD-TPWL-3/-5 MPC 0.076 -> 0.061, 0.300 -> 0.242, EMPC 0.338 -> 0.342,
    /// 0.487 -> 0.426 (function share 36-49 % -> 22-31 %); TPWL-3 MPC 0.113 -> 0.094, EMPC
    /// 1.33 -> 1.11; TPWL-5 MPC 0.188 -> 0.614 (warm solves need about 20 iterations instead
    /// of 2-6), EMPC 1.13 -> 1.59; sum of the eight rows 3.96 -> 4.48 s. BSM1 POD-TPWL-4/-5
    /// (MX, 12 steps): 5-20 % slower.
    LiftedWeights,
}

impl WeightForm {
    pub const NAMES: [&'static str; 4] = ["auto", "inline", "lifted", "lifted-weights"];

    /// Whether a model of `pieces` affine pieces is lifted (one piece has constant weights).
    pub fn lifts(self, pieces: usize) -> bool {
        pieces > 1
            && match self {
                WeightForm::Auto | WeightForm::Lifted | WeightForm::LiftedWeights => true,
                WeightForm::Inline => false,
            }
    }

    /// Whether the weights themselves are lifted too (when [`WeightForm::lifts`]).
    pub fn lifts_weights(self) -> bool {
        matches!(self, WeightForm::LiftedWeights)
    }

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(WeightForm::Auto),
            "inline" => Ok(WeightForm::Inline),
            "lifted" => Ok(WeightForm::Lifted),
            "lifted-weights" => Ok(WeightForm::LiftedWeights),
            other => bail!(
                "unknown weight transcription '{other}' (expected one of: {})",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            WeightForm::Auto => "auto",
            WeightForm::Inline => "inline",
            WeightForm::Lifted => "lifted",
            WeightForm::LiftedWeights => "lifted-weights",
        }
    }
}

/// How the multi-step NN enters the NLP.
///
/// Inline, the outputs are the network's explicit equations in the inputs: every output
/// depends nonlinearly on every future input, so the Hessian of the Lagrangian is a dense
/// (N nu) x (N nu) block made of the second derivatives of every output. Lifted, the hidden
/// layers' pre-activations z_l are decision variables (after the input blocks), defined by
/// z_1 = W_1 a_0 + b_1 (linear in the inputs) and z_l = W_l s(z_{l-1}) + b_l; the outputs are
/// W_L s(z_{L-1}) + b_L, so the model's second derivatives are diagonal in the z's. The
/// price: the outputs' Jacobian has a column per last-layer unit instead of per input, so
/// lifting pays when that layer is narrower than the horizon's inputs. Measured (`solve --nn
/// inline|lifted`, mean s per step): alkylation (hidden 10, 3; 105 inputs) MPC 0.0345 ->
/// 0.0103, EMPC 0.0196 -> 0.0080, builds 1.3 -> 0.2 s; BSM1 (hidden 40, 40; 20 inputs, 410
/// outputs) MPC 0.268 -> 0.283, EMPC 0.242 -> 0.298 (12 steps): fewer function evaluations
/// (57 % -> 14 % of an exported MPC step) but a denser KKT system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NnForm {
    /// Lifted when the last hidden layer has fewer units than the horizon has inputs.
    #[default]
    Auto,
    /// The network's outputs as expressions of the inputs.
    Inline,
    /// The hidden pre-activations as decision variables with their defining constraints.
    Lifted,
}

impl NnForm {
    pub const NAMES: [&'static str; 3] = ["auto", "inline", "lifted"];

    /// Whether a network whose last hidden layer has `last_hidden` units is lifted in a
    /// horizon of `inputs` input variables.
    pub fn lifts(self, last_hidden: usize, inputs: usize) -> bool {
        match self {
            NnForm::Auto => last_hidden < inputs,
            NnForm::Lifted => true,
            NnForm::Inline => false,
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(NnForm::Auto),
            "inline" => Ok(NnForm::Inline),
            "lifted" => Ok(NnForm::Lifted),
            other => bail!(
                "unknown NN transcription '{other}' (expected one of: {})",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            NnForm::Auto => "auto",
            NnForm::Inline => "inline",
            NnForm::Lifted => "lifted",
        }
    }
}

/// The transcription choices of [`Horizon::build_with`](super::Horizon::build_with).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Forms {
    pub transcription: Transcription,
    pub lti: LtiForm,
    /// Single-piece TPWL/POD-TPWL models (an LTI ODE): condensed, the collocation equations
    /// solved per interval in closed form ([`super::IntervalMap`]), or sparse (collocation
    /// states and equations in the NLP); `Auto` condenses when the model has more states than
    /// inputs.
    pub single_piece: LtiForm,
    pub weights: WeightForm,
    pub nn: NnForm,
    /// Continuous models without blended pieces (the original plants): the disturbance over
    /// the horizon as parameters after the initial condition (see
    /// [`Horizon::disturbance`](super::Horizon::disturbance)) instead of the nominal one.
    pub disturbance: bool,
}

/// How the tracking objective reads its tracked outputs (IPOPT's NLP; the other methods keep
/// them inline).
///
/// Lifted: one variable z_jk per tracked output k and step j with the row z_jk - y_jk = 0, the
/// cost on z. A tracked output that is a dense combination of the states (a POD-TPWL model's
/// XS_1, XS_2 in its 47 POD coordinates) puts a dense block of constant curvature per stage into
/// the Lagrangian Hessian when inline (BSM1 POD-TPWL-4 MPC: 13,360 nonzeros against the
/// economic MPC's 2,060 on the same model, 8.8 against 1.7 ms per evaluation; P62); lifted,
/// that curvature is the z's diagonal and the dense part moves into the Jacobian's rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrackedForm {
    /// Lifted on the horizons in MX graphs with state blocks (by default the dense POD-TPWL
    /// pieces of BSM1; any TPWL/POD-TPWL or sparse LTI horizon put in MX), inline elsewhere (the
    /// original plants' and the SX TPWL models' tracked outputs are single states; the NN's
    /// curvature is its own).
    #[default]
    Auto,
    Lifted,
    Inline,
}

impl TrackedForm {
    pub const NAMES: [&'static str; 3] = ["auto", "lifted", "inline"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(TrackedForm::Auto),
            "lifted" => Ok(TrackedForm::Lifted),
            "inline" => Ok(TrackedForm::Inline),
            other => bail!(
                "unknown tracked-output transcription '{other}' (expected one of: {})",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            TrackedForm::Auto => "auto",
            TrackedForm::Lifted => "lifted",
            TrackedForm::Inline => "inline",
        }
    }
}
