//! Sweeps: a grid of closed loops (`mpc-compare solve` runs) over the study's open choices,
//! planned from a spec file into a manifest of run units, run by worker processes
//! ([`run`]) and collected into one table and trade-off figures ([`collect`]).
//!
//! # The sweep file
//!
//! TOML (`.toml`) or JSON (`.json`) with three parts:
//!
//! ```toml
//! name = "alkylation-tpwl-points"          # optional, recorded in the manifest
//!
//! [axes]                                   # every key a non-empty list of values
//! plant = ["alkylation"]
//! model = ["original", "tpwl", "pod-tpwl"] # families "tpwl"/"pod-tpwl" take tpwl_points
//! tpwl_points = [1, 2, 3]
//! controller = ["mpc", "empc"]
//!
//! [fixed]                                  # every key a single value
//! steps = 5
//! horizon = 15
//!
//! [[exclude]]                              # optional: drop units matching every key
//! model = "original"
//! controller = "empc"
//! ```
//!
//! A setting is either an axis or fixed, not both. The settings (the same keys in both parts):
//!
//! | key | values | default |
//! |---|---|---|
//! | `plant` | `alkylation`, `bsm1` | required |
//! | `model` | `original`, `tpwl-<S>`, `pod-tpwl-<S>`, `subspace`, `nn`, `nn-sigmoid`, `nn-swish`, or the families `tpwl`, `pod-tpwl` (combined with `tpwl_points`) | `original` |
//! | `tpwl_points` | integer 1..=50, the number of TPWL linearisation points of the families | - |
//! | `controller` | `mpc`, `empc` | required |
//! | `horizon` | integer >= 1 | the study's (15 / 10) |
//! | `steps` | integer >= 1, closed-loop steps | the study's (20 / 48) |
//! | `degree` | Radau collocation degree 1..=4 | the study's (2 / 1) |
//! | `max_iter` | IPOPT iteration limit >= 1 | IPOPT's |
//! | `warm` | `full`, `primal`, `off` | `full` |
//! | `ipopt` | list of `KEY=VALUE` IPOPT/CasADi options (as an axis: a list of such lists) | `[]` |
//! | `backend` | `casadi`, `ipopt-debian` | `casadi` |
//! | `data_seed` | seed of the training data's excitation signal, >= 1 and not 2 (the validation signal's); surrogates only | 1 |
//! | `pod_order` | POD order of `pod-tpwl` models, 1..=nx (alkylation 25, BSM1 145) | the study's (15 / 47) |
//! | `subspace_order` | state dimension of the `subspace` model, 1..=nx | the study's (2 / 48) |
//! | `nn_hidden` | hidden layer sizes of the NN models, e.g. `[10, 3]` (1..=4 layers of 1..=512) | the study's (`[10, 3]` / `[40, 40]`) |
//! | `solver` | the per-step method: `ipopt`, `fatrop`, `qp` (subspace only), `rti` | `ipopt` |
//! | `estimator` | `none`, `output-disturbance` (with `ipopt` or `qp`) | `none` |
//!
//! The surrogate settings apply to the models that use them only: a unit of another model
//! records `null` for them (the original model also for `data_seed`), so, as with
//! `tpwl_points`, an axis over them multiplies only the units of those models. They reach
//! `solve` as `--data-seed`, `--pod-order`, `--subspace-order`, `--nn-hidden` and enter the
//! surrogate cache key ([`crate::surrogate::SurrogateOptions`]); the study's values give the
//! study's surrogates and cache files.
//!
//! `solver` and `estimator` reach `solve` as `--solver` and `--estimator`. A unit at their
//! defaults records no value for them (`null`), so it has the hash it had before these settings
//! existed and `solver = "ipopt"` names the same unit as no `solver` at all. Combinations that
//! `solve` refuses are rejected when planning, naming the axis: `qp` on a model other than
//! `subspace`, `max_iter`, `ipopt` or `backend = "ipopt-debian"` with a
//! solver other than IPOPT, `output-disturbance` with `fatrop` or `rti`; drop such
//! combinations with an `[[exclude]]` entry. The loss of a unit is measured against the
//! original model's unit with the same settings and the reference solver IPOPT.
//!
//! An optional `[slurm]` table sets the resources of `sweep run --executor slurm`
//! (`partition`, `time`, `cpus_per_task`, `mem`, `chunk` = units per array task; see
//! [`slurm::SlurmOptions`]); the flags of `sweep run` override it.
//!
//! # Expansion and validation
//!
//! The units are the Cartesian product of the axes (axes in key order, the last key varying
//! fastest), with the fixed settings added; `tpwl_points` applies to the families only, so a
//! unit of another model drops it and equal units are merged. Units matching an `exclude`
//! entry are dropped. Before anything runs, a spec is rejected (one line naming the axis) for:
//! an unknown key, an empty axis, a value of the wrong type or out of range, an unknown plant,
//! model or controller, a family without `tpwl_points` or `tpwl_points` without a family, a
//! surrogate setting that no model of the sweep uses (`pod_order` without a POD-TPWL model,
//! ...), a surrogate setting out of its range for the plant, and a spec that expands to zero
//! units.
//!
//! # The manifest
//!
//! `DIR/manifest.json` (schema [`MANIFEST_SCHEMA`]) lists the units, each with its full
//! settings (defaults resolved) and the content hash of those settings ([`UnitSettings::hash`]);
//! a unit's result is `DIR/units/<hash>.json` (a `solve --out` file), its log
//! `DIR/logs/<hash>.log`, and the data and surrogates of all units are cached in `DIR/cache`.
//! `--executor slurm` adds `DIR/slurm/` (the job-array scripts, the task logs and
//! `jobs.json`, the submissions); `sweep status` reads all of these.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::nlp::backend::Method;
use crate::surrogate::disturbance::EstimatorKind;
use crate::surrogate::{ModelSpec, StudySettings, SurrogateOptions};

