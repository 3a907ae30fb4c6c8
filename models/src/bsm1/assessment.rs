//! IWA performance assessment of a BSM1 trajectory (bsm1.md §9 and the BSM1 effluent limits):
//! EQ, AE, PE, ME, SP, OCI averaged over the evaluation window (trapezoid on the samples,
//! [`Performance::evaluate`]), flow-weighted effluent averages, and per limit the time in
//! violation and the number of violations.
//!
//! Effluent quantities (bsm1.md §9.1): TSS_e = 0.75 (X_S + X_I + X_BH + X_BA + X_P)_e,
//! COD_e = S_S + S_I + X_S + X_I + X_BH + X_BA + X_P, S_NKj = S_NH + S_ND + X_ND +
//! i_XB (X_BH + X_BA) + i_XP (X_P + X_I), N_tot = S_NKj + S_NO,
//! BOD5_e = 0.25 (S_S + X_S + (1 - f_P)(X_BH + X_BA)).
//!
//! Violations are counted on the samples as the BSM1 evaluation does: sample k stands for the
//! interval [t_k, t_k+1); the time in violation is the sum of the intervals whose sample exceeds
//! the limit, in % of the window; a violation is a run of consecutive such samples.
use serde::{Deserialize, Serialize};

use super::indices::{effluent_quality, Performance, Sample};
use super::{asm1, out};
use crate::ModelError;

/// The BSM1 effluent limits (g/m3).
pub const LIMITS: [(Quantity, f64); 5] = [
    (Quantity::NTot, 18.0),
    (Quantity::SNh, 4.0),
    (Quantity::Cod, 100.0),
    (Quantity::Bod5, 10.0),
    (Quantity::Tss, 30.0),
];

/// Effluent quantities with a BSM1 limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Quantity {
    #[serde(rename = "N_tot")]
    NTot,
    #[serde(rename = "S_NH")]
    SNh,
    #[serde(rename = "COD")]
    Cod,
    #[serde(rename = "BOD5")]
    Bod5,
    #[serde(rename = "TSS")]
    Tss,
}

/// Effluent quantities of one sample (g/m3) from the 41 BSM1 outputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Effluent {
    pub s_nh: f64,
    pub s_no: f64,
    pub s_nkj: f64,
    pub n_tot: f64,
    pub cod: f64,
    pub bod5: f64,
    pub tss: f64,
}

impl Effluent {
    pub fn from_outputs(y: &[f64]) -> Self {
        let e = &y[out::EFFLUENT..out::EFFLUENT + asm1::NC];
        let q = effluent_quality(e, &y[out::SETTLER_TSS]);
        Effluent {
            s_nh: e[asm1::SNH],
            s_no: q.sno,
            s_nkj: q.snkj,
            n_tot: q.snkj + q.sno,
            cod: q.cod,
            bod5: q.bod5,
            tss: q.tss,
        }
    }

    pub fn get(&self, q: Quantity) -> f64 {
        match q {
            Quantity::NTot => self.n_tot,
            Quantity::SNh => self.s_nh,
            Quantity::Cod => self.cod,
            Quantity::Bod5 => self.bod5,
            Quantity::Tss => self.tss,
        }
    }
}

/// Violations of one limit over the window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Violation {
    pub quantity: Quantity,
    pub limit: f64,
    /// Time above the limit, % of the window.
    pub time_percent: f64,
    /// Number of separate violation periods.
    pub count: usize,
    /// Largest sampled value in the window.
    pub max: f64,
}

/// The IWA assessment of a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Assessment {
    /// Evaluation window (d).
    pub t_start: f64,
    pub t_end: f64,
    pub samples: usize,
    pub performance: Performance,
    /// Flow-weighted effluent averages, int C Qe dt / int Qe dt (trapezoid).
    pub effluent: Effluent,
    /// Mean effluent flow (m3/d).
    pub qe: f64,
    pub violations: Vec<Violation>,
}

impl Assessment {
    /// Assess the samples with `t_start - 1e-9 <= t <= t_end + 1e-9` (at least two; the BSM1
    /// window of the 14-day files is [7, 14]). Outputs must hold the 41 BSM1 outputs first,
    /// u = (KLa5, Qa).
    pub fn evaluate(samples: &[Sample<'_>], t_start: f64, t_end: f64) -> Result<Self, ModelError> {
        let w: Vec<&Sample<'_>> = samples
            .iter()
            .filter(|s| s.t >= t_start - 1e-9 && s.t <= t_end + 1e-9)
            .collect();
        if w.len() < 2 {
            return Err(ModelError::Input(format!(
                "assessment window {t_start} .. {t_end} d holds {} samples; need at least 2",
                w.len()
            )));
        }
        if w.windows(2).any(|p| p[1].t <= p[0].t) {
            return Err(ModelError::Input(
                "assessment: sample times not increasing".into(),
            ));
        }
        let owned: Vec<Sample<'_>> = w
            .iter()
            .map(|s| Sample {
                t: s.t,
                y: s.y,
                u: s.u,
                qe: s.qe,
            })
            .collect();
        let performance = Performance::evaluate(&owned);
        let eff: Vec<Effluent> = w.iter().map(|s| Effluent::from_outputs(s.y)).collect();
        let period = w[w.len() - 1].t - w[0].t;
        // Flow-weighted averages by the trapezoid rule on C * Qe and Qe.
        let mut load = [0.0; 7];
        let mut flow = 0.0;
        let as_arr = |e: &Effluent| [e.s_nh, e.s_no, e.s_nkj, e.n_tot, e.cod, e.bod5, e.tss];
        for k in 0..w.len() - 1 {
            let dt = w[k + 1].t - w[k].t;
            let (a, b) = (as_arr(&eff[k]), as_arr(&eff[k + 1]));
            for i in 0..7 {
                load[i] += 0.5 * (a[i] * w[k].qe + b[i] * w[k + 1].qe) * dt;
            }
            flow += 0.5 * (w[k].qe + w[k + 1].qe) * dt;
        }
        let m: Vec<f64> = load.iter().map(|l| l / flow).collect();
        let effluent = Effluent {
            s_nh: m[0],
            s_no: m[1],
            s_nkj: m[2],
            n_tot: m[3],
            cod: m[4],
            bod5: m[5],
            tss: m[6],
        };
        let violations = LIMITS
            .iter()
            .map(|&(q, limit)| {
                let mut time = 0.0;
                let mut count = 0;
                let mut above_before = false;
                for k in 0..w.len() - 1 {
                    let above = eff[k].get(q) > limit;
                    if above {
                        time += w[k + 1].t - w[k].t;
                        if !above_before {
                            count += 1;
                        }
                    }
                    above_before = above;
                }
                Violation {
                    quantity: q,
                    limit,
                    time_percent: 100.0 * time / period,
                    count,
                    max: eff
                        .iter()
                        .map(|e| e.get(q))
                        .fold(f64::NEG_INFINITY, f64::max),
                }
            })
            .collect();
        Ok(Assessment {
            t_start: w[0].t,
            t_end: w[w.len() - 1].t,
            samples: w.len(),
            performance,
            effluent,
            qe: flow / period,
            violations,
        })
    }

    /// The violation record of quantity `q`.
    pub fn violation(&self, q: Quantity) -> &Violation {
        self.violations
            .iter()
            .find(|v| v.quantity == q)
            .expect("every limit is assessed")
    }
}
