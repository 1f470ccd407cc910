//! Where the services keep their state by default, so that the pose service and
//! the training service find the same registry and artifacts without flags.

use std::path::{Path, PathBuf};

/// The folder the database and artifacts default to, from the environment given
/// (binaries pass their own; libraries read none): `$PR3_STATE_DIR`, else
/// `$XDG_STATE_HOME/pr3`, else `~/.local/state/pr3`.
pub fn default_state_dir(env: impl Fn(&str) -> Option<String>) -> PathBuf {
    let set = |key: &str| env(key).filter(|v| !v.is_empty());
    if let Some(dir) = set("PR3_STATE_DIR") {
        return dir.into();
    }
    if let Some(dir) = set("XDG_STATE_HOME") {
        return PathBuf::from(dir).join("pr3");
    }
    PathBuf::from(set("HOME").unwrap_or_else(|| ".".into())).join(".local/state/pr3")
}

/// The database a state folder holds: SQLite, `STATE/registry.db`.
pub fn default_database(state_dir: &Path) -> String {
    format!("sqlite:{}", state_dir.join("registry.db").display())
}

/// The artifact folder a state folder holds: `STATE/artifacts`.
pub fn default_artifacts(state_dir: &Path) -> PathBuf {
    state_dir.join("artifacts")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_state_folder_follows_the_environment() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |key: &str| pairs.iter().find(|(k, _)| *k == key).map(|(_, v)| v.to_string())
        };
        assert_eq!(
            default_state_dir(env(&[("PR3_STATE_DIR", "/srv/pr3"), ("HOME", "/root")])),
            PathBuf::from("/srv/pr3")
        );
        assert_eq!(default_state_dir(env(&[("XDG_STATE_HOME", "/x"), ("HOME", "/root")])), PathBuf::from("/x/pr3"));
        assert_eq!(default_state_dir(env(&[("HOME", "/home/op")])), PathBuf::from("/home/op/.local/state/pr3"));
        assert_eq!(default_database(Path::new("/srv/pr3")), "sqlite:/srv/pr3/registry.db");
    }
}
