//! DDPG learns: the zoo preset (RL-Zoo's Pendulum-v1 settings) with a fixed seed reaches an
//! evaluation return of -250 within 20k steps. (RL-Zoo reports -152 +- 94 for DDPG.)

use trainer::config::{Config, Overrides};
use trainer::train::{Run, RunOptions};

#[test]
fn zoo_preset_learns_pendulum_within_20k_steps() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    let overrides = Overrides {
        seed: Some(0),
        steps: Some(20_000),
        ..Default::default()
    };
    let cfg = Config::resolve(None, &overrides).unwrap();
    let summary = Run::create(&dir, cfg)
        .unwrap()
        .train(&RunOptions {
            quiet: true,
            threads: 1,
        })
        .unwrap();
    println!(
        "zoo seed 0: eval return {:.1} +- {:.1} after {} steps, {:.1} s CPU",
        summary.eval_return_mean, summary.eval_return_std, summary.env_steps, summary.cpu_s
    );
    assert_eq!(summary.updates, 10_000);
    assert!(summary.eval_return_mean >= -250.0, "{summary:?}");
}
