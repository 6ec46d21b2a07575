//! A contact sheet of an episode, for people who would rather look than read: up to `n` moments
//! evenly spread over the episode, each camera's frame at that moment side by side, and under
//! each moment a bar coloured by the reward level (grey 0, amber partial, green success) with the
//! time since the start and the reward written in a small built-in pixel font.

use std::collections::BTreeMap;
use std::path::Path;

use prost::Message;

use crate::episode::schema::CompressedImage;
use crate::episode::{read_mcap, records, EpisodeError};
use fowm_camera::frame::MAX_SIDE;
use fowm_sim::render::{write_png, Image};

/// 3×5 glyphs, one row per 3 bits, top row first.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        's' => [3, 4, 2, 1, 6],
        'r' => [0, 6, 5, 4, 4],
        '=' => [0, 7, 0, 7, 0],
        _ => [0, 0, 0, 0, 0],
    }
}

fn text(img: &mut Image, x0: usize, y0: usize, s: &str, scale: usize) {
    for (i, c) in s.chars().enumerate() {
        let g = glyph(c);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let x = x0 + (i * 4 + col) * scale + dx;
                        let y = y0 + row * scale + dy;
                        if x < img.width && y < img.height {
                            let p = (y * img.width + x) * 3;
                            img.rgb[p..p + 3].copy_from_slice(&[0, 0, 0]);
                        }
                    }
                }
            }
        }
    }
}

/// Writes the sheet of the episode in `path` to `out`; returns how many moments it shows.
pub fn write_sheet(path: &Path, out: &Path, n: usize) -> Result<usize, EpisodeError> {
    let bytes = read_mcap(path)?;
    let reader = records(path, &bytes)?;
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    // log_time -> camera -> jpeg; log_time -> (reward, success)
    let mut frames: BTreeMap<u64, BTreeMap<String, Vec<u8>>> = BTreeMap::new();
    let mut rewards: BTreeMap<u64, (f64, bool)> = BTreeMap::new();
    for rec in reader {
        let Ok(rec) = rec else { break };
        use mcap::records::Record;
        match rec {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => {
                let Some(topic) = topics.get(&header.channel_id) else {
                    continue;
                };
                if let Some(cam) = topic
                    .strip_prefix('/')
                    .and_then(|t| t.strip_suffix("/image"))
                {
                    if let Ok(m) = CompressedImage::decode(&data[..]) {
                        frames
                            .entry(header.log_time)
                            .or_default()
                            .insert(cam.to_string(), m.data);
                    }
                } else if topic == "/detection" {
                    if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&data) {
                        rewards.insert(
                            header.log_time,
                            (
                                v["reward"].as_f64().unwrap_or(0.0),
                                v["success"].as_bool().unwrap_or(false),
                            ),
                        );
                    }
                }
            }
            _ => {}
        }
    }
    let times: Vec<u64> = frames.keys().copied().collect();
    if times.is_empty() {
        return Err(EpisodeError::NoMetadata {
            path: path.to_path_buf(),
            why: "no camera frames to show".into(),
        });
    }
    let t0 = times[0];
    let picks: Vec<u64> = if times.len() <= n {
        times.clone()
    } else {
        (0..n)
            .map(|i| times[i * (times.len() - 1) / (n - 1).max(1)])
            .collect()
    };
    let mut tiles = Vec::new();
    for t in &picks {
        let mut views = Vec::new();
        for jpeg in frames[t].values() {
            let mut d = jpeg_decoder::Decoder::new(&jpeg[..]);
            // A damaged header must not make the decoder allocate what it claims.
            d.set_max_decoding_buffer_size(MAX_SIDE * MAX_SIDE * 3);
            let px = d.decode().map_err(|e| EpisodeError::Encode {
                path: path.to_path_buf(),
                camera: "sheet".into(),
                why: format!("a frame does not decode: {e}"),
            })?;
            let info = d.info().expect("decoded");
            views.push(Image {
                width: info.width as usize,
                height: info.height as usize,
                rgb: px,
            });
        }
        // Cameras side by side, then a caption bar.
        let w: usize = views.iter().map(|v| v.width).sum();
        let h = views.iter().map(|v| v.height).max().unwrap_or(0);
        let bar = 22;
        let mut tile = Image {
            width: w,
            height: h + bar,
            rgb: vec![255; w * (h + bar) * 3],
        };
        let mut x0 = 0;
        for v in &views {
            for y in 0..v.height {
                let src = &v.rgb[y * v.width * 3..(y + 1) * v.width * 3];
                let dst = (y * w + x0) * 3;
                tile.rgb[dst..dst + v.width * 3].copy_from_slice(src);
            }
            x0 += v.width;
        }
        let (reward, success) = rewards.get(t).copied().unwrap_or((0.0, false));
        let colour = if success {
            [90, 200, 90]
        } else if reward > 0.0 {
            [240, 190, 60]
        } else {
            [200, 200, 200]
        };
        for y in h..h + bar {
            for x in 0..w {
                tile.rgb[(y * w + x) * 3..][..3].copy_from_slice(&colour);
            }
        }
        let secs = (*t - t0) as f64 / 1e9;
        text(&mut tile, 4, h + 6, &format!("{secs:.1}s r={reward:.1}"), 2);
        tiles.push(tile);
    }
    // Rows of up to four moments.
    let per_row = 4.min(tiles.len());
    let (tw, th) = (tiles[0].width, tiles[0].height);
    let rows = tiles.len().div_ceil(per_row);
    let mut sheet = Image {
        width: tw * per_row,
        height: th * rows,
        rgb: vec![255; tw * per_row * th * rows * 3],
    };
    for (i, tile) in tiles.iter().enumerate() {
        let (cx, cy) = ((i % per_row) * tw, (i / per_row) * th);
        for y in 0..tile.height.min(th) {
            let w = tile.width.min(tw);
            let src = &tile.rgb[y * tile.width * 3..(y * tile.width + w) * 3];
            let dst = ((cy + y) * sheet.width + cx) * 3;
            sheet.rgb[dst..dst + w * 3].copy_from_slice(src);
        }
    }
    write_png(out, &[sheet]).map_err(|source| EpisodeError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    Ok(picks.len())
}
