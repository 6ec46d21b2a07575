//! The TOLD world model of the paper as its reference code defines it
//! (docs/learning-algorithm.md §1): an image encoder per camera and a state encoder whose
//! sigmoid latents are averaged, latent dynamics, a reward head, a deterministic tanh policy, an
//! ensemble of Q functions and a state-value V, with the reference initialisation (orthogonal
//! weights, zero biases, zeroed last layers of the reward head and of every Q).
//!
//! The parameters live in two variable stores: the model's (encoders, dynamics, reward, Qs, V),
//! which one optimiser trains, and the policy's, which has its own optimiser — so the model's
//! optimiser can never move the policy. A [`Target`] holds the EMA copies of the encoders and Qs.

use std::collections::HashMap;

use tch::nn::{self, Init, Module};
use tch::{Device, Kind, Tensor};

/// The networks' sizes and the inputs they take: the `[model]` section of a configuration as it
/// is written (the paper's in [`Architecture::paper`]).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Square image side fed to the encoders (84 in the paper).
    pub image_size: i64,
    /// Latent size L (50).
    pub latent_dim: i64,
    /// Hidden size M of the MLPs (512).
    pub mlp_dim: i64,
    /// Hidden size E of the state encoder (256).
    pub enc_dim: i64,
    /// Channels C of the image encoder's convolutions (32).
    pub num_channels: i64,
    /// Members of the Q ensemble (5; TD-MPC uses 2).
    pub num_q: usize,
    /// Evaluate the ensemble's members together, one batched matmul per layer, and let the
    /// planner score all steps in one call (a speed option, tested equal to the reference's
    /// member-by-member order; a checkpoint keeps the layout it was trained with).
    #[serde(default)]
    pub fused_q: bool,
    /// Feed images to the model (false: state only).
    pub use_images: bool,
    /// Append the detectors' environment state (where the task's objects are, docs/model-report.md
    /// and docs/episode-files.md) to the proprioceptive state the model takes. Every episode it
    /// learns from must have one; a rig provides it live.
    #[serde(default)]
    pub use_env_state: bool,
    /// Standardise each state value by the offline data's mean and std (a std under 1 counts as
    /// 1). The reference feeds its sim state (metres) raw; ours is in millimetres, which would
    /// swamp the state encoder, so our configs turn this on. Off is the reference's behaviour.
    pub normalize_state: bool,
}

impl Architecture {
    /// The paper's sizes, with images and the state standardised.
    pub fn paper() -> Self {
        Architecture {
            image_size: 84,
            latent_dim: 50,
            mlp_dim: 512,
            enc_dim: 256,
            num_channels: 32,
            num_q: 5,
            fused_q: false,
            use_images: true,
            use_env_state: false,
            normalize_state: true,
        }
    }
}

/// One model: its architecture and the data's shapes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelConfig {
    /// Sizes and inputs.
    pub arch: Architecture,
    /// Cameras (each gets its own image encoder); 0 for a state-only model.
    pub cameras: usize,
    /// State length; `None` for an image-only model.
    pub state_dim: Option<i64>,
    /// Action length.
    pub action_dim: i64,
}

impl ModelConfig {
    /// `arch` for `cameras` cameras (none unless it uses images), an optional state and
    /// `action_dim`.
    pub fn new(
        arch: &Architecture,
        cameras: usize,
        state_dim: Option<i64>,
        action_dim: i64,
    ) -> Self {
        ModelConfig {
            cameras: if arch.use_images { cameras } else { 0 },
            arch: arch.clone(),
            state_dim,
            action_dim,
        }
    }

    /// The paper's sizes for `cameras` 84-pixel cameras, an optional state and `action_dim`.
    pub fn paper(cameras: usize, state_dim: Option<i64>, action_dim: i64) -> Self {
        ModelConfig {
            arch: Architecture::paper(),
            cameras,
            state_dim,
            action_dim,
        }
    }

    /// The same model with its Q ensemble evaluated fused (`model.fused_q`).
    pub fn fused(&self) -> Self {
        let mut c = self.clone();
        c.arch.fused_q = true;
        c
    }

