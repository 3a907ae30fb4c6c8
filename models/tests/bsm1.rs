//! Golden tests for BSM1 against the IWA reference (shared/models/bsm1.json, copied to
//! tests/data): 200 days open loop from the generic start of bsm1.md §11, then the effluent, the
//! settler TSS profile, every reactor state and the 2008 performance indices.
mod common;
use common::*;
use models::bsm1::indices::{Performance, Sample};
use models::bsm1::influent::Influent;
use models::bsm1::{asm1, Bsm1, CONSTANT_INFLUENT, QW};
use models::integrator::OdeOptions;
use models::simulate::Simulator;
use models::{DynPlant, PlantFunctions, PlantInfo};

/// 200 days at the simulator's default tolerances (rtol = atol = 1e-6): an L-stable implicit
/// method's fixed point is the exact steady state, so the tolerance sets the transient's
/// accuracy, not the final state's.
fn simulate_200_days() -> Vec<f64> {
    let plant = Bsm1::exact();
    let mut sim = Simulator::new(&plant, OdeOptions::default()).unwrap();
    let mut x = Bsm1::generic_initial_state();
    let u = plant.nominal().u;
    sim.advance(&mut x, &u, 0.0, 200.0, &Influent::default())
        .unwrap();
    x
}

#[test]
fn open_loop_200_days_matches_iwa_reference() {
    let d = data("bsm1.json");
    let r = &d["reference_steady_state_open_loop"];
    let plant = Bsm1::exact();
    let x = simulate_200_days();
    let u = plant.nominal().u;
    let y = plant.output_f64(&x, &u, &CONSTANT_INFLUENT).unwrap();

    // Tolerances (bsm1.md §11-§12.8): the effluent and settler TSS are 15-digit MATLAB values
    // at 200 d, which the independent simulation matches to 7.1e-9 and 8e-12; a test can
    // honestly assert 1e-6 (the simulator's rtol = atol = 1e-6 sets our transient's accuracy).
    let mut worst_effluent: f64 = 0.0;
    let eff = Bsm1::effluent(&x);
    for (c, name) in asm1::NAMES.iter().enumerate() {
        let want = r["effluent"][*name].as_f64().unwrap();
        let e = rel(eff[c], want);
        worst_effluent = worst_effluent.max(e);
        assert!(
            e < 1e-6,
            "effluent {name}: {} vs {want} (rel {e:e})",
            eff[c]
        );
    }
    let e = rel(y[18], r["effluent"]["TSS"].as_f64().unwrap());
    worst_effluent = worst_effluent.max(e);
    assert!(e < 1e-6, "effluent TSS rel {e:e}");
    // Settler TSS profile (15 digits).
    let tss = vec_f64(&r["settler_TSS_top_to_bottom"]);
    let mut worst_settler: f64 = 0.0;
    for i in 0..10 {
        let e = rel(y[18 + i], tss[i]);
        worst_settler = worst_settler.max(e);
        assert!(
            e < 1e-6,
            "settler layer {}: {} vs {} (rel {e:e})",
            i + 1,
            y[18 + i],
            tss[i]
        );
    }
    // Every reactor state: 5-significant-digit reference, whose rounding alone is up to 3.6e-5
    // (bsm1.md §11): 5e-5, the figure §12.8 gives. The reactor TSS have 8 digits (the
    // independent simulation: <= 2.3e-8): 1e-6 as for the effluent.
    let (mut worst_reactor, mut worst_reactor_tss): (f64, f64) = (0.0, 0.0);
    for k in 1..=5 {
        let rk = &r["reactors"][format!("R{k}")];
        for (c, name) in asm1::NAMES.iter().enumerate() {
            let want = rk[*name].as_f64().unwrap();
            let got = x[Bsm1::reactor_index(k, c)];
            let e = rel(got, want);
            worst_reactor = worst_reactor.max(e);
            assert!(e < 5e-5, "reactor {k} {name}: {got} vs {want} (rel {e:e})");
        }
        let e = rel(y[13 + k - 1], rk["TSS"].as_f64().unwrap());
        worst_reactor_tss = worst_reactor_tss.max(e);
        assert!(e < 1e-6, "reactor {k} TSS rel {e:e}");
    }
    eprintln!(
        "max relative difference: effluent {worst_effluent:.1e}, settler TSS {worst_settler:.1e}, \
         reactors {worst_reactor:.1e}, reactor TSS {worst_reactor_tss:.1e}"
    );

    // Performance indices at the steady state (BSM1 2008 formulas; bsm1.md §9).
    let p = Performance::evaluate(&[Sample {
        t: 0.0,
        y: &y,
        u: &u,
        qe: CONSTANT_INFLUENT[13] - QW,
    }]);
    // The published values (bsm1.md §9, SIM) are printed to the digits shown: each must hold
    // to half a unit of its last digit.
    for (name, got, want, half_unit) in [
        ("EQ", p.eq, 5254.3, 0.05),
        ("AE", p.ae, 3341.39, 0.005),
        ("PE", p.pe, 388.17, 0.005),
        ("ME", p.me, 240.0, 0.05),
        ("SP", p.sp, 2461.7, 0.05),
        ("OCI", p.oci, 16278.0, 0.5),
    ] {
        assert!(
            (got - want).abs() <= half_unit,
            "{name} = {got}, reference {want} +- {half_unit}"
        );
    }
    // Against the independent values to many digits (bsm1.json,
    // steady_state_performance_indices_independent_check). AE, PE and ME depend on the inputs
    // only and equal bsm2-python's evaluation_ss.csv exactly: 1e-12 (rounding). EQ and SP
    // depend on the simulated effluent and underflow: 1e-6, as the concentrations; OCI too.
    let ind = &d["steady_state_performance_indices_independent_check"];
    let value = |key: &str| ind[key].as_f64().unwrap_or_else(|| panic!("{key}"));
    let mut worst_index: f64 = 0.0;
    for (name, got, key, tol) in [
        (
            "AE",
            p.ae,
            "AE_kWh_per_d (BSM1 2008: SO_sat/1800*sum V KLa)",
            1e-12,
        ),
        ("PE", p.pe, "PE_kWh_per_d (0.004Qa+0.008Qr+0.05Qw)", 1e-12),
        ("ME", p.me, "ME_kWh_per_d", 1e-12),
        (
            "EQ",
            p.eq,
            "EQ_kgPU_per_d (B: SS2 COD1 NKj30 NO10 BOD5_2)",
            1e-6,
        ),
        (
            "SP",
            p.sp,
            "SP_kg_per_d (= TSS_u*Qw/1000 at steady state)",
            1e-6,
        ),
        ("OCI", p.oci, "OCI (AE+PE+5SP+3EC+ME, EC=0)", 1e-6),
    ] {
        let want = value(key);
        let e = rel(got, want);
        worst_index = worst_index.max(e);
        assert!(e < tol, "{name} = {got}, independent {want} (rel {e:e})");
    }
    eprintln!("max relative difference of the indices: {worst_index:.1e}");
}

