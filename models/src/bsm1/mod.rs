//! IWA Benchmark Simulation Model no. 1: five ASM1 reactors (2 anoxic, 3 aerobic) and a 10-layer
//! Takács settler, 145 states, time in days, 15 °C (shared/models/bsm1.md).
//!
//! - States: `x[13 (k-1) + c]` for reactor k = 1..5 and ASM1 component c (see [`asm1::NAMES`]);
//!   `x[65 + 8 (i-1) + s]` for settler layer i = 1..10 from the top, s in
//!   (S_I, S_S, S_O, S_NO, S_NH, S_ND, S_ALK, TSS).
//! - Inputs: u = (KLa5 [1/d], Qa [m^3/d]) with 0 <= KLa5 <= 240, 0 <= Qa <= 92230; the other
//!   flows and KLa at their BSM1 defaults.
//! - Disturbance d: the influent, 13 ASM1 concentrations + Q0 (14 values); constant influent by
//!   default ([`CONSTANT_INFLUENT`]), a time series through [`influent::Influent`].
//! - Outputs: the 41 values listed in [`OUTPUT_NAMES`]: what EQ and OCI need (effluent
//!   composition, reactor and settler TSS), the tracked XS of every reactor and the oxygen and
//!   nitrate states of BSM1's default control loops.
//! - Economic stage cost: alpha * eq(t) + beta * oci(t) (kg PU/d and cost units/d), with the
//!   2008 BSM1 formulas; see [`indices`].
//! - `smooth`: the settler's min/max/threshold switches, the rate clipping and the ME switch get
//!   smooth variants for NLPs ([`settler::SettlerSmoothing`]); the exact model (the default) is
//!   the one used for simulation and evaluation.
pub mod asm1;
pub mod assessment;
pub mod indices;
pub mod influent;
pub mod influent_files;
pub mod pi;
pub mod settler;

use crate::plant::{OperatingPoint, Plant, PlantInfo};
use crate::scalar::Scalar;
use asm1::NC;
pub use settler::SettlerSmoothing;

/// Reactor volumes (m^3).
pub const VOLUMES: [f64; 5] = [1000.0, 1000.0, 1333.0, 1333.0, 1333.0];
/// Default KLa of reactors 1..4 (1/d); reactor 5's is the input u[0].
pub const KLA_FIXED: [f64; 4] = [0.0, 0.0, 240.0, 240.0];
pub const KLA5_DEFAULT: f64 = 84.0;
pub const SO_SAT: f64 = 8.0;
pub const QA_DEFAULT: f64 = 55338.0;
pub const QR: f64 = 18446.0;
pub const QW: f64 = 385.0;
pub const KLA5_MAX: f64 = 240.0;
pub const QA_MAX: f64 = 92230.0;
/// Number of states.
pub const NX: usize = 145;
/// Number of outputs.
pub const NY: usize = 41;
/// Index of the first settler state.
pub const SETTLER0: usize = 65;
/// Settler soluble slots s = 0..6 and the ASM1 component each carries.
pub const SETTLER_SOLUBLES: [usize; 7] = [
    asm1::SI,
    asm1::SS,
    asm1::SO,
    asm1::SNO,
    asm1::SNH,
    asm1::SND,
    asm1::SALK,
];
/// ASM1 particulate components (effluent/underflow scale them with the TSS ratio).
pub const PARTICULATES: [usize; 6] = [
    asm1::XI,
    asm1::XS,
    asm1::XBH,
    asm1::XBA,
    asm1::XP,
    asm1::XND,
];
/// Particulates that make up TSS (X_ND excluded), factor 0.75.
pub const TSS_PARTS: [usize; 5] = [asm1::XI, asm1::XS, asm1::XBH, asm1::XBA, asm1::XP];

/// Constant influent (bsm1.md §6): 13 ASM1 concentrations then Q0 (m^3/d).
pub const CONSTANT_INFLUENT: [f64; 14] = [
    30.0, 69.5, 51.2, 202.32, 28.17, 0.0, 0.0, 0.0, 0.0, 31.56, 6.95, 10.59, 7.0, 18446.0,
];

