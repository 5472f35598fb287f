//! asn's own iceoryx2 domain, per user: a root folder of mode 0700 for iceoryx2's files (node and
//! service folders, event sockets) and a random file prefix for its shared memory in /dev/shm, kept
//! in that folder. Another local user can neither guess the prefix before a run nor write to what a
//! run leaves (iceoryx2 makes its global management segment world-writable; asn takes that back), and
//! a file under our prefix that is not ours makes the launcher pick a new prefix instead of using it.
//!
//! The root is `$ASN_IPC_DIR` when set (an emulated host gives each of its process trees its own),
//! else `$XDG_RUNTIME_DIR/asn`, else `~/.cache/asn/ipc`: places other users cannot create first.

use std::io::{Read, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Environment variables a launcher sets for its children, so that every process of a run opens the
/// same domain whatever happens to the prefix file meanwhile.
pub const ENV_DIR: &str = "ASN_IPC_DIR";
/// Set with `ENV_DIR`: the domain's shared-memory file prefix (`asn_`, 16 hex digits, `_`).
pub const ENV_PREFIX: &str = "ASN_IPC_PREFIX";

const PREFIX_FILE: &str = "prefix";
const SHM_DIR: &str = "/dev/shm";

/// The domain's folder or prefix cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DomainError {
    /// `$ASN_IPC_DIR` is unset, and neither `$XDG_RUNTIME_DIR` nor `$HOME` gives an absolute folder
    /// of this user's.
    #[error("no folder for asn's shared-memory files: set {ENV_DIR} (or HOME or XDG_RUNTIME_DIR) to an absolute path")]
    NoRoot,
    /// A path asn will not use: not absolute, not a private folder or file of this user's, or
    /// refused by iceoryx2.
    #[error("{path}: {problem}")]
    Unsafe {
        /// The folder or file at fault.
        path: PathBuf,
        /// What is wrong with it, and what to do.
        problem: String,
    },
    /// A file operation in the domain failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder it was on.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// `$ASN_IPC_PREFIX` is not of the form asn makes; holds the value found.
    #[error("{ENV_PREFIX} `{0}` is not a prefix asn makes (asn_ then 16 hex digits then _)")]
    BadPrefix(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DomainError + '_ {
    move |source| DomainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn euid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// Where and under which prefix this user's asn processes keep their iceoryx2 files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain {
    root: PathBuf,
    prefix: String,
}

/// What `Domain::secure` found and did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct SecureReport {
    /// Files of ours that others could write, made private.
    pub made_private: usize,
    /// Set when a file under the old prefix belonged to someone else: the prefix it replaced.
    pub replaced_prefix: Option<String>,
}

impl Domain {
    /// The domain of this process: the one its launcher gave it, else this user's own.
    pub fn current() -> Result<Self, DomainError> {
        let root = match std::env::var_os(ENV_DIR) {
            Some(d) => PathBuf::from(d),
            None => {
                // The default root's parents are the user's own (home or runtime folder).
                let root = default_root()?;
                if let Some(parent) = root.parent() {
                    std::fs::create_dir_all(parent).map_err(io(parent))?;
                }
                root
            }
        };
        match std::env::var(ENV_PREFIX) {
            Ok(prefix) => {
                if !valid_prefix(&prefix) {
                    return Err(DomainError::BadPrefix(prefix));
                }
                check_root(&root, false)?;
                Ok(Self { root, prefix })
            }
            Err(_) => Self::at(&root),
        }
    }

    /// The domain kept in `root` (created, mode 0700, when missing; its parent must exist), with its
    /// prefix. An existing folder that others may enter is refused, never changed: it may be a folder
    /// of other uses (`/tmp`, `/dev/shm`).
    pub fn at(root: &Path) -> Result<Self, DomainError> {
        if !root.is_absolute() {
            return Err(DomainError::Unsafe {
                path: root.to_path_buf(),
                problem: "the folder for asn's shared-memory files must be an absolute path".into(),
            });
        }
        check_root(root, true)?;
        let prefix = read_or_make_prefix(root)?;
        Ok(Self {
            root: root.to_path_buf(),
            prefix,
        })
    }

