//! One process per output directory: an advisory lock on `DIR/.bbk-lock`.
//!
//! `bbk-cli run --out DIR` and `bbk-cli experiment --out DIR` hold an exclusive `flock` on
//! `DIR/.bbk-lock` from before they look at the directory until they exit. A second process on the
//! same directory is refused at once with a message naming the holder; a process that died (even by
//! kill -9) holds nothing, because the operating system drops its locks. The lock file itself is not a
//! result: it is left in place and ignored by every check of what a directory holds.

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use bbk_core::session::TEMPORARY_MARK;

use crate::UsageError;

/// The lock file's name in an output directory.
pub const LOCK_FILE: &str = ".bbk-lock";

/// An output directory held by this process until the value is dropped.
#[derive(Debug)]
pub struct DirLock {
    _file: File,
    /// The directory, when this process created it (and may remove it again if it refuses to write).
    created: Option<PathBuf>,
    /// The lock file, when this process created it in a directory that existed: a refusal removes it,
    /// so that a directory bbk would not write to is left as it was.
    created_lock_file: Option<PathBuf>,
}

impl DirLock {
    /// Creates `dir` if needed and locks it.
    ///
    /// # Errors
    /// [`UsageError`] when `dir` exists and is not a directory, cannot be created, or is held by another
    /// process (its id is in the message).
    pub fn acquire(flag: &str, dir: &Path) -> anyhow::Result<Self> {
        let shown = dir.display();
        let created = if dir.exists() {
            if !dir.is_dir() {
                anyhow::bail!(UsageError(format!(
                    "{flag} {shown}: exists and is not a directory"
                )));
            }
            None
        } else {
            fs::create_dir_all(dir)
                .map_err(|e| UsageError(format!("{flag} {shown}: cannot create: {e}")))?;
            Some(dir.to_path_buf())
        };
        let refuse = |what: String, created: &Option<PathBuf>| {
            if let Some(dir) = created {
                let _ = fs::remove_dir_all(dir);
            }
            UsageError(format!("{flag} {shown}: {what}"))
        };
        let path = dir.join(LOCK_FILE);
        let open = |new: bool| {
            OpenOptions::new()
                .read(true)
                .write(true)
                .create_new(new)
                .truncate(false)
                .open(&path)
        };
        let (mut file, new_lock_file) = match open(true) {
            Ok(file) => (file, true),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => match open(false) {
                Ok(file) => (file, false),
                Err(e) => anyhow::bail!(refuse(format!("cannot open {LOCK_FILE}: {e}"), &created)),
            },
            Err(e) => anyhow::bail!(refuse(format!("cannot create {LOCK_FILE}: {e}"), &created)),
        };
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = match holder.trim() {
                    "" => "another process".to_string(),
                    pid => format!("process {pid}"),
                };
                anyhow::bail!(UsageError(format!(
                    "{flag} {shown}: {holder} is writing there (bbk-cli holds {LOCK_FILE} while it \
                     runs); wait for it to finish, or choose another directory"
                )));
            }
            Err(fs::TryLockError::Error(e)) => {
                anyhow::bail!(refuse(format!("cannot lock {LOCK_FILE}: {e}"), &created))
            }
        }
        // The holder's id, for the message another process shows. Best effort: the lock is what counts.
        let _ = file
            .set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "{}", std::process::id()));
        let created_lock_file = (new_lock_file && created.is_none()).then_some(path);
        Ok(Self {
            _file: file,
            created,
            created_lock_file,
        })
    }

    /// Leaves the directory as this process found it, for a refusal after the lock was taken (a
    /// non-empty directory, a configuration that cannot be written): removes the directory if this
    /// process created it, else the lock file if this process created that.
    pub fn abandon(self) {
        if let Some(dir) = &self.created {
            let _ = fs::remove_dir_all(dir);
        } else if let Some(lock_file) = &self.created_lock_file {
            let _ = fs::remove_file(lock_file);
        }
    }
}

/// The entries of `dir` that are results or inputs of a run: everything but the lock file and the
/// temporary files of atomic writes (`.NAME.bbk-tmp-PID`), which hold nothing anyone needs.
pub fn meaningful_entries(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name == LOCK_FILE || is_temporary(&name) {
            continue;
        }
        out.push(entry.path());
    }
    Ok(out)
}

/// Whether `name` is a temporary file of bbk's atomic writer (`.NAME.bbk-tmp-PID`). Nothing else
/// matches, so cleaning up never removes a file of the user's.
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.')
        && name.rsplit_once(TEMPORARY_MARK).is_some_and(|(file, pid)| {
            file.len() > 1 && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
        })
}

/// Removes every temporary file of an atomic write under `dir` (recursively). Only called while holding
/// the directory's lock, when no other bbk process can be writing there, so every such file is stale.
pub fn remove_temporaries(dir: &Path) -> std::io::Result<usize> {
    let mut removed = 0;
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(0);
    };
    for entry in entries {
        let entry = entry?;
        let kind = entry.file_type()?;
        if kind.is_dir() {
            removed += remove_temporaries(&entry.path())?;
        } else if kind.is_file() && is_temporary(&entry.file_name().to_string_lossy()) {
            fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}
