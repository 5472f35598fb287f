//! The radio of one directed robot-to-robot link, applied where a message is sent: it may lose it,
//! deliver it later, or refuse it while the link is still busy with the last one. Its draws come from
//! the scenario's seed and the link's ends, so a lockstep run repeats exactly. The kernel's netem is
//! not at hand on these machines, and a real radio's behaviour belongs to the scenario anyway.

use std::collections::VecDeque;

use asn_world::scenario::RadioConfig;
use serde::{Deserialize, Serialize};

/// What the radio made of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// On the air: the receiver sees it in the frame of cycle `at` (this one when `at` is now).
    Deliver { at: u64 },
    /// Lost on the way.
    Lost,
    /// The link is still sending the last message: not sent.
    Busy,
}

/// What a link's radio did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioCounts {
    /// Messages handed to the radio.
    pub offered: u64,
    pub dropped: u64,
    /// Delivered later than the cycle they were sent in.
    pub delayed: u64,
    /// Refused because the link was busy (throttled by its bandwidth).
    pub refused: u64,
    /// Bytes that went on the air (lost ones included).
    pub bytes: u64,
}

impl RadioCounts {
    pub fn add(&mut self, o: &RadioCounts) {
        self.offered += o.offered;
        self.dropped += o.dropped;
        self.delayed += o.delayed;
        self.refused += o.refused;
        self.bytes += o.bytes;
    }
}

pub struct Radio {
    config: RadioConfig,
    period_s: f64,
    /// SplitMix64 state.
    state: u64,
    /// The cycle (fractional) at which the link is free again.
    busy_until: f64,
    pub counts: RadioCounts,
}

/// What a radio carries from cycle to cycle (its random stream, when it is free, its counts): what
/// a checkpoint keeps of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RadioState {
    state: u64,
    busy_until: f64,
    counts: RadioCounts,
}

impl Radio {
    pub fn state(&self) -> RadioState {
        RadioState {
            state: self.state,
            busy_until: self.busy_until,
            counts: self.counts,
        }
    }

    pub fn restore(&mut self, s: RadioState) {
        self.state = s.state;
        self.busy_until = if s.busy_until.is_finite() { s.busy_until } else { 0.0 };
        self.counts = s.counts;
    }

    /// The radio of the link `from` → `to` in a run of seed `seed`.
    pub fn new(config: RadioConfig, period_s: f64, seed: u64, from: u32, to: u32) -> Self {
        Self {
            config,
            period_s,
            state: seed ^ (u64::from(from) << 32 | u64::from(to)).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            busy_until: 0.0,
            counts: RadioCounts::default(),
        }
    }

    fn draw(&mut self) -> f64 {
        let mut s = asn_world::splitmix::SplitMix64(self.state);
        let v = s.next_f64();
        self.state = s.0;
        v
    }

    /// The most cycles a message of `bytes` can take from sending to delivery.
    pub fn worst_delay_cycles(&self, bytes: usize) -> u64 {
        (self.latency_cycles() + self.transmission_cycles(bytes)).ceil() as u64
    }

    fn latency_cycles(&self) -> f64 {
        (self.config.latency_ms / 1000.0 / self.period_s).round()
    }

    fn transmission_cycles(&self, bytes: usize) -> f64 {
        if self.config.bandwidth_kbps > 0.0 {
            bytes as f64 * 8.0 / (self.config.bandwidth_kbps * 1000.0) / self.period_s
        } else {
            0.0
        }
    }

    /// A message of `bytes` sent in `cycle`.
    pub fn offer(&mut self, cycle: u64, bytes: usize) -> Verdict {
        self.counts.offered += 1;
        let t = cycle as f64 * self.period_s;
        let active = self.config.from_s <= t && t < self.config.until_s;
        if !active || self.config.is_perfect() {
            self.counts.bytes += bytes as u64;
            return Verdict::Deliver { at: cycle };
        }
        let now = cycle as f64;
        if now < self.busy_until {
            self.counts.refused += 1;
            return Verdict::Busy;
        }
        let tx = self.transmission_cycles(bytes);
        self.busy_until = now + tx;
        self.counts.bytes += bytes as u64;
        if self.draw() < self.config.loss {
            self.counts.dropped += 1;
            return Verdict::Lost;
        }
        let at = cycle + (self.latency_cycles() + tx.floor()) as u64;
        if at > cycle {
            self.counts.delayed += 1;
        }
        Verdict::Deliver { at }
    }
}