    /// Side of the image encoder's last feature map: each convolution (kernels 7, 5, 3, 3,
    /// stride 2, no padding) maps n to ⌊(n − k)/2⌋ + 1.
    pub fn conv_out(&self) -> i64 {
        [7, 5, 3, 3]
            .iter()
            .fold(self.arch.image_size, |n, k| (n - k) / 2 + 1)
    }
}

fn linear(p: nn::Path, i: i64, o: i64) -> nn::Linear {
    nn::linear(
        p,
        i,
        o,
        nn::LinearConfig {
            ws_init: Init::Orthogonal { gain: 1.0 },
            bs_init: Some(Init::Const(0.0)),
            bias: true,
        },
    )
}

/// A linear layer that starts at zero, weight and bias (the reference's last layer of the reward
/// head and of each Q, so both start out predicting 0).
fn zero_linear(p: nn::Path, i: i64, o: i64) -> nn::Linear {
    nn::linear(
        p,
        i,
        o,
        nn::LinearConfig {
            ws_init: Init::Const(0.0),
            bs_init: Some(Init::Const(0.0)),
            bias: true,
        },
    )
}

fn layer_norm(p: nn::Path, n: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![n], Default::default())
}

/// `mlp(in, M, out)`: Linear → LN → Mish → Linear → LN → Mish → Linear.
fn mlp(p: &nn::Path, i: i64, m: i64, o: i64, zero_last: bool) -> nn::Sequential {
    let last = if zero_last {
        zero_linear(p / "2", m, o)
    } else {
        linear(p / "2", m, o)
    };
    nn::seq()
        .add(linear(p / "0", i, m))
        .add(layer_norm(p / "ln0", m))
        .add_fn(|x| x.mish())
        .add(linear(p / "1", m, m))
        .add(layer_norm(p / "ln1", m))
        .add_fn(|x| x.mish())
        .add(last)
}

/// A Q (or V) network: Linear → LN → Tanh → Linear → ELU → Linear.
fn q_net(p: &nn::Path, i: i64, m: i64, zero_last: bool) -> nn::Sequential {
    let last = if zero_last {
        zero_linear(p / "2", m, 1)
    } else {
        linear(p / "2", m, 1)
    };
    nn::seq()
        .add(linear(p / "0", i, m))
        .add(layer_norm(p / "ln0", m))
        .add_fn(|x| x.tanh())
        .add(linear(p / "1", m, m))
        .add_fn(|x| x.elu())
        .add(last)
}

/// The encoders: one per camera and one for the state, their latents averaged.
#[derive(Debug)]
pub struct Encoder {
    images: Vec<nn::Sequential>,
    state: Option<nn::Sequential>,
}

impl Encoder {
    /// Builds the encoders under `p`.
    pub fn new(p: &nn::Path, cfg: &ModelConfig) -> Self {
        let c = cfg.arch.num_channels;
        let conv = |p: nn::Path, i: i64, k: i64| {
            let mut conv = nn::conv2d(
                p,
                i,
                c,
                k,
                nn::ConvConfig {
                    stride: 2,
                    ws_init: Init::Const(0.0),
                    bs_init: Init::Const(0.0),
                    ..Default::default()
                },
            );
            // tch 0.26 creates an orthogonal 4-D weight as its flattened 2-D matrix (the conv then
            // fails); re-initialising in place keeps the shape. ReLU gain √2, as the reference.
            Init::Orthogonal { gain: 2f64.sqrt() }.set(&mut conv.ws);
            conv
        };
        let flat = c * cfg.conv_out() * cfg.conv_out();
        let l = cfg.arch.latent_dim;
        let images = (0..cfg.cameras)
            .map(|i| {
                let p = p / format!("image{i}");
                nn::seq()
                    // uint8 pixel values arrive as floats in 0..255; the net scales them.
                    .add_fn(|x| x / 255.0)
                    .add(conv(&p / "c0", 3, 7))
                    .add_fn(|x| x.relu())
                    .add(conv(&p / "c1", c, 5))
                    .add_fn(|x| x.relu())
                    .add(conv(&p / "c2", c, 3))
                    .add_fn(|x| x.relu())
                    .add(conv(&p / "c3", c, 3))
                    .add_fn(|x| x.relu())
                    .add_fn(|x| x.flatten(1, -1))
                    .add(linear(&p / "out", flat, l))
                    .add(layer_norm(&p / "ln", l))
                    .add_fn(|x| x.sigmoid())
            })
            .collect();
        let state = cfg.state_dim.map(|s| {
            let p = p / "state";
            nn::seq()
                .add(linear(&p / "0", s, cfg.arch.enc_dim))
                .add_fn(|x| x.elu())
                .add(linear(&p / "1", cfg.arch.enc_dim, l))
                .add(layer_norm(&p / "ln", l))
                .add_fn(|x| x.sigmoid())
        });
        Encoder { images, state }
    }

