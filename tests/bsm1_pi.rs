//! BSM1's default PI control strategy, the IWA influent files and the IWA assessment
//! (models::bsm1::{pi, influent_files, assessment}).
//!
//! Published figures of the default strategy on dry weather (days 7-14 after 100 d of constant
//! influent in closed loop, 2008 evaluation criteria), as quoted for the BSM1 description
//! (Alex et al. 2008) in the project's issue 20: EQ 6123 kg PU/d, AE 3698 kWh/d, PE 241 kWh/d,
//! SP 2441 kg/d, OCI 16382, N_tot,e > 18 for 18.3 % and S_NH,e > 4 for 17.1 % of the time.
use models::bsm1::assessment::{Assessment, Quantity};
use models::bsm1::indices::Sample;
use models::bsm1::influent::Influent;
use models::bsm1::pi::{
    benchmark_protocol, run_sampled, Bsm1Pi, PiParams, PiSimulation, PiTrajectory, SensorModel,
    NY_PI,
};
use models::bsm1::{asm1, Bsm1, CONSTANT_INFLUENT, NY, QW, REFERENCE_STEADY_STATE};
use models::integrator::OdeOptions;
use models::{Plant, PlantInfo};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Largest difference of output `j` between two trajectories on the same sample times.
fn max_diff(a: &PiTrajectory, b: &PiTrajectory, j: usize) -> f64 {
    assert_eq!(a.t.len(), b.t.len());
    a.y.iter()
        .zip(&b.y)
        .map(|(p, q)| (p[j] - q[j]).abs())
        .fold(0.0, f64::max)
}

/// Integral action: on constant influent both loops reach their set points (also behind the
/// benchmark's sensor and actuator lags), KLa5 and Qa stay inside their boxes.
#[test]
fn pi_loops_reach_their_setpoints_on_constant_influent() {
    let with_lags = PiParams::benchmark().with_sensors(SensorModel::Benchmark);
    for params in [PiParams::benchmark(), PiParams::study_box(), with_lags] {
        let pi = Bsm1Pi::new(params);
        // 145 plant states + 2 integrators (+ 2 DO sensor, 8 nitrate sensor, 2 KLa5 actuator lags).
        let nx = if params == with_lags { 159 } else { 147 };
        assert_eq!(pi.nx(), nx);
        let mut sim = PiSimulation::new(&pi, OdeOptions::default()).unwrap();
        let traj = sim
            .run(&pi.nominal().x, &Influent::default(), 0.0, 2.0, 0.25)
            .unwrap();
        let y = traj.y.last().unwrap();
        let so5 = traj.x_end[Bsm1::reactor_index(5, asm1::SO)];
        let sno2 = traj.x_end[Bsm1::reactor_index(2, asm1::SNO)];
        assert!((so5 - 2.0).abs() < 1e-4, "S_O5 = {so5}");
        assert!((sno2 - 1.0).abs() < 1e-3, "S_NO2 = {sno2}");
        for yk in &traj.y {
            assert!(yk[NY] >= 0.0 && yk[NY] <= params.oxygen.hi + 1e-9);
            assert!(yk[NY + 1] >= 0.0 && yk[NY + 1] <= params.nitrate.hi + 1e-9);
        }
        // Raising S_O5 from 0.49 (open loop, KLa5 = 84) to 2 needs more air: KLa5 ~ 130-140.
        assert!(y[NY] > 100.0 && y[NY] < 200.0, "KLa5 = {}", y[NY]);
    }
}

