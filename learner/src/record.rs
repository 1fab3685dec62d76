//! The JSON records a run or a basis set leaves beside its other files
//! (`summary.json`, `bandit.json`, `distill.json`, a basis set's `summary.json`): one
//! type, [`RecordFile`], owns a record's file for writing and for reading, so its
//! name, its size bound and its errors are said once, by the [`Record`] it holds.

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use metapolicy_common::files::{read_bounded, write_atomically};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// A record: its file's name in its directory, and what an error calls it.
pub trait Record: Serialize + DeserializeOwned {
    /// E.g. `summary.json`.
    const FILE: &'static str;
    /// E.g. `run summary` ("… is not a run summary").
    const WHAT: &'static str;
}

/// The file of one record `T`.
pub struct RecordFile<T> {
    path: PathBuf,
    holds: PhantomData<fn() -> T>,
}

impl<T: Record> RecordFile<T> {
    /// `T::FILE` in `dir`.
    pub fn in_dir(dir: &Path) -> RecordFile<T> {
        RecordFile::at(dir.join(T::FILE))
    }

    /// A record kept under another name (a run's copy of its basis set's summary).
    pub fn at(path: PathBuf) -> RecordFile<T> {
        RecordFile {
            path,
            holds: PhantomData,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn exists(&self) -> bool {
        self.path.exists()
    }

    /// The record; an error names the file when it is missing, too large or not a
    /// `T`.
    pub fn read(&self) -> Result<T> {
        let bytes = read_bounded(&self.path, T::WHAT)?;
        serde_json::from_slice(&bytes)
            .map_err(|e| Error::parse(format!("{} is not a {}", self.path.display(), T::WHAT), e))
    }

    /// Writes `record` atomically (a reader never sees half of it).
    pub fn write(&self, record: &T) -> Result<()> {
        let text = serde_json::to_string_pretty(record)
            .map_err(|e| Error::parse(format!("encoding {}", self.path.display()), e))?;
        write_atomically(&self.path, text.as_bytes())?;
        Ok(())
    }
}
