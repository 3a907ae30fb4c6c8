//! Cross-checks through the exported-instance schema: our solve, this crate's reload of the
//! exported NLP ("casadi-rust"), Debian's Ipopt 3.11 driven from Rust on the same NLP
//! ("ipopt-debian") and CasADi's Python interface (`scripts/crosscheck_casadi.py`) agree on
//! HS071, one alkylation EMPC step and one BSM1 EMPC step (objective to 1e-8 relative, same
//! status), and a perturbed result is reported as a disagreement (exit 1).
use std::path::Path;
use std::process::Command;

use casadi_ffi::{ipopt_quiet_options, Nlp, NlpSolver};
use mpc_compare::crosscheck::{export_instance, load_result, nlp_function, result_from_solution};

/// HS071, shared with casadi-ffi's NLP tests.
#[path = "../casadi-ffi/tests/common/mod.rs"]
mod hs071_problem;
use hs071_problem::{hs071, F_STAR};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mpc-compare"));
    c.env("OMP_NUM_THREADS", "1");
    c
}

fn python_solve(instance: &Path, out: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/crosscheck_casadi.py");
    let o = Command::new("python3")
        .arg(script)
        .arg(instance)
        .arg(out)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .expect("python3 runs (scripts/setup.sh installs it with the casadi wheel)");
    assert!(
        o.status.success(),
        "crosscheck_casadi.py failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `mpc-compare crosscheck a b`: (exit code, stdout).
fn crosscheck(a: &Path, b: &Path) -> (i32, String) {
    let o = bin().arg("crosscheck").arg(a).arg(b).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
    )
}

/// `mpc-compare crosscheck a b` that must fail: exit 1 and one line on stderr, returned.
fn crosscheck_refused(a: &Path, b: &Path) -> String {
    let o = bin().arg("crosscheck").arg(a).arg(b).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

/// `mpc-compare nlp-solve instance --backend B --out dir/<B>.json`; returns the result path.
fn nlp_solve(dir: &Path, instance: &Path, backend: &str) -> std::path::PathBuf {
    let out = dir.join(format!("{backend}.json"));
    let o = bin()
        .arg("nlp-solve")
        .arg(instance)
        .args(["--backend", backend, "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// Our result, the reloaded-in-Rust result, the Debian-Ipopt result and the Python result of
/// one instance agree; a copy of the Python result with the objective moved by 1e-6 relative
/// does not.
fn check_four_ways(dir: &Path, instance: &Path, ours: &Path) {
    let py = dir.join("python.json");
    python_solve(instance, &py);
    let rust = nlp_solve(dir, instance, "casadi");
    let debian = nlp_solve(dir, instance, "ipopt-debian");
    for other in [&py, &rust, &debian] {
        let (code, out) = crosscheck(ours, other);
        assert_eq!(code, 0, "{out}");
        assert!(out.contains(" agree\n"), "{out}");
    }
    let a = load_result(ours).unwrap();
    for other in [&py, &debian] {
        let b = load_result(other).unwrap();
        assert_eq!(a.status, b.status, "{}", b.backend);
        assert!(
            (a.objective - b.objective).abs() <= 1e-8 * b.objective.abs(),
            "{}: {} vs {}",
            b.backend,
            a.objective,
            b.objective
        );
    }
    let d = load_result(&debian).unwrap();
    assert_eq!(d.backend, "ipopt-debian");
    assert_eq!(d.provenance.ipopt_version, "3.11.9");
    let b = load_result(&py).unwrap();
    let mut bad: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&py).unwrap()).unwrap();
    bad["objective"] = (b.objective * (1.0 + 1e-6)).into();
    let bad_path = dir.join("perturbed.json");
    std::fs::write(&bad_path, bad.to_string()).unwrap();
    let (code, out) = crosscheck(ours, &bad_path);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("DISAGREE") && out.contains(" disagree"),
        "{out}"
    );
}

#[test]
fn hs071_agrees_across_backends() {
    let dir = tempfile::tempdir().unwrap();
    let (x, p, f, g, input) = hs071();
    let opts = ipopt_quiet_options().set("ipopt.tol", 1e-10);
    let solver = NlpSolver::new(
        "hs071",
        "ipopt",
        &Nlp {
            x: &x,
            f: &f,
            g: Some(&g),
            p: Some(&p),
        },
        &opts,
    )
    .unwrap();
    let sol = solver.solve(&input).unwrap();
    // HS071's published optimum (printed to 7 decimals).
    assert!((sol.f - F_STAR).abs() < 1e-6, "{}", sol.f);
    let fun = nlp_function(&x, &p, &f, &g).unwrap();
    let inst = export_instance(dir.path(), "hs071", &fun, "SX", &input, solver.options()).unwrap();
    let ours = dir.path().join("ours.json");
    mpc_compare::io::write_json(
        &ours,
        &result_from_solution("mpc-compare", "hs071", &input, &sol),
    )
    .unwrap();
    check_four_ways(dir.path(), &inst, &ours);
}

/// One EMPC step of each plant's original model, exported by `solve --export`.
#[test]
fn empc_steps_agree_across_backends() {
    let cache = tempfile::tempdir().unwrap();
    for (plant, horizon) in [("alkylation", "5"), ("bsm1", "4")] {
        let dir = tempfile::tempdir().unwrap();
        let o = bin()
            .args([
                "solve",
                "--plant",
                plant,
                "--controller",
                "empc",
                "--steps",
                "1",
            ])
            .args(["--horizon", horizon, "--export"])
            .arg(dir.path())
            .arg("--out-dir")
            .arg(cache.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let inst = dir.path().join("step0.json");
        let ours = dir.path().join("step0.result.json");
        assert!(
            load_result(&ours).unwrap().success,
            "{plant}: our solve failed"
        );
        check_four_ways(dir.path(), &inst, &ours);
    }
}

#[test]
fn crosscheck_rejects_files_of_another_schema() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("x.json");
    std::fs::write(&f, "{\"schema\": \"something/else\"}").unwrap();
    let o = bin().arg("crosscheck").arg(&f).arg(&f).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not an NLP result"), "{err}");
}

/// A short alkylation EMPC closed loop on either backend: same inputs applied, same accumulated
/// objective (the loop integrates the plant, so solution differences of ~1e-8 stay small).
#[test]
fn closed_loop_on_debian_ipopt_matches_casadi() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for backend in ["casadi", "ipopt-debian"] {
        let out = dir.path().join(format!("{backend}.json"));
        let o = bin()
            .args(["solve", "--plant", "alkylation", "--controller", "empc"])
            .args(["--steps", "3", "--horizon", "5", "--backend", backend])
            .arg("--out-dir")
            .arg(dir.path())
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(doc["controller_options"]["backend"], backend);
        runs.push(doc["result"].clone());
    }
    let (a, b) = (&runs[0], &runs[1]);
    assert_eq!(a["failures"], 0);
    assert_eq!(b["failures"], 0);
    let (ja, jb) = (
        a["accumulated_objective"].as_f64().unwrap(),
        b["accumulated_objective"].as_f64().unwrap(),
    );
    assert!((ja - jb).abs() <= 1e-6 * ja.abs(), "{ja} vs {jb}");
    let steps = |r: &serde_json::Value| r["steps"].as_array().unwrap().clone();
    for (sa, sb) in steps(a).iter().zip(&steps(b)) {
        for (ua, ub) in sa["u"]
            .as_array()
            .unwrap()
            .iter()
            .zip(sb["u"].as_array().unwrap())
        {
            let (ua, ub) = (ua.as_f64().unwrap(), ub.as_f64().unwrap());
            assert!((ua - ub).abs() <= 1e-6 * ua.abs().max(1.0), "{ua} vs {ub}");
        }
    }
}

/// `mpc-compare crosscheck` on two closed-loop run files (`solve --out`): the same alkylation
/// EMPC loop on the two IPOPT builds (the wheel's 3.14 through CasADi, Debian's 3.11 from Rust)
/// agrees with the closed-loop default tolerances (accumulated objective 1e-5 relative, applied
/// inputs 1e-6 scaled, same status every step; measured 7.0e-8 and 1.0e-8 apart); the same file with one applied input moved by 1e-3
/// disagrees (exit 1, the inputs named); a run against an NLP result is a one-line error.
#[test]
fn closed_loop_runs_compare_across_backends() {
    let dir = tempfile::tempdir().unwrap();
    let files =
        ["casadi", "ipopt-debian"].map(|b| alkylation_empc_run(dir.path(), "original", (3, 5), b));
    let (code, out) = crosscheck(&files[0], &files[1]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("| A (casadi) | B (ipopt-debian) |"), "{out}");
    assert!(
        out.contains("| status per step | 3 Solve_Succeeded | 3 Solve_Succeeded | same |"),
        "{out}"
    );
    assert!(
        out.contains("alkylation original empc: ") && out.ends_with(" agree\n"),
        "{out}"
    );

    // One applied input moved by 1e-3: the inputs disagree at that step and input.
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&files[1]).unwrap()).unwrap();
    let u = &mut doc["result"]["steps"][1]["u"][0];
    *u = (u.as_f64().unwrap() + 1e-3).into();
    let moved = dir.path().join("moved.json");
    std::fs::write(&moved, doc.to_string()).unwrap();
    let (code, out) = crosscheck(&files[0], &moved);
    assert_eq!(code, 1, "{out}");
    let line = out
        .lines()
        .find(|l| l.starts_with("| applied inputs u |"))
        .unwrap();
    assert!(
        line.contains("step 1 input 1") && line.ends_with("| DISAGREE |"),
        "{line}"
    );
    assert!(out.ends_with(" disagree\n"), "{out}");
    // The same tolerance flag as for NLP results: with --tol-x 1e-2 the 1e-3 move is accepted.
    let o = bin()
        .arg("crosscheck")
        .arg(&files[0])
        .arg(&moved)
        .args(["--tol-x", "1e-2"])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );

    // A closed-loop run against an NLP result: one line naming both kinds.
    let nlp = dir.path().join("nlp.json");
    let o = bin()
        .args(["solve", "--plant", "alkylation", "--controller", "empc"])
        .args(["--steps", "1", "--horizon", "5", "--export"])
        .arg(dir.path().join("export"))
        .arg("--out-dir")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::copy(dir.path().join("export/step0.result.json"), &nlp).unwrap();
    let err = crosscheck_refused(&files[0], &nlp);
    assert!(
        err.contains("is a closed-loop run but") && err.contains("is an NLP result"),
        "{err}"
    );
}

