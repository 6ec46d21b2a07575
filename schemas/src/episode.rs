//! The episode metadata record: written by the recorder into each episode file's MCAP Metadata
//! record, and indexed by the catalog. The file is the source of truth; this type is its header.

use std::fmt;
use std::str::FromStr;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::{EpisodeId, SchemaError, Timestamp};

/// Where an episode's actions came from.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A person drove the robot (keyboard, gamepad, spacemouse).
    Teleop,
    /// A behaviour-cloning policy acted.
    Bc,
    /// A reinforcement-learning policy acted (offline RL data, evaluations).
    Rl,
    /// A trial of online finetuning, recorded by the learner.
    Online,
    /// A scripted controller acted (exploration, noisy experts).
    Scripted,
}

impl Source {
    /// Every source, in a stable order.
    pub const ALL: [Source; 5] = [
        Source::Teleop,
        Source::Bc,
        Source::Rl,
        Source::Online,
        Source::Scripted,
    ];

    /// The names of [`Source::ALL`], in the same order (for `--help` and completions).
    pub const NAMES: [&'static str; 5] = [
        Source::ALL[0].as_str(),
        Source::ALL[1].as_str(),
        Source::ALL[2].as_str(),
        Source::ALL[3].as_str(),
        Source::ALL[4].as_str(),
    ];

    /// The lower-case name used in files, queries and the catalog.
    pub const fn as_str(self) -> &'static str {
        match self {
            Source::Teleop => "teleop",
            Source::Bc => "bc",
            Source::Rl => "rl",
            Source::Online => "online",
            Source::Scripted => "scripted",
        }
    }
}

impl FromStr for Source {
    type Err = SchemaError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Source::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| SchemaError::BadSource(s.to_string()))
    }
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where an episode's file stands.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum EpisodeStatus {
    /// The recorder is (or was, if it crashed) still writing the file.
    Recording,
    /// The file was finished, synced and hashed.
    Complete,
    /// The episode was stopped early (robot error, camera loss, operator); its file is valid.
    Aborted,
    /// The file was salvaged after a crash; see the recovery notes in the metadata.
    Recovered,
}

impl EpisodeStatus {
    /// Every status, in a stable order.
    pub const ALL: [EpisodeStatus; 4] = [
        EpisodeStatus::Recording,
        EpisodeStatus::Complete,
        EpisodeStatus::Aborted,
        EpisodeStatus::Recovered,
    ];

    /// The lower-case name used in files, queries and the catalog.
    pub fn as_str(self) -> &'static str {
        match self {
            EpisodeStatus::Recording => "recording",
            EpisodeStatus::Complete => "complete",
            EpisodeStatus::Aborted => "aborted",
            EpisodeStatus::Recovered => "recovered",
        }
    }
}

impl FromStr for EpisodeStatus {
    type Err = SchemaError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EpisodeStatus::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| SchemaError::BadStatus(s.to_string()))
    }
}

impl fmt::Display for EpisodeStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who decided an episode's success label.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "by", rename_all = "lowercase", deny_unknown_fields)]
pub enum LabelProvenance {
    /// A success detector, named and versioned so labels can be recomputed when it changes.
    Detector {
        /// Detector name, e.g. `reach-image`.
        name: String,
        /// Detector version, e.g. `1.0.0`.
        version: String,
    },
    /// A person marked the episode (this overrides any detector).
    Human {
        /// Who marked it, when known.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        operator: Option<String>,
        /// When they marked it, when known (a relabel after recording says when it was made).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        at: Option<Timestamp>,
    },
}

/// One camera that an episode recorded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Camera name, also its channel prefix in the episode file (`front`, `top`).
    pub name: String,
    /// Image width in pixels as recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    /// Image height in pixels as recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    /// Device description, e.g. `realsense:123456789012` or `sim`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
}

