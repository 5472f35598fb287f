//! Input files read whole, with a bound: a scenario, a map or a picture that is not a regular file
//! (a device such as /dev/zero, a pipe) or is larger than any real one is refused before it is read.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Scenario files: ten thousand robots take about 1 MB.
pub const MAX_SCENARIO_BYTES: u64 = 16 << 20;
/// Map YAML files.
pub const MAX_YAML_BYTES: u64 = 1 << 20;
/// Map and prior images (compressed or not).
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;

/// The bytes of `path`, if it is a regular file of at most `max` bytes.
pub fn read_bounded(path: &Path, max: u64) -> std::io::Result<Vec<u8>> {
    use std::os::unix::fs::OpenOptionsExt;
    // Without O_NONBLOCK, opening a FIFO waits for a writer: the run would hang before the check.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NONBLOCK)
        .open(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(std::io::Error::other("not a regular file"));
    }
    if meta.len() > max {
        return Err(std::io::Error::other(format!(
            "{} bytes, more than the {max} a file of this kind may have",
            meta.len()
        )));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(max + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(std::io::Error::other("it grew while it was read"));
    }
    Ok(bytes)
}

/// Bytes read from a file as UTF-8 text of at most `max` bytes (what `read_text` checks).
pub fn as_text(bytes: &[u8], max: u64) -> std::io::Result<&str> {
    if bytes.len() as u64 > max {
        return Err(std::io::Error::other(format!(
            "{} bytes, more than the {max} a file of this kind may have",
            bytes.len()
        )));
    }
    std::str::from_utf8(bytes).map_err(|_| std::io::Error::other("not UTF-8 text"))
}

/// `read_bounded` as UTF-8 text.
pub fn read_text(path: &Path, max: u64) -> std::io::Result<String> {
    let bytes = read_bounded(path, max)?;
    as_text(&bytes, max).map(str::to_string)
}

/// A config path with a leading `~/` put under `$HOME`, as Nav2 does for a map's YAML path; any other
/// path (`~user/`, a `~` inside), or no HOME, leaves it as written.
pub fn expand_home(path: &Path) -> PathBuf {
    let home = std::env::var_os("HOME").map(PathBuf::from);
    expand_home_with(path, home.as_deref())
}

/// `expand_home` with the home folder given.
pub fn expand_home_with(path: &Path, home: Option<&Path>) -> PathBuf {
    match (path.strip_prefix("~"), home) {
        (Ok(rest), Some(home)) if !rest.as_os_str().is_empty() && !home.as_os_str().is_empty() => home.join(rest),
        _ => path.to_path_buf(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_leading_tilde_slash_is_expanded() {
        let home = Some(Path::new("/home/u"));
        let expand = |p: &str| expand_home_with(Path::new(p), home);
        assert_eq!(expand("~/maps/a.yaml"), Path::new("/home/u/maps/a.yaml"));
        for same in ["~", "~user/a.yaml", "maps/~/a.yaml", "/abs/a.yaml", "a.yaml", ""] {
            assert_eq!(expand(same), Path::new(same), "{same}");
        }
        assert_eq!(expand_home_with(Path::new("~/a"), None), Path::new("~/a"));
        assert_eq!(
            expand_home_with(Path::new("~/a"), Some(Path::new(""))),
            Path::new("~/a")
        );
    }
}
