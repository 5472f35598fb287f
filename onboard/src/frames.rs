//! Link frames: what a channel message looks like on the wire (a `LinkHeader`, and for a grid its
//! cells, raw or log-quantised), and the checks a received frame passes before it is used.

use asn_search::codec::{Codec, CodecError};
use asn_search::grid::DensityGrid;
use asn_search::link::{Kind, Message};
use asn_world::GridGeometry;
use asn_world::msg::{LinkHeader, frame};
use asn_world::scenario::Encoding;

use crate::checks::check_grid_cells;
use crate::security::Refusal;

/// A grid older than this many cycles is refused: predicting it to now would take too long.
pub const MAX_GRID_AGE_CYCLES: u64 = 10_000;

/// The header of a frame sent by `sender` in `cycle`, without a message.
pub fn empty(sender: u32, cycle: u64) -> LinkHeader {
    LinkHeader {
        sender,
        kind: frame::EMPTY,
        cycle,
        grid_cycle: cycle,
        ..Default::default()
    }
}

/// The header of message `m` sent in `cycle`; for a grid, of `grid` as it was in `grid_cycle`.
pub fn header(
    sender: u32,
    m: Message,
    cycle: u64,
    grid: Option<(&DensityGrid, u64)>,
    encoding: Encoding,
) -> LinkHeader {
    let mut h = empty(sender, cycle);
    h.number = m.number;
    h.kind = match m.kind {
        Kind::Pass => frame::PASS,
        Kind::Grid => frame::GRID,
    };
    if let Some((g, grid_cycle)) = grid {
        let geom = g.geom;
        h.grid_cycle = grid_cycle;
        h.width = geom.width as u32;
        h.height = geom.height as u32;
        h.resolution_m = geom.resolution_m as f32;
        h.origin_m = [geom.origin_m[0] as f32, geom.origin_m[1] as f32];
        h.volume = g.volume();
        h.encoding = match encoding {
            Encoding::Raw => frame::RAW,
            Encoding::Quantised => frame::QUANTISED,
        };
    }
    h
}

/// Bytes packed four to an f32 word (bit patterns, never read as numbers), the last one padded.
pub fn pack(bytes: &[u8], words: &mut Vec<f32>) {
    words.clear();
    words.extend(bytes.chunks(4).map(|c| {
        let mut w = [0u8; 4];
        w[..c.len()].copy_from_slice(c);
        f32::from_bits(u32::from_le_bytes(w))
    }));
}

/// The first `len` bytes of packed words.
pub fn unpack(words: &[f32], len: usize, bytes: &mut Vec<u8>) {
    bytes.clear();
    bytes.extend(words.iter().flat_map(|w| w.to_bits().to_le_bytes()));
    bytes.truncate(len);
}

/// What a checked frame holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Content {
    /// Nothing: the frame marks the cycle only.
    Empty,
    /// A message of the channel protocol; for a grid, its cells follow.
    Message(Message),
}

/// A received frame's header (and its payload's length) against the link and the receiver's grid.
pub fn check(
    h: &LinkHeader,
    payload_len: usize,
    geom: &GridGeometry,
    peer: u32,
    cycle: u64,
) -> Result<Content, (Refusal, &'static str)> {
    use Refusal::*;
    if h.sender != peer {
        return Err((WrongSender, "its sender is not the link's peer"));
    }
    if h.cycle > cycle {
        return Err((FromTheFuture, "its cycle is from the future"));
    }
    let kind = match h.kind {
        frame::EMPTY => return Ok(Content::Empty),
        frame::PASS => Kind::Pass,
        frame::GRID => Kind::Grid,
        _ => return Err((Malformed, "its kind is none of empty, pass and grid")),
    };
    let message = Message { number: h.number, kind };
    if kind == Kind::Pass {
        return Ok(Content::Message(message));
    }
    if h.width as usize != geom.width || h.height as usize != geom.height {
        return Err((BadGrid, "its width or height is not this node's grid's"));
    }
    if h.resolution_m != geom.resolution_m as f32 || h.origin_m != [geom.origin_m[0] as f32, geom.origin_m[1] as f32] {
        return Err((BadGrid, "its resolution or origin is not this node's grid's"));
    }
    if !(h.volume > 0.0 && h.volume <= 1.0 + 1e-9) {
        return Err((BadGrid, "its volume is not a probability in (0, 1]"));
    }
    if h.grid_cycle > h.cycle || cycle - h.grid_cycle > MAX_GRID_AGE_CYCLES {
        return Err((Malformed, "its grid is from after the frame, or too old to predict"));
    }
    match h.encoding {
        frame::RAW if payload_len == geom.len() => {}
        frame::RAW => return Err((BadGrid, "its number of cells is not this node's grid's")),
        frame::QUANTISED if h.bytes >= 4 && payload_len == (h.bytes as usize).div_ceil(4) => {}
        frame::QUANTISED => return Err((Malformed, "its encoded length does not match its payload")),
        _ => return Err((Malformed, "its encoding is neither raw nor quantised")),
    }
    Ok(Content::Message(message))
}

