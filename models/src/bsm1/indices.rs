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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bsm1::{out, NY};

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    /// Outputs with only the settler's top and bottom layers and the reactor TSS set: the
    /// effluent composition is zero, so eq = 2 TSS_top Qe / 1000 (the B_SS term alone).
    fn outputs(top: f64, bottom: f64, reactor_tss: f64) -> Vec<f64> {
        let mut y = vec![0.0; NY];
        y[out::SETTLER_TSS] = top;
        y[out::SETTLER_TSS + 9] = bottom;
        for k in 0..5 {
            y[out::REACTOR_TSS + k] = reactor_tss;
        }
        y
    }

    /// Three samples at t = 0, 1, 3 d (unequal intervals, so each interval's weight matters),
    /// KLa5 = 84, 84, 10 (ME's switch flips in the second interval), Qa = 55338, 30000, 92230,
    /// Qe = 18000, 18000, 20000, TSS_top = 12, 14, 10, TSS_bottom = 6000, 6400, 7000, reactor
    /// TSS 3000, 3000, 3100. Hand computation, trapezoid over T = 3 d:
    /// - AE: ae(k) = 8/1800 (2*1333*240 + 1333 k) = 3341.38667, 3341.38667, 2902.97778;
    ///   (3341.38667 + (3341.38667 + 2902.97778)) / 3 = 8/1800 (3*639840 + 1333*178) / 3 = 3195.25037
    /// - PE: 0.004 Qa + 0.008*18446 + 0.05*385 = 388.17, 286.818, 535.738;
    ///   (337.494 + 822.556) / 3 = 386.68333
    /// - ME: 240 (reactors 1, 2 at KLa 0) + 159.96 when KLa5 < 20: 240, 240, 399.96;
    ///   (240 + 639.96) / 3 = 293.32
    /// - SP: TSS_u Qw / 1000 = 2310, 2464, 2695 -> (2387 + 5159) / 3 = 2515.33333, plus the
    ///   sludge-mass change (100 * 5999 m^3 + (7010 - 6012) * 1500 m^2 * 0.4 m) / 1000 =
    ///   1198.7 kg over 3 d = 399.56667: SP = 2914.9
    /// - EQ: 2 TSS_top Qe / 1000 = 432, 504, 400 -> (468 + 904) / 3 = 457.33333
    /// - OCI = AE + PE + 5 SP + ME = 18449.75370
    #[test]
    fn run_averages_match_hand_computed_integrals() {
        let ys = [
            outputs(12.0, 6000.0, 3000.0),
            outputs(14.0, 6400.0, 3000.0),
            outputs(10.0, 7000.0, 3100.0),
        ];
        let us = [[84.0, 55338.0], [84.0, 30000.0], [10.0, 92230.0]];
        let (ts, qe) = ([0.0, 1.0, 3.0], [18000.0, 18000.0, 20000.0]);
        let samples: Vec<Sample<'_>> = (0..3)
            .map(|i| Sample {
                t: ts[i],
                y: &ys[i],
                u: &us[i],
                qe: qe[i],
            })
            .collect();
        let p = Performance::evaluate(&samples);
        assert_eq!(p.period, 3.0);
        for (name, got, want) in [
            (
                "AE",
                p.ae,
                8.0 / 1800.0 * (3.0 * 639840.0 + 1333.0 * 178.0) / 3.0,
            ),
            ("PE", p.pe, 386.683_333_333_333_4),
            ("ME", p.me, 293.32),
            ("SP", p.sp, 2914.9),
            ("SP (terms)", p.sp, 7546.0 / 3.0 + 1198.7 / 3.0),
            ("EQ", p.eq, 1372.0 / 3.0),
            ("OCI", p.oci, 18_449.753_703_703_7),
        ] {
            assert!(rel(got, want) < 1e-13, "{name} = {got}, hand value {want}");
        }
        // The same series without the sludge-mass change would give SP = 2515.33 (a wrong
        // sign or a missing term is 16 % off).
        assert!(rel(p.sp - 1198.7 / 3.0, 7546.0 / 3.0) < 1e-13);
    }

    /// A single sample is the instantaneous rate (steady state, no mass term, period 0).
    #[test]
    fn one_sample_gives_the_rates() {
        let y = outputs(12.0, 6000.0, 3000.0);
        let u = [84.0, 55338.0];
        let p = Performance::evaluate(&[Sample {
            t: 5.0,
            y: &y,
            u: &u,
            qe: 18000.0,
        }]);
        assert_eq!(p.period, 0.0);
        assert!(rel(p.sp, 2310.0) < 1e-14, "{}", p.sp);
        assert!(rel(p.eq, 432.0) < 1e-14, "{}", p.eq);
        assert!(rel(p.pe, 388.17) < 1e-14, "{}", p.pe);
    }

    /// The smooth ME switch, w = (1 - tanh((KLa5 - 20) / 1)) / 2 on reactor 5's 159.96 kWh/d:
    /// 319.98 at KLa5 = 20, 240 + 159.96 (1 - tanh 1) / 2 = 259.06770 at 21 and 380.89230 at 19;
    /// beyond +-20 1/d from the switch it equals the exact indicator to 1e-12.
    #[test]
    fn smooth_me_switch_matches_hand_values() {
        for (k, want) in [
            (20.0, 319.98),
            (21.0, 259.067_699_406_657_9),
            (19.0, 380.892_300_593_342),
        ] {
            let got = me_rate(&k, true);
            assert!(rel(got, want) < 1e-13, "ME({k}) = {got}, hand value {want}");
        }
        for k in [0.0, 5.0, 19.99, 20.0, 40.0, 84.0, 240.0] {
            let exact = me_rate(&k, false);
            let want = if k < 20.0 { 399.96 } else { 240.0 };
            assert!(rel(exact, want) < 1e-14, "exact ME({k}) = {exact}");
            if (k - 20.0f64).abs() >= 20.0 {
                assert!((me_rate(&k, true) - exact).abs() < 1e-12, "ME({k})");
            }
        }
    }
}
