//! `asn run --live` serves the run over Foxglove's WebSocket protocol: a client that subscribes to an
//! advertised channel receives its messages while the run goes on. The protocol is
//! `foxglove.websocket.v1`; the SDK's server names it `foxglove.sdk.v1` in the handshake (the same
//! messages, renamed), so a client offers both, as Foxglove and Lichtblick do.

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::Stdio;
use std::time::{Duration, Instant};

use foxglove::Decode;
use foxglove::messages::PoseInFrame;
use serde_json::{Value, json};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

mod common;
use common::{asn, assert_no_children_left, out_dir, wait_or_kill};

#[test]
fn a_client_subscribes_to_a_live_run_and_receives_its_poses() {
    let dir = out_dir("live");
    let mut child = asn()
        .args(["run", "configs/acfr.toml", "--live-addr", "127.0.0.1:0", "--pace", "10"])
        .args(["--duration", "40", "--out"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let stdout = child.stdout.take().unwrap_or_else(|| panic!("no stdout"));
    let mut lines = BufReader::new(stdout).lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find(|l| l.contains("live view on "))
        .unwrap_or_else(|| panic!("the run never said where its live view is"));
    // On loopback, and it says so.
    assert!(url.contains("only this machine can connect"), "{url}");
    let url = url
        .split_once("live view on ")
        .map(|(_, u)| u.trim().to_string())
        .unwrap_or_default();
    // The rest of the output is drained, so the run never blocks on a full pipe.
    let drain = std::thread::spawn(move || lines.map_while(Result::ok).count());

    let addr = url.trim_start_matches("ws://");
    let stream = TcpStream::connect(addr).unwrap_or_else(|e| panic!("{addr}: {e}"));
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut request = url.as_str().into_client_request().unwrap_or_else(|e| panic!("{e}"));
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1, foxglove.sdk.v1"
            .parse()
            .unwrap_or_else(|e| panic!("{e:?}")),
    );
    let (mut ws, response) = tungstenite::client(request, stream).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok()),
        Some("foxglove.sdk.v1")
    );

    let t0 = Instant::now();
    let mut server_info = false;
    let mut pose_channel = None;
    let mut poses = Vec::new();
    while poses.len() < 3 && t0.elapsed() < Duration::from_secs(30) {
        match ws.read().unwrap_or_else(|e| panic!("{e}")) {
            Message::Text(text) => {
                // Untyped: the Foxglove WebSocket protocol's messages, no report of asn's.
                let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"));
                match v["op"].as_str() {
                    Some("serverInfo") => server_info = true,
                    Some("advertise") => {
                        let channels = v["channels"].as_array().cloned().unwrap_or_default();
                        let found = channels.iter().find(|c| c["topic"] == "/hornet/pose");
                        if let (None, Some(c)) = (pose_channel, found) {
                            assert_eq!(c["encoding"], "protobuf");
                            assert_eq!(c["schemaName"], "foxglove.PoseInFrame");
                            let id = c["id"].as_u64().unwrap_or_else(|| panic!("{c}"));
                            let subscribe =
                                json!({ "op": "subscribe", "subscriptions": [{ "id": 7, "channelId": id }] });
                            ws.send(Message::text(subscribe.to_string()))
                                .unwrap_or_else(|e| panic!("{e}"));
                            pose_channel = Some(id);
                        }
                    }
                    _ => {}
                }
            }
            // Opcode 1 (message data): subscription id u32, log time u64, the message.
            Message::Binary(data) if data.first() == Some(&1) && data.len() > 13 => {
                let sub = u32::from_le_bytes([data[1], data[2], data[3], data[4]]);
                assert_eq!(sub, 7);
                let mut t = [0u8; 8];
                t.copy_from_slice(&data[5..13]);
                let pose = PoseInFrame::decode(&data[13..]).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(pose.frame_id, "map");
                poses.push(u64::from_le_bytes(t));
            }
            _ => {}
        }
    }
    assert!(server_info, "no serverInfo");
    assert!(pose_channel.is_some(), "/hornet/pose was not advertised");
    assert!(poses.len() >= 3, "{} poses in 30 s", poses.len());
    // Live, in simulated time: one cycle apart, in order.
    assert!(poses.windows(2).all(|w| w[1] == w[0] + 1_000_000_000), "{poses:?}");
    let _ = ws.close(None);
    let status = wait_or_kill(&mut child, Duration::from_secs(60));
    let _ = drain.join();
    assert!(status.success(), "{status}");
    assert_no_children_left(&dir);
}
