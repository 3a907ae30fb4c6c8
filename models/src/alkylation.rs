//! Benzene alkylation with ethylene: three alkylation CSTRs, a flash separator (vessel 4) and a
//! transalkylation CSTR (vessel 5); 25 states, 7 normalised inputs, time in seconds.
//!
//! Source: Liu, Chen, Muñoz de la Peña, Christofides, AIChE J 56(8):2137-2149 (2010), as coded in
//! the group's Java implementation (github davidchilin/SimplifiedMDMPC @ ba4e95d); restated with
//! every parameter in `shared/models/alkylation.md`, whose section numbers are cited below.
//!
//! Choices documented here:
//! - **Flow-consistent variant** (spec 2.1): the manipulated ethylene feeds change the downstream
//!   flows, F5 = F3 + F4, F7 = F5 + F6, F8 = F7 + F9 - Fr. The code-literal variant keeps F5, F7,
//!   F8 nominal; only the consistent one reproduces the study's economic optimum y_s = 5526.
//! - Fractional-order rates use max(C, 0) (spec 2.3) so that no evaluation takes a fractional
//!   power of a negative number.
//! - The economic cost's |Q_j| is evaluated as sqrt(Q_j^2 + eps^2) with eps = 1 J/s in every
//!   evaluation (f64 and symbolic alike). Within the input bounds every Q_j keeps its sign and
//!   |Q_j| >= 3.65e6 J/s, so the relative difference to |Q_j| is below 4e-14.
use crate::plant::{OperatingPoint, Plant, PlantInfo};
use crate::scalar::{smooth, Scalar};

/// Gas constant, J/(mol K).
const R: f64 = 8.314;
const DH1: f64 = -153552.8;
const DH2: f64 = -118407.2;
const DH3: f64 = 414148.0;
/// Feed temperature of every fresh feed, K.
const T0: f64 = 473.0;
const V: [f64; 5] = [1.0, 1.0, 1.0, 3.0, 1.0];
const F1: f64 = 7.1e-3;
const F2: f64 = 8.697e-4;
const F4S: f64 = 8.697e-4;
const F6S: f64 = 8.697e-4;
const F10: f64 = 2.31e-3;
const FR: f64 = 0.012;
const RATIO: f64 = 0.5;
const K_VAP: f64 = 0.8;
/// Pure-component molar densities (A, B, C, D), mol/m^3.
const C0: [f64; 4] = [11264.1, 20282.1, 8174.0, 6485.0];
/// Enthalpies at Tref (A, B, C, D), J/mol.
const H0: [f64; 4] = [74364.49, 59110.13, 20181.76, -28899.88];
const TREF: f64 = 450.0;
const CP: [f64; 4] = [184.6, 59.1, 247.0, 301.3];
const HV: [f64; 4] = [30.73e3, 13.5e3, 42.26e3, 45.5e3];
/// Relative volatility alpha_i = a_i T4 + b_i.
const ALPHA_A: [f64; 4] = [0.0449, 0.0260, 0.0065, 0.0058];
const ALPHA_B: [f64; 4] = [10.0, 10.0, 0.5, 0.25];
/// Nominal heat inputs Q1s..Q5s, J/s.
pub const Q_S: [f64; 5] = [-4.4e6, -4.6e6, -4.7e6, 9.2e6, 5.9e6];
/// Deviation bounds of the normalised inputs: Q1..Q5 in J/s, F4 and F6 in m^3/s (= 1/C_B0).
pub const U_MAX: [f64; 7] = [7.5e5, 5e5, 5e5, 6e5, 5e5, 1.0 / 20282.1, 1.0 / 20282.1];
/// Economic weights of l_e = -ALPHA F8 C_C4 + BETA sum |Q_j| (study: 200 and 5e-4).
pub const ECON_ALPHA: f64 = 200.0;
pub const ECON_BETA: f64 = 5e-4;
const ABS_EPS: f64 = 1.0;

/// Published steady state for u = 0 (spec section 4, from SetPoint.txt).
pub const X_S: [f64; 25] = [
    9101.449256434247,
    22.15055720303817,
    1119.6764675411769,
    219.96552481399863,
    477.2402373901432,
    7547.987867169671,
    23.459866499871797,
    1908.0761166659493,
    373.10110492899355,
    476.9691193732111,
    6163.248259076982,
    24.843334912868226,
    2615.971271684374,
    505.77530778532065,
    473.47436149799086,
    1722.8516789696826,
    13.671050219450837,
    5473.14302903575,
    704.3855201314492,
    470.6036821529674,
    5746.85562571164,
    3.995014725834312,
    3830.4114931304334,
    153.6778171643746,
    478.2753908270515,
];

