//! The security of Zenoh links: mutual TLS from the team's certificates, Zenoh's access control
//! from their common names (each participant puts only on its own keys), and the refusal of
//! plaintext beyond loopback that nobody asked for.

use std::path::PathBuf;

use super::OpenError;
use super::remote::RemoteConfig;

fn config_err(e: impl std::fmt::Display) -> OpenError {
    OpenError::Remote(format!("configuration: {e}"))
}

impl RemoteConfig {
    /// The first endpoint that would carry plaintext beyond loopback, unless that was asked for.
    pub fn plaintext_beyond_loopback(&self) -> Option<&str> {
        if self.security.is_some() || self.allow_plaintext {
            return None;
        }
        self.listen
            .iter()
            .chain(&self.connect)
            .map(String::as_str)
            .find(|e| !is_loopback_endpoint(e))
    }
}

/// Whether an endpoint (`proto/host:port`) names this machine's loopback: 127.0.0.0/8, ::1 or
/// `localhost`. Anything else, an unspecified address (0.0.0.0) included, may reach other hosts.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let addr = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let host = match addr.rsplit_once(':') {
        Some((h, p)) if p.parse::<u16>().is_ok() => h,
        _ => addr,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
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
    /// and the liveliness tokens it may hold; everyone in the list may subscribe to the run's keys.
    /// A message from anyone else, or on another key, is denied by Zenoh before asn sees it.
    pub grants: Vec<Grant>,
}

/// What one participant may put.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Grant {
    /// The certificate's common name.
    pub name: String,
    /// Key expressions below the run's prefix.
    pub puts: Vec<String>,
}

/// A JSON string (names and paths are the user's; quotes and backslashes are escaped).
fn quoted(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for ch in s.chars() {
        match ch {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn list(items: impl IntoIterator<Item = String>) -> String {
    format!(
        "[{}]",
        items.into_iter().map(|i| quoted(&i)).collect::<Vec<_>>().join(",")
    )
}

/// Mutual TLS on every link (TLS only: a plain TCP peer cannot connect) and Zenoh's access control:
/// deny by default; each participant may put only on its own keys and hold only its own liveliness
/// token; every participant of the team may subscribe to the run's keys.
pub(super) fn configure(c: &mut zenoh::Config, sec: &LinkSecurity, prefix: &str) -> Result<(), OpenError> {
    let path = |p: &PathBuf| -> Result<String, OpenError> {
        let text = p
            .to_str()
            .ok_or_else(|| config_err(format!("{}: the path is not UTF-8", p.display())))?;
        if !p.is_file() {
            return Err(OpenError::Remote(format!("{text}: no such certificate or key file")));
        }
        Ok(quoted(text))
    };
    c.insert_json5("transport/link/protocols", "[\"tls\"]")
        .map_err(config_err)?;
    let tls = format!(
        "{{ root_ca_certificate: {ca}, listen_certificate: {cert}, listen_private_key: {key}, \
         connect_certificate: {cert}, connect_private_key: {key}, enable_mtls: true, \
         verify_name_on_connect: true, close_link_on_expiration: true }}",
        ca = path(&sec.ca)?,
        cert = path(&sec.certificate)?,
        key = path(&sec.key)?,
    );
    c.insert_json5("transport/link/tls", &tls).map_err(config_err)?;
    let all = format!("{prefix}/**");
    let mut rules = vec![format!(
        "{{ id: \"out\", messages: [\"put\", \"declare_subscriber\", \"liveliness_token\", \
         \"declare_liveliness_subscriber\", \"liveliness_query\"], flows: [\"egress\"], \
         permission: \"allow\", key_exprs: {} }}",
        list([all.clone()])
    )];
    rules.push(format!(
        "{{ id: \"read\", messages: [\"declare_subscriber\", \"declare_liveliness_subscriber\", \
         \"liveliness_query\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {} }}",
        list([all])
    ));
    let mut subjects = vec![format!(
        "{{ id: \"team\", cert_common_names: {} }}",
        list(sec.grants.iter().map(|g| g.name.clone()))
    )];
    let mut policies = vec!["{ rules: [\"out\", \"read\"], subjects: [\"team\"] }".to_string()];
    for (i, g) in sec.grants.iter().enumerate() {
        let puts = g.puts.iter().map(|k| format!("{prefix}/{k}"));
        rules.push(format!(
            "{{ id: \"put{i}\", messages: [\"put\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {} }}",
            list(puts)
        ));
        rules.push(format!(
            "{{ id: \"alive{i}\", messages: [\"liveliness_token\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {} }}",
            list([format!("{prefix}/alive/{}", g.name)])
        ));
        subjects.push(format!(
            "{{ id: \"p{i}\", cert_common_names: {} }}",
            list([g.name.clone()])
        ));
        policies.push(format!("{{ rules: [\"put{i}\", \"alive{i}\"], subjects: [\"p{i}\"] }}"));
    }
    let acl = format!(
        "{{ enabled: true, default_permission: \"deny\", rules: [{}], subjects: [{}], policies: [{}] }}",
        rules.join(","),
        subjects.join(","),
        policies.join(",")
    );
    c.insert_json5("access_control", &acl).map_err(config_err)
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
