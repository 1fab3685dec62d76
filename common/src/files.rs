//! File helpers every command shares.

use std::io::Write;
use std::path::Path;

use crate::{Error, Result};

/// A new, empty regular file at `path` to write, never opened through a link:
/// whatever stands at `path` (an old file, a planted symbolic link) is removed
/// first, the link itself and not its target, and the file is created exclusively
/// with `O_NOFOLLOW`, so nothing can be slipped in between.
pub fn create_fresh(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    match std::fs::remove_file(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
}

/// An existing regular file at `path` opened to append to; a symbolic link there is
/// an error (ELOOP), never a way to write elsewhere.
pub fn open_to_append(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .append(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
}

/// Writes `bytes` to `path` so that a reader sees the old file or the new one, never a
/// torn one: write a temp file beside it (never through a link), fsync, rename (which
/// replaces a link at `path` rather than writing through it).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let io = |what: &str, e| Error::io(format!("{what} {}", path.display()), e);
    let mut file = create_fresh(&tmp).map_err(|e| io("creating a temp file for", e))?;
    file.write_all(bytes).map_err(|e| io("writing", e))?;
    file.sync_all().map_err(|e| io("syncing", e))?;
    drop(file);
    std::fs::rename(&tmp, path).map_err(|e| io("renaming into place", e))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// FNV-1a, 64 bits, continuing from `hash` (start from [`FNV_START`]): a stable,
/// streaming hash for cache keys and file checksums (std's hasher is not stable).
pub fn fnv1a_continue(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// FNV-1a's offset basis.
pub const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a, 64 bits, of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    fnv1a_continue(FNV_START, bytes)
}

/// The JSON of `value`, an object whose last field is `checksum: Option<u64>` left
/// `None` (and skipped when `None`), with that field set to the FNV-1a of the JSON
/// without it: the same bytes as encoding the signed value, at the cost of one
/// encoding (a large network's file takes seconds to encode).
pub fn signed_json<T: serde::Serialize>(value: &T) -> serde_json::Result<Vec<u8>> {
    let mut bytes = serde_json::to_vec(value)?;
    let sum = fnv1a(&bytes);
    if bytes.pop() != Some(b'}') {
        return Err(serde::ser::Error::custom("a signed file is a JSON object"));
    }
    if bytes != b"{" {
        bytes.push(b',');
    }
    bytes.extend_from_slice(format!("\"checksum\":{sum}}}").as_bytes());
    Ok(bytes)
}

/// Whether `bytes` are [`signed_json`]'s text of a value signed with `checksum`:
/// checked on the text alone, without encoding again. False for any other layout
/// (a file reformatted by hand), which its reader then checks on its content.
pub fn signed_json_matches(bytes: &[u8], checksum: u64) -> bool {
    let tail = format!(",\"checksum\":{checksum}}}");
    bytes
        .strip_suffix(tail.as_bytes())
        .is_some_and(|body| fnv1a_continue(fnv1a(body), b"}") == checksum)
}

/// Most bytes any file the system reads back may hold: configs, policy files,
/// checkpoints, progress and summaries are far smaller; a larger one is a mistake
/// (or `/dev/zero`), not something to read into memory.
pub const MAX_FILE_BYTES: u64 = 256 << 20;

/// Reads a regular file of at most `MAX_FILE_BYTES`: a FIFO, a device or a directory
/// is refused at once instead of blocking or growing without bound. Errors say
/// "reading `what` PATH".
pub fn read_bounded(path: &Path, what: &str) -> Result<Vec<u8>> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let fail = |e| Error::io(format!("reading {what} {}", path.display()), e);
    let refuse = |kind, message: String| fail(std::io::Error::new(kind, message));
    // Opened without blocking (a FIFO with no writer would block `open`), then the
    // type is checked on the open file itself, so nothing can be swapped in between.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(fail)?;
    if !file.metadata().map_err(fail)?.is_file() {
        return Err(refuse(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a FIFO, device or directory)".into(),
        ));
    }
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(fail)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(refuse(
            std::io::ErrorKind::FileTooLarge,
            format!("larger than {} MiB", MAX_FILE_BYTES >> 20),
        ));
    }
    Ok(bytes)
}

/// [`read_bounded`] as UTF-8 text.
pub fn read_bounded_text(path: &Path, what: &str) -> Result<String> {
    String::from_utf8(read_bounded(path, what)?).map_err(|_| {
        Error::io(
            format!("reading {what} {}", path.display()),
            std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"),
        )
    })
}

/// JSON has no NaN: serde_json writes a non-finite number as `null`; this reads it
/// back as NaN (`#[serde(deserialize_with = "nan_if_null")]`).
pub fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize)]
    struct Signed {
        weights: Vec<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        checksum: Option<u64>,
    }

    #[test]
    fn signed_json_is_the_signed_values_encoding_and_checks_on_its_text() {
        let mut value = Signed {
            weights: vec![0.5, -1.25e-7, 3.0],
            checksum: None,
        };
        let bytes = signed_json(&value).unwrap();
        let sum = fnv1a(&serde_json::to_vec(&value).unwrap());
        value.checksum = Some(sum);
        assert_eq!(bytes, serde_json::to_vec(&value).unwrap());
        assert!(signed_json_matches(&bytes, sum));
        assert!(!signed_json_matches(&bytes, sum ^ 1));
        let mut edited = bytes.clone();
        edited[12] = b'7';
        assert!(
            !signed_json_matches(&edited, sum),
            "{:?}",
            String::from_utf8_lossy(&edited)
        );
        let mut pretty = serde_json::to_vec_pretty(&value).unwrap();
        pretty.push(b'\n');
        assert!(!signed_json_matches(&pretty, sum));
        assert!(signed_json(&[1.0]).is_err());
    }

    #[test]
    fn devices_fifos_and_directories_are_refused_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("fifo");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        let mut refused = vec![
            Path::new("/dev/zero").to_path_buf(),
            dir.path().to_path_buf(),
        ];
        if made.is_ok_and(|s| s.success()) {
            refused.push(fifo);
        }
        for path in &refused {
            let e = read_bounded(path, "config").unwrap_err().to_string();
            assert!(
                e.contains(&format!("reading config {}", path.display())),
                "{e}"
            );
        }
        let file = dir.path().join("small.txt");
        std::fs::write(&file, "fine").unwrap();
        assert_eq!(read_bounded_text(&file, "config").unwrap(), "fine");
    }
}
