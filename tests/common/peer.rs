//! The independent ROS 2 peer of the tests (`tests/ros2/peer.py`, on Cyclone DDS for Python).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use super::{is_root, needs};

/// The peer's Python: `ASN_ROS2_PYTHON`, else a virtual environment under the target folder, made
/// once by `tests/ros2/setup-peer.sh` (which `.ci/run` also calls); None, after one line saying what
/// is missing and how to get it, when the peer cannot run here (under CI that line is a failure).
pub fn python() -> Option<PathBuf> {
    static PYTHON: OnceLock<Result<PathBuf, (&'static str, String)>> = OnceLock::new();
    let found = PYTHON.get_or_init(|| {
        let root = (
            "root",
            "DDS discovery runs in a network namespace of the test's own; run the tests as root".into(),
        );
        if !is_root() {
            return Err(root);
        }
        for tool in ["unshare", "ip"] {
            if Command::new(tool).arg("-V").output().is_err() {
                return Err(("`unshare` and `ip`", "apt-get install util-linux iproute2".into()));
            }
        }
        if let Some(p) = std::env::var_os("ASN_ROS2_PYTHON") {
            return Ok(PathBuf::from(p));
        }
        let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ros2-peer");
        let setup = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/setup-peer.sh");
        let how = format!(
            "python3 with venv (apt-get install python3-venv) and the package `cyclonedds` from PyPI: \
             tests/ros2/setup-peer.sh {} makes it",
            venv.display()
        );
        match Command::new(&setup).arg(&venv).output() {
            Ok(out) if out.status.success() => Ok(venv.join("bin/python")),
            _ => Err(("Cyclone DDS for Python (the ROS 2 peer)", how)),
        }
    });
    match found {
        Ok(p) => Some(p.clone()),
        Err((what, how)) => {
            needs(what, false, how);
            None
        }
    }
}
