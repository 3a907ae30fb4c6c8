//! Surrogate models of the study behind one interface ([`Surrogate`]): TPWL and POD-TPWL
//! (continuous time, implementing the same [`models::Plant`] trait as the original plants),
//! the subspace-identified LTI model and the multi-step NN predictor (discrete time).
//!
//! Model names: `tpwl-S`, `pod-tpwl-S` (S linearisation points), `subspace`, `nn` (= `nn-swish`),
//! `nn-sigmoid`, `nn-swish`. Orders follow the study: POD 15 (alkylation) / 47 (BSM1), subspace
//! 2 / 48. POD-TPWL projects by Galerkin on alkylation (the study's) and by each point's
//! Lyapunov matrix on BSM1 ([`pod::PodProjection`], performance.md P52).
//!
//! Each BSM1 surrogate also exists with the influent as a measured input, named with the suffix
//! [`INFLUENT_SUFFIX`] (`tpwl-1-influent`, `subspace-influent`, ...): identified on the data of
//! [`crate::data::DataSpec::study_influent`] (a varying influent), TPWL and POD-TPWL linearised
//! in the influent too (B_w, D_w at every point), the subspace model and the NN with the
//! influent channels that vary in those data as extra inputs ([`InfluentInputs`]). A new name,
//! a new training set and so a new cache key: the constant-influent surrogates are untouched.
pub mod disturbance;
pub mod estimator;
pub mod kalman;
pub mod linalg;
pub mod linearize;
pub mod nn;
pub mod pod;
pub mod subspace;
pub mod tpwl;

use std::path::Path;

use anyhow::{bail, Context, Result};
use models::integrator::OdeOptions;
use models::simulate::{ConstantDisturbance, Simulator};
use models::DynPlant;
use serde::{Deserialize, Serialize};

use crate::data::DataSet;
use crate::io::{write_json, Provenance};
use nn::{Activation, NnPredictor, TrainOptions, Window};
use pod::{PodOrder, PodProjection, PodTpwl};
use subspace::SubspaceModel;
use tpwl::Tpwl;

/// A parsed model name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelSpec {
    Original,
    Tpwl(usize),
    PodTpwl(usize),
    Subspace,
    Nn(Activation),
}

/// The surrogate names `parse` accepts, for error messages.
pub const SURROGATE_NAMES: &str = "tpwl-<S>, pod-tpwl-<S> (S = number of linearisation points), subspace, nn, nn-sigmoid, nn-swish, each also with the suffix -influent (bsm1: the influent as an input)";
/// Every name `parse` accepts, for error messages.
pub const MODEL_NAMES: &str = "original, tpwl-<S>, pod-tpwl-<S> (S = number of linearisation points), subspace, nn, nn-sigmoid, nn-swish, each surrogate also with the suffix -influent (bsm1: the influent as an input)";

/// Suffix of the surrogates that take the BSM1 influent as a measured input.
pub const INFLUENT_SUFFIX: &str = "-influent";

/// Whether the model `name` is an influent-input surrogate ([`INFLUENT_SUFFIX`]).
pub fn influent_input(name: &str) -> bool {
    name.ends_with(INFLUENT_SUFFIX)
}

impl ModelSpec {
    /// The model family of a name; the [`INFLUENT_SUFFIX`] does not change it (the training
    /// data do).
    pub fn parse(name: &str) -> Result<Self> {
        match name.strip_suffix(INFLUENT_SUFFIX) {
            Some("original") => bail!(
                "model '{name}': the original model takes the influent already (as NLP parameters); use 'original'"
            ),
            Some(base) => Self::parse_base(base)
                .map_err(|e| anyhow::anyhow!("model '{name}': {e}")),
            None => Self::parse_base(name),
        }
    }

