//! The security of Zenoh links: mutual TLS from the team's certificates, Zenoh's access control
//! from their common names (each participant puts only on its own keys), and the refusal of
//! plaintext beyond loopback that nobody asked for.

use std::path::PathBuf;

use super::OpenError;
use super::remote::{RemoteConfig, config_err};

impl RemoteConfig {
    /// The first endpoint that would carry plaintext beyond loopback, unless that was asked for.
    /// An emulated LAN's address counts as loopback from a network whose routes all stay on the
    /// LAN (a host of `netns::Lan`): nothing sent there can leave the machine.
    pub fn plaintext_beyond_loopback(&self) -> Option<&str> {
        if self.security.is_some() || self.allow_plaintext {
            return None;
        }
        let inside_lan = crate::netns::routes_stay_on_lan();
        self.listen
            .iter()
            .chain(&self.connect)
            .map(String::as_str)
            .find(|e| !(is_loopback_endpoint(e) || inside_lan && is_lan_endpoint(e)))
    }
}

/// The host part of an endpoint (`proto/host:port#…`), brackets removed.
fn endpoint_host(endpoint: &str) -> &str {
    let addr = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let host = match addr.rsplit_once(':') {
        Some((h, p)) if p.parse::<u16>().is_ok() => h,
        _ => addr,
    };
    host.trim_start_matches('[').trim_end_matches(']')
}

/// Whether an endpoint names an address of an emulated LAN's range (`netns`).
pub fn is_lan_endpoint(endpoint: &str) -> bool {
    endpoint_host(endpoint)
        .parse::<std::net::Ipv4Addr>()
        .is_ok_and(crate::netns::in_lan_range)
}

/// Whether an endpoint (`proto/host:port`) names this machine's loopback: 127.0.0.0/8, ::1 or
/// `localhost`. Anything else, an unspecified address (0.0.0.0) included, may reach other hosts.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let host = endpoint_host(endpoint);
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// What a participant's Zenoh links are secured with: its certificate from the team's authority
/// (mutual TLS, the name checked against the address connected to), and who may say what.
#[derive(Debug, Clone, Default)]
pub struct LinkSecurity {
    /// The team's certificate authority (PEM).
    pub ca: PathBuf,
    /// This participant's certificate (PEM), its common name the participant's name.
    pub certificate: PathBuf,
    /// Its private key (PEM).
    pub key: PathBuf,
    /// Per common name, the keys (below the run's prefix, e.g. `t/link/hornet/**`) it may put on
    /// and subscribe to; each holds its own liveliness token only. A message from anyone else, or
    /// on another key, is denied by Zenoh before asn sees it.
    pub grants: Vec<Grant>,
}

/// What one participant may put and read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Grant {
    /// The certificate's common name.
    pub name: String,
    /// Key expressions below the run's prefix it may put on.
    pub puts: Vec<String>,
    /// Key expressions below the run's prefix it may subscribe to: a subscription elsewhere is
    /// denied, so nothing of another's keys is ever sent to it.
    pub reads: Vec<String>,
}

/// Mutual TLS on every link (TLS only: a plain TCP peer cannot connect) and Zenoh's access control:
/// deny by default; each participant may put only on its own keys, subscribe only to what it reads,
/// and hold only its own liveliness token; every participant of the team may watch who is alive.
pub(super) fn configure(c: &mut zenoh::Config, sec: &LinkSecurity, prefix: &str) -> Result<(), OpenError> {
    use serde_json::json;
    let path = |p: &PathBuf| -> Result<String, OpenError> {
        let text = p
            .to_str()
            .ok_or_else(|| config_err(format!("{}: the path is not UTF-8", p.display())))?;
        if !p.is_file() {
            return Err(OpenError::Remote(format!("{text}: no such certificate or key file")));
        }
        Ok(text.to_string())
    };
    let (ca, cert, key) = (path(&sec.ca)?, path(&sec.certificate)?, path(&sec.key)?);
    let set =
        |c: &mut zenoh::Config, k: &str, v: serde_json::Value| c.insert_json5(k, &v.to_string()).map_err(config_err);
    set(c, "transport/link/protocols", json!(["tls"]))?;
    let tls = json!({
        "root_ca_certificate": ca,
        "listen_certificate": cert, "listen_private_key": key,
        "connect_certificate": cert, "connect_private_key": key,
        "enable_mtls": true, "verify_name_on_connect": true, "close_link_on_expiration": true,
    });
    set(c, "transport/link/tls", tls)?;
    let all = [format!("{prefix}/**")];
    let mut rules = vec![
        json!({ "id": "out", "flows": ["egress"], "permission": "allow", "key_exprs": all,
            "messages": ["put", "declare_subscriber", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"] }),
        // Who is alive is the whole team's to know.
        json!({ "id": "read", "flows": ["ingress"], "permission": "allow", "key_exprs": [format!("{prefix}/alive/**")],
            "messages": ["declare_liveliness_subscriber", "liveliness_query"] }),
    ];
    let team: Vec<&str> = sec.grants.iter().map(|g| g.name.as_str()).collect();
    let mut subjects = vec![json!({ "id": "team", "cert_common_names": team })];
    let mut policies = vec![json!({ "rules": ["out", "read"], "subjects": ["team"] })];
    for (i, g) in sec.grants.iter().enumerate() {
        let puts: Vec<String> = g.puts.iter().map(|k| format!("{prefix}/{k}")).collect();
        let reads: Vec<String> = g.reads.iter().map(|k| format!("{prefix}/{k}")).collect();
        let (put, alive, who) = (format!("put{i}"), format!("alive{i}"), format!("p{i}"));
        let sub = format!("sub{i}");
        rules.push(
            json!({ "id": put, "messages": ["put"], "flows": ["ingress"], "permission": "allow", "key_exprs": puts }),
        );
        rules.push(
            json!({ "id": sub, "messages": ["declare_subscriber"], "flows": ["ingress"], "permission": "allow", "key_exprs": reads }),
        );
        rules.push(
            json!({ "id": alive, "messages": ["liveliness_token"], "flows": ["ingress"], "permission": "allow",
            "key_exprs": [format!("{prefix}/alive/{}", g.name)] }),
        );
        subjects.push(json!({ "id": who, "cert_common_names": [g.name] }));
        policies.push(json!({ "rules": [put, sub, alive], "subjects": [who] }));
    }
    let acl = json!({ "enabled": true, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies });
    set(c, "access_control", acl)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_endpoints_may_carry_plaintext_unasked() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.1.0.3:9",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tls/127.0.0.1:1",
        ] {
            assert!(is_loopback_endpoint(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/192.168.1.10:7447",
            "tcp/[::]:7447",
            "tcp/robot.local:7447",
        ] {
            assert!(!is_loopback_endpoint(e), "{e}");
        }
        let mut c = RemoteConfig {
            connect: vec!["tcp/127.0.0.1:1".into(), "tcp/10.0.0.2:7447".into()],
            ..Default::default()
        };
        assert_eq!(c.plaintext_beyond_loopback(), Some("tcp/10.0.0.2:7447"));
        c.allow_plaintext = true;
        assert_eq!(c.plaintext_beyond_loopback(), None);
        c.allow_plaintext = false;
        c.security = Some(LinkSecurity::default());
        assert_eq!(c.plaintext_beyond_loopback(), None);
    }
}