#[test]
fn reference_state_is_nearly_steady() {
    // The nominal state (independent simulation + Newton polish, max |f| = 5.8e-8) is a root of
    // our right-hand side to the same level: a cross-check of the equations themselves.
    let plant = Bsm1::exact();
    let op = plant.nominal();
    let f = plant.rhs_f64(&op.x, &op.u, &op.d).unwrap();
    let worst = f
        .iter()
        .zip(&op.x)
        .map(|(fi, xi)| (fi / xi.abs().max(1e-3)).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-6,
        "max |f_i|/|x_i| at the reference state: {worst:e}"
    );
}

#[test]
fn f64_and_symbolic_agree_at_random_points() {
    let plant = Bsm1::exact();
    let fun = PlantFunctions::new(&plant).unwrap();
    let op = plant.nominal();
    let mut rng = Rng(11);
    for _ in 0..10 {
        let x: Vec<f64> = op.x.iter().map(|v| v * (0.7 + 0.6 * rng.next())).collect();
        let u = [240.0 * rng.next(), 92230.0 * rng.next()];
        let num = plant.rhs_f64(&x, &u, &op.d).unwrap();
        let sym = fun.f.eval(&[&x, &u, &op.d]).unwrap().remove(0);
        for i in 0..num.len() {
            let scale = num[i].abs().max(1e-8 * x[i].abs()).max(1e-12);
            assert!(
                (num[i] - sym[i]).abs() <= 1e-10 * scale,
                "state {i}: {} vs {}",
                num[i],
                sym[i]
            );
        }
        let yn = plant.output_f64(&x, &u, &op.d).unwrap();
        let ys = fun.g.eval(&[&x, &u, &op.d]).unwrap().remove(0);
        for i in 0..yn.len() {
            assert!(
                rel(yn[i], ys[i]) < 1e-13 || (yn[i] - ys[i]).abs() < 1e-12,
                "output {i}"
            );
        }
    }
}