/// Two routes to the same control law agree and converge: the PI states inside the stiff ODE
/// (Bsm1Pi) against a sampled PI on the plain plant (run_sampled, held inputs, Euler
/// integrators), over 6 h of the dry-weather file from the open-loop steady state. The sampled
/// route's error is O(h): quartering h must shrink the difference by a factor of 2.5 or more.
#[test]
fn continuous_pi_matches_sampled_pi_and_the_gap_shrinks_with_the_period() {
    let influent = Influent::named("dry").unwrap();
    let pi = Bsm1Pi::new(PiParams::benchmark());
    let x0 = pi.nominal().x;
    let (t1, dt) = (0.25, 1.0 / 96.0);
    let mut sim = PiSimulation::new(&pi, OdeOptions::default()).unwrap();
    let cont = sim.run(&x0, &influent, 0.0, t1, dt).unwrap();
    let minute = 1.0 / 1440.0;
    let coarse = run_sampled(
        &pi.params,
        &x0,
        &influent,
        0.0,
        t1,
        minute,
        dt,
        OdeOptions::default(),
    )
    .unwrap();
    let fine = run_sampled(
        &pi.params,
        &x0,
        &influent,
        0.0,
        t1,
        minute / 4.0,
        dt,
        OdeOptions::default(),
    )
    .unwrap();
    let so5 = models::bsm1::out::REACTOR_SO + 4;
    for (j, what) in [(NY, "KLa5"), (NY + 1, "Qa"), (so5, "S_O5")] {
        let (ec, ef) = (max_diff(&cont, &coarse, j), max_diff(&cont, &fine, j));
        println!("{what}: max |continuous - sampled| = {ec:.4e} (h = 1 min), {ef:.4e} (h = 15 s)");
        assert!(ef < 0.4 * ec, "{what}: no convergence ({ec} -> {ef})");
    }
    // Agreement at h = 15 s over the start-up transient (S_O5 from 0.49 to 2): KLa5 within
    // 2 1/d, Qa within 0.5 % of its range, S_O5 within 0.025 g/m3 (measured 2026-12-17 by this
    // test: 1.00, 64.5 and 0.0127; 4.32, 261 and 0.0548 at h = 1 min, first order in h).
    assert!(max_diff(&cont, &fine, NY) < 2.0);
    assert!(max_diff(&cont, &fine, NY + 1) < 0.005 * 92230.0);
    assert!(max_diff(&cont, &fine, so5) < 0.025);
}

/// The assessment of a constant trajectory at the reference open-loop steady state reproduces
/// the steady-state figures of bsm1.md §8.4 and §9 (EQ 5254.28, OCI 16277.98; effluent TSS
/// 12.497, COD 47.552, BOD5 2.6509, N_tot 14.046, S_NH 1.7333) with no violation.
#[test]
fn assessment_of_the_steady_state_matches_the_spec() {
    let plant = Bsm1::exact();
    let d = CONSTANT_INFLUENT;
    let u = [84.0, 55338.0];
    let y = plant.output(&REFERENCE_STEADY_STATE, &u, &d);
    let samples: Vec<Sample<'_>> = (0..=4)
        .map(|k| Sample {
            t: k as f64 * 0.25,
            y: &y,
            u: &u,
            qe: d[13] - QW,
        })
        .collect();
    let a = Assessment::evaluate(&samples, 0.0, 1.0).unwrap();
    assert!(
        rel(a.performance.eq, 5254.28) < 1e-5,
        "EQ {}",
        a.performance.eq
    );
    assert!(
        rel(a.performance.oci, 16277.98) < 1e-5,
        "OCI {}",
        a.performance.oci
    );
    let e = a.effluent;
    for (got, want) in [
        (e.tss, 12.497),
        (e.cod, 47.552),
        (e.bod5, 2.6509),
        (e.n_tot, 14.046),
        (e.s_nh, 1.7333),
    ] {
        assert!(rel(got, want) < 1e-4, "{got} vs {want}");
    }
    assert!(a
        .violations
        .iter()
        .all(|v| v.count == 0 && v.time_percent == 0.0));
}

/// Time in violation and number of violations on a hand-made S_NH,e series: samples every
/// 0.1 d over [0, 1] with S_NH above 4 at samples 1, 2 and 6: 3 intervals of 0.1 d = 30 % of
/// the window, 2 separate violations.
#[test]
fn violation_time_and_count_by_hand() {
    let plant = Bsm1::exact();
    let u = [84.0, 55338.0];
    let base = plant.output(&REFERENCE_STEADY_STATE, &u, &CONSTANT_INFLUENT);
    let ys: Vec<Vec<f64>> = (0..=10)
        .map(|k| {
            let mut y = base.clone();
            if [1, 2, 6].contains(&k) {
                y[asm1::SNH] = 5.0;
            }
            y
        })
        .collect();
    let samples: Vec<Sample<'_>> = ys
        .iter()
        .enumerate()
        .map(|(k, y)| Sample {
            t: k as f64 * 0.1,
            y,
            u: &u,
            qe: 18061.0,
        })
        .collect();
    let a = Assessment::evaluate(&samples, 0.0, 1.0).unwrap();
    let v = a.violation(Quantity::SNh);
    assert!((v.time_percent - 30.0).abs() < 1e-9, "{}", v.time_percent);
    assert_eq!(v.count, 2);
    assert_eq!(v.max, 5.0);
    assert_eq!(a.violation(Quantity::NTot).count, 0);
    assert!(Assessment::evaluate(&samples, 2.0, 3.0).is_err());
}

