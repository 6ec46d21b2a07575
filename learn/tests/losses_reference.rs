//! Every loss term of one update, the PER priorities, the policy loss and the gradients match an
//! independent PyTorch eager computation written from docs/learning-algorithm.md
//! (tests/python/reference_losses.py), on the same weights and batch.

use std::path::Path;
use std::process::Command;

use tch::{Device, Kind, Tensor};

use fowm_learn::model::laps::Laps;
use fowm_learn::model::losses::{
    model_losses, policy_loss, policy_loss_max_q, Batch, LossConfig, Objectives, PolicyObjective,
    ValueTarget,
};
use fowm_learn::model::planner::{trajectory_value, PlannerConfig};
use fowm_learn::model::told::{Architecture, ModelConfig, Target, Told};

fn perturb(vars: &tch::nn::VarStore, scale: f64) {
    tch::no_grad(|| {
        for (_, mut t) in vars.variables() {
            let noise = t.randn_like() * scale;
            let _ = t.g_add_(&noise);
        }
    });
}

fn close(name: &str, ours: &Tensor, theirs: &Tensor, tol: f64) {
    assert_eq!(ours.size(), theirs.size(), "{name}: shapes");
    let diff = (ours - theirs).abs().max().double_value(&[]);
    let scale = theirs.abs().max().double_value(&[]).max(1e-3);
    assert!(
        diff <= tol * scale,
        "{name}: max difference {diff} against a scale of {scale}"
    );
}

