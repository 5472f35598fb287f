//! `asn keys`: the team's certificate authority and one key and certificate per participant, for
//! Zenoh's mutual TLS and its access control (which names a participant by its certificate's common
//! name). The authority's key stays with whoever runs this; a computer gets `ca.pem` and its own
//! pair only.

use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use asn_world::scenario::{Hosts, Resolved};
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair,
    KeyUsagePurpose, SanType,
};

use crate::{Failure, UserError};

/// Validity of certificates, in days: short-lived, so that a lost robot's key soon means nothing.
pub const MIN_DAYS: u32 = 1;
pub const MAX_DAYS: u32 = 825;

#[derive(clap::Args)]
pub struct KeysArgs {
    /// The scenario whose participants get keys (every robot, `sim`, `monitor`).
    pub scenario: PathBuf,
    /// The keys folder: `ca.pem`, `ca.key`, and `<name>.pem`, `<name>.key` per participant.
    #[arg(long)]
    pub out: PathBuf,
    /// Sign one more participant with the authority kept in --out (a robot added to the team).
    #[arg(long, value_name = "NAME")]
    pub add: Option<String>,
    /// Days the certificates are valid (1–825).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(MIN_DAYS as i64..=MAX_DAYS as i64))]
    pub days: u32,
    /// A participant's address on the robots' network, as NAME=IP (repeat): put in its certificate
    /// beside 127.0.0.1, so that a peer connecting to it there can check its name.
    #[arg(long, value_name = "NAME=IP")]
    pub address: Vec<String>,
}

fn fail(what: impl std::fmt::Display) -> Failure {
    crate::fail(format!("asn keys: {what}"))
}

/// Writes `bytes` to a new file of `mode`: an existing file is never replaced.
fn write_new(path: &Path, bytes: &[u8], mode: u32) -> Result<(), Failure> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => Failure::from(UserError(format!(
                "{}: already there; asn keys never replaces a key or a certificate",
                path.display()
            ))),
            _ => fail(format!("{}: {e}", path.display())),
        })?;
    f.write_all(bytes)
        .and_then(|()| f.sync_all())
        .map_err(|e| fail(format!("{}: {e}", path.display())))
}

/// The addresses given with --address, by participant.
fn addresses(given: &[String], names: &[String]) -> Result<Vec<(String, IpAddr)>, UserError> {
    given
        .iter()
        .map(|a| {
            let (name, ip) = a
                .split_once('=')
                .ok_or_else(|| UserError(format!("--address {a}: expected NAME=IP")))?;
            if !names.iter().any(|n| n == name) {
                return Err(UserError(format!(
                    "--address {a}: `{name}` is no participant of the scenario ({})",
                    names.join(", ")
                )));
            }
            let ip: IpAddr = ip
                .parse()
                .map_err(|_| UserError(format!("--address {a}: `{ip}` is not an IP address")))?;
            Ok((name.to_string(), ip))
        })
        .collect()
}

fn validity(p: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    // A little back, for clocks of the team a minute apart.
    p.not_before = now - time::Duration::hours(1);
    p.not_after = now + time::Duration::days(i64::from(days));
}

/// The authority: made anew, or read back from `dir` (to add a participant).
fn authority(dir: &Path, days: u32, adding: bool) -> Result<(rcgen::Certificate, KeyPair), Failure> {
    let (cert_path, key_path) = (dir.join("ca.pem"), dir.join("ca.key"));
    if adding {
        let read = |p: &Path| {
            std::fs::read_to_string(p).map_err(|e| {
                Failure::from(UserError(format!(
                    "--add: {}: {e}; the authority's files must be kept in --out",
                    p.display()
                )))
            })
        };
        let key = KeyPair::from_pem(&read(&key_path)?).map_err(|e| fail(format!("{}: {e}", key_path.display())))?;
        let params = CertificateParams::from_ca_cert_pem(&read(&cert_path)?)
            .map_err(|e| fail(format!("{}: {e}", cert_path.display())))?;
        // The same name and key sign as the kept certificate did.
        let cert = params.self_signed(&key).map_err(fail)?;
        return Ok((cert, key));
    }
    let key = KeyPair::generate().map_err(fail)?;
    let mut p = CertificateParams::default();
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, "asn team authority");
    p.distinguished_name = dn;
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    validity(&mut p, days);
    let cert = p.self_signed(&key).map_err(fail)?;
    write_new(&key_path, key.serialize_pem().as_bytes(), 0o600)?;
    write_new(&cert_path, cert.pem().as_bytes(), 0o644)?;
    Ok((cert, key))
}

/// One participant's key and certificate, its name the common name, its addresses the SANs.
fn participant(
    dir: &Path,
    name: &str,
    ips: &[IpAddr],
    days: u32,
    ca: &(rcgen::Certificate, KeyPair),
) -> Result<(), Failure> {
    let key = KeyPair::generate().map_err(fail)?;
    let mut p = CertificateParams::default();
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, name);
    p.distinguished_name = dn;
    p.subject_alt_names = ips.iter().map(|ip| SanType::IpAddress(*ip)).collect();
    p.subject_alt_names
        .push(SanType::DnsName("localhost".try_into().map_err(fail)?));
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // Every participant both listens and connects.
    p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
    validity(&mut p, days);
    let cert = p.signed_by(&key, &ca.0, &ca.1).map_err(fail)?;
    write_new(&dir.join(format!("{name}.key")), key.serialize_pem().as_bytes(), 0o600)?;
    write_new(&dir.join(format!("{name}.pem")), cert.pem().as_bytes(), 0o644)
}

