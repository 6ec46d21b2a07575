//! Writing one episode file. The file is created new (never over an existing one) and locked
//! before it appears under its name (`fowm_catalog::ownership`), so other processes can tell it is
//! live; chunks are zstd-compressed and closed at least every [`FLUSH_EVERY`], and
//! [`EpisodeWriter::finish`] writes the final metadata, the summary, and syncs the file and its
//! folder to disk before returning.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::RawChannel;

use fowm_catalog::ownership::{self, EpisodeLock};
use fowm_schemas::{CameraSpec, EpisodeMeta};
use prost::Message;

use crate::detect::Detection;
use crate::episode::schema::{self, CameraCalibration, CompressedImage};
use crate::episode::{json_time, sync_parent, EpisodeError, META_KEY, META_RECORD};
use crate::live::LiveView;
use crate::observation::Proprio;
use fowm_camera::calibration::Intrinsics;
use fowm_camera::frame::{Frame, PixelFormat};
use fowm_xarm::report::RealReport;

/// Chunks are closed at least this often, bounding what a crash can lose.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// JPEG quality of camera frames.
pub const JPEG_QUALITY: u8 = 90;

/// An episode file being written.
pub struct EpisodeWriter {
    path: PathBuf,
    w: Option<mcap::Writer<BufWriter<File>>>,
    channels: HashMap<String, u16>,
    sequence: HashMap<u16, u32>,
    last_flush: Instant,
    messages: u64,
    lock: EpisodeLock,
    /// The live view's channel of each of our channels, when the recording is watched live.
    live: HashMap<String, Arc<RawChannel>>,
}

impl EpisodeWriter {
    /// Creates `path` (which must not exist), locked for as long as the writer lives, with every
    /// channel of an episode recorded with `cameras`, the metadata record (`meta` as it stands at
    /// the start), and `config` (JSON) attached.
    pub fn create(
        path: &Path,
        meta: &EpisodeMeta,
        cameras: &[CameraSpec],
        config: &serde_json::Value,
    ) -> Result<Self, EpisodeError> {
        Self::create_live(path, meta, cameras, config, None)
    }

    /// As [`EpisodeWriter::create`], also publishing every message on `live` (the same topic,
    /// schema, bytes and log time) as it is written.
    pub fn create_live(
        path: &Path,
        meta: &EpisodeMeta,
        cameras: &[CameraSpec],
        config: &serde_json::Value,
        live: Option<&LiveView>,
    ) -> Result<Self, EpisodeError> {
        let io = |source| EpisodeError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let (file, lock) = ownership::create_locked(path).map_err(io)?;
        // A file that could not even take its header (a full disk) holds nothing of the episode:
        // remove it rather than leave a file no row names.
        Self::start(path, file, lock, meta, cameras, config, live).inspect_err(|_| {
            let _ = std::fs::remove_file(path);
        })
    }

