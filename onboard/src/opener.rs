//! This node's links to its tree neighbours, and how they are opened: the scenario's at start, and
//! the ones a re-formed tree gives it while the run goes on (after a robot died). Each gets its
//! ports, its seeded radio, its delay line and its channel protocol, the same way whenever it is made.

use std::rc::Rc;

use asn_runtime::prelude::*;
use asn_runtime::transport::OpenError;
use asn_search::grid::DensityGrid;
use asn_search::link::Rule;
use asn_wire::topics;
use asn_world::msg::{LinkHeader, TeamEntry, TeamHeader};
use asn_world::scenario::{ChannelRule, Encoding, LinkOutages, Resolved};

use crate::radio::{DelayLine, Radio};

/// One tree edge, both directions, for the channel's frames.
pub struct Link {
    pub proto: asn_search::link::Link,
    pub peer: u32,
    /// The tree this link belongs to; its frames carry it.
    pub epoch: u32,
    /// The cycle of its first frame (a link made while the run goes on opens quiet for a cycle,
    /// so that the peer's reader exists before anything is sent).
    pub first_frame: u64,
    pub tx: Writer<f32, LinkHeader>,
    pub rx: CycleReader<f32, LinkHeader>,
    /// When the radio reports this link down (scenario outages).
    pub down: LinkOutages,
    pub radio: Radio,
    /// Frames the radio has not delivered yet.
    pub delayed: DelayLine<LinkHeader, f32>,
    /// The last encoded grid message as it went on the air (header and packed bytes), for sending
    /// it again.
    pub last_grid: (LinkHeader, Vec<f32>),
}

/// The team table's way along one tree edge, both directions.
pub struct TeamLink {
    pub peer: u32,
    pub first_frame: u64,
    pub tx: Writer<TeamEntry, TeamHeader>,
    pub rx: CycleReader<TeamEntry, TeamHeader>,
    pub down: LinkOutages,
    pub radio: Radio,
    pub delayed: DelayLine<TeamHeader, TeamEntry>,
}

/// Team tables draw their losses apart from the grids of the same link.
const TEAM_RADIO_SALT: u64 = 0x7EA4_7AB1_E000_0000;

pub struct LinkOpener {
    transport: Rc<Transport>,
    r: Rc<Resolved>,
    me: usize,
    prior: DensityGrid,
    rule: Rule,
}

impl LinkOpener {
    pub fn new(transport: Rc<Transport>, r: &Rc<Resolved>, me: usize, prior: &DensityGrid) -> Self {
        let rule = match r.s.network.channel_rule {
            ChannelRule::Acknowledged => Rule::Acknowledged,
            ChannelRule::CommitOnSend => Rule::CommitOnSend,
        };
        Self {
            transport,
            r: Rc::clone(r),
            me,
            prior: prior.clone(),
            rule,
        }
    }

    fn cells(&self) -> usize {
        self.prior.cells().len()
    }

    /// The largest frame: a raw grid and its header.
    fn frame_bytes(&self) -> usize {
        self.cells() * 4 + std::mem::size_of::<LinkHeader>()
    }

    fn radio(&self, peer: usize, salt: u64) -> Radio {
        let s = &self.r.s;
        let config = s
            .network
            .sender_radio(self.r.net.radio_between(self.me, peer, &s.network.radio));
        Radio::new(config, s.period_s, s.seed ^ salt, self.me as u32, peer as u32)
    }

    /// Frames in flight at once, allocated now; none when the radio delays nothing.
    fn in_flight(&self, peer: usize) -> usize {
        let s = &self.r.s;
        if s.network
            .sender_radio(self.r.net.radio_between(self.me, peer, &s.network.radio))
            .is_perfect()
        {
            0
        } else {
            self.radio(peer, 0).worst_delay_cycles(self.frame_bytes()) as usize + 2
        }
    }

    /// The grid link to `peer`. `epoch` names the tree it belongs to (0: the scenario's, whose
    /// links start from the prior both ends share); a link of a later tree opens without a known
    /// common estimate and sends its first frame in cycle `first_frame`.
    pub fn link(&self, peer: usize, epoch: u32, first_frame: u64) -> Result<Link, OpenError> {
        let s = &self.r.s;
        let (name, pname) = (&s.robots[self.me].name, &s.robots[peer].name);
        let cells = self.cells();
        let radio = self.radio(peer, 0);
        let retry_after = 2 * radio.worst_delay_cycles(self.frame_bytes()) + 3;
        let (me, p) = (self.me as u32, peer as u32);
        let proto = if epoch == 0 {
            asn_search::link::Link::new(me, p, &self.prior, self.rule, retry_after)
        } else {
            asn_search::link::Link::opening(me, p, &self.prior, self.rule, retry_after)
        };
        let quantised = s.network.link_encoding() == Encoding::Quantised;
        Ok(Link {
            proto,
            peer: p,
            epoch,
            first_frame,
            tx: self.transport.writer(&topics::link(name, pname, cells))?,
            rx: self.transport.cycle_reader(&topics::link(pname, name, cells))?,
            down: self.r.net.outages_between(self.me, peer),
            radio,
            delayed: DelayLine::new(self.in_flight(peer), cells),
            last_grid: (
                LinkHeader::default(),
                Vec::with_capacity(if quantised { cells } else { 0 }),
            ),
        })
    }

    /// The team table's link to `peer`, when robots share positions.
    pub fn team_link(&self, peer: usize, first_frame: u64) -> Result<Option<TeamLink>, OpenError> {
        let s = &self.r.s;
        if !s.shares_positions() {
            return Ok(None);
        }
        let (name, pname) = (&s.robots[self.me].name, &s.robots[peer].name);
        let n = s.robots.len();
        Ok(Some(TeamLink {
            peer: peer as u32,
            first_frame,
            tx: self.transport.writer(&topics::team(name, pname, n))?,
            rx: self.transport.cycle_reader(&topics::team(pname, name, n))?,
            down: self.r.net.outages_between(self.me, peer),
            radio: self.radio(peer, TEAM_RADIO_SALT),
            delayed: DelayLine::new(self.in_flight(peer), n),
        }))
    }
}
