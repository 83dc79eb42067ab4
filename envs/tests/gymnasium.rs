//! Replays reference trajectories recorded from Gymnasium itself (tests/fixtures/gymnasium,
//! made by its make_fixtures.py) and requires agreement within 1e-6 on every observation and
//! reward, and identical terminated/truncated flags and episode lengths.

use envs::{Env, EnvId, MAX_OBS_DIM};
use std::path::PathBuf;

const TOLERANCE: f64 = 1e-6;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/gymnasium")
}

struct Row {
    action: Vec<f32>,
    obs: Vec<f32>,
    reward: Option<f64>,
    terminated: bool,
    truncated: bool,
}

fn read_rows(path: &PathBuf, act_dim: usize, obs_dim: usize) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            assert_eq!(cells.len(), 1 + act_dim + obs_dim + 3, "{line}");
            let action = cells[1..=act_dim]
                .iter()
                .filter(|c| !c.is_empty())
                .map(|c| c.parse().unwrap())
                .collect();
            let obs = cells[1 + act_dim..1 + act_dim + obs_dim]
                .iter()
                .map(|c| c.parse().unwrap())
                .collect();
            let tail = &cells[1 + act_dim + obs_dim..];
            Row {
                action,
                obs,
                reward: (!tail[0].is_empty()).then(|| tail[0].parse().unwrap()),
                terminated: tail[1] == "true",
                truncated: tail[2] == "true",
            }
        })
        .collect()
}

struct Case {
    file: String,
    env: EnvId,
    reset: String,
}

fn cases() -> Vec<Case> {
    let text = std::fs::read_to_string(fixtures().join("manifest.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            Case {
                file: cells[0].to_string(),
                env: cells[1].parse().unwrap(),
                reset: cells[2].to_string(),
            }
        })
        .collect()
}

/// Worst absolute deviation of observations and rewards over one case.
fn replay(case: &Case) -> (f64, f64) {
    let spec = case.env.spec();
    let rows = read_rows(&fixtures().join(&case.file), spec.act_dim, spec.obs_dim);
    let mut env = case.env.make();
    let mut obs_buf = [0.0f32; MAX_OBS_DIM];
    let obs = &mut obs_buf[..spec.obs_dim];
    if let Some(seed) = case.reset.strip_prefix("seed:") {
        env.reset(Some(seed.parse().unwrap()), obs).unwrap();
    } else {
        let state: Vec<f64> = case.reset["state:".len()..]
            .split(';')
            .map(|v| v.parse().unwrap())
            .collect();
        env.reset_to_state(&state, obs).unwrap();
    }
    let (mut obs_err, mut reward_err) = (0.0f64, 0.0f64);
    let compare_obs = |ours: &[f32], theirs: &[f32], t: usize| {
        ours.iter()
            .zip(theirs)
            .map(|(a, b)| {
                let d = (f64::from(*a) - f64::from(*b)).abs();
                assert!(d <= TOLERANCE, "{} row {t}: obs {a} vs {b}", case.file);
                d
            })
            .fold(0.0, f64::max)
    };
    obs_err = obs_err.max(compare_obs(obs, &rows[0].obs, 0));
    for (t, row) in rows.iter().enumerate().skip(1) {
        let step = env.step(&row.action, obs).unwrap();
        obs_err = obs_err.max(compare_obs(obs, &row.obs, t));
        let d = (step.reward - row.reward.unwrap()).abs();
        assert!(
            d <= TOLERANCE,
            "{} row {t}: reward {} vs {:?}",
            case.file,
            step.reward,
            row.reward
        );
        reward_err = reward_err.max(d);
        assert_eq!(
            (step.terminated, step.truncated),
            (row.terminated, row.truncated),
            "{} row {t}: flags",
            case.file
        );
        if t + 1 == rows.len() {
            assert!(
                step.done(),
                "{}: Gymnasium ended the episode here",
                case.file
            );
        } else {
            assert!(
                !step.done(),
                "{} row {t}: ended before Gymnasium did",
                case.file
            );
        }
    }
    (obs_err, reward_err)
}

#[test]
fn every_reference_trajectory_agrees_with_gymnasium() {
    let cases = cases();
    assert!(cases.len() >= 10, "fixtures missing");
    for case in &cases {
        let (obs_err, reward_err) = replay(case);
        println!(
            "{}: max |obs error| {obs_err:e}, max |reward error| {reward_err:e}",
            case.file
        );
    }
}

#[test]
fn fixtures_cover_clips_goal_and_truncation() {
    let cases = cases();
    let text = |name: &str| std::fs::read_to_string(fixtures().join(name)).unwrap();
    let pendulum_clipped = cases
        .iter()
        .filter(|c| c.env == EnvId::Pendulum)
        .any(|c| text(&c.file).contains(",8.0,") || text(&c.file).contains(",-8.0,"));
    assert!(
        pendulum_clipped,
        "no pendulum fixture reaches the speed clip"
    );
    let goal = cases
        .iter()
        .filter(|c| c.env == EnvId::MountainCar)
        .any(|c| text(&c.file).trim_end().ends_with("true,false"));
    assert!(goal, "no mountain car fixture reaches the goal");
    let truncated = cases
        .iter()
        .any(|c| text(&c.file).trim_end().ends_with("false,true"));
    assert!(truncated, "no fixture is truncated");
}