/// Output layout (41 values).
pub mod out {
    /// 0..13: effluent composition (13 ASM1 components, g/m^3; S_ALK mol/m^3).
    pub const EFFLUENT: usize = 0;
    /// 13..18: TSS of reactors 1..5.
    pub const REACTOR_TSS: usize = 13;
    /// 18..28: TSS of settler layers 1..10 (18 = effluent TSS, 27 = underflow TSS).
    pub const SETTLER_TSS: usize = 18;
    /// 28..33: X_S of reactors 1..5 (tracking MPC uses XS_1, XS_2).
    pub const REACTOR_XS: usize = 28;
    /// 33..38: S_O of reactors 1..5.
    pub const REACTOR_SO: usize = 33;
    /// 38: S_NO of reactor 2; 39: S_NO of reactor 5; 40: S_NH of reactor 5.
    pub const SNO2: usize = 38;
    pub const SNO5: usize = 39;
    pub const SNH5: usize = 40;
}

/// Output names in order.
pub fn output_names() -> Vec<String> {
    let mut v: Vec<String> = asm1::NAMES.iter().map(|c| format!("{c}_e")).collect();
    v.extend((1..=5).map(|k| format!("TSS_{k}")));
    v.extend((1..=10).map(|i| format!("TSS_L{i}")));
    v.extend((1..=5).map(|k| format!("XS_{k}")));
    v.extend((1..=5).map(|k| format!("SO_{k}")));
    v.extend(["SNO_2", "SNO_5", "SNH_5"].iter().map(|s| s.to_string()));
    v
}

/// Economic weights of l_e = alpha * EQ + beta * OCI. Zeng & Liu (2015) do not state theirs
/// (bsm1.md §10); the default weighs both indices equally.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EconWeights {
    pub alpha: f64,
    pub beta: f64,
}

impl Default for EconWeights {
    fn default() -> Self {
        EconWeights {
            alpha: 1.0,
            beta: 1.0,
        }
    }
}

/// The BSM1 plant.
#[derive(Debug, Clone, Default)]
pub struct Bsm1 {
    /// `Some` selects the smooth NLP variant (settler, clipping, ME switch).
    pub smoothing: Option<SettlerSmoothing>,
    pub econ: EconWeights,
}

impl Bsm1 {
    /// The exact model (simulation and evaluation).
    pub fn exact() -> Self {
        Bsm1 {
            smoothing: None,
            econ: EconWeights::default(),
        }
    }
    /// The smooth variant with the documented default widths (NLPs).
    pub fn smooth() -> Self {
        Bsm1 {
            smoothing: Some(SettlerSmoothing::default()),
            econ: EconWeights::default(),
        }
    }
    /// The smooth variant for NLPs on a dynamic influent ([`SettlerSmoothing::forecast`]).
    pub fn smooth_for_forecast() -> Self {
        Bsm1 {
            smoothing: Some(SettlerSmoothing::forecast()),
            econ: EconWeights::default(),
        }
    }

    /// The generic, far-from-steady start of bsm1.md §11: every reactor at
    /// (30, 5, 1000, 100, 500, 100, 100, 2, 20, 2, 1, 1, 7), settler solubles alike, settler TSS
    /// [10, 20, 40, 70, 200, 300, 350, 350, 2000, 4000].
    pub fn generic_initial_state() -> Vec<f64> {
        let r = [
            30.0, 5.0, 1000.0, 100.0, 500.0, 100.0, 100.0, 2.0, 20.0, 2.0, 1.0, 1.0, 7.0,
        ];
        let tss = [
            10.0, 20.0, 40.0, 70.0, 200.0, 300.0, 350.0, 350.0, 2000.0, 4000.0,
        ];
        let mut x = Vec::with_capacity(NX);
        for _ in 0..5 {
            x.extend_from_slice(&r);
        }
        for t in tss {
            for &c in &SETTLER_SOLUBLES {
                x.push(r[c]);
            }
            x.push(t);
        }
        x
    }

    /// Index of component `c` in reactor `k` (1-based reactor).
    pub fn reactor_index(k: usize, c: usize) -> usize {
        NC * (k - 1) + c
    }

    /// Index of settler slot `s` in layer `i` (1-based layer from the top).
    pub fn settler_index(i: usize, s: usize) -> usize {
        SETTLER0 + 8 * (i - 1) + s
    }

    /// Feed TSS X_f = 0.75 * (X_I + X_S + X_BH + X_BA + X_P) of reactor 5.
    fn feed_tss<S: Scalar>(x: &[S]) -> S {
        let r5 = &x[4 * NC..5 * NC];
        TSS_PARTS
            .iter()
            .map(|&c| r5[c].clone())
            .reduce(|a, b| a + b)
            .expect("5 parts")
            * 0.75
    }