/// Turns a checked grid frame's payload into a grid, predicted by nobody yet: raw cells checked
/// and copied, quantised ones decoded.
pub struct Decoder {
    codec: Codec,
    bytes: Vec<u8>,
}

impl Decoder {
    pub fn new(cells: usize) -> Self {
        Self {
            codec: Codec::with_capacity(cells),
            bytes: Vec::with_capacity(4 + lz4_flex_bound(cells)),
        }
    }

    /// A quantised frame's grid, decoded into `into`.
    pub fn decode(&mut self, h: &LinkHeader, payload: &[f32], into: &mut DensityGrid) -> Result<(), &'static str> {
        unpack(payload, h.bytes as usize, &mut self.bytes);
        let geom = into.geom;
        self.codec
            .decode(&self.bytes, geom, h.volume, into)
            .map_err(|e| match e {
                CodecError::Short | CodecError::Corrupt => "its encoded grid does not decode",
                CodecError::Grid(_) => "its decoded grid is no pseudo-PDF",
            })
    }

    /// A raw frame's cells, checked (in place, before any use).
    pub fn check_raw(&self, payload: &[f32], cells: usize) -> Result<(), &'static str> {
        check_grid_cells(payload, cells)
    }
}

/// The most bytes an encoded grid of `cells` cells takes.
fn lz4_flex_bound(cells: usize) -> usize {
    // LZ4's worst case: the input, plus a byte per 255, plus a little.
    cells + cells / 255 + 16
}

#[cfg(test)]
mod tests {
    use super::*;

    const GEOM: GridGeometry = GridGeometry {
        width: 16,
        height: 14,
        resolution_m: 0.1,
        origin_m: [0.0, 0.0],
    };

    fn grid_frame() -> LinkHeader {
        let g = DensityGrid::from_weights(GEOM, vec![1.0; GEOM.len()]).unwrap_or_else(|e| panic!("{e}"));
        let m = Message {
            number: 3,
            kind: Kind::Grid,
        };
        header(2, m, 7, Some((&g, 6)), Encoding::Raw)
    }

    #[test]
    fn frames_must_match_the_link_and_the_grid() {
        let n = GEOM.len();
        assert!(matches!(check(&grid_frame(), n, &GEOM, 2, 8), Ok(Content::Message(_))));
        assert_eq!(check(&empty(2, 7), 0, &GEOM, 2, 8), Ok(Content::Empty));
        let bad = [
            LinkHeader {
                sender: 1,
                ..grid_frame()
            },
            LinkHeader {
                kind: 9,
                ..grid_frame()
            },
            LinkHeader {
                width: 17,
                ..grid_frame()
            },
            LinkHeader {
                origin_m: [0.0, 0.1],
                ..grid_frame()
            },
            LinkHeader {
                volume: f64::NAN,
                ..grid_frame()
            },
            LinkHeader {
                grid_cycle: 8,
                ..grid_frame()
            },
            LinkHeader {
                encoding: 5,
                ..grid_frame()
            },
            LinkHeader {
                cycle: 9,
                ..grid_frame()
            },
        ];
        for h in bad {
            assert!(check(&h, n, &GEOM, 2, 8).is_err(), "{h:?}");
        }
        assert!(check(&grid_frame(), n - 1, &GEOM, 2, 8).is_err());
        let q = LinkHeader {
            encoding: frame::QUANTISED,
            bytes: 10,
            ..grid_frame()
        };
        assert!(check(&q, 3, &GEOM, 2, 8).is_ok());
        assert!(check(&q, 4, &GEOM, 2, 8).is_err());
    }

    #[test]
    fn bytes_survive_packing_into_words() {
        let bytes: Vec<u8> = (0..=255u8).chain([0xff, 0x80, 0x7f]).collect();
        let (mut words, mut back) = (Vec::new(), Vec::new());
        pack(&bytes, &mut words);
        assert_eq!(words.len(), bytes.len().div_ceil(4));
        unpack(&words, bytes.len(), &mut back);
        assert_eq!(back, bytes);
    }
}
