//! The linearisation points of the multi-point BSM1 TPWL models on the validation signal
//! (docs/performance.md P56):
//!
//! ```text
//! cargo run --release --example tpwl_points -- CACHE_DIR [--points 4,5] [--beta 25]
//!     [--samples N] [--single] [--windows W]
//! ```
//!
//! CACHE_DIR holds the study's BSM1 training and validation data (`open-loop --plant bsm1`
//! writes them). For every TPWL model with s points (refitted on the training data, 0.1 s):
//! per point its training sample, input, scaled distance to the nominal state and to the
//! validation trajectory, how often it is the nearest point on the validation states, the
//! largest real part of the eigenvalues of A_i and the size of f_i; then the open-loop error
//! on the first N validation samples (default all) of the blended model at each sharpness
//! beta (25 is the study's), and with `--single` of each piece alone; with `--windows W` the
//! error and the dominant piece of the blended prediction per window of W samples; `--keep
//! i,j,..` restricts the model to those pieces (1-based), `--rule stable` chooses the points by
//! the stable rule, `--pod` adds the BSM1 POD-TPWL model of the same points. It also prints each
//! piece's local error |S^-1 (f - piece_i)| on the validation states (dominated by the fast
//! dissolved-oxygen states; not used in P56).
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use models::integrator::OdeOptions;
use models::simulate::{ConstantDisturbance, Simulator};
use models::{Bsm1, DynPlant, PlantInfo};
use mpc_compare::data::{DataSet, DataSpec};
use mpc_compare::pipeline::{ensure_data, open_loop_error, open_loop_error_unit};
use mpc_compare::surrogate::pod::{PodOrder, PodTpwl};
use mpc_compare::surrogate::tpwl::{PointRule, Tpwl, BETA};
use mpc_compare::surrogate::Surrogate;

/// Scaled mean squared distance (the TPWL models' delta).
use mpc_compare::surrogate::tpwl::scaled_dist2 as dist2;

/// Open-loop states and outputs of `model` on the first `n` samples of `val`; stops at the
/// first sample the integrator fails on or a scaled state deviation exceeds 1e3 (diverged).
fn simulate(
    model: &Tpwl,
    val: &DataSet,
    n: usize,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, Option<usize>) {
    let dist = ConstantDisturbance(model.nominal().d);
    let mut sim = match Simulator::new(model, OdeOptions::default()) {
        Ok(s) => s,
        Err(_) => return (vec![], vec![], Some(0)),
    };
    let mut x = val.x[0].clone();
    let (mut xs, mut ys) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let t0 = k as f64 * val.spec.ts;
        let far = x
            .iter()
            .zip(&model.x_nominal)
            .zip(&model.scale)
            .any(|((v, r), s)| !v.is_finite() || ((v - r) / s).abs() > 1e3);
        if far {
            return (xs, ys, Some(k));
        }
        let Ok(y) = model.output_f64(&x, &val.u[k], &[]) else {
            return (xs, ys, Some(k));
        };
        xs.push(x.clone());
        ys.push(y);
        if k + 1 < n
            && sim
                .advance(&mut x, &val.u[k], t0, t0 + val.spec.ts, &dist)
                .is_err()
        {
            return (xs, ys, Some(k + 1));
        }
    }
    (xs, ys, None)
}

/// The model with softmax sharpness `beta` instead of the study's (the weights use
/// BETA / spacing, so the spacing carries the change).
fn with_beta(m: &Tpwl, beta: f64) -> Tpwl {
    let mut out = m.clone();
    out.spacing = m.spacing * BETA / beta;
    out
}

/// The model reduced to its piece `i` (weight 1 everywhere).
fn single(m: &Tpwl, i: usize) -> Tpwl {
    let mut out = m.clone();
    out.points = vec![m.points[i].clone()];
    out.point_samples = vec![m.point_samples[i]];
    out.spacing = 1.0;
    out
}

/// The model reduced to the pieces `keep` (0-based), spacing recomputed over them.
fn subset(m: &Tpwl, keep: &[usize]) -> Tpwl {
    let mut out = m.clone();
    out.points = keep.iter().map(|&i| m.points[i].clone()).collect();
    out.point_samples = keep.iter().map(|&i| m.point_samples[i]).collect();
    let mut sp = f64::INFINITY;
    for a in 0..keep.len() {
        for b in a + 1..keep.len() {
            sp = sp.min(dist2(&out.points[a].x, &out.points[b].x, &m.scale));
        }
    }
    out.spacing = if sp.is_finite() { sp } else { 1.0 };
    out
}

