//! Result files: atomic writes (temp file + rename in the same directory) and the provenance
//! block every results file carries (versions, machine, command line).
use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

/// Provenance recorded in every results file.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Provenance {
    pub tool: String,
    pub tool_version: String,
    pub casadi_version: String,
    pub ipopt_version: String,
    /// The OpenBLAS under IPOPT's MUMPS (its `openblas_get_config`: version, build, kernels;
    /// `--blas`), once the IPOPT plugin is loaded; absent in data and surrogate files, which
    /// must not depend on whether a solve ran before them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blas: Option<String>,
    pub command: Vec<String>,
    pub machine: Machine,
    pub created_unix: u64,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Machine {
    pub os: String,
    pub arch: String,
    pub cpus: usize,
    pub omp_num_threads: Option<String>,
}

impl Provenance {
    pub fn collect() -> Self {
        Provenance {
            tool: "mpc-compare".into(),
            tool_version: env!("CARGO_PKG_VERSION").into(),
            casadi_version: casadi_ffi::casadi_version().into(),
            ipopt_version: casadi_ffi::BUNDLED_IPOPT_VERSION.into(),
            blas: casadi_ffi::blas_config(),
            command: std::env::args().collect(),
            machine: Machine {
                os: std::env::consts::OS.into(),
                arch: std::env::consts::ARCH.into(),
                cpus: std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1),
                omp_num_threads: std::env::var("OMP_NUM_THREADS").ok(),
            },
            created_unix: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        }
    }
}

impl Provenance {
    /// Provenance without the creation time and command line, for files that must be
    /// byte-identical across re-runs (data sets, surrogates).
    pub fn collect_without_time() -> Self {
        Provenance {
            created_unix: 0,
            command: vec![],
            blas: None,
            ..Self::collect()
        }
    }
}

/// Temporary files being written right now (removed by [`remove_temporaries`] on SIGINT).
static IN_FLIGHT: std::sync::Mutex<Vec<std::path::PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Remove every temporary file a [`write_atomic`] is writing (the CLI's SIGINT handler calls
/// this before exiting, so an interrupted run leaves only complete files).
pub fn remove_temporaries() {
    if let Ok(list) = IN_FLIGHT.lock() {
        for p in list.iter() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Write `bytes` to `path` atomically: a temporary file in the same directory, fsync, rename.
/// An interrupted run leaves either the old file or the new one, never a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        anyhow::bail!("output directory {} does not exist", dir.display());
    }
    let mut tmp = tempfile::Builder::new()
        .prefix(".mpc-compare-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .with_context(|| format!("cannot write in output directory {}", dir.display()))?;
    let tmp_path = tmp.path().to_path_buf();
    if let Ok(mut l) = IN_FLIGHT.lock() {
        l.push(tmp_path.clone());
    }
    let result = (|| -> Result<()> {
        tmp.write_all(bytes)
            .with_context(|| format!("cannot write {}", path.display()))?;
        tmp.as_file().sync_all().ok();
        tmp.persist(path)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {}", path.display(), e.error))?;
        Ok(())
    })();
    if let Ok(mut l) = IN_FLIGHT.lock() {
        l.retain(|p| p != &tmp_path);
    }
    result
}

/// Serialize as pretty JSON and write atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).context("serializing results")?;
    write_atomic(path, text.as_bytes())
}

/// Read a JSON document; parse errors name the file, line and column.
pub fn read_json(path: &Path, what: &str) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {what} {}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: line {} column {}: {e}",
            path.display(),
            e.line(),
            e.column()
        )
    })
}