/// Index of the output state C_C4 (ethylbenzene in the separator).
pub const IDX_CC4: usize = 17;

/// The alkylation plant (flow-consistent variant).
#[derive(Debug, Clone, Default)]
pub struct Alkylation;

/// Physical flows for given normalised ethylene feeds.
struct Flows<S> {
    f3: f64,
    f4: S,
    f5: S,
    f6: S,
    f7: S,
    f8: S,
    f9: f64,
    fr1: f64,
    fr2: f64,
}

fn flows<S: Scalar>(u: &[S]) -> Flows<S> {
    let f4 = u[5].clone() * U_MAX[5] + F4S;
    let f6 = u[6].clone() * U_MAX[6] + F6S;
    let fr1 = RATIO * FR;
    let fr2 = (1.0 - RATIO) * FR;
    let f3 = F1 + F2 + fr2;
    let f5 = f4.clone() + f3;
    let f7 = f5.clone() + f6.clone();
    let f9 = fr1 + F10;
    let f8 = f7.clone() + (f9 - FR);
    Flows {
        f3,
        f4,
        f5,
        f6,
        f7,
        f8,
        f9,
        fr1,
        fr2,
    }
}

/// Molar enthalpy h_i(T) = H_i0 + Cp_i (T - Tref).
fn h<S: Scalar>(i: usize, t: &S) -> S {
    (t.clone() - TREF) * CP[i] + H0[i]
}

/// Molar enthalpy of a fresh feed at T0.
fn h_feed(i: usize) -> f64 {
    H0[i] + CP[i] * (T0 - TREF)
}

/// H(n, T) = sum_i n_i h_i(T).
fn big_h<S: Scalar>(n: &[S], t: &S) -> S {
    let mut acc = n[0].clone() * h(0, t);
    for i in 1..4 {
        acc = acc + n[i].clone() * h(i, t);
    }
    acc
}

fn capacity<S: Scalar>(c: &[S], v: f64) -> S {
    (c[0].clone() * CP[0] + c[1].clone() * CP[1] + c[2].clone() * CP[2] + c[3].clone() * CP[3]) * v
}

fn arrhenius<S: Scalar>(k0: f64, e: f64, t: &S) -> S {
    (S::c(-e / R) / t.clone()).exp() * k0
}

/// r1 = 0.084 exp(-9502/RT) C_A^0.32 C_B^1.5.
fn r1<S: Scalar>(c: &[S], t: &S) -> S {
    arrhenius(0.084, 9502.0, t) * c[0].pos().powf(0.32) * c[1].pos().powf(1.5)
}

/// r2 = 0.085 exp(-20643/RT) C_B^2.5 C_C^0.5 / (1 + kEB(T) C_D), kEB = 0.15202 exp(-3933/RT).
fn r2<S: Scalar>(c: &[S], t: &S) -> S {
    let keb = arrhenius(0.15202, 3933.0, t);
    arrhenius(0.085, 20643.0, t) * c[1].pos().powf(2.5) * c[2].pos().powf(0.5)
        / (keb * c[3].clone() + 1.0)
}

/// r3 = 237.8/3.6 exp(-61280/RT) C_A^1.0218 C_D / (1 + 0.4901 exp(-50870/RT) C_A).
fn r3<S: Scalar>(c: &[S], t: &S) -> S {
    let inhib = arrhenius(0.4901, 50870.0, t) * c[0].clone() + 1.0;
    arrhenius(237.8 * 1000.0 / 3600.0, 61280.0, t) * c[0].pos().powf(1.0218) * c[3].clone() / inhib
}

impl Alkylation {
    /// Physical heat inputs Q_j = Q_js + u_j Qmax_j (J/s).
    pub fn heats<S: Scalar>(u: &[S]) -> Vec<S> {
        (0..5).map(|j| u[j].clone() * U_MAX[j] + Q_S[j]).collect()
    }

    /// Product flow F8 (m^3/s) for the normalised inputs (flow-consistent variant).
    pub fn f8<S: Scalar>(u: &[S]) -> S {
        flows(u).f8
    }

    /// The closed-loop start of the published code (InitPoint.txt, 8 % from x_s).
    pub fn initial_state_code() -> Vec<f64> {
        INIT_POINT.to_vec()
    }
}

