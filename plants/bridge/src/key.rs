//! The pre-shared key of a rig (PROTOCOL.md §2a): read from a file that only its owner may read.
//!
//! The file holds the 16 bytes of a SipHash-2-4 key as 32 hexadecimal digits (surrounding
//! whitespace ignored), e.g. made with `head -c16 /dev/urandom | xxd -p > rig.key; chmod 600
//! rig.key`. A file that its group or others may read or write is refused, with its mode: a key
//! others can read authenticates nobody.

use std::path::{Path, PathBuf};

use crate::siphash::Key;

/// Why a key file was refused.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("cannot read the key file '{}'", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "the key file '{}' has mode '{mode:04o}': it must be readable by its owner only (chmod 600)",
        path.display()
    )]
    Permissions { path: PathBuf, mode: u32 },
    #[error("the key file '{}' does not hold 32 hexadecimal digits: {reason}", path.display())]
    Format { path: PathBuf, reason: String },
}

/// Reads the key in `path`, refusing a file that anyone but its owner may read or write.
pub fn load_key(path: &Path) -> Result<Key, KeyError> {
    let io = |source| KeyError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    check_mode(path, &meta)?;
    let text = std::fs::read_to_string(path).map_err(io)?;
    parse_key(text.trim()).map_err(|reason| KeyError::Format {
        path: path.to_path_buf(),
        reason,
    })
}

#[cfg(unix)]
fn check_mode(path: &Path, meta: &std::fs::Metadata) -> Result<(), KeyError> {
    use std::os::unix::fs::PermissionsExt;
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(KeyError::Permissions {
            path: path.to_path_buf(),
            mode,
        });
    }
    Ok(())
}

#[cfg(not(unix))]
fn check_mode(_path: &Path, _meta: &std::fs::Metadata) -> Result<(), KeyError> {
    Ok(())
}

/// The key of 32 hexadecimal digits.
fn parse_key(hex: &str) -> Result<Key, String> {
    if hex.len() != 32 {
        return Err(format!("'{}' characters", hex.chars().count()));
    }
    let mut key = [0u8; 16];
    for (i, b) in key.iter_mut().enumerate() {
        let pair = hex.get(2 * i..2 * i + 2).ok_or("not ASCII")?;
        *b = u8::from_str_radix(pair, 16).map_err(|_| format!("'{pair}' is not hexadecimal"))?;
    }
    Ok(Key(key))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str, mode: u32) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let path = std::env::temp_dir().join(format!("alc-key-{}-{name}", std::process::id()));
        std::fs::write(&path, text).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
        path
    }

    #[test]
    fn an_owner_only_key_file_is_read() {
        let path = write("good", "000102030405060708090a0b0c0d0e0f\n", 0o600);
        let key = load_key(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let want: Vec<u8> = (0..16).collect();
        assert_eq!(key.0.to_vec(), want);
    }

    #[test]
    fn a_key_file_others_may_read_is_refused_naming_file_and_mode() {
        let path = write("open", "000102030405060708090a0b0c0d0e0f", 0o644);
        let err = load_key(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(err.contains(&path.display().to_string()), "{err}");
        assert!(
            err.contains("'0644'") && err.contains("owner only"),
            "{err}"
        );
    }

    #[test]
    fn a_key_that_is_not_32_hex_digits_is_refused() {
        let path = write("short", "00ff", 0o600);
        let err = load_key(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(err.contains("32 hexadecimal digits"), "{err}");
        assert!(parse_key("zz0102030405060708090a0b0c0d0e0f").is_err());
    }
}
