//! Training configurations: every hyperparameter of the paper's table (and the reference code's
//! defaults where the table is silent) in one TOML file per setting — `learn/configs/*.toml` —
//! with any key overridable as `section.key=value`. Unknown keys are refused by name, so a
//! misspelt override cannot silently do nothing.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::model::agent::AgentConfig;
use crate::model::losses::{LossConfig, Objectives, PolicyObjective, ValueTarget};
use crate::model::optim::OptimConfig;
use crate::model::planner::PlannerConfig;
use crate::model::told::{Architecture, ModelConfig};

/// What can be wrong with a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML does not describe a configuration (syntax, an unknown key, a wrong type).
    #[error("config {origin}: {why}")]
    Invalid {
        /// The file or override at fault.
        origin: String,
        /// What is wrong.
        why: String,
    },
}

/// Which learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// The paper's method.
    Fowm,
    /// TD-MPC: 2 Qs, no V or AWR, the TD target from the target Q at π(z′).
    Tdmpc,
    /// IQL: the same encoders with expectile V, Q and an AWR policy, acting with the policy.
    Iql,
}

impl Algorithm {
    /// The settings that define the baseline, applied under the user's own `--set` overrides:
    /// TD-MPC has 2 Qs, no uncertainty penalty and TD-MPC's value target; IQL is model-free
    /// (one-step windows, no latent consistency or reward model, no planning).
    pub fn preset(self) -> &'static [(&'static str, &'static str, &'static str)] {
        match self {
            Algorithm::Fowm => &[],
            Algorithm::Tdmpc => &[
                ("model", "num_q", "2"),
                ("planner", "lambda", "0.0"),
                ("train", "in_sample", "false"),
            ],
            Algorithm::Iql => &[
                ("optim", "horizon", "1"),
                ("loss", "consistency_coef", "0.0"),
                ("loss", "reward_coef", "0.0"),
                ("planner", "lambda", "0.0"),
            ],
        }
    }

    /// Whether it acts by planning (else with the policy's mean action).
    pub fn plans(self) -> bool {
        self != Algorithm::Iql
    }
}

/// Keys a configuration file may leave out (their default applies) that `--set` can still set.
const OPTIONAL_KEYS: &[(&str, &str)] = &[("loss", "absorbing_success")];

/// Applies `section.key=value` overrides to a parsed configuration.
fn apply_overrides(
    table: &mut toml::Table,
    origin: &str,
    overrides: &[String],
) -> Result<(), ConfigError> {
    for o in overrides {
        let (key, value) = o
            .split_once('=')
            .ok_or_else(|| invalid(&format!("--set {o}"), "expected section.key=value"))?;
        let value: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
            Ok(mut t) => t.remove("v").expect("parsed one key"),
            Err(_) => toml::Value::String(value.to_string()),
        };
        let mut parts: Vec<&str> = key.trim().split('.').collect();
        let leaf = parts
            .pop()
            .filter(|l| !l.is_empty())
            .ok_or_else(|| invalid(&format!("--set {o}"), "no key"))?;
        let optional = OPTIONAL_KEYS.contains(&(parts.join(".").as_str(), leaf));
        let mut t = &mut *table;
        for p in parts {
            t = t
                .get_mut(p)
                .and_then(|v| v.as_table_mut())
                .ok_or_else(|| invalid(&format!("--set {o}"), format!("no section {p:?}")))?;
        }
        if !t.contains_key(leaf) && !optional {
            return Err(invalid(
                &format!("--set {o}"),
                format!("no key {key:?} in {origin}"),
            ));
        }
        t.insert(leaf.to_string(), value);
    }
    Ok(())
}

/// Replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayConfig {
    /// PER α.
    pub per_alpha: f64,
    /// PER β.
    pub per_beta: f64,
    /// Balanced offline/online batches when finetuning.
    pub balanced: bool,
    /// The online share of a balanced batch.
    pub online_ratio: f64,
    /// Random-shift augmentation of images.
    pub augment: bool,
    /// The reference's `max_buffer_size`: the offline buffer holds max(its data, this) and the
    /// online one this many transitions, and a full buffer is drawn from without replacement.
    /// (Configurations saved before this key existed read as 10,000, the reference's xArm value.)
    #[serde(default = "default_max_buffer_size")]
    pub max_buffer_size: usize,
}