pub mod collect;
pub mod run;
pub mod slurm;
pub mod status;

/// Schema tag of `manifest.json`.
pub const MANIFEST_SCHEMA: &str = "mpc-compare/sweep-manifest/1";

/// The keys a sweep file may set.
pub const KEYS: &[&str] = &[
    "plant",
    "model",
    "tpwl_points",
    "controller",
    "horizon",
    "steps",
    "degree",
    "max_iter",
    "warm",
    "ipopt",
    "backend",
    "data_seed",
    "pod_order",
    "subspace_order",
    "nn_hidden",
    "solver",
    "estimator",
];

/// The model families that take `tpwl_points`.
const FAMILIES: &[&str] = &["tpwl", "pod-tpwl"];

/// A sweep file as read.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub axes: BTreeMap<String, Value>,
    #[serde(default)]
    pub fixed: BTreeMap<String, Value>,
    #[serde(default)]
    pub exclude: Vec<BTreeMap<String, Value>>,
    /// Resources of `--executor slurm` (flags of `sweep run` override them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm: Option<slurm::SlurmOptions>,
}

/// The full settings of one closed loop, defaults resolved.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct UnitSettings {
    pub plant: String,
    pub model: String,
    pub controller: String,
    pub horizon: usize,
    pub steps: usize,
    /// `None`: the study's degree for the plant.
    pub degree: Option<usize>,
    /// `None`: IPOPT's default limit.
    pub max_iter: Option<u32>,
    pub warm: String,
    pub ipopt: Vec<String>,
    pub backend: String,
    /// Seed of the training data; `None` for the original model (it uses no data).
    pub data_seed: Option<u64>,
    /// POD order; `None` unless the model is a POD-TPWL one.
    pub pod_order: Option<usize>,
    /// Subspace model order; `None` unless the model is `subspace`.
    pub subspace_order: Option<usize>,
    /// NN hidden layer sizes; `None` unless the model is an NN.
    pub nn_hidden: Option<Vec<usize>>,
    /// The per-step method; `None`: IPOPT (not serialized, so the hash of a unit at the
    /// default is the hash it had before the setting existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
    /// The state estimator; `None`: `none` (not serialized, as `solver`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<String>,
}

