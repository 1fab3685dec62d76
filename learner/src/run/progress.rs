//! `progress.csv`: one row per TRPO iteration, rllab's columns then ours. This file
//! owns the layout: [`ProgressRow`] is written and read back by column name, by the
//! run (resume, figures) and by the report alike.

use std::io::Write;
use std::path::{Path, PathBuf};

use metapolicy_common::files::{FNV_START, fnv1a_continue, read_bounded_text, write_atomically};

use super::tensorboard::EventFile;
use crate::error::{Error, Result};

/// One iteration's row.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ProgressRow {
    pub iteration: usize,
    /// Mean undiscounted return of the batch's episodes.
    pub average_return: f64,
    pub std_return: f64,
    pub max_return: f64,
    pub min_return: f64,
    /// Episodes in the batch.
    pub num_trajs: usize,
    pub mean_kl: f64,
    pub entropy: f64,
    pub loss_before: f64,
    pub loss_after: f64,
    pub explained_variance: f64,
    /// Share of the batch's episodes that reached the goal.
    pub success_rate: f64,
    /// Environment steps of all iterations so far, this one included.
    pub env_steps: u64,
    /// Seconds since the run started (summed over resumed processes).
    pub time: f64,
    pub itr_time: f64,
    pub samples_per_second: f64,
}

/// Which value of a row a column holds; the order is the file's.
pub(crate) const COLUMNS: [&str; 16] = [
    "Iteration",
    "AverageReturn",
    "StdReturn",
    "MaxReturn",
    "MinReturn",
    "NumTrajs",
    "MeanKL",
    "Entropy",
    "LossBefore",
    "LossAfter",
    "ExplainedVariance",
    "SuccessRate",
    "EnvSteps",
    "Time",
    "ItrTime",
    "SamplesPerSecond",
];

impl ProgressRow {
    /// The file's header line.
    pub fn header() -> String {
        COLUMNS.join(",")
    }

    /// The row's values in the columns' order (counts as floats).
    pub fn values(&self) -> [f64; 16] {
        [
            self.iteration as f64,
            self.average_return,
            self.std_return,
            self.max_return,
            self.min_return,
            self.num_trajs as f64,
            self.mean_kl,
            self.entropy,
            self.loss_before,
            self.loss_after,
            self.explained_variance,
            self.success_rate,
            self.env_steps as f64,
            self.time,
            self.itr_time,
            self.samples_per_second,
        ]
    }

    /// The row's CSV line (each number in Rust's shortest round-trip form, so reading
    /// it back gives the same bits).
    pub fn to_line(&self) -> String {
        [
            self.iteration.to_string(),
            self.average_return.to_string(),
            self.std_return.to_string(),
            self.max_return.to_string(),
            self.min_return.to_string(),
            self.num_trajs.to_string(),
            self.mean_kl.to_string(),
            self.entropy.to_string(),
            self.loss_before.to_string(),
            self.loss_after.to_string(),
            self.explained_variance.to_string(),
            self.success_rate.to_string(),
            self.env_steps.to_string(),
            self.time.to_string(),
            self.itr_time.to_string(),
            self.samples_per_second.to_string(),
        ]
        .join(",")
    }

    /// Reads a line laid out as `header` says; the error names the column.
    fn from_line(header: &[&str], line: &str) -> std::result::Result<Self, String> {
        let values: Vec<&str> = line.split(',').collect();
        if values.len() != header.len() {
            return Err(format!(
                "{} values for {} columns",
                values.len(),
                header.len()
            ));
        }
        let text = |name: &str| -> std::result::Result<&str, String> {
            header
                .iter()
                .position(|h| *h == name)
                .map(|i| values[i])
                .ok_or_else(|| format!("no column {name}"))
        };
        let float = |name: &str| -> std::result::Result<f64, String> {
            let v = text(name)?;
            v.parse()
                .map_err(|_| format!("{name} = `{v}` is not a number"))
        };
        let count = |name: &str| -> std::result::Result<u64, String> {
            let v = text(name)?;
            v.parse()
                .map_err(|_| format!("{name} = `{v}` is not a count"))
        };
        Ok(ProgressRow {
            iteration: count("Iteration")? as usize,
            average_return: float("AverageReturn")?,
            std_return: float("StdReturn")?,
            max_return: float("MaxReturn")?,
            min_return: float("MinReturn")?,
            num_trajs: count("NumTrajs")? as usize,
            mean_kl: float("MeanKL")?,
            entropy: float("Entropy")?,
            loss_before: float("LossBefore")?,
            loss_after: float("LossAfter")?,
            explained_variance: float("ExplainedVariance")?,
            success_rate: float("SuccessRate")?,
            env_steps: count("EnvSteps")?,
            time: float("Time")?,
            itr_time: float("ItrTime")?,
            samples_per_second: float("SamplesPerSecond")?,
        })
    }
}

/// A run's `progress.csv`.
#[derive(Clone, Debug)]
pub struct ProgressFile {
    path: PathBuf,
}

impl ProgressFile {
    pub fn in_dir(dir: &Path) -> ProgressFile {
        ProgressFile {
            path: dir.join("progress.csv"),
        }
    }

    /// Starts the file afresh: the header only.
    pub fn create(&self) -> Result<()> {
        write_atomically(&self.path, (ProgressRow::header() + "\n").as_bytes())?;
        Ok(())
    }