#[test]
fn losses_and_gradients_match_an_independent_pytorch_computation() {
    tch::manual_seed(7);
    let cfg = ModelConfig {
        arch: Architecture {
            latent_dim: 16,
            mlp_dim: 64,
            enc_dim: 32,
            num_channels: 8,
            normalize_state: false,
            ..Architecture::paper()
        },
        cameras: 1,
        state_dim: Some(4),
        action_dim: 3,
    };
    let model = Told::new(cfg.clone(), Device::Cpu);
    let target = Target::of(&model);
    // Off the initial point, so no term or gradient is trivially zero.
    perturb(&model.vars, 0.05);
    perturb(&model.pi_vars, 0.05);
    perturb(&target.vars, 0.05);

    let (h, b) = (3i64, 8i64);
    let f = (Kind::Float, Device::Cpu);
    let done = Tensor::zeros([h, b, 1], f);
    let _ = done.get(0).get(2).fill_(1.0);
    let _ = done.get(1).get(5).fill_(1.0);
    let mask = Tensor::ones([h, b, 1], f);
    let _ = mask.get(1).get(3).fill_(0.0);
    let batch = Batch {
        images: vec![(Tensor::rand([b, 3, 84, 84], f) * 255.0).round()],
        state: Some(Tensor::randn([b, 4], f)),
        next_images: vec![(Tensor::rand([h, b, 3, 84, 84], f) * 255.0).round()],
        next_state: Some(Tensor::randn([h, b, 4], f)),
        action: Tensor::rand([h, b, 3], f) * 2.0 - 1.0,
        reward: Tensor::randn([h, b, 1], f),
        mask,
        done,
        weights: Tensor::rand([b], f) + 0.5,
        next_ids: None,
    };
    let lc = LossConfig::paper();
    // One pair per "min of two" call, as the reference (its calls cover all H steps); the
    // Python side, which computes step by step, gets that pair at every step.
    let v_pair = (4, 1);
    let pi_pair = (3, 0);
    let v_pairs = [v_pair; 3];
    let pi_pairs = [pi_pair; 3];

    let dir = tempfile::tempdir().unwrap();
    model
        .vars
        .save(dir.path().join("model.safetensors"))
        .unwrap();
    model
        .pi_vars
        .save(dir.path().join("pi.safetensors"))
        .unwrap();
    target
        .vars
        .save(dir.path().join("target.safetensors"))
        .unwrap();
    let named = [
        ("image0", &batch.images[0]),
        ("state", batch.state.as_ref().unwrap()),
        ("next_image0", &batch.next_images[0]),
        ("next_state", batch.next_state.as_ref().unwrap()),
        ("action", &batch.action),
        ("reward", &batch.reward),
        ("mask", &batch.mask),
        ("done", &batch.done),
        ("weights", &batch.weights),
    ];
    let plan_image = (Tensor::rand([1, 3, 84, 84], f) * 255.0).round();
    let plan_state = Tensor::randn([1, 4], f);
    let plan_actions = Tensor::rand([5, 6, 3], f) * 2.0 - 1.0;
    let plan_eps = Tensor::randn([6, 3], f);
    let named: Vec<(&str, &Tensor)> = named
        .into_iter()
        .chain([
            ("plan_image0", &plan_image),
            ("plan_state", &plan_state),
            ("plan_actions", &plan_actions),
            ("plan_eps", &plan_eps),
        ])
        .collect();
    Tensor::write_safetensors(&named, dir.path().join("batch.safetensors")).unwrap();
    let grads = [
        "dynamics.0.weight",
        "encoder.image0.c0.weight",
        "encoder.state.0.weight",
        "qs.q2.0.weight",
        "v.1.weight",
        "reward.0.weight",
        "pi.1.weight",
    ];
    let config = serde_json::json!({
        "horizon": h, "cameras": 1, "num_q": 5, "discount": lc.discount, "rho": lc.rho, "expectile": lc.expectile,
        "awr_beta": lc.awr_beta, "consistency_coef": lc.consistency_coef, "reward_coef": lc.reward_coef,
        "value_coef": lc.value_coef, "v_pairs": v_pairs, "pi_pairs": pi_pairs, "grads": grads,
        "plan_lambdas": [0.0, 1.0, 20.0], "plan_pair": [4, 2],
    });
    std::fs::write(dir.path().join("config.json"), config.to_string()).unwrap();

    // Ours.
    let l = model_losses(
        &model,
        &target,
        &batch,
        &lc,
        Objectives::fowm(),
        v_pair,
        &mut Laps::off(),
    );
    l.backward(&mut Laps::off());
    let p = policy_loss(&model, &target, &l.latents, &batch.action, &lc, pi_pair);
    p.backward();

    // Theirs.
    let out = dir.path().join("out.safetensors");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/reference_losses.py");
    let o = Command::new(fowm_learn::bench::torch_python().expect("the torch venv"))
        .arg(script)
        .arg(dir.path())
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "reference: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let theirs: std::collections::HashMap<String, Tensor> = Tensor::read_safetensors(&out)
        .unwrap()
        .into_iter()
        .collect();

    for (name, ours) in [
        ("consistency", &l.consistency),
        ("reward", &l.reward),
        ("q_value", &l.q_value),
        ("v_value", &l.v_value),
        ("total", &l.total),
        ("priorities", &l.priorities),
    ] {
        close(name, ours, &theirs[name], 1e-4);
    }
    close(
        "objective",
        &l.objective.reshape([1]),
        &theirs["objective"],
        1e-5,
    );
    close("policy", &p.reshape([1]), &theirs["policy"], 1e-5);
    for name in grads {
        let vars = if name.starts_with("pi.") {
            model.pi_vars.variables()
        } else {
            model.vars.variables()
        };
        close(
            &format!("gradient of {name}"),
            &vars[name].grad(),
            &theirs[&format!("grad:{name}")],
            1e-3,
        );
    }
    // TD-MPC's value target and policy loss (the baseline, and the no-in-sample ablation).
    let td = Objectives {
        value_target: ValueTarget::PolicyQ,
        policy_objective: PolicyObjective::MaxQ,
    };
    let l2 =
        tch::no_grad(|| model_losses(&model, &target, &batch, &lc, td, v_pair, &mut Laps::off()));
    for (name, ours) in [
        ("tdmpc:q_value", &l2.q_value),
        ("tdmpc:total", &l2.total),
        ("tdmpc:priorities", &l2.priorities),
    ] {
        close(name, ours, &theirs[name], 1e-4);
    }
    assert_eq!(l2.v_value.abs().sum(Kind::Float).double_value(&[]), 0.0);
    let p2 = tch::no_grad(|| policy_loss_max_q(&model, &l.latents, &lc, pi_pair));
    close(
        "tdmpc:policy",
        &p2.reshape([1]),
        &theirs["tdmpc:policy"],
        1e-5,
    );

    // The planner's trajectory scores, with and without the uncertainty penalty.
    let z0 = tch::no_grad(|| model.encode(&[plan_image.shallow_clone()], Some(&plan_state)));
    for lambda in [0.0, 1.0, 20.0] {
        let pc = PlannerConfig {
            lambda,
            ..PlannerConfig::paper()
        };
        let g = trajectory_value(
            &model,
            &z0,
            &plan_actions,
            &plan_eps,
            (4, 2),
            &pc,
            lc.discount,
        );
        close(
            &format!("planner G at lambda {lambda}"),
            &g,
            &theirs[&format!("plan:{lambda:?}")],
            1e-4,
        );
    }

    // The policy is not moved by the model's objective: its gradient comes from the AWR loss only,
    // and the model's parameters get none from the AWR loss (its weight is detached).
    assert!(l.objective.requires_grad() && !l.latents.requires_grad());
}