/// A file that is neither an NLP result nor a closed-loop run: one line naming both schemas.
#[test]
fn crosscheck_names_both_accepted_schemas() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("sim.json");
    std::fs::write(&f, "{\"schema\": \"mpc-compare/simulation/v1\"}").unwrap();
    let err = crosscheck_refused(&f, &f);
    assert!(
        err.contains("not an NLP result or a closed-loop run")
            && err.contains("mpc-compare/nlp-result/v1")
            && err.contains("mpc-compare/closed-loop/v1"),
        "{err}"
    );
    // A closed-loop run with a malformed step is one line too, naming the file.
    let g = dir.path().join("broken.json");
    std::fs::write(
        &g,
        "{\"schema\": \"mpc-compare/closed-loop/v1\", \"plant\": \"alkylation\", \"model\": \
         \"original\", \"controller\": \"empc\", \"result\": {\"steps\": [{\"k\": 0}], \
         \"accumulated_objective\": 1.0}}",
    )
    .unwrap();
    let err = crosscheck_refused(&g, &g);
    assert!(
        err.contains("broken.json: malformed closed-loop run"),
        "{err}"
    );
}

/// `solve --plant alkylation --model <model> --controller empc --steps <steps> --horizon
/// <horizon> --backend <backend> --out <dir>/run-<model>-<backend>.json`; returns the run file.
fn alkylation_empc_run(
    dir: &Path,
    model: &str,
    (steps, horizon): (usize, usize),
    backend: &str,
) -> std::path::PathBuf {
    let out = dir.join(format!("run-{model}-{backend}.json"));
    let o = bin()
        .args([
            "solve",
            "--plant",
            "alkylation",
            "--controller",
            "empc",
            "--model",
            model,
        ])
        .args([
            "--steps",
            &steps.to_string(),
            "--horizon",
            &horizon.to_string(),
            "--backend",
            backend,
        ])
        .arg("--out-dir")
        .arg(dir)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The subspace model's EMPC loop (the study's horizon, 15) on the two IPOPT builds agrees with
/// the closed-loop defaults: measured 2026-12-17 inputs 1.0e-8 apart, accumulated objective
/// 1.2e-6 relative (the economic stage costs are differences of large terms), inside 1e-5.
#[test]
fn subspace_closed_loops_agree_across_backends() {
    let dir = tempfile::tempdir().unwrap();
    let files =
        ["casadi", "ipopt-debian"].map(|b| alkylation_empc_run(dir.path(), "subspace", (4, 15), b));
    let (code, out) = crosscheck(&files[0], &files[1]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("| status per step | 4 Solve_Succeeded | 4 Solve_Succeeded | same |"),
        "{out}"
    );
    assert!(
        out.contains("alkylation subspace empc: ") && out.ends_with(" agree\n"),
        "{out}"
    );
}