fn errors(ys: &[Vec<f64>], val: &DataSet, train: &DataSet, start: usize) -> (f64, f64) {
    let n = ys.len();
    if n <= start {
        return (f64::NAN, f64::NAN);
    }
    (
        open_loop_error("bsm1", ys, &val.y[..n], start..n),
        open_loop_error_unit(ys, &val.y[..n], &train.y, start..n),
    )
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let mut cache = None;
    let mut points = vec![4usize, 5];
    let mut betas = vec![BETA];
    let mut samples = None;
    let mut singles = false;
    let mut windows: Option<usize> = None;
    let mut keep: Option<Vec<usize>> = None;
    let mut rule = PointRule::Distance;
    let mut pod = false;
    let list = |v: Option<String>, what: &str| -> Result<Vec<String>> {
        Ok(v.with_context(|| format!("{what} needs a list"))?
            .split(',')
            .map(String::from)
            .collect())
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--points" => {
                points = list(args.next(), "--points")?
                    .iter()
                    .map(|s| s.parse())
                    .collect::<Result<_, _>>()?
            }
            "--beta" => {
                betas = list(args.next(), "--beta")?
                    .iter()
                    .map(|s| s.parse())
                    .collect::<Result<_, _>>()?
            }
            "--samples" => samples = Some(args.next().context("--samples needs N")?.parse()?),
            "--windows" => windows = Some(args.next().context("--windows needs W")?.parse()?),
            "--single" => singles = true,
            "--pod" => pod = true,
            "--rule" => rule = PointRule::parse(&args.next().context("--rule needs a name")?)?,
            "--keep" => {
                keep = Some(
                    list(args.next(), "--keep")?
                        .iter()
                        .map(|s| s.parse::<usize>().map(|i| i - 1))
                        .collect::<Result<_, _>>()?,
                )
            }
            other if cache.is_none() => cache = Some(PathBuf::from(other)),
            other => bail!("unexpected argument '{other}'"),
        }
    }
    let cache = cache.unwrap_or_else(|| PathBuf::from("results"));
    let plant = Bsm1::exact();
    let dist = ConstantDisturbance(plant.nominal().d);
    let (train, _) = ensure_data(
        &plant,
        &dist,
        &DataSpec::study(&plant, false)?,
        &cache,
        false,
        |_, _| {},
    )?;
    let (val, _) = ensure_data(
        &plant,
        &dist,
        &DataSpec::study(&plant, true)?,
        &cache,
        false,
        |_, _| {},
    )?;
    let n = samples.unwrap_or(val.len()).min(val.len());
    let start = 20.min(n);
    println!(
        "data: {} ({} samples), validation samples {start}..{n}",
        val.spec.excitation.label(),
        val.len()
    );
    let one = Tpwl::fit(&plant, &train, 1)?;
    let (_, y1, f1) = simulate(&one, &val, n);
    let (e1, u1) = errors(&y1, &val, &train, start);
    println!(
        "tpwl-1: {e1:.4} / {u1:.4} (range-scaled / [-1, 1]){}",
        f1.map(|k| format!(", stops at {k}")).unwrap_or_default()
    );
    for &s in &points {
        let t = std::time::Instant::now();
        let m = Tpwl::fit_with(&plant, &train, s, rule)?;
        println!(
            "tpwl-{s} ({} rule) fitted in {:.2} s",
            rule.name(),
            t.elapsed().as_secs_f64()
        );
        let m = match &keep {
            Some(k) => subset(&m, k),
            None => m,
        };
        let sc = &m.scale;
        println!("\n## tpwl-{s}: spacing D = {:.4} (scaled squared distance), sharpness beta / D = {:.1}", m.spacing, BETA / m.spacing);
        // Nearest point (largest weight) along the validation states.
        let w_true: Vec<Vec<f64>> = val.x.iter().map(|x| m.weights::<f64>(x)).collect();
        println!("| point | sample | u_i | RMS dist. to nominal | min / median dist. to validation | nearest on validation | w_i > 0.5 on validation | max Re eig A_i | RMS S^-1 f_i |");
        println!("|---|---|---|---|---|---|---|---|---|");
        for (i, p) in m.points.iter().enumerate() {
            let mut d: Vec<f64> = val.x.iter().map(|x| dist2(x, &p.x, sc).sqrt()).collect();
            let nearest = (0..val.len())
                .filter(|&k| {
                    let dk = dist2(&val.x[k], &p.x, sc);
                    m.points.iter().all(|q| dist2(&val.x[k], &q.x, sc) >= dk)
                })
                .count();
            let dominant = w_true.iter().filter(|w| w[i] > 0.5).count();
            d.sort_by(|a, b| a.total_cmp(b));
            let amat = &p.a;
            let alpha = mpc_compare::surrogate::linalg::max_real_eigenvalue(amat);
            let f =
                (p.f.iter()
                    .zip(sc)
                    .map(|(f, s)| (f / s).powi(2))
                    .sum::<f64>()
                    / p.f.len() as f64)
                    .sqrt();
            println!(
                "| {} | {} | ({:.1}, {:.0}) | {:.4} | {:.4} / {:.4} | {:.1} % | {:.1} % | {:.3} | {:.3} |",
                i + 1,
                m.point_samples[i],
                p.u[0],
                p.u[1],
                dist2(&p.x, &m.x_nominal, sc).sqrt(),
                d[0],
                d[d.len() / 2],
                100.0 * nearest as f64 / val.len() as f64,
                100.0 * dominant as f64 / val.len() as f64,
                alpha,
                f
            );
        }
        // Local error of each piece on the validation states: RMS of S^-1 (f(x, u) - piece_i(x, u)).
        let mut acc = vec![0.0; m.points.len()];
        let (mut best_is_nearest, mut count) = (0usize, 0usize);
        for k in (0..val.len()).step_by(8) {
            let f = plant.rhs_f64(&val.x[k], &val.u[k], &plant.nominal().d)?;
            let errs: Vec<f64> = (0..m.points.len())
                .map(|i| {
                    let p = single(&m, i);
                    let fi = p.rhs_f64(&val.x[k], &val.u[k], &[]).unwrap();
                    (f.iter()
                        .zip(&fi)
                        .zip(sc)
                        .map(|((a, b), s)| ((a - b) / s).powi(2))
                        .sum::<f64>()
                        / f.len() as f64)
                        .sqrt()
                })
                .collect();
            let w = m.weights::<f64>(&val.x[k]);
            let near = (0..w.len()).fold(0, |a, i| if w[i] > w[a] { i } else { a });
            let best = (0..errs.len()).fold(0, |a, i| if errs[i] < errs[a] { i } else { a });
            best_is_nearest += usize::from(near == best);
            count += 1;
            for (a, e) in acc.iter_mut().zip(&errs) {
                *a += e / 1.0;
            }
        }
        println!(
            "local rhs error per piece (mean over every 8th validation state of RMS S^-1 (f - piece_i)): {}; the nearest piece is the most accurate at {:.1} % of the states",
            acc.iter().map(|a| format!("{:.3}", a / count as f64)).collect::<Vec<_>>().join(", "),
            100.0 * best_is_nearest as f64 / count as f64
        );
        if pod {
            // The BSM1 POD-TPWL model of these points (order 47, the Lyapunov projection).
            let t = std::time::Instant::now();
            let settings = mpc_compare::surrogate::StudySettings::for_plant(&plant)?;
            let pm = PodTpwl::fit_with(
                &m,
                &train,
                PodOrder::Fixed(settings.pod_order),
                settings.pod_projection,
            )?;
            let ys = Surrogate::PodTpwl(pm.clone()).predict_open_loop(&val);
            match ys {
                Ok(ys) => {
                    // Over the whole validation signal, as the open-loop table.
                    let (e, u) = errors(&ys, &val, &train, 20);
                    println!(
                        "pod-tpwl-{s} ({}, {} rule): {e:.4} / {u:.4}; largest real parts of Ahat_i {:?} ({:.1} s)",
                        settings.pod_projection.name(),
                        rule.name(),
                        pm.largest_real_eigenvalues().iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>(),
                        t.elapsed().as_secs_f64()
                    );
                }
                Err(e) => println!("pod-tpwl-{s}: {e:#}"),
            }
        }
        for &beta in &betas {
            let mb = with_beta(&m, beta);
            let t = std::time::Instant::now();
            let (xs, ys, fail) = simulate(&mb, &val, n);
            let (e, u) = errors(&ys, &val, &train, start);
            println!(
                "tpwl-{s} beta {beta}: {e:.4} / {u:.4}{} ({:.1} s)",
                fail.map(|k| format!(", stops at sample {k}"))
                    .unwrap_or_default(),
                t.elapsed().as_secs_f64()
            );
            if let Some(w) = windows {
                println!("| samples | error (range-scaled) | tpwl-1 error | dominant piece (mean weight) |");
                println!("|---|---|---|---|");
                let mut k0 = start;
                while k0 < ys.len() {
                    let k1 = (k0 + w).min(ys.len());
                    let e = open_loop_error("bsm1", &ys[..k1], &val.y[..k1], k0..k1);
                    let e1 = if y1.len() >= k1 {
                        open_loop_error("bsm1", &y1[..k1], &val.y[..k1], k0..k1)
                    } else {
                        f64::NAN
                    };
                    let mut mean = vec![0.0; m.points.len()];
                    for x in &xs[k0..k1] {
                        for (a, b) in mean.iter_mut().zip(mb.weights::<f64>(x)) {
                            *a += b / (k1 - k0) as f64;
                        }
                    }
                    let (imax, wmax) =
                        mean.iter()
                            .enumerate()
                            .fold((0, 0.0), |a, (i, &v)| if v > a.1 { (i, v) } else { a });
                    println!(
                        "| {k0}..{k1} | {e:.4} | {e1:.4} | {} ({wmax:.2}) |",
                        imax + 1
                    );
                    k0 = k1;
                }
            }
        }
        if singles {
            for i in 0..m.points.len() {
                let (_, ys, fail) = simulate(&single(&m, i), &val, n);
                let (e, u) = errors(&ys, &val, &train, start);
                println!(
                    "tpwl-{s} piece {} alone: {e:.4} / {u:.4}{}",
                    i + 1,
                    fail.map(|k| format!(", stops at sample {k}"))
                        .unwrap_or_default()
                );
            }
        }
    }
    Ok(())
}
