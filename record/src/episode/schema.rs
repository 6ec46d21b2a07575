//! The message schemas of an episode file: Foxglove's `CompressedImage` and `CameraCalibration`
//! as protobuf (with the FileDescriptorSet Foxglove needs embedded, names exactly as it expects),
//! and JSON Schemas for the robot and episode channels.

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

/// `foxglove.CompressedImage`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct CompressedImage {
    /// Capture time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<prost_types::Timestamp>,
    /// The encoded image.
    #[prost(bytes = "vec", tag = "2")]
    pub data: Vec<u8>,
    /// `jpeg`, `png`, ...
    #[prost(string, tag = "3")]
    pub format: String,
    /// The camera's frame.
    #[prost(string, tag = "4")]
    pub frame_id: String,
}

/// `foxglove.CameraCalibration`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct CameraCalibration {
    /// When this calibration took effect.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<prost_types::Timestamp>,
    /// Image width.
    #[prost(fixed32, tag = "2")]
    pub width: u32,
    /// Image height.
    #[prost(fixed32, tag = "3")]
    pub height: u32,
    /// `plumb_bob` etc.
    #[prost(string, tag = "4")]
    pub distortion_model: String,
    /// Distortion coefficients.
    #[prost(double, repeated, tag = "5")]
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major 3×3.
    #[prost(double, repeated, tag = "6")]
    pub k: Vec<f64>,
    /// Rectification, row-major 3×3.
    #[prost(double, repeated, tag = "7")]
    pub r: Vec<f64>,
    /// Projection, row-major 3×4.
    #[prost(double, repeated, tag = "8")]
    pub p: Vec<f64>,
    /// The camera's frame.
    #[prost(string, tag = "9")]
    pub frame_id: String,
}

/// A protobuf timestamp from ns since the Unix epoch.
pub fn timestamp(ns: u64) -> prost_types::Timestamp {
    prost_types::Timestamp {
        seconds: (ns / 1_000_000_000) as i64,
        nanos: (ns % 1_000_000_000) as i32,
    }
}

fn field(
    name: &str,
    number: i32,
    ty: Type,
    label: Label,
    type_name: Option<&str>,
) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        type_name: type_name.map(str::to_string),
        json_name: Some(name.into()),
        ..Default::default()
    }
}

fn timestamp_file() -> FileDescriptorProto {
    FileDescriptorProto {
        name: Some("google/protobuf/timestamp.proto".into()),
        package: Some("google.protobuf".into()),
        message_type: vec![DescriptorProto {
            name: Some("Timestamp".into()),
            field: vec![
                field("seconds", 1, Type::Int64, Label::Optional, None),
                field("nanos", 2, Type::Int32, Label::Optional, None),
            ],
            ..Default::default()
        }],
        syntax: Some("proto3".into()),
        ..Default::default()
    }
}

/// The binary FileDescriptorSet of `foxglove.<message>` (`CompressedImage` or
/// `CameraCalibration`), with its dependency on `google.protobuf.Timestamp`.
pub fn foxglove_descriptor(message: &str) -> Vec<u8> {
    let ts = Some(".google.protobuf.Timestamp");
    let o = Label::Optional;
    let fields = match message {
        "CompressedImage" => vec![
            field("timestamp", 1, Type::Message, o, ts),
            field("frame_id", 4, Type::String, o, None),
            field("data", 2, Type::Bytes, o, None),
            field("format", 3, Type::String, o, None),
        ],
        "CameraCalibration" => vec![
            field("timestamp", 1, Type::Message, o, ts),
            field("frame_id", 9, Type::String, o, None),
            field("width", 2, Type::Fixed32, o, None),
            field("height", 3, Type::Fixed32, o, None),
            field("distortion_model", 4, Type::String, o, None),
            field("D", 5, Type::Double, Label::Repeated, None),
            field("K", 6, Type::Double, Label::Repeated, None),
            field("R", 7, Type::Double, Label::Repeated, None),
            field("P", 8, Type::Double, Label::Repeated, None),
        ],
        other => panic!("no descriptor for foxglove.{other}"),
    };
    let file = FileDescriptorProto {
        name: Some(format!("foxglove/{message}.proto")),
        package: Some("foxglove".into()),
        dependency: vec!["google/protobuf/timestamp.proto".into()],
        message_type: vec![DescriptorProto {
            name: Some(message.into()),
            field: fields,
            ..Default::default()
        }],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    FileDescriptorSet {
        file: vec![timestamp_file(), file],
    }
    .encode_to_vec()
}

fn time_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "object",
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
        "required": ["sec", "nsec"]
    })
}