    fn parse_base(name: &str) -> Result<Self> {
        let points = |s: &str| -> Result<usize> {
            match s.parse::<usize>() {
                Ok(v) if (1..=50).contains(&v) => Ok(v),
                _ => {
                    bail!("model '{name}': the number of TPWL points must be an integer in 1..=50")
                }
            }
        };
        if name == "original" {
            Ok(ModelSpec::Original)
        } else if let Some(s) = name.strip_prefix("pod-tpwl-") {
            Ok(ModelSpec::PodTpwl(points(s)?))
        } else if let Some(s) = name.strip_prefix("tpwl-") {
            Ok(ModelSpec::Tpwl(points(s)?))
        } else if name == "subspace" {
            Ok(ModelSpec::Subspace)
        } else if name == "nn" || name == "nn-swish" {
            Ok(ModelSpec::Nn(Activation::Swish))
        } else if name == "nn-sigmoid" {
            Ok(ModelSpec::Nn(Activation::Sigmoid))
        } else if let Some(a) = name.strip_prefix("nn-") {
            bail!(
                "unknown activation '{a}' in model '{name}'; valid activations: {}",
                Activation::NAMES.join(", ")
            )
        } else {
            bail!("unknown model '{name}'; valid models: {MODEL_NAMES}")
        }
    }
}

/// The study's per-plant surrogate settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudySettings {
    pub pod_order: usize,
    pub subspace_order: usize,
    pub nn_window: Window,
    pub nn_hidden: Vec<usize>,
    pub nn_max_epochs: usize,
    /// The subspace identification choices (absent from the JSON, and so from the cache key,
    /// when PO-MOESP's defaults).
    #[serde(default, skip_serializing_if = "subspace::IdOptions::is_default")]
    pub subspace_id: subspace::IdOptions,
    /// The POD-TPWL projection (absent from the JSON, and so from the cache key, when
    /// Galerkin, the study's).
    #[serde(default, skip_serializing_if = "PodProjection::is_galerkin")]
    pub pod_projection: PodProjection,
    /// Which training states the TPWL point rule may take (absent from the JSON, and so from
    /// the cache key, when the distance rule, the study's).
    #[serde(default, skip_serializing_if = "tpwl::PointRule::is_distance")]
    pub tpwl_points: tpwl::PointRule,
}

impl StudySettings {
    pub fn for_plant(plant: &dyn DynPlant) -> Result<Self> {
        let (nu, ny) = (plant.nu(), plant.ny());
        match plant.name() {
            "alkylation" => Ok(StudySettings {
                pod_order: 15,
                subspace_order: 2,
                nn_window: Window {
                    n_past: 30,
                    n_future: 15,
                    nu,
                    ny,
                },
                nn_hidden: vec![10, 3],
                nn_max_epochs: 300,
                subspace_id: subspace::IdOptions::default(),
                pod_projection: PodProjection::Galerkin,
                tpwl_points: tpwl::PointRule::Distance,
            }),
            "bsm1" => Ok(StudySettings {
                pod_order: 47,
                subspace_order: 48,
                nn_window: Window {
                    n_past: 20,
                    n_future: 10,
                    nu,
                    ny,
                },
                nn_hidden: vec![40, 40],
                nn_max_epochs: 150,
                subspace_id: subspace::IdOptions::default(),
                // The Galerkin projection has unstable reduced points at order 47 on the
                // default and the varying-influent data (performance.md P50-P52).
                pod_projection: PodProjection::Lyapunov,
                // The distance rule takes a linearisation point with an unstable settler
                // Jacobian on the default data (eigenvalue 678 1/d; the full TPWL-4/5 diverge
                // in open loop); the stable rule reaches the paper's open-loop figures
                // (performance.md P56).
                tpwl_points: tpwl::PointRule::Stable,
            }),
            other => bail!("no study settings for plant '{other}'"),
        }
    }
}

/// Choices that replace the study's surrogate settings ([`StudySettings`]); `None` keeps the
/// study's value. Applied by [`StudySettings::with_options`], which checks each range.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SurrogateOptions {
    /// POD order of POD-TPWL, 1..=nx (nx = the plant's state dimension: 25 alkylation).
    pub pod_order: Option<usize>,
    /// State dimension of the subspace-identified model, 1..=nx.
    pub subspace_order: Option<usize>,
    /// Hidden layer sizes of the NN predictor: 1..=4 layers of 1..=512 neurons.
    pub nn_hidden: Option<Vec<usize>>,
    /// The POD-TPWL projection ([`PodProjection`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pod_projection: Option<PodProjection>,
    /// The TPWL point rule ([`tpwl::PointRule`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tpwl_points: Option<tpwl::PointRule>,
}

