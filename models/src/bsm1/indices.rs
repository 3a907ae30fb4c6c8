//! BSM1 performance indices with the 2008 formulas (bsm1.md §9): instantaneous rates for stage
//! costs and run averages over a simulated trajectory.
//!
//! - eq(t)  = (2 TSS_e + COD_e + 30 SNKj_e + 10 SNO_e + 2 BOD5_e) Qe / 1000         [kg PU/d]
//! - ae(t)  = S_O,sat / 1800 * sum_i V_i KLa_i                                      [kWh/d]
//! - pe(t)  = 0.004 Qa + 0.008 Qr + 0.05 Qw                                         [kWh/d]
//! - me(t)  = 24 * sum_i 0.005 V_i [KLa_i < 20]                                     [kWh/d]
//! - sp(t)  = TSS_u Qw / 1000 (+ dM_TSS/dt / 1000 in run averages)                   [kg SS/d]
//! - oci(t) = ae + pe + 5 sp + 3 ec + me, ec = 0
use super::{asm1, out, KLA_FIXED, QR, QW, SO_SAT, VOLUMES};
use crate::scalar::{smooth, Scalar};

const B_SS: f64 = 2.0;
const B_COD: f64 = 1.0;
const B_NKJ: f64 = 30.0;
const B_NO: f64 = 10.0;
const B_BOD5: f64 = 2.0;
/// ME switches on below this KLa (1/d); the smooth variant blends over +-1 1/d.
const ME_KLA: f64 = 20.0;
const ME_WIDTH: f64 = 1.0;

/// Effluent quantities from the effluent composition (13 components).
pub struct EffluentQuality<S> {
    pub tss: S,
    pub cod: S,
    pub snkj: S,
    pub sno: S,
    pub bod5: S,
}

pub fn effluent_quality<S: Scalar>(e: &[S], tss: &S) -> EffluentQuality<S> {
    use asm1::*;
    let c = |k: usize| e[k].clone();
    EffluentQuality {
        tss: tss.clone(),
        cod: c(SS) + c(SI) + c(XS) + c(XI) + c(XBH) + c(XBA) + c(XP),
        snkj: c(SNH) + c(SND) + c(XND) + (c(XBH) + c(XBA)) * I_XB + (c(XP) + c(XI)) * I_XP,
        sno: c(SNO),
        bod5: (c(SS) + c(XS) + (c(XBH) + c(XBA)) * (1.0 - F_P)) * 0.25,
    }
}

/// eq(t) in kg PU/d from the 41 outputs and the effluent flow Qe (m^3/d).
pub fn eq_rate<S: Scalar>(y: &[S], qe: f64) -> S {
    let q = effluent_quality(
        &y[out::EFFLUENT..out::EFFLUENT + asm1::NC],
        &y[out::SETTLER_TSS],
    );
    (q.tss * B_SS + q.cod * B_COD + q.snkj * B_NKJ + q.sno * B_NO + q.bod5 * B_BOD5) * (qe / 1000.0)
}

pub fn ae_rate<S: Scalar>(kla5: &S) -> S {
    let fixed: f64 = (0..4).map(|i| VOLUMES[i] * KLA_FIXED[i]).sum();
    (kla5.clone() * VOLUMES[4] + fixed) * (SO_SAT / 1800.0)
}

pub fn pe_rate<S: Scalar>(qa: &S) -> S {
    qa.clone() * 0.004 + (0.008 * QR + 0.05 * QW)
}

pub fn me_rate<S: Scalar>(kla5: &S, smooth_switch: bool) -> S {
    let fixed: f64 = (0..4)
        .filter(|&i| KLA_FIXED[i] < ME_KLA)
        .map(|i| 24.0 * 0.005 * VOLUMES[i])
        .sum();
    let w = if smooth_switch {
        // Weight of KLa5 < 20 (equal to le_weight(KLa5, 20)).
        smooth::le_weight(kla5, &S::c(ME_KLA), ME_WIDTH)
    } else {
        // [KLa5 < 20] written as "20 <= KLa5 ? 0 : 1".
        S::if_le(&S::c(ME_KLA), kla5, S::c(0.0), S::c(1.0))
    };
    w * (24.0 * 0.005 * VOLUMES[4]) + fixed
}

/// Waste-sludge part of sp(t): TSS_u Qw / 1000.
pub fn sp_waste_rate<S: Scalar>(y: &[S]) -> S {
    y[out::SETTLER_TSS + 9].clone() * (QW / 1000.0)
}

/// oci(t) without the sludge-mass accumulation term (it telescopes over a horizon).
pub fn oci_rate<S: Scalar>(y: &[S], u: &[S], smooth_switch: bool) -> S {
    ae_rate(&u[0]) + pe_rate(&u[1]) + sp_waste_rate(y) * 5.0 + me_rate(&u[0], smooth_switch)
}

/// Run averages of the indices over a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Performance {
    pub eq: f64,
    pub ae: f64,
    pub pe: f64,
    pub me: f64,
    pub sp: f64,
    pub oci: f64,
    /// Evaluation period (d).
    pub period: f64,
}

/// One sample of a trajectory for [`Performance::evaluate`]: time (d), outputs, inputs, Qe.
pub struct Sample<'a> {
    pub t: f64,
    pub y: &'a [f64],
    pub u: &'a [f64],
    pub qe: f64,
}

impl Performance {
    /// Trapezoidal averages over the samples (inputs are taken as given at each sample; use a
    /// fine grid for piecewise-constant inputs). SP includes the sludge-mass change
    /// (M(t_f) - M(t_0)) / T. A single sample gives the instantaneous values (steady state).
    pub fn evaluate(samples: &[Sample<'_>]) -> Performance {
        let rates = |s: &Sample<'_>| -> [f64; 5] {
            let kla5 = s.u[0];
            [
                eq_rate(s.y, s.qe),
                ae_rate(&kla5),
                pe_rate(&s.u[1]),
                me_rate(&kla5, false),
                sp_waste_rate(s.y),
            ]
        };
        let n = samples.len();
        if n == 1 {
            let r = rates(&samples[0]);
            let oci = r[1] + r[2] + 5.0 * r[4] + r[3];
            return Performance {
                eq: r[0],
                ae: r[1],
                pe: r[2],
                me: r[3],
                sp: r[4],
                oci,
                period: 0.0,
            };
        }
        let mut acc = [0.0; 5];
        for w in samples.windows(2) {
            let (a, b) = (rates(&w[0]), rates(&w[1]));
            let dt = w[1].t - w[0].t;
            for k in 0..5 {
                acc[k] += 0.5 * (a[k] + b[k]) * dt;
            }
        }
        let period = samples[n - 1].t - samples[0].t;
        let avg: Vec<f64> = acc.iter().map(|v| v / period).collect();
        let dm =
            super::Bsm1::sludge_mass(samples[n - 1].y) - super::Bsm1::sludge_mass(samples[0].y);
        let sp = avg[4] + dm / period;
        let oci = avg[1] + avg[2] + 5.0 * sp + avg[3];
        Performance {
            eq: avg[0],
            ae: avg[1],
            pe: avg[2],
            me: avg[3],
            sp,
            oci,
            period,
        }
    }
}
