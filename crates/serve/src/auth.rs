//! Optional API keys: from `ARANET_API_KEYS` (comma-separated) and a key file (one per line,
//! `#` comments). When any key is configured, API calls must present one as
//! `authorization: Bearer KEY` (an HTTP header or gRPC metadata).

use std::path::Path;

/// Environment variable listing API keys.
pub const KEYS_ENV: &str = "ARANET_API_KEYS";

/// The configured keys.
#[derive(Clone, Default)]
pub struct ApiKeys {
    keys: Vec<String>,
}

impl std::fmt::Debug for ApiKeys {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ApiKeys({} configured)", self.keys.len())
    }
}

impl ApiKeys {
    /// Keys from the `env` value of [`KEYS_ENV`] and from `file`.
    pub fn load(env: Option<&str>, file: Option<&Path>) -> std::io::Result<Self> {
        let mut keys: Vec<String> = env
            .unwrap_or("")
            .split(',')
            .map(str::trim)
            .filter(|k| !k.is_empty())
            .map(str::to_string)
            .collect();
        if let Some(path) = file {
            let text = std::fs::read_to_string(path)?;
            keys.extend(
                text.lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty() && !l.starts_with('#'))
                    .map(str::to_string),
            );
        }
        Ok(Self { keys })
    }

    /// Number of configured keys.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// True when no key is configured (every caller is admitted).
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Whether an `authorization` value admits the caller.
    pub fn admits(&self, authorization: Option<&str>) -> bool {
        if self.keys.is_empty() {
            return true;
        }
        let Some(token) = authorization.and_then(|a| a.strip_prefix("Bearer ")) else {
            return false;
        };
        self.keys.iter().fold(false, |ok, k| {
            ok | same(k.as_bytes(), token.trim().as_bytes())
        })
    }
}

/// Equality that takes the same time wherever the first difference is.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_from_env_and_file_admit_only_bearers_of_one() {
        let file = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(file.path(), "# ops\nfile-key\n\n").unwrap();
        let keys = ApiKeys::load(Some("a, b"), Some(file.path())).unwrap();
        assert_eq!(keys.len(), 3);
        assert!(keys.admits(Some("Bearer b")));
        assert!(keys.admits(Some("Bearer file-key")));
        assert!(!keys.admits(Some("Bearer c")));
        assert!(!keys.admits(Some("b")));
        assert!(!keys.admits(None));
        assert!(ApiKeys::default().admits(None));
    }
}
