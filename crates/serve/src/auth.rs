//! Optional API keys: inference keys from `ARANET_API_KEYS` (comma-separated) and
//! `api_keys_file` (one per line, `#` comments), admin keys for the model-control calls from
//! `ARANET_ADMIN_KEYS` and `admin_keys_file`. A key is presented as `authorization: Bearer KEY`
//! (an HTTP header or gRPC metadata); [`Access`] holds the rule.

use std::path::Path;

/// Environment variable listing inference API keys.
pub const KEYS_ENV: &str = "ARANET_API_KEYS";
/// Environment variable listing admin keys.
pub const ADMIN_KEYS_ENV: &str = "ARANET_ADMIN_KEYS";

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

    /// Whether an `authorization` value admits the caller: always when no key is configured.
    pub fn admits(&self, authorization: Option<&str>) -> bool {
        self.keys.is_empty() || self.matches(authorization)
    }

    /// Whether an `authorization` value carries one of the keys (never when none is configured).
    pub fn matches(&self, authorization: Option<&str>) -> bool {
        let Some(token) = authorization.and_then(|a| a.strip_prefix("Bearer ")) else {
            return false;
        };
        self.keys.iter().fold(false, |ok, k| {
            ok | same(k.as_bytes(), token.trim().as_bytes())
        })
    }
}

/// The values of [`KEYS_ENV`] and [`ADMIN_KEYS_ENV`], read by the binary.
#[derive(Debug, Clone, Default)]
pub struct KeysFromEnv {
    /// `ARANET_API_KEYS`.
    pub inference: Option<String>,
    /// `ARANET_ADMIN_KEYS`.
    pub admin: Option<String>,
}

/// Who may call what: inference calls need an inference or an admin key when any inference key
/// is configured; model-control calls need an admin key when any key at all is configured (so
/// an inference key never controls models).
#[derive(Debug, Clone, Default)]
pub struct Access {
    /// Keys for completions, model listings and OIP inference.
    pub inference: ApiKeys,
    /// Keys for the repository calls (load, unload, index); they admit inference calls too.
    pub admin: ApiKeys,
}

impl Access {
    /// The keys of `env` and of the two key files.
    pub fn load(
        env: &KeysFromEnv,
        inference_file: Option<&Path>,
        admin_file: Option<&Path>,
    ) -> std::io::Result<Self> {
        Ok(Self {
            inference: ApiKeys::load(env.inference.as_deref(), inference_file)?,
            admin: ApiKeys::load(env.admin.as_deref(), admin_file)?,
        })
    }

    /// Whether an `authorization` value admits an inference call.
    pub fn admits_inference(&self, authorization: Option<&str>) -> bool {
        self.inference.admits(authorization) || self.admin.matches(authorization)
    }

    /// Whether an `authorization` value admits a model-control call.
    pub fn admits_control(&self, authorization: Option<&str>) -> bool {
        if self.admin.is_empty() {
            self.inference.is_empty()
        } else {
            self.admin.matches(authorization)
        }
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
        assert!(!ApiKeys::default().matches(Some("Bearer ")));
    }

    #[test]
    fn control_calls_need_an_admin_key_once_any_key_is_configured() {
        let keys = |list: &str| ApiKeys::load(Some(list), None).unwrap();
        let open = Access::default();
        assert!(open.admits_inference(None) && open.admits_control(None));

        let inference_only = Access {
            inference: keys("user"),
            admin: ApiKeys::default(),
        };
        assert!(inference_only.admits_inference(Some("Bearer user")));
        assert!(!inference_only.admits_control(Some("Bearer user")));
        assert!(!inference_only.admits_control(None));

        let both = Access {
            inference: keys("user"),
            admin: keys("root"),
        };
        assert!(both.admits_inference(Some("Bearer root")));
        assert!(both.admits_control(Some("Bearer root")));
        assert!(!both.admits_control(Some("Bearer user")));
        assert!(!both.admits_inference(None));

        let admin_only = Access {
            inference: ApiKeys::default(),
            admin: keys("root"),
        };
        assert!(admin_only.admits_inference(None), "inference stays open");
        assert!(!admin_only.admits_control(None));
        assert!(admin_only.admits_control(Some("Bearer root")));
    }
}
