//! Data sets: excitation signals applied to the original plant (stiff simulator), sampled at the
//! study's sampling time. One training set per plant is shared by every surrogate; a validation
//! set (another seed) is used for the open-loop tables.
//!
//! Convention: row k holds the state x_k and output y_k at t_k = k ts and the input u_k applied
//! on [t_k, t_{k+1}). y_k = g(x_k, u_k).
pub mod influent;
pub mod rng;
pub mod signals;

use std::path::Path;

use anyhow::{bail, Context, Result};
use models::integrator::{OdeOptions, OdeStats};
use models::simulate::{Disturbance, Simulator};
use models::DynPlant;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::io::{write_atomic, write_json, Provenance};
use influent::InfluentSignal;
use signals::{MultiLevel, PrbsWithSteps, Signal};

/// How a data set was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataSpec {
    pub plant: String,
    /// Sampling time in model time units.
    pub ts: f64,
    pub samples: usize,
    pub seed: u64,
    pub signal: Signal,
    /// "nominal": the published steady state.
    pub start: String,
    pub integrator: OdeOptions,
    /// A varying BSM1 influent ([`InfluentSignal`]) instead of the caller's disturbance: the
    /// data of the influent-input surrogates. Absent from the JSON (and so from the hash) when
    /// `None`, so the constant-influent data sets keep their hashes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub influent: Option<InfluentSignal>,
    /// Which excitation made [`DataSpec::signal`] ([`Excitation`]). Absent from the JSON (and
    /// so from the hash) when `wide`, so the data sets made before the option existed keep
    /// their hashes and caches.
    #[serde(default, skip_serializing_if = "Excitation::is_wide")]
    pub excitation: Excitation,
}

/// The excitation of the study's data sets (`--excitation`).
///
/// - `wide`: the signal over most of each input's range: alkylation the multi-level signal over
///   the whole input box (the paper's), BSM1 a PRBS between 20 % and 80 % of each input's range
///   (our choice before the option existed).
/// - `paper:A`: the same family around the operating point (the plant's nominal input u_n):
///   levels within u_n +- A (hi - lo), clipped to the input box [lo, hi]; BSM1 adds the study's
///   small PRBS steps of 0 .. 0.1 x (range of the PRBS) on top, clipped to the box.
///
/// `paper` without an amplitude is the study's: BSM1 `paper:0.1`
/// ([`Excitation::BSM1_PAPER_AMPLITUDE`]); alkylation `wide`, since the paper's alkylation
/// signal already is the 5-level signal over each input's whole range.
///
/// ```
/// use mpc_compare::data::Excitation;
/// let e = Excitation::parse("paper:0.05", "bsm1").unwrap();
/// assert_eq!(e, Excitation::Paper { amplitude: 0.05 });
/// assert_eq!(e.label(), "paper:0.05");
/// assert_eq!(Excitation::parse("paper", "alkylation").unwrap(), Excitation::Wide);
/// assert!(Excitation::parse("paper:0", "bsm1").is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Excitation {
    #[default]
    Wide,
    Paper {
        /// Half-width of the excitation around the nominal input, as a fraction of each
        /// input's range (0 < A <= 1).
        amplitude: f64,
    },
}

impl Excitation {
    /// The amplitude of BSM1's `paper` excitation: +-10 % of each input's range around the
    /// nominal input (KLa5 84 +- 24 1/d, Qa 55338 +- 9223 m3/d).
    pub const BSM1_PAPER_AMPLITUDE: f64 = 0.1;
    /// The default excitation of the inputs in the influent-input surrogates' data
    /// ([`DataSpec::study_influent`]): `wide`, on which their identification and dry-weather
    /// errors were measured (performance.md P50); `--excitation` given applies to them too.
    pub const INFLUENT_DEFAULT: Excitation = Excitation::Wide;
    /// The names `--excitation` takes.
    pub const NAMES: &'static str = "wide, paper or paper:A (0 < A <= 1)";

    pub fn is_wide(&self) -> bool {
        *self == Excitation::Wide
    }

    /// The paper's excitation of `plant` (`--excitation paper`): BSM1 `paper:0.1`
    /// ([`Excitation::BSM1_PAPER_AMPLITUDE`]), alkylation `wide` (the paper's alkylation signal).
    pub fn paper(plant: &str) -> Self {
        match plant {
            "bsm1" => Excitation::Paper {
                amplitude: Self::BSM1_PAPER_AMPLITUDE,
            },
            _ => Excitation::Wide,
        }
    }

    /// The default excitation of `plant`'s data sets: the paper's ([`Excitation::paper`]).
    pub fn study(plant: &str) -> Self {
        Self::paper(plant)
    }

