//! The BSM1 dry-weather scenario of `reproduce` with its rows in worker processes (`-j N`):
//! the same closed loops as in the reproducing process, and the bad-input cases of the options.
use mpc_compare::reproduce::scenario::dry_weather_scenario;
use mpc_compare::reproduce::workers::Workers;
use mpc_compare::sim::warm_up::WarmUp;
use mpc_compare::study;

fn mpc_compare() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
}

/// Two routes to the same rows: the original model's MPC and EMPC over 2 dry-weather steps run
/// in this process (`Workers::in_process`) and as two `mpc-compare solve` worker processes at
/// once. The closed loops are deterministic (same setup, same binary code, one thread each),
/// so every row's accumulated l_e, EQ, OCI, failures and applied inputs agree to round-off, and
/// the rows come out in the table's order whatever the order in which the workers finish.
#[test]
fn worker_processes_give_the_in_process_rows() {
    let plant = models::Bsm1::exact();
    let ss = study::steady_state("bsm1").unwrap();
    let steps = 2;
    let run = |workers: &Workers| {
        let dir = tempfile::tempdir().unwrap();
        let res = dry_weather_scenario(
            &plant,
            &[],
            &ss,
            None,
            &dir.path().join("cache"),
            dir.path(),
            steps,
            workers,
            WarmUp::None,
        )
        .unwrap();
        (res, dir)
    };
    let (local, _d1) = run(&Workers::in_process());
    let (pooled, d2) = run(&Workers::processes(
        2,
        env!("CARGO_BIN_EXE_mpc-compare").into(),
    ));
    let order = |r: &mpc_compare::reproduce::scenario::ScenarioResult| {
        r.rows
            .iter()
            .map(|r| format!("{} {}", r.controller, r.model))
            .collect::<Vec<_>>()
    };
    assert_eq!(order(&local), ["pi -", "mpc original", "empc original"]);
    assert_eq!(order(&pooled), order(&local));
    for (a, b) in local.rows.iter().zip(&pooled.rows) {
        assert!(a.error.is_none() && b.error.is_none(), "{a:?} / {b:?}");
        assert_eq!(a.steps, steps);
        assert_eq!(a.steps, b.steps);
        assert_eq!(a.failures, b.failures);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(1.0);
        assert!(
            close(a.economic_cost, b.economic_cost),
            "{} {}: {} vs {}",
            a.controller,
            a.model,
            a.economic_cost,
            b.economic_cost
        );
        let (pa, pb) = (
            &a.assessment.as_ref().unwrap().performance,
            &b.assessment.as_ref().unwrap().performance,
        );
        assert!(
            close(pa.eq, pb.eq) && close(pa.oci, pb.oci),
            "{pa:?} / {pb:?}"
        );
        for (ua, ub) in a.mean_inputs.iter().zip(&b.mean_inputs) {
            assert!(close(*ua, *ub), "{ua} vs {ub}");
        }
    }
    // The workers' run files (`solve --out`) and logs are where the table says.
    for ctrl in ["mpc", "empc"] {
        let run: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                d2.path()
                    .join(format!("runs/bsm1-dry-original-{ctrl}.json")),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(run["influent"]["name"], "dry");
        assert_eq!(run["influent"]["forecast"], "perfect");
        assert!(d2
            .path()
            .join(format!("logs/bsm1-dry-original-{ctrl}.log"))
            .exists());
    }
}

/// `--dry-weather only` with another plant, `--jobs 0` and an unknown `--dry-weather` value:
/// one line, exit code 1, nothing written.
#[test]
fn dry_weather_options_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    for (args, needle) in [
        (
            vec!["--plant", "alkylation", "--dry-weather", "only"],
            "--dry-weather only needs --plant bsm1",
        ),
        (
            vec!["--plant", "bsm1", "--dry-weather", "only", "--jobs", "0"],
            "--jobs must be at least 1",
        ),
        (
            vec!["--plant", "bsm1", "--dry-weather", "sometimes"],
            "unknown --dry-weather 'sometimes'",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--dry-weather",
                "only",
                "--dry-warm-up",
                "kalman",
            ],
            "unknown warm-up 'kalman'; valid: none, pi",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--dry-weather",
                "off",
                "--dry-warm-up",
                "pi",
            ],
            "--dry-warm-up applies to the dry-weather scenario",
        ),
    ] {
        assert_one_line_error("reproduce", &args, needle, &out);
    }
}

