//! The `--out` directory of `bbk-cli run`: `config.json`, `episodes.csv` (row by row),
//! `checkpoint.json` (the session's, after every evaluation) and `summary.json` (atomically).
//!
//! `--resume` rewrites `episodes.csv` from the checkpoint's records (atomically), so a row written after
//! the last checkpoint, or one torn by a kill, is replaced by the row the continued run writes again.
//!
//! Nothing in these files but `summary.json`'s `seconds` depends on the wall clock, so the same
//! configuration gives the same bytes at any thread count apart from that one field. The summary's fields
//! are documented in the README ("What `bbk-cli run` writes").

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use bbk_envs::EpisodeRecord;

use crate::UsageError;

/// Files written to `--out`.
pub const FILES: [&str; 4] = [
    "config.json",
    "episodes.csv",
    "summary.json",
    crate::commands::run::CHECKPOINT,
];

/// An open `--out` directory.
pub struct OutDir {
    dir: PathBuf,
    episodes: BufWriter<File>,
    error: Option<std::io::Error>,
}

impl OutDir {
    /// Checks and prepares `dir` and writes `config.json` and the header of `episodes.csv`
    /// (`episode,return,length,best_return,theta_0,…`).
    ///
    /// # Errors
    /// [`UsageError`] when `dir` is a file, is a non-empty directory and `force` is false, or cannot be
    /// created or written.
    pub fn create(
        dir: &Path,
        force: bool,
        config: &serde_json::Value,
        dim: usize,
    ) -> anyhow::Result<Self> {
        let usage = |what: &str, e: std::io::Error| {
            UsageError(format!("--out {}: {what}: {e}", dir.display()))
        };
        if dir.exists() {
            if !dir.is_dir() {
                anyhow::bail!(UsageError(format!(
                    "--out {}: exists and is not a directory",
                    dir.display()
                )));
            }
            let non_empty = fs::read_dir(dir)
                .map_err(|e| usage("cannot read", e))?
                .next()
                .is_some();
            if non_empty && !force {
                anyhow::bail!(UsageError(format!(
                    "--out {}: directory is not empty (use --force to overwrite)",
                    dir.display()
                )));
            }
            for name in FILES {
                match fs::remove_file(dir.join(name)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(usage("cannot replace old results", e).into());
                    }
                    _ => {}
                }
            }
        } else {
            fs::create_dir_all(dir).map_err(|e| usage("cannot create", e))?;
        }
        let text = serde_json::to_string_pretty(config)? + "\n";
        write_atomically(dir, "config.json", text.as_bytes())
            .map_err(|e| usage("cannot write", e))?;
        Self::open_episodes(dir, dim, &[]).map_err(|e| usage("cannot write", e).into())
    }

    /// Reopens the `--out` directory of an interrupted run: its `config.json` must be the one these
    /// arguments write, and `episodes.csv` is rewritten atomically from the checkpoint's `records`.
    ///
    /// # Errors
    /// [`UsageError`] when `dir` holds no run, or a run with other settings.
    pub fn resume(
        dir: &Path,
        config: &serde_json::Value,
        dim: usize,
        records: &[EpisodeRecord],
    ) -> anyhow::Result<Self> {
        let usage = |what: String| UsageError(format!("--out {} --resume: {what}", dir.display()));
        let saved = fs::read_to_string(dir.join("config.json"))
            .map_err(|e| usage(format!("cannot read config.json: {e}")))?;
        let saved: serde_json::Value = serde_json::from_str(&saved)
            .map_err(|e| usage(format!("config.json is damaged: {e}")))?;
        if &saved != config {
            anyhow::bail!(usage(
                "config.json records other settings than these arguments (resume with the same ones)"
                    .into()
            ));
        }
        Self::open_episodes(dir, dim, records)
            .map_err(|e| usage(format!("cannot write episodes.csv: {e}")).into())
    }

    /// Writes `episodes.csv` with its header and `records` atomically, then opens it for appending.
    fn open_episodes(dir: &Path, dim: usize, records: &[EpisodeRecord]) -> std::io::Result<Self> {
        let mut text = String::from("episode,return,length,best_return");
        for d in 0..dim {
            text.push_str(&format!(",theta_{d}"));
        }
        text.push('\n');
        for record in records {
            text.push_str(&csv_row(record));
            text.push('\n');
        }
        write_atomically(dir, "episodes.csv", text.as_bytes())?;
        let file = fs::OpenOptions::new()
            .append(true)
            .open(dir.join("episodes.csv"))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            episodes: BufWriter::new(file),
            error: None,
        })
    }

    /// Appends one row to `episodes.csv` and flushes it. The first I/O error is kept for
    /// [`OutDir::finish`]; later rows are skipped.
    pub fn episode(&mut self, record: &EpisodeRecord) {
        if self.error.is_some() {
            return;
        }
        if let Err(e) =
            writeln!(self.episodes, "{}", csv_row(record)).and_then(|()| self.episodes.flush())
        {
            self.error = Some(e);
        }
    }

    /// Writes `summary.json` atomically.
    ///
    /// # Errors
    /// The first error writing `episodes.csv`, or an error writing `summary.json`.
    pub fn finish(mut self, summary: &serde_json::Value) -> anyhow::Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e).context(format!(
                "writing {}",
                self.dir.join("episodes.csv").display()
            ));
        }
        let text = serde_json::to_string_pretty(summary)? + "\n";
        write_atomically(&self.dir, "summary.json", text.as_bytes())
            .with_context(|| format!("writing {}", self.dir.join("summary.json").display()))
    }
}

/// One row of `episodes.csv`: `episode,return,length,best_return,theta_0,…`.
fn csv_row(record: &EpisodeRecord) -> String {
    let mut row = format!(
        "{},{},{},{}",
        record.episode, record.episode_return, record.length, record.best_return
    );
    for x in &record.theta {
        row.push_str(&format!(",{x}"));
    }
    row
}

/// Writes `dir/name` atomically (the session's writer: a synced temporary file renamed into place,
/// refusing to replace anything but a regular file).
pub fn write_atomically(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    bbk_core::session::write_atomically(&dir.join(name), bytes).map_err(|e| match e {
        bbk_core::session::CheckpointIoError::Io { source, .. } => source,
        other => std::io::Error::other(other.to_string()),
    })
}