    /// Composition (13 components) leaving the settler from `layer` (0-based): that layer's
    /// solubles and reactor-5 particulates scaled by X_layer / X_f.
    fn settler_outflow<S: Scalar>(x: &[S], layer: usize) -> Vec<S> {
        let r5 = &x[4 * NC..5 * NC];
        let base = SETTLER0 + 8 * layer;
        let gamma = x[base + 7].clone() / Self::feed_tss(x);
        let mut z: Vec<S> = vec![S::c(0.0); NC];
        for (s, &c) in SETTLER_SOLUBLES.iter().enumerate() {
            z[c] = x[base + s].clone();
        }
        for &c in &PARTICULATES {
            z[c] = gamma.clone() * r5[c].clone();
        }
        z
    }

    /// Effluent composition (13 components).
    pub fn effluent<S: Scalar>(x: &[S]) -> Vec<S> {
        Self::settler_outflow(x, 0)
    }

    /// Underflow composition (return and waste sludge).
    pub fn underflow<S: Scalar>(x: &[S]) -> Vec<S> {
        Self::settler_outflow(x, settler::LAYERS - 1)
    }

    /// Sludge mass in the system, kg TSS: (sum_k TSS_k V_k + sum_i X_i A h) / 1000.
    pub fn sludge_mass(y: &[f64]) -> f64 {
        let reactors: f64 = (0..5).map(|k| y[out::REACTOR_TSS + k] * VOLUMES[k]).sum();
        let settler: f64 = (0..10).map(|i| y[out::SETTLER_TSS + i]).sum::<f64>()
            * settler::AREA
            * settler::LAYER_HEIGHT;
        (reactors + settler) / 1000.0
    }
}

impl PlantInfo for Bsm1 {
    fn name(&self) -> &str {
        "bsm1"
    }
    fn nx(&self) -> usize {
        NX
    }
    fn nu(&self) -> usize {
        2
    }
    fn ny(&self) -> usize {
        NY
    }
    fn nd(&self) -> usize {
        14
    }
    fn time_unit(&self) -> &'static str {
        "d"
    }
    fn state_names(&self) -> Vec<String> {
        let mut v = Vec::with_capacity(NX);
        for k in 1..=5 {
            v.extend(asm1::NAMES.iter().map(|c| format!("{c}_{k}")));
        }
        let slots = ["SI", "SS", "SO", "SNO", "SNH", "SND", "SALK", "TSS"];
        for i in 1..=10 {
            v.extend(slots.iter().map(|s| format!("{s}_L{i}")));
        }
        v
    }
    fn input_names(&self) -> Vec<String> {
        vec!["KLa5".to_string(), "Qa".to_string()]
    }
    fn output_names(&self) -> Vec<String> {
        output_names()
    }
    /// Default inputs and constant influent; x is the reference steady state of
    /// shared/models/bsm1.json (independent spec simulation, polished by Newton).
    fn nominal(&self) -> OperatingPoint {
        OperatingPoint {
            x: REFERENCE_STEADY_STATE.to_vec(),
            u: vec![KLA5_DEFAULT, QA_DEFAULT],
            d: CONSTANT_INFLUENT.to_vec(),
        }
    }
    fn input_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0, 0.0], vec![KLA5_MAX, QA_MAX])
    }
}