    /// The latent [B, L] of `images` (one [B, 3, H, W] float tensor of 0..255 values per camera)
    /// and `state` ([B, S]). Extra leading dimensions ([T, B, ...]) are folded into the batch and
    /// restored.
    pub fn forward(&self, images: &[Tensor], state: Option<&Tensor>) -> Tensor {
        assert_eq!(
            images.len(),
            self.images.len(),
            "one image batch per camera"
        );
        let _threads = (!images.is_empty()).then(crate::runtime::AllThreads::enter);
        let mut parts = Vec::new();
        for (enc, x) in self.images.iter().zip(images) {
            let dims = x.size();
            let lead = &dims[..dims.len() - 3];
            let flat = x.reshape([
                -1,
                dims[dims.len() - 3],
                dims[dims.len() - 2],
                dims[dims.len() - 1],
            ]);
            let z = enc.forward(&flat);
            let mut shape = lead.to_vec();
            shape.push(-1);
            parts.push(z.reshape(shape.as_slice()));
        }
        if let (Some(enc), Some(s)) = (&self.state, state) {
            parts.push(enc.forward(s));
        }
        assert!(!parts.is_empty(), "the model has no inputs");
        Tensor::stack(&parts, 0).mean_dim(0, false, Kind::Float)
    }
}

/// The model's heads (dynamics, reward, Qs, V) with its encoders, in one variable store.
#[derive(Debug)]
pub struct Heads {
    /// The encoders.
    pub encoder: Encoder,
    dynamics: nn::Sequential,
    reward: nn::Sequential,
    /// Built here (so initialisation draws in the reference's order), then moved to [`Told`].
    qs: Option<QEnsemble>,
    v: nn::Sequential,
}

/// The Q ensemble alone (the target network keeps an EMA copy of it).
#[derive(Debug)]
pub struct QEnsemble {
    members: Members,
}

/// How the members' parameters are laid out.
#[derive(Debug)]
enum Members {
    /// K separate networks evaluated one after another: the reference's layout and order.
    Separate(Vec<nn::Sequential>),
    /// The same K networks with every layer's parameters stacked on a leading K axis, so each
    /// layer of all members is one batched matmul (`model.fused_q`).
    Fused(FusedQs),
}

/// K Q networks (Linear → LN → Tanh → Linear → ELU → Linear) stacked: weights `[K, in, out]`
/// (each member's `nn::Linear` weight transposed, so the batched matmul reads them without a
/// copy), biases and LayerNorm affine parameters `[K, 1, n]`.
#[derive(Debug)]
struct FusedQs {
    w0: Tensor,
    b0: Tensor,
    ln_w: Tensor,
    ln_b: Tensor,
    w1: Tensor,
    b1: Tensor,
    w2: Tensor,
    b2: Tensor,
}

/// LayerNorm's ε (torch's default, which `nn::layer_norm` also uses).
const LN_EPS: f64 = 1e-5;