/// `solve --warm-up`: an unknown name, the constant influent, another plant and the PI
/// controller itself: one line, exit code 1, no run file.
#[test]
fn warm_up_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.json");
    for (args, needle) in [
        (
            vec![
                "--plant",
                "bsm1",
                "--controller",
                "mpc",
                "--influent",
                "dry",
                "--warm-up",
                "p",
            ],
            "unknown warm-up 'p'; valid: none, pi",
        ),
        (
            vec!["--plant", "bsm1", "--controller", "mpc", "--warm-up", "pi"],
            "--warm-up applies to a dynamic influent",
        ),
        (
            vec![
                "--plant",
                "alkylation",
                "--controller",
                "mpc",
                "--warm-up",
                "pi",
            ],
            "--warm-up applies to --plant bsm1 only",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--controller",
                "pi",
                "--influent",
                "dry",
                "--warm-up",
                "pi",
            ],
            "--warm-up applies to --controller mpc or empc",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--controller",
                "mpc",
                "--influent",
                "dry",
                "--warm-up",
                "pi",
                "--steps",
                "400",
            ],
            "influent",
        ),
    ] {
        assert_one_line_error("solve", &args, needle, &out);
    }
}

/// `--dry-warm-up pi` (the original model's MPC and EMPC, 2 steps from day 7, in this process):
/// both controller rows start from the same plant state, the one the PI strategy reaches at
/// day 7 (second route: `sim::pi::run` over 336 steps called directly, its extended state's
/// 145 plant states), at t = 7 d, and are assessed from day 7; the PI row is the PI closed
/// loop of the scenario's own steps from the nominal state, as without the option (the same
/// direct route over 2 steps), and the caption names the deviation.
#[test]
fn warm_up_starts_every_controller_from_the_pi_state() {
    let plant = models::Bsm1::exact();
    let ss = study::steady_state("bsm1").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let res = dry_weather_scenario(
        &plant,
        &[],
        &ss,
        None,
        &dir.path().join("cache"),
        dir.path(),
        2,
        &Workers::in_process(),
        WarmUp::Pi,
    )
    .unwrap();
    assert!(res.rows.iter().all(|r| r.error.is_none()), "{:?}", res.rows);
    let dry = models::bsm1::influent::Influent::named("dry").unwrap();
    let (ts, _, _) = study::timing("bsm1").unwrap();
    let x0 = study::dynamic_influent_start(&plant);
    let pi = |steps| {
        mpc_compare::sim::pi::run(
            &models::bsm1::pi::PiParams::study_box(),
            &plant,
            &dry,
            &x0,
            ts,
            steps,
        )
        .unwrap()
    };
    let short = pi(2);
    let row = res.row("pi", "-").unwrap();
    assert_eq!(row.steps, 2);
    assert_eq!(row.economic_cost, short.accumulated_objective);
    let week = pi(336);
    let x7 = &week.x_end[..models::bsm1::NX];
    for ctrl in ["mpc", "empc"] {
        let run: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                dir.path()
                    .join(format!("runs/bsm1-dry-original-{ctrl}.json")),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(run["influent"]["warm_up"]["kind"], "pi");
        assert_eq!(run["influent"]["warm_up"]["steps"], 336);
        let steps = run["result"]["steps"].as_array().unwrap();
        assert_eq!(steps.len(), 2);
        assert!((steps[0]["t"].as_f64().unwrap() - 7.0).abs() < 1e-12);
        let start: Vec<f64> = run["result"]["x"][0]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(start.len(), x7.len());
        for (a, b) in start.iter().zip(x7) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
    }
    assert_eq!(res.controller_steps, 2);
    assert!((res.controller_window_days.0 - 7.0).abs() < 1e-12);
    assert!((res.controller_window_days.1 - (7.0 + 2.0 * ts)).abs() < 1e-9);
    let md = std::fs::read_to_string(dir.path().join("iwa-bsm1-dry.md")).unwrap();
    assert!(md.contains("DEVIATION FROM THE BENCHMARK PROTOCOL"), "{md}");
}

/// `mpc-compare SUB ARGS --out OUT` fails with exit code 1 and a one-line error containing
/// `needle`, and writes nothing at `out`.
fn assert_one_line_error(sub: &str, args: &[&str], needle: &str, out: &std::path::Path) {
    let o = mpc_compare()
        .arg(sub)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    assert!(!out.exists(), "{args:?} wrote {}", out.display());
}
