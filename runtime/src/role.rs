//! How a process of a run starts and ends, whoever wrote it: the flags its launcher gives it, the
//! domain from its environment (`launcher::restart_count` tells a restart), the failures every participant shares, its report
//! written whole, and the exit code of a stop. `Role::from_args` is the start of a launched process,
//! `Role::testing` the start of one in a test (its own domain and prefix).

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::clock::ClockError;
use crate::domain::{Domain, DomainError};
use crate::output::OutputError;
use crate::participant::{RunError, StartError};
use crate::rt::RtError;
use crate::transport::{OpenError, RemoteConfig};

/// The flags every process of a run takes from its launcher.
#[derive(clap::Args, Clone, Debug)]
pub struct RoleArgs {
    /// What the run reads: the launcher's sealed blob (`/proc/self/fd/3`), or a scenario file.
    #[arg(long)]
    pub config: PathBuf,
    /// Service-name prefix shared by the processes of one run.
    #[arg(long)]
    pub run: String,
    /// The run folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Lockstep followers in participant order (default: every robot, then `monitor`).
    #[arg(long, value_delimiter = ',')]
    pub participants: Option<Vec<String>>,
    /// Zenoh endpoint to listen on for the topics that leave this host, e.g. tcp/192.168.1.10:7447.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint of a participant to connect to (repeat for each), e.g. tcp/192.168.1.11:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// The team's keys (`asn keys`): every Zenoh link mutual TLS, with access control.
    #[arg(long)]
    pub tls: Option<PathBuf>,
    /// Allow plain TCP links to or from addresses beyond loopback (refused without it).
    #[arg(long)]
    pub insecure_plaintext: bool,
}

/// A process of a run, as started.
#[derive(Debug, Clone)]
pub struct Role {
    /// What the run reads (see `RoleArgs::config`).
    pub config: PathBuf,
    /// Service-name prefix shared by the processes of one run.
    pub run_prefix: String,
    /// The run folder, where the reports go.
    pub out: PathBuf,
    /// The lockstep followers as given; `None`: the run's default.
    pub participants: Option<Vec<String>>,
    /// Zenoh endpoints; the placement is filled in by the participant from its scenario.
    pub remote: RemoteConfig,
    /// The iceoryx2 domain the run's processes meet in.
    pub domain: Domain,
    /// The team's keys folder (`ca.pem`, `<name>.pem`, `<name>.key`), when links use TLS.
    pub tls: Option<PathBuf>,
}

impl Role {
    /// The role a launcher gave: its flags, and the domain of the environment.
    pub fn from_args(a: RoleArgs) -> Result<Self, HarnessError> {
        Ok(Self {
            config: a.config,
            run_prefix: a.run,
            out: a.out,
            participants: a.participants,
            remote: RemoteConfig {
                listen: a.listen,
                connect: a.connect,
                allow_plaintext: a.insecure_plaintext,
                ..Default::default()
            },
            domain: Domain::current()?,
            tls: a.tls,
        })
    }

    /// A role for a test: a domain of its own under `root` (made when missing) and a prefix no other
    /// test shares, `config` as the run's input, reports into `out`.
    pub fn testing(root: &Path, prefix: &str, config: &Path, out: &Path) -> Result<Self, HarnessError> {
        Ok(Self {
            config: config.to_path_buf(),
            run_prefix: format!("asn-test/{prefix}-{}", std::process::id()),
            out: out.to_path_buf(),
            participants: None,
            remote: RemoteConfig::default(),
            domain: Domain::at(root)?,
            tls: None,
        })
    }

    /// The flags that give this role to a child (`RoleArgs`), as the launcher passes them.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut v: Vec<OsString> = vec![
            "--config".into(),
            self.config.clone().into(),
            "--run".into(),
            self.run_prefix.clone().into(),
            "--out".into(),
            self.out.clone().into(),
        ];
        if let Some(p) = &self.participants {
            v.extend(["--participants".into(), p.join(",").into()]);
        }
        for l in &self.remote.listen {
            v.extend(["--listen".into(), l.into()]);
        }
        for c in &self.remote.connect {
            v.extend(["--connect".into(), c.into()]);
        }
        if let Some(t) = &self.tls {
            v.extend(["--tls".into(), t.clone().into()]);
        }
        if self.remote.allow_plaintext {
            v.push("--insecure-plaintext".into());
        }
        v
    }

    /// The link security of participant `name` from the keys folder, with the team's grants.
    pub fn link_security(
        &self,
        name: &str,
        grants: Vec<crate::transport::Grant>,
    ) -> Option<crate::transport::LinkSecurity> {
        self.tls.as_ref().map(|dir| crate::transport::LinkSecurity {
            ca: dir.join("ca.pem"),
            certificate: dir.join(format!("{name}.pem")),
            key: dir.join(format!("{name}.key")),
            grants,
        })
    }
}

