//! What a rig observes at one instant: proprioception from the controller and the cameras' frames
//! with their calibration. Detectors, policies and the recorder all read this one type, so the
//! sim rig and the real rig cannot drift apart.

use fowm_schemas::{Millimetres, Radians};

use fowm_camera::calibration::CameraModel;
use fowm_camera::frame::{Frame, FrameSet, StreamKind};
use fowm_sim::render::Camera;
use fowm_sim::scene::{Scene, MM_PER_PULSE};

/// Proprioception: where the end-effector is and what the gripper does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proprio {
    /// End-effector (tool centre point) position in the base frame.
    pub ee: [Millimetres; 3],
    /// End-effector orientation: roll, pitch, yaw.
    pub rpy: [Radians; 3],
    /// Gripper opening as the gripper reports it (fingers stop at the width of what they hold).
    pub gripper_opening: Millimetres,
    /// The opening last commanded.
    pub gripper_command: Millimetres,
}

/// Length of the proprioceptive state vector ([`Proprio::vector`]).
pub const STATE_DIM: usize = 8;

impl Proprio {
    /// The end-effector position as plain millimetres.
    pub fn ee_mm(&self) -> [f32; 3] {
        self.ee.map(|m| m.get())
    }

    /// Whether the fingers stopped short of where they were sent while closing: they are on
    /// something (the paper's "gripper stuck" flag).
    pub fn gripper_stuck(&self) -> bool {
        self.gripper_command.get() < self.gripper_opening.get() - 2.0
    }

    /// The paper's 8-dimensional proprioceptive state: position (mm), orientation (rad), opening
    /// (mm), and 1 when the gripper is stuck on something, else 0.
    pub fn vector(&self) -> [f32; STATE_DIM] {
        let [x, y, z] = self.ee_mm();
        let [r, p, w] = self.rpy.map(|a| a.get());
        [
            x,
            y,
            z,
            r,
            p,
            w,
            self.gripper_opening.get(),
            if self.gripper_stuck() { 1.0 } else { 0.0 },
        ]
    }
}

/// One camera's frames at this instant, with its calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraView {
    /// The camera's name (`front`, `top`).
    pub name: String,
    /// The colour frame.
    pub color: Frame,
    /// The depth frame aligned to it, if the camera has depth.
    pub depth: Option<Frame>,
    /// Intrinsics (of `color`) and pose.
    pub model: CameraModel,
}

/// Everything observed at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Proprioception.
    pub proprio: Proprio,
    /// One view per camera, in the task's camera order.
    pub views: Vec<CameraView>,
    /// The sim's ground truth, for scripted experts only: never recorded as an observation,
    /// never seen by detectors or learners, and absent on a real rig.
    pub truth: Option<Scene>,
    /// Where the detector found the task's objects in this observation (the rig fills it in
    /// after detection; `None` before, or without a detector).
    pub environment: Option<crate::detect::EnvironmentState>,
}

impl Observation {
    /// Pairs a frame set with the cameras' poses (`poses` names each camera's model; the
    /// intrinsics are taken from the colour frame, which already reflects any crop).
    pub fn new(proprio: Proprio, frames: FrameSet, poses: &[(String, CameraModel)]) -> Self {
        let mut views = Vec::new();
        for (name, model) in poses {
            if let Some(color) = frames.get(name, StreamKind::Color) {
                views.push(CameraView {
                    name: name.clone(),
                    color: color.clone(),
                    depth: frames.get(name, StreamKind::Depth).cloned(),
                    model: CameraModel {
                        intrinsics: color.intrinsics,
                        pose: model.pose,
                    },
                });
            }
        }
        Observation {
            proprio,
            views,
            truth: None,
            environment: None,
        }
    }

    /// The view of camera `name`.
    pub fn view(&self, name: &str) -> Option<&CameraView> {
        self.views.iter().find(|v| v.name == name)
    }

    /// What the sim rig observes in `scene`: its cameras (colour and depth) rendered by `cams`,
    /// and proprioception with the gripper last commanded to `gripper_command_pulses`.
    pub fn of_scene(
        scene: &Scene,
        cams: &fowm_sim::camera::SimCameras,
        gripper_command_pulses: f32,
    ) -> Self {
        let frames = cams.capture(scene, 0);
        let poses: Vec<(String, CameraModel)> = cams
            .cameras_used()
            .iter()
            .map(|c: &Camera| (c.name.to_string(), c.model()))
            .collect();
        let proprio = Proprio {
            ee: scene.ee.map(Millimetres),
            rpy: [
                fowm_sim::arm::START_POSE[3],
                fowm_sim::arm::START_POSE[4],
                fowm_sim::arm::START_POSE[5],
            ]
            .map(Radians),
            gripper_opening: Millimetres(scene.opening),
            gripper_command: Millimetres(gripper_command_pulses * MM_PER_PULSE),
        };
        Observation::new(proprio, frames, &poses)
    }
}