#[test]
fn smooth_variant_is_close_to_exact_at_steady_state() {
    let exact = Bsm1::exact();
    let smooth = Bsm1::smooth();
    let op = exact.nominal();
    let fe = exact.rhs_f64(&op.x, &op.u, &op.d).unwrap();
    let fs = smooth.rhs_f64(&op.x, &op.u, &op.d).unwrap();
    // The smoothing changes settler fluxes by at most a few g/(m^2 d): compare the TSS rates
    // against the size of the gross fluxes (v_in X_f / h ~ 2e4 g/(m^3 d)).
    let worst = fe
        .iter()
        .zip(&fs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 20.0, "max |f_exact - f_smooth| = {worst}");
    assert_eq!(smooth.output_names().len(), 41);
}

/// The forecast variant's flux width against a hand computation: at the steady state layers
/// 5-9 hold the same TSS, so each gravity flux between them is min(J, J) = J, which the smooth
/// min (`smooth::min`) gives as J - width / 2. The feed layer (5) therefore loses
/// (w_forecast - w_default) / 2 less to layer 6, d(TSS_5)/dt moves by that over h; layers 6-8
/// receive and lose the same shift (no change); layers 9-10 take the rest (the flux from 9 to
/// 10 lies within the width of its kink as well), so the settler's TSS mass is conserved: the
/// changes of the ten TSS rates sum to zero. No other rate moves.
#[test]
fn forecast_variant_shifts_the_equal_layer_fluxes_by_half_its_width() {
    let op = Bsm1::exact().nominal();
    let default = Bsm1::smooth();
    let forecast = Bsm1::smooth_for_forecast();
    let (wd, wf) = (
        default.smoothing.unwrap().flux,
        forecast.smoothing.unwrap().flux,
    );
    assert_eq!(wf, models::bsm1::settler::FORECAST_FLUX_WIDTH);
    let fd = default.rhs_f64(&op.x, &op.u, &op.d).unwrap();
    let ff = forecast.rhs_f64(&op.x, &op.u, &op.d).unwrap();
    let shift = (wf - wd) / (2.0 * models::bsm1::settler::LAYER_HEIGHT);
    let tss = |layer: usize| Bsm1::settler_index(layer, 7);
    let change = |i: usize| ff[i] - fd[i];
    let d5 = change(tss(5));
    assert!(
        (d5 - shift).abs() < 1e-3 * shift,
        "layer 5: {d5} against the hand value {shift}"
    );
    for layer in 6..=8 {
        let d = change(tss(layer));
        assert!(d.abs() < 1e-3 * shift, "layer {layer} moved by {d}");
    }
    let total: f64 = (1..=10).map(|l| change(tss(l))).sum();
    assert!(
        total.abs() < 1e-6 * shift,
        "TSS mass not conserved: {total}"
    );
    let others = (0..ff.len())
        .filter(|&i| !(1..=10).any(|l| i == tss(l)))
        .map(|i| change(i).abs())
        .fold(0.0, f64::max);
    assert!(others < 1e-9 * shift, "other rates moved by up to {others}");
}

#[test]
fn influent_file_parsing_and_errors() {
    let text = "# t SI SS XI XS XBH XBA XP SO SNO SNH SND XND SALK Q\n\
                0 30 69.5 51.2 202.32 28.17 0 0 0 0 31.56 6.95 10.59 7 18000\n\
                1 30 69.5 51.2 202.32 28.17 0 0 0 0 31.56 6.95 10.59 7 20000\n";
    let inf = Influent::parse(text, "test").unwrap();
    assert_eq!(inf.at(0.5)[13], 19000.0);
    assert_eq!(inf.at(7.0)[13], 20000.0);
    let bad = Influent::parse("0 1 2\n", "f.txt").unwrap_err().to_string();
    assert_eq!(
        bad,
        "f.txt:1: 3 columns, expected 15 (t, 13 concentrations, Q0)"
    );
    let bad = Influent::parse("0 1 2 3 4 5 6 7 8 9 10 11 12 x 14\n", "f.txt")
        .unwrap_err()
        .to_string();
    assert!(bad.starts_with("f.txt:1: not a number"), "{bad}");
    let bad = Influent::parse("0 1 2 3 4 5 6 7 8 9 10 11 12 NaN 14\n", "f.txt")
        .unwrap_err()
        .to_string();
    assert!(bad.contains("non-finite"), "{bad}");
}
