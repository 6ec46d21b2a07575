//! An episode file as a timeline for people to look at: every camera frame (still JPEG, as
//! recorded) with its time, and the per-step signals (actions, proprioception, detections) and
//! events, each with its host time. Finished or not: a file cut short reads up to its last closed
//! chunk and says where it stopped. Viewers (the web application's episode page) index it by
//! control step: [`Timeline::frame_at`] gives the frame a camera showed when a step was taken.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use prost::Message;

use fowm_schemas::EpisodeMeta;

use crate::episode::reader::meta_of;
use crate::episode::schema::CompressedImage;
use crate::episode::{read_mcap, records, EpisodeError};

/// One camera's frames, in time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraFrames {
    /// The camera's name (its channel prefix).
    pub name: String,
    /// Host time of each frame, ns.
    pub times: Vec<u64>,
    /// Each frame's JPEG bytes, as recorded.
    pub jpegs: Vec<Vec<u8>>,
}

/// A vector signal logged once per control step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepSignal {
    /// Control step of each sample.
    pub steps: Vec<u64>,
    /// Host time of each sample, ns.
    pub times: Vec<u64>,
    /// The values of each sample.
    pub values: Vec<Vec<f64>>,
}

/// One episode event (start, end, abort, label).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Host time, ns.
    pub time: u64,
    /// The event's name.
    pub event: String,
    /// Its detail text.
    pub detail: String,
}

/// What an episode file holds, laid out in time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Timeline {
    /// The file.
    pub path: PathBuf,
    /// The episode metadata (the last record), if one was read.
    pub meta: Option<EpisodeMeta>,
    /// Each camera's frames, by camera name.
    pub cameras: Vec<CameraFrames>,
    /// The actions, one per control step.
    pub actions: StepSignal,
    /// Proprioception, one per observation.
    pub proprio: StepSignal,
    /// Detections: `[reward, success (0/1)]` per observation.
    pub detections: StepSignal,
    /// Events, in time order.
    pub events: Vec<Event>,
    /// Why reading stopped before the end, for a cut-off or damaged file.
    pub stopped: Option<String>,
}

fn push_step(sig: &mut StepSignal, time: u64, v: &serde_json::Value, values: Vec<f64>) {
    sig.steps
        .push(v["step"].as_u64().unwrap_or(sig.steps.len() as u64));
    sig.times.push(time);
    sig.values.push(values);
}

