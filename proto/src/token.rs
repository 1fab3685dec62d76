//! The shared token learner and workers present, as the environment gives it:
//! `METAPOLICY_TOKEN`, or the file `METAPOLICY_TOKEN_FILE` names (a Docker Swarm or
//! Kubernetes secret mounted as a file, so the token is in no environment listing).

/// The token itself.
pub const TOKEN_ENV: &str = "METAPOLICY_TOKEN";
/// A file holding the token.
pub const TOKEN_FILE_ENV: &str = "METAPOLICY_TOKEN_FILE";
/// Most bytes a token file may have.
const MAX_TOKEN_BYTES: u64 = 4096;

/// The token from the environment, less surrounding whitespace (a file's trailing
/// newline); blank is none. Both variables set, or a file that cannot be read, is
/// too large or is not text, is an error naming it: never "no token", which would
/// serve or connect without one.
pub fn token_from_env() -> Result<Option<String>, String> {
    let direct = match std::env::var(TOKEN_ENV) {
        Ok(t) => Some(t),
        Err(std::env::VarError::NotPresent) => None,
        Err(std::env::VarError::NotUnicode(_)) => {
            return Err(format!("{TOKEN_ENV} is not UTF-8 text"));
        }
    };
    let file = std::env::var_os(TOKEN_FILE_ENV).filter(|f| !f.is_empty());
    let token = match (direct, file) {
        (Some(_), Some(_)) => {
            return Err(format!(
                "{TOKEN_ENV} and {TOKEN_FILE_ENV} are both set: set one"
            ));
        }
        (Some(t), None) => t,
        (None, Some(path)) => read_token_file(std::path::Path::new(&path))?,
        (None, None) => return Ok(None),
    };
    let token = token.trim();
    Ok((!token.is_empty()).then(|| token.to_string()))
}

/// The token file's text, read as every untrusted file is (a regular file, bounded,
/// UTF-8: a FIFO or a device is refused at once), then held to a token's size.
fn read_token_file(path: &std::path::Path) -> Result<String, String> {
    let named = |why: String| format!("{TOKEN_FILE_ENV}={}: {why}", path.display());
    let text = metapolicy_common::files::read_bounded_text(path, "the token file")
        .map_err(|e| named(crate::error_chain(&e)))?;
    if text.len() as u64 > MAX_TOKEN_BYTES {
        return Err(named(format!("longer than {MAX_TOKEN_BYTES} bytes")));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::read_token_file;

    #[test]
    fn a_token_file_is_read_bounded_and_as_text() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("token");
        std::fs::write(&path, "s3cret\n").unwrap();
        assert_eq!(read_token_file(&path).unwrap(), "s3cret\n");
        std::fs::write(&path, vec![b'x'; 5000]).unwrap();
        assert!(
            read_token_file(&path)
                .unwrap_err()
                .contains("longer than 4096")
        );
        std::fs::write(&path, [0xff, 0xfe]).unwrap();
        assert!(read_token_file(&path).unwrap_err().contains("UTF-8"));
        let err = read_token_file(&dir.path().join("absent")).unwrap_err();
        assert!(
            err.contains("METAPOLICY_TOKEN_FILE=") && err.contains("absent"),
            "{err}"
        );
    }
}
