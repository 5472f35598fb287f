//! A participant's state kept across a crash: written every cycle to a temporary file and renamed
//! over the last one, so that whatever kills the process, the file under the final name is whole
//! (a crash of the process keeps what the kernel was given; only a power loss needs an fsync,
//! which costs milliseconds a cycle and is not done). A header with the cycle, the length and a
//! CRC-32 lets a reader refuse a file that is not one, or damaged.
//!
//! The state is a sequence of values: serde types in postcard's compact form, and slices of
//! plain old data as their bytes; they are read back in the order written.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

const MAGIC: &[u8; 8] = b"ASNCKPT1";
const HEADER: usize = 8 + 8 + 8 + 4;

/// A checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be written, renamed or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The file is not a whole checkpoint.
    #[error("{path}: {why}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        why: &'static str,
    },
    /// A value could not be written or read back.
    #[error("a value of the checkpoint: {0}")]
    Value(#[from] postcard::Error),
    /// Plain data came back with a length that is no whole number of its elements.
    #[error("plain data of {0} bytes does not divide into its elements")]
    Pod(usize),
    /// A value read back is not what its owner expected.
    #[error("the checkpoint does not fit: {0}")]
    Mismatch(&'static str),
}

/// Writes one participant's checkpoints to `<dir>/<name>.ckpt`. The buffer is kept from cycle to
/// cycle: once it has grown to the state's size, writing allocates nothing.
pub struct Checkpoint {
    path: PathBuf,
    tmp: PathBuf,
    buf: Vec<u8>,
    /// Checkpoints written.
    pub written: u64,
}

impl Checkpoint {
    /// Checkpoints of `name` in `dir` (made if missing).
    pub fn new(dir: &Path, name: &str) -> Result<Self, CheckpointError> {
        std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: path_of(dir, name),
            tmp: dir.join(format!(".{name}.ckpt.tmp")),
            buf: Vec::new(),
            written: 0,
        })
    }

    /// The file the checkpoints go to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Starts the checkpoint of `cycle`.
    pub fn begin(&mut self, cycle: u64) {
        self.buf.clear();
        self.buf.extend_from_slice(MAGIC);
        self.buf.extend_from_slice(&cycle.to_le_bytes());
        self.buf.extend_from_slice(&[0; HEADER - 16]);
    }

    /// Appends a value.
    pub fn put<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), CheckpointError> {
        postcard::to_io(v, &mut self.buf)?;
        Ok(())
    }

    /// Appends a slice of plain old data as its bytes.
    pub fn put_pod<T: bytemuck::Pod>(&mut self, v: &[T]) {
        let bytes: &[u8] = bytemuck::cast_slice(v);
        self.buf.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
        self.buf.extend_from_slice(bytes);
    }

    /// Seals the checkpoint and puts it in place of the last.
    pub fn commit(&mut self) -> Result<(), CheckpointError> {
        let body = (self.buf.len() - HEADER) as u64;
        let crc = crc32fast::hash(&self.buf[HEADER..]);
        self.buf[16..24].copy_from_slice(&body.to_le_bytes());
        self.buf[24..28].copy_from_slice(&crc.to_le_bytes());
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| CheckpointError::Io { path, source }
        };
        let mut f = std::fs::File::create(&self.tmp).map_err(io(&self.tmp))?;
        f.write_all(&self.buf).map_err(io(&self.tmp))?;
        drop(f);
        std::fs::rename(&self.tmp, &self.path).map_err(io(&self.path))?;
        self.written += 1;
        Ok(())
    }
}

fn path_of(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.ckpt"))
}

/// A checkpoint read back: its cycle, and its values to take in the order they were put.
pub struct Saved {
    /// The cycle it was written in.
    pub cycle: u64,
    bytes: Vec<u8>,
    at: usize,
}

