//! Replay buffer, exploration noise, observation normalisation, soft update, Adam and
//! configuration checks.

use envs::EnvId;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trainer::config::{Config, Overrides, PAPER_CARTPOLE_REWARD_SCALE, Preset};
use trainer::environment::EnvName;
use trainer::nn::{Adam, soft_update};
use trainer::noise::OrnsteinUhlenbeck;
use trainer::replay::{Batch, ReplayBuffer};

#[test]
fn replay_overwrites_oldest_first_and_keeps_tuples_together() {
    let mut buf = ReplayBuffer::new(5, 2, 1);
    for i in 0..12 {
        let x = i as f32;
        buf.push(
            &[x, -x],
            &[x / 100.0],
            f64::from(x) * 10.0,
            &[x + 1.0, -x - 1.0],
            i % 3 == 0,
        );
    }
    assert_eq!(buf.len(), 5);
    // Transitions 7..=11 remain.
    let mut stored: Vec<f32> = buf.observations().chunks(2).map(|o| o[0]).collect();
    stored.sort_by(f32::total_cmp);
    assert_eq!(stored, vec![7.0, 8.0, 9.0, 10.0, 11.0]);
    let mut batch = Batch::new(64, 2, 1);
    buf.sample(&mut ChaCha8Rng::seed_from_u64(3), &mut batch);
    for i in 0..64 {
        let x = batch.obs[2 * i];
        assert_eq!(batch.obs[2 * i + 1], -x);
        assert_eq!(batch.actions[i], x / 100.0);
        assert_eq!(batch.rewards[i], x * 10.0);
        assert_eq!(batch.next_obs[2 * i], x + 1.0);
        assert_eq!(
            batch.terminated[i],
            if (x as i32) % 3 == 0 { 1.0 } else { 0.0 }
        );
    }
}