/// Most hidden layers and neurons per layer an NN predictor may have.
pub const NN_MAX_LAYERS: usize = 4;
pub const NN_MAX_WIDTH: usize = 512;

impl SurrogateOptions {
    /// Whether every setting is the study's.
    pub fn is_empty(&self) -> bool {
        *self == SurrogateOptions::default()
    }
}

impl StudySettings {
    /// The study's settings with the choices of `o`, each range-checked for `plant`; errors are
    /// one line naming the setting (`pod_order`, `subspace_order`, `nn_hidden`).
    pub fn with_options(mut self, plant: &dyn DynPlant, o: &SurrogateOptions) -> Result<Self> {
        let nx = plant.nx();
        let name = plant.name();
        if let Some(k) = o.pod_order {
            if !(1..=nx).contains(&k) {
                bail!("pod_order {k} is out of range for {name}: 1..={nx} (its state dimension)");
            }
            self.pod_order = k;
        }
        if let Some(n) = o.subspace_order {
            if !(1..=nx).contains(&n) {
                bail!(
                    "subspace_order {n} is out of range for {name}: 1..={nx} (its state dimension)"
                );
            }
            self.subspace_order = n;
        }
        if let Some(h) = &o.nn_hidden {
            if h.is_empty()
                || h.len() > NN_MAX_LAYERS
                || h.iter().any(|&w| !(1..=NN_MAX_WIDTH).contains(&w))
            {
                bail!(
                    "nn_hidden {h:?} is out of range: 1..={NN_MAX_LAYERS} hidden layers of 1..={NN_MAX_WIDTH} neurons"
                );
            }
            self.nn_hidden = h.clone();
        }
        if let Some(p) = o.pod_projection {
            self.pod_projection = p;
        }
        if let Some(r) = o.tpwl_points {
            self.tpwl_points = r;
        }
        Ok(self)
    }
}

/// The influent channels a discrete-time surrogate (subspace, NN) takes as inputs after the
/// plant's: the model's input is [u; d_c] with d_c = d at `channels`, sampled at the start of
/// each interval (d_k = d(t_k), as in the data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InfluentInputs {
    /// Indices into the plant's disturbance vector: the channels that vary in the training
    /// data (the others carry no information to identify from).
    pub channels: Vec<usize>,
    /// The plant's nominal disturbance (the constant influent), every channel.
    pub d_nominal: Vec<f64>,
}

impl InfluentInputs {
    /// The channels of `data.d` whose range exceeds 1e-9 of their magnitude.
    pub fn of(data: &DataSet, d_nominal: &[f64]) -> Result<Self> {
        if data.d.is_empty() {
            bail!("the data set has no disturbance rows to take influent inputs from");
        }
        let nd = data.d[0].len();
        let channels: Vec<usize> = (0..nd)
            .filter(|&j| {
                let (lo, hi) = data
                    .d
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |a, r| {
                        (a.0.min(r[j]), a.1.max(r[j]))
                    });
                hi - lo > 1e-9 * hi.abs().max(lo.abs()).max(1e-12)
            })
            .collect();
        if channels.is_empty() {
            bail!("the influent of the training data is constant: nothing to identify its effect from");
        }
        Ok(InfluentInputs {
            channels,
            d_nominal: d_nominal.to_vec(),
        })
    }

    /// d at the model's channels.
    pub fn select(&self, d: &[f64]) -> Vec<f64> {
        self.channels.iter().map(|&j| d[j]).collect()
    }

    /// The model's input [u; d_c].
    pub fn extend(&self, u: &[f64], d: &[f64]) -> Vec<f64> {
        let mut v = u.to_vec();
        v.extend(self.select(d));
        v
    }

    /// [u; d_c] at the nominal (constant) influent.
    pub fn extend_nominal(&self, u: &[f64]) -> Vec<f64> {
        self.extend(u, &self.d_nominal)
    }
}

