//! PPO tests that can fail: gradients, exact resume, determinism, learning.

use candle_core::{DType, Tensor};
use rl::pendulum::Pendulum;
use rl::{Arch, PpoConfig, Trainer, VecEnv};

fn tiny(arch: Arch) -> PpoConfig {
    PpoConfig {
        steps_per_env: 6,
        minibatches: 2,
        epochs: 2,
        ..PpoConfig::paper(arch)
    }
}

fn archs() -> [Arch; 2] {
    [
        Arch::Mlp { hidden: vec![5, 4] },
        Arch::Lstm {
            hidden: 3,
            head: vec![4],
        },
    ]
}

fn set_entry(var: &candle_core::Var, i: usize, value: f64) {
    let t = var.as_tensor();
    let mut v = t.flatten_all().unwrap().to_vec1::<f64>().unwrap();
    v[i] = value;
    var.set(&Tensor::from_vec(v, t.shape(), t.device()).unwrap())
        .unwrap();
}

#[test]
fn ppo_loss_gradient_matches_finite_differences() {
    for arch in archs() {
        let mut env = Pendulum::new(4, 3, false);
        let mut trainer = Trainer::new(tiny(arch.clone()), &env, 5, DType::F64).unwrap();
        // One real update first, so the ratio is no longer exactly 1.
        trainer.update(&mut env).unwrap();
        let rollout = trainer.collect(&mut env).unwrap();
        let mb = trainer.minibatches(&rollout).unwrap().remove(0);
        let loss = trainer.loss(&mb).unwrap();
        let grads = loss.total.backward().unwrap();
        let params = trainer.params().to_vec();
        let mut checked = 0;
        for p in &params {
            let g = grads
                .get(p.var.as_tensor())
                .expect("every parameter gets a gradient");
            let g = g.flatten_all().unwrap().to_vec1::<f64>().unwrap();
            let base = p
                .var
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            for i in (0..base.len()).step_by((base.len() / 4).max(1)) {
                let h = 1e-6;
                set_entry(&p.var, i, base[i] + h);
                let up = trainer.loss(&mb).unwrap().total.to_scalar::<f64>().unwrap();
                set_entry(&p.var, i, base[i] - h);
                let down = trainer.loss(&mb).unwrap().total.to_scalar::<f64>().unwrap();
                set_entry(&p.var, i, base[i]);
                let fd = (up - down) / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() <= 1e-6 + 1e-4 * g[i].abs(),
                    "{arch:?} {}[{i}]: autograd {} vs finite difference {fd}",
                    p.name,
                    g[i]
                );
                checked += 1;
            }
        }
        assert!(checked > 20, "checked only {checked} entries");
    }
}