    /// `wide`, `paper` (the study's for `plant`) or `paper:A`; the error names the valid forms.
    pub fn parse(text: &str, plant: &str) -> Result<Self> {
        let text = text.trim();
        match text.split_once(':') {
            None if text == "wide" => Ok(Excitation::Wide),
            None if text == "paper" => Ok(Self::paper(plant)),
            Some(("paper", a)) => match a.trim().parse::<f64>() {
                Ok(amplitude) if amplitude > 0.0 && amplitude <= 1.0 => {
                    Ok(Excitation::Paper { amplitude })
                }
                _ => bail!(
                    "excitation '{text}': the amplitude A of paper:A is a number with 0 < A <= 1 (a fraction of each input's range)"
                ),
            },
            _ => bail!("unknown excitation '{text}' (valid: {})", Self::NAMES),
        }
    }

    /// [`Excitation::parse`] of `text`, or the study's excitation of `plant` when absent.
    pub fn for_plant(text: Option<&str>, plant: &str) -> Result<Self> {
        match text {
            Some(t) => Self::parse(t, plant),
            None => Ok(Self::study(plant)),
        }
    }

    /// `wide` or `paper:A` (what [`Excitation::parse`] reads back).
    pub fn label(&self) -> String {
        match self {
            Excitation::Wide => "wide".into(),
            Excitation::Paper { amplitude } => format!("paper:{amplitude}"),
        }
    }

    /// The range of the excitation's levels per input: the whole box, or u_n +- A (hi - lo)
    /// clipped to it.
    fn level_range(&self, plant: &dyn DynPlant) -> (Vec<f64>, Vec<f64>) {
        let (lo, hi) = plant.input_bounds();
        match self {
            Excitation::Wide => (lo, hi),
            Excitation::Paper { amplitude } => {
                let un = plant.nominal().u;
                let half: Vec<f64> = lo
                    .iter()
                    .zip(&hi)
                    .map(|(l, h)| amplitude * (h - l))
                    .collect();
                (
                    (0..un.len())
                        .map(|j| (un[j] - half[j]).max(lo[j]))
                        .collect(),
                    (0..un.len())
                        .map(|j| (un[j] + half[j]).min(hi[j]))
                        .collect(),
                )
            }
        }
    }
}

/// A CSV table with a header row: the time column `time_header`, then the plant's inputs,
/// outputs and states; one row a sample, every number as `{:.17e}` (exact round trip).
pub fn csv_table(
    time_header: &str,
    plant: &dyn DynPlant,
    t: &[f64],
    u: &[Vec<f64>],
    y: &[Vec<f64>],
    x: &[Vec<f64>],
) -> String {
    let mut text = String::new();
    let mut header = vec![time_header.to_string()];
    header.extend(plant.input_names());
    header.extend(plant.output_names());
    header.extend(plant.state_names());
    text += &header.join(",");
    text.push('\n');
    for k in 0..t.len() {
        let mut row = vec![format!("{:.17e}", t[k])];
        row.extend(
            u[k].iter()
                .chain(&y[k])
                .chain(&x[k])
                .map(|v| format!("{v:.17e}")),
        );
        text += &row.join(",");
        text.push('\n');
    }
    text
}

impl DataSpec {
    /// The study's training data for `plant` (seed 1) or its validation data (seed 2), with
    /// the study's excitation ([`Excitation::study`]).
    pub fn study(plant: &dyn DynPlant, validation: bool) -> Result<Self> {
        Self::study_with(plant, validation, Excitation::study(plant.name()))
    }

    /// [`DataSpec::study`] with the given excitation; the validation data take the same
    /// family and amplitude with seed 2.
    pub fn study_with(
        plant: &dyn DynPlant,
        validation: bool,
        excitation: Excitation,
    ) -> Result<Self> {
        let seed = if validation { 2 } else { 1 };
        let (ts, samples) = match plant.name() {
            // 2-min sampling, 5000 samples (STUDY.md).
            "alkylation" => (120.0, 5000),
            // 30-min sampling, 5376 samples = 112 d (STUDY.md).
            "bsm1" => (1.0 / 48.0, 5376),
            other => bail!("no study data settings for plant '{other}'"),
        };
        Ok(DataSpec {
            plant: plant.name().to_string(),
            ts,
            samples,
            seed,
            signal: Self::study_signal(plant, excitation)?,
            start: "nominal".into(),
            integrator: OdeOptions::default(),
            influent: None,
            excitation,
        })
    }

    /// The spec with its signal replaced by the study's signal of `excitation` (seed, samples,
    /// influent and the rest kept).
    pub fn with_excitation(mut self, plant: &dyn DynPlant, excitation: Excitation) -> Result<Self> {
        self.signal = Self::study_signal(plant, excitation)?;
        self.excitation = excitation;
        Ok(self)
    }

