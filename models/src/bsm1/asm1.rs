//! ASM1 kinetics at 15 °C as used in BSM1 (Henze et al. 1987; shared/models/bsm1.md §2).
use crate::scalar::Scalar;

/// Component indices in the ASM1 order used everywhere (bsm1.md §2.1).
pub const SI: usize = 0;
pub const SS: usize = 1;
pub const XI: usize = 2;
pub const XS: usize = 3;
pub const XBH: usize = 4;
pub const XBA: usize = 5;
pub const XP: usize = 6;
pub const SO: usize = 7;
pub const SNO: usize = 8;
pub const SNH: usize = 9;
pub const SND: usize = 10;
pub const XND: usize = 11;
pub const SALK: usize = 12;
/// Number of ASM1 components.
pub const NC: usize = 13;
/// Component names in order.
pub const NAMES: [&str; NC] = [
    "SI", "SS", "XI", "XS", "XBH", "XBA", "XP", "SO", "SNO", "SNH", "SND", "XND", "SALK",
];

/// Stoichiometric and kinetic parameters at 15 °C (bsm1.md §2.2; identical in all sources).
pub const Y_A: f64 = 0.24;
pub const Y_H: f64 = 0.67;
pub const F_P: f64 = 0.08;
pub const I_XB: f64 = 0.08;
pub const I_XP: f64 = 0.06;
const MU_H: f64 = 4.0;
const K_S: f64 = 10.0;
const K_OH: f64 = 0.2;
const K_NO: f64 = 0.5;
const B_H: f64 = 0.3;
const ETA_G: f64 = 0.8;
const ETA_H: f64 = 0.8;
const K_H: f64 = 3.0;
const K_X: f64 = 0.1;
const MU_A: f64 = 0.5;
const K_NH: f64 = 1.0;
const B_A: f64 = 0.05;
const K_OA: f64 = 0.4;
const K_A: f64 = 0.05;

/// Conversion rates r_c = sum_j nu_{j,c} rho_j (g/(m^3 d)) of one completely mixed volume with
/// concentrations `z` (bsm1.md §2.3-2.5, exactly as asm1.c). `clip` applies the reference code's
/// max(z, 0) inside the rates; the smooth NLP variant passes `false` (the clip only acts on
/// negative concentrations, which bounds exclude).
pub fn rates<S: Scalar>(z: &[S], clip: bool) -> [S; NC] {
    let p = |c: usize| if clip { z[c].pos() } else { z[c].clone() };
    let (ss, xs, xbh, xba, so, sno, snh, snd, xnd) = (
        p(SS),
        p(XS),
        p(XBH),
        p(XBA),
        p(SO),
        p(SNO),
        p(SNH),
        p(SND),
        p(XND),
    );
    let monod = |s: &S, k: f64| s.clone() / (s.clone() + k);
    let inhib = |s: &S, k: f64| S::c(k) / (s.clone() + k);
    let rho1 = monod(&ss, K_S) * monod(&so, K_OH) * xbh.clone() * MU_H;
    let rho2 =
        monod(&ss, K_S) * inhib(&so, K_OH) * monod(&sno, K_NO) * xbh.clone() * (MU_H * ETA_G);
    let rho3 = monod(&snh, K_NH) * monod(&so, K_OA) * xba.clone() * MU_A;
    let rho4 = xbh.clone() * B_H;
    let rho5 = xba.clone() * B_A;
    let rho6 = snd * xbh.clone() * K_A;
    let ratio = xs.clone() / xbh.clone();
    let rho7 = ratio.clone() / (ratio + K_X)
        * (monod(&so, K_OH) + inhib(&so, K_OH) * monod(&sno, K_NO) * ETA_H)
        * xbh
        * K_H;
    let rho8 = rho7.clone() * xnd / xs;
    let decay = rho4.clone() + rho5.clone();
    let growth_h = rho1.clone() + rho2.clone();
    [
        S::c(0.0),
        -(growth_h.clone() / Y_H) + rho7.clone(),
        S::c(0.0),
        decay.clone() * (1.0 - F_P) - rho7,
        growth_h.clone() - rho4,
        rho3.clone() - rho5,
        decay.clone() * F_P,
        -(rho1.clone() * ((1.0 - Y_H) / Y_H)) - rho3.clone() * ((4.57 - Y_A) / Y_A),
        -(rho2.clone() * ((1.0 - Y_H) / (2.86 * Y_H))) + rho3.clone() / Y_A,
        -(growth_h * I_XB) - rho3.clone() * (I_XB + 1.0 / Y_A) + rho6.clone(),
        -rho6.clone() + rho8.clone(),
        decay * (I_XB - F_P * I_XP) - rho8,
        -(rho1 * (I_XB / 14.0)) + rho2 * ((1.0 - Y_H) / (14.0 * 2.86 * Y_H) - I_XB / 14.0)
            - rho3 * (I_XB / 14.0 + 1.0 / (7.0 * Y_A))
            + rho6 / 14.0,
    ]
}