fn default_max_buffer_size() -> usize {
    10_000
}

/// The training schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Training {
    /// Which learner.
    pub algorithm: Algorithm,
    /// Offline updates.
    pub offline_steps: u64,
    /// Evaluate every this many offline updates.
    pub eval_every: u64,
    /// Evaluation episodes (the tasks' fixed positions).
    pub eval_episodes: usize,
    /// Updates per environment step online (update-to-data ratio).
    pub utd: f64,
    /// In-sample (IQL-style) value learning; false bootstraps from the target Q at π(z′) (TD-MPC).
    pub in_sample: bool,
    /// Seed.
    pub seed: u64,
    /// The share of the offline selection's episodes held out of training, chosen by hashing
    /// their ids (docs/model-report.md); the model report is measured on them. Configurations
    /// written before splits existed read as 0 (nothing held out), so their runs resume as they
    /// ran.
    #[serde(default)]
    pub holdout: f64,
}

/// A whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// What this configuration is for.
    pub description: String,
    /// Model sizes and inputs.
    pub model: Architecture,
    /// Loss constants.
    pub loss: LossConfig,
    /// Optimisation.
    pub optim: OptimConfig,
    /// Replay.
    pub replay: ReplayConfig,
    /// Planning (its discount is the losses' γ).
    pub planner: PlannerConfig,
    /// Schedule.
    pub train: Training,
}

/// The configurations shipped with fowm, by name: (name, TOML).
pub const BUILTIN: [(&str, &str); 7] = [
    ("xarm-real", include_str!("../configs/xarm-real.toml")),
    ("xarm-sim", include_str!("../configs/xarm-sim.toml")),
    ("state", include_str!("../configs/state.toml")),
    ("env", include_str!("../configs/env.toml")),
    ("cpu", include_str!("../configs/cpu.toml")),
    ("cpu-state", include_str!("../configs/cpu-state.toml")),
    ("cpu-env", include_str!("../configs/cpu-env.toml")),
];

fn invalid(origin: &str, why: impl std::fmt::Display) -> ConfigError {
    ConfigError::Invalid {
        origin: origin.to_string(),
        why: why.to_string(),
    }
}

