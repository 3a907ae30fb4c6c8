//! The scalar type plant equations are written over: `f64` for simulation and `Sx` (CasADi
//! symbols) for NLPs and exact Jacobians. A plant's equations are written once against
//! [`Scalar`]; the same code then evaluates numerically and builds symbolic graphs.
use std::ops::{Add, Div, Mul, Neg, Sub};

use casadi_ffi::{Expr, Sx};

/// Arithmetic and elementary functions needed by the plant models.
pub trait Scalar:
    Clone
    + std::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// A constant.
    fn c(v: f64) -> Self;
    fn exp(&self) -> Self;
    fn ln(&self) -> Self;
    fn sqrt(&self) -> Self;
    /// `self^e` for a constant exponent.
    fn powf(&self, e: f64) -> Self;
    fn tanh(&self) -> Self;
    fn abs(&self) -> Self;
    fn min(&self, other: &Self) -> Self;
    fn max(&self, other: &Self) -> Self;
    /// `if a <= b { then } else { otherwise }` (a hard switch; symbolic: CasADi `if_else`).
    fn if_le(a: &Self, b: &Self, then: Self, otherwise: Self) -> Self;

    fn sq(&self) -> Self {
        self.clone() * self.clone()
    }
    /// max(self, 0).
    fn pos(&self) -> Self {
        self.max(&Self::c(0.0))
    }
}

impl Scalar for f64 {
    fn c(v: f64) -> Self {
        v
    }
    fn exp(&self) -> Self {
        f64::exp(*self)
    }
    fn ln(&self) -> Self {
        f64::ln(*self)
    }
    fn sqrt(&self) -> Self {
        f64::sqrt(*self)
    }
    fn powf(&self, e: f64) -> Self {
        f64::powf(*self, e)
    }
    fn tanh(&self) -> Self {
        f64::tanh(*self)
    }
    fn abs(&self) -> Self {
        f64::abs(*self)
    }
    fn min(&self, other: &Self) -> Self {
        f64::min(*self, *other)
    }
    fn max(&self, other: &Self) -> Self {
        f64::max(*self, *other)
    }
    fn if_le(a: &Self, b: &Self, then: Self, otherwise: Self) -> Self {
        if a <= b {
            then
        } else {
            otherwise
        }
    }
}

impl Scalar for Sx {
    fn c(v: f64) -> Self {
        Sx::constant(v)
    }
    fn exp(&self) -> Self {
        Expr::exp(self)
    }
    fn ln(&self) -> Self {
        Expr::ln(self)
    }
    fn sqrt(&self) -> Self {
        Expr::sqrt(self)
    }
    fn powf(&self, e: f64) -> Self {
        Expr::powf(self, e)
    }
    fn tanh(&self) -> Self {
        Expr::tanh(self)
    }
    fn abs(&self) -> Self {
        Expr::abs(self)
    }
    fn min(&self, other: &Self) -> Self {
        self.fmin(other)
    }
    fn max(&self, other: &Self) -> Self {
        self.fmax(other)
    }
    fn if_le(a: &Self, b: &Self, then: Self, otherwise: Self) -> Self {
        let cond = a.binary(casadi_ffi::Binary::Le, b);
        Sx::if_else(&cond, &then, &otherwise).expect("if_else on 1x1 operands")
    }
    fn sq(&self) -> Self {
        Expr::sq(self)
    }
}

/// Smooth approximations of the non-smooth primitives, for gradient-based optimisers.
///
/// With width `eps > 0`:
/// - `smooth_max(a, b) = (a + b + sqrt((a - b)^2 + eps^2)) / 2` (error at most eps/2, C-infinity),
/// - `smooth_min(a, b) = (a + b - sqrt((a - b)^2 + eps^2)) / 2`,
/// - `smooth_step(a <= b) = (1 - tanh((a - b) / eps)) / 2` (a logistic switch).
pub mod smooth {
    use super::Scalar;

    pub fn max<S: Scalar>(a: &S, b: &S, eps: f64) -> S {
        let d = a.clone() - b.clone();
        (a.clone() + b.clone() + (d.sq() + eps * eps).sqrt()) * 0.5
    }
    pub fn min<S: Scalar>(a: &S, b: &S, eps: f64) -> S {
        let d = a.clone() - b.clone();
        (a.clone() + b.clone() - (d.sq() + eps * eps).sqrt()) * 0.5
    }
    /// Weight of the `a <= b` branch, in (0, 1).
    pub fn le_weight<S: Scalar>(a: &S, b: &S, eps: f64) -> S {
        -(((a.clone() - b.clone()) / eps).tanh() - 1.0) * 0.5
    }
    /// `sqrt(a^2 + eps^2)`, a smooth |a| (error at most eps).
    pub fn abs<S: Scalar>(a: &S, eps: f64) -> S {
        (a.sq() + eps * eps).sqrt()
    }
}
