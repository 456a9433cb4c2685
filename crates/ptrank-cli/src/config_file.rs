//! TOML configuration files given with `--config`.

use std::path::Path;

use anyhow::{Context, Result};

/// Reads a config file as text, naming the file in errors.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("{}: cannot read config", path.display()))
}

/// Reads any config from TOML, naming the file in errors.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    toml::from_str(&read_text(path)?).map_err(|e| {
        let msg = e.message().replace('\n', " ");
        anyhow::anyhow!("{}: invalid config: {msg}", path.display())
    })
}