/// InitPoint.txt of the published code (spec S3; `initial_state_code` in alkylation.json).
const INIT_POINT: [f64; 25] = [
    9099.418066063323,
    22.25731802665025,
    1120.6933888360566,
    220.22955860160326,
    475.83155697097334,
    7532.238992647228,
    23.328030473719508,
    1920.2574150551195,
    376.3915273644486,
    477.03904651828964,
    6142.372839484403,
    24.829793275532577,
    2633.2967253844545,
    509.80603074750763,
    472.759987078265,
    1711.7896954696919,
    13.58832167829073,
    5446.177791241422,
    743.0687074360393,
    467.8036244905155,
    5755.297940884698,
    4.186472360382533,
    3807.2857401239567,
    166.3907589063491,
    475.82727561466896,
];

impl PlantInfo for Alkylation {
    fn name(&self) -> &str {
        "alkylation"
    }
    fn nx(&self) -> usize {
        25
    }
    fn nu(&self) -> usize {
        7
    }
    fn ny(&self) -> usize {
        1
    }
    fn nd(&self) -> usize {
        0
    }
    fn time_unit(&self) -> &'static str {
        "s"
    }
    fn state_names(&self) -> Vec<String> {
        let mut v = Vec::new();
        for j in 1..=5 {
            for s in ["CA", "CB", "CC", "CD", "T"] {
                v.push(format!("{s}{j}"));
            }
        }
        v
    }
    fn input_names(&self) -> Vec<String> {
        ["uQ1", "uQ2", "uQ3", "uQ4", "uQ5", "uF4", "uF6"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }
    fn output_names(&self) -> Vec<String> {
        vec!["CC4".to_string()]
    }
    fn nominal(&self) -> OperatingPoint {
        OperatingPoint {
            x: X_S.to_vec(),
            u: vec![0.0; 7],
            d: vec![],
        }
    }
    fn input_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; 7], vec![1.0; 7])
    }
}

