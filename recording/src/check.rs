//! The offline check of a recording as Foxglove would read it (feature `client`): runs
//! `scripts/observability/check_mcap.py` (the `mcap` Python reader and Foxglove's protobuf
//! schemas) in the project venv and returns its JSON report.

use anyhow::{bail, Context as _, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root, from where this crate sits in it.
fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Check the MCAP file `mcap`, whose frame transforms must be rooted at `base_frame`. Fails when
/// the project venv is missing (the README's test command creates it) or the script itself fails.
pub fn check_mcap(mcap: &Path, base_frame: &str) -> Result<serde_json::Value> {
    let python = repository().join(".venv/bin/python");
    if !python.exists() {
        bail!(
            "the recording check needs the project venv at {} (the README's test command creates it)",
            python.display()
        );
    }
    let out = Command::new(&python)
        .arg(repository().join("scripts/observability/check_mcap.py"))
        .arg(mcap)
        .arg(base_frame)
        .output()
        .with_context(|| format!("run {}", python.display()))?;
    if !out.status.success() {
        bail!(
            "check_mcap.py {}: {}",
            mcap.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    serde_json::from_slice(&out.stdout).context("check_mcap.py printed no JSON report")
}
