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
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use bbk_envs::EpisodeRecord;

use crate::UsageError;
use crate::lock::{DirLock, meaningful_entries, remove_temporaries};

/// Files written to `--out`.
pub const FILES: [&str; 4] = [
    "config.json",
    "episodes.csv",
    "summary.json",
    crate::commands::run::CHECKPOINT,
];

/// An open `--out` directory, locked for this process ([`DirLock`]).
pub struct OutDir {
    dir: PathBuf,
    /// `episodes.csv`, opened for appending; each row is one `write_all`, so that a failed write can be
    /// undone by cutting the file back to `whole_len` (no buffer is left to be flushed later).
    episodes: File,
    /// The length of `episodes.csv` after its last whole row.
    whole_len: u64,
    _lock: DirLock,
}

impl OutDir {
    /// Checks and prepares `dir` and writes `config.json` and the header of `episodes.csv`
    /// (`episode,return,length,best_return,theta_0,…`).
    ///
    /// # Errors
    /// [`UsageError`] when `dir` is a file, is a non-empty directory and `force` is false, is held by
    /// another process, or cannot be created or written (a directory this call created is removed
    /// again).
    pub fn create(
        dir: &Path,
        force: bool,
        config: &serde_json::Value,
        dim: usize,
    ) -> anyhow::Result<Self> {
        let lock = DirLock::acquire("--out", dir)?;
        let opened = Self::create_locked(dir, force, config).and_then(|()| {
            Self::open_episodes(dir, dim, &[]).map_err(|e| {
                UsageError(format!("--out {}: cannot write: {e}", dir.display())).into()
            })
        });
        match opened {
            Ok((episodes, whole_len)) => Ok(Self {
                dir: dir.to_path_buf(),
                episodes,
                whole_len,
                _lock: lock,
            }),
            Err(e) => {
                lock.abandon();
                Err(e)
            }
        }
    }

    fn create_locked(dir: &Path, force: bool, config: &serde_json::Value) -> anyhow::Result<()> {
        let usage = |what: &str, e: std::io::Error| {
            UsageError(format!("--out {}: {what}: {e}", dir.display()))
        };
        // We hold the lock: every temporary file here is a killed process's.
        remove_temporaries(dir).map_err(|e| usage("cannot remove stale temporary files", e))?;
        {
            let non_empty = !meaningful_entries(dir)
                .map_err(|e| usage("cannot read", e))?
                .is_empty();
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
        }
        let text = serde_json::to_string_pretty(config)? + "\n";
        write_atomically(dir, "config.json", text.as_bytes())
            .map_err(|e| usage("cannot write", e))?;
        Ok(())
    }

    /// Reopens the `--out` directory of an interrupted run: its `config.json` must be the one these
    /// arguments write, and `episodes.csv` is rewritten atomically from the checkpoint's `records`.
    ///
    /// # Errors
    /// [`UsageError`] when `dir` holds no run, a run with other settings, or is held by another
    /// process.
    pub fn resume(
        dir: &Path,
        config: &serde_json::Value,
        dim: usize,
        records: &[EpisodeRecord],
    ) -> anyhow::Result<Self> {
        let usage = |what: String| UsageError(format!("--out {} --resume: {what}", dir.display()));
        if !dir.is_dir() {
            anyhow::bail!(usage("is not a directory holding a run".into()));
        }
        let lock = DirLock::acquire("--out", dir)?;
        remove_temporaries(dir)
            .map_err(|e| usage(format!("cannot remove stale temporary files: {e}")))?;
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
        let (episodes, whole_len) = Self::open_episodes(dir, dim, records)
            .map_err(|e| usage(format!("cannot write episodes.csv: {e}")))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            episodes,
            whole_len,
            _lock: lock,
        })
    }

    /// Writes `episodes.csv` with its header and `records` atomically, then opens it for appending;
    /// returns the file and its length.
    fn open_episodes(
        dir: &Path,
        dim: usize,
        records: &[EpisodeRecord],
    ) -> std::io::Result<(File, u64)> {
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
        Ok((file, text.len() as u64))
    }

    /// Appends one row to `episodes.csv`.
    ///
    /// # Errors
    /// The write's error (a full disk, a file size limit). The file is then cut back to its last whole
    /// row, so that it stays valid; the caller stops the search.
    pub fn episode(&mut self, record: &EpisodeRecord) -> anyhow::Result<()> {
        let row = csv_row(record) + "\n";
        append_whole_row(&mut self.episodes, &mut self.whole_len, row.as_bytes()).map_err(
            |AppendError { write, cut }| {
                let path = self.dir.join("episodes.csv");
                anyhow::Error::new(write).context(match cut {
                    None => format!(
                        "writing {} (it holds every episode before episode {})",
                        path.display(),
                        record.episode
                    ),
                    Some(cut) => format!(
                        "writing {} (and cutting its torn last row failed too: {cut})",
                        path.display()
                    ),
                })
            },
        )
    }

    /// Writes `summary.json` atomically.
    ///
    /// # Errors
    /// An error writing `summary.json`.
    pub fn finish(self, summary: &serde_json::Value) -> anyhow::Result<()> {
        let text = serde_json::to_string_pretty(summary)? + "\n";
        write_atomically(&self.dir, "summary.json", text.as_bytes())
            .with_context(|| format!("writing {}", self.dir.join("summary.json").display()))
    }
}