    fn start(
        path: &Path,
        file: File,
        lock: EpisodeLock,
        meta: &EpisodeMeta,
        cameras: &[CameraSpec],
        config: &serde_json::Value,
        live: Option<&LiveView>,
    ) -> Result<Self, EpisodeError> {
        let w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(4 << 20))
            .profile("")
            .library(format!("fowm/{}", fowm_schemas::SOFTWARE_VERSION))
            .create(BufWriter::new(file))
            .map_err(|source| EpisodeError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        let mut me = EpisodeWriter {
            path: path.to_path_buf(),
            w: Some(w),
            channels: HashMap::new(),
            sequence: HashMap::new(),
            last_flush: Instant::now(),
            messages: 0,
            lock,
            live: HashMap::new(),
        };
        me.add_channels(cameras, live)?;
        me.metadata(meta)?;
        let data = serde_json::to_vec_pretty(config).expect("JSON values serialise");
        let now = crate::episode::now_ns();
        me.mcap(|w| {
            w.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: "task-config.json".into(),
                media_type: "application/json".into(),
                data: data.into(),
            })
        })?;
        me.flush()?;
        Ok(me)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn mcap<R>(
        &mut self,
        f: impl FnOnce(&mut mcap::Writer<BufWriter<File>>) -> mcap::McapResult<R>,
    ) -> Result<R, EpisodeError> {
        let w = self.w.as_mut().expect("not finished");
        f(w).map_err(|source| EpisodeError::Mcap {
            path: self.path.clone(),
            source,
        })
    }

    /// Adds `spec`'s channel to the file, and to the live view when there is one.
    fn add_channel(
        &mut self,
        spec: &schema::ChannelSpec,
        meta: &BTreeMap<String, String>,
        live: Option<&LiveView>,
    ) -> Result<(), EpisodeError> {
        let topic = spec.topic();
        let s =
            self.mcap(|w| w.add_schema(spec.schema_name, spec.schema_encoding, &spec.schema))?;
        let c = self.mcap(|w| w.add_channel(s, &topic, spec.encoding, meta))?;
        self.channels.insert(spec.key.clone(), c);
        if let Some(ch) = live.and_then(|l| l.channel(spec)) {
            self.live.insert(spec.key.clone(), ch);
        }
        Ok(())
    }

    fn add_channels(
        &mut self,
        cameras: &[CameraSpec],
        live: Option<&LiveView>,
    ) -> Result<(), EpisodeError> {
        for spec in schema::channels(cameras.iter().map(|c| c.name.as_str())) {
            // A camera's channels carry its device, as they always have.
            let mut meta = BTreeMap::new();
            if let Some(cam) = cameras
                .iter()
                .find(|c| spec.key.starts_with(&format!("{}/", c.name)))
            {
                if let Some(d) = &cam.device {
                    meta.insert("device".to_string(), d.clone());
                }
            }
            self.add_channel(&spec, &meta, live)?;
        }
        Ok(())
    }

    fn write(
        &mut self,
        key: &str,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), EpisodeError> {
        let id = *self
            .channels
            .get(key)
            .unwrap_or_else(|| panic!("channel {key} exists"));
        let seq = self.sequence.entry(id).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: *seq,
            log_time,
            publish_time,
        };
        self.mcap(|w| w.write_to_known_channel(&header, data))?;
        if let Some(ch) = self.live.get(key) {
            crate::live::publish(ch, log_time, data);
        }
        self.messages += 1;
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    fn json(&mut self, key: &str, log_time: u64, v: serde_json::Value) -> Result<(), EpisodeError> {
        let data = serde_json::to_vec(&v).expect("JSON values serialise");
        self.write(key, log_time, log_time, &data)
    }

    /// Closes the current chunk and pushes it to the OS: everything so far survives a crash of
    /// this process.
    pub fn flush(&mut self) -> Result<(), EpisodeError> {
        self.last_flush = Instant::now();
        self.mcap(|w| w.flush())
    }

    /// Writes (or rewrites) the episode metadata record.
    pub fn metadata(&mut self, meta: &EpisodeMeta) -> Result<(), EpisodeError> {
        let mut m = BTreeMap::new();
        m.insert(
            META_KEY.to_string(),
            serde_json::to_string(meta).expect("metadata serialises"),
        );
        m.insert("task".into(), meta.task.clone());
        m.insert("variant".into(), meta.variant.clone());
        m.insert("source".into(), meta.source.to_string());
        m.insert("status".into(), meta.status.to_string());
        self.mcap(|w| {
            w.write_metadata(&mcap::records::Metadata {
                name: META_RECORD.into(),
                metadata: m,
            })
        })
    }

    /// A colour frame, JPEG-encoded, at `log_time` (host ns); its device time goes in
    /// `publish_time`.
    pub fn image(&mut self, frame: &Frame, log_time: u64) -> Result<(), EpisodeError> {
        let rgb = match frame.format {
            PixelFormat::Rgb8 => frame.packed(),
            PixelFormat::Bgr8 => frame
                .packed()
                .chunks(3)
                .flat_map(|p| [p[2], p[1], p[0]])
                .collect(),
            PixelFormat::Z16 => {
                return Err(EpisodeError::Encode {
                    path: self.path.clone(),
                    camera: frame.camera.clone(),
                    why: "depth frames are not JPEG-encoded".into(),
                })
            }
        };
        let device = (frame.device_time_ms * 1e6).max(0.0) as u64;
        self.rgb_image(
            &frame.camera,
            frame.width,
            frame.height,
            &rgb,
            log_time,
            device,
        )
    }

    /// A colour image of `camera` given as packed RGB rows (`width × height × 3` bytes), JPEG
    /// encoded at [`JPEG_QUALITY`] as recorded frames are, at `log_time`, device time `device_ns`.
    pub fn rgb_image(
        &mut self,
        camera: &str,
        width: usize,
        height: usize,
        rgb: &[u8],
        log_time: u64,
        device_ns: u64,
    ) -> Result<(), EpisodeError> {
        let encode_error = |why: String| EpisodeError::Encode {
            path: self.path.clone(),
            camera: camera.to_string(),
            why,
        };
        if rgb.len() != width * height * 3
            || width > usize::from(u16::MAX)
            || height > usize::from(u16::MAX)
        {
            return Err(encode_error(format!(
                "{} bytes is not a {width}×{height} RGB image",
                rgb.len()
            )));
        }
        let mut jpeg = Vec::new();
        jpeg_encoder::Encoder::new(&mut jpeg, JPEG_QUALITY)
            .encode(
                rgb,
                width as u16,
                height as u16,
                jpeg_encoder::ColorType::Rgb,
            )
            .map_err(|e| encode_error(e.to_string()))?;
        self.encoded_image(camera, "jpeg", jpeg, log_time, device_ns)
    }

    /// An already encoded colour image (`format` as Foxglove names it: `jpeg`, `png`) of
    /// `camera` at `log_time`, device time `device_ns`: how imported frames keep their exact
    /// pixels (PNG) instead of being re-encoded lossily.
    pub fn encoded_image(
        &mut self,
        camera: &str,
        format: &str,
        data: Vec<u8>,
        log_time: u64,
        device_ns: u64,
    ) -> Result<(), EpisodeError> {
        let msg = CompressedImage {
            timestamp: Some(schema::timestamp(log_time)),
            data,
            format: format.into(),
            frame_id: camera.to_string(),
        };
        self.write(
            &format!("{camera}/image"),
            log_time,
            device_ns,
            &msg.encode_to_vec(),
        )
    }

    /// A camera's calibration (latched: once per episode, and again after any change).
    pub fn calibration(
        &mut self,
        camera: &str,
        k: &Intrinsics,
        log_time: u64,
    ) -> Result<(), EpisodeError> {
        let (fx, fy, cx, cy) = (k.fx as f64, k.fy as f64, k.ppx as f64, k.ppy as f64);
        let msg = CameraCalibration {
            timestamp: Some(schema::timestamp(log_time)),
            width: k.width as u32,
            height: k.height as u32,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            frame_id: camera.to_string(),
        };
        self.write(
            &format!("{camera}/calibration"),
            log_time,
            log_time,
            &msg.encode_to_vec(),
        )
    }

    /// A real-time robot report, and the pose it reports as the frame transform base → tcp.
    pub fn state(&mut self, r: &RealReport, log_time: u64) -> Result<(), EpisodeError> {
        let a = &r.arm;
        self.json(
            "robot/state",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "state": a.state, "mode": a.mode,
                "joints": a.joints, "pose": a.pose, "torques": a.torques}),
        )?;
        let p = a.pose.map(f64::from);
        let [qx, qy, qz, qw] = schema::quaternion_from_rpy(p[3], p[4], p[5]);
        self.json(
            "tf",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time),
                "parent_frame_id": schema::BASE_FRAME, "child_frame_id": schema::TCP_FRAME,
                "translation": {"x": p[0] / 1000.0, "y": p[1] / 1000.0, "z": p[2] / 1000.0},
                "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}),
        )
    }

    /// The action of step `step`.
    pub fn action(
        &mut self,
        step: u64,
        action: &[f32],
        clamped: bool,
        overrun: bool,
        log_time: u64,
    ) -> Result<(), EpisodeError> {
        self.json(
            "robot/action",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "step": step, "action": action,
                "clamped": clamped, "overrun": overrun}),
        )
    }

    /// Proprioception observed at step `step`.
    pub fn proprio(&mut self, step: u64, p: &Proprio, log_time: u64) -> Result<(), EpisodeError> {
        self.json(
            "observation/proprio",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "step": step, "state": p.vector(),
                "gripper_command_mm": p.gripper_command.get()}),
        )
    }

    /// A state vector of any length observed at step `step` (imported episodes, whose robots
    /// report other states than ours).
    pub fn state_vector(
        &mut self,
        step: u64,
        state: &[f32],
        log_time: u64,
    ) -> Result<(), EpisodeError> {
        self.json(
            "observation/proprio",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "step": step, "state": state}),
        )
    }

    /// The detector's verdict at step `step`.
    pub fn detection(
        &mut self,
        step: u64,
        d: &Detection,
        log_time: u64,
    ) -> Result<(), EpisodeError> {
        self.json(
            "detection",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "step": step, "reward": d.reward,
                "success": d.success, "confidence": d.confidence, "detector": d.detector,
                "version": d.version}),
        )
    }

    /// The environment state at step `step`: `names` and `state` of one length, estimated by
    /// `detector` (version `version`), or carried over from an imported dataset.
    pub fn environment(
        &mut self,
        step: u64,
        names: &[&str],
        state: &[f32],
        detector: &str,
        version: u32,
        log_time: u64,
    ) -> Result<(), EpisodeError> {
        self.json(
            "observation/environment",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "step": step, "names": names,
                "state": state, "detector": detector, "version": version}),
        )
    }

    /// A reward and success at step `step` that no detector of ours computed (imported
    /// episodes): `detector` names where they came from.
    pub fn given_reward(
        &mut self,
        step: u64,
        reward: f32,
        success: bool,
        detector: &str,
        log_time: u64,
    ) -> Result<(), EpisodeError> {
        self.json(
            "detection",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "step": step, "reward": reward,
                "success": success, "confidence": 1.0, "detector": detector, "version": 1}),
        )
    }

    /// An episode event (`start`, `end`, `abort`, `label`).
    pub fn event(&mut self, event: &str, detail: &str, log_time: u64) -> Result<(), EpisodeError> {
        self.json(
            "events",
            log_time,
            serde_json::json!({"timestamp": json_time(log_time), "event": event, "detail": detail}),
        )
    }

    /// Writes the final metadata and the summary, and syncs the file and its folder.
    pub fn finish(self, meta: &EpisodeMeta) -> Result<PathBuf, EpisodeError> {
        self.finish_locked(meta).map(|(path, _)| path)
    }

    /// [`finish`](Self::finish), keeping the file's lock: a recorder holds it until the catalog
    /// row says the episode is complete, so no other process mistakes the finished file for a
    /// crashed one in between.
    pub fn finish_locked(
        mut self,
        meta: &EpisodeMeta,
    ) -> Result<(PathBuf, EpisodeLock), EpisodeError> {
        self.metadata(meta)?;
        self.mcap(|w| w.finish().map(drop))?;
        let w = self.w.take().expect("not finished");
        let io = |source| EpisodeError::Io {
            path: self.path.clone(),
            source,
        };
        let file = w
            .into_inner()
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        // The new file's directory entry must reach the disk too.
        sync_parent(&self.path);
        Ok((self.path, self.lock))
    }
}