/// Frames on their way through a delayed radio: released in the cycle they are due.
pub struct DelayLine<H, E> {
    queue: VecDeque<(u64, H, Vec<E>)>,
    spare: Vec<Vec<E>>,
}

impl<H: Copy, E: Copy> DelayLine<H, E> {
    /// Room for `frames` frames of `len` elements, allocated once.
    pub fn new(frames: usize, len: usize) -> Self {
        Self {
            queue: VecDeque::with_capacity(frames),
            spare: (0..frames).map(|_| Vec::with_capacity(len)).collect(),
        }
    }

    /// Keeps a copy of a frame until cycle `at`.
    pub fn hold(&mut self, at: u64, header: H, payload: &[E]) {
        let mut buf = self.spare.pop().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(payload);
        self.queue.push_back((at, header, buf));
    }

    /// The frame due by `cycle`, if one is: handed to `send`, then its buffer kept for reuse.
    pub fn release<R>(&mut self, cycle: u64, send: impl FnOnce(&H, &[E]) -> R) -> Option<R> {
        if self.queue.front().is_none_or(|(at, _, _)| *at > cycle) {
            return None;
        }
        let (_, h, buf) = self.queue.pop_front()?;
        let r = send(&h, &buf);
        self.spare.push(buf);
        Some(r)
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// The frames held, in order: when each is due, its header and payload.
    pub fn frames(&self) -> impl ExactSizeIterator<Item = (u64, &H, &[E])> {
        self.queue.iter().map(|(at, h, p)| (*at, h, p.as_slice()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radio(loss: f64, latency_ms: f64, bandwidth_kbps: f64) -> Radio {
        let config = RadioConfig {
            loss,
            latency_ms,
            bandwidth_kbps,
            ..Default::default()
        };
        Radio::new(config, 1.0, 42, 0, 1)
    }

    #[test]
    fn losses_come_at_their_rate_and_repeat_with_the_seed() {
        let mut a = radio(0.3, 0.0, 0.0);
        let verdicts: Vec<Verdict> = (0..10_000).map(|c| a.offer(c, 100)).collect();
        let lost = verdicts.iter().filter(|v| **v == Verdict::Lost).count();
        assert!((2_800..3_200).contains(&lost), "{lost} of 10000 lost");
        let mut b = radio(0.3, 0.0, 0.0);
        assert!((0..10_000).all(|c| b.offer(c, 100) == verdicts[c as usize]));
        assert_eq!(a.counts.dropped as usize, lost);
    }

    #[test]
    fn latency_delays_and_bandwidth_refuses_while_busy() {
        let mut r = radio(0.0, 2000.0, 0.0);
        assert_eq!(r.offer(5, 1000), Verdict::Deliver { at: 7 });
        // 10 kbps: 2500 bytes take 2 cycles of 1 s.
        let mut r = radio(0.0, 0.0, 10.0);
        assert_eq!(r.offer(0, 2500), Verdict::Deliver { at: 2 });
        assert_eq!(r.offer(1, 10), Verdict::Busy);
        assert!(matches!(r.offer(2, 10), Verdict::Deliver { .. }));
        assert_eq!(r.counts.refused, 1);
        // Outside its window a radio is perfect.
        let config = RadioConfig {
            loss: 0.99,
            from_s: 10.0,
            until_s: 20.0,
            ..Default::default()
        };
        let mut w = Radio::new(config, 1.0, 1, 0, 1);
        assert_eq!(w.offer(25, 10), Verdict::Deliver { at: 25 });
    }

    #[test]
    fn a_delay_line_releases_in_order_and_reuses_its_buffers() {
        let mut d: DelayLine<u32, f32> = DelayLine::new(2, 4);
        d.hold(3, 1, &[1.0, 2.0]);
        d.hold(4, 2, &[3.0]);
        assert_eq!(d.release(2, |h, _| *h), None);
        assert_eq!(d.release(3, |h, p| (*h, p.len())), Some((1, 2)));
        assert_eq!(d.release(9, |h, p| (*h, p[0])), Some((2, 3.0)));
        assert!(d.is_empty());
    }
}