impl Plant for Alkylation {
    fn rhs<S: Scalar>(&self, x: &[S], u: &[S], _d: &[S]) -> Vec<S> {
        let fl = flows(u);
        let q = Self::heats(u);
        let c = |j: usize| &x[5 * j..5 * j + 4];
        let t = |j: usize| &x[5 * j + 4];
        let (c1, c2, c3, c4, c5) = (c(0), c(1), c(2), c(3), c(4));
        let (t1, t2, t3, t4, t5) = (t(0), t(1), t(2), t(3), t(4));

        // Flash separator split (spec 2.2).
        let n_in: Vec<S> = (0..4)
            .map(|i| fl.f7.clone() * c3[i].clone() + c5[i].clone() * fl.f9)
            .collect();
        let alpha: Vec<S> = (0..4)
            .map(|i| t4.clone() * ALPHA_A[i] + ALPHA_B[i])
            .collect();
        let n_sum = n_in[0].clone() + n_in[1].clone() + n_in[2].clone() + n_in[3].clone();
        let denom = (0..4)
            .map(|i| alpha[i].clone() * n_in[i].clone())
            .reduce(|a, b| a + b)
            .expect("4 terms");
        let n_r: Vec<S> = (0..4)
            .map(|i| n_sum.clone() * K_VAP * alpha[i].clone() * n_in[i].clone() / denom.clone())
            .collect();
        let v_r = (0..4)
            .map(|i| n_r[i].clone() / C0[i])
            .reduce(|a, b| a + b)
            .expect("4 terms");
        let c_r: Vec<S> = (0..4).map(|i| n_r[i].clone() / v_r.clone()).collect();

        let (r1_1, r1_2, r1_3) = (r1(c1, t1), r1(c2, t2), r1(c3, t3));
        let (r2_1, r2_2, r2_3, r2_5) = (r2(c1, t1), r2(c2, t2), r2(c3, t3), r2(c5, t5));
        let r3_5 = r3(c5, t5);

        let mut dx: Vec<S> = Vec::with_capacity(25);
        // CSTR-1 (spec 2.4).
        let inflow1 =
            |i: usize, feed: f64| (c_r[i].clone() * fl.fr2 - c1[i].clone() * fl.f3 + feed) / V[0];
        dx.push(inflow1(0, F1 * C0[0]) - r1_1.clone());
        dx.push(inflow1(1, F2 * C0[1]) - r1_1.clone() - r2_1.clone());
        dx.push(inflow1(2, 0.0) + r1_1.clone() - r2_1.clone());
        dx.push(inflow1(3, 0.0) + r2_1.clone());
        let e1 = q[0].clone()
            + F1 * C0[0] * h_feed(0)
            + F2 * C0[1] * h_feed(1)
            + big_h(&c_r, t4) * fl.fr2
            - r1_1.clone() * (DH1 * V[0])
            - r2_1.clone() * (DH2 * V[0])
            - big_h(c1, t1) * fl.f3;
        dx.push(e1 / capacity(c1, V[0]));
        // CSTR-2 and CSTR-3: same structure, upstream vessel and flows shifted.
        let cstr = |dx: &mut Vec<S>,
                    cu: &[S],
                    tu: &S,
                    fu: S,
                    cv: &[S],
                    tv: &S,
                    fout: S,
                    feed: S,
                    qv: S,
                    r1v: &S,
                    r2v: &S,
                    vol: f64| {
            let flow = |i: usize| (fu.clone() * cu[i].clone() - fout.clone() * cv[i].clone()) / vol;
            dx.push(flow(0) - r1v.clone());
            dx.push(flow(1) + feed.clone() * (C0[1] / vol) - r1v.clone() - r2v.clone());
            dx.push(flow(2) + r1v.clone() - r2v.clone());
            dx.push(flow(3) + r2v.clone());
            let e = qv + feed * (C0[1] * h_feed(1)) + big_h(cu, tu) * fu
                - r1v.clone() * (DH1 * vol)
                - r2v.clone() * (DH2 * vol)
                - big_h(cv, tv) * fout;
            dx.push(e / capacity(cv, vol));
        };
        cstr(
            &mut dx,
            c1,
            t1,
            S::c(fl.f3),
            c2,
            t2,
            fl.f5.clone(),
            fl.f4.clone(),
            q[1].clone(),
            &r1_2,
            &r2_2,
            V[1],
        );
        cstr(
            &mut dx,
            c2,
            t2,
            fl.f5.clone(),
            c3,
            t3,
            fl.f7.clone(),
            fl.f6.clone(),
            q[2].clone(),
            &r1_3,
            &r2_3,
            V[2],
        );
        // Separator (vessel 4).
        for i in 0..4 {
            dx.push((n_in[i].clone() - c_r[i].clone() * FR - fl.f8.clone() * c4[i].clone()) / V[3]);
        }
        let vap = (0..4)
            .map(|i| n_r[i].clone() * HV[i])
            .reduce(|a, b| a + b)
            .expect("4 terms");
        let e4 = q[3].clone() + big_h(c3, t3) * fl.f7.clone() + big_h(c5, t5) * fl.f9
            - big_h(c4, t4) * fl.f8.clone()
            - big_h(&n_r, t4)
            - vap;
        dx.push(e4 / capacity(c4, V[3]));
        // CSTR-4 (vessel 5): transalkylation r3 and, as coded, r2.
        let flow5 = |i: usize| (c_r[i].clone() * fl.fr1 - c5[i].clone() * fl.f9) / V[4];
        dx.push(flow5(0) - r3_5.clone());
        dx.push(flow5(1) - r2_5.clone());
        dx.push(flow5(2) + r3_5.clone() * 2.0 - r2_5.clone());
        dx.push(flow5(3) + F10 * C0[3] / V[4] - r3_5.clone() + r2_5.clone());
        let e5 = q[4].clone() + F10 * C0[3] * h_feed(3) + big_h(&c_r, t4) * fl.fr1
            - r3_5 * (DH3 * V[4])
            - r2_5 * (DH2 * V[4])
            - big_h(c5, t5) * fl.f9;
        dx.push(e5 / capacity(c5, V[4]));
        dx
    }

    fn output<S: Scalar>(&self, x: &[S], _u: &[S], _d: &[S]) -> Vec<S> {
        vec![x[IDX_CC4].clone()]
    }

    /// l_e = -200 F8 C_C4 + 5e-4 sum_j |Q_j| (per second).
    fn stage_cost<S: Scalar>(&self, y: &[S], u: &[S]) -> S {
        let heat = Self::heats(u)
            .iter()
            .map(|q| smooth::abs(q, ABS_EPS))
            .reduce(|a, b| a + b)
            .expect("5 heats");
        -(Self::f8(u) * y[0].clone()) * ECON_ALPHA + heat * ECON_BETA
    }
}