    /// The study's excitation signal of `plant`.
    fn study_signal(plant: &dyn DynPlant, excitation: Excitation) -> Result<Signal> {
        let (lo, hi) = plant.input_bounds();
        let (a, b) = excitation.level_range(plant);
        Ok(match plant.name() {
            // 5 levels, holds 10..16 samples (STUDY.md).
            "alkylation" => Signal::MultiLevel(MultiLevel {
                lo: a,
                hi: b,
                levels: 5,
                hold_min: 10,
                hold_max: 16,
            }),
            // PRBS with holds of 8..48 samples (4..24 h), plus steps of up to 10 % of the PRBS
            // range held 2..8 samples (1..4 h), clipped to the box. `wide`: the PRBS between
            // 20 % and 80 % of each input's range. The holds and the wide levels are our
            // choice (STUDY.md is silent).
            "bsm1" => {
                let (plo, phi) = match excitation {
                    Excitation::Wide => {
                        let at = |f: f64| {
                            lo.iter()
                                .zip(&hi)
                                .map(|(l, h)| l + f * (h - l))
                                .collect::<Vec<_>>()
                        };
                        (at(0.2), at(0.8))
                    }
                    Excitation::Paper { .. } => (a, b),
                };
                Signal::PrbsWithSteps(PrbsWithSteps {
                    lo: plo,
                    hi: phi,
                    hold_min: 8,
                    hold_max: 48,
                    step_fraction: 0.1,
                    step_hold_min: 2,
                    step_hold_max: 8,
                    bounds_lo: lo,
                    bounds_hi: hi,
                })
            }
            other => bail!("no study data settings for plant '{other}'"),
        })
    }

    /// The data of the influent-input surrogates of BSM1: training, the study's training
    /// signal (seed 1) under the varying influent [`InfluentSignal::training`]; validation,
    /// the validation signal (seed 2) over the 14 days of the dry-weather file itself. The
    /// inputs' excitation is `wide` ([`Excitation::INFLUENT_DEFAULT`]).
    pub fn study_influent(plant: &dyn DynPlant, validation: bool) -> Result<Self> {
        Self::study_influent_with(plant, validation, Excitation::INFLUENT_DEFAULT)
    }

    /// [`DataSpec::study_influent`] with the given excitation of the inputs.
    pub fn study_influent_with(
        plant: &dyn DynPlant,
        validation: bool,
        excitation: Excitation,
    ) -> Result<Self> {
        if plant.name() != "bsm1" {
            bail!(
                "influent-input data exist for bsm1 only, not '{}'",
                plant.name()
            );
        }
        let mut spec = Self::study_with(plant, validation, excitation)?;
        if validation {
            spec.samples = (14.0 / spec.ts).round() as usize;
            spec.influent = Some(InfluentSignal::dry_file());
        } else {
            spec.influent = Some(InfluentSignal::training());
        }
        Ok(spec)
    }

    /// The spec's own influent ([`DataSpec::influent`]), if it has one.
    pub fn own_disturbance(&self) -> Result<Option<models::bsm1::influent::Influent>> {
        self.influent
            .as_ref()
            .map(|s| s.series(self.samples, self.ts, self.seed))
            .transpose()
    }

    /// A content hash of the spec (for caching): SHA-256 of its canonical JSON.
    pub fn hash(&self) -> String {
        let text = serde_json::to_string(self).expect("spec serialises");
        let digest = Sha256::digest(text.as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }
}

/// A sampled input/state/output data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataSet {
    pub spec: DataSpec,
    pub u: Vec<Vec<f64>>,
    pub x: Vec<Vec<f64>>,
    pub y: Vec<Vec<f64>>,
    /// The state after the last input (x_N).
    pub x_final: Vec<f64>,
    pub integrator: OdeStats,
    /// The measured disturbance d_k = d(t_k) per sample, with the spec's own influent only
    /// ([`DataSpec::influent`]; empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub d: Vec<Vec<f64>>,
}

impl DataSet {
    pub fn len(&self) -> usize {
        self.u.len()
    }
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// Simulate the plant under the spec's signal, with the disturbance `dist` or the spec's
    /// own influent when it has one. `progress(k, n)` after every sample.
    pub fn generate(
        plant: &dyn DynPlant,
        dist: &dyn Disturbance,
        spec: &DataSpec,
        progress: impl FnMut(usize, usize),
    ) -> Result<Self> {
        if spec.plant != plant.name() {
            bail!(
                "data spec is for plant '{}', not '{}'",
                spec.plant,
                plant.name()
            );
        }
        if spec.samples == 0 || spec.ts <= 0.0 || !spec.ts.is_finite() {
            bail!(
                "data spec needs samples > 0 and ts > 0 (got {} and {})",
                spec.samples,
                spec.ts
            );
        }
        let u = spec.signal.generate(spec.samples, spec.seed);
        match spec.own_disturbance()? {
            Some(own) => Self::simulate_inputs(plant, &own, spec, u, progress),
            None => Self::simulate_inputs(plant, dist, spec, u, progress),
        }
    }