impl UnitSettings {
    /// Content hash of the settings and the surrogate fit version: 16 hex digits of SHA-256
    /// over their JSON text.
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let text = serde_json::to_string(&(self, crate::pipeline::FIT_VERSION))
            .expect("settings serialize");
        Sha256::digest(text.as_bytes())
            .iter()
            .take(8)
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    /// The `mpc-compare` arguments that run this unit, writing its result to `out` and
    /// caching data and surrogates in `cache`.
    pub fn solve_args(&self, out: &Path, cache: &Path) -> Vec<String> {
        let mut flags: Vec<(&str, String)> = vec![
            ("--plant", self.plant.clone()),
            ("--model", self.model.clone()),
            ("--controller", self.controller.clone()),
            ("--steps", self.steps.to_string()),
            ("--horizon", self.horizon.to_string()),
            ("--warm", self.warm.clone()),
            ("--backend", self.backend.clone()),
        ];
        flags.extend(self.degree.map(|d| ("--degree", d.to_string())));
        flags.extend(self.max_iter.map(|m| ("--max-iter", m.to_string())));
        flags.extend(self.ipopt.iter().map(|kv| ("--ipopt", kv.clone())));
        flags.extend(self.data_seed.map(|v| ("--data-seed", v.to_string())));
        flags.extend(self.pod_order.map(|v| ("--pod-order", v.to_string())));
        flags.extend(
            self.subspace_order
                .map(|v| ("--subspace-order", v.to_string())),
        );
        flags.extend(self.nn_hidden.as_ref().map(|h| {
            let h: Vec<String> = h.iter().map(|v| v.to_string()).collect();
            ("--nn-hidden", h.join(","))
        }));
        flags.extend(self.solver.as_ref().map(|v| ("--solver", v.clone())));
        flags.extend(self.estimator.as_ref().map(|v| ("--estimator", v.clone())));
        flags.push(("--out-dir", cache.display().to_string()));
        flags.push(("--out", out.display().to_string()));
        let mut a = vec!["solve".to_string()];
        for (flag, value) in flags {
            a.extend([flag.to_string(), value]);
        }
        a
    }

    /// The value of setting `key` as shown in tables and matched by `exclude` (`solver` and
    /// `estimator` with their defaults filled in).
    pub fn value(&self, key: &str) -> Value {
        match key {
            "solver" => Value::String(self.solver_name().into()),
            "estimator" => Value::String(self.estimator_name().into()),
            _ => serde_json::to_value(self)
                .ok()
                .and_then(|v| v.get(key).cloned())
                .unwrap_or(Value::Null),
        }
    }

    /// The per-step method's name (`ipopt` by default).
    pub fn solver_name(&self) -> &str {
        self.solver.as_deref().unwrap_or(Method::Ipopt.name())
    }

    /// The estimator's name (`none` by default).
    pub fn estimator_name(&self) -> &str {
        self.estimator
            .as_deref()
            .unwrap_or(EstimatorKind::None.name())
    }
}

/// One unit of a manifest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Unit {
    pub hash: String,
    pub settings: UnitSettings,
}

/// `DIR/manifest.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub schema: String,
    pub name: Option<String>,
    pub spec: SweepSpec,
    pub units: Vec<Unit>,
}

/// Where a unit's files are.
pub fn result_path(dir: &Path, hash: &str) -> PathBuf {
    dir.join("units").join(format!("{hash}.json"))
}
pub fn log_path(dir: &Path, hash: &str) -> PathBuf {
    dir.join("logs").join(format!("{hash}.log"))
}
pub fn cache_dir(dir: &Path) -> PathBuf {
    dir.join("cache")
}
pub fn manifest_path(dir: &Path) -> PathBuf {
    dir.join("manifest.json")
}