/// The metadata of one episode. Field names are the JSON keys, and the catalog's query keys where
/// one exists. Unknown keys are refused (a misspelt `sucess` must not vanish silently); put free-form
/// additions under `extra`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EpisodeMeta {
    /// Episode identity. Hand-written metadata may leave it out: the catalog then assigns a ULID
    /// (or reuses the id of the row already pointing at the same file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<EpisodeId>,
    /// Task name, e.g. `reach`, `pick`, `kitchen`.
    pub task: String,
    /// Where the actions came from.
    pub source: Source,
    /// Task variant, e.g. `base`, `distractor`, `shape`, `colour`.
    pub variant: String,
    /// Robot description, e.g. `xarm7@192.168.1.222` or `sim-xarm7`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// Cameras recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cameras: Vec<CameraSpec>,
    /// Control rate in steps per second (Hz), above 0 and at most 1000.
    #[schemars(range(max = 1000.0))]
    pub fps: f64,
    /// Who operated the rig.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operator: Option<String>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub notes: Option<String>,
    /// The policy that acted, e.g. `scripted:noise=0.3` or `planner`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<String>,
    /// The checkpoint the policy was loaded from, when it was a learned one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<String>,
    /// The training run this episode belongs to (finetuning trials, evaluations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<String>,
    /// Trial index within `run`, counted from 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trial: Option<u32>,
    /// Seed of the start state or policy noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// When the first step was taken.
    pub started_at: Timestamp,
    /// When the episode ended; absent while recording.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended_at: Option<Timestamp>,
    /// Where the file stands.
    #[serde(default = "default_status")]
    pub status: EpisodeStatus,
    /// Whether the task was achieved; absent or null when unknown (e.g. still recording).
    #[serde(default)]
    pub success: Option<bool>,
    /// Sum of rewards over the episode.
    #[serde(default, rename = "return", skip_serializing_if = "Option::is_none")]
    pub return_: Option<f64>,
    /// Number of control steps, at most 2⁶³−1 (the catalog stores integers as i64).
    #[schemars(range(max = 9223372036854775807u64))]
    pub length: u64,
    /// The episode file. Relative paths in a metadata file are read relative to that file's folder.
    pub file: String,
    /// `sha256:<hex>` of the episode file's bytes once finished.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub content_hash: Option<String>,
    /// Version of the software that wrote the episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub software_version: Option<String>,
    /// Who decided `success`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<LabelProvenance>,
    /// Free-form additions that have no field of their own.
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// The highest control rate an episode may claim, Hz: well above any arm's control loop or
/// camera, low enough that a misplaced value (a timestamp, a period in ns) is caught.
pub const MAX_FPS: f64 = 1000.0;

/// The most control steps an episode may claim: the largest integer SQLite stores (i64).
pub const MAX_LENGTH: u64 = i64::MAX as u64;

fn default_status() -> EpisodeStatus {
    EpisodeStatus::Complete
}

impl EpisodeMeta {
    /// A new episode's metadata: what it is (task, source, variant), its control rate and its
    /// file, started now, `recording`, written by this software ([`crate::SOFTWARE`]); every other
    /// field empty, for the caller to fill with struct update syntax.
    pub fn new(
        task: impl Into<String>,
        source: Source,
        variant: impl Into<String>,
        fps: f64,
        file: impl Into<String>,
    ) -> Self {
        EpisodeMeta {
            id: None,
            task: task.into(),
            source,
            variant: variant.into(),
            robot: None,
            cameras: Vec::new(),
            fps,
            operator: None,
            notes: None,
            policy: None,
            checkpoint: None,
            run: None,
            trial: None,
            seed: None,
            started_at: Timestamp::now(),
            ended_at: None,
            status: EpisodeStatus::Recording,
            success: None,
            return_: None,
            length: 0,
            file: file.into(),
            content_hash: None,
            software_version: Some(crate::SOFTWARE.into()),
            label: None,
            extra: serde_json::Map::new(),
        }
    }

    /// Checks the rules serde cannot express: names are non-empty and free of whitespace, the
    /// rate is a positive finite number, times are ordered, and a finished episode is labelled.
    pub fn validate(&self) -> Result<(), SchemaError> {
        for (key, v) in [("task", &self.task), ("variant", &self.variant)] {
            if v.is_empty() || v.chars().any(|c| c.is_whitespace() || c == ',') {
                return Err(SchemaError::Invalid(format!(
                    "{key} {v:?} must be non-empty without spaces or commas"
                )));
            }
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= MAX_FPS) {
            return Err(SchemaError::Invalid(format!(
                "fps must be a positive number up to {MAX_FPS}, got {}",
                self.fps
            )));
        }
        if self.length > MAX_LENGTH {
            return Err(SchemaError::Invalid(format!(
                "length {} is beyond the largest a catalog stores ({MAX_LENGTH})",
                self.length
            )));
        }
        if let Some(r) = self.return_ {
            if !r.is_finite() {
                return Err(SchemaError::Invalid(format!(
                    "return must be finite, got {r}"
                )));
            }
        }
        if let Some(end) = &self.ended_at {
            if end < &self.started_at {
                return Err(SchemaError::Invalid(format!(
                    "ended_at {end} is before started_at {}",
                    self.started_at
                )));
            }
        }
        if self.file.is_empty() {
            return Err(SchemaError::Invalid("file must not be empty".into()));
        }
        if self.status == EpisodeStatus::Complete && self.success.is_none() {
            return Err(SchemaError::Invalid(
                "a complete episode needs success: true or false".into(),
            ));
        }
        if let Some(h) = &self.content_hash {
            let ok = h
                .strip_prefix("sha256:")
                .is_some_and(|x| x.len() == 64 && x.bytes().all(|b| b.is_ascii_hexdigit()));
            if !ok {
                return Err(SchemaError::Invalid(format!(
                    "content_hash {h:?} is not sha256:<64 hex digits>"
                )));
            }
        }
        Ok(())
    }

