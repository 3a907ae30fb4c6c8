//! The `mpc-compare` command line. Every failure is one line on stderr and a non-zero exit.
//!
//! This file is the clap root and the dispatch only; each command (its arguments, an example
//! in its `--help`, and its handler) is a module of [`cli`], the option groups several
//! commands share are in [`cli::options`].
#![forbid(unsafe_code)]
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(
    name = "mpc-compare",
    version,
    about = "Model approximation methods inside MPC: TPWL, POD, subspace ID and NN surrogates on benchmark plants",
    after_help = "Examples:
  mpc-compare reproduce --quick
  mpc-compare solve --plant alkylation --model subspace --controller empc --steps 5
  mpc-compare <command> --help"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Simulate(cli::simulate::Args),
    Identify(cli::identify::Args),
    OpenLoop(cli::open_loop::Args),
    Diagnose(cli::diagnose::Args),
    Solve(cli::solve::Args),
    Reproduce(cli::reproduce::Args),
    Bench(cli::bench::Args),
    Crosscheck(cli::crosscheck::Args),
    NlpSolve(cli::nlp_solve::Args),
    Info(cli::info::Args),
    Sweep(cli::sweep::Args),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // --help and --version are successes; usage errors exit 2 with clap's message.
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // Keep IPOPT's and MUMPS' freed work arrays in the heap between solves (see
    // casadi_ffi::keep_freed_memory: page faults cost a small solve about 15 %).
    if !casadi_ffi::keep_freed_memory() {
        eprintln!("warning: glibc refused the malloc settings; small solves may be slower");
    }
    // SIGINT: remove the temporary files of writes in progress (complete files stay; caches are
    // reused by the next run), then exit 130 as a shell does.
    let _ = ctrlc::set_handler(|| {
        mpc_compare::io::remove_temporaries();
        eprintln!("\ninterrupted: partial files removed; re-running resumes from the cache");
        std::process::exit(130);
    });
    // The libcasadi loaded at run time must be the one we were built against (a pip upgrade
    // of the wheel keeps the library's file name); the message names scripts/setup.sh.
    if let Err(e) = casadi_ffi::check_installation() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Identify(a) => cli::identify::run(a),
        Command::OpenLoop(a) => cli::open_loop::run(a),
        Command::Diagnose(a) => cli::diagnose::run(a),
        Command::Solve(a) => cli::solve::run(a),
        Command::Reproduce(a) => cli::reproduce::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Crosscheck(a) => cli::crosscheck::run(a),
        Command::NlpSolve(a) => cli::nlp_solve::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Sweep(a) => cli::sweep::run(a),
    }
}