impl Plant for Bsm1 {
    fn rhs<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let kla5 = &u[0];
        let qa = &u[1];
        let q0 = &d[13];
        let q1 = qa.clone() + q0.clone() + QR;
        let zu = Self::underflow(x);
        let r5 = &x[4 * NC..5 * NC];
        let clip = self.smoothing.is_none();
        let mut dx: Vec<S> = Vec::with_capacity(NX);
        for k in 0..5 {
            let z = &x[k * NC..(k + 1) * NC];
            let r = asm1::rates(z, clip);
            let dil = q1.clone() / VOLUMES[k];
            for c in 0..NC {
                let upstream = if k == 0 {
                    (q0.clone() * d[c].clone() + qa.clone() * r5[c].clone() + zu[c].clone() * QR)
                        / q1.clone()
                } else {
                    x[(k - 1) * NC + c].clone()
                };
                let mut v = dil.clone() * (upstream - z[c].clone()) + r[c].clone();
                if c == asm1::SO {
                    let kla = if k < 4 {
                        S::c(KLA_FIXED[k])
                    } else {
                        kla5.clone()
                    };
                    v = v + kla * (-z[c].clone() + SO_SAT);
                }
                dx.push(v);
            }
        }
        // Settler: Qf = Q0 + Qr (independent of Qa), Qu = Qr + Qw, Qe = Qf - Qu.
        let q0v = q0.clone();
        let fl = SettlerFlowsS {
            qf: q0v.clone() + QR,
            qu: QR + QW,
            qe: q0v - QW,
        };
        let tss: Vec<S> = (0..10).map(|i| x[SETTLER0 + 8 * i + 7].clone()).collect();
        let x_f = Self::feed_tss(x);
        let dtss = fl.tss_rhs(&tss, &x_f, self.smoothing);
        let dsol: Vec<Vec<S>> = SETTLER_SOLUBLES
            .iter()
            .enumerate()
            .map(|(s, &c)| {
                let layer: Vec<S> = (0..10).map(|i| x[SETTLER0 + 8 * i + s].clone()).collect();
                fl.soluble_rhs(&layer, &r5[c])
            })
            .collect();
        for i in 0..10 {
            for ds in &dsol {
                dx.push(ds[i].clone());
            }
            dx.push(dtss[i].clone());
        }
        dx
    }

    fn output<S: Scalar>(&self, x: &[S], _u: &[S], _d: &[S]) -> Vec<S> {
        let mut y = Self::effluent(x);
        for k in 0..5 {
            let z = &x[k * NC..(k + 1) * NC];
            y.push(
                TSS_PARTS
                    .iter()
                    .map(|&c| z[c].clone())
                    .reduce(|a, b| a + b)
                    .expect("5 parts")
                    * 0.75,
            );
        }
        for i in 0..10 {
            y.push(x[SETTLER0 + 8 * i + 7].clone());
        }
        for k in 0..5 {
            y.push(x[k * NC + asm1::XS].clone());
        }
        for k in 0..5 {
            y.push(x[k * NC + asm1::SO].clone());
        }
        y.push(x[NC + asm1::SNO].clone());
        y.push(x[4 * NC + asm1::SNO].clone());
        y.push(x[4 * NC + asm1::SNH].clone());
        y
    }

    /// alpha * eq(t) + beta * oci(t), the instantaneous 2008 BSM1 indices (per day), with the
    /// nominal influent flow for Qe (the stage cost sees outputs and inputs only).
    fn stage_cost<S: Scalar>(&self, y: &[S], u: &[S]) -> S {
        let qe = CONSTANT_INFLUENT[13] - QW;
        let eq = indices::eq_rate(y, qe);
        let oci = indices::oci_rate(y, u, self.smoothing.is_some());
        eq * self.econ.alpha + oci * self.econ.beta
    }

    /// The five IWA effluent limits ([`assessment::LIMITS`]: N_tot, S_NH, COD, BOD5, TSS in
    /// g/m3), each linear in the 41 outputs (effluent composition and settler top-layer TSS).
    fn output_limits<S: Scalar>(&self, y: &[S]) -> Vec<(S, f64)> {
        let e = &y[out::EFFLUENT..out::EFFLUENT + NC];
        let q = indices::effluent_quality(e, &y[out::SETTLER_TSS]);
        assessment::LIMITS
            .iter()
            .map(|&(quantity, limit)| {
                let v = match quantity {
                    assessment::Quantity::NTot => q.snkj.clone() + q.sno.clone(),
                    assessment::Quantity::SNh => e[asm1::SNH].clone(),
                    assessment::Quantity::Cod => q.cod.clone(),
                    assessment::Quantity::Bod5 => q.bod5.clone(),
                    assessment::Quantity::Tss => q.tss.clone(),
                };
                (v, limit)
            })
            .collect()
    }
}

/// Settler flows as scalars (Q0 may be symbolic through the influent).
struct SettlerFlowsS<S> {
    qf: S,
    qu: f64,
    qe: S,
}