/// `loss.absorbing_success` changes only the TD target of a transition whose mask is 0 (a
/// success that ended its episode), to r/(1 − γ): its Q loss is the faithful path's on a batch
/// whose reward there is r/(1 − γ), for both learners; V's and the dynamics' are unchanged, and
/// the reward head still regresses on r.
#[test]
fn an_absorbing_success_is_valued_as_its_reward_forever_and_nothing_else_changes() {
    tch::manual_seed(11);
    let cfg = ModelConfig {
        arch: Architecture {
            latent_dim: 16,
            mlp_dim: 32,
            normalize_state: false,
            ..Architecture::paper()
        },
        cameras: 0,
        state_dim: Some(4),
        action_dim: 3,
    };
    let model = Told::new(cfg, Device::Cpu);
    let target = Target::of(&model);
    perturb(&model.vars, 0.05);
    perturb(&target.vars, 0.05);
    let (h, b) = (3i64, 6i64);
    let f = (Kind::Float, Device::Cpu);
    // Sample 2 succeeds at step 1 and its episode ends there; the others run on.
    let done = Tensor::zeros([h, b, 1], f);
    let _ = done.get(1).get(2).fill_(1.0);
    let mask = Tensor::ones([h, b, 1], f);
    let _ = mask.get(1).get(2).fill_(0.0);
    let reward = Tensor::rand([h, b, 1], f);
    let _ = reward.get(1).get(2).fill_(1.0);
    let batch = |reward: &Tensor| Batch {
        images: Vec::new(),
        state: Some(Tensor::from_slice(&[0.1f32; 24]).reshape([b, 4])),
        next_images: Vec::new(),
        next_state: Some(Tensor::linspace(-1.0, 1.0, h * b * 4, f).reshape([h, b, 4])),
        action: Tensor::linspace(-0.9, 0.9, h * b * 3, f).reshape([h, b, 3]),
        reward: reward.shallow_clone(),
        mask: mask.shallow_clone(),
        done: done.shallow_clone(),
        weights: Tensor::ones([b], f),
        next_ids: None,
    };
    let faithful = LossConfig::paper();
    let absorbing = LossConfig {
        absorbing_success: true,
        ..faithful
    };
    let forever = reward.copy();
    let _ = forever.get(1).get(2).fill_(1.0 / (1.0 - faithful.discount));
    for objectives in [
        Objectives::fowm(),
        Objectives {
            value_target: ValueTarget::PolicyQ,
            policy_objective: PolicyObjective::MaxQ,
        },
    ] {
        let run = |lc: &LossConfig, r: &Tensor| {
            tch::no_grad(|| {
                model_losses(
                    &model,
                    &target,
                    &batch(r),
                    lc,
                    objectives,
                    (1, 3),
                    &mut Laps::off(),
                )
            })
        };
        let on = run(&absorbing, &reward);
        let off = run(&faithful, &reward);
        let by_hand = run(&faithful, &forever);
        close("q_value", &on.q_value, &by_hand.q_value, 1e-5);
        close("priorities", &on.priorities, &by_hand.priorities, 1e-5);
        close("v_value", &on.v_value, &off.v_value, 1e-6);
        close("reward", &on.reward, &off.reward, 1e-6);
        close("consistency", &on.consistency, &off.consistency, 1e-6);
        // Only the sample that succeeded moves, and its target rose.
        let moved = (&on.q_value - &off.q_value).abs().squeeze_dim(-1);
        let moved: Vec<f64> = Vec::try_from(moved.to_kind(Kind::Double)).unwrap();
        for (i, m) in moved.iter().enumerate() {
            assert_eq!(*m > 1e-6, i == 2, "sample {i}: {moved:?}");
        }
    }
    // Off, the option is not written: configurations resolved before it existed are unchanged.
    let text = toml::to_string(&faithful).unwrap();
    assert!(!text.contains("absorbing"), "{text}");
    assert!(toml::to_string(&absorbing)
        .unwrap()
        .contains("absorbing_success = true"));
}