fn numbers(n: usize) -> serde_json::Value {
    serde_json::json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n})
}

/// One channel of an episode file: its key (the topic without its leading `/`), its message
/// encoding, and its schema's name, encoding and bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    /// `front/image`, `robot/state`, ...
    pub key: String,
    /// `protobuf` or `json`.
    pub encoding: &'static str,
    /// `foxglove.CompressedImage`, `fowm.RobotState`, ...
    pub schema_name: &'static str,
    /// `protobuf` or `jsonschema`.
    pub schema_encoding: &'static str,
    /// The FileDescriptorSet or JSON Schema.
    pub schema: Vec<u8>,
}

impl ChannelSpec {
    /// The topic: `/` and the key.
    pub fn topic(&self) -> String {
        format!("/{}", self.key)
    }
}

/// Every channel of an episode recorded with `cameras`, in the order the file declares them:
/// each camera's image and calibration, then the JSON channels. The live view publishes the
/// same list.
pub fn channels<'a>(cameras: impl IntoIterator<Item = &'a str>) -> Vec<ChannelSpec> {
    let image = foxglove_descriptor("CompressedImage");
    let calib = foxglove_descriptor("CameraCalibration");
    let mut out = Vec::new();
    for cam in cameras {
        out.push(ChannelSpec {
            key: format!("{cam}/image"),
            encoding: "protobuf",
            schema_name: "foxglove.CompressedImage",
            schema_encoding: "protobuf",
            schema: image.clone(),
        });
        out.push(ChannelSpec {
            key: format!("{cam}/calibration"),
            encoding: "protobuf",
            schema_name: "foxglove.CameraCalibration",
            schema_encoding: "protobuf",
            schema: calib.clone(),
        });
    }
    for (topic, name, js) in json_channels() {
        out.push(ChannelSpec {
            key: topic.trim_start_matches('/').to_string(),
            encoding: "json",
            schema_name: name,
            schema_encoding: "jsonschema",
            schema: serde_json::to_vec(&js).expect("JSON values serialise"),
        });
    }
    out
}

/// The robot base's frame, the parent of the arm's pose on `/tf`.
pub const BASE_FRAME: &str = "base";
/// The tool centre point's frame, the child of the arm's pose on `/tf`.
pub const TCP_FRAME: &str = "tcp";

/// The unit quaternion `[x, y, z, w]` of the xArm's roll, pitch, yaw (rad): rotations about the
/// fixed x, y and z axes in that order, R = Rz(yaw) Ry(pitch) Rx(roll).
pub fn quaternion_from_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

fn vector3() -> serde_json::Value {
    serde_json::json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}, "required": ["x", "y", "z"]})
}