fn weights(t: &Trainer) -> Vec<Vec<f32>> {
    t.params()
        .iter()
        .map(|p| {
            p.var
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect()
}

#[test]
fn resumed_training_equals_uninterrupted_training() {
    let dir = std::env::temp_dir().join(format!("rl-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for arch in archs() {
        let config = PpoConfig {
            normalize_obs: true,
            ..tiny(arch.clone())
        };
        let (k, m) = (3, 2);
        let mut env = Pendulum::new(6, 1, true);
        let mut straight = Trainer::new(config.clone(), &env, 9, DType::F32).unwrap();
        for _ in 0..k + m {
            straight.update(&mut env).unwrap();
        }

        let mut env = Pendulum::new(6, 1, true);
        let mut first = Trainer::new(config.clone(), &env, 9, DType::F32).unwrap();
        for _ in 0..k {
            first.update(&mut env).unwrap();
        }
        let path = dir.join("ckpt.safetensors");
        first.save(&path, &env.to_bytes()).unwrap();
        drop(first);

        let fresh_env = Pendulum::new(6, 77, true); // wrong state: the blob must restore it
        let (mut resumed, blob) = Trainer::load(&path, &fresh_env).unwrap();
        let mut env = Pendulum::from_bytes(&blob).unwrap();
        assert_eq!(resumed.updates(), k as u64);
        for _ in 0..m {
            resumed.update(&mut env).unwrap();
        }
        assert_eq!(
            weights(&resumed),
            weights(&straight),
            "{arch:?}: resumed weights differ"
        );
        assert_eq!(resumed.learning_rate(), straight.learning_rate());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn same_seed_same_training_different_seed_differs() {
    let run = |seed: u64| {
        let mut env = Pendulum::new(4, 2, true);
        let mut t =
            Trainer::new(tiny(Arch::Mlp { hidden: vec![8] }), &env, seed, DType::F32).unwrap();
        for _ in 0..3 {
            t.update(&mut env).unwrap();
        }
        weights(&t)
    };
    assert_eq!(run(1), run(1));
    assert_ne!(run(1), run(2));
}

#[test]
fn a_shrinking_kl_target_settles_the_learning_rate() {
    let run = |scale: Option<f64>| {
        let mut env = Pendulum::new(4, 2, true);
        let mut t = Trainer::new(tiny(Arch::Mlp { hidden: vec![8] }), &env, 3, DType::F32).unwrap();
        let mut rates = Vec::new();
        for _ in 0..4 {
            if let Some(f) = scale {
                t.set_kl_scale(f);
            }
            rates.push(t.update(&mut env).unwrap().learning_rate);
        }
        (rates, weights(&t))
    };
    // A factor of 1 is the configured target: training is unchanged.
    let (plain, plain_weights) = run(None);
    let (one, one_weights) = run(Some(1.0));
    assert_eq!(plain, one);
    assert_eq!(plain_weights, one_weights);
    // A target of zero: every minibatch after the first of an update sees
    // a KL above it, so the rate falls by 1.5× each time, to the floor.
    let (zero, _) = run(Some(0.0));
    assert!(zero.windows(2).all(|w| w[1] < w[0]), "{zero:?}");
    assert!(zero[3] < 1e-3 / 1.5f64.powi(6), "{zero:?}");
    assert!(zero[3] < plain[3], "{zero:?} against {plain:?}");
}

fn weights_f64(t: &Trainer) -> Vec<f64> {
    t.params()
        .iter()
        .flat_map(|p| {
            p.var
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap()
        })
        .collect()
}

#[test]
fn sharded_updates_equal_the_whole_minibatch_s_and_do_not_depend_on_threads() {
    for arch in archs() {
        let run = |shards: usize, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let config = PpoConfig {
                    update_shards: shards,
                    normalize_obs: true,
                    ..tiny(arch.clone())
                };
                let mut env = Pendulum::new(6, 3, true);
                let mut t = Trainer::new(config, &env, 5, DType::F64).unwrap();
                let stats: Vec<f64> = (0..3).map(|_| t.update(&mut env).unwrap().kl).collect();
                (weights_f64(&t), stats)
            })
        };
        let (whole, kl_whole) = run(1, 1);
        let (three, kl_three) = run(3, 1);
        // The same result up to the order of the sums (f64).
        let worst = whole
            .iter()
            .zip(&three)
            .map(|(a, b)| (a - b).abs() / (1.0 + a.abs()))
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-9,
            "{arch:?}: sharded weights differ by {worst:e}"
        );
        for (a, b) in kl_whole.iter().zip(&kl_three) {
            assert!(
                (a - b).abs() < 1e-9 * (1.0 + a.abs()),
                "{arch:?}: kl {a} vs {b}"
            );
        }
        assert_ne!(whole, three, "the shards must change the sums' order");
        // Bit for bit the same on one thread or three: the shard count fixes it.
        assert_eq!(run(3, 3), (three, kl_three), "{arch:?}");
    }
}

#[test]
fn bad_settings_name_the_field() {
    let env = Pendulum::new(2, 0, true);
    let config = PpoConfig {
        minibatches: 0,
        ..tiny(Arch::Mlp { hidden: vec![4] })
    };
    let err = Trainer::new(config, &env, 0, DType::F32)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("minibatches"), "{err}");
    let config = PpoConfig {
        minibatches: 3,
        ..tiny(Arch::Lstm {
            hidden: 4,
            head: vec![],
        })
    };
    let err = Trainer::new(config, &env, 0, DType::F32)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("minibatches") && err.contains("environments"),
        "{err}"
    );
    let config = PpoConfig {
        gamma: 1.5,
        ..tiny(Arch::Mlp { hidden: vec![4] })
    };
    let err = Trainer::new(config, &env, 0, DType::F32)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("gamma"), "{err}");
    // Each shard of an LSTM minibatch needs an environment of its own.
    let config = PpoConfig {
        minibatches: 1,
        update_shards: 3,
        ..tiny(Arch::Lstm {
            hidden: 4,
            head: vec![],
        })
    };
    let err = Trainer::new(config, &env, 0, DType::F32)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("update_shards") && err.contains("environments"),
        "{err}"
    );
    assert_eq!(env.num_envs(), 2);
}

#[test]
fn ppo_learns_pendulum() {
    // 40 updates of 16 envs × 128 steps (82k steps, seconds): the return of
    // the last finished episodes must clearly beat the first ones' (≈ −1200
    // for the initial random policy).
    let mut env = Pendulum::new(rl::pendulum::PENDULUM_ENVS, 3, true);
    let mut trainer = Trainer::new(rl::pendulum::ppo_config(false), &env, 3, DType::F32).unwrap();
    let mut first = None;
    for _ in 0..40 {
        let s = trainer.update(&mut env).unwrap();
        if first.is_none() {
            first = s.mean_episode_return;
        }
    }
    let first = first.expect("episodes end every 200 steps");
    let last = trainer.mean_episode_return().unwrap();
    assert!(
        last > first + 300.0 && last > -800.0,
        "return went from {first:.0} to {last:.0}"
    );
}