    /// Duration in seconds: from the recorded start and end when both are known, else
    /// `length / fps`.
    pub fn duration_s(&self) -> f64 {
        match &self.ended_at {
            Some(end) => self.started_at.seconds_until(end),
            None => self.length as f64 / self.fps,
        }
    }
}

/// The JSON Schema (draft 2020-12) of [`EpisodeMeta`], as committed in
/// `schemas/episode-metadata.schema.json`.
pub fn episode_metadata_schema() -> serde_json::Value {
    serde_json::to_value(schemars::schema_for!(EpisodeMeta)).expect("schema serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal() -> serde_json::Value {
        serde_json::json!({
            "task": "reach", "source": "bc", "variant": "base", "success": true,
            "length": 50, "fps": 10.0, "started_at": "2026-01-02T03:04:05Z", "file": "a.mcap"
        })
    }

    #[test]
    fn minimal_keys_are_enough() {
        let m: EpisodeMeta = serde_json::from_value(minimal()).unwrap();
        m.validate().unwrap();
        assert_eq!(m.status, EpisodeStatus::Complete);
        assert_eq!(m.source, Source::Bc);
        assert_eq!(m.duration_s(), 5.0);
    }

    #[test]
    fn misspelt_keys_are_refused() {
        let mut v = minimal();
        v["sucess"] = true.into();
        let e = serde_json::from_value::<EpisodeMeta>(v)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sucess"), "{e}");
    }

    #[test]
    fn bad_values_are_refused() {
        let mut v = minimal();
        v["source"] = "human".into();
        assert!(serde_json::from_value::<EpisodeMeta>(v).is_err());
        let mut v = minimal();
        v["fps"] = 0.0.into();
        let m: EpisodeMeta = serde_json::from_value(v).unwrap();
        assert!(m.validate().is_err());
        let mut v = minimal();
        v["success"] = serde_json::Value::Null;
        let m: EpisodeMeta = serde_json::from_value(v).unwrap();
        assert!(m.validate().unwrap_err().to_string().contains("success"));
    }

    /// A length of 2⁶⁴−1 was stored as −1 and a rate of 10⁹ Hz was taken: both are refused now.
    #[test]
    fn lengths_and_rates_beyond_range_are_refused() {
        let mut v = minimal();
        v["length"] = u64::MAX.into();
        let m: EpisodeMeta = serde_json::from_value(v).unwrap();
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("18446744073709551615"), "{e}");
        let mut v = minimal();
        v["length"] = (i64::MAX as u64).into();
        serde_json::from_value::<EpisodeMeta>(v)
            .unwrap()
            .validate()
            .unwrap();
        for fps in [1e9, f64::MAX, -1.0] {
            let mut v = minimal();
            v["fps"] = fps.into();
            let m: EpisodeMeta = serde_json::from_value(v).unwrap();
            assert!(m.validate().unwrap_err().to_string().contains("fps"));
        }
        let mut v = minimal();
        v["fps"] = 1000.0.into();
        serde_json::from_value::<EpisodeMeta>(v)
            .unwrap()
            .validate()
            .unwrap();
    }

    #[test]
    fn round_trips_every_field() {
        let mut v = minimal();
        v["id"] = "01ARZ3NDEKTSV4RRFFQ69G5FAV".into();
        v["label"] = serde_json::json!({"by": "detector", "name": "reach-image", "version": "1"});
        v["cameras"] = serde_json::json!([{"name": "front", "width": 224, "height": 224}]);
        v["return"] = 12.5.into();
        v["extra"] = serde_json::json!({"drops": 0});
        let m: EpisodeMeta = serde_json::from_value(v).unwrap();
        let back: EpisodeMeta = serde_json::from_value(serde_json::to_value(&m).unwrap()).unwrap();
        assert_eq!(m, back);
        assert_eq!(m.return_, Some(12.5));
    }

    #[test]
    fn committed_schema_is_current() {
        let committed: serde_json::Value =
            serde_json::from_str(include_str!("../episode-metadata.schema.json")).unwrap();
        assert_eq!(
            committed,
            episode_metadata_schema(),
            "schemas/episode-metadata.schema.json is stale: regenerate it with `fowm episode schema > schemas/episode-metadata.schema.json`"
        );
    }
}