/// The benchmark protocol (100 d constant influent in closed loop, the 14-day dry-weather
/// file, days 7-14) against the published figures of the default strategy (module docs).
/// Runs in about 15 s in release mode. Measured 2026-12-17 with
/// `cargo run --release --example bsm1_pi -- dry`: EQ 6087.5 (-0.58 %), AE 3695.9, PE 241.5,
/// SP 2437.5, OCI 16365.0 (-0.10 %), N_tot > 18 for 17.26 %, S_NH > 4 for 16.82 %.
#[test]
fn dry_weather_pi_baseline_against_the_published_figures() {
    let pi = Bsm1Pi::new(PiParams::benchmark());
    let dry = Influent::named("dry").unwrap();
    let (traj, a) = benchmark_protocol(&pi, &dry, 100.0, 14.0, 7.0, OdeOptions::default()).unwrap();
    assert_eq!(traj.t.len(), 1345);
    assert_eq!(traj.y[0].len(), NY_PI);
    let p = a.performance;
    println!("{}", serde_json::to_string_pretty(&a).unwrap());
    assert!(rel(p.eq, 6123.0) < 0.01, "EQ {}", p.eq);
    assert!(rel(p.oci, 16382.0) < 0.01, "OCI {}", p.oci);
    assert!(rel(p.ae, 3698.0) < 0.01, "AE {}", p.ae);
    assert!(rel(p.pe, 241.0) < 0.01, "PE {}", p.pe);
    assert!(rel(p.sp, 2441.0) < 0.01, "SP {}", p.sp);
    let ntot = a.violation(Quantity::NTot).time_percent;
    let snh = a.violation(Quantity::SNh).time_percent;
    assert!((ntot - 18.3).abs() < 1.5, "N_tot violation {ntot} %");
    assert!((snh - 17.1).abs() < 1.5, "S_NH violation {snh} %");
    for q in [Quantity::Cod, Quantity::Bod5, Quantity::Tss] {
        assert_eq!(a.violation(q).count, 0, "{q:?}");
    }
}

/// Bad input is a one-line error: an influent shorter than the run, a bad PI parameter.
#[test]
fn bad_input_is_a_one_line_error() {
    let pi = Bsm1Pi::new(PiParams::benchmark());
    let dry = Influent::named("dry").unwrap();
    let mut sim = PiSimulation::new(&pi, OdeOptions::default()).unwrap();
    let e = sim
        .run(&pi.nominal().x, &dry, 0.0, 15.0, 1.0 / 96.0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("shorter than the run") && !e.contains('\n'),
        "{e}"
    );
    let mut bad = PiParams::benchmark();
    bad.oxygen.ti = 0.0;
    let e = PiSimulation::new(&Bsm1Pi::new(bad), OdeOptions::default())
        .err()
        .expect("Ti = 0 refused")
        .to_string();
    assert!(e.contains("Ti > 0"), "{e}");
    assert!(pi.nx() == 147 && pi.ny() == NY_PI);
}

/// `simulate --influent`: an unknown scenario, a missing file and an influent shorter than the
/// run are one-line errors with a non-zero exit, and no output file is written.
#[test]
fn simulate_influent_bad_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("traj.json");
    for (influent, days, needle) in [
        ("storm", "1", "storm-weather file is not shipped"),
        ("/nonexistent/inf.csv", "1", "cannot read influent file"),
        ("dry", "15", "shorter than the run"),
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
            .args([
                "simulate",
                "--plant",
                "bsm1",
                "--days",
                days,
                "--influent",
                influent,
            ])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{influent}: exit 0");
        assert!(err.contains(needle), "{influent}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!out.exists());
    }
}