    /// The folder of iceoryx2's node and service files and of the prefix file.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The name prefix of this domain's files in /dev/shm (`asn_<16 hex digits>_`).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The environment a child process needs to open this domain.
    pub fn env(&self) -> [(&'static str, String); 2] {
        [
            (ENV_DIR, self.root.display().to_string()),
            (ENV_PREFIX, self.prefix.clone()),
        ]
    }

    /// Files of this domain in /dev/shm.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
            return Vec::new();
        };
        dir.flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&self.prefix))
            .map(|e| e.path())
            .collect()
    }

    /// Bytes of this domain's files in /dev/shm.
    pub fn shm_bytes(&self) -> u64 {
        self.shm_files()
            .iter()
            .filter_map(|p| std::fs::symlink_metadata(p).ok())
            .map(|m| m.len())
            .sum()
    }

    /// Checks every file under the prefix: one of another user's means the prefix is known to them,
    /// so a new one is made and kept, and our own files under the old one are removed (nothing of
    /// ours uses them any more); ours that others could write are made private. Call it with no
    /// run of this domain's processes under way that it could disturb (a launcher, before it starts
    /// its children); runs already going keep their prefix.
    pub fn secure(&mut self) -> Result<SecureReport, DomainError> {
        let mut report = SecureReport::default();
        let me = euid();
        let files = self.shm_files();
        if files
            .iter()
            .any(|p| std::fs::symlink_metadata(p).is_ok_and(|m| m.uid() != me || !m.file_type().is_file()))
        {
            let old = std::mem::replace(&mut self.prefix, new_prefix()?);
            write_prefix(&self.root, &self.prefix, true)?;
            for p in &files {
                if std::fs::symlink_metadata(p).is_ok_and(|m| m.uid() == me && m.file_type().is_file()) {
                    let _ = std::fs::remove_file(p);
                }
            }
            report.replaced_prefix = Some(old);
            return Ok(report);
        }
        for p in files {
            let Ok(m) = std::fs::symlink_metadata(&p) else { continue };
            if m.mode() & 0o077 != 0 {
                std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).map_err(io(&p))?;
                report.made_private += 1;
            }
        }
        Ok(report)
    }

    /// The iceoryx2 configuration of this domain, from `base` (iceoryx2's defaults, or a config
    /// with other settings changed).
    pub fn iceoryx2_config(&self, mut base: iceoryx2::config::Config) -> Result<iceoryx2::config::Config, DomainError> {
        use iceoryx2::prelude::{FileName, SemanticString};
        let root = iceoryx2_bb_path(&self.root)?;
        base.global.set_root_path(&root);
        base.global.prefix = FileName::new(self.prefix.as_bytes()).map_err(|e| DomainError::Unsafe {
            path: self.root.clone(),
            problem: format!("prefix `{}` refused by iceoryx2: {e:?}", self.prefix),
        })?;
        Ok(base)
    }
}

fn iceoryx2_bb_path(p: &Path) -> Result<iceoryx2::prelude::Path, DomainError> {
    use iceoryx2::prelude::SemanticString;
    iceoryx2::prelude::Path::new(p.as_os_str().as_encoded_bytes()).map_err(|e| DomainError::Unsafe {
        path: p.to_path_buf(),
        problem: format!("not a path iceoryx2 accepts: {e:?}"),
    })
}

fn default_root() -> Result<PathBuf, DomainError> {
    if let Some(run) = std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from)
        && run.is_absolute()
        && std::fs::symlink_metadata(&run).is_ok_and(|m| m.is_dir() && m.uid() == euid())
    {
        return Ok(run.join("asn"));
    }
    match std::env::var_os("HOME").map(PathBuf::from) {
        Some(home) if home.is_absolute() => Ok(home.join(".cache").join("asn").join("ipc")),
        _ => Err(DomainError::NoRoot),
    }
}

/// The root exists (made when `create`), is a folder and not a link, belongs to this user, and no one
/// else may enter it (a looser mode of ours is tightened).
fn check_root(root: &Path, create: bool) -> Result<(), DomainError> {
    if create && std::fs::symlink_metadata(root).is_err() {
        match std::fs::DirBuilder::new().mode(0o700).create(root) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(io(root)(e)),
        }
    }
    let m = std::fs::symlink_metadata(root).map_err(io(root))?;
    let unsafe_root = |problem: String| DomainError::Unsafe {
        path: root.to_path_buf(),
        problem,
    };
    if !m.is_dir() {
        return Err(unsafe_root(
            "must be a folder (not a link or a file) for asn's shared-memory files".into(),
        ));
    }
    if m.uid() != euid() {
        return Err(unsafe_root(format!(
            "belongs to uid {}, not to you (uid {}): asn will not share its files; set {ENV_DIR} to a folder of your own",
            m.uid(),
            euid()
        )));
    }
    if m.mode() & 0o077 != 0 {
        return Err(unsafe_root(format!(
            "others may use this folder (mode {:o}); asn keeps its shared-memory files only in a folder of mode 700: give {ENV_DIR} a new path, or `chmod 700` a folder that is asn's alone",
            m.mode() & 0o7777
        )));
    }
    Ok(())
}

