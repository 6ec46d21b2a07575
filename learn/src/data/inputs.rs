//! What the model sees of an observation: each camera's colour frame brought to the model's
//! square size exactly as the converter brings recorded frames into a replay buffer (centre crop,
//! area resize, CHW, float values 0..255), and the proprioceptive state vector the recorder logs.
//! Training and acting share this layout, so a policy sees on the rig what it learnt from.

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use fowm_camera::frame::PixelFormat;
use fowm_convert::image::{to_square, Rgb};
use fowm_convert::{ReplayBuffer, Stats};
use fowm_record::observation::Observation;

/// The inputs a model was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Camera names, in encoder order (empty for a state-only model).
    pub cameras: Vec<String>,
    /// Square image side.
    pub image_size: usize,
    /// State length (0: no state), the environment state's included.
    pub state_dim: usize,
    /// How many of the state's values, at its end, are the detector's environment state (0:
    /// proprioception only).
    #[serde(default)]
    pub env_dim: usize,
    /// Action length.
    pub action_dim: usize,
    /// Subtracted from each state value before the model sees it (empty: nothing).
    #[serde(default)]
    pub state_shift: Vec<f32>,
    /// Then divided by (empty: 1).
    #[serde(default)]
    pub state_scale: Vec<f32>,
}

impl Layout {
    /// The layout of `buffer`, keeping its images only when `use_images`, standardising states
    /// by the buffer's statistics when `normalize_state`.
    pub fn of_buffer(buffer: &ReplayBuffer, use_images: bool, normalize_state: bool) -> Self {
        let (state_shift, state_scale) = match (&buffer.stats, normalize_state) {
            (Some(st), true) if buffer.state_dim > 0 => standardisation(&st.state),
            _ => (Vec::new(), Vec::new()),
        };
        Layout {
            state_shift,
            state_scale,
            cameras: if use_images {
                buffer.cameras.clone()
            } else {
                Vec::new()
            },
            image_size: buffer.image_size,
            state_dim: buffer.state_dim,
            env_dim: buffer.env_dim,
            action_dim: buffer.action_dim,
        }
    }
}

impl Layout {
    /// This layout standardising states by the statistics of `states` (rows of `state_dim`,
    /// raw), as [`Layout::of_buffer`] standardises by a buffer's.
    pub fn with_state_statistics(&self, states: &[f32]) -> Layout {
        if self.state_dim == 0 || states.len() < self.state_dim {
            return self.clone();
        }
        let values: Vec<f64> = states.iter().map(|&x| x as f64).collect();
        let (state_shift, state_scale) = standardisation(&Stats::of_rows(&values, self.state_dim));
        Layout {
            state_shift,
            state_scale,
            ..self.clone()
        }
    }

    /// Applies the state standardisation to `states` (rows of `state_dim`) in place.
    pub fn normalize_states(&self, states: &mut [f32]) {
        if self.state_shift.is_empty() || self.state_dim == 0 {
            return;
        }
        for row in states.chunks_exact_mut(self.state_dim) {
            for ((x, m), s) in row.iter_mut().zip(&self.state_shift).zip(&self.state_scale) {
                *x = (*x - m) / s;
            }
        }
    }
}

/// Shift and scale from state statistics: the mean, and the deviation floored at 1 so that a
/// constant value (the stuck flag, a fixed orientation) is shifted, not blown up.
fn standardisation(st: &Stats) -> (Vec<f32>, Vec<f32>) {
    (
        st.mean.iter().map(|&m| m as f32).collect(),
        st.std.iter().map(|&s| (s as f32).max(1.0)).collect(),
    )
}

/// An observation as model inputs: per camera [1, 3, S, S], and the state [1, D].
#[derive(Debug)]
pub struct Inputs {
    /// Images, one per camera of the layout.
    pub images: Vec<Tensor>,
    /// The state, if the layout has one.
    pub state: Option<Tensor>,
}

/// Why an observation does not fit a layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the observation does not fit the model: {0}")]
pub struct InputError(pub String);

impl Inputs {
    /// Encodes `obs` for a model of `layout` on `device`.
    pub fn of(obs: &Observation, layout: &Layout, device: Device) -> Result<Self, InputError> {
        let mut images = Vec::with_capacity(layout.cameras.len());
        let s = layout.image_size;
        for cam in &layout.cameras {
            let view = obs.view(cam).ok_or_else(|| {
                InputError(format!(
                    "no frame from camera {cam:?} (the rig has: {})",
                    obs.views
                        .iter()
                        .map(|v| v.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
            let f = &view.color;
            let swap = match f.format {
                PixelFormat::Rgb8 => false,
                PixelFormat::Bgr8 => true,
                PixelFormat::Z16 => {
                    return Err(InputError(format!("camera {cam:?} sent depth as colour")))
                }
            };
            let mut data = Vec::with_capacity(f.width * f.height * 3);
            for row in f.data.chunks(f.stride).take(f.height) {
                for px in row[..f.width * 3].chunks_exact(3) {
                    if swap {
                        data.extend_from_slice(&[px[2], px[1], px[0]]);
                    } else {
                        data.extend_from_slice(px);
                    }
                }
            }
            let img = Rgb {
                width: f.width,
                height: f.height,
                data,
            };
            let hwc = to_square(img, s).map_err(|e| InputError(format!("camera {cam:?}: {e}")))?;
            let t = Tensor::from_slice(&hwc)
                .reshape([s as i64, s as i64, 3])
                .permute([2, 0, 1])
                .unsqueeze(0)
                .to_kind(Kind::Float)
                .to_device(device);
            images.push(t);
        }
        let state = (layout.state_dim > 0)
            .then(|| {
                let mut v = obs.proprio.vector().to_vec();
                if layout.env_dim > 0 {
                    let env = obs.environment.as_ref().ok_or_else(|| {
                        InputError(
                            "the model takes the environment state, and the rig's detector \
                             gave none"
                                .into(),
                        )
                    })?;
                    if env.values.len() != layout.env_dim {
                        return Err(InputError(format!(
                            "the detector {} gives an environment state of {} values, the \
                             model was trained on {}",
                            env.detector,
                            env.values.len(),
                            layout.env_dim
                        )));
                    }
                    v.extend_from_slice(&env.values);
                }
                if v.len() != layout.state_dim {
                    return Err(InputError(format!(
                        "the rig reports a state of {} values, the model was trained on {}",
                        v.len(),
                        layout.state_dim
                    )));
                }
                layout.normalize_states(&mut v);
                Ok(Tensor::from_slice(&v).unsqueeze(0).to_device(device))
            })
            .transpose()?;
        Ok(Inputs { images, state })
    }
}
