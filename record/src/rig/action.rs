//! The tasks' action spaces: actions are in [−1, 1]; xyz are end-effector displacements of up to
//! [`STEP_MM`] per step (reach moves only in the plane, at its fixed height), and the gripper value
//! maps −1 … 1 onto fully closed … fully open.

use fowm_sim::task::{TaskKind, TaskSpec};
use fowm_xarm::gripper;

/// End-effector displacement per step at action 1, mm.
pub const STEP_MM: f32 = 20.0;

/// One task's action space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActionSpace {
    /// The task.
    pub spec: TaskSpec,
}

impl ActionSpace {
    /// Number of action dimensions.
    pub fn dim(&self) -> usize {
        self.spec.action_dim()
    }

    /// Whether `a` has the right size and only finite values.
    pub fn fits(&self, a: &[f32]) -> bool {
        a.len() == self.dim() && a.iter().all(|v| v.is_finite())
    }

    /// The end-effector displacement (mm) and gripper target (pulses; `None` to leave it) of
    /// action `a`, clipped to [−1, 1] first.
    pub fn decode(&self, a: &[f32]) -> ([f32; 3], Option<f32>) {
        let c = |v: f32| v.clamp(-1.0, 1.0);
        match self.spec.kind {
            TaskKind::Reach => ([c(a[0]) * STEP_MM, c(a[1]) * STEP_MM, 0.0], None),
            TaskKind::Pick | TaskKind::Kitchen => (
                [c(a[0]) * STEP_MM, c(a[1]) * STEP_MM, c(a[2]) * STEP_MM],
                Some((c(a[3]) + 1.0) / 2.0 * gripper::OPEN as f32),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_and_clips() {
        let reach = ActionSpace {
            spec: TaskSpec::parse("reach", "base").unwrap(),
        };
        assert_eq!(reach.decode(&[0.5, -2.0]), ([10.0, -20.0, 0.0], None));
        assert!(!reach.fits(&[0.0, f32::NAN]) && !reach.fits(&[0.0]));
        let pick = ActionSpace {
            spec: TaskSpec::parse("pick", "base").unwrap(),
        };
        assert_eq!(
            pick.decode(&[0.0, 0.0, 1.0, -1.0]),
            ([0.0, 0.0, 20.0], Some(0.0))
        );
        assert_eq!(pick.decode(&[0.0, 0.0, 0.0, 1.0]).1, Some(850.0));
    }
}