/// Pendulum mirrored about the vertical: θ → −θ, θ̇ → −θ̇, torque → −torque.
/// Its observation (cos θ, sin θ, θ̇) mirrors as (cos θ, −sin θ, −θ̇).
struct MirroredPendulum(Pendulum);

impl VecEnv for MirroredPendulum {
    fn num_envs(&self) -> usize {
        self.0.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.0.obs_dim()
    }
    fn critic_obs_dim(&self) -> usize {
        self.0.critic_obs_dim()
    }
    fn action_dim(&self) -> usize {
        self.0.action_dim()
    }
    fn observe(&self) -> (Vec<f32>, Vec<f32>) {
        self.0.observe()
    }
    fn step(&mut self, actions: &[f32]) -> rl::Result<rl::StepOutput> {
        self.0.step(actions)
    }
    fn mirror(&self) -> Option<rl::Mirror> {
        let obs = rl::SignedPermutation {
            source: vec![0, 1, 2],
            sign: vec![1.0, -1.0, -1.0],
        };
        Some(rl::Mirror {
            critic_obs: obs.clone(),
            obs,
            actions: rl::SignedPermutation {
                source: vec![0],
                sign: vec![-1.0],
            },
        })
    }
}

/// A name for a trainer's temporary checkpoint, unique across the parallel tests.
fn trainer_tag(t: &Trainer) -> String {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    format!("{}-{}", t.updates(), N.fetch_add(1, Ordering::Relaxed))
}

/// Symmetry-augmented PPO makes the policy equivariant: after training, the
/// mean action in a mirrored state is the mirrored mean action, far more
/// closely than without it; and a run is bit-identical when repeated.
#[test]
fn symmetry_augmentation_makes_the_policy_equivariant() {
    let asymmetry = |symmetry: Option<rl::ppo::SymmetryConfig>| {
        let config = PpoConfig {
            symmetry,
            normalize_obs: true,
            ..tiny(Arch::Mlp {
                hidden: vec![16, 16],
            })
        };
        let mut env = MirroredPendulum(Pendulum::new(8, 5, true));
        let mut trainer = Trainer::new(config, &env, 4, DType::F32).unwrap();
        for _ in 0..30 {
            trainer.update(&mut env).unwrap();
        }
        let m = env.mirror().unwrap();
        let path = std::env::temp_dir().join(format!(
            "rl-mirror-{}-{}.safetensors",
            std::process::id(),
            trainer_tag(&trainer)
        ));
        trainer.save(&path, &[]).unwrap();
        let mut policy = rl::Policy::load(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let mut worst = 0.0f32;
        let mut scale = 0.0f32;
        for i in 0..50 {
            let th = i as f32 * 0.37 - 9.0;
            let o = vec![th.cos(), th.sin(), (i as f32 * 0.7).sin() * 4.0];
            let a = policy.act(&o).unwrap();
            let b = policy.act(&m.obs.apply_rows(&o)).unwrap();
            worst = worst.max((b[0] + a[0]).abs());
            scale = scale.max(a[0].abs());
        }
        (worst, scale)
    };
    let (plain, plain_scale) = asymmetry(None);
    let sym = Some(rl::ppo::SymmetryConfig {
        augment: true,
        mirror_loss_coef: 1.0,
    });
    let (augmented, _) = asymmetry(sym.clone());
    assert!(plain_scale > 0.05, "the plain policy moved: {plain_scale}");
    assert!(
        augmented < 0.3 * plain,
        "mirror error {augmented} with symmetry against {plain} without"
    );
    assert_eq!(asymmetry(sym.clone()), asymmetry(sym));
}

#[test]
fn symmetry_is_refused_for_recurrent_policies_and_mirrorless_envs() {
    let sym = Some(rl::ppo::SymmetryConfig {
        augment: true,
        mirror_loss_coef: 0.0,
    });
    let lstm = PpoConfig {
        symmetry: sym.clone(),
        ..tiny(archs()[1].clone())
    };
    let env = MirroredPendulum(Pendulum::new(4, 0, true));
    let err = Trainer::new(lstm, &env, 0, DType::F32).err().unwrap();
    assert!(err.to_string().contains("symmetry"), "{err}");
    let mlp = PpoConfig {
        symmetry: sym,
        ..tiny(archs()[0].clone())
    };
    let err = Trainer::new(mlp, &Pendulum::new(4, 0, true), 0, DType::F32)
        .err()
        .unwrap();
    assert!(err.to_string().contains("no mirror"), "{err}");
}
