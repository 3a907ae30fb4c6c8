//! The command line: bad input is one clear line and a non-zero exit; good input produces the
//! documented summary and files.
use std::process::Command;

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
        .args(args)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn one_line_error(stderr: &str) -> &str {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    lines[0]
}

/// The applied inputs of two closed-loop results (`solve --out`'s "result") side by side:
/// (step, input of a, input of b) for every step and input both have.
fn paired_inputs(
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> Vec<(serde_json::Value, f64, f64)> {
    let steps = |r: &serde_json::Value| r["steps"].as_array().unwrap().clone();
    let mut out = Vec::new();
    for (s, t) in steps(a).iter().zip(&steps(b)) {
        for (u, v) in s["u"]
            .as_array()
            .unwrap()
            .iter()
            .zip(t["u"].as_array().unwrap())
        {
            out.push((s["k"].clone(), u.as_f64().unwrap(), v.as_f64().unwrap()));
        }
    }
    out
}

/// Runs the command, expects exit code 1 and returns its one error line.
fn refused(args: &[&str]) -> String {
    let (code, _, err) = run(args);
    assert_eq!(code, 1, "{args:?}: {err}");
    one_line_error(&err).to_string()
}

/// The one error line of a 2-minute alkylation simulation refused for its input file `u.txt`.
fn refused_input_file(contents: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("u.txt");
    std::fs::write(&p, contents).unwrap();
    refused(&[
        "simulate",
        "--plant",
        "alkylation",
        "--minutes",
        "2",
        "--input-file",
        p.to_str().unwrap(),
    ])
}

#[test]
fn unknown_plant_lists_valid_names() {
    let line = refused(&["simulate", "--plant", "reactor9", "--days", "1"]);
    assert_eq!(
        line,
        "error: unknown plant 'reactor9'; valid plants: alkylation, bsm1"
    );
}

#[test]
fn bad_durations_and_starts_are_rejected() {
    let line = refused(&["simulate", "--plant", "bsm1", "--days=-3"]);
    assert_eq!(line, "error: --days must be a positive number, got -3");
    let line = refused(&["simulate", "--plant", "bsm1"]);
    assert!(line.contains("--days, --hours or --minutes"));
    let line = refused(&[
        "simulate",
        "--plant",
        "alkylation",
        "--minutes",
        "2",
        "--start",
        "hot",
    ]);
    assert_eq!(
        line,
        "error: unknown start 'hot'; valid starts: nominal, generic"
    );
    let line = refused(&["simulate", "--plant", "alkylation", "--minutes", "0"]);
    assert!(line.contains("positive"));
}

#[test]
fn unwritable_or_missing_output_directory_is_an_error() {
    let line = refused(&[
        "simulate",
        "--plant",
        "alkylation",
        "--minutes",
        "2",
        "--out",
        "/nonexistent-dir/x.json",
    ]);
    assert!(line.contains("does not exist"), "{line}");
    let line = refused(&[
        "simulate",
        "--plant",
        "alkylation",
        "--minutes",
        "2",
        "--out",
        "x.txt",
    ]);
    assert!(line.contains(".json or .csv"), "{line}");
}

#[test]
fn malformed_input_file_names_file_and_line() {
    let line =
        refused_input_file("t uQ1 uQ2 uQ3 uQ4 uQ5 uF4 uF6\n0 0 0 0 0 0 0 0\n60 0 0 0 0 2 0 0\n");
    assert!(
        line.contains("u.txt:3: input 5 = 2 outside its bounds [-1, 1]"),
        "{line}"
    );
}

#[test]
fn alkylation_hour_from_steady_state_reports_cc4() {
    // C_C4 = 5473.14 at the published steady state (shared/models/alkylation.md §4).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("alk.json");
    let (code, stdout, err) = run(&[
        "simulate",
        "--plant",
        "alkylation",
        "--minutes",
        "60",
        "--start",
        "nominal",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("final CC4 = 5473.14"), "{stdout}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(doc["schema"], "mpc-compare/simulation/v1");
    assert_eq!(doc["provenance"]["casadi_version"], "3.8.2");
    let t = doc["trajectory"]["t"].as_array().unwrap();
    assert_eq!(t.len(), 31, "60 min at 2-min samples plus the start");
    assert_eq!(t[30].as_f64().unwrap(), 3600.0);
    let cc4 = doc["trajectory"]["y"][30][0].as_f64().unwrap();
    assert!((cc4 - 5473.14303).abs() < 1e-3, "{cc4}");
}

#[test]
fn bsm1_csv_with_input_steps() {
    // A KLa5 step from 84 to 120 1/d at day 0.5 raises reactor-5 oxygen S_O,5 (output SO_5).
    let dir = tempfile::tempdir().unwrap();
    let u = dir.path().join("u.txt");
    std::fs::write(&u, "0 84 55338\n0.5 120 55338\n").unwrap();
    let out = dir.path().join("b.csv");
    let (code, _, err) = run(&[
        "simulate",
        "--plant",
        "bsm1",
        "--days",
        "1",
        "--start",
        "nominal",
        "--input-file",
        u.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 2 + 41 + 145);
    let col = header.iter().position(|h| *h == "SO_5").unwrap();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 97, "1 day at 15-min samples plus the start");
    let before = rows[48][col];
    let after = rows[96][col];
    assert!((before - 0.49094).abs() < 1e-3, "steady S_O,5 = {before}");
    assert!(after > before + 0.3, "S_O,5 after the KLa5 step: {after}");
}

#[test]
fn unknown_model_and_activation_are_one_line_errors() {
    let line = refused(&["identify", "--plant", "alkylation", "--model", "pod-3"]);
    assert!(
        line.starts_with("error: unknown model 'pod-3'; valid models: original, tpwl-<S>"),
        "{line}"
    );
    let line = refused(&["identify", "--plant", "alkylation", "--model", "nn-relu"]);
    assert_eq!(
        line,
        "error: unknown activation 'relu' in model 'nn-relu'; valid activations: sigmoid, swish"
    );
    let line = refused(&["identify", "--plant", "alkylation", "--model", "tpwl-0"]);
    assert!(line.contains("integer in 1..=50"));
}

/// The open-loop table for alkylation (study signal, 5000 samples): every error at or below the
/// paper's (STUDY.md: tpwl-3 0.008, pod-tpwl-5 0.002, subspace 0.005), and the files exist.
#[test]
fn alkylation_open_loop_meets_paper_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, stdout, err) = run(&[
        "open-loop",
        "--plant",
        "alkylation",
        "--models",
        "tpwl-3,pod-tpwl-5,subspace",
        "--out-dir",
        out,
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("| tpwl-3 | 25 |"), "{stdout}");
    let doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("open-loop-alkylation.json")).unwrap(),
    )
    .unwrap();
    let rows = doc["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r[0].as_str().unwrap()).collect();
    assert_eq!(names, ["tpwl-3", "pod-tpwl-5", "subspace"]);
    // The table rounds to 4 decimals; the unrounded errors come from the library on the same
    // cached data and surrogates, and the table must show exactly their rounding.
    let plant = models::Alkylation;
    let nod = models::simulate::ConstantDisturbance(vec![]);
    let data = |validation| {
        let spec = mpc_compare::data::DataSpec::study(&plant, validation).unwrap();
        mpc_compare::pipeline::ensure_data(&plant, &nod, &spec, dir.path(), false, |_, _| {})
            .unwrap()
            .0
    };
    let (train, val) = (data(false), data(true));
    let elsewhere = tempfile::tempdir().unwrap();
    let list: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let (_, exact) = mpc_compare::pipeline::open_loop_study(
        &plant,
        &train,
        None,
        &val,
        &list,
        dir.path(),
        elsewhere.path(),
        false,
        |_| {},
    )
    .unwrap();
    assert_eq!(exact.len(), 3);
    // Paper NRMSE (STUDY.md, open-loop table): TPWL-3 0.008, POD-TPWL-5 0.002, subspace 0.005.
    for ((row, e), paper) in rows.iter().zip(&exact).zip([0.008, 0.002, 0.005]) {
        assert_eq!(row[0].as_str().unwrap(), e.model);
        assert_eq!(
            row[2].as_str().unwrap(),
            format!("{:.4}", e.error),
            "{}",
            e.model
        );
        assert!(
            e.error <= paper,
            "{} NRMSE {} above the paper's {paper}",
            e.model,
            e.error
        );
    }
    for ext in ["md", "csv", "svg", "png"] {
        assert!(dir
            .path()
            .join(format!("open-loop-alkylation.{ext}"))
            .exists());
    }
    // A second run reuses the cached data and surrogates.
    let (code, _, err) = run(&[
        "open-loop",
        "--plant",
        "alkylation",
        "--models",
        "subspace",
        "--out-dir",
        out,
    ]);
    assert_eq!(code, 0);
    assert!(
        err.contains("cached") && err.contains("loaded from cache"),
        "{err}"
    );
}

#[test]
fn solve_rejects_unknown_controller_and_bad_counts() {
    let line = refused(&["solve", "--plant", "alkylation", "--controller", "lqr"]);
    assert_eq!(
        line,
        "error: unknown controller 'lqr'; valid controllers: mpc, empc, pi (bsm1)"
    );
    // `solve --plant alkylation --controller mpc` with one bad option: exit 1, one-line error.
    let rejects = |option: &str, value: &str| {
        refused(&[
            "solve",
            "--plant",
            "alkylation",
            "--controller",
            "mpc",
            option,
            value,
        ])
    };
    assert_eq!(rejects("--steps", "0"), "error: --steps must be at least 1");
    assert_eq!(
        rejects("--horizon", "0"),
        "error: --horizon must be at least 1"
    );
    let warm = rejects("--warm", "hot");
    assert!(warm.contains("unknown --warm 'hot'"), "{warm}");
    assert_eq!(
        rejects("--graph", "tree"),
        "error: unknown graph 'tree' (expected one of: auto, sx, mx)"
    );
}

/// `solve` prints the one-row table and writes per-step statistics.
#[test]
fn solve_original_tracking_few_steps() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.json");
    let (code, stdout, err) = run(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "mpc",
        "--steps",
        "3",
        "--horizon",
        "5",
        "--out-dir",
        dir.path().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let row = stdout
        .lines()
        .find(|l| l.starts_with("| alkylation | original | mpc | 25 | 3 |"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(row.ends_with("|"), "{row}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(doc["schema"], "mpc-compare/closed-loop/v1");
    let steps = doc["result"]["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 3);
    assert_eq!(steps[0]["outcome"]["status"], "Solve_Succeeded");
    assert!(steps[1]["outcome"]["iterations"].as_i64().unwrap() > 0);
    assert_eq!(doc["result"]["failures"], 0);
    assert_eq!(
        doc["controller_options"]["ipopt"]["ipopt.linear_solver"],
        "mumps"
    );
    assert_eq!(doc["provenance"]["casadi_version"], "3.8.2");
}

/// `--ipopt-warm` reaches the warm-started solves only: with their iteration limit at 1 every warm
/// step stops at it and is retried (the documented retry keeps the cold limit), the cold first step
/// is untouched, the option is recorded; it is refused where no warm IPOPT solve exists.
#[test]
fn ipopt_warm_options_reach_the_warm_solves_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.json");
    let (code, _, err) = run(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "mpc",
        "--steps",
        "3",
        "--horizon",
        "5",
        "--ipopt-warm",
        "max_iter=1",
        "--out-dir",
        dir.path().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(doc["controller_options"]["ipopt_warm"]["ipopt.max_iter"], 1);
    let steps = doc["result"]["steps"].as_array().unwrap();
    assert!(steps[0]["outcome"]["retried_after"].is_null());
    for s in &steps[1..] {
        assert_eq!(
            s["outcome"]["retried_after"], "Maximum_Iterations_Exceeded",
            "{s}"
        );
        assert_eq!(s["outcome"]["status"], "Solve_Succeeded", "{s}");
    }
    let base = [
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "mpc",
        "--ipopt-warm",
        "mu_oracle=probing",
    ];
    let with = |extra: &[&str]| refused(&[&base[..], extra].concat());
    assert_eq!(
        with(&["--warm", "off"]),
        "error: --ipopt-warm needs warm-started solves; it does not apply with --warm off"
    );
    assert!(with(&["--solver", "rti"]).contains("--ipopt-warm apply to --solver ipopt"));
}

#[test]
fn reproduce_rejects_unknown_plant_and_unwritable_output() {
    let line = refused(&["reproduce", "--plant", "steam", "--quick"]);
    assert!(
        line.contains("unknown plant 'steam'") && line.contains("alkylation, bsm1, all"),
        "{line}"
    );
    // A regular file where the output directory should be.
    let f = tempfile::NamedTempFile::new().unwrap();
    let line = refused(&[
        "reproduce",
        "--plant",
        "alkylation",
        "--quick",
        "--out",
        f.path().to_str().unwrap(),
    ]);
    assert!(line.contains("cannot create output directory"), "{line}");
}

#[test]
fn bench_measures_a_row_against_casadi_python() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = run(&[
        "bench",
        "--plant",
        "alkylation",
        "--model",
        "subspace",
        "--controller",
        "empc",
        "--steps",
        "2",
        "--baseline",
        "casadi-python",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        // The row: plant, model, controller, solver, then its ratio to IPOPT (itself here).
        out.contains("| alkylation | subspace | empc | ipopt | 1.000 |"),
        "{out}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("bench-rows.json")).unwrap())
            .unwrap();
    let row = &doc["rows"][0];
    assert!(row["baseline_seconds"].as_f64().unwrap() > 0.0);
    assert!(row["same_nlp_seconds"].as_f64().unwrap() > 0.0);
    // Both sides time the shortest of BASELINE_REPEATS solves of the exported NLP.
    let py: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            dir.path()
                .join("nlp/alkylation-subspace-empc/step0.casadi-python.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(py["repeats"].as_u64(), Some(3));
    let secs = |k: &str| row[k].as_f64().unwrap_or_else(|| panic!("{k}: {row}"));
    assert!(
        0.0 < secs("min_seconds")
            && secs("min_seconds") <= secs("median_seconds")
            && secs("median_seconds") <= secs("max_seconds"),
        "{row}"
    );
    // Function evaluations are a part of the solve time, neither none of it nor all of it.
    let share = secs("function_share");
    assert!(share > 0.0 && share < 1.0, "{share}");
    // CasADi-Python solves the exported step-0 NLP from the same start with the same options
    // and the same Ipopt 3.14 build: the same iterations as our in-loop step 0.
    let ours: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            dir.path()
                .join("nlp/alkylation-subspace-empc/step0.result.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(
        row["baseline_iterations"].as_i64(),
        ours["iterations"].as_i64(),
        "{row}"
    );
    // Unknown baseline: one line, non-zero exit.
    let line = refused(&[
        "bench",
        "--plant",
        "alkylation",
        "--baseline",
        "julia",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(line.contains("unknown baseline 'julia'"), "{line}");
}

/// The same command twice gives the same closed loop: identical IPOPT iteration counts and
/// objectives equal to 1e-9 relative (OMP_NUM_THREADS=1, MUMPS, seeded data).
#[test]
fn closed_loops_are_reproducible_across_runs() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    for (model, ctrl) in [("original", "empc"), ("subspace", "mpc")] {
        let mut runs = vec![];
        for k in 0..2 {
            let out = dir.path().join(format!("{model}-{ctrl}-{k}.json"));
            let (code, _, err) = run(&[
                "solve",
                "--plant",
                "alkylation",
                "--model",
                model,
                "--controller",
                ctrl,
                "--steps",
                "3",
                "--horizon",
                "5",
                "--out-dir",
                cache.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ]);
            assert_eq!(code, 0, "{err}");
            let doc: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
            runs.push(doc["result"]["steps"].as_array().unwrap().clone());
        }
        for (a, b) in runs[0].iter().zip(&runs[1]) {
            let (oa, ob) = (&a["outcome"], &b["outcome"]);
            assert_eq!(oa["iterations"], ob["iterations"], "{model} {ctrl}");
            let (fa, fb) = (
                oa["objective"].as_f64().unwrap(),
                ob["objective"].as_f64().unwrap(),
            );
            assert!(
                (fa - fb).abs() <= 1e-9 * fb.abs().max(1.0),
                "{model} {ctrl}: {fa} vs {fb}"
            );
            assert_eq!(a["u"], b["u"], "{model} {ctrl}: applied inputs");
        }
    }
}

#[test]
fn unknown_backend_lists_valid_names() {
    let expected = "error: unknown backend 'knitro'; valid backends: casadi, ipopt-debian";
    let line = refused(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "empc",
        "--backend",
        "knitro",
    ]);
    assert_eq!(line, expected);
    let dir = tempfile::tempdir().unwrap();
    let inst = dir.path().join("i.json");
    std::fs::write(&inst, "{}").unwrap();
    let out = dir.path().join("r.json");
    let line = refused(&[
        "nlp-solve",
        inst.to_str().unwrap(),
        "--backend",
        "knitro",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(line, expected);
}

/// `solve --jit` evaluates the NLP functions from compiled C code and gives the same closed
/// loop as the interpreted functions, with IPOPT and with RTI (its derivative and feedback
/// functions, HPIPM's OCP route); the library is compiled on the first run and loaded from
/// <out-dir>/compiled/ on the second; with another backend or fatrop it is a one-line error,
/// like `--solver qp` with HPIPM.
#[test]
fn jit_gives_the_same_closed_loop() {
    for solver in ["ipopt", "rti"] {
        let dir = tempfile::tempdir().unwrap();
        let mut objectives = Vec::new();
        for (run_no, jit) in [false, true, true].into_iter().enumerate() {
            let out = dir.path().join(format!("jit-{run_no}.json"));
            let mut args = vec![
                "solve",
                "--plant",
                "alkylation",
                "--controller",
                "empc",
                "--steps",
                "2",
                "--horizon",
                "1",
                "--solver",
                solver,
                "--out-dir",
                dir.path().to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ];
            if solver == "rti" {
                args.extend(["--solver-option", "qpsol=hpipm"]);
            }
            if jit {
                args.push("--jit");
            }
            let (code, _, err) = run(&args);
            assert_eq!(code, 0, "{solver}: {err}");
            // IPOPT compiles its nlpsol's NLP functions, RTI its own derivative and feedback
            // functions (its cold IPOPT solve stays interpreted): the message names which.
            let what = if solver == "rti" {
                "compiling the functions"
            } else {
                "compiling the NLP functions"
            };
            assert_eq!(
                err.contains(what),
                run_no == 1,
                "{solver} run {run_no}: {err}"
            );
            let doc: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
            let recorded = &doc["controller_options"]["compile"];
            if jit {
                assert_eq!(recorded["flags"][0], "-O1");
            } else {
                assert!(recorded.is_null(), "{recorded}");
            }
            if solver == "rti" {
                // The RTI's own record of whether its functions are the compiled ones.
                assert_eq!(
                    doc["result"]["solver_settings"]["compiled"],
                    serde_json::Value::Bool(jit),
                    "{}",
                    doc["result"]["solver_settings"]
                );
            }
            objectives.push(doc["result"]["accumulated_objective"].as_f64().unwrap());
        }
        let libs = std::fs::read_dir(dir.path().join("compiled"))
            .unwrap()
            .count();
        assert_eq!(libs, 1, "{solver}: one cached library");
        // The same operations compiled (gcc -O1 keeps IEEE semantics, no -ffast-math): the
        // loops agreed to the printed digits when written; 1e-9 leaves room for a changed
        // order of evaluation inside CasADi's generated code.
        for o in &objectives[1..] {
            assert!(
                (objectives[0] - o).abs() <= 1e-9 * objectives[0].abs(),
                "{solver}: {objectives:?}"
            );
        }
    }
    let line = refused(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "empc",
        "--jit",
        "--solver",
        "fatrop",
    ]);
    assert_eq!(
        line,
        "error: compiled NLP functions (--jit) apply to --solver ipopt and rti only"
    );
    // HPIPM under --solver qp: refused before any solve (it failed every QP of the condensed
    // BSM1 subspace form).
    let line = refused(&[
        "solve",
        "--plant",
        "alkylation",
        "--model",
        "subspace",
        "--controller",
        "mpc",
        "--solver",
        "qp",
        "--solver-option",
        "qpsol=hpipm",
    ]);
    assert!(
        line.contains("qpsol=hpipm") && line.contains("qpsol=piqp"),
        "{line}"
    );
    let line = refused(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "empc",
        "--jit",
        "--backend",
        "ipopt-debian",
    ]);
    assert_eq!(line, "error: --jit applies to the casadi backend only");
}

#[test]
fn every_command_help_shows_an_example() {
    for cmd in [
        "simulate",
        "identify",
        "open-loop",
        "solve",
        "reproduce",
        "bench",
        "crosscheck",
        "nlp-solve",
        "info",
    ] {
        let (code, out, err) = run(&[cmd, "--help"]);
        assert_eq!(code, 0, "{cmd}: {err}");
        let examples = out
            .split_once("Example")
            .unwrap_or_else(|| panic!("{cmd} --help has no example:\n{out}"))
            .1;
        assert!(
            examples.contains(&format!("mpc-compare {cmd}")),
            "{cmd}: the example does not run the command:\n{out}"
        );
    }
}

/// A value of 1e300 is echoed as "1e300", not as its 301 decimal digits (hand-checked forms:
/// Rust's `{:e}` of the parsed value).
#[test]
fn absurd_values_are_echoed_compactly() {
    let line = refused(&["simulate", "--plant", "bsm1", "--days=-1e300"]);
    assert_eq!(line, "error: --days must be a positive number, got -1e300");
    // An absurd duration is refused before the run, not simulated for ever.
    let line = refused(&["simulate", "--plant", "bsm1", "--days", "1e300"]);
    assert_eq!(
        line,
        "error: --days 1e300 at a sampling period of 15 min is 9.6e301 output samples; at most \
         1e6 (shorten the run or lengthen --sample-minutes)"
    );
    // A tiny but valid duration runs; its summary gives the duration as 6e-299 s (1e-300 min).
    let (code, out, err) = run(&["simulate", "--plant", "alkylation", "--minutes", "1e-300"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("alkylation: 6e-299 s simulated"), "{out}");
    let line = refused_input_file("0 0 0 0 0 1e300 0 0\n");
    assert!(
        line.ends_with("u.txt:1: input 5 = 1e300 outside its bounds [-1, 1]"),
        "{line}"
    );
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("x.json");
    std::fs::write(&f, "{}").unwrap();
    let f = f.to_str().unwrap();
    let line = refused(&["crosscheck", f, f, "--tol-x=-1e300"]);
    assert_eq!(
        line,
        "error: --tol-x must be a non-negative number, got -1e300"
    );
}

/// HPIPM on the AVX2/FMA build of BLASFEO that scripts/setup.sh puts beside copies of the
/// wheel's HPIPM (`--solver-option blasfeo=haswell`): the same QPs, so the same closed loop
/// as on the wheel's generic build up to rounding (FMA, other kernels), which moves HPIPM's last
/// iterate within its residual tolerances (1e-8). Measured when written: 3 alkylation original
/// EMPC steps, accumulated objective within 5.8e-9 relative; 20 steps, 2.6e-14 and inputs within
/// 3.5e-9, the same 30 QP iterations (docs/performance.md P67). Its errors come up front.
#[test]
fn hpipm_on_the_avx2_blasfeo_gives_the_same_loop() {
    let dir = tempfile::tempdir().unwrap();
    let solve = |blasfeo: &str, env: &[(&str, &str)]| {
        let out = dir.path().join(format!("{blasfeo}.json"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_mpc-compare"));
        cmd.args([
            "solve",
            "--plant",
            "alkylation",
            "--controller",
            "empc",
            "--steps",
            "3",
            "--solver",
            "rti",
            "--solver-option",
            "qpsol=hpipm",
            "--solver-option",
            &format!("blasfeo={blasfeo}"),
            "--out-dir",
            dir.path().to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .env("OMP_NUM_THREADS", "1")
        .envs(env.iter().copied());
        let o = cmd.output().unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
            out,
        )
    };
    #[cfg(target_arch = "x86_64")]
    let cpu = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    let cpu = false;
    if !cpu {
        let (code, err, _) = solve("haswell", &[]);
        assert_eq!(code, 1, "{err}");
        assert!(
            err.contains("needs an x86-64 CPU with AVX2 and FMA"),
            "{err}"
        );
        return;
    }
    let mut loops = Vec::new();
    for b in ["wheel", "haswell"] {
        let (code, err, out) = solve(b, &[]);
        assert_eq!(
            code, 0,
            "blasfeo={b} (scripts/setup.sh installs haswell's): {err}"
        );
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
        assert_eq!(doc["result"]["solver_settings"]["blasfeo"], b);
        loops.push(doc["result"].clone());
    }
    let obj = |r: &serde_json::Value| r["accumulated_objective"].as_f64().unwrap();
    let (a, b) = (obj(&loops[0]), obj(&loops[1]));
    assert!((a - b).abs() <= 1e-7 * a.abs(), "{a} vs {b}");
    let steps = |r: &serde_json::Value| r["steps"].as_array().unwrap().clone();
    assert_eq!(steps(&loops[0]).len(), steps(&loops[1]).len());
    for (k, u, v) in paired_inputs(&loops[0], &loops[1]) {
        assert!((u - v).abs() <= 1e-6, "step {k}: {u} vs {v}");
    }
    // A directory without scripts/setup.sh's files, and the option without HPIPM: one line each.
    // The check of what CasADi mapped can fail: with LD_LIBRARY_PATH naming the wheel's
    // directory, the copied plugin's dependencies resolve there instead of through $ORIGIN.
    let (code, err, _) = solve(
        "haswell",
        &[("LD_LIBRARY_PATH", casadi_ffi::casadi_lib_dir())],
    );
    assert_eq!(code, 1, "{err}");
    let line = one_line_error(&err);
    assert!(line.contains("CasADi did not load"), "{line}");
    let empty = tempfile::tempdir().unwrap();
    let (code, err, _) = solve(
        "haswell",
        &[("MPC_COMPARE_HPIPM_HASWELL", empty.path().to_str().unwrap())],
    );
    assert_eq!(code, 1, "{err}");
    let line = one_line_error(&err);
    assert!(
        line.contains("holds no HPIPM for CasADi") && line.contains("scripts/setup.sh"),
        "{line}"
    );
    let line = refused(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "empc",
        "--solver",
        "rti",
        "--solver-option",
        "blasfeo=haswell",
    ]);
    assert_eq!(
        line,
        "error: rti option blasfeo=haswell is HPIPM's; add qpsol=hpipm"
    );
    // Solver options with IPOPT (which reads --ipopt only) are refused, not ignored.
    let line = refused(&[
        "solve",
        "--plant",
        "alkylation",
        "--controller",
        "empc",
        "--solver-option",
        "blasfeo=haswell",
    ]);
    assert_eq!(
        line,
        "error: --solver-option applies to the non-IPOPT methods; use --ipopt for IPOPT's options"
    );
}

/// `--blas scipy-openblas` (scripts/setup.sh's OpenBLAS with kernels for this CPU under IPOPT's
/// MUMPS): the BSM1 original-model EMPC over 3 steps gives the same closed loop as on the
/// wheel's OpenBLAS (docs/performance.md P68, on a Haswell-kernel CPU: accumulated objective
/// equal to the printed 13 digits, inputs within 1.1e-19 scaled, the same 65 IPOPT iterations;
/// asserted with room for other CPUs' kernels: 1e-9 relative, inputs 1e-8, iterations within
/// 2), each file names its OpenBLAS and its one thread, and the wrong uses are one-line
/// refusals.
#[test]
fn scipy_openblas_under_ipopt_gives_the_same_loop() {
    let dir = tempfile::tempdir().unwrap();
    let solve = |blas: &str, extra: &[&str], env: &[(&str, &str)]| {
        let out = dir.path().join(format!("{blas}.json"));
        let o = Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
            .args([
                "solve",
                "--plant",
                "bsm1",
                "--controller",
                "empc",
                "--steps",
                "3",
            ])
            .args(["--blas", blas, "--out-dir", dir.path().to_str().unwrap()])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .env("OMP_NUM_THREADS", "1")
            .envs(env.iter().copied())
            .output()
            .unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
            out,
        )
    };
    if !cfg!(target_arch = "x86_64") {
        let (code, err, _) = solve("scipy-openblas", &[], &[]);
        assert_eq!(code, 1, "{err}");
        assert!(one_line_error(&err).contains("x86-64 only"), "{err}");
        return;
    }
    let mut loops = Vec::new();
    for (b, build) in [("wheel", "CORE2"), ("scipy-openblas", "DYNAMIC_ARCH")] {
        let (code, err, out) = solve(b, &[], &[]);
        assert_eq!(
            code, 0,
            "--blas {b} (scripts/setup.sh sets up scipy-openblas): {err}"
        );
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
        let named = doc["provenance"]["blas"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        assert!(
            named.starts_with("OpenBLAS ") && named.contains(build),
            "{b}: {named}"
        );
        assert!(
            named.ends_with("(1 thread)"),
            "{b} with OMP_NUM_THREADS=1: {named}"
        );
        loops.push(doc["result"].clone());
    }
    let obj = |r: &serde_json::Value| r["accumulated_objective"].as_f64().unwrap();
    let (a, b) = (obj(&loops[0]), obj(&loops[1]));
    assert!((a - b).abs() <= 1e-9 * a.abs(), "{a} vs {b}");
    let steps = |r: &serde_json::Value| r["steps"].as_array().unwrap().clone();
    assert_eq!(steps(&loops[0]).len(), 3);
    for (k, u, v) in paired_inputs(&loops[0], &loops[1]) {
        assert!(
            (u - v).abs() <= 1e-8 * v.abs().max(1.0),
            "step {k}: {u} vs {v}"
        );
    }
    let iterations = |r: &serde_json::Value| -> i64 {
        steps(r)
            .iter()
            .map(|s| s["outcome"]["iterations"].as_i64().unwrap())
            .sum()
    };
    let (i, j) = (iterations(&loops[0]), iterations(&loops[1]));
    assert!((i - j).abs() <= 2 && i > 0, "IPOPT iterations {i} vs {j}");
    // Refusals: an unknown name, a directory without setup.sh's files, Debian's Ipopt, and an
    // OpenBLAS of the soname loaded before the choice (which IPOPT would otherwise keep).
    let (code, err, _) = solve("mkl", &[], &[]);
    assert_eq!(code, 1);
    assert_eq!(
        one_line_error(&err),
        "error: unknown --blas 'mkl'; valid: wheel, scipy-openblas"
    );
    let empty = tempfile::tempdir().unwrap();
    let (code, err, _) = solve(
        "scipy-openblas",
        &[],
        &[("MPC_COMPARE_SCIPY_OPENBLAS", empty.path().to_str().unwrap())],
    );
    assert_eq!(code, 1);
    let line = one_line_error(&err);
    assert!(
        line.contains("holds no OpenBLAS for CasADi") && line.contains("scripts/setup.sh"),
        "{line}"
    );
    let (code, err, _) = solve("scipy-openblas", &["--backend", "ipopt-debian"], &[]);
    assert_eq!(code, 1);
    assert!(
        one_line_error(&err).contains("--blas applies to the casadi backend"),
        "{err}"
    );
    let wheel_blas = format!(
        "{}/libcasadi-tp-openblas.so.0",
        casadi_ffi::casadi_lib_dir()
    );
    let (code, err, _) = solve("scipy-openblas", &[], &[("LD_PRELOAD", &wheel_blas)]);
    assert_eq!(code, 1);
    let line = one_line_error(&err);
    assert!(line.contains("an OpenBLAS is loaded already"), "{line}");
    // ... and the jumps preloaded under --blas wheel (IPOPT would run on them unlabelled).
    let jumps = mpc_compare::nlp::blas::Blas::scipy_openblas_dir()
        .unwrap()
        .join("libcasadi-tp-openblas.so.0");
    let (code, err, _) = solve("wheel", &[], &[("LD_PRELOAD", jumps.to_str().unwrap())]);
    assert_eq!(code, 1);
    let line = one_line_error(&err);
    assert!(
        line.contains("an OpenBLAS other than the casadi wheel's is loaded"),
        "{line}"
    );
    let line = refused(&[
        "solve",
        "--plant",
        "bsm1",
        "--controller",
        "pi",
        "--steps",
        "2",
        "--blas",
        "scipy-openblas",
    ]);
    assert!(
        line.contains("--blas applies to the MPC controllers"),
        "{line}"
    );
}