#[test]
fn replay_samples_uniformly() {
    let n = 10;
    let mut buf = ReplayBuffer::new(n, 1, 1);
    for i in 0..n {
        buf.push(&[i as f32], &[0.0], 0.0, &[0.0], false);
    }
    let mut counts = vec![0u32; n];
    let mut batch = Batch::new(1000, 1, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..100 {
        buf.sample(&mut rng, &mut batch);
        for o in &batch.obs {
            counts[*o as usize] += 1;
        }
    }
    // 100k draws over 10 slots: chi-square with 9 degrees of freedom; 27.9 is its 0.1% tail.
    let expected = 10_000.0;
    let chi2: f64 = counts
        .iter()
        .map(|c| (f64::from(*c) - expected).powi(2) / expected)
        .sum();
    assert!(chi2 < 27.9, "chi-square {chi2} for counts {counts:?}");
}

#[test]
fn ornstein_uhlenbeck_matches_its_closed_form_statistics() {
    for (theta, sigma, dt) in [(0.15, 0.2, 1.0), (0.15, 0.5, 0.01), (1.0, 0.3, 0.1)] {
        let mut ou = OrnsteinUhlenbeck::new(1, theta, sigma, dt);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let burn_in = (20.0 / (theta * dt)) as usize;
        let n = 400_000;
        let mut x = [0.0];
        let (mut sum, mut sum2, mut lag) = (0.0, 0.0, 0.0);
        let mut prev = 0.0;
        for i in 0..burn_in + n {
            ou.sample(&mut rng, &mut x);
            if i >= burn_in {
                sum += x[0];
                sum2 += x[0] * x[0];
                lag += x[0] * prev;
            }
            prev = x[0];
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        let expected = ou.stationary_variance();
        // Samples are correlated, so the effective count is about n theta dt / 2.
        let rel = (var - expected).abs() / expected;
        assert!(
            rel < 0.08,
            "theta {theta} dt {dt}: variance {var} vs {expected}"
        );
        assert!(mean.abs() < 0.1 * expected.sqrt(), "mean {mean}");
        let autocorrelation = (lag / n as f64) / var;
        assert!(
            (autocorrelation - (1.0 - theta * dt)).abs() < 0.02,
            "lag-1 correlation {autocorrelation}"
        );
    }
    let mut ou = OrnsteinUhlenbeck::new(2, 0.15, 0.2, 1.0);
    ou.sample(&mut ChaCha8Rng::seed_from_u64(1), &mut [0.0; 2]);
    ou.reset();
    assert_eq!(ou.state(), &[0.0, 0.0]);
}

#[test]
fn soft_update_moves_targets_by_tau() {
    let mut target = vec![1.0f32, -2.0, 0.0];
    soft_update(&mut target, &[3.0, 2.0, 1.0], 0.25);
    assert_eq!(target, vec![1.5, -1.0, 0.25]);
    let mut same = vec![0.5f32; 3];
    soft_update(&mut same, &[4.0; 3], 1.0);
    assert_eq!(same, vec![4.0; 3]);
}

#[test]
fn adam_matches_its_bias_corrected_formula_over_several_steps() {
    let mut opt = Adam::<f64>::new(1, 0.01);
    let mut p = vec![1.0f64];
    let (mut m, mut v) = (0.0f64, 0.0f64);
    let mut q = 1.0f64;
    for t in 1..=5 {
        let g = 2.0 * q; // gradient of q^2
        m = 0.9 * m + 0.1 * g;
        v = 0.999 * v + 0.001 * g * g;
        let mhat = m / (1.0 - 0.9f64.powi(t));
        let vhat = v / (1.0 - 0.999f64.powi(t));
        q -= 0.01 * mhat / (vhat.sqrt() + 1e-8);
        let grad = 2.0 * p[0];
        opt.step(&mut p, &[grad]);
        assert!((p[0] - q).abs() < 1e-12, "step {t}: {} vs {q}", p[0]);
    }
}

fn refused(o: Overrides) -> String {
    match Config::resolve(None, &o) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("accepted {o:?}"),
    }
}

#[test]
fn bad_values_are_refused_naming_the_field() {
    assert!(
        refused(Overrides {
            actor_lr: Some(-1e-3),
            ..Default::default()
        })
        .contains("`actor_lr`")
    );
    assert!(
        refused(Overrides {
            critic_lr: Some(f64::NAN),
            ..Default::default()
        })
        .contains("`critic_lr`")
    );
    let msg = refused(Overrides {
        buffer_size: Some(10_000_000_000),
        ..Default::default()
    });
    assert!(
        msg.contains("`buffer_size`") && msg.contains("GiB"),
        "{msg}"
    );
    assert!(
        refused(Overrides {
            actor_hidden: Some(vec![100_000, 100_000]),
            ..Default::default()
        })
        .contains("`actor_hidden`")
    );
    assert!(
        refused(Overrides {
            trunk: Some(100_000),
            ..Default::default()
        })
        .contains("`trunk`")
    );
    // The trunk is a layer too: seven hidden layers fit a policy file's eight without it,
    // not with it.
    let seven = Some(vec![16; 7]);
    let with_trunk = refused(Overrides {
        trunk: Some(16),
        actor_hidden: seven.clone(),
        ..Default::default()
    });
    assert!(with_trunk.contains("`actor_hidden`") && with_trunk.contains("after the trunk"));
    let cfg = Config::resolve(
        None,
        &Overrides {
            actor_hidden: seven,
            ..Default::default()
        },
    );
    assert!(cfg.is_ok());
    let msg = refused(Overrides {
        batch_size: Some(5_000),
        buffer_size: Some(1_000),
        ..Default::default()
    });
    assert!(
        msg.contains("`batch_size`") && msg.contains("buffer_size"),
        "{msg}"
    );
    assert!(
        refused(Overrides {
            tau: Some(0.0),
            ..Default::default()
        })
        .contains("`tau`")
    );
    assert!(
        refused(Overrides {
            gamma: Some(1.0),
            ..Default::default()
        })
        .contains("`gamma`")
    );
    assert!(
        refused(Overrides {
            critic_hidden: Some(vec![64]),
            ..Default::default()
        })
        .contains("`critic_hidden`")
    );
}

#[test]
fn a_preset_in_a_toml_file_is_honoured_and_a_flag_goes_over_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.toml");
    std::fs::write(&file, "preset = \"paper\"\nsteps = 500\n").unwrap();
    let cfg = Config::resolve(Some(&file), &Overrides::default()).unwrap();
    assert_eq!(
        (cfg.preset, cfg.batch_size, cfg.tau),
        (Preset::Paper, 64, 1e-3)
    );
    assert_eq!(cfg.steps, 500);
    let flags = Overrides {
        preset: Some(Preset::Tiny),
        ..Default::default()
    };
    let cfg = Config::resolve(Some(&file), &flags).unwrap();
    assert_eq!(
        (cfg.preset, cfg.batch_size, cfg.steps),
        (Preset::Tiny, 100, 500)
    );
    std::fs::write(&file, "preset = \"fast\"\n").unwrap();
    let err = Config::resolve(Some(&file), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("preset") && err.contains("fast"), "{err}");
    std::fs::write(&file, "env = \"walker\"\n").unwrap();
    let err = Config::resolve(Some(&file), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("walker"), "{err}");
}

