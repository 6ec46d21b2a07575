//! The speed options compute what the plain path computes: an update with the thread split of
//! `fowm_learn::runtime` (encoders on all threads, the heads on one) trains to the same numbers
//! as one on a single thread count. (The fused ensemble's equality is tested beside it, in the
//! agent's and model's unit tests; the allocator and OpenMP settings change no arithmetic.)

use std::collections::HashMap;

use tch::{Device, Kind, Tensor};

use fowm_learn::model::agent::{Agent, AgentConfig};
use fowm_learn::model::losses::Batch;
use fowm_learn::model::told::{Architecture, ModelConfig};
use fowm_learn::runtime::ThreadSplit;

fn cfg() -> ModelConfig {
    ModelConfig {
        arch: Architecture {
            image_size: 64,
            latent_dim: 32,
            mlp_dim: 128,
            enc_dim: 64,
            num_channels: 16,
            normalize_state: false,
            ..Architecture::paper()
        },
        cameras: 1,
        state_dim: Some(4),
        action_dim: 4,
    }
}

fn batch(h: i64, b: i64) -> Batch {
    let f = (Kind::Float, Device::Cpu);
    Batch {
        images: vec![(Tensor::rand([b, 3, 64, 64], f) * 255.0).round()],
        state: Some(Tensor::randn([b, 4], f)),
        next_images: vec![(Tensor::rand([h, b, 3, 64, 64], f) * 255.0).round()],
        next_state: Some(Tensor::randn([h, b, 4], f)),
        action: Tensor::rand([h, b, 4], f) * 2.0 - 1.0,
        reward: Tensor::rand([h, b, 1], f),
        mask: Tensor::ones([h, b, 1], f),
        done: Tensor::zeros([h, b, 1], f),
        weights: Tensor::rand([b], f) + 0.5,
        next_ids: None,
    }
}

#[test]
fn a_thread_split_update_trains_to_the_plain_updates_numbers() {
    tch::manual_seed(4);
    let mut plain = Agent::new(cfg(), AgentConfig::paper(), Device::Cpu).unwrap();
    // Off the initial point, so no term is trivially zero.
    tch::no_grad(|| {
        for (_, mut t) in plain.model.vars.variables() {
            let noise = t.randn_like() * 0.05;
            let _ = t.g_add_(&noise);
        }
    });
    let start: HashMap<String, Tensor> = plain
        .state()
        .into_iter()
        .map(|(n, t)| (n, t.copy()))
        .collect();
    let mut split = Agent::new(cfg(), AgentConfig::paper(), Device::Cpu).unwrap();
    split.load_state(&start, false).unwrap();
    let b = batch(5, 32);
    let mut runs = Vec::new();
    for (agent, threads) in [(&mut plain, None), (&mut split, Some((2, 1)))] {
        match threads {
            Some((encoder, heads)) => ThreadSplit { encoder, heads }.apply(),
            None => ThreadSplit::clear(2),
        }
        let mut stats = Vec::new();
        for i in 0..4 {
            tch::manual_seed(50 + i);
            stats.push(agent.update(&b));
        }
        runs.push(stats);
    }
    ThreadSplit::clear(2);
    for (i, (x, y)) in runs[0].iter().zip(&runs[1]).enumerate() {
        for (what, u, v) in [
            ("total", x.total, y.total),
            ("q", x.q_value, y.q_value),
            ("v", x.v_value, y.v_value),
            ("pi", x.pi, y.pi),
            ("grad norm", x.grad_norm, y.grad_norm),
        ] {
            assert!(
                (u - v).abs() <= 1e-4 * u.abs().max(1e-3),
                "{what} at update {i}: {u} vs {v}"
            );
        }
    }
    let want: HashMap<String, Tensor> = plain.state().into_iter().collect();
    let mut worst = 0.0f64;
    for (name, g) in split.state() {
        let w = &want[&name];
        let scale = w.abs().max().double_value(&[]).max(1e-6);
        worst = worst.max((w - &g).abs().max().double_value(&[]) / scale);
    }
    assert!(worst < 1e-3, "largest relative difference {worst}");
    assert!(
        runs[0][3].total != runs[0][0].total,
        "the updates moved the model"
    );
}

#[test]
fn encoding_each_distinct_frame_once_gives_every_slots_values() {
    use fowm_learn::config::TrainConfig;
    use fowm_learn::data::replay::{window_batch, Prioritized};
    use fowm_learn::model::laps::Laps;
    use fowm_learn::model::losses::model_losses;
    use fowm_learn::model::told::Target;
    use fowm_learn::profile::synthetic_buffer;
    use rand::SeedableRng;

    let cfg = TrainConfig::resolve("cpu", &[]).unwrap();
    // 20 transitions, 32 windows of 5: observations repeat within and across windows.
    let data = Prioritized::offline(synthetic_buffer(&cfg, 4, 5), &cfg.replay);
    let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(2);
    let draw = data.draw(32, &mut rng);
    let deduped = window_batch(&data.buffer, &draw, 5, false, Device::Cpu, &mut rng);
    let ids = deduped.next_ids.clone().expect("ids without augmentation");
    let mut distinct = ids.clone();
    distinct.sort();
    distinct.dedup();
    assert!(
        distinct.len() * 2 < ids.len(),
        "{} of {}",
        distinct.len(),
        ids.len()
    );
    let every = Batch {
        images: deduped.images.iter().map(|t| t.shallow_clone()).collect(),
        state: deduped.state.as_ref().map(|t| t.shallow_clone()),
        next_images: deduped
            .next_images
            .iter()
            .map(|t| t.shallow_clone())
            .collect(),
        next_state: deduped.next_state.as_ref().map(|t| t.shallow_clone()),
        action: deduped.action.shallow_clone(),
        reward: deduped.reward.shallow_clone(),
        mask: deduped.mask.shallow_clone(),
        done: deduped.done.shallow_clone(),
        weights: deduped.weights.shallow_clone(),
        next_ids: None,
    };
    tch::manual_seed(8);
    let mc = cfg.model_config(1, Some(4), 4);
    let agent = Agent::new(mc, cfg.agent_config(), Device::Cpu).unwrap();
    let target = Target::of(&agent.model);
    tch::no_grad(|| {
        for (_, mut t) in target.vars.variables() {
            let noise = t.randn_like() * 0.05;
            let _ = t.g_add_(&noise);
        }
    });
    let losses = |b: &Batch| {
        tch::no_grad(|| {
            model_losses(
                &agent.model,
                &target,
                b,
                &agent.cfg.loss,
                agent.cfg.objectives,
                (1, 3),
                &mut Laps::off(),
            )
        })
    };
    let (x, y) = (losses(&deduped), losses(&every));
    for (name, a, b) in [
        ("consistency", &x.consistency, &y.consistency),
        ("q", &x.q_value, &y.q_value),
        ("v", &x.v_value, &y.v_value),
        ("priorities", &x.priorities, &y.priorities),
    ] {
        let d = (a - b).abs().max().double_value(&[]);
        let scale = b.abs().max().double_value(&[]).max(1e-6);
        assert!(d <= 1e-5 * scale, "{name}: {d} against {scale}");
        assert!(scale > 1e-6, "{name} is not trivially zero");
    }
}
