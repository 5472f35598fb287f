//! A team on computers of its own: the scenario's `[computers]` table gives each participant's
//! address (a robot's name, `sim`, `monitor`), and so which of them share a computer. `asn robot`
//! starts, on one computer, every participant the table puts there; every computer derives the
//! same Zenoh endpoints from the table, so none needs to be told its peers'.

use std::collections::BTreeMap;
use std::net::{IpAddr, SocketAddr};

use serde::{Deserialize, Serialize};

use crate::limits::{Invalid, invalid};

/// The port of the first participant in the order simulator, monitor, robots; each next one
/// listens one above, unless the table gives its port (`"ADDR:PORT"`).
pub const FIRST_PORT: u16 = 7447;

/// Participant name → `"ADDR"` or `"ADDR:PORT"`. The monitor, when not listed, runs on the
/// simulator's computer.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Computers(pub BTreeMap<String, String>);

fn parse(v: &str) -> Option<(IpAddr, Option<u16>)> {
    if let Ok(ip) = v.parse::<IpAddr>() {
        return Some((ip, None));
    }
    v.parse::<SocketAddr>().ok().map(|s| (s.ip(), Some(s.port())))
}

impl Computers {
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The participants in the order whose place gives their port: simulator, monitor, robots.
    fn order(robots: &[String]) -> impl Iterator<Item = &str> {
        ["sim", "monitor"].into_iter().chain(robots.iter().map(String::as_str))
    }

    /// Where `participant` listens: its address, and its port (its own, or `FIRST_PORT` plus its
    /// place in the order).
    pub fn endpoint(&self, participant: &str, robots: &[String]) -> Option<SocketAddr> {
        let entry = self
            .0
            .get(participant)
            .or_else(|| (participant == "monitor").then(|| self.0.get("sim")).flatten())?;
        let (ip, port) = parse(entry)?;
        let k = Self::order(robots).position(|p| p == participant)?;
        Some(SocketAddr::new(ip, port.unwrap_or(FIRST_PORT.saturating_add(k as u16))))
    }

    /// The computer `participant` runs on: 0 for the simulator's, then each other address in the
    /// order of its first participant.
    pub fn host_of(&self, participant: &str, robots: &[String]) -> usize {
        let mut seen: Vec<IpAddr> = Vec::new();
        let mut host = 0;
        for p in Self::order(robots) {
            let Some(ip) = self.endpoint(p, robots).map(|e| e.ip()) else {
                continue;
            };
            let h = seen.iter().position(|s| *s == ip).unwrap_or_else(|| {
                seen.push(ip);
                seen.len() - 1
            });
            if p == participant {
                host = h;
            }
        }
        host
    }

    /// Every name a participant's, every address an address, the simulator and every robot given,
    /// no two participants on one address and port.
    pub fn check(&self, robots: &[String]) -> Result<(), Invalid> {
        if self.is_empty() {
            return Ok(());
        }
        for (name, v) in &self.0 {
            let field = format!("computers.{name}");
            if !Self::order(robots).any(|p| p == name) {
                return Err(invalid(
                    field,
                    format!(
                        "is not a participant: the simulator `sim`, the `monitor` or a robot ({})",
                        robots.join(", ")
                    ),
                ));
            }
            if parse(v).is_none() {
                return Err(invalid(
                    field,
                    format!("`{v}` is not an address: expected an IP address, or ADDR:PORT"),
                ));
            }
        }
        let mut taken: Vec<(SocketAddr, &str)> = Vec::new();
        for p in Self::order(robots) {
            let Some(e) = self.endpoint(p, robots) else {
                return Err(invalid(
                    format!("computers.{p}"),
                    "is missing: the table gives the simulator's and every robot's address",
                ));
            };
            if let Some((_, other)) = taken.iter().find(|(t, _)| *t == e) {
                return Err(invalid(
                    format!("computers.{p}"),
                    format!("{e} is `{other}`'s too; give one of them another port (ADDR:PORT)"),
                ));
            }
            taken.push((e, p));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn team() -> (Computers, Vec<String>) {
        let c = Computers(
            [
                ("sim", "10.0.0.1"),
                ("hornet", "10.0.0.1"),
                ("mozzy", "10.0.0.2"),
                ("dragonfly", "10.0.0.3:9000"),
            ]
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .into(),
        );
        (c, ["hornet", "mozzy", "dragonfly"].map(String::from).to_vec())
    }

    #[test]
    fn ports_follow_the_order_and_computers_their_first_participant() {
        let (c, robots) = team();
        assert!(c.check(&robots).is_ok());
        let at = |p: &str| c.endpoint(p, &robots).map(|e| e.to_string());
        assert_eq!(at("sim").as_deref(), Some("10.0.0.1:7447"));
        assert_eq!(at("monitor").as_deref(), Some("10.0.0.1:7448"));
        assert_eq!(at("hornet").as_deref(), Some("10.0.0.1:7449"));
        assert_eq!(at("mozzy").as_deref(), Some("10.0.0.2:7450"));
        assert_eq!(at("dragonfly").as_deref(), Some("10.0.0.3:9000"));
        let hosts: Vec<usize> = ["sim", "monitor", "hornet", "mozzy", "dragonfly"]
            .iter()
            .map(|p| c.host_of(p, &robots))
            .collect();
        assert_eq!(hosts, [0, 0, 0, 1, 2]);
    }

    #[test]
    fn a_bad_table_is_refused_naming_its_entry() {
        let (mut c, robots) = team();
        c.0.insert("wasp".into(), "10.0.0.4".into());
        assert!(
            c.check(&robots)
                .is_err_and(|e| e.to_string().contains("computers.wasp"))
        );
        let (mut c, _) = team();
        c.0.insert("mozzy".into(), "ten".into());
        assert!(
            c.check(&robots)
                .is_err_and(|e| e.to_string().contains("computers.mozzy"))
        );
        let (mut c, _) = team();
        c.0.remove("mozzy");
        assert!(c.check(&robots).is_err_and(|e| e.to_string().contains("is missing")));
        let (mut c, _) = team();
        c.0.insert("mozzy".into(), "10.0.0.3:9000".into());
        assert!(c.check(&robots).is_err_and(|e| e.to_string().contains("dragonfly")));
    }
}
