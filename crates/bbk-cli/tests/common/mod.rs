//! What the end-to-end tests of the binary share.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs the built `bbk-cli` with `args`.
pub fn bbk(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bbk-cli"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// A fresh path (not created) under cargo's per-target temporary directory, named after `prefix` and
/// `tag`.
pub fn fresh_dir(prefix: &str, tag: &str) -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("{prefix}-{tag}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Adds one part to the fault suite's report: of `cases` faults of this kind, `held` left bbk's
/// promises intact. The report is the file named by `BBK_FAULT_REPORT`, one JSON line per part; CI
/// sets it and `.ci/fault_report.py` prints the total. Without it nothing is written (the tests still
/// assert that every case held).
#[allow(dead_code)] // not every test binary that shares this module reports
pub fn report_fault_cases(part: &str, held: usize, cases: usize) {
    use std::io::Write;
    let Some(report) = std::env::var_os("BBK_FAULT_REPORT") else {
        return;
    };
    let line = serde_json::json!({ "part": part, "held": held, "cases": cases }).to_string() + "\n";
    // One append of a short line: parts reported by tests running at once do not interleave.
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&report)
        .expect("the fault report can be opened");
    file.write_all(line.as_bytes())
        .expect("the fault report can be written");
}

/// Every file bbk wrote under `dir` is whole: each JSON file parses, each CSV file ends with a newline
/// and every row has the header's number of fields, each SVG is closed. Temporary files (`.NAME.bbk-tmp-PID`)
/// and the lock are not results and are not checked. Returns what is wrong.
#[allow(dead_code)]
pub fn files_are_whole(dir: &Path) -> Result<(), String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(()); // not created yet
    };
    for entry in entries {
        let path = entry.map_err(|e| e.to_string())?.path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        if name.starts_with('.') {
            continue;
        }
        if path.is_dir() {
            files_are_whole(&path)?;
            continue;
        }
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let whole = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::from_str::<serde_json::Value>(&text).is_ok(),
            Some("csv") => {
                let columns = text.lines().next().map(|h| h.split(',').count());
                text.ends_with('\n') && text.lines().all(|l| Some(l.split(',').count()) == columns)
            }
            Some("svg") => text.trim_end().ends_with("</svg>"),
            _ => true,
        };
        if !whole {
            return Err(format!("{} is not whole", path.display()));
        }
    }
    Ok(())
}