/// A file rows are appended to: writes, and cutting back to a length.
trait AppendFile: Write {
    fn cut_to(&mut self, len: u64) -> std::io::Result<()>;
}

impl AppendFile for File {
    fn cut_to(&mut self, len: u64) -> std::io::Result<()> {
        self.set_len(len)
    }
}

/// A failed append: the write's error, and the cut's if cutting the torn row back failed too.
#[derive(Debug)]
struct AppendError {
    write: std::io::Error,
    cut: Option<std::io::Error>,
}

/// Appends `row` to `file`, whose whole rows end at `whole_len`. A write can fail half-way (a full disk
/// takes part of the row), so on error the file is cut back to `whole_len` and stays a valid CSV.
/// Cutting frees space, so it works on a full disk too.
fn append_whole_row<F: AppendFile>(
    file: &mut F,
    whole_len: &mut u64,
    row: &[u8],
) -> Result<(), AppendError> {
    match file.write_all(row) {
        Ok(()) => {
            *whole_len += row.len() as u64;
            Ok(())
        }
        Err(write) => Err(AppendError {
            write,
            cut: file.cut_to(*whole_len).err(),
        }),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A disk with room for `room` more bytes: a write takes what fits and then fails, as a full disk
    /// does, leaving a torn row. `cut_fails` makes cutting fail too.
    struct FillingDisk {
        bytes: Vec<u8>,
        room: usize,
        cut_fails: bool,
    }

    impl Write for FillingDisk {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.room == 0 {
                return Err(std::io::Error::from(std::io::ErrorKind::StorageFull));
            }
            let n = buf.len().min(self.room);
            self.bytes.extend_from_slice(&buf[..n]);
            self.room -= n;
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl AppendFile for FillingDisk {
        fn cut_to(&mut self, len: u64) -> std::io::Result<()> {
            if self.cut_fails {
                return Err(std::io::Error::other("cut refused"));
            }
            self.bytes.truncate(len as usize);
            Ok(())
        }
    }

    /// The episodes.csv path of a full disk: the row is torn half-way, and the file is cut back to its
    /// last whole row (the binary's tests reach the checkpoint's path only: on a disk that fills, the
    /// checkpoint, rewritten whole after every episode, always needs room before the row does).
    #[test]
    fn a_row_torn_by_a_full_disk_is_cut_back_to_the_last_whole_row() {
        let header = b"episode,return\n".to_vec();
        // Room for the first row and `room` bytes of the second (7 bytes): torn at every place.
        for room in 0..=7 {
            let mut disk = FillingDisk {
                bytes: header.clone(),
                room: 6 + room,
                cut_fails: false,
            };
            let mut whole_len = header.len() as u64;
            append_whole_row(&mut disk, &mut whole_len, b"1,-10\n").expect("fits");
            let whole = [header.as_slice(), b"1,-10\n"].concat();
            match append_whole_row(&mut disk, &mut whole_len, b"2,-9.5\n") {
                Ok(()) => assert_eq!(room, 7, "wrote past the disk"),
                Err(AppendError { write, cut }) => {
                    assert!(room < 7);
                    assert_eq!(write.kind(), std::io::ErrorKind::StorageFull);
                    assert!(cut.is_none());
                    assert_eq!(disk.bytes, whole, "room {room}: torn row left");
                    assert_eq!(whole_len, whole.len() as u64);
                }
            }
        }
        // A cut that fails as well is reported, not hidden.
        let mut disk = FillingDisk {
            bytes: header.clone(),
            room: 3,
            cut_fails: true,
        };
        let mut whole_len = header.len() as u64;
        let error = append_whole_row(&mut disk, &mut whole_len, b"1,-10\n").expect_err("full");
        assert!(error.cut.is_some());
        assert_eq!(whole_len, header.len() as u64);
    }
}