/// A participant's certificate as a run will use it: valid now, and naming the address the
/// participant listens on (Zenoh checks it when a peer connects; without it the link never opens).
pub fn check_certificate(path: &Path, name: &str, listens_on: IpAddr) -> Result<(), UserError> {
    let bad = |why: String| UserError(format!("--tls: {}: {why}", path.display()));
    let pem = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    // rcgen reads any certificate's fields this way, not only an authority's.
    let p = CertificateParams::from_ca_cert_pem(&pem).map_err(|e| bad(format!("not a certificate: {e}")))?;
    if p.not_after < time::OffsetDateTime::now_utc() {
        return Err(bad(format!(
            "expired on {}; make new keys with asn keys (docs/real-robots.md, rotating)",
            p.not_after.date()
        )));
    }
    if !p.subject_alt_names.contains(&SanType::IpAddress(listens_on)) {
        return Err(bad(format!(
            "does not name {listens_on}, where {name} listens in this run; make the keys again with asn keys"
        )));
    }
    Ok(())
}

pub fn run(a: KeysArgs) -> Result<u8, Failure> {
    let r = Resolved::load(&a.scenario).map_err(crate::input)?;
    let mut names: Vec<String> = r.s.robots.iter().map(|x| x.name.clone()).collect();
    names.extend([asn_wire::hosts::SIM.to_string(), asn_wire::hosts::MONITOR.to_string()]);
    if let Some(n) = &a.add
        && !names.contains(n)
    {
        return Err(UserError(format!(
            "--add {n}: no participant of that name in {} ({})",
            a.scenario.display(),
            names.join(", ")
        ))
        .into());
    }
    let given = addresses(&a.address, &names)?;
    std::fs::create_dir_all(&a.out).map_err(|e| fail(format!("{}: {e}", a.out.display())))?;
    // Refused before anything is written: a half-made folder helps nobody.
    let todo: Vec<&String> = names
        .iter()
        .filter(|n| a.add.as_ref().is_none_or(|x| x == *n))
        .collect();
    let mut files: Vec<String> = todo
        .iter()
        .flat_map(|n| [format!("{n}.pem"), format!("{n}.key")])
        .collect();
    if a.add.is_none() {
        files.extend(["ca.pem".into(), "ca.key".into()]);
    }
    if let Some(there) = files.iter().map(|f| a.out.join(f)).find(|p| p.exists()) {
        return Err(UserError(format!(
            "{}: already there; asn keys never replaces a key or a certificate (use --add NAME for one more)",
            there.display()
        ))
        .into());
    }
    let ca = authority(&a.out, a.days, a.add.is_some())?;
    let robots: Vec<String> = r.s.robots.iter().map(|x| x.name.clone()).collect();
    for name in todo {
        let mut ips: Vec<IpAddr> = vec![IpAddr::V4(std::net::Ipv4Addr::LOCALHOST)];
        // The addresses of the participant's emulated host, should the run put each robot on its
        // own (`--hosts per-robot`: on loopback; `--hosts netns`: on the run's LAN).
        let h = r.net.robot_index(name).map_or(0, |i| i + 1);
        for hosts in [Hosts::PerRobot, Hosts::Netns] {
            ips.push(IpAddr::V4(crate::launch::hosts::address(hosts, h)));
        }
        // Its computer's, when the scenario lists the team's computers.
        ips.extend(r.s.computers.endpoint(name, &robots).map(|e| e.ip()));
        ips.extend(given.iter().filter(|(n, _)| n == name).map(|(_, ip)| *ip));
        ips.sort();
        ips.dedup();
        participant(&a.out, name, &ips, a.days, &ca)?;
    }
    asn_runtime::outln!(
        "asn keys: {} in {}, valid {} days. Give each computer ca.pem and its own <name>.pem and <name>.key; keep ca.key apart.",
        match &a.add {
            Some(n) => format!("{n} signed by the kept authority"),
            None => format!("an authority and {} participants", names.len()),
        },
        a.out.display(),
        a.days
    );
    Ok(0)
}

/// A fresh authority in `dir` and a pair for each `(name, addresses)`, valid `days` days: the keys a
/// measurement between namespaces uses (`asn bench transport`'s TLS row).
pub fn make_team(dir: &Path, team: &[(&str, Vec<IpAddr>)], days: u32) -> Result<(), Failure> {
    std::fs::create_dir_all(dir).map_err(|e| fail(format!("{}: {e}", dir.display())))?;
    let ca = authority(dir, days, false)?;
    for (name, ips) in team {
        participant(dir, name, ips, days, &ca)?;
    }
    Ok(())
}
