//! A run directory never loses work by accident: a run of the same config continues
//! from its checkpoint unless told to start again, a run refuses to start in a
//! directory that holds a run of another config (unless told to overwrite it), and a
//! resumed run refuses to continue one of another config at all (its checkpoint
//! belongs to those results). "Another config" means another results table
//! ([`ExperimentConfig::results_toml`]): where the run writes, how it serves workers
//! and its thread counts do not count.

use std::path::Path;

use metapolicy_common::config::ExperimentConfig;

use super::Resume;
use super::checkpoint::CheckpointFile;
use crate::error::{Error, Result};

/// A learner's hold on a run directory while it runs (an exclusive lock on its
/// `.lock`, released when dropped or when the process dies): a second learner on the
/// same directory is refused, as their rows and checkpoints would interleave.
pub struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    pub fn take(dir: &Path) -> Result<RunLock> {
        use std::os::unix::fs::OpenOptionsExt;
        let path = dir.join(".lock");
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| Error::io(format!("opening {}", path.display()), e))?;
        match file.try_lock() {
            Ok(()) => Ok(RunLock { _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(Error::File {
                path: dir.to_path_buf(),
                message: "is in use by another learner (it holds the directory's .lock): \
                          wait for it to finish, or give this run another --run-dir"
                    .into(),
            }),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(Error::io(format!("locking {}", path.display()), e))
            }
        }
    }
}

/// What a run told neither `--resume` nor `--overwrite` does: it continues the
/// run of the same config that `dir` holds, from its checkpoint (resuming is
/// bit-identical to an uninterrupted run, so nothing is lost and nothing changes),
/// and starts otherwise (where a run of another config is, the guard then refuses).
pub fn unless_told(dir: &Path, cfg: &ExperimentConfig) -> Resume {
    let same = ExperimentConfig::load(&dir.join("config.toml"))
        .is_ok_and(|there| there.results_toml() == cfg.results_toml());
    if same { Resume::IfPresent } else { Resume::No }
}

/// Whether a run in `dir` with `resume` continues from a checkpoint.
pub fn resumes(dir: &Path, resume: Resume) -> bool {
    match resume {
        Resume::No => false,
        Resume::Yes => true,
        Resume::IfPresent => CheckpointFile::in_dir(dir).exists(),
    }
}

/// Checks `dir` before a run of `cfg` writes into it.
pub fn check_run_directory(
    dir: &Path,
    cfg: &ExperimentConfig,
    resuming: bool,
    overwrite: bool,
) -> Result<()> {
    let path = dir.join("config.toml");
    if !path.exists() {
        return Ok(());
    }
    let there = match ExperimentConfig::load(&path) {
        Ok(there) => there,
        // Not readable as a config: it is not a run of this system's, or a damaged one.
        Err(e) if !overwrite => {
            return Err(Error::File {
                path,
                message: format!(
                    "the run directory's config cannot be read ({e}); pass --overwrite to replace the run, or --run-dir to run elsewhere"
                ),
            });
        }
        Err(_) => return Ok(()),
    };
    let differs = differing_keys(&there.results_toml(), &cfg.results_toml());
    if differs.is_empty() || (overwrite && !resuming) {
        return Ok(());
    }
    let shown = if differs.len() > 6 {
        format!("{}, ... ({} keys)", differs[..6].join(", "), differs.len())
    } else {
        differs.join(", ")
    };
    let what = if resuming {
        "cannot resume it with this config: start it afresh elsewhere with --run-dir, or resume with the config it ran"
    } else {
        "pass --overwrite to replace that run, or --run-dir to run elsewhere"
    };
    Err(Error::File {
        path: dir.to_path_buf(),
        message: format!("holds a run of another config (it differs in {shown}); {what}"),
    })
}

/// The dotted keys whose values differ between two configs' TOML.
fn differing_keys(a: &str, b: &str) -> Vec<String> {
    let parse = |t: &str| t.parse::<toml::Table>().unwrap_or_default();
    let mut keys = Vec::new();
    walk("", &parse(a), &parse(b), &mut keys);
    keys
}

fn walk(prefix: &str, a: &toml::Table, b: &toml::Table, out: &mut Vec<String>) {
    let mut names: Vec<&String> = a.keys().chain(b.keys()).collect();
    names.sort();
    names.dedup();
    for name in names {
        let key = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        match (a.get(name), b.get(name)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => walk(&key, x, y, out),
            (x, y) if x != y => out.push(key),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differing_keys_are_named_by_their_dotted_path() {
        let a = "seed = 1\n[train]\niterations = 5\nbatch_size = 10\n[trpo]\nstep_size = 0.1\n";
        let b = "seed = 1\n[train]\niterations = 6\nbatch_size = 10\n[domain]\nkind = \"x\"\n";
        assert_eq!(
            differing_keys(a, b),
            vec!["domain", "train.iterations", "trpo"]
        );
        assert!(differing_keys(a, a).is_empty());
    }
}
