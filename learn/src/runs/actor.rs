//! A trained model acting on a rig: a [`Policy`] the recorder can drive like any other. It
//! encodes each observation as the model was trained ([`Inputs`]) and either plans (FOWM, TD-MPC:
//! the uncertainty-regularised planner, λ changeable here without retraining) or takes the
//! policy's mean action (IQL, behaviour cloning). Outside evaluation the planner adds its
//! exploration noise.

use tch::Device;

use fowm_record::observation::Observation;
use fowm_record::policy::{Policy, PolicyError};

use crate::data::inputs::{Inputs, Layout};
use crate::model::agent::Agent;
use crate::model::planner::{Planner, PlannerConfig};
use crate::runs::checkpoint::{self, CheckpointError};

/// How the actor picks actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Acting {
    /// Plan with these settings.
    Plan(PlannerConfig),
    /// The policy's mean action.
    Policy,
}

/// A model that acts.
pub struct Actor {
    agent: Agent,
    layout: Layout,
    acting: Acting,
    planner: Option<Planner>,
    /// Evaluation mode: no exploration noise.
    pub eval: bool,
    t0: bool,
    name: String,
    device: Device,
}

impl std::fmt::Debug for Actor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Actor").field("name", &self.name).finish()
    }
}

impl Actor {
    /// `agent`'s model acting on inputs of `layout`; `name` goes into episode metadata.
    pub fn new(agent: Agent, layout: Layout, acting: Acting, eval: bool, name: String) -> Self {
        let device = agent.model.vars.device();
        Actor {
            planner: match acting {
                Acting::Plan(c) => Some(Planner::new(c, agent.cfg.loss.discount)),
                Acting::Policy => None,
            },
            agent,
            layout,
            acting,
            eval,
            t0: true,
            name,
            device,
        }
    }

    /// The checkpoint at `path` (a sidecar) acting as its configuration says, with λ replaced by
    /// `lambda` when given.
    pub fn from_checkpoint(
        path: &std::path::Path,
        device: Device,
        lambda: Option<f64>,
        eval: bool,
    ) -> Result<Self, CheckpointError> {
        Actor::from_checkpoint_acting(path, device, lambda, None, eval)
    }

    /// As [`Actor::from_checkpoint`], with `plan` (when given) choosing between planning and the
    /// policy's mean action instead of the checkpoint's algorithm.
    pub fn from_checkpoint_acting(
        path: &std::path::Path,
        device: Device,
        lambda: Option<f64>,
        plan: Option<bool>,
        eval: bool,
    ) -> Result<Self, CheckpointError> {
        let l = checkpoint::load(path)?;
        let agent = agent_of(&l, device)?;
        let mut planner = l.config.planner;
        if let Some(x) = lambda {
            planner.lambda = x;
        }
        let plans = plan.unwrap_or(l.config.train.algorithm.plans() && !is_bc(&l));
        let acting = if plans {
            Acting::Plan(planner)
        } else {
            Acting::Policy
        };
        let name = match acting {
            Acting::Plan(p) => format!(
                "checkpoint:{}@{}:lambda={}",
                l.meta.run, l.meta.step, p.lambda
            ),
            Acting::Policy => format!("checkpoint:{}@{}:pi", l.meta.run, l.meta.step),
        };
        Ok(Actor::new(agent, l.meta.layout.clone(), acting, eval, name))
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// How it acts.
    pub fn acting(&self) -> Acting {
        self.acting
    }
}

/// Whether a checkpoint holds a behaviour-cloning policy (it acts with π only).
fn is_bc(l: &checkpoint::Loaded) -> bool {
    l.tensors.contains_key(crate::runs::checkpoint::BC_MARKER)
}

/// A fresh agent of the checkpoint's configuration and layout with its weights loaded.
pub fn agent_of(l: &checkpoint::Loaded, device: Device) -> Result<Agent, CheckpointError> {
    let bad = |why: String| CheckpointError::Bad {
        path: l.path.clone(),
        why,
    };
    let lay = &l.meta.layout;
    let mc = l.config.model_config(
        lay.cameras.len(),
        (lay.state_dim > 0).then_some(lay.state_dim as i64),
        lay.action_dim as i64,
    );
    let mut agent =
        Agent::new(mc, l.config.agent_config(), device).map_err(|e| bad(e.to_string()))?;
    agent.load_state(&l.tensors, true).map_err(bad)?;
    Ok(agent)
}

impl Policy for Actor {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self, seed: u64) {
        self.t0 = true;
        tch::manual_seed(seed as i64);
    }

    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, PolicyError> {
        let inputs =
            Inputs::of(obs, &self.layout, self.device).map_err(|e| PolicyError::Failed {
                policy: self.name.clone(),
                why: e.to_string(),
            })?;
        let action = tch::no_grad(|| {
            let z = self
                .agent
                .model
                .encode(&inputs.images, inputs.state.as_ref());
            match &mut self.planner {
                Some(p) => p.plan(&self.agent.model, &z, self.t0, self.eval).action,
                None => self.agent.model.pi(&z).squeeze_dim(0),
            }
        });
        self.t0 = false;
        let v: Vec<f32> =
            Vec::try_from(action.to_device(Device::Cpu).flatten(0, -1)).expect("a float action");
        Ok(v)
    }
}