    /// Simulate the plant under the given input sequence (one row per sample) from the spec's
    /// start, with the spec's sampling time and integrator (`spec.samples` must match).
    pub fn simulate_inputs(
        plant: &dyn DynPlant,
        dist: &dyn Disturbance,
        spec: &DataSpec,
        u: Vec<Vec<f64>>,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Self> {
        if u.len() != spec.samples {
            bail!("{} input rows for {} samples", u.len(), spec.samples);
        }
        let mut x = match spec.start.as_str() {
            "nominal" => plant.nominal().x,
            other => bail!("unknown data start '{other}' (valid: nominal)"),
        };
        let mut sim = Simulator::new(plant, spec.integrator)?;
        let mut xs = Vec::with_capacity(spec.samples);
        let mut ys = Vec::with_capacity(spec.samples);
        let mut ds = Vec::new();
        for k in 0..spec.samples {
            let t0 = k as f64 * spec.ts;
            let d = dist.at(t0);
            ys.push(plant.output_f64(&x, &u[k], &d)?);
            if spec.influent.is_some() {
                ds.push(d);
            }
            xs.push(x.clone());
            sim.advance(&mut x, &u[k], t0, t0 + spec.ts, dist)
                .with_context(|| format!("data sample {k}"))?;
            progress(k + 1, spec.samples);
        }
        Ok(DataSet {
            spec: spec.clone(),
            u,
            x: xs,
            y: ys,
            x_final: x,
            integrator: sim.stats(),
            d: ds,
        })
    }

    /// Write `<stem>.csv` (t, inputs, outputs, states) and `<stem>.json` (spec, names, provenance,
    /// statistics, and the data itself for exact reloading).
    pub fn save(&self, dir: &Path, stem: &str, plant: &dyn DynPlant) -> Result<()> {
        let t: Vec<f64> = (0..self.len()).map(|k| k as f64 * self.spec.ts).collect();
        let text = csv_table("t", plant, &t, &self.u, &self.y, &self.x);
        write_atomic(&dir.join(format!("{stem}.csv")), text.as_bytes())?;
        let doc = serde_json::json!({
            "schema": "mpc-compare/dataset/v1",
            "provenance": Provenance::collect_without_time(),
            "spec_hash": self.spec.hash(),
            "input_names": plant.input_names(),
            "output_names": plant.output_names(),
            "state_names": plant.state_names(),
            "data": self,
        });
        write_json(&dir.join(format!("{stem}.json")), &doc)
    }

    /// Load a data set written by [`DataSet::save`]; checks the plant and for non-finite values.
    pub fn load(path: &Path, plant: &dyn DynPlant) -> Result<Self> {
        let doc = crate::io::read_json(path, "data set")?;
        if doc["schema"] != "mpc-compare/dataset/v1" {
            bail!(
                "{}: not an mpc-compare data set (schema {})",
                path.display(),
                doc["schema"]
            );
        }
        let ds: DataSet = serde_json::from_value(doc["data"].clone())
            .map_err(|e| anyhow::anyhow!("{}: malformed data set: {e}", path.display()))?;
        ds.validate(plant)
            .with_context(|| path.display().to_string())?;
        Ok(ds)
    }

    /// Dimensions match the plant and every value is finite.
    pub fn validate(&self, plant: &dyn DynPlant) -> Result<()> {
        if self.spec.plant != plant.name() {
            bail!(
                "data set is for plant '{}', not '{}'",
                self.spec.plant,
                plant.name()
            );
        }
        let n = self.u.len();
        if self.x.len() != n || self.y.len() != n || n == 0 {
            bail!(
                "data set has {} inputs, {} states and {} outputs rows",
                n,
                self.x.len(),
                self.y.len()
            );
        }
        let nd = if self.spec.influent.is_some() {
            if self.d.len() != n {
                bail!(
                    "data set has {} disturbance rows for {n} samples",
                    self.d.len()
                );
            }
            plant.nd()
        } else {
            if !self.d.is_empty() {
                bail!("data set has disturbance rows but no influent in its spec");
            }
            0
        };
        for (what, rows, width) in [
            ("d", &self.d, nd),
            ("u", &self.u, plant.nu()),
            ("y", &self.y, plant.ny()),
            ("x", &self.x, plant.nx()),
        ] {
            for (k, r) in rows.iter().enumerate() {
                if r.len() != width {
                    bail!(
                        "data set row {k}: {what} has {} values, expected {width}",
                        r.len()
                    );
                }
                if let Some(v) = r.iter().find(|v| !v.is_finite()) {
                    bail!("data set row {k}: {what} contains {v}");
                }
            }
        }
        Ok(())
    }
}