impl SweepSpec {
    /// Read a sweep file (`.toml` or `.json`); errors name the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read sweep file {}", path.display()))?;
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        match ext {
            "toml" => Self::from_toml(&text)
                .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), one_line(&e))),
            "json" => serde_json::from_str(&text).map_err(|e| {
                anyhow::anyhow!(
                    "{}: line {} column {}: {e}",
                    path.display(),
                    e.line(),
                    e.column()
                )
            }),
            _ => bail!(
                "sweep file {}: use a .toml or .json file name",
                path.display()
            ),
        }
    }

    /// Parse TOML text.
    pub fn from_toml(text: &str) -> Result<Self> {
        let v: toml::Value = toml::from_str(text)?;
        let json = serde_json::to_value(v)?;
        Ok(serde_json::from_value(json)?)
    }

    /// Validate and expand into units (see the module documentation).
    pub fn expand(&self) -> Result<Vec<Unit>> {
        for (part, map) in [("axis", &self.axes), ("fixed setting", &self.fixed)] {
            for k in map.keys() {
                if !KEYS.contains(&k.as_str()) {
                    bail!("unknown {part} '{k}'; valid settings: {}", KEYS.join(", "));
                }
            }
        }
        for k in self.axes.keys() {
            if self.fixed.contains_key(k) {
                bail!("axis '{k}' is also a fixed setting; give it in one place");
            }
        }
        // Every axis a non-empty list of valid values.
        let mut axes: Vec<(&str, Vec<Value>)> = Vec::new();
        for (k, v) in &self.axes {
            let Value::Array(values) = v else {
                bail!("axis '{k}': expected a list of values, got {v}");
            };
            if values.is_empty() {
                bail!("axis '{k}' is empty");
            }
            for x in values {
                check_value(k, x).map_err(|e| anyhow::anyhow!("axis '{k}': {e}"))?;
            }
            axes.push((k.as_str(), values.clone()));
        }
        for (k, x) in &self.fixed {
            check_value(k, x).map_err(|e| anyhow::anyhow!("fixed setting '{k}': {e}"))?;
        }
        for (i, ex) in self.exclude.iter().enumerate() {
            for k in ex.keys() {
                if !KEYS.contains(&k.as_str()) {
                    bail!(
                        "exclude entry {}: unknown setting '{k}'; valid settings: {}",
                        i + 1,
                        KEYS.join(", ")
                    );
                }
            }
        }
        for required in ["plant", "controller"] {
            if !self.axes.contains_key(required) && !self.fixed.contains_key(required) {
                bail!("the sweep sets no '{required}' (give it as an axis or a fixed setting)");
            }
        }
        // Families and tpwl_points must come together.
        let models: Vec<String> = self
            .axes
            .get("model")
            .or(self.fixed.get("model"))
            .map(|v| match v {
                Value::Array(a) => a
                    .iter()
                    .filter_map(|x| x.as_str())
                    .map(String::from)
                    .collect(),
                Value::String(s) => vec![s.clone()],
                _ => vec![],
            })
            .unwrap_or_else(|| vec!["original".into()]);
        let has_points =
            self.axes.contains_key("tpwl_points") || self.fixed.contains_key("tpwl_points");
        let has_family = models.iter().any(|m| FAMILIES.contains(&m.as_str()));
        if has_family && !has_points {
            bail!("axis 'model': the families tpwl and pod-tpwl need the setting 'tpwl_points'");
        }
        if has_points && !has_family {
            bail!("axis 'tpwl_points': no model of the sweep takes TPWL points (use the model families tpwl or pod-tpwl)");
        }
        let given = |k: &str| self.axes.contains_key(k) || self.fixed.contains_key(k);
        let any_model = |f: &dyn Fn(&str) -> bool| models.iter().any(|m| f(m));
        for (key, applies, which) in [
            (
                "pod_order",
                any_model(&|m| m == "pod-tpwl" || m.starts_with("pod-tpwl-")),
                "POD-TPWL (pod-tpwl)",
            ),
            (
                "subspace_order",
                any_model(&|m| m == "subspace"),
                "the subspace model",
            ),
            ("nn_hidden", any_model(&|m| m.starts_with("nn")), "an NN"),
            (
                "data_seed",
                any_model(&|m| m != "original"),
                "a surrogate (the original model uses no data)",
            ),
        ] {
            if given(key) && !applies {
                bail!("axis '{key}': no model of the sweep takes it (it applies to {which})");
            }
        }
        // Cartesian product.
        let mut combos: Vec<BTreeMap<&str, Value>> = vec![self
            .fixed
            .iter()
            .map(|(k, v)| (k.as_str(), v.clone()))
            .collect()];
        for (k, values) in &axes {
            let mut next = Vec::with_capacity(combos.len() * values.len());
            for c in &combos {
                for v in values {
                    let mut c = c.clone();
                    c.insert(k, v.clone());
                    next.push(c);
                }
            }
            combos = next;
        }
        let mut units = Vec::new();
        let mut seen = BTreeSet::new();
        for c in combos {
            let s = resolve(&c, &self.axes)?;
            let excluded = self
                .exclude
                .iter()
                .any(|ex| ex.iter().all(|(k, v)| excl_matches(&s, &c, k, v)));
            if excluded {
                continue;
            }
            check_combination(&s, &c, &self.axes)?;
            let hash = s.hash();
            if seen.insert(hash.clone()) {
                units.push(Unit { hash, settings: s });
            }
        }
        if units.is_empty() {
            bail!("the sweep expands to zero units (every combination is excluded)");
        }
        Ok(units)
    }

    /// Expand and write `DIR/manifest.json`; returns the manifest.
    pub fn plan(&self, dir: &Path) -> Result<Manifest> {
        let units = self.expand()?;
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create sweep directory {}", dir.display()))?;
        let m = Manifest {
            schema: MANIFEST_SCHEMA.into(),
            name: self.name.clone(),
            spec: self.clone(),
            units,
        };
        crate::io::write_json(&manifest_path(dir), &m)?;
        Ok(m)
    }
}

