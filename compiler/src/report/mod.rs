//! Human- and machine-readable reports about a graph.

pub mod flow;
pub mod gap8;
pub mod inner_loops;
pub mod inspect;
pub mod plan;
pub mod rv32;
pub mod svg;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The build's `report.json` read back typed, with its path; a report this nfc cannot read is
/// an error that says to recompile.
pub(crate) fn read_build_report(build: &Path) -> Result<(PathBuf, crate::plan::Report)> {
    let json_path = build.join("report.json");
    let text = std::fs::read_to_string(&json_path).map_err(|e| Error::io(&json_path, e))?;
    let report = serde_json::from_str(&text).map_err(|e| Error::Data {
        path: json_path.clone(),
        msg: format!("not a plan report of this nfc ({e}): recompile the build"),
    })?;
    Ok((json_path, report))
}

/// Writes `report` back to the build's `report.json` and puts `section` (whose text starts with
/// `heading`) at the end of `report.txt`, in place of an earlier section with that heading and
/// whatever followed it.
pub(crate) fn write_build_report(
    build: &Path,
    report: &crate::plan::Report,
    heading: &str,
    section: &str,
) -> Result<()> {
    let json_path = build.join("report.json");
    let json = serde_json::to_string_pretty(report).map_err(|e| Error::Usage(e.to_string()))?;
    std::fs::write(&json_path, json).map_err(|e| Error::io(&json_path, e))?;
    let txt_path = build.join("report.txt");
    let old = std::fs::read_to_string(&txt_path).map_err(|e| Error::io(&txt_path, e))?;
    let kept = old
        .find(&format!("\n{heading}"))
        .map_or(&old[..], |i| &old[..i]);
    std::fs::write(&txt_path, format!("{}\n\n{section}", kept.trim_end()))
        .map_err(|e| Error::io(&txt_path, e))
}