impl<S: Scalar> SettlerFlowsS<S> {
    fn tss_rhs(&self, x: &[S], x_f: &S, smoothing: Option<SettlerSmoothing>) -> Vec<S> {
        settler::tss_rhs(x, x_f, &self.velocities(), smoothing)
    }
    fn soluble_rhs(&self, s: &[S], s_f: &S) -> Vec<S> {
        settler::soluble_rhs(s, s_f, &self.velocities())
    }
    fn velocities(&self) -> settler::Velocities<S> {
        settler::Velocities {
            v_in: self.qf.clone() / settler::AREA,
            v_up: self.qe.clone() / settler::AREA,
            v_dn: self.qu / settler::AREA,
        }
    }
}

/// Reference steady state (145 states) from shared/models/bsm1.json
/// `spec_simulation_independent_check.steady_state_vector_145`.
pub const REFERENCE_STEADY_STATE: [f64; NX] = [
    29.999999999999982,
    2.8082131164895436,
    1149.1252007246292,
    82.13490786830302,
    2551.7657651283716,
    148.38942955857863,
    448.8518757476882,
    0.004298443334112577,
    5.369940104247788,
    7.917884422265738,
    1.2166404687024734,
    5.284889399307687,
    4.927710308429853,
    29.999999999999982,
    1.4587939912969734,
    1149.125200724803,
    76.38618684422005,
    2553.3850919585757,
    148.30914106900923,
    449.5227472513921,
    6.31319111511207e-05,
    3.661967287379957,
    8.344414744809653,
    0.8820647657943262,
    5.029087338895319,
    5.080174818387834,
    29.999999999999982,
    1.1495418175487522,
    1149.125200725035,
    64.8549220781306,
    2557.1314314928436,
    148.9412592869372,
    450.4183550099448,
    1.7183777975580543,
    6.540882082732281,
    5.547945063613146,
    0.8288868204237716,
    4.39242769819227,
    4.674790212920061,
    29.999999999999982,
    0.9953238892819471,
    1149.1252007252674,
    55.69398174739264,
    2559.1826300209223,
    149.52712306044515,
    451.3147081416839,
    2.4288837743562866,
    9.298998880052755,
    2.967385306450796,
    0.7667865614545235,
    3.8790101524800553,
    4.293456173314145,
    29.999999999999982,
    0.8894927997713976,
    1149.1252007255002,
    49.305586165784604,
    2559.343656834894,
    149.7971423899357,
    452.2111327394638,
    0.49094351640168277,
    10.415220124843737,
    1.7333314643472435,
    0.6882800048008532,
    3.527175471484135,
    4.125579381393107,
    29.999999999999975,
    0.8894927997711983,
    0.4909435164022388,
    10.415220124854075,
    1.7333314643328173,
    0.6882800048007535,
    4.125579381391337,
    12.49694989969575,
    29.999999999999975,
    0.889492799771243,
    0.4909435164021141,
    10.415220124851757,
    1.7333314643360531,
    0.6882800048007758,
    4.125579381391734,
    18.113213262445335,
    29.999999999999975,
    0.8894927997712875,
    0.4909435164019898,
    10.415220124849446,
    1.733331464339276,
    0.6882800048007981,
    4.1255793813921295,
    29.540227376739054,
    29.999999999999975,
    0.8894927997713318,
    0.49094351640186606,
    10.415220124847146,
    1.7333314643424864,
    0.6882800048008202,
    4.125579381392523,
    68.97805067418193,
    29.999999999999975,
    0.889492799771376,
    0.4909435164017428,
    10.415220124844854,
    1.733331464345684,
    0.6882800048008423,
    4.125579381392916,
    356.0747061915005,
    29.999999999999975,
    0.8894927997713336,
    0.490943516401861,
    10.415220124847052,
    1.7333314643426176,
    0.6882800048008211,
    4.125579381392539,
    356.07470619167594,
    29.999999999999975,
    0.8894927997712911,
    0.49094351640197964,
    10.415220124849258,
    1.7333314643395397,
    0.6882800048007999,
    4.1255793813921615,
    356.07470619150234,
    29.999999999999975,
    0.8894927997712485,
    0.49094351640209877,
    10.415220124851473,
    1.73333146433645,
    0.6882800048007786,
    4.125579381391783,
    356.07470619314137,
    29.999999999999975,
    0.8894927997712057,
    0.49094351640221834,
    10.415220124853695,
    1.7333314643333484,
    0.6882800048007571,
    4.125579381391402,
    356.0747061914478,
    29.999999999999975,
    0.8894927997711627,
    0.49094351640233835,
    10.415220124855926,
    1.733331464330235,
    0.6882800048007357,
    4.12557938139102,
    6393.984421216031,
];
