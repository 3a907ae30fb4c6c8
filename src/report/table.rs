//! A simple table written as Markdown, CSV and JSON.
use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use crate::io::{write_atomic, write_json};

#[derive(Debug, Clone, Serialize)]
pub struct Table {
    pub title: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Free-text notes printed under the table (definitions, sources).
    pub notes: Vec<String>,
}

impl Table {
    /// Column headers from string slices.
    pub fn headers(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### {}\n\n| {} |\n|{}|\n",
            self.title,
            self.columns.join(" | "),
            self.columns
                .iter()
                .map(|_| "---")
                .collect::<Vec<_>>()
                .join("|")
        );
        for r in &self.rows {
            s += &format!("| {} |\n", r.join(" | "));
        }
        for n in &self.notes {
            s += &format!("\n{n}\n");
        }
        s
    }
    pub fn csv(&self) -> String {
        let esc = |v: &String| {
            if v.contains(',') || v.contains('"') {
                format!("\"{}\"", v.replace('"', "\"\""))
            } else {
                v.clone()
            }
        };
        let mut s = self.columns.iter().map(esc).collect::<Vec<_>>().join(",") + "\n";
        for r in &self.rows {
            s += &(r.iter().map(esc).collect::<Vec<_>>().join(",") + "\n");
        }
        s
    }
    /// Write `<stem>.md`, `<stem>.csv`, `<stem>.json` into `dir`.
    pub fn write(&self, dir: &Path, stem: &str) -> Result<()> {
        write_atomic(&dir.join(format!("{stem}.md")), self.markdown().as_bytes())?;
        write_atomic(&dir.join(format!("{stem}.csv")), self.csv().as_bytes())?;
        write_json(&dir.join(format!("{stem}.json")), self)
    }
}