/// The JSON channels: (topic, schema name, JSON Schema).
pub fn json_channels() -> Vec<(&'static str, &'static str, serde_json::Value)> {
    let t = time_schema();
    vec![
        (
            "/robot/state",
            "fowm.RobotState",
            serde_json::json!({
                "title": "fowm.RobotState",
                "description": "The controller's real-time report (30003): state, mode, joints (rad), TCP pose (mm, rad), torques.",
                "type": "object",
                "properties": {"timestamp": t, "state": {"type": "integer"}, "mode": {"type": "integer"},
                    "joints": numbers(7), "pose": numbers(6), "torques": numbers(7)},
                "required": ["timestamp", "state", "mode", "joints", "pose", "torques"]
            }),
        ),
        (
            "/robot/action",
            "fowm.Action",
            serde_json::json!({
                "title": "fowm.Action",
                "description": "The action of one control step, in the task's [-1, 1] space, and what the safety envelope and schedule made of it.",
                "type": "object",
                "properties": {"timestamp": t, "step": {"type": "integer", "minimum": 0},
                    "action": {"type": "array", "items": {"type": "number"}},
                    "clamped": {"type": "boolean"}, "overrun": {"type": "boolean"}},
                "required": ["timestamp", "step", "action", "clamped", "overrun"]
            }),
        ),
        (
            "/observation/proprio",
            "fowm.Proprio",
            serde_json::json!({
                "title": "fowm.Proprio",
                "description": "Proprioception at each observation. Recorded by fowm: x, y, z (mm), roll, pitch, yaw (rad), gripper opening (mm), gripper stuck (0/1), plus the commanded opening; imported episodes keep their dataset's state vector and have no commanded opening.",
                "type": "object",
                "properties": {"timestamp": t, "step": {"type": "integer", "minimum": 0},
                    "state": {"type": "array", "items": {"type": "number"}, "minItems": 1},
                    "gripper_command_mm": {"type": "number"}},
                "required": ["timestamp", "step", "state"]
            }),
        ),
        (
            "/detection",
            "fowm.Detection",
            serde_json::json!({
                "title": "fowm.Detection",
                "description": "The success detector's verdict on each observation.",
                "type": "object",
                "properties": {"timestamp": t, "step": {"type": "integer", "minimum": 0},
                    "reward": {"type": "number"}, "success": {"type": "boolean"},
                    "confidence": {"type": "number"}, "detector": {"type": "string"},
                    "version": {"type": "integer"}},
                "required": ["timestamp", "step", "reward", "success", "confidence", "detector", "version"]
            }),
        ),
        (
            "/observation/environment",
            "fowm.EnvironmentState",
            serde_json::json!({
                "title": "fowm.EnvironmentState",
                "description": "Where the detector found the task's objects in each observation (mm in the robot's frame; a *_seen flag is 0 when the object was not seen, its coordinates then 0), with the detector's name and version. The names are fixed per task.",
                "type": "object",
                "properties": {"timestamp": t, "step": {"type": "integer", "minimum": 0},
                    "names": {"type": "array", "items": {"type": "string"}, "minItems": 1},
                    "state": {"type": "array", "items": {"type": "number"}, "minItems": 1},
                    "detector": {"type": "string"}, "version": {"type": "integer"}},
                "required": ["timestamp", "step", "names", "state", "detector", "version"]
            }),
        ),
        (
            "/tf",
            "foxglove.FrameTransform",
            serde_json::json!({
                "title": "foxglove.FrameTransform",
                "description": "The arm's reported pose as the transform from the robot base to the tool centre point (metres; rotation as a unit quaternion), one per robot state report, for Foxglove's 3D panel.",
                "type": "object",
                "properties": {"timestamp": t, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                    "translation": vector3(),
                    "rotation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}, "required": ["x", "y", "z", "w"]}},
                "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
            }),
        ),
        (
            "/events",
            "fowm.Event",
            serde_json::json!({
                "title": "fowm.Event",
                "description": "Episode events: start, end, abort, label.",
                "type": "object",
                "properties": {"timestamp": t, "event": {"enum": ["start", "end", "abort", "label"]},
                    "detail": {"type": "string"}},
                "required": ["timestamp", "event", "detail"]
            }),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternions_of_known_rotations() {
        let close = |a: [f64; 4], b: [f64; 4]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(close(
            quaternion_from_rpy(0.0, 0.0, 0.0),
            [0.0, 0.0, 0.0, 1.0]
        ));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(
            quaternion_from_rpy(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            [0.0, 0.0, h, h]
        ));
        // The xArm's usual tool-down pose: roll pi about x.
        assert!(close(
            quaternion_from_rpy(std::f64::consts::PI, 0.0, 0.0),
            [1.0, 0.0, 0.0, 0.0]
        ));
        let q = quaternion_from_rpy(0.3, -1.1, 2.5);
        assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