impl FusedQs {
    /// K members under `p`, initialised as [`q_net`] initialises each: orthogonal weights (per
    /// member), zero biases, unit LayerNorm, and a zeroed last layer.
    fn new(p: &nn::Path, k: i64, i: i64, m: i64) -> Self {
        let zeros = |name: &str, dims: &[i64]| p.var(name, dims, Init::Const(0.0));
        let w0 = zeros("w0", &[k, i, m]);
        let w1 = zeros("w1", &[k, m, m]);
        for j in 0..k {
            // Orthogonal as an [out, in] matrix, stored transposed.
            Init::Orthogonal { gain: 1.0 }.set(&mut w0.get(j).transpose(0, 1));
            Init::Orthogonal { gain: 1.0 }.set(&mut w1.get(j).transpose(0, 1));
        }
        FusedQs {
            w0,
            b0: zeros("b0", &[k, 1, m]),
            ln_w: p.var("ln_w", &[k, 1, m], Init::Const(1.0)),
            ln_b: zeros("ln_b", &[k, 1, m]),
            w1,
            b1: zeros("b1", &[k, 1, m]),
            w2: zeros("w2", &[k, m, 1]),
            b2: zeros("b2", &[k, 1, 1]),
        }
    }

    fn len(&self) -> usize {
        self.w0.size()[0] as usize
    }

    /// All members on `x` [B, in]: [K, B, 1].
    fn all(&self, x: &Tensor) -> Tensor {
        let s = x.size();
        let k = self.w0.size()[0];
        let x = x.unsqueeze(0).expand([k, s[0], s[1]], false);
        let h = self.b0.baddbmm(&x, &self.w0, 1.0, 1.0);
        let m = h.size()[2];
        let h = (h.layer_norm([m], None::<&Tensor>, None::<&Tensor>, LN_EPS, false) * &self.ln_w
            + &self.ln_b)
            .tanh();
        let h = self.b1.baddbmm(&h, &self.w1, 1.0, 1.0).elu();
        self.b2.baddbmm(&h, &self.w2, 1.0, 1.0)
    }

    /// Member `j` alone on `x` [B, in]: [B, 1] (views of its slices, no copies).
    fn member(&self, j: usize, x: &Tensor) -> Tensor {
        let j = j as i64;
        let h = x.matmul(&self.w0.get(j)) + self.b0.get(j);
        let m = h.size()[1];
        let h = h
            .layer_norm(
                [m],
                Some(&self.ln_w.get(j).squeeze_dim(0)),
                Some(&self.ln_b.get(j).squeeze_dim(0)),
                LN_EPS,
                false,
            )
            .tanh();
        let h = (h.matmul(&self.w1.get(j)) + self.b1.get(j)).elu();
        h.matmul(&self.w2.get(j)) + self.b2.get(j)
    }
}

/// The names of a fused ensemble's stacked parameters and, for each, the per-member parameter
/// (under `q{k}.`) that its slice k holds.
const FUSED_NAMES: [(&str, &str); 8] = [
    ("w0", "0.weight"),
    ("b0", "0.bias"),
    ("ln_w", "ln0.weight"),
    ("ln_b", "ln0.bias"),
    ("w1", "1.weight"),
    ("b1", "1.bias"),
    ("w2", "2.weight"),
    ("b2", "2.bias"),
];

/// Converts variables of a separate ensemble (`PREFIX.q{k}.0.weight`, ...) to a fused one's
/// (`PREFIX.fused.w0`, ...), copying everything else unchanged: a faithful model's weights (or
/// optimiser moments, which have the same names) loaded into a `model.fused_q` model.
pub fn fuse_q_variables(vars: &HashMap<String, Tensor>, prefix: &str) -> HashMap<String, Tensor> {
    let member = format!("{prefix}.q");
    let mut out: HashMap<String, Tensor> = vars
        .iter()
        .filter(|(n, _)| !n.starts_with(&member))
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    let k = (0..)
        .take_while(|k| vars.contains_key(&format!("{member}{k}.0.weight")))
        .count();
    if k == 0 {
        return out;
    }
    for (fused, sep) in FUSED_NAMES {
        let parts: Vec<Tensor> = (0..k)
            .map(|j| {
                let t = &vars[&format!("{member}{j}.{sep}")];
                // Biases and LayerNorm parameters are [n], fused [1, n]; weights [out, in],
                // fused [in, out].
                if t.dim() == 1 {
                    t.unsqueeze(0)
                } else {
                    t.transpose(0, 1)
                }
            })
            .collect();
        out.insert(format!("{prefix}.fused.{fused}"), Tensor::stack(&parts, 0));
    }
    out
}