/// The model inputs of `data` for a model with `inf`: [u_k; d_c,k] with the data's own
/// disturbance, the nominal influent when the data have none (constant influent); u_k without.
pub fn model_inputs(inf: Option<&InfluentInputs>, data: &DataSet) -> Vec<Vec<f64>> {
    match inf {
        None => data.u.clone(),
        Some(inf) => (0..data.len())
            .map(|k| match data.d.get(k) {
                Some(d) => inf.extend(&data.u[k], d),
                None => inf.extend_nominal(&data.u[k]),
            })
            .collect(),
    }
}

/// A discrete LTI surrogate with its name and sampling time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubspaceSurrogate {
    pub name: String,
    pub ts: f64,
    pub model: SubspaceModel,
    /// The influent as extra input channels (the `-influent` variant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub influent: Option<InfluentInputs>,
}

/// A multi-step NN surrogate with its name and sampling time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NnSurrogate {
    pub name: String,
    pub ts: f64,
    pub model: NnPredictor,
    /// The influent as extra input channels of the window (the `-influent` variant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub influent: Option<InfluentInputs>,
}

/// Every fitted surrogate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "snake_case")]
pub enum Surrogate {
    Tpwl(Tpwl),
    PodTpwl(PodTpwl),
    Subspace(SubspaceSurrogate),
    Nn(NnSurrogate),
}

/// What a surrogate file holds besides the model: where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateFile {
    pub schema: String,
    pub plant: String,
    pub model: String,
    pub training_data_hash: String,
    pub provenance: Provenance,
    pub fit_seconds: f64,
    pub surrogate: Surrogate,
}

pub const SURROGATE_SCHEMA: &str = "mpc-compare/surrogate/v1";

impl Surrogate {
    pub fn name(&self) -> &str {
        match self {
            Surrogate::Tpwl(m) => &m.name,
            Surrogate::PodTpwl(m) => &m.name,
            Surrogate::Subspace(m) => &m.name,
            Surrogate::Nn(m) => &m.name,
        }
    }

    /// State dimension (None for the NN, which has no state).
    pub fn order(&self) -> Option<usize> {
        match self {
            Surrogate::Tpwl(m) => Some(m.nx),
            Surrogate::PodTpwl(m) => Some(m.basis.order()),
            Surrogate::Subspace(m) => Some(m.model.lti.order()),
            Surrogate::Nn(_) => None,
        }
    }

    /// Whether the surrogate takes the influent as a measured input (TPWL, POD-TPWL: linearised
    /// in it; subspace, NN: [`InfluentInputs`]).
    pub fn takes_influent(&self) -> bool {
        match self {
            Surrogate::Tpwl(m) => m.nd > 0,
            Surrogate::PodTpwl(m) => m.nd > 0,
            Surrogate::Subspace(m) => m.influent.is_some(),
            Surrogate::Nn(m) => m.influent.is_some(),
        }
    }

    /// The influent channels of a discrete-time model's input (subspace, NN), if any.
    pub fn influent_inputs(&self) -> Option<&InfluentInputs> {
        match self {
            Surrogate::Subspace(m) => m.influent.as_ref(),
            Surrogate::Nn(m) => m.influent.as_ref(),
            _ => None,
        }
    }

    /// The model's input for the plant input `u0` at the nominal influent ([u0; d_c] for
    /// a discrete-time influent-input model, u0 otherwise).
    pub fn nominal_input(&self, u0: &[f64]) -> Vec<f64> {
        match self.influent_inputs() {
            Some(inf) => inf.extend_nominal(u0),
            None => u0.to_vec(),
        }
    }

