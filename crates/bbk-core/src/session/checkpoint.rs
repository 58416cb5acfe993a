//! The versioned checkpoint of a [`Session`](super::Session), and how it reaches the disk.
//!
//! A checkpoint is the serialised state, not a history to replay: the specification, the generator's
//! state, every observation (with its trajectories for the behaviour kernel), the model's
//! hyper-parameters and bookkeeping ([`ModelState`]) and, for a session that runs episodes, the episode
//! records. Restoring it costs one factorisation (see [`BayesOpt::restore`](crate::bo::BayesOpt::restore)).
//!
//! Files are JSON, written atomically (a temporary file beside the target, flushed, then renamed), so
//! a kill at any moment leaves the old checkpoint or the new one. Reading refuses anything that is not
//! a regular file and anything larger than [`MAX_CHECKPOINT_BYTES`].

use std::fs;
use std::io::{Read, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::episodes::RunState;
use super::optimizer::StoredObservation;
use super::spec::SearchSpec;
use crate::bo::ModelState;
use crate::error::{Error, Result};
use crate::random::Pcg64State;

/// The `format` field of every checkpoint.
pub const CHECKPOINT_FORMAT: &str = "bbk.session";

/// The version this build writes and reads.
pub const CHECKPOINT_VERSION: u32 = 1;

/// The largest checkpoint file read (2 GiB): far above any real search (n = 1000 policies with
/// 1000-step trajectories of 10 features take about 200 MB), far below what would exhaust memory.
pub const MAX_CHECKPOINT_BYTES: u64 = 2 << 30;

/// A session's complete state as plain data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Always [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// [`CHECKPOINT_VERSION`] when written by this build.
    pub version: u32,
    /// The bbk version that wrote it.
    pub bbk_version: String,
    /// The search specification.
    pub spec: SearchSpec,
    /// The optimiser's generator.
    pub rng: Pcg64State,
    /// Every observation, in the order told.
    pub observations: Vec<StoredObservation>,
    /// The model's state beyond the observations.
    pub model: ModelState,
    /// The episode loop's state, for a session that ran episodes.
    pub run: Option<RunState>,
}

impl Checkpoint {
    /// Parses and checks the envelope (format and version); the content is checked when a session is
    /// restored from it.
    ///
    /// # Errors
    /// [`Error::InvalidCheckpoint`] for text that is not a checkpoint, or one of another format or
    /// version.
    pub fn from_json(bytes: &[u8]) -> Result<Self> {
        #[derive(Deserialize)]
        struct Envelope {
            format: String,
            version: u32,
        }
        let invalid = |reason: String| Error::InvalidCheckpoint { reason };
        let envelope: Envelope = serde_json::from_slice(bytes)
            .map_err(|e| invalid(format!("not a bbk checkpoint: {e}")))?;
        if envelope.format != CHECKPOINT_FORMAT {
            return Err(invalid(format!(
                "format {:?} is not {CHECKPOINT_FORMAT:?}",
                envelope.format
            )));
        }
        if envelope.version != CHECKPOINT_VERSION {
            return Err(invalid(format!(
                "version {} cannot be read by this bbk ({}), which reads version {CHECKPOINT_VERSION}",
                envelope.version,
                env!("CARGO_PKG_VERSION")
            )));
        }
        serde_json::from_slice(bytes).map_err(|e| invalid(format!("damaged content: {e}")))
    }

    /// The JSON text.
    ///
    /// # Errors
    /// [`Error::InvalidCheckpoint`] if serialisation fails (it cannot for a checkpoint made by a
    /// session: every float in it is finite).
    pub fn to_json(&self) -> Result<Vec<u8>> {
        serde_json::to_vec(self).map_err(|e| Error::InvalidCheckpoint {
            reason: format!("cannot serialise: {e}"),
        })
    }
}

/// What went wrong reading or writing a checkpoint file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointIoError {
    /// The operating system refused (permissions, a full disk, a missing directory).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The path names something that is not a regular file (a directory, device, FIFO or symbolic
    /// link), which a checkpoint must never replace or read.
    #[error("{path}: {what}, not a regular file")]
    NotRegularFile {
        /// The path.
        path: String,
        /// What it is.
        what: &'static str,
    },
    /// The file is larger than [`MAX_CHECKPOINT_BYTES`].
    #[error("{path}: {bytes} bytes is more than a checkpoint may hold ({MAX_CHECKPOINT_BYTES})")]
    TooLarge {
        /// The file.
        path: String,
        /// Its size.
        bytes: u64,
    },
    /// The content is not a valid checkpoint.
    #[error("{path}: {source}")]
    Invalid {
        /// The file.
        path: String,
        /// Why.
        source: Error,
    },
}

fn kind_of(metadata: &fs::Metadata) -> Option<&'static str> {
    let t = metadata.file_type();
    if t.is_file() {
        None
    } else if t.is_dir() {
        Some("a directory")
    } else if t.is_symlink() {
        Some("a symbolic link")
    } else {
        Some("a device, FIFO or socket")
    }
}

/// Refuses `path` unless it is missing or a regular file (not following a symbolic link).
fn check_target(path: &Path) -> std::result::Result<(), CheckpointIoError> {
    match fs::symlink_metadata(path) {
        Ok(metadata) => match kind_of(&metadata) {
            None => Ok(()),
            Some(what) => Err(CheckpointIoError::NotRegularFile {
                path: path.display().to_string(),
                what,
            }),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(source) => Err(CheckpointIoError::Io {
            path: path.display().to_string(),
            source,
        }),
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, flushed to disk, then
/// renamed over `path`. `path` must be missing or a regular file.
///
/// # Errors
/// [`CheckpointIoError::NotRegularFile`] and [`CheckpointIoError::Io`]; on error `path` is untouched
/// and the temporary file removed.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::result::Result<(), CheckpointIoError> {
    check_target(path)?;
    let io = |source| CheckpointIoError::Io {
        path: path.display().to_string(),
        source,
    };
    let name = path
        .file_name()
        .ok_or_else(|| io(std::io::Error::other("the path names no file")))?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = dir.join(tmp_name);
    let written = (|| {
        let mut file = fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        // Best effort: the temporary file is ours and holds nothing anyone needs.
        let _ = fs::remove_file(&tmp);
        return Err(io(e));
    }
    Ok(())
}

/// Reads a checkpoint file: a regular file (not through a symbolic link) of at most
/// [`MAX_CHECKPOINT_BYTES`].
///
/// # Errors
/// [`CheckpointIoError`] naming the problem.
pub fn read_checkpoint(path: &Path) -> std::result::Result<Checkpoint, CheckpointIoError> {
    let display = || path.display().to_string();
    let io = |source| CheckpointIoError::Io {
        path: display(),
        source,
    };
    let metadata = fs::symlink_metadata(path).map_err(io)?;
    if let Some(what) = kind_of(&metadata) {
        return Err(CheckpointIoError::NotRegularFile {
            path: display(),
            what,
        });
    }
    if metadata.len() > MAX_CHECKPOINT_BYTES {
        return Err(CheckpointIoError::TooLarge {
            path: display(),
            bytes: metadata.len(),
        });
    }
    let mut bytes = Vec::new();
    fs::File::open(path)
        .map_err(io)?
        // The bound holds even if the file grows after the size check.
        .take(MAX_CHECKPOINT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_CHECKPOINT_BYTES {
        return Err(CheckpointIoError::TooLarge {
            path: display(),
            bytes: bytes.len() as u64,
        });
    }
    Checkpoint::from_json(&bytes).map_err(|source| CheckpointIoError::Invalid {
        path: display(),
        source,
    })
}
