//! The iceoryx2 domain every tdcim process joins: one configuration file (root path and prefix)
//! loaded before any other iceoryx2 call, so the daemon, the plant simulator and the client see
//! each other wherever they are started. Start-up code only (behind the `std` feature).

use std::path::{Path, PathBuf};
use std::string::{String, ToString};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Environment variable naming the configuration file; overrides [`DEFAULT_DOMAIN_CONFIG`].
pub const DOMAIN_CONFIG_ENV: &str = "TDCIM_ICEORYX2_CONFIG";

/// The installed configuration (`systemd/iceoryx2.toml`): root path `/run/tdcim/`, prefix
/// `tdcim_`. Used when it exists and the environment names no other file.
pub const DEFAULT_DOMAIN_CONFIG: &str = "/etc/tdcim/iceoryx2.toml";

/// Loads the domain configuration as iceoryx2's global one. Returns the file used, or `None`
/// when neither the environment nor [`DEFAULT_DOMAIN_CONFIG`] names one (iceoryx2's own
/// defaults then apply). Must run before the process creates any node.
pub fn setup_domain() -> Result<Option<PathBuf>, String> {
    let (path, required) = match std::env::var_os(DOMAIN_CONFIG_ENV) {
        Some(value) if !value.is_empty() => (PathBuf::from(value), true),
        _ => (PathBuf::from(DEFAULT_DOMAIN_CONFIG), false),
    };
    // Not `path.exists()`: it is false for a file this user may not reach, and a user outside
    // group tdcim (`/etc/tdcim` is root:tdcim 0750) then fell back to iceoryx2's defaults and was
    // told that no tdcimd serves while one did.
    match std::fs::metadata(&path) {
        Err(error) if error.kind() == std::io::ErrorKind::PermissionDenied => {
            return Err(std::format!(
                "{}: permission denied: join group tdcim (sudo usermod -aG tdcim $USER, then \
                 log in again)",
                path.display()
            ));
        }
        _ => {}
    }
    if !path.exists() {
        return if required {
            Err(std::format!(
                "{DOMAIN_CONFIG_ENV}={}: no such file",
                path.display()
            ))
        } else {
            Ok(None)
        };
    }
    load(&path).map(|()| Some(path))
}

fn load(path: &Path) -> Result<(), String> {
    let text = path
        .to_str()
        .ok_or_else(|| "configuration path is not UTF-8".to_string())?;
    let file_path = FilePath::new(text.as_bytes())
        .map_err(|error| std::format!("{}: invalid path: {error:?}", path.display()))?;
    Config::setup_global_config_from_file(&file_path)
        .map(|_| ())
        .map_err(|error| {
            std::format!(
                "{}: cannot load the iceoryx2 configuration: {error:?}",
                path.display()
            )
        })
}