    /// The model's estimator: the full state (TPWL), the POD projection (POD-TPWL), the
    /// steady-state Kalman filter (subspace) or the past window (NN; before the start the plant
    /// is taken to have been at rest with input `u0` and output `y0`, at the nominal influent).
    pub fn estimator(&self, u0: &[f64], y0: &[f64]) -> Result<Box<dyn estimator::Estimator>> {
        Ok(match self {
            Surrogate::Tpwl(_) => Box::new(estimator::FullState),
            Surrogate::PodTpwl(m) => Box::new(m.basis.clone()),
            Surrogate::Subspace(m) => Box::new(kalman::SteadyKalmanFilter::new(&m.model)?),
            Surrogate::Nn(m) => Box::new(estimator::PastWindow::new(
                m.model.window.n_past,
                self.nominal_input(u0),
                y0.to_vec(),
            )),
        })
    }

    /// The initial guess of the model's state for the state `x_s` of the plant (the first, cold
    /// solve): x_s itself (TPWL), its POD projection, the LTI model's origin (its nominal
    /// steady state), nothing for the NN.
    pub fn state_guess(&self, x_s: &[f64]) -> Vec<f64> {
        match self {
            Surrogate::Tpwl(_) => x_s.to_vec(),
            Surrogate::PodTpwl(m) => m.basis.project(x_s),
            Surrogate::Subspace(m) => vec![0.0; m.model.lti.order()],
            Surrogate::Nn(_) => vec![],
        }
    }

    /// Fit the named model on the training data with the given surrogate settings (the
    /// study's: [`StudySettings::for_plant`]).
    pub fn fit(
        plant: &dyn DynPlant,
        data: &DataSet,
        spec: &ModelSpec,
        settings: &StudySettings,
        mut progress: impl FnMut(&str),
    ) -> Result<Self> {
        data.validate(plant)?;
        let influent = if data.d.is_empty() {
            None
        } else {
            Some(InfluentInputs::of(data, &plant.nominal().d)?)
        };
        let suffix = if influent.is_some() {
            INFLUENT_SUFFIX
        } else {
            ""
        };
        match spec {
            ModelSpec::Original => {
                bail!("'original' is the plant itself; there is nothing to identify")
            }
            ModelSpec::Tpwl(s) => Ok(Surrogate::Tpwl(Tpwl::fit_with(
                plant,
                data,
                *s,
                settings.tpwl_points,
            )?)),
            ModelSpec::PodTpwl(s) => {
                let t = Tpwl::fit_with(plant, data, *s, settings.tpwl_points)?;
                Ok(Surrogate::PodTpwl(PodTpwl::fit_with(
                    &t,
                    data,
                    PodOrder::Fixed(settings.pod_order.min(plant.nx())),
                    settings.pod_projection,
                )?))
            }
            ModelSpec::Subspace => {
                let op = plant.nominal();
                let y_ref = plant.output_f64(&op.x, &op.u, &op.d)?;
                let u_ref = match &influent {
                    Some(inf) => inf.extend_nominal(&op.u),
                    None => op.u.clone(),
                };
                let model = SubspaceModel::fit_with(
                    &model_inputs(influent.as_ref(), data),
                    &data.y,
                    &u_ref,
                    &y_ref,
                    Some(settings.subspace_order),
                    None,
                    &settings.subspace_id,
                )?;
                Ok(Surrogate::Subspace(SubspaceSurrogate {
                    name: format!("subspace{suffix}"),
                    ts: data.spec.ts,
                    model,
                    influent,
                }))
            }
            ModelSpec::Nn(act) => {
                let opts = TrainOptions {
                    hidden: settings.nn_hidden.clone(),
                    activation: *act,
                    seed: data.spec.seed.wrapping_mul(1000) + 7,
                    max_epochs: settings.nn_max_epochs,
                    batch: 64,
                    learning_rate: 1e-3,
                    patience: 25,
                    holdout: 0.2,
                };
                let window = Window {
                    nu: plant.nu() + influent.as_ref().map_or(0, |i| i.channels.len()),
                    ..settings.nn_window
                };
                let model = NnPredictor::train(
                    &model_inputs(influent.as_ref(), data),
                    &data.y,
                    window,
                    &opts,
                    |e, hold, best| {
                        progress(&format!("epoch {e}: hold-out {hold:.3e} (best {best:.3e})"))
                    },
                )?;
                let name = match act {
                    Activation::Swish => "nn",
                    Activation::Sigmoid => "nn-sigmoid",
                };
                Ok(Surrogate::Nn(NnSurrogate {
                    name: format!("{name}{suffix}"),
                    ts: data.spec.ts,
                    model,
                    influent,
                }))
            }
        }
    }