fn numbers(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

impl Timeline {
    /// Reads the episode file at `path`.
    pub fn read(path: &Path) -> Result<Self, EpisodeError> {
        let bytes = read_mcap(path)?;
        let mut t = Timeline {
            path: path.to_path_buf(),
            ..Default::default()
        };
        let mut topics: BTreeMap<u16, String> = BTreeMap::new();
        let mut cameras: BTreeMap<String, CameraFrames> = BTreeMap::new();
        for rec in records(path, &bytes)? {
            let rec = match rec {
                Ok(r) => r,
                Err(e) => {
                    t.stopped = Some(e.to_string());
                    break;
                }
            };
            use mcap::records::Record;
            match rec {
                Record::Channel(c) => {
                    topics.insert(c.id, c.topic.clone());
                }
                Record::Metadata(m) => match meta_of(path, &m) {
                    Ok(Some(meta)) => t.meta = Some(meta),
                    Ok(None) => {}
                    Err(e) => t.stopped = Some(e.to_string()),
                },
                Record::Message { header, data } => {
                    let Some(topic) = topics.get(&header.channel_id) else {
                        continue;
                    };
                    let time = header.log_time;
                    if let Some(cam) = topic
                        .strip_prefix('/')
                        .and_then(|s| s.strip_suffix("/image"))
                    {
                        if let Ok(img) = CompressedImage::decode(&data[..]) {
                            let c =
                                cameras
                                    .entry(cam.to_string())
                                    .or_insert_with(|| CameraFrames {
                                        name: cam.to_string(),
                                        ..Default::default()
                                    });
                            c.times.push(time);
                            c.jpegs.push(img.data);
                        }
                        continue;
                    }
                    let Ok(v) = serde_json::from_slice::<serde_json::Value>(&data) else {
                        continue;
                    };
                    match topic.as_str() {
                        "/robot/action" => {
                            let a = numbers(&v["action"]);
                            push_step(&mut t.actions, time, &v, a);
                        }
                        "/observation/proprio" => {
                            let s = numbers(&v["state"]);
                            push_step(&mut t.proprio, time, &v, s);
                        }
                        "/detection" => {
                            let r = v["reward"].as_f64().unwrap_or(f64::NAN);
                            let s = f64::from(u8::from(v["success"].as_bool().unwrap_or(false)));
                            push_step(&mut t.detections, time, &v, vec![r, s]);
                        }
                        "/events" => t.events.push(Event {
                            time,
                            event: v["event"].as_str().unwrap_or("").to_string(),
                            detail: v["detail"].as_str().unwrap_or("").to_string(),
                        }),
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        t.cameras = cameras.into_values().collect();
        Ok(t)
    }

    /// Frame `index` of camera `camera` in the episode file at `path` (the last one when the
    /// camera has fewer), or `None` when it has no frames. Reads only as far as that frame and
    /// decodes nothing else, so a catalog page's thumbnails do not each read a whole episode.
    pub fn read_frame(
        path: &Path,
        camera: &str,
        index: usize,
    ) -> Result<Option<Vec<u8>>, EpisodeError> {
        let bytes = read_mcap(path)?;
        let topic = format!("/{camera}/image");
        let mut channel = None;
        let mut last = None;
        let mut seen = 0;
        for rec in records(path, &bytes)? {
            // A file cut short still has the frames before the cut.
            let Ok(rec) = rec else { break };
            use mcap::records::Record;
            match rec {
                Record::Channel(c) if c.topic == topic => channel = Some(c.id),
                Record::Message { header, data } if Some(header.channel_id) == channel => {
                    last = Some(data.into_owned());
                    if seen == index {
                        break;
                    }
                    seen += 1;
                }
                _ => {}
            }
        }
        match last {
            Some(d) => CompressedImage::decode(&d[..])
                .map(|img| Some(img.data))
                .map_err(|e| EpisodeError::BadMessage {
                    path: path.to_path_buf(),
                    topic,
                    why: e.to_string(),
                }),
            None => Ok(None),
        }
    }

    /// Control steps the timeline is indexed by: the actions', or the observations' when no
    /// action was logged.
    pub fn steps(&self) -> usize {
        self.actions.times.len().max(self.proprio.times.len())
    }

    /// The host time of step `k`.
    pub fn step_time(&self, k: usize) -> Option<u64> {
        self.actions
            .times
            .get(k)
            .or_else(|| self.proprio.times.get(k))
            .copied()
    }

    /// The index of the frame camera `cam` had shown when step `k` was taken: the latest at or
    /// before the step's time (the first frame for a step before any frame).
    pub fn frame_at(&self, cam: usize, k: usize) -> Option<usize> {
        let c = self.cameras.get(cam)?;
        if c.times.is_empty() {
            return None;
        }
        let Some(t) = self.step_time(k) else {
            return Some(0);
        };
        Some(c.times.partition_point(|&ft| ft <= t).saturating_sub(1))
    }

    /// The camera named `name`, by index.
    pub fn camera(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|c| c.name == name)
    }

    /// The time of the first message, ns, when there is one.
    pub fn start(&self) -> Option<u64> {
        let firsts = [
            self.actions.times.first(),
            self.proprio.times.first(),
            self.events.first().map(|e| &e.time),
        ];
        let cams = self.cameras.iter().filter_map(|c| c.times.first());
        firsts.into_iter().flatten().chain(cams).min().copied()
    }
}

#[cfg(test)]
mod tests {
    use fowm_schemas::{CameraSpec, EpisodeMeta, Source};

    use super::*;
    use crate::episode::writer::EpisodeWriter;

    #[test]
    fn read_frame_finds_one_cameras_frame_and_agrees_with_the_whole_timeline() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.mcap");
        let cameras: Vec<CameraSpec> = ["front", "top"]
            .iter()
            .map(|n| CameraSpec {
                name: n.to_string(),
                width: None,
                height: None,
                device: None,
            })
            .collect();
        let meta = EpisodeMeta {
            cameras: cameras.clone(),
            ..EpisodeMeta::new("reach", Source::Scripted, "base", 5.0, "e.mcap")
        };
        let mut w = EpisodeWriter::create(&path, &meta, &cameras, &serde_json::json!({})).unwrap();
        for k in 0..5u64 {
            for cam in ["front", "top"] {
                let bytes = format!("{cam}-{k}").into_bytes();
                w.encoded_image(cam, "jpeg", bytes, 1_000 + k, k).unwrap();
            }
        }
        w.finish(&meta).unwrap();

        let frame = |cam: &str, i: usize| Timeline::read_frame(&path, cam, i).unwrap();
        assert_eq!(frame("top", 2), Some(b"top-2".to_vec()));
        assert_eq!(frame("front", 0), Some(b"front-0".to_vec()));
        // Past the last frame: the last one; a camera the file lacks: none.
        assert_eq!(frame("front", 99), Some(b"front-4".to_vec()));
        assert_eq!(frame("side", 0), None);
        let t = Timeline::read(&path).unwrap();
        let top = &t.cameras[t.camera("top").unwrap()];
        assert_eq!(frame("top", 3).as_ref(), Some(&top.jpegs[3]));
    }
}