impl Manifest {
    /// Read `DIR/manifest.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = manifest_path(dir);
        if !path.exists() {
            bail!(
                "{} has no manifest.json; run `mpc-compare sweep plan SPEC --out {}` first",
                dir.display(),
                dir.display()
            );
        }
        let v = crate::io::read_json(&path, "sweep manifest")?;
        let m: Manifest = serde_json::from_value(v)
            .with_context(|| format!("{}: not a sweep manifest", path.display()))?;
        if m.schema != MANIFEST_SCHEMA {
            bail!(
                "{}: schema '{}', expected '{MANIFEST_SCHEMA}'",
                path.display(),
                m.schema
            );
        }
        Ok(m)
    }
}

/// Whether an exclude entry's `key = v` matches the unit: the resolved setting, or for
/// `model`, also the family name given in the combination.
fn excl_matches(s: &UnitSettings, combo: &BTreeMap<&str, Value>, key: &str, v: &Value) -> bool {
    &s.value(key) == v || combo.get(key) == Some(v)
}

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

fn as_count(v: &Value, min: u64, max: u64) -> Result<u64> {
    match v.as_u64() {
        Some(n) if (min..=max).contains(&n) => Ok(n),
        Some(n) => bail!("value {n} out of range {min}..={max}"),
        None => bail!("expected an integer in {min}..={max}, got {v}"),
    }
}

fn as_str(v: &Value) -> Result<&str> {
    v.as_str()
        .with_context(|| format!("expected a string, got {v}"))
}

fn one_of(v: &Value, valid: &[&str]) -> Result<()> {
    let s = as_str(v)?;
    if !valid.contains(&s) {
        bail!("unknown value '{s}'; valid: {}", valid.join(", "));
    }
    Ok(())
}

fn ipopt_list(v: &Value) -> Result<Vec<String>> {
    let Value::Array(a) = v else {
        bail!("expected a list of KEY=VALUE strings, got {v}");
    };
    a.iter()
        .map(|x| {
            let s = as_str(x)?;
            if !s.contains('=') || s.starts_with('=') {
                bail!("'{s}': expected KEY=VALUE");
            }
            Ok(s.to_string())
        })
        .collect()
}

/// Check one value of setting `key` on its own (the plant-dependent checks are in [`resolve`]).
fn check_value(key: &str, v: &Value) -> Result<()> {
    match key {
        "plant" => {
            models::plant_by_name(as_str(v)?)?;
        }
        "model" => {
            let s = as_str(v)?;
            if !FAMILIES.contains(&s) {
                ModelSpec::parse(s)?;
            }
        }
        "tpwl_points" => {
            as_count(v, 1, 50)?;
        }
        "controller" => one_of(v, &crate::nlp::controller::Objective::NAMES)?,
        "horizon" | "steps" => {
            as_count(v, 1, 100_000)?;
        }
        "degree" => {
            as_count(v, 1, 4)?;
        }
        "max_iter" => {
            as_count(v, 1, u32::MAX as u64)?;
        }
        "warm" => one_of(v, &["full", "primal", "off"])?,
        "ipopt" => {
            ipopt_list(v)?;
        }
        "backend" => one_of(v, &["casadi", "ipopt-debian"])?,
        "solver" => one_of(v, &Method::NAMES)?,
        "estimator" => one_of(v, &EstimatorKind::NAMES)?,
        "data_seed" | "pod_order" | "subspace_order" => {
            as_count(v, 0, u64::MAX)?;
        }
        "nn_hidden" => {
            let ok = v.as_array().is_some_and(|a| {
                !a.is_empty() && a.iter().all(|x| x.as_u64().is_some_and(|n| n >= 1))
            });
            if !ok {
                bail!("expected a non-empty list of positive layer sizes, got {v}");
            }
        }
        _ => unreachable!("keys are checked before values"),
    }
    Ok(())
}

