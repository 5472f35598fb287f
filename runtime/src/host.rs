//! Emulated hosts on one machine: a child started in one gets a private mount namespace with a fresh
//! tmpfs over each of the folders that hold its shared memory (/dev/shm, the iceoryx2 domain's
//! root). Nothing of iceoryx2 can then join it to a process of another host, so only a network
//! transport (Zenoh) carries anything between them, as between computers. The mounts vanish with
//! the namespace's last process: nothing is left to clean.

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;

/// Private folders of one emulated host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EmulatedHost {
    /// Shown in errors.
    pub name: String,
    /// Each gets a fresh tmpfs, owned by the child's user, mode 0700 (1777 for /dev/shm).
    pub private: Vec<PathBuf>,
    /// The network namespace it joins (a file under /run/netns, see `netns::Lan`); None: the
    /// launcher's network.
    pub network: Option<PathBuf>,
}

/// Why hosts cannot be emulated here.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// Mount namespaces need CAP_SYS_ADMIN.
    #[error(
        "emulated hosts need private mount namespaces, which take root or CAP_SYS_ADMIN: run as root (sudo), or leave the hosts single"
    )]
    NoPrivilege,
    /// A folder name cannot be passed to mount(2).
    #[error("`{0}` cannot be mounted over (it holds a NUL byte)")]
    Path(String),
    /// The host's network namespace cannot be opened.
    #[error("network namespace {0}: {1}")]
    Network(String, std::io::Error),
}

/// Whether this process may create mount namespaces (CAP_SYS_ADMIN in its effective set).
pub fn check_privilege() -> Result<(), HostError> {
    const CAP_SYS_ADMIN: u32 = 21;
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let eff = status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        .unwrap_or(0);
    if eff & (1 << CAP_SYS_ADMIN) == 0 {
        return Err(HostError::NoPrivilege);
    }
    Ok(())
}

/// What the child does between fork and exec, prepared before the fork (no allocation after it).
pub(crate) struct HostEntry {
    mounts: Vec<(CString, CString)>,
    tmpfs: CString,
    /// Opened close-on-exec: the child joins it, and it closes at exec.
    network: Option<std::fs::File>,
}

impl HostEntry {
    pub(crate) fn new(host: &EmulatedHost) -> Result<Self, HostError> {
        let (uid, gid) = (nix::unistd::getuid(), nix::unistd::getgid());
        let mut mounts = Vec::new();
        for p in &host.private {
            let target =
                CString::new(p.as_os_str().as_bytes()).map_err(|_| HostError::Path(p.display().to_string()))?;
            let mode = if p == std::path::Path::new("/dev/shm") {
                "1777"
            } else {
                "0700"
            };
            let options = CString::new(format!("mode={mode},uid={uid},gid={gid},size=50%"))
                .map_err(|_| HostError::Path(p.display().to_string()))?;
            mounts.push((target, options));
        }
        let network = match &host.network {
            Some(p) => Some(std::fs::File::open(p).map_err(|e| HostError::Network(p.display().to_string(), e))?),
            None => None,
        };
        Ok(Self {
            mounts,
            tmpfs: c"tmpfs".to_owned(),
            network,
        })
    }

    /// In the child: its host's network namespace, then a mount namespace of its own (when it has
    /// private folders), mounts not shared back, a tmpfs over each folder.
    ///
    /// # Safety
    /// Only async-signal-safe syscalls: called between fork and exec.
    pub(crate) unsafe fn enter(&self) -> std::io::Result<()> {
        use nix::libc;
        // SAFETY: plain syscalls with pointers to strings made before the fork.
        unsafe {
            if let Some(ns) = &self.network {
                use std::os::fd::AsRawFd;
                if libc::setns(ns.as_raw_fd(), libc::CLONE_NEWNET) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            if self.mounts.is_empty() {
                return Ok(());
            }
            if libc::unshare(libc::CLONE_NEWNS) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            let root = c"/";
            if libc::mount(
                std::ptr::null(),
                root.as_ptr(),
                std::ptr::null(),
                libc::MS_REC | libc::MS_PRIVATE,
                std::ptr::null(),
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            for (target, options) in &self.mounts {
                if libc::mount(
                    self.tmpfs.as_ptr(),
                    target.as_ptr(),
                    self.tmpfs.as_ptr(),
                    libc::MS_NOSUID | libc::MS_NODEV,
                    options.as_ptr().cast(),
                ) != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
            }
        }
        Ok(())
    }
}