    /// Every row, read by column name.
    pub fn read(&self) -> Result<Vec<ProgressRow>> {
        let text = read_bounded_text(&self.path, "progress")?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        lines
            .enumerate()
            .map(|(i, line)| {
                ProgressRow::from_line(&header, line).map_err(|why| Error::File {
                    path: self.path.clone(),
                    message: format!("line {}: {why}", i + 2),
                })
            })
            .collect()
    }

    /// The rows up to the first that does not parse (a torn last row after a crash
    /// is past any checkpoint, and is cut by `truncate`).
    pub fn read_leading(&self) -> Result<Vec<ProgressRow>> {
        let text = read_bounded_text(&self.path, "progress")?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        Ok(lines
            .map_while(|line| ProgressRow::from_line(&header, line).ok())
            .collect())
    }

    /// Keeps the header and the first `iterations` rows (a resumed run redoes the
    /// iterations after its checkpoint).
    pub fn truncate(&self, iterations: usize) -> Result<()> {
        let text = read_bounded_text(&self.path, "--resume: progress")?;
        let kept: Vec<&str> = text.lines().take(iterations + 1).collect();
        write_atomically(&self.path, (kept.join("\n") + "\n").as_bytes())?;
        Ok(())
    }

    /// FNV-1a of the header and the first `rows` rows, as written (what a checkpoint
    /// after `rows` iterations records).
    pub fn prefix_hash(&self, rows: usize) -> Result<u64> {
        let text = read_bounded_text(&self.path, "progress")?;
        Ok(text.lines().take(rows + 1).fold(FNV_START, line_hash))
    }

    /// Opens the file for appending rows; the appender's hash starts from what the
    /// file holds, and the TensorBoard event file beside it is made anew from its rows.
    pub fn appender(&self) -> Result<ProgressAppender> {
        let hash = self.prefix_hash(usize::MAX - 1)?;
        let dir = self.path.parent().unwrap_or(Path::new("."));
        let events = EventFile::rewrite(dir, &self.read()?)?;
        let file = metapolicy_common::files::open_to_append(&self.path)
            .map_err(|e| Error::io(format!("opening {}", self.path.display()), e))?;
        Ok(ProgressAppender {
            path: self.path.clone(),
            out: std::io::BufWriter::new(file),
            hash,
            events,
        })
    }
}

/// Appends rows; [`ProgressAppender::flush`] before a checkpoint names them done.
pub struct ProgressAppender {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    /// FNV-1a of every line in the file so far.
    hash: u64,
    /// The same rows for TensorBoard.
    events: EventFile,
}

/// The running hash after one more line.
fn line_hash(hash: u64, line: &str) -> u64 {
    fnv1a_continue(fnv1a_continue(hash, line.as_bytes()), b"\n")
}

impl ProgressAppender {
    pub fn append(&mut self, row: &ProgressRow) -> Result<()> {
        let line = row.to_line();
        self.hash = line_hash(self.hash, &line);
        writeln!(self.out, "{line}")
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))?;
        // TensorBoard sees each iteration as it ends (one write per iteration).
        self.events.append(row)?;
        self.events.flush()
    }

    /// The hash of every line written so far (header included).
    pub fn hash(&self) -> u64 {
        self.hash
    }

    pub fn flush(&mut self) -> Result<()> {
        self.out
            .flush()
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))?;
        self.events.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(i: usize) -> ProgressRow {
        ProgressRow {
            iteration: i,
            average_return: -0.1 + i as f64 / 3.0,
            std_return: 1e-300,
            max_return: f64::INFINITY,
            min_return: f64::NEG_INFINITY,
            num_trajs: 7,
            mean_kl: 0.000_999_999_9,
            entropy: 2.0,
            loss_before: -0.0,
            loss_after: 1.5e17,
            explained_variance: 0.25,
            success_rate: 0.5,
            env_steps: u64::MAX,
            time: 1.25,
            itr_time: 0.125,
            samples_per_second: 8000.0,
        }
    }

    #[test]
    fn rows_read_back_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let file = ProgressFile::in_dir(dir.path());
        file.create().unwrap();
        let mut out = file.appender().unwrap();
        for i in 0..3 {
            out.append(&row(i)).unwrap();
        }
        out.flush().unwrap();
        let back = file.read().unwrap();
        assert_eq!(back, vec![row(0), row(1), row(2)]);
        assert!(back[0].loss_before.is_sign_negative());
        file.truncate(1).unwrap();
        assert_eq!(file.read().unwrap(), vec![row(0)]);
    }

    #[test]
    fn columns_are_found_by_name_in_any_order() {
        let dir = tempfile::tempdir().unwrap();
        let mut header: Vec<&str> = COLUMNS.to_vec();
        header.swap(0, 15);
        let mut values: Vec<String> = row(4).to_line().split(',').map(String::from).collect();
        values.swap(0, 15);
        std::fs::write(
            dir.path().join("progress.csv"),
            format!("{}\n{}\n", header.join(","), values.join(",")),
        )
        .unwrap();
        assert_eq!(
            ProgressFile::in_dir(dir.path()).read().unwrap(),
            vec![row(4)]
        );
    }

    #[test]
    fn a_bad_value_names_its_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let line = row(0).to_line().replacen("0.5", "half", 1);
        std::fs::write(
            dir.path().join("progress.csv"),
            format!("{}\n{line}\n", ProgressRow::header()),
        )
        .unwrap();
        let e = ProgressFile::in_dir(dir.path()).read().unwrap_err();
        assert!(
            e.to_string().contains("line 2: SuccessRate = `half`"),
            "{e}"
        );
    }
}
