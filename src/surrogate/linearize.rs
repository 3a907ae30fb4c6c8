//! Exact linearisation of a plant with CasADi Jacobians:
//! f(x, u) ~ f_i + A_i (x - x_i) + B_i (u - u_i),  g(x, u) ~ g_i + C_i (x - x_i) + D_i (u - u_i),
//! at the disturbance d_i; with the disturbance Jacobians (the influent-input TPWL models)
//! also + B_w,i (d - d_i) and + D_w,i (d - d_i).
use anyhow::Result;
use casadi_ffi::{Expr, Function, Sx};
use models::DynPlant;
use serde::{Deserialize, Serialize};

use super::linalg::{self, Mat};

/// One linearisation point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinPoint {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub d: Vec<f64>,
    pub f: Vec<f64>,
    pub g: Vec<f64>,
    #[serde(with = "linalg::rows")]
    pub a: Mat,
    #[serde(with = "linalg::rows")]
    pub b: Mat,
    #[serde(with = "linalg::rows")]
    pub c: Mat,
    #[serde(with = "linalg::rows")]
    pub dm: Mat,
    /// df/dd and dg/dd (nx x nd, ny x nd) with [`Linearizer::with_disturbance`]; 0 x 0 otherwise.
    #[serde(
        default = "linalg::empty",
        with = "linalg::rows",
        skip_serializing_if = "linalg::is_empty"
    )]
    pub bw: Mat,
    #[serde(
        default = "linalg::empty",
        with = "linalg::rows",
        skip_serializing_if = "linalg::is_empty"
    )]
    pub dw: Mat,
}

/// Builds the Jacobian Function once; evaluates it at any point.
pub struct Linearizer {
    fun: Function,
    nx: usize,
    nu: usize,
    ny: usize,
    /// nd when the disturbance Jacobians are computed, 0 otherwise.
    nd: usize,
}

impl Linearizer {
    pub fn new(plant: &dyn DynPlant) -> Result<Self> {
        Self::build(plant, false)
    }

    /// A linearizer that also returns df/dd and dg/dd (B_w, D_w).
    pub fn with_disturbance(plant: &dyn DynPlant) -> Result<Self> {
        Self::build(plant, true)
    }

    fn build(plant: &dyn DynPlant, disturbance: bool) -> Result<Self> {
        let x = Sx::sym("x", plant.nx(), 1)?;
        let u = Sx::sym("u", plant.nu(), 1)?;
        let d = Sx::sym("d", plant.nd(), 1)?;
        let f = plant.rhs_sx(&x, &u, &d)?;
        let g = plant.output_sx(&x, &u, &d)?;
        // Jacobians come back as nonzeros and are scattered into dense matrices in `at`.
        let mut outs = vec![
            ("f", f.clone()),
            ("g", g.clone()),
            ("A", f.jacobian(&x)?),
            ("B", f.jacobian(&u)?),
            ("C", g.jacobian(&x)?),
            ("D", g.jacobian(&u)?),
        ];
        let nd = if disturbance && plant.nd() > 0 {
            outs.push(("Bw", f.jacobian(&d)?));
            outs.push(("Dw", g.jacobian(&d)?));
            plant.nd()
        } else {
            0
        };
        let out_refs: Vec<(&str, &Sx)> = outs.iter().map(|(n, e)| (*n, e)).collect();
        let fun = Function::new(
            &casadi_ffi::sanitize_name(&format!("{}_linearize", plant.name())),
            &[("x", &x), ("u", &u), ("d", &d)],
            &out_refs,
        )?;
        Ok(Linearizer {
            fun,
            nx: plant.nx(),
            nu: plant.nu(),
            ny: plant.ny(),
            nd,
        })
    }

    pub fn at(&self, x: &[f64], u: &[f64], d: &[f64]) -> Result<LinPoint> {
        let res = self.fun.eval(&[x, u, d])?;
        let dense = |k: usize, rows: usize, cols: usize| -> Result<Mat> {
            let sp = self.fun.sparsity_out(k)?;
            let mut m = Mat::zeros(rows, cols);
            for (n, (i, j)) in sp.triplets().into_iter().enumerate() {
                m[(i, j)] = res[k][n];
            }
            Ok(m)
        };
        Ok(LinPoint {
            x: x.to_vec(),
            u: u.to_vec(),
            d: d.to_vec(),
            f: dense(0, self.nx, 1)?.data.into(),
            g: dense(1, self.ny, 1)?.data.into(),
            a: dense(2, self.nx, self.nx)?,
            b: dense(3, self.nx, self.nu)?,
            c: dense(4, self.ny, self.nx)?,
            dm: dense(5, self.ny, self.nu)?,
            bw: if self.nd > 0 {
                dense(6, self.nx, self.nd)?
            } else {
                linalg::empty()
            },
            dw: if self.nd > 0 {
                dense(7, self.ny, self.nd)?
            } else {
                linalg::empty()
            },
        })
    }
}