impl QEnsemble {
    /// Builds `cfg.num_q` members under `p`, separate or fused as `cfg.fused_q` says.
    pub fn new(p: &nn::Path, cfg: &ModelConfig) -> Self {
        let i = cfg.arch.latent_dim + cfg.action_dim;
        let members = if cfg.arch.fused_q {
            Members::Fused(FusedQs::new(
                &(p / "fused"),
                cfg.arch.num_q as i64,
                i,
                cfg.arch.mlp_dim,
            ))
        } else {
            Members::Separate(
                (0..cfg.arch.num_q)
                    .map(|k| q_net(&(p / format!("q{k}")), i, cfg.arch.mlp_dim, true))
                    .collect(),
            )
        };
        QEnsemble { members }
    }

    /// Every member's Q(z, a), stacked: [K, B, 1]. Separate members are evaluated one after
    /// another (the reference's order); fused ones together, to the same values up to float
    /// rounding.
    pub fn all(&self, z: &Tensor, a: &Tensor) -> Tensor {
        let x = Tensor::cat(&[z, a], -1);
        match &self.members {
            Members::Separate(qs) => {
                Tensor::stack(&qs.iter().map(|q| q.forward(&x)).collect::<Vec<_>>(), 0)
            }
            Members::Fused(f) => f.all(&x),
        }
    }

    /// The element-wise minimum of members `pair.0` and `pair.1` (the reference draws two distinct
    /// members per call and shares the pair across the batch).
    pub fn min_of(&self, z: &Tensor, a: &Tensor, pair: (usize, usize)) -> Tensor {
        assert_ne!(pair.0, pair.1, "two distinct members");
        let x = Tensor::cat(&[z, a], -1);
        match &self.members {
            Members::Separate(qs) => qs[pair.0].forward(&x).minimum(&qs[pair.1].forward(&x)),
            Members::Fused(f) => f.member(pair.0, &x).minimum(&f.member(pair.1, &x)),
        }
    }

    /// Members.
    pub fn len(&self) -> usize {
        match &self.members {
            Members::Separate(qs) => qs.len(),
            Members::Fused(f) => f.len(),
        }
    }

    /// Whether there are no members.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether the members are fused (`model.fused_q`).
    pub fn is_fused(&self) -> bool {
        matches!(self.members, Members::Fused(_))
    }
}

impl Heads {
    fn new(p: &nn::Path, cfg: &ModelConfig) -> Self {
        let (l, a, m) = (cfg.arch.latent_dim, cfg.action_dim, cfg.arch.mlp_dim);
        let dyn_p = p / "dynamics";
        let dynamics = mlp(&dyn_p, l + a, m, l, false)
            .add(layer_norm(&dyn_p / "ln_out", l))
            .add_fn(|x| x.sigmoid());
        Heads {
            encoder: Encoder::new(&(p / "encoder"), cfg),
            dynamics,
            reward: mlp(&(p / "reward"), l + a, m, 1, true),
            qs: Some(QEnsemble::new(&(p / "qs"), cfg)),
            v: q_net(&(p / "v"), l, m, false),
        }
    }
}

/// The online model: encoders, dynamics, reward, Qs and V in `vars`; the policy in `pi_vars`.
pub struct Told {
    /// Sizes.
    pub cfg: ModelConfig,
    /// The model's parameters (one optimiser).
    pub vars: nn::VarStore,
    /// The policy's parameters (its own optimiser).
    pub pi_vars: nn::VarStore,
    heads: Heads,
    qs: QEnsemble,
    pi: nn::Sequential,
}

impl std::fmt::Debug for Told {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Told")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl Told {
    /// A freshly initialised model on `device`. Initialisation draws from libtorch's generator:
    /// seed it (`tch::manual_seed`) for a reproducible model.
    pub fn new(cfg: ModelConfig, device: Device) -> Self {
        let vars = nn::VarStore::new(device);
        let pi_vars = nn::VarStore::new(device);
        let mut heads = Heads::new(&vars.root(), &cfg);
        let qs = heads.qs.take().expect("built with the heads");
        let root = pi_vars.root();
        let pi = mlp(
            &(&root / "pi"),
            cfg.arch.latent_dim,
            cfg.arch.mlp_dim,
            cfg.action_dim,
            false,
        )
        .add_fn(|x| x.tanh());
        Told {
            cfg,
            vars,
            pi_vars,
            heads,
            qs,
            pi,
        }
    }

