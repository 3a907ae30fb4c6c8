//! HS071, written once for the NLP tests of both crates (casadi-ffi's tests use it as
//! `mod common;`, the root crate's tests/crosscheck.rs through `#[path]`).
#![allow(dead_code)]
use casadi_ffi::{Expr, NlpInput, Sx};

/// HS071's published optimum (Hock & Schittkowski problem 71; Ipopt's documentation, "The Hock
/// & Schittkowski 71"): f* = 17.0140173 at x* = (1, 4.7429994, 3.8211503, 1.3794082).
pub const F_STAR: f64 = 17.0140173;
pub const X_STAR: [f64; 4] = [1.0, 4.7429994, 3.8211503, 1.3794082];

/// Hock–Schittkowski problem 71 with a parameter p on the last term (p = 1 is the published
/// problem): min x1 x4 (x1 + x2 + x3) + p x3  s.t. x1 x2 x3 x4 >= 25, sum x_i^2 = 40,
/// 1 <= x <= 5, from x0 = (1, 5, 5, 1). Returns (x, p, f, g, input).
pub fn hs071() -> (Sx, Sx, Sx, Sx, NlpInput) {
    let x = Sx::sym("x", 4, 1).unwrap();
    let p = Sx::sym("p", 1, 1).unwrap();
    let e = x.elements().unwrap();
    let f = &e[0] * &e[3] * (&e[0] + &e[1] + &e[2]) + &e[2] * &p;
    let g = Sx::vertcat(&[&e[0] * &e[1] * &e[2] * &e[3], x.sq().sum()]).unwrap();
    let input = NlpInput {
        x0: vec![1.0, 5.0, 5.0, 1.0],
        p: vec![1.0],
        lbx: vec![1.0; 4],
        ubx: vec![5.0; 4],
        lbg: vec![25.0, 40.0],
        ubg: vec![f64::INFINITY, 40.0],
        lam_x0: None,
        lam_g0: None,
    };
    (x, p, f, g, input)
}