    /// Open-loop prediction of the outputs over a data set's input signal, from its first
    /// state (TPWL: the state; POD-TPWL: its projection; subspace: x = 0, the nominal steady
    /// state the data start from; NN: the first N_past measured samples, then its own
    /// predictions). Returns one output row per sample that the model predicts.
    ///
    /// An influent-input model predicts with the data's influent (the nominal one for data on
    /// the constant influent); a model without influent inputs predicts with the constant
    /// influent whatever the data's (blind).
    pub fn predict_open_loop(&self, data: &DataSet) -> Result<Vec<Vec<f64>>> {
        match self {
            Surrogate::Tpwl(m) => simulate_continuous(m, data.x[0].clone(), data),
            Surrogate::PodTpwl(m) => simulate_continuous(m, m.basis.project(&data.x[0]), data),
            Surrogate::Subspace(m) => {
                if data.spec.start != "nominal" {
                    bail!(
                        "the subspace model starts at the nominal steady state; data start '{}'",
                        data.spec.start
                    );
                }
                Ok(m.model.simulate(
                    &vec![0.0; m.model.lti.order()],
                    &model_inputs(m.influent.as_ref(), data),
                ))
            }
            Surrogate::Nn(m) => Ok(m
                .model
                .rollout(&model_inputs(m.influent.as_ref(), data), &data.y)),
        }
    }

    pub fn save(
        &self,
        path: &Path,
        plant: &dyn DynPlant,
        data: &DataSet,
        fit_seconds: f64,
    ) -> Result<()> {
        let file = SurrogateFile {
            schema: SURROGATE_SCHEMA.into(),
            plant: plant.name().into(),
            model: self.name().into(),
            training_data_hash: data.spec.hash(),
            provenance: Provenance::collect_without_time(),
            fit_seconds,
            surrogate: self.clone(),
        };
        write_json(path, &file)
    }

    /// Load a surrogate file, checking the schema and that it belongs to `plant`.
    pub fn load(path: &Path, plant: &dyn DynPlant) -> Result<SurrogateFile> {
        let value = crate::io::read_json(path, "surrogate")?;
        if value.get("schema").and_then(|s| s.as_str()) != Some(SURROGATE_SCHEMA) {
            bail!(
                "{}: not an mpc-compare surrogate file (expected schema {SURROGATE_SCHEMA})",
                path.display()
            );
        }
        let file: SurrogateFile = serde_json::from_value(value)
            .map_err(|e| anyhow::anyhow!("{}: malformed surrogate: {e}", path.display()))?;
        if file.plant != plant.name() {
            bail!(
                "{}: surrogate '{}' was fitted on plant '{}', not '{}'",
                path.display(),
                file.model,
                file.plant,
                plant.name()
            );
        }
        Ok(file)
    }
}

fn simulate_continuous(
    model: &dyn DynPlant,
    z0: Vec<f64>,
    data: &DataSet,
) -> Result<Vec<Vec<f64>>> {
    let mut sim = Simulator::new(model, OdeOptions::default())?;
    // The model's disturbance: none (nd = 0), the data's own influent or the nominal one.
    let dist: Box<dyn models::simulate::Disturbance> = match data.spec.own_disturbance()? {
        Some(own) if model.nd() > 0 => Box::new(own),
        _ => Box::new(ConstantDisturbance(model.nominal().d)),
    };
    let mut z = z0;
    let mut out = Vec::with_capacity(data.len());
    for k in 0..data.len() {
        let t0 = k as f64 * data.spec.ts;
        out.push(model.output_f64(&z, &data.u[k], &dist.at(t0))?);
        if k + 1 < data.len() {
            sim.advance(&mut z, &data.u[k], t0, t0 + data.spec.ts, dist.as_ref())
                .with_context(|| format!("{} open loop at sample {k}", model.name()))?;
        }
    }
    Ok(out)
}