impl Saved {
    /// The last checkpoint of `name` in `dir`; None when there is none.
    pub fn load(dir: &Path, name: &str) -> Result<Option<Self>, CheckpointError> {
        let path = path_of(dir, name);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(CheckpointError::Io { path, source }),
        };
        let damaged = |why| CheckpointError::Damaged {
            path: path.clone(),
            why,
        };
        if bytes.len() < HEADER || &bytes[..8] != MAGIC {
            return Err(damaged("not a checkpoint"));
        }
        let word = |r: std::ops::Range<usize>| {
            let mut w = [0u8; 8];
            w[..r.len()].copy_from_slice(&bytes[r]);
            u64::from_le_bytes(w)
        };
        let (cycle, body, crc) = (word(8..16), word(16..24), word(24..28) as u32);
        if body != (bytes.len() - HEADER) as u64 {
            return Err(damaged("its length is not the one written"));
        }
        if crc32fast::hash(&bytes[HEADER..]) != crc {
            return Err(damaged("its checksum is wrong"));
        }
        Ok(Some(Self {
            cycle,
            bytes,
            at: HEADER,
        }))
    }

    /// The next value.
    pub fn take<T: DeserializeOwned>(&mut self) -> Result<T, CheckpointError> {
        let (v, rest) = postcard::take_from_bytes(&self.bytes[self.at..])?;
        self.at = self.bytes.len() - rest.len();
        Ok(v)
    }

    /// The next slice of plain old data.
    pub fn take_pod<T: bytemuck::Pod>(&mut self) -> Result<Vec<T>, CheckpointError> {
        let n: u64 = {
            let end = self.at + 8;
            let w = self.bytes.get(self.at..end).ok_or(CheckpointError::Pod(0))?;
            let mut a = [0u8; 8];
            a.copy_from_slice(w);
            u64::from_le_bytes(a)
        };
        let start = self.at + 8;
        let end = usize::try_from(n)
            .ok()
            .and_then(|n| start.checked_add(n))
            .filter(|&e| e <= self.bytes.len())
            .ok_or(CheckpointError::Pod(n as usize))?;
        let bytes = &self.bytes[start..end];
        if !bytes.len().is_multiple_of(std::mem::size_of::<T>().max(1)) {
            return Err(CheckpointError::Pod(bytes.len()));
        }
        self.at = end;
        Ok(bytemuck::pod_collect_to_vec(bytes))
    }

    /// The next slice of plain old data, which must hold exactly one value.
    pub fn take_one<T: bytemuck::Pod>(&mut self) -> Result<T, CheckpointError> {
        let v = self.take_pod::<T>()?;
        match v.as_slice() {
            [one] => Ok(*one),
            _ => Err(CheckpointError::Mismatch("one value was expected")),
        }
    }

    /// Whether every value was taken.
    pub fn is_done(&self) -> bool {
        self.at == self.bytes.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_come_back_in_order_and_damage_is_refused() {
        let dir = std::env::temp_dir().join(format!("asn-ckpt-{}", std::process::id()));
        let mut c = Checkpoint::new(&dir, "n").expect("dir");
        for cycle in [3u64, 4] {
            c.begin(cycle);
            c.put(&(cycle, "text", Some(2.5f64))).expect("put");
            c.put_pod(&[1.0f32, 2.0, cycle as f32]);
            c.commit().expect("commit");
        }
        let mut s = Saved::load(&dir, "n").expect("read").expect("there");
        assert_eq!(s.cycle, 4);
        let v: (u64, String, Option<f64>) = s.take().expect("value");
        assert_eq!(v, (4, "text".to_string(), Some(2.5)));
        assert_eq!(s.take_pod::<f32>().expect("pod"), vec![1.0, 2.0, 4.0]);
        assert!(s.is_done());
        assert!(Saved::load(&dir, "other").expect("no file").is_none());
        // One byte flipped, or the file cut short: refused.
        let path = c.path().to_path_buf();
        let mut bytes = std::fs::read(&path).expect("read");
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).expect("write");
        assert!(matches!(Saved::load(&dir, "n"), Err(CheckpointError::Damaged { .. })));
        std::fs::write(&path, &bytes[..bytes.len() - 3]).expect("write");
        assert!(matches!(Saved::load(&dir, "n"), Err(CheckpointError::Damaged { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