impl TrainConfig {
    /// A built-in configuration by name, or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<(toml::Table, String), ConfigError> {
        let (text, origin) = match BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            Some((n, t)) => (t.to_string(), format!("{n} (built in)")),
            None => {
                let p = Path::new(name_or_path);
                let t = std::fs::read_to_string(p).map_err(|source| ConfigError::Io {
                    path: p.display().to_string(),
                    source,
                })?;
                (t, p.display().to_string())
            }
        };
        let table: toml::Table = text.parse().map_err(|e| invalid(&origin, e))?;
        Ok((table, origin))
    }

    /// `name_or_path` with `overrides` (`section.key=value`, the value in TOML syntax, bare
    /// words taken as strings) applied in order. A baseline's defining settings
    /// ([`Algorithm::preset`]) go in before the overrides, so the overrides win.
    pub fn resolve(name_or_path: &str, overrides: &[String]) -> Result<TrainConfig, ConfigError> {
        let (table, origin) = TrainConfig::load(name_or_path)?;
        TrainConfig::resolve_table(table, &origin, overrides)
    }

    /// This configuration with `overrides` applied (a finetuning run's changes to the
    /// configuration it starts from). Baseline presets are not applied again: they came with
    /// this configuration, and the overrides given on top of them then must not be undone.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<TrainConfig, ConfigError> {
        let origin = "the run's configuration".to_string();
        let text = toml::to_string(self).expect("config serialises");
        let mut table: toml::Table = text.parse().map_err(|e| invalid(&origin, e))?;
        apply_overrides(&mut table, &origin, overrides)?;
        TrainConfig::of_table(table, &origin)
    }

    /// The configuration a finished table describes, checked.
    fn of_table(table: toml::Table, origin: &str) -> Result<TrainConfig, ConfigError> {
        let cfg: TrainConfig = toml::Value::Table(table)
            .try_into()
            .map_err(|e| invalid(origin, e))?;
        cfg.check().map_err(|e| invalid(origin, e))?;
        Ok(cfg)
    }

    fn resolve_table(
        mut table: toml::Table,
        origin: &str,
        overrides: &[String],
    ) -> Result<TrainConfig, ConfigError> {
        let origin = origin.to_string();
        apply_overrides(&mut table, &origin, overrides)?;
        let algorithm: Option<Algorithm> = table
            .get("train")
            .and_then(|t| t.get("algorithm"))
            .and_then(|v| v.clone().try_into().ok());
        if let Some(a) = algorithm.filter(|a| !a.preset().is_empty()) {
            for (section, key, value) in a.preset() {
                if let Some(t) = table.get_mut(*section).and_then(|v| v.as_table_mut()) {
                    let v: toml::Table = format!("v = {value}").parse().expect("preset value");
                    t.insert(key.to_string(), v["v"].clone());
                }
            }
            apply_overrides(&mut table, &origin, overrides)?;
        }
        TrainConfig::of_table(table, &origin)
    }

    /// Rules types cannot express.
    pub fn check(&self) -> Result<(), String> {
        if self.model.num_q < 2 {
            return Err(format!(
                "model.num_q is {}; the ensemble needs at least 2 members",
                self.model.num_q
            ));
        }
        if self.planner.elites > self.planner.samples {
            return Err("planner.elites exceeds planner.samples".into());
        }
        if !(0.0..=1.0).contains(&self.replay.online_ratio) {
            return Err("replay.online_ratio must be within [0, 1]".into());
        }
        if self.optim.batch_size == 0 || self.optim.horizon < 1 {
            return Err("optim.batch_size and optim.horizon must be positive".into());
        }
        if !(0.0..0.5).contains(&self.train.holdout) {
            return Err(format!(
                "train.holdout is {}; it is the share of episodes kept out of training, in [0, 0.5)",
                self.train.holdout
            ));
        }
        Ok(())
    }

    /// The model for `cameras` cameras, a state of `state_dim` and actions of `action_dim`.
    pub fn model_config(
        &self,
        cameras: usize,
        state_dim: Option<i64>,
        action_dim: i64,
    ) -> ModelConfig {
        ModelConfig::new(&self.model, cameras, state_dim, action_dim)
    }

    /// The learner `train.in_sample` and `train.algorithm` choose.
    pub fn objectives(&self) -> Objectives {
        Objectives {
            value_target: if self.train.in_sample {
                ValueTarget::InSample
            } else {
                ValueTarget::PolicyQ
            },
            policy_objective: if self.train.algorithm == Algorithm::Tdmpc {
                PolicyObjective::MaxQ
            } else {
                PolicyObjective::Awr
            },
        }
    }

    /// The update's settings.
    pub fn agent_config(&self) -> AgentConfig {
        AgentConfig {
            loss: self.loss,
            objectives: self.objectives(),
            optim: self.optim,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_config_loads_and_the_paper_values_are_in_them() {
        for (name, _) in BUILTIN {
            TrainConfig::resolve(name, &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        let real = TrainConfig::resolve("xarm-real", &[]).unwrap();
        // The paper's values, and a final success valued as the reference's time-limited
        // episodes value it (docs/learning-algorithm.md §6).
        let mut paper = AgentConfig::paper();
        paper.loss.absorbing_success = true;
        assert_eq!(real.agent_config(), paper);
        assert_eq!(real.planner, PlannerConfig::paper());
        assert_eq!(
            real.model_config(1, Some(8), 4),
            ModelConfig {
                arch: Architecture {
                    image_size: 224,
                    ..Architecture::paper()
                },
                ..ModelConfig::paper(1, Some(8), 4)
            }
        );
        assert_eq!(real.optim.batch_size, 256);
        let sim = TrainConfig::resolve("xarm-sim", &[]).unwrap();
        assert_eq!(
            sim.model_config(1, Some(8), 4),
            ModelConfig::paper(1, Some(8), 4)
        );
    }

    #[test]
    fn overrides_apply_and_mistakes_are_named() {
        let c = TrainConfig::resolve(
            "cpu",
            &[
                "planner.lambda=3".into(),
                "model.num_q=2".into(),
                "train.algorithm=tdmpc".into(),
            ],
        )
        .unwrap();
        assert_eq!(
            (c.planner.lambda, c.model.num_q, c.train.algorithm),
            (3.0, 2, Algorithm::Tdmpc)
        );
        // The TD-MPC preset: 2 Qs, λ 0, TD-MPC's value target and policy loss, unless overridden.
        let t = TrainConfig::resolve("cpu", &["train.algorithm=tdmpc".into()]).unwrap();
        assert_eq!((t.model.num_q, t.planner.lambda), (2, 0.0));
        let a = t.objectives();
        assert_eq!(
            (a.value_target, a.policy_objective, a.learns_v()),
            (ValueTarget::PolicyQ, PolicyObjective::MaxQ, false)
        );
        let i = TrainConfig::resolve("cpu", &["train.algorithm=iql".into()]).unwrap();
        assert_eq!((i.optim.horizon, i.loss.consistency_coef), (1, 0.0));
        assert!(!i.train.algorithm.plans());
        let f = TrainConfig::resolve("cpu", &["train.in_sample=false".into()]).unwrap();
        let a = f.objectives();
        assert_eq!((a.value_target, a.learns_v()), (ValueTarget::PolicyQ, true));
        // Every built-in config values a final success as absorbing; off, the resolved text is
        // the one written before the option existed, so older runs' profiles still match.
        for (name, _) in BUILTIN {
            let c = TrainConfig::resolve(name, &[]).unwrap();
            assert!(c.loss.absorbing_success, "{name}");
            assert!(toml::to_string(&c)
                .unwrap()
                .contains("absorbing_success = true"));
            let off = TrainConfig::resolve(name, &["loss.absorbing_success=false".into()]).unwrap();
            assert!(!off.loss.absorbing_success, "{name}");
            assert!(
                !toml::to_string(&off).unwrap().contains("absorbing"),
                "{name}"
            );
        }
        // A key a file leaves out takes its default (terminal), and `--set` can still set it,
        // but only such a key.
        let dir = tempfile::tempdir().unwrap();
        let own = dir.path().join("own.toml");
        let text: String = include_str!("../configs/cpu.toml")
            .lines()
            .filter(|l| !l.starts_with("absorbing_success"))
            .map(|l| format!("{l}\n"))
            .collect();
        std::fs::write(&own, text).unwrap();
        let own = own.to_str().unwrap();
        assert!(
            !TrainConfig::resolve(own, &[])
                .unwrap()
                .loss
                .absorbing_success
        );
        let on = TrainConfig::resolve(own, &["loss.absorbing_success=true".into()]).unwrap();
        assert!(on.loss.absorbing_success);
        let e = TrainConfig::resolve("cpu", &["planner.absorbing_success=true".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("planner.absorbing_success"), "{e}");
        let e = TrainConfig::resolve("cpu", &["planner.lamda=3".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("planner.lamda"), "{e}");
        let e = TrainConfig::resolve("cpu", &["model.num_q=1".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least 2"), "{e}");
        let e = TrainConfig::resolve("cpu", &["optim.lr=fast".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("lr") || e.contains("invalid type"), "{e}");
        let e = TrainConfig::resolve("no-such-config", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no-such-config"), "{e}");
    }

    #[test]
    fn a_runs_configuration_takes_overrides_without_its_preset_again() {
        let base = TrainConfig::resolve(
            "cpu",
            &["train.algorithm=tdmpc".into(), "model.num_q=5".into()],
        )
        .unwrap();
        assert_eq!(base.model.num_q, 5);
        let next = base.with_overrides(&["train.utd=2".into()]).unwrap();
        assert_eq!(
            (next.model.num_q, next.train.utd),
            (5, 2.0),
            "the user's 5 Qs stay"
        );
        assert_eq!(next.planner.lambda, 0.0);
        let e = base.with_overrides(&["train.udt=2".into()]).unwrap_err();
        assert!(e.to_string().contains("udt"), "{e}");
    }
}