    /// The encoders.
    pub fn encoder(&self) -> &Encoder {
        &self.heads.encoder
    }

    /// The latent of an observation (see [`Encoder::forward`]).
    pub fn encode(&self, images: &[Tensor], state: Option<&Tensor>) -> Tensor {
        self.heads.encoder.forward(images, state)
    }

    /// The next latent d(z, a), in (0, 1).
    pub fn next(&self, z: &Tensor, a: &Tensor) -> Tensor {
        self.heads.dynamics.forward(&Tensor::cat(&[z, a], -1))
    }

    /// The predicted reward R(z, a): [B, 1].
    pub fn reward(&self, z: &Tensor, a: &Tensor) -> Tensor {
        self.heads.reward.forward(&Tensor::cat(&[z, a], -1))
    }

    /// The policy's mean action tanh(f(z)).
    pub fn pi(&self, z: &Tensor) -> Tensor {
        self.pi.forward(z)
    }

    /// The online Q ensemble.
    pub fn qs(&self) -> &QEnsemble {
        &self.qs
    }

    /// V(z): [B, 1].
    pub fn v(&self, z: &Tensor) -> Tensor {
        self.heads.v.forward(z)
    }

    /// Parameters per part, by variable-name prefix, for reports and checks.
    pub fn parameter_counts(&self) -> Vec<(String, i64)> {
        let mut parts: Vec<(String, i64)> = Vec::new();
        let vars = self
            .vars
            .variables()
            .into_iter()
            .chain(self.pi_vars.variables());
        for (name, t) in vars {
            let mut it = name.split('.');
            let part = match it.next() {
                Some("encoder") => format!("encoder.{}", it.next().unwrap_or("")),
                Some(p) => p.to_string(),
                None => String::new(),
            };
            let n = t.numel() as i64;
            match parts.iter_mut().find(|(p, _)| *p == part) {
                Some((_, c)) => *c += n,
                None => parts.push((part, n)),
            }
        }
        parts.sort();
        parts
    }
}

/// The target network: EMA copies of the online encoders and Q ensemble (the only parts the
/// reference ever updates or reads from its target).
pub struct Target {
    /// Its parameters.
    pub vars: nn::VarStore,
    /// The encoders.
    pub encoder: Encoder,
    /// The Q ensemble.
    pub qs: QEnsemble,
}

impl Target {
    /// A copy of `model`'s encoders and Qs.
    pub fn of(model: &Told) -> Self {
        let mut vars = nn::VarStore::new(model.vars.device());
        let root = vars.root();
        let encoder = Encoder::new(&(&root / "encoder"), &model.cfg);
        let qs = QEnsemble::new(&(&root / "qs"), &model.cfg);
        vars.freeze();
        let t = Target { vars, encoder, qs };
        t.copy_from(model, 1.0);
        t
    }