#[test]
fn the_drq_preset_scales_pendulum_and_reacher_rewards_and_repeats_actions_per_task() {
    let drq_on = |env: &str, scale: Option<f64>| {
        let flags = Overrides {
            preset: Some(Preset::Drq),
            env: Some(env.parse().unwrap()),
            reward_scale: scale,
            ..Default::default()
        };
        let cfg = Config::resolve(None, &flags).unwrap();
        (cfg.reward_scale, cfg.env.to_string())
    };
    let (scale, env) = drq_on("pixels:pendulum", None);
    assert_eq!(scale, 1.0 / envs::pendulum::MAX_STEP_COST);
    assert_eq!(env, "pixels:pendulum");
    assert_eq!(drq_on("pixels:pendulum", Some(1.0)).0, 1.0);
    let cartpole = drq_on("pixels:cartpole-swingup", None);
    assert_eq!(cartpole, (1.0, "pixels:cartpole-swingup@8".to_string()));
    let reacher = drq_on("pixels:reacher", None);
    assert_eq!(
        reacher,
        (
            1.0 / envs::reacher::MAX_STEP_COST,
            "pixels:reacher@4".to_string()
        )
    );
    assert_eq!(drq_on("pixels:mountain-car", None).0, 1.0);
    assert_eq!(drq_on("pixels:reacher@3", None).1, "pixels:reacher@3");
    // The repeat is the task's: other presets keep the paper's.
    let flags = Overrides {
        preset: Some(Preset::Pixels),
        env: Some("pixels:cartpole-swingup".parse().unwrap()),
        ..Default::default()
    };
    let pixels = Config::resolve(None, &flags).unwrap();
    assert_eq!(pixels.env.spec().unwrap().max_episode_steps, 334);
}

#[test]
fn the_paper_preset_scales_cartpole_rewards_unless_a_file_or_flag_says_otherwise() {
    let paper_on = |env: EnvId, scale: Option<f64>| {
        let flags = Overrides {
            preset: Some(Preset::Paper),
            env: Some(EnvName::Native(env)),
            reward_scale: scale,
            ..Default::default()
        };
        Config::resolve(None, &flags).unwrap().reward_scale
    };
    assert_eq!(
        paper_on(EnvId::CartpoleSwingup, None),
        PAPER_CARTPOLE_REWARD_SCALE
    );
    assert_ne!(PAPER_CARTPOLE_REWARD_SCALE, 1.0);
    assert_eq!(paper_on(EnvId::CartpoleSwingup, Some(1.0)), 1.0);
    assert_eq!(paper_on(EnvId::Pendulum, None), 1.0);
    assert_eq!(paper_on(EnvId::Reacher, None), 1.0);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.toml");
    std::fs::write(&file, "env = \"cartpole-swingup\"\nreward_scale = 2.0\n").unwrap();
    let flags = Overrides {
        preset: Some(Preset::Paper),
        ..Default::default()
    };
    assert_eq!(
        Config::resolve(Some(&file), &flags).unwrap().reward_scale,
        2.0
    );
    // Other presets keep unscaled rewards on cartpole.
    let zoo = Overrides {
        env: Some(EnvName::Native(EnvId::CartpoleSwingup)),
        ..Default::default()
    };
    assert_eq!(Config::resolve(None, &zoo).unwrap().reward_scale, 1.0);
}

#[test]
fn toml_files_layer_over_presets_and_flags_over_files() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.toml");
    std::fs::write(&file, "algo = \"td3\"\nactor_lr = 3e-4\nbatch_size = 128\n").unwrap();
    let cfg = Config::resolve(
        Some(&file),
        &Overrides {
            batch_size: Some(64),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((cfg.actor_lr, cfg.batch_size, cfg.gamma), (3e-4, 64, 0.98));
    // algo = td3 switches on TD3's three fixes.
    assert!(cfg.twin_critics && cfg.policy_delay == 2 && cfg.target_policy_noise == 0.2);
    // The saved form reads back to the same configuration.
    assert_eq!(Config::from_toml(&cfg.to_toml()).unwrap(), cfg);
    std::fs::write(&file, "actor_lrr = 1.0\n").unwrap();
    let err = Config::resolve(Some(&file), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("actor_lrr") && err.contains("run.toml"),
        "{err}"
    );
    std::fs::write(&file, "batch_size = \"big\"\n").unwrap();
    let err = Config::resolve(Some(&file), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("batch_size") || err.contains("invalid type"),
        "{err}"
    );
}
