//! TensorBoard's view of `progress.csv`: an event file (`events.out.tfevents.
//! metapolicy`) in the run directory with every column as a scalar per iteration, so
//! `tensorboard --logdir runs/` follows a run live. This file owns the format.
//!
//! The CSV is the record; the event file is made from it: rewritten from the CSV's
//! rows whenever a run (re)starts appending, so a resumed run's events end where its
//! checkpoint does, then extended row by row. The format is TensorFlow's TFRecord of
//! `Event` protos (length, masked CRC-32C of the length, the proto, masked CRC-32C
//! of the proto), written by hand: three small messages do not warrant generated code.
//! `wall_time` is the row's `Time` (seconds since the run began), so the file is the
//! same whichever process writes it.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::progress::{COLUMNS, ProgressRow};
use crate::error::{Error, Result};

/// The event file's name: TensorBoard reads files whose name holds "tfevents".
pub const EVENT_FILE: &str = "events.out.tfevents.metapolicy";

/// Appends one event per progress row.
pub struct EventFile {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl EventFile {
    /// Writes the file afresh from `rows` (the CSV so far) and opens it for more.
    pub fn rewrite(dir: &Path, rows: &[ProgressRow]) -> Result<EventFile> {
        let path = dir.join(EVENT_FILE);
        let fail = |e| Error::io(format!("writing {}", path.display()), e);
        let file = metapolicy_common::files::create_fresh(&path).map_err(fail)?;
        let mut events = EventFile {
            out: std::io::BufWriter::new(file),
            path: path.clone(),
        };
        events.record(&version_event())?;
        for row in rows {
            events.append(row)?;
        }
        events.flush()?;
        Ok(events)
    }

    pub fn append(&mut self, row: &ProgressRow) -> Result<()> {
        self.record(&row_event(row))
    }

    pub fn flush(&mut self) -> Result<()> {
        self.out
            .flush()
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))
    }

    /// One TFRecord.
    fn record(&mut self, data: &[u8]) -> Result<()> {
        let length = (data.len() as u64).to_le_bytes();
        let mut framed = Vec::with_capacity(data.len() + 16);
        framed.extend_from_slice(&length);
        framed.extend_from_slice(&masked_crc32c(&length).to_le_bytes());
        framed.extend_from_slice(data);
        framed.extend_from_slice(&masked_crc32c(data).to_le_bytes());
        self.out
            .write_all(&framed)
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))
    }
}

/// `Event { wall_time: 0, file_version: "brain.Event:2" }`: the first record.
fn version_event() -> Vec<u8> {
    let mut e = Vec::new();
    double_field(&mut e, 1, 0.0);
    bytes_field(&mut e, 3, b"brain.Event:2");
    e
}

/// `Event { wall_time, step, summary { value { tag, simple_value }... } }`: every
/// column but the iteration (the step).
fn row_event(row: &ProgressRow) -> Vec<u8> {
    let mut summary = Vec::new();
    for (tag, value) in COLUMNS.iter().zip(row.values()).skip(1) {
        let mut v = Vec::new();
        bytes_field(&mut v, 1, tag.as_bytes());
        // simple_value: float, field 2, fixed 32-bit.
        varint(&mut v, (2 << 3) | 5);
        v.extend_from_slice(&(value as f32).to_le_bytes());
        bytes_field(&mut summary, 1, &v);
    }
    let mut e = Vec::new();
    double_field(&mut e, 1, row.time);
    varint(&mut e, 2 << 3);
    varint(&mut e, row.iteration as u64);
    bytes_field(&mut e, 5, &summary);
    e
}

fn varint(out: &mut Vec<u8>, mut x: u64) {
    while x >= 0x80 {
        out.push((x as u8) | 0x80);
        x >>= 7;
    }
    out.push(x as u8);
}

fn double_field(out: &mut Vec<u8>, field: u64, x: f64) {
    varint(out, (field << 3) | 1);
    out.extend_from_slice(&x.to_le_bytes());
}

fn bytes_field(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    varint(out, (field << 3) | 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// CRC-32C (Castagnoli), bit by bit: a row's event is ~600 bytes.
fn crc32c(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0x82f6_3b78
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// TFRecord's masking of a CRC (so a CRC of data holding CRCs stays strong).
fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_its_check_value_and_records_are_framed() {
        // The standard check value of CRC-32C.
        assert_eq!(crc32c(b"123456789"), 0xe306_9283);
        let dir = tempfile::tempdir().unwrap();
        EventFile::rewrite(dir.path(), &[]).unwrap();
        let bytes = std::fs::read(dir.path().join(EVENT_FILE)).unwrap();
        let len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(bytes.len(), 8 + 4 + len + 4);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()),
            masked_crc32c(&bytes[..8])
        );
        assert!(bytes.windows(13).any(|w| w == b"brain.Event:2"));
    }
}
