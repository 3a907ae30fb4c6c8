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
    ] {
        let o = mpc_compare()
            .arg("reproduce")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}
