//! Progress of a reproduction: an overall bar and one bar per closed loop on a terminal, plain
//! lines on stderr otherwise.
use std::io::IsTerminal;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// Progress: an overall bar and a bar per closed loop on a terminal, plain lines otherwise.
pub(crate) struct Progress {
    multi: MultiProgress,
    pub(crate) overall: ProgressBar,
    tty: bool,
}

impl Progress {
    pub(crate) fn new(total: u64) -> Self {
        let tty = std::io::stderr().is_terminal();
        let multi = MultiProgress::new();
        let overall = if tty {
            let b = multi.add(ProgressBar::new(total));
            b.set_style(
                ProgressStyle::with_template("reproduce [{bar:40}] {pos}/{len} tasks, {elapsed}")
                    .expect("valid template"),
            );
            b
        } else {
            ProgressBar::hidden()
        };
        Progress {
            multi,
            overall,
            tty,
        }
    }
    pub(crate) fn line(&self, msg: &str) {
        if self.tty {
            let _ = self.multi.println(msg);
        } else {
            eprintln!("{msg}");
        }
    }
    pub(crate) fn task_done(&self) {
        self.overall.inc(1);
    }
    pub(crate) fn run_bar(&self, steps: usize, msg: String) -> ProgressBar {
        if !self.tty {
            return ProgressBar::hidden();
        }
        let b = self
            .multi
            .insert_before(&self.overall, ProgressBar::new(steps as u64));
        b.set_style(
            ProgressStyle::with_template("  {msg} [{bar:30}] {pos}/{len} steps")
                .expect("valid template"),
        );
        b.set_message(msg);
        b
    }
}
