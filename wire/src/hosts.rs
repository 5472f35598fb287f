//! Where a run's participants run, and so which of their topics cross hosts (over Zenoh) and which
//! stay in one host's shared memory (iceoryx2). Every participant works this out from the same
//! scenario, so both ends of a topic agree on what carries it.

use asn_runtime::lockstep::Control;
use asn_runtime::transport::Placement;

use crate::topics;
use asn_world::scenario::Resolved;

/// The simulator's participant name (it plays the robots, and drives lockstep).
pub const SIM: &str = "sim";
/// The monitor's participant name.
pub const MONITOR: &str = "monitor";

/// The host of a participant: its computer's when the scenario lists them (`[computers]`); else 0
/// for the simulator and the monitor, and with hosts of their own robot i on host i + 1.
pub fn host_of(r: &Resolved, participant: &str) -> usize {
    if !r.s.computers.is_empty() {
        return r.s.computers.host_of(participant, &robot_names(r));
    }
    match (r.s.network.hosts, r.net.robot_index(participant)) {
        (h, Some(i)) if h.separate() => i + 1,
        _ => 0,
    }
}

/// Whether any participant runs on another host than the simulator.
pub fn spans_hosts(r: &Resolved) -> bool {
    if !r.s.computers.is_empty() {
        return r.s.robots.iter().any(|x| host_of(r, &x.name) != 0);
    }
    r.s.network.hosts.separate() && !r.s.robots.is_empty()
}

fn robot_names(r: &Resolved) -> Vec<String> {
    r.s.robots.iter().map(|x| x.name.clone()).collect()
}

/// The names of the topics and events of `participant` that go over Zenoh.
pub fn remote_names(r: &Resolved, participant: &str) -> Vec<String> {
    let s = &r.s;
    let mut names = Vec::new();
    if spans_hosts(r) {
        let c = Control::new(1);
        for n in [
            c.tick.name(),
            c.tick_event.name(),
            c.done_event.name(),
            c.members.name(),
        ] {
            names.push(n.to_string());
        }
    }
    // A real robot's sensors and commands stay between its driver and its node, on its computer:
    // only what its node reports to the monitor crosses.
    let robot_services = |names: &mut Vec<String>, robot: &str| {
        if !is_real(r, robot) {
            names.push(topics::scan(robot, 1).name().to_string());
            names.push(topics::pose(robot).name().to_string());
            names.push(topics::cmd(robot).name().to_string());
        }
        names.push(topics::observation(robot).name().to_string());
        names.push(topics::estimate(robot, 1).name().to_string());
    };
    match r.net.robot_index(participant) {
        Some(i) => {
            let me = &s.robots[i].name;
            if host_of(r, me) != 0 {
                robot_services(&mut names, me);
            }
            if s.network.links_remote() {
                for &j in r.net.neighbours(i) {
                    let peer = &s.robots[j].name;
                    for (a, b) in [(me, peer), (peer, me)] {
                        names.push(topics::link(a, b, 1).name().to_string());
                        names.push(topics::team(a, b, 1).name().to_string());
                    }
                }
            }
        }
        None => {
            for robot in s.robots.iter().map(|x| &x.name) {
                if host_of(r, robot) != host_of(r, participant) {
                    robot_services(&mut names, robot);
                }
            }
        }
    }
    names
}

/// Whether `robot` is real (a driver serves its services in place of the simulator).
pub fn is_real(r: &Resolved, robot: &str) -> bool {
    r.net.robot_index(robot).is_some_and(|i| r.s.robots[i].driver.is_some())
}

/// Whether `participant` can read `robot`'s scans: a real robot's stay on its own computer.
pub fn scans_reach(r: &Resolved, participant: &str, robot: &str) -> bool {
    !is_real(r, robot) || host_of(r, robot) == host_of(r, participant)
}

/// The placement of `participant`'s topics.
pub fn placement(r: &Resolved, participant: &str) -> Placement {
    let p = Placement::remote(remote_names(r, participant));
    // A tree re-formed after a robot died links robots that were not neighbours before.
    match (r.s.network.links_remote(), r.net.robot_index(participant)) {
        (true, Some(_)) => p.with_prefix("link/").with_prefix("team/"),
        _ => p,
    }
}

/// The participants `participant` exchanges anything with over Zenoh: the other robots (when links
/// go over Zenoh), and across hosts the simulator and the monitor.
pub fn remote_peers(r: &Resolved, participant: &str, monitor: bool) -> Vec<String> {
    let s = &r.s;
    let mut peers = Vec::new();
    let spans = spans_hosts(r);
    match r.net.robot_index(participant) {
        Some(i) => {
            if spans {
                peers.push(SIM.to_string());
                if monitor {
                    peers.push(MONITOR.to_string());
                }
            }
            // Every other robot, as on a radio all are in range of: a tree re-formed after a
            // robot died links robots that were not neighbours before.
            if s.network.links_remote() {
                peers.extend(
                    s.robots
                        .iter()
                        .enumerate()
                        .filter(|&(j, _)| j != i)
                        .map(|(_, x)| x.name.clone()),
                );
            }
        }
        None if spans => {
            peers.extend(s.robots.iter().map(|x| x.name.clone()));
            let other = if participant == SIM { MONITOR } else { SIM };
            if monitor {
                peers.push(other.to_string());
            }
        }
        None => {}
    }
    peers
}

/// What each participant may put and read over Zenoh, as keys below the run's prefix (`t/` for
/// topics, `e/` for events): the access control gives every participant its own keys only, so that a
/// peer with a robot's certificate can neither speak for another robot nor hear what is not sent to
/// it. The simulator drives the lockstep, plays the robots' sensors and reads their commands; the
/// monitor reads the robots and the nodes; every follower reports its done; a robot owns its outgoing
/// links, its team tables, its estimates for the monitor and its robot's commands, and reads the
/// links to it and its robot's sensors.
pub fn grants(r: &Resolved) -> Vec<asn_runtime::transport::Grant> {
    use asn_runtime::transport::Grant;
    let owned = |v: &[&str]| v.iter().map(|k| k.to_string()).collect::<Vec<_>>();
    let control = ["t/ctl/**", "e/ctl/**"];
    let mut g = vec![
        Grant {
            name: SIM.into(),
            puts: owned(&["t/robot/*/scan", "t/robot/*/pose", "t/ctl/**", "e/ctl/**"]),
            reads: [owned(&["t/robot/*/cmd"]), owned(&control)].concat(),
        },
        Grant {
            name: MONITOR.into(),
            puts: owned(&["e/ctl/done"]),
            reads: [owned(&["t/robot/**", "t/node/**"]), owned(&control)].concat(),
        },
    ];
    for robot in &r.s.robots {
        let n = &robot.name;
        g.push(Grant {
            name: n.clone(),
            puts: vec![
                format!("t/link/{n}/**"),
                format!("t/team/{n}/**"),
                format!("t/node/{n}/**"),
                format!("t/robot/{n}/cmd"),
                "e/ctl/done".into(),
            ],
            reads: [
                vec![
                    format!("t/link/*/{n}/**"),
                    format!("t/team/*/{n}/**"),
                    format!("t/robot/{n}/scan"),
                    format!("t/robot/{n}/pose"),
                ],
                owned(&control),
            ]
            .concat(),
        });
    }
    g
}
