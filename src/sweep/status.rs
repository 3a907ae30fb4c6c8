//! `sweep status`: where every unit of a sweep stands.
use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;

use super::run::{has_result, is_running_locally};
use super::{log_path, Manifest};

/// The state of one unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum UnitStatus {
    /// Its result file is complete.
    Done,
    /// A local worker or a live Slurm task runs it now.
    Running,
    /// In a queued Slurm task.
    Queued,
    /// It ran (it has a log) and left no result.
    Failed,
    /// It never ran.
    Missing,
}

impl UnitStatus {
    pub fn name(self) -> &'static str {
        match self {
            UnitStatus::Done => "done",
            UnitStatus::Running => "running",
            UnitStatus::Queued => "queued",
            UnitStatus::Failed => "failed",
            UnitStatus::Missing => "missing",
        }
    }
}

/// The status of every unit, in manifest order. Slurm jobs are asked about only if the sweep
/// has submitted any (`DIR/slurm/jobs.json`); `slurm_note` then says if squeue did not answer.
pub fn unit_status(dir: &Path, manifest: &Manifest) -> Result<(Vec<UnitStatus>, Option<String>)> {
    let mut held = BTreeMap::new();
    let mut note = None;
    if !super::slurm::Jobs::load(dir)?.submissions.is_empty() {
        match super::slurm::units_in_live_jobs(dir) {
            Ok(h) => held = h,
            Err(e) => note = Some(format!("Slurm jobs not checked: {e:#}")),
        }
    }
    let status = manifest
        .units
        .iter()
        .map(|u| {
            if has_result(dir, &u.hash) {
                UnitStatus::Done
            } else if is_running_locally(dir, &u.hash) {
                UnitStatus::Running
            } else if let Some(state) = held.get(&u.hash) {
                if state == "PENDING" {
                    UnitStatus::Queued
                } else {
                    UnitStatus::Running
                }
            } else if log_path(dir, &u.hash).exists() {
                UnitStatus::Failed
            } else {
                UnitStatus::Missing
            }
        })
        .collect();
    Ok((status, note))
}
