//! The simulator's ground truth joins a finished recording: `/truth/<body>`, where each robot and the
//! person really were, as `foxglove.PoseInFrame` in protobuf like the rest of `run.mcap` (see
//! `view.rs`, which writes it during the run).

use std::collections::BTreeMap;
use std::path::Path;

use foxglove::Encode;
use foxglove::messages::PoseInFrame;

use crate::MonitorError;
use crate::view::{nanos_at, pose, stamp_of};

/// A recording that does not read to its end (its writer was killed).
#[derive(Debug, thiserror::Error)]
#[error("not a finished recording, left as it is ({0})")]
struct NotFinished(mcap::McapError);

/// A ground-truth row that does not parse.
#[derive(Debug, thiserror::Error)]
#[error("line {0}: expected t_s,body,x_m,y_m,heading_rad,detectable")]
struct BadTruthLine(usize);

/// Chunked and indexed like the SDK's own writer; no compression (lz4 and zstd bring C code).
fn writer(path: &Path) -> Result<mcap::Writer<std::io::BufWriter<std::fs::File>>, MonitorError> {
    let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| MonitorError::recording(path, e))?);
    mcap::WriteOptions::new()
        .compression(None)
        .library("asn")
        .create(file)
        .map_err(|e| MonitorError::recording(path, e))
}

/// Where the person really was at `t_s`, from the simulator's ground truth, for the pictures (the
/// simulator writes a tick's rows before it sends the tick, so the monitor finds them there). None
/// when there is no person, or no such row yet. Times are written to 0.1 s.
pub fn person_at(truth_csv: &Path, t_s: f64) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(truth_csv).ok()?;
    text.lines().rev().find_map(|line| match truth_row(line) {
        Some((t, "person", x, y, _)) if (t - t_s).abs() < 0.05 => Some((x, y)),
        _ => None,
    })
}

/// A row of `ground_truth.csv`: t_s, body, x_m, y_m, heading_rad (the header and bad rows: None).
fn truth_row(line: &str) -> Option<(f64, &str, f64, f64, f64)> {
    let mut f = line.split(',');
    let num = |f: &mut std::str::Split<'_, char>| f.next().and_then(|v| v.parse::<f64>().ok());
    let t = num(&mut f)?;
    let body = f.next()?;
    Some((t, body, num(&mut f)?, num(&mut f)?, num(&mut f)?))
}

/// Adds the simulator's ground truth (`/truth/<body>`: where each robot and the person really were)
/// to a finished recording. The nodes never see ground truth, so it joins the recording only after
/// the run: all messages are rewritten in time order into a temporary file, which replaces the
/// recording only once complete. Returns the number of ground-truth messages added.
pub fn add_ground_truth(recording: &Path, truth_csv: &Path) -> Result<usize, MonitorError> {
    let bytes = std::fs::read(recording).map_err(|e| MonitorError::recording(recording, e))?;
    let mut messages = mcap::MessageStream::new(&bytes)
        .and_then(|s| s.collect::<Result<Vec<_>, _>>())
        .map_err(|e| MonitorError::recording(recording, NotFinished(e)))?;
    let Some(pose_schema) = messages
        .iter()
        .filter_map(|m| m.channel.schema.clone())
        .find(|s| s.name == "foxglove.PoseInFrame")
    else {
        return Ok(0);
    };
    let encoding = PoseInFrame::get_message_encoding();
    // The run's t = 0 on the wall clock: its first cycle's messages are the earliest.
    let epoch = messages.iter().map(|m| m.log_time).min().unwrap_or(0);
    let text = std::fs::read_to_string(truth_csv).map_err(|e| MonitorError::recording(truth_csv, e))?;
    let mut next_id = messages.iter().map(|m| m.channel.id).max().unwrap_or(0) + 1;
    let mut channels: BTreeMap<String, std::sync::Arc<mcap::Channel>> = BTreeMap::new();
    let mut added = 0;
    for (n, line) in text.lines().enumerate().skip(1) {
        let Some((t_s, body, x, y, h)) = truth_row(line) else {
            return Err(MonitorError::recording(truth_csv, BadTruthLine(n + 1)));
        };
        let channel = channels.entry(body.to_string()).or_insert_with(|| {
            next_id += 1;
            std::sync::Arc::new(mcap::Channel {
                id: next_id - 1,
                topic: format!("/truth/{body}"),
                schema: Some(pose_schema.clone()),
                message_encoding: encoding.clone(),
                metadata: BTreeMap::new(),
            })
        });
        let msg = PoseInFrame {
            timestamp: Some(stamp_of(nanos_at(epoch, t_s))),
            frame_id: "map".into(),
            pose: Some(pose(x, y, 0.0, h)),
        };
        let mut data = Vec::with_capacity(msg.encoded_len().unwrap_or(64));
        msg.encode(&mut data)
            .map_err(|e| MonitorError::Recording(Box::new(e)))?;
        let time = nanos_at(epoch, t_s);
        messages.push(mcap::Message {
            channel: channel.clone(),
            sequence: 0,
            log_time: time,
            publish_time: time,
            data: std::borrow::Cow::Owned(data),
        });
        added += 1;
    }
    messages.sort_by_key(|m| m.log_time);
    let tmp = recording.with_extension("mcap.part");
    let written = writer(&tmp).and_then(|mut w| {
        // A chunk per cycle, as the run wrote it.
        let mut chunk_time = None;
        for m in &messages {
            if chunk_time.is_some_and(|t| t != m.log_time) {
                w.flush().map_err(|e| MonitorError::recording(&tmp, e))?;
            }
            chunk_time = Some(m.log_time);
            w.write(m).map_err(|e| MonitorError::recording(&tmp, e))?;
        }
        w.finish().map_err(|e| MonitorError::recording(&tmp, e))?;
        drop(w);
        std::fs::rename(&tmp, recording).map_err(|e| MonitorError::recording(recording, e))
    });
    if written.is_err() {
        // The recording itself is untouched; only the half-written copy goes.
        let _ = std::fs::remove_file(&tmp);
    }
    written.map(|()| added)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_person_is_found_at_its_time_and_only_there() {
        let dir = std::env::temp_dir().join(format!("asn-truth-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let csv = dir.join("ground_truth.csv");
        let rows = "t_s,body,x_m,y_m,heading_rad,detectable\n\
                    0.0,hornet,1.0,1.0,0.0,0\n0.0,person,4.0,5.0,0.0,0\n\
                    1.0,hornet,1.1,1.0,0.0,0\n1.0,person,4.2,5.1,0.0,1\n";
        std::fs::write(&csv, rows).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(person_at(&csv, 1.0), Some((4.2, 5.1)));
        assert_eq!(person_at(&csv, 0.0), Some((4.0, 5.0)));
        assert_eq!(person_at(&csv, 2.0), None, "a time not written yet");
        assert_eq!(person_at(&dir.join("none.csv"), 0.0), None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
