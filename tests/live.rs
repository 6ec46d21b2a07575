//! The live view as a viewer sees it: a plain WebSocket client speaking Foxglove's protocol
//! (`foxglove.sdk.v1`) subscribes to every channel of `fowm record policy --live` while it
//! records on the sim rig, and each image, state, action and pose message it receives must be
//! byte for byte what the episode file holds on that topic at that log time.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read};
use std::net::TcpStream;
use std::process::Stdio;
use std::time::{Duration, Instant};

use prost::Message as _;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

use fowm_record::episode::schema::CompressedImage;

use crate::common::fowm;

/// Every (topic, log time) → message bytes in the episode files under `dir`.
fn file_messages(dir: &std::path::Path) -> HashMap<(String, u64), Vec<u8>> {
    let mut out = HashMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("mcap") {
            continue;
        }
        let bytes = std::fs::read(&path).unwrap();
        let mut topics = HashMap::new();
        for rec in fowm_record::episode::records(&path, &bytes).unwrap() {
            match rec.unwrap() {
                mcap::records::Record::Channel(c) => {
                    topics.insert(c.id, c.topic.clone());
                }
                mcap::records::Record::Message { header, data } => {
                    out.insert(
                        (topics[&header.channel_id].clone(), header.log_time),
                        data.to_vec(),
                    );
                }
                _ => {}
            }
        }
    }
    out
}

fn subscribe(
    ws: &mut WebSocket<TcpStream>,
    channels: &serde_json::Value,
    subs: &mut HashMap<u32, String>,
) {
    let mut list = Vec::new();
    for c in channels.as_array().unwrap() {
        let id = c["id"].as_u64().unwrap() as u32;
        if subs.values().any(|t| t == c["topic"].as_str().unwrap()) {
            continue;
        }
        let sub = subs.len() as u32 + 1;
        subs.insert(sub, c["topic"].as_str().unwrap().to_string());
        list.push(serde_json::json!({"id": sub, "channelId": id}));
    }
    if !list.is_empty() {
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": list});
        ws.send(Message::text(msg.to_string())).unwrap();
    }
}

#[test]
fn a_live_viewer_receives_what_the_episode_file_holds() {
    let home = tempfile::tempdir().unwrap();
    let mut child = fowm(home.path())
        .args([
            "record",
            "policy",
            "--task",
            "reach",
            "--size",
            "64",
            "--episodes",
            "2",
        ])
        .args([
            "--max-steps",
            "20",
            "--time-scale",
            "1",
            "--no-end-on-success",
        ])
        .args(["--live", "127.0.0.1:0"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut addr = None;
    let mut seen = String::new();
    for _ in 0..50 {
        let mut line = String::new();
        if err.read_line(&mut line).unwrap() == 0 {
            break;
        }
        seen.push_str(&line);
        if let Some(a) = line
            .split_whitespace()
            .find_map(|w| w.strip_prefix("ws://"))
        {
            addr = Some(a.to_string());
            break;
        }
    }
    let addr = addr.unwrap_or_else(|| panic!("no live address in: {seen}"));
    std::thread::spawn(move || {
        let mut sink = String::new();
        let _ = err.read_to_string(&mut sink);
    });

    let mut req = format!("ws://{addr}").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let stream = TcpStream::connect(&addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let (mut ws, resp) = tungstenite::client(req, stream).unwrap();
    assert_eq!(
        resp.headers()
            .get("sec-websocket-protocol")
            .and_then(|v| v.to_str().ok()),
        Some("foxglove.sdk.v1")
    );

    let mut subs: HashMap<u32, String> = HashMap::new();
    let mut received: Vec<(String, u64, Vec<u8>)> = Vec::new();
    let mut schemas: HashMap<String, String> = HashMap::new();
    let mut texts: Vec<String> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(120);
    while Instant::now() < deadline {
        match ws.read() {
            Ok(Message::Text(t)) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                texts.push(v.to_string().chars().take(300).collect::<String>());
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().unwrap() {
                        schemas.insert(
                            c["topic"].as_str().unwrap().into(),
                            c["schemaName"].as_str().unwrap_or("").into(),
                        );
                    }
                    subscribe(&mut ws, &v["channels"], &mut subs);
                }
            }
            Ok(Message::Binary(b)) => {
                assert_eq!(b[0], 1, "a message-data frame");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
                received.push((subs[&sub].clone(), log_time, b[13..].to_vec()));
            }
            Ok(_) => {}
            Err(_) => {
                // A read timeout, or the server gone with the recorder: stop once it has exited.
                if child.try_wait().unwrap().is_some() {
                    break;
                }
            }
        }
    }
    let status = child.wait().unwrap();
    assert!(status.success(), "the recorder failed");

    assert_eq!(
        schemas.get("/front/image").map(String::as_str),
        Some("foxglove.CompressedImage")
    );
    assert_eq!(
        schemas.get("/tf").map(String::as_str),
        Some("foxglove.FrameTransform")
    );
    let files = file_messages(&home.path().join("episodes"));
    let mut counts: HashMap<&str, usize> = HashMap::new();
    for (topic, t, data) in &received {
        let held = files.get(&(topic.clone(), *t)).unwrap_or_else(|| {
            panic!("{topic} at {t} was published but is not in any episode file")
        });
        assert_eq!(held, data, "{topic} at {t} differs from the file");
        *counts.entry(topic.as_str()).or_default() += 1;
        match topic.as_str() {
            "/front/image" => {
                let img = CompressedImage::decode(&data[..]).unwrap();
                assert_eq!(img.format, "jpeg");
                assert_eq!(&img.data[..2], &[0xFF, 0xD8]);
            }
            "/robot/action" => {
                let v: serde_json::Value = serde_json::from_slice(data).unwrap();
                assert!(
                    v["step"].is_u64() && v["action"].as_array().unwrap().len() == 2,
                    "{v}"
                );
            }
            "/robot/state" => {
                let v: serde_json::Value = serde_json::from_slice(data).unwrap();
                assert_eq!(v["pose"].as_array().unwrap().len(), 6);
            }
            "/tf" => {
                let v: serde_json::Value = serde_json::from_slice(data).unwrap();
                assert_eq!(v["child_frame_id"], "tcp");
                let q = &v["rotation"];
                let n: f64 = ["x", "y", "z", "w"]
                    .iter()
                    .map(|k| q[k].as_f64().unwrap().powi(2))
                    .sum();
                assert!((n - 1.0).abs() < 1e-6, "a unit quaternion");
            }
            _ => {}
        }
    }
    for topic in ["/front/image", "/robot/action", "/robot/state", "/tf"] {
        assert!(counts.get(topic).copied().unwrap_or(0) >= 5, "too few {topic} messages: {counts:?}; advertised {schemas:?}; subscribed {subs:?}; {texts:#?}");
    }
}