/// The full settings of one combination of values (each already checked); `axes` names the
/// keys that are axes (for the errors).
fn resolve(c: &BTreeMap<&str, Value>, axes: &BTreeMap<String, Value>) -> Result<UnitSettings> {
    let get_str = |k: &str, default: &str| -> String {
        c.get(k)
            .and_then(|v| v.as_str())
            .unwrap_or(default)
            .to_string()
    };
    let get_u = |k: &str| c.get(k).and_then(|v| v.as_u64());
    let name = |k: &str| {
        if axes.contains_key(k) {
            format!("axis '{k}'")
        } else {
            format!("fixed setting '{k}'")
        }
    };
    let plant_name = get_str("plant", "");
    let plant = models::plant_by_name(&plant_name)?;
    let (_, study_horizon, study_steps) = crate::study::timing(plant.name())?;
    let study = StudySettings::for_plant(plant.as_ref())?;
    let mut model = get_str("model", "original");
    if FAMILIES.contains(&model.as_str()) {
        let n = get_u("tpwl_points").expect("checked: families come with tpwl_points");
        model = format!("{model}-{n}");
    }
    let spec = ModelSpec::parse(&model)?;
    // Each surrogate setting for the models it applies to, the study's value by default,
    // range-checked for the plant.
    let options = SurrogateOptions {
        pod_order: get_u("pod_order").map(|v| v as usize),
        subspace_order: get_u("subspace_order").map(|v| v as usize),
        nn_hidden: c
            .get("nn_hidden")
            .and_then(|v| serde_json::from_value::<Vec<usize>>(v.clone()).ok()),
        pod_projection: None,
        tpwl_points: None,
    };
    let settings = study
        .clone()
        .with_options(plant.as_ref(), &options)
        .map_err(|e| {
            let key = ["pod_order", "subspace_order", "nn_hidden"]
                .into_iter()
                .find(|k| e.to_string().starts_with(k))
                .unwrap_or("model");
            anyhow::anyhow!("{}: {e}", name(key))
        })?;
    let data_seed = match get_u("data_seed") {
        Some(seed) => {
            crate::pipeline::training_spec(plant.as_ref(), seed)
                .map_err(|e| anyhow::anyhow!("{}: {e}", name("data_seed")))?;
            seed
        }
        None => crate::pipeline::STUDY_DATA_SEED,
    };
    let surrogate = spec != ModelSpec::Original;
    let method = Method::parse(&get_str("solver", Method::Ipopt.name()))?;
    let estimator = EstimatorKind::parse(&get_str("estimator", EstimatorKind::None.name()))?;
    Ok(UnitSettings {
        plant: plant.name().to_string(),
        model,
        controller: get_str("controller", ""),
        horizon: get_u("horizon")
            .map(|v| v as usize)
            .unwrap_or(study_horizon),
        steps: get_u("steps").map(|v| v as usize).unwrap_or(study_steps),
        degree: get_u("degree").map(|v| v as usize),
        max_iter: get_u("max_iter").map(|v| v as u32),
        warm: get_str("warm", "full"),
        ipopt: c
            .get("ipopt")
            .map(ipopt_list)
            .transpose()?
            .unwrap_or_default(),
        backend: get_str("backend", "casadi"),
        data_seed: surrogate.then_some(data_seed),
        pod_order: matches!(spec, ModelSpec::PodTpwl(_)).then_some(settings.pod_order),
        subspace_order: (spec == ModelSpec::Subspace).then_some(settings.subspace_order),
        nn_hidden: matches!(spec, ModelSpec::Nn(_)).then(|| settings.nn_hidden.clone()),
        solver: (method != Method::Ipopt).then(|| method.name().to_string()),
        estimator: (estimator != EstimatorKind::None).then(|| estimator.name().to_string()),
    })
}