fn valid_prefix(p: &str) -> bool {
    p.len() == 21
        && p.starts_with("asn_")
        && p.ends_with('_')
        && p[4..20]
            .bytes()
            .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
}

fn new_prefix() -> Result<String, DomainError> {
    let path = Path::new("/dev/urandom");
    let mut bytes = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(io(path))?;
    Ok(format!("asn_{:016x}_", u64::from_le_bytes(bytes)))
}

fn read_or_make_prefix(root: &Path) -> Result<String, DomainError> {
    let path = root.join(PREFIX_FILE);
    match std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(&path)
    {
        Ok(f) => {
            let m = f.metadata().map_err(io(&path))?;
            if m.uid() != euid() || !m.is_file() {
                return Err(DomainError::Unsafe {
                    path,
                    problem: "is not a file of yours; remove it".into(),
                });
            }
            let mut text = String::new();
            f.take(64).read_to_string(&mut text).map_err(io(&path))?;
            let text = text.trim().to_string();
            if valid_prefix(&text) {
                return Ok(text);
            }
            let fresh = new_prefix()?;
            write_prefix(root, &fresh, true)?;
            Ok(fresh)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let fresh = new_prefix()?;
            // Two first runs at once: the one whose link lands first wins, the other reads its prefix.
            match write_prefix(root, &fresh, false) {
                Ok(()) => Ok(fresh),
                Err(DomainError::Io { source, .. }) if source.kind() == std::io::ErrorKind::AlreadyExists => {
                    read_or_make_prefix(root)
                }
                Err(e) => Err(e),
            }
        }
        Err(e) => Err(io(&path)(e)),
    }
}

/// Writes the prefix file whole: a private temporary file, then a link (`replace` = false, fails if
/// one exists) or a rename over the old one.
fn write_prefix(root: &Path, prefix: &str, replace: bool) -> Result<(), DomainError> {
    let path = root.join(PREFIX_FILE);
    let tmp = root.join(format!(".{PREFIX_FILE}.{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(&tmp)
        .map_err(io(&tmp))?;
    f.write_all(format!("{prefix}\n").as_bytes()).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    let result = if replace {
        std::fs::rename(&tmp, &path)
    } else {
        std::fs::hard_link(&tmp, &path)
    };
    let _ = std::fs::remove_file(&tmp);
    result.map_err(io(&path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_root(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("asn-domain-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_new_root_is_private_and_keeps_its_prefix() {
        let root = temp_root("new");
        let a = Domain::at(&root).unwrap_or_else(|e| panic!("{e}"));
        let mode = std::fs::metadata(&root).map(|m| m.mode() & 0o777).unwrap_or(0);
        assert_eq!(mode, 0o700);
        assert!(valid_prefix(a.prefix()), "{}", a.prefix());
        let b = Domain::at(&root).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a, b, "the prefix is kept in the folder");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_shared_root_is_refused_untouched_and_a_garbled_prefix_replaced() {
        let root = temp_root("loose");
        let a = Domain::at(&root).unwrap_or_else(|e| panic!("{e}"));
        let _ = std::fs::write(root.join(PREFIX_FILE), "../../etc/passwd");
        let b = Domain::at(&root).unwrap_or_else(|e| panic!("{e}"));
        assert_ne!(a.prefix(), b.prefix());
        assert!(valid_prefix(b.prefix()));
        let _ = std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o1777));
        let err = Domain::at(&root)
            .map(|_| ())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("mode 1777"), "{err}");
        let mode = std::fs::metadata(&root).map(|m| m.mode() & 0o7777).unwrap_or(0);
        assert_eq!(mode, 0o1777, "a folder asn did not make private stays as it was");
        let missing = temp_root("no-parent").join("deep").join("ipc");
        assert!(Domain::at(&missing).is_err(), "only the last folder is made");
        assert!(!missing.parent().is_some_and(|p| p.exists()));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_root_that_is_a_link_is_refused() {
        let root = temp_root("link");
        let target = temp_root("link-target");
        let _ = std::fs::create_dir_all(&target);
        let _ = std::os::unix::fs::symlink(&target, &root);
        let err = Domain::at(&root)
            .map(|_| ())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("not a link"), "{err}");
        let _ = std::fs::remove_file(&root);
        let _ = std::fs::remove_dir_all(&target);
    }

    #[test]
    fn prefixes_are_checked_for_their_form() {
        assert!(valid_prefix("asn_0123456789abcdef_"));
        for bad in ["asn_0123456789abcdeg_", "iox2_", "asn_0123456789ABCDEF_", "asn_01234_"] {
            assert!(!valid_prefix(bad), "{bad}");
        }
    }
}