/// Writes a participant's report (JSON) whole, its folder made when missing: a reader never sees
/// half a file.
pub fn write_report(path: &Path, report: &impl serde::Serialize) -> Result<(), HarnessError> {
    let text = serde_json::to_string_pretty(report)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| OutputError::new(dir, e))?;
    }
    crate::output::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// The exit code of a process that finished: 0, or 130/143 when a signal stopped it (it wrote its
/// report, but did not finish the run).
pub fn exit_code() -> u8 {
    crate::signals::stop_exit_code().unwrap_or(0) as u8
}

/// What any participant can fail with besides its own work; each process's error holds it whole
/// (`harness_errors!` gives the conversions).
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// The domain's folder or prefix cannot be used.
    #[error(transparent)]
    Domain(#[from] DomainError),
    /// The participant could not start.
    #[error(transparent)]
    Start(#[from] StartError),
    /// A topic could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The clock failed.
    #[error(transparent)]
    Clock(#[from] ClockError),
    /// The cycles failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A file of the run could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A real-time setting could not be applied.
    #[error(transparent)]
    Rt(#[from] RtError),
    /// A thread could not be spawned.
    #[error("a thread could not be started: {0}")]
    Thread(std::io::Error),
    /// A stop came before the first cycle.
    #[error("interrupted before the run started")]
    Interrupted,
    /// The report could not be serialised.
    #[error("the report cannot be written as JSON: {0}")]
    Report(#[from] serde_json::Error),
}

/// `From` each of `HarnessError`'s parts for a process's error that has a `Harness(HarnessError)`
/// variant, so that `?` works on the runtime's calls.
#[macro_export]
macro_rules! harness_errors {
    ($e:ty) => {
        $crate::harness_errors!(@each $e,
            $crate::domain::DomainError,
            $crate::participant::StartError,
            $crate::transport::OpenError,
            $crate::clock::ClockError,
            $crate::participant::RunError,
            $crate::output::OutputError,
            $crate::rt::RtError,
            $crate::__serde_json::Error);
    };
    (@each $e:ty, $($part:ty),*) => {
        $(impl From<$part> for $e {
            fn from(e: $part) -> Self {
                Self::Harness($crate::role::HarnessError::from(e))
            }
        })*
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        role: RoleArgs,
    }

    #[test]
    fn a_role_given_as_flags_comes_back_from_them() {
        let root = std::env::temp_dir().join(format!("asn-role-{}", std::process::id()));
        let mut role = Role::testing(&root, "role", Path::new("/proc/self/fd/3"), Path::new("/tmp/out"))
            .unwrap_or_else(|e| panic!("{e}"));
        role.participants = Some(vec!["a".into(), "monitor".into()]);
        role.remote.listen = vec!["tcp/127.0.0.1:7447".into()];
        role.remote.connect = vec!["tcp/127.0.0.1:7448".into(), "tcp/127.0.0.1:7449".into()];
        role.tls = Some("/keys".into());
        role.remote.allow_plaintext = true;
        let mut argv: Vec<OsString> = vec!["x".into()];
        argv.extend(role.to_args());
        let back = Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{e}")).role;
        let _ = std::fs::remove_dir_all(&root);
        assert_eq!(back.config, role.config);
        assert_eq!(back.run, role.run_prefix);
        assert_eq!(back.out, role.out);
        assert_eq!(back.participants, role.participants);
        assert_eq!(back.listen, role.remote.listen);
        assert_eq!(back.connect, role.remote.connect);
        assert_eq!(back.tls, role.tls);
        assert!(back.insecure_plaintext);
    }
}