/// The solver and estimator combinations `solve` refuses, rejected when planning naming the
/// axis (after the `exclude` entries have dropped theirs).
fn check_combination(
    s: &UnitSettings,
    c: &BTreeMap<&str, Value>,
    axes: &BTreeMap<String, Value>,
) -> Result<()> {
    let name = |k: &str| {
        if axes.contains_key(k) {
            format!("axis '{k}'")
        } else {
            format!("fixed setting '{k}'")
        }
    };
    let method = Method::parse(s.solver_name())?;
    method.check_model(&s.model).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e}; drop the combination with an [[exclude]] entry",
            name("solver")
        )
    })?;
    if method != Method::Ipopt {
        for (key, given) in [
            ("max_iter", c.contains_key("max_iter")),
            ("ipopt", c.contains_key("ipopt")),
            ("backend", s.backend != "casadi"),
        ] {
            if given {
                bail!(
                    "{}: '{key}' applies to the solver ipopt only, not {}",
                    name(key),
                    method.name()
                );
            }
        }
    }
    if s.estimator_name() == EstimatorKind::OutputDisturbance.name()
        && !method.takes_output_disturbance()
    {
        bail!(
            "{}: output-disturbance works with the solver ipopt or qp, not {}; drop the \
             combination with an [[exclude]] entry",
            name("estimator"),
            method.name()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> SweepSpec {
        SweepSpec::from_toml(text).unwrap()
    }

    /// 1 plant x (original + 2 families x 3 points) x 2 controllers = 14 units, counted by hand.
    #[test]
    fn expands_families_with_points() {
        let s = spec(
            r#"
            [axes]
            plant = ["alkylation"]
            model = ["original", "tpwl", "pod-tpwl"]
            tpwl_points = [1, 2, 3]
            controller = ["mpc", "empc"]
            [fixed]
            steps = 3
            "#,
        );
        let units = s.expand().unwrap();
        assert_eq!(units.len(), 14);
        assert!(units
            .iter()
            .all(|u| u.settings.steps == 3 && u.settings.horizon == 15));
        assert!(units.iter().any(|u| u.settings.model == "pod-tpwl-3"));
        let hashes: BTreeSet<_> = units.iter().map(|u| &u.hash).collect();
        assert_eq!(hashes.len(), 14);
    }

    /// The shipped example: (original + 6 tpwl + 6 pod-tpwl + subspace) x 2 controllers = 28.
    #[test]
    fn shipped_example_plans_28_units() {
        let s = SweepSpec::load(Path::new("examples/sweep_alkylation_tpwl.toml")).unwrap();
        let units = s.expand().unwrap();
        assert_eq!(units.len(), 28);
        assert_eq!(
            units
                .iter()
                .filter(|u| u.settings.model.starts_with("pod-tpwl-"))
                .count(),
            12
        );
    }

    /// Surrogate axes multiply only their models: original + tpwl-2 x 2 seeds + pod-tpwl-2 x
    /// 2 seeds x 3 orders + subspace x 2 seeds x 2 orders = 1 + 2 + 6 + 4 = 13, by hand.
    #[test]
    fn surrogate_axes_apply_to_their_models_only() {
        let s = spec(
            r#"
            [axes]
            plant = ["alkylation"]
            model = ["original", "tpwl", "pod-tpwl", "subspace"]
            tpwl_points = [2]
            pod_order = [5, 15, 25]
            subspace_order = [1, 2]
            data_seed = [1, 3]
            [fixed]
            controller = "mpc"
            "#,
        );
        let units = s.expand().unwrap();
        assert_eq!(units.len(), 13);
        let orig = units
            .iter()
            .find(|u| u.settings.model == "original")
            .unwrap();
        assert_eq!(orig.settings.data_seed, None);
        assert_eq!(orig.settings.pod_order, None);
        let pod: Vec<_> = units
            .iter()
            .filter(|u| u.settings.model == "pod-tpwl-2")
            .collect();
        assert_eq!(pod.len(), 6);
        assert!(pod.iter().all(|u| u.settings.subspace_order.is_none()));
        let args = pod[0]
            .settings
            .solve_args(Path::new("o.json"), Path::new("c"));
        assert!(
            args.windows(2).any(|w| w == ["--pod-order", "5"]),
            "{args:?}"
        );
        assert!(
            args.windows(2).any(|w| w == ["--data-seed", "1"]),
            "{args:?}"
        );
        // The study's values are the defaults: a tpwl unit without data_seed equals seed 1.
        let t = spec("[axes]\nplant = [\"alkylation\"]\nmodel = [\"pod-tpwl\"]\ntpwl_points = [2]\ncontroller = [\"mpc\"]\n");
        let u = &t.expand().unwrap()[0];
        assert_eq!(u.settings.data_seed, Some(1));
        assert_eq!(u.settings.pod_order, Some(15));
    }

    /// The open-question study and its two reduced grids: 266, 130 and 24 units (counted in the
    /// files' comments), each reduced grid's units a subset of the larger grid's (equal
    /// settings, equal hashes), so results of one run serve the others.
    #[test]
    fn open_question_grids_nest() {
        let hashes = |f: &str| -> BTreeSet<String> {
            SweepSpec::load(Path::new(f))
                .unwrap()
                .expand()
                .unwrap()
                .into_iter()
                .map(|u| u.hash)
                .collect()
        };
        let full = hashes("examples/sweep_alkylation_open_question.toml");
        let mid = hashes("examples/sweep_alkylation_open_question_mid.toml");
        let reduced = hashes("examples/sweep_alkylation_open_question_reduced.toml");
        assert_eq!((full.len(), mid.len(), reduced.len()), (266, 130, 24));
        assert!(reduced.is_subset(&mid) && mid.is_subset(&full));
    }

    /// The solver and estimator axes: original x {ipopt, rti} + subspace x {ipopt, qp}, each
    /// x {none, output-disturbance} with the rti/output-disturbance unit excluded = 7 units,
    /// counted by hand; defaults are not serialized, so a default unit keeps the hash it had
    /// before the settings existed (the value below is the hash of the open-question example's
    /// first unit in a manifest planned before they were added).
    #[test]
    fn solver_and_estimator_axes_expand_and_keep_default_hashes() {
        let s = spec(
            r#"
            [axes]
            plant = ["alkylation"]
            model = ["original", "subspace"]
            solver = ["ipopt", "rti", "qp"]
            estimator = ["none", "output-disturbance"]
            [fixed]
            controller = "mpc"
            [[exclude]]
            model = "original"
            solver = "qp"
            [[exclude]]
            model = "subspace"
            solver = "rti"
            [[exclude]]
            solver = "rti"
            estimator = "output-disturbance"
            "#,
        );
        let units = s.expand().unwrap();
        assert_eq!(units.len(), 7);
        let rti = units
            .iter()
            .find(|u| u.settings.solver.as_deref() == Some("rti"))
            .unwrap();
        let args = rti.settings.solve_args(Path::new("o.json"), Path::new("c"));
        assert!(
            args.windows(2).any(|w| w == ["--solver", "rti"]),
            "{args:?}"
        );
        assert!(!args.iter().any(|a| a == "--estimator"), "{args:?}");
        let default = units
            .iter()
            .find(|u| {
                u.settings.model == "original"
                    && u.settings.solver.is_none()
                    && u.settings.estimator.is_none()
            })
            .unwrap();
        assert_eq!(default.settings.value("solver"), "ipopt");
        assert_eq!(default.settings.value("estimator"), "none");
        let oq = SweepSpec::load(Path::new("examples/sweep_alkylation_open_question.toml"))
            .unwrap()
            .expand()
            .unwrap();
        assert_eq!(oq[0].settings.model, "original");
        assert_eq!(oq[0].hash, "39163ddee7bc2779");
        // The shipped solver example: 9 units, counted in its comment.
        let ex = SweepSpec::load(Path::new("examples/sweep_alkylation_solvers.toml"))
            .unwrap()
            .expand()
            .unwrap();
        assert_eq!(ex.len(), 9);
    }

    #[test]
    fn rejects_bad_axes_naming_them() {
        let err = |t: &str| format!("{:#}", spec(t).expand().unwrap_err());
        let base = "plant = [\"alkylation\"]\ncontroller = [\"mpc\"]\n";
        assert!(err(&format!("[axes]\n{base}horizon = []")).contains("axis 'horizon' is empty"));
        assert!(err(&format!("[axes]\n{base}model = [\"foo\"]")).contains("axis 'model'"));
        assert!(err(&format!("[axes]\n{base}degree = [7]"))
            .contains("axis 'degree': value 7 out of range"));
        assert!(err(&format!("[axes]\n{base}colour = [1]")).contains("unknown axis 'colour'"));
        assert!(err(&format!("[axes]\n{base}pod_order = [5]")).contains("axis 'pod_order'"));
        let pod = "model = [\"pod-tpwl\"]\ntpwl_points = [1]\n";
        assert!(err(&format!("[axes]\n{base}{pod}pod_order = [26]"))
            .contains("axis 'pod_order': pod_order 26 is out of range for alkylation: 1..=25"));
        assert!(err(&format!("[axes]\n{base}{pod}data_seed = [2]"))
            .contains("axis 'data_seed': data_seed 2 is not allowed"));
        assert!(err(&format!(
            "[axes]\n{base}model = [\"subspace\"]\n[fixed]\nsubspace_order = 0"
        ))
        .contains("fixed setting 'subspace_order'"));
        assert!(err(&format!(
            "[axes]\n{base}model = [\"nn\"]\nnn_hidden = [[10, 0]]"
        ))
        .contains("axis 'nn_hidden'"));
        assert!(err(&format!("[axes]\n{base}tpwl_points = [2]")).contains("axis 'tpwl_points'"));
        assert!(err(&format!("[axes]\n{base}solver = [\"qp\"]"))
            .contains("axis 'solver': --solver qp applies to the subspace (LTI) model only"));
        assert!(err(&format!("[axes]\n{base}solver = [\"simplex\"]"))
            .contains("axis 'solver': unknown value 'simplex'"));
        assert!(err(&format!(
            "[axes]\n{base}solver = [\"rti\"]\n[fixed]\nmax_iter = 5"
        ))
        .contains("fixed setting 'max_iter': 'max_iter' applies to the solver ipopt only"));
        assert!(err(&format!(
            "[axes]\n{base}solver = [\"fatrop\"]\nestimator = [\"output-disturbance\"]"
        ))
        .contains("axis 'estimator': output-disturbance works with the solver ipopt or qp"));
        assert!(err(&format!(
            "[axes]\n{base}[[exclude]]\nplant = \"alkylation\""
        ))
        .contains("zero units"));
    }
}