    /// θ̄ ← θ̄ + τ·(θ − θ̄) for every encoder and Q parameter (τ = 1 copies).
    pub fn copy_from(&self, model: &Told, tau: f64) {
        let online = model.vars.variables();
        tch::no_grad(|| {
            for (name, mut t) in self.vars.variables() {
                let src = online
                    .get(&name)
                    .unwrap_or_else(|| panic!("online model has {name}"));
                if tau >= 1.0 {
                    t.copy_(src);
                } else {
                    let d = (src - &t) * tau;
                    let _ = t.g_add_(&d);
                }
            }
        });
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn count(m: &Told, part: &str) -> i64 {
        m.parameter_counts()
            .iter()
            .filter(|(p, _)| p == part)
            .map(|(_, n)| n)
            .sum()
    }

    #[test]
    fn parameter_counts_match_the_reference_architecture() {
        // xarm_lift, modality `all`: one 84-pixel camera, state 4, action 4.
        let m = Told::new(ModelConfig::paper(1, Some(4), 4), Device::Cpu);
        assert_eq!(count(&m, "encoder.image0"), 63_414);
        assert_eq!(count(&m, "encoder.state"), 14_230);
        assert_eq!(count(&m, "dynamics"), 318_614);
        assert_eq!(count(&m, "reward"), 293_377);
        assert_eq!(count(&m, "pi"), 292_868);
        assert_eq!(count(&m, "qs"), 1_461_765);
        assert_eq!(count(&m, "v"), 290_305);
        let total: i64 = m.parameter_counts().iter().map(|(_, n)| n).sum();
        assert_eq!(total, 2_734_573);
        // hopper: state 11 only, action 3.
        let h = Told::new(ModelConfig::paper(0, Some(11), 3), Device::Cpu);
        let total: i64 = h.parameter_counts().iter().map(|(_, n)| n).sum();
        assert_eq!(total, 2_668_854);
    }

    #[test]
    fn initialisation_follows_the_reference() {
        tch::manual_seed(0);
        let m = Told::new(ModelConfig::paper(1, Some(4), 4), Device::Cpu);
        let vars = m.vars.variables();
        let zero = |n: &str| vars[n].abs().max().double_value(&[]) == 0.0;
        for k in 0..5 {
            assert!(zero(&format!("qs.q{k}.2.weight")) && zero(&format!("qs.q{k}.2.bias")));
        }
        assert!(zero("reward.2.weight") && zero("reward.2.bias"));
        assert!(!zero("v.2.weight"), "V's last layer is not zeroed");
        for (name, t) in &vars {
            if name.ends_with(".bias") && !name.contains("ln") {
                assert_eq!(t.abs().max().double_value(&[]), 0.0, "{name}");
            }
        }
        // Orthogonal, gain 1: a square layer's W·Wᵀ is the identity.
        let w = &vars["dynamics.1.weight"];
        let eye = Tensor::eye(512, (Kind::Float, Device::Cpu));
        assert!((w.matmul(&w.tr()) - eye).abs().max().double_value(&[]) < 1e-4);
        // Convolutions: rows orthogonal with gain √2.
        let c = vars["encoder.image0.c1.weight"].reshape([32, -1]);
        let g = c.matmul(&c.tr()) - Tensor::eye(32, (Kind::Float, Device::Cpu)) * 2.0;
        assert!(g.abs().max().double_value(&[]) < 1e-4);
    }

    /// A faithful model with every weight random (the zeroed last layers would hide mistakes)
    /// and a fused one holding the same weights.
    pub(crate) fn faithful_and_fused(cfg: ModelConfig) -> (Told, Told) {
        let sep = Told::new(cfg.clone(), Device::Cpu);
        let fus = Told::new(cfg.fused(), Device::Cpu);
        tch::no_grad(|| {
            for (_, mut t) in sep.vars.variables() {
                t.copy_(&(t.randn_like() * 0.2));
            }
            let vars = fuse_q_variables(&sep.vars.variables(), "qs");
            for (name, mut t) in fus.vars.variables() {
                t.copy_(&vars[&name]);
            }
            for (name, mut t) in fus.pi_vars.variables() {
                t.copy_(&sep.pi_vars.variables()[&name]);
            }
        });
        (sep, fus)
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        (a - b).abs().max().double_value(&[])
    }

    #[test]
    fn fused_members_compute_the_separate_members_values_and_gradients() {
        tch::manual_seed(5);
        // A fresh fused ensemble is initialised as the separate one: orthogonal, zero last layer.
        let fresh = QEnsemble::new(
            &nn::VarStore::new(Device::Cpu).root(),
            &ModelConfig::paper(0, Some(6), 3).fused(),
        );
        let Members::Fused(f) = &fresh.members else {
            panic!("fused")
        };
        let w = f.w1.get(3);
        let eye = Tensor::eye(512, (Kind::Float, Device::Cpu));
        assert!(max_diff(&w.tr().matmul(&w), &eye) < 1e-4);
        assert_eq!(f.w2.abs().max().double_value(&[]), 0.0);
        assert!(max_diff(&f.w1.get(0), &f.w1.get(1)) > 0.1, "members differ");
        let (sep, fus) = faithful_and_fused(ModelConfig::paper(0, Some(6), 3));
        assert!(fus.vars.variables().contains_key("qs.fused.w1"));
        assert_eq!(count(&sep, "qs"), count(&fus, "qs"));
        let z = Tensor::rand([40, 50], (Kind::Float, Device::Cpu));
        let a = Tensor::rand([40, 3], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let (qs, qf) = (sep.qs().all(&z, &a), fus.qs().all(&z, &a));
        assert_eq!(qf.size(), [5, 40, 1]);
        assert!(qs.abs().max().double_value(&[]) > 0.1, "non-trivial values");
        assert!(max_diff(&qs, &qf) < 1e-4, "all: {}", max_diff(&qs, &qf));
        let (ms, mf) = (
            sep.qs().min_of(&z, &a, (3, 1)),
            fus.qs().min_of(&z, &a, (3, 1)),
        );
        assert!(max_diff(&ms, &mf) < 1e-4);
        assert!(
            max_diff(&ms, &sep.qs().min_of(&z, &a, (0, 2))) > 1e-3,
            "the pair matters"
        );
        // Gradients of every member's parameters agree too.
        (qs.square().sum(Kind::Float) + ms.sum(Kind::Float)).backward();
        (qf.square().sum(Kind::Float) + mf.sum(Kind::Float)).backward();
        let grads = |m: &Told| -> HashMap<String, Tensor> {
            m.vars
                .variables()
                .into_iter()
                .filter(|(n, _)| n.starts_with("qs."))
                .map(|(n, t)| (n, t.grad()))
                .collect()
        };
        let want = fuse_q_variables(&grads(&sep), "qs");
        let got = grads(&fus);
        assert_eq!(want.len(), 8);
        for (name, g) in &got {
            let d = max_diff(g, &want[name]);
            let scale = g.abs().max().double_value(&[]).max(1e-6);
            assert!(d / scale < 1e-4, "{name}: {d}");
        }
    }

    #[test]
    fn shapes_ranges_and_the_target_copy() {
        tch::manual_seed(1);
        let cfg = ModelConfig::paper(2, Some(8), 4);
        let m = Told::new(cfg, Device::Cpu);
        let img = |b: i64| Tensor::rand([b, 3, 84, 84], (Kind::Float, Device::Cpu)) * 255.0;
        let s = Tensor::randn([6, 8], (Kind::Float, Device::Cpu));
        let z = m.encode(&[img(6), img(6)], Some(&s));
        assert_eq!(z.size(), [6, 50]);
        assert!(z.min().double_value(&[]) > 0.0 && z.max().double_value(&[]) < 1.0);
        let a = Tensor::rand([6, 4], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let n = m.next(&z, &a);
        assert_eq!(n.size(), [6, 50]);
        assert!(n.min().double_value(&[]) > 0.0 && n.max().double_value(&[]) < 1.0);
        assert_eq!(
            m.reward(&z, &a).abs().max().double_value(&[]),
            0.0,
            "the reward head starts at 0"
        );
        assert_eq!(m.qs().all(&z, &a).size(), [5, 6, 1]);
        let pi = m.pi(&z);
        assert!(pi.abs().max().double_value(&[]) < 1.0);
        // A [T, B, ...] stack encodes as T·B images.
        let stacked = m.encode(
            &[
                img(12).reshape([2, 6, 3, 84, 84]),
                img(12).reshape([2, 6, 3, 84, 84]),
            ],
            None,
        );
        assert_eq!(stacked.size(), [2, 6, 50]);

        let target = Target::of(&m);
        let t = &target.vars.variables()["encoder.image1.out.weight"];
        assert!(t.equal(&m.vars.variables()["encoder.image1.out.weight"]));
        tch::no_grad(|| {
            let mut w = m.vars.variables()["encoder.image1.out.weight"].shallow_clone();
            let _ = w.g_add_scalar_(1.0);
        });
        target.copy_from(&m, 0.01);
        let diff = &m.vars.variables()["encoder.image1.out.weight"] - t;
        assert!(
            (diff - 0.99).abs().max().double_value(&[]) < 1e-5,
            "EMA moves 1 % of the way"
        );
    }
}
