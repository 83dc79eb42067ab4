//! Property tests over every environment: for random states, seeds and actions (including
//! far out of range), nothing non-finite ever comes out, observations stay inside the declared
//! bounds, and bad inputs are refused without touching the state.

use envs::{Env, EnvError, EnvId, MAX_ACT_DIM, MAX_OBS_DIM};
use proptest::prelude::*;

/// A physically plausible random state for each environment (angles of any winding, speeds
/// beyond the clips, positions beyond the walls).
fn state_strategy(id: EnvId) -> BoxedStrategy<Vec<f64>> {
    match id {
        EnvId::Pendulum => prop::collection::vec(-20.0..20.0f64, 2).boxed(),
        EnvId::MountainCar => (-1.5..0.9f64, -0.1..0.1f64)
            .prop_map(|(p, v)| vec![p, v])
            .boxed(),
        EnvId::CartpoleSwingup => (-2.5..2.5f64, -20.0..20.0f64, -10.0..10.0f64, -30.0..30.0f64)
            .prop_map(|(x, th, xd, thd)| vec![x, th, xd, thd])
            .boxed(),
        EnvId::Reacher => (
            -10.0..10.0f64,
            -4.0..4.0f64,
            -20.0..20.0f64,
            -20.0..20.0f64,
            -0.2..0.2f64,
            -0.2..0.2f64,
        )
            .prop_map(|(a, b, c, d, e, f)| vec![a, b, c, d, e, f])
            .boxed(),
    }
}

fn env_strategy() -> impl Strategy<Value = EnvId> {
    prop::sample::select(EnvId::ALL.to_vec())
}

fn check_obs(id: EnvId, obs: &[f32]) -> Result<(), TestCaseError> {
    let spec = id.spec();
    for (i, o) in obs.iter().enumerate() {
        prop_assert!(o.is_finite(), "{}: obs{i} = {o}", spec.name);
        prop_assert!(
            spec.obs_low[i] <= *o && *o <= spec.obs_high[i],
            "{}: obs{i} = {o} outside [{}, {}]",
            spec.name,
            spec.obs_low[i],
            spec.obs_high[i]
        );
    }
    Ok(())
}

fn episode(
    id: EnvId,
    start: Option<Vec<f64>>,
    seed: u64,
    actions: &[[f32; MAX_ACT_DIM]],
) -> Result<(), TestCaseError> {
    let spec = id.spec();
    let mut env = id.make();
    let mut buf = [0.0f32; MAX_OBS_DIM];
    let obs = &mut buf[..spec.obs_dim];
    match start {
        // An explicit state may lie outside the observation bounds (so may Gymnasium's):
        // the clips apply from the first step on.
        Some(state) => env.reset_to_state(&state, obs).unwrap(),
        None => {
            env.reset(Some(seed), obs).unwrap();
            check_obs(id, obs)?;
        }
    }
    for action in actions {
        let step = env.step(&action[..spec.act_dim], obs).unwrap();
        check_obs(id, obs)?;
        prop_assert!(step.reward.is_finite());
        prop_assert!(env.state().iter().all(|x| x.is_finite()));
        if id == EnvId::CartpoleSwingup {
            prop_assert!((0.0..=1.0).contains(&step.reward));
        }
        if step.done() {
            break;
        }
    }
    Ok(())
}

fn action_strategy() -> impl Strategy<Value = Vec<[f32; MAX_ACT_DIM]>> {
    let component = prop_oneof![-3.0..3.0f32, Just(f32::MAX), Just(f32::MIN), -1e30..1e30f32,];
    prop::collection::vec([component.clone(), component], 1..120)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn random_states_and_actions_stay_finite_and_bounded(
        (id, state) in env_strategy().prop_flat_map(|id| (Just(id), state_strategy(id))),
        actions in action_strategy(),
    ) {
        episode(id, Some(state), 0, &actions)?;
    }

    #[test]
    fn seeded_resets_stay_finite_and_bounded(id in env_strategy(), seed in any::<u64>(), actions in action_strategy()) {
        episode(id, None, seed, &actions)?;
    }

    #[test]
    fn the_same_seed_gives_the_same_episode(id in env_strategy(), seed in any::<u64>(), actions in action_strategy()) {
        let spec = id.spec();
        let run = || {
            let mut env = id.make();
            let mut obs = [0.0f32; MAX_OBS_DIM];
            env.reset(Some(seed), &mut obs[..spec.obs_dim]).unwrap();
            let mut trace = obs.to_vec();
            for a in &actions {
                let s = env.step(&a[..spec.act_dim], &mut obs[..spec.obs_dim]).unwrap();
                trace.extend_from_slice(&obs);
                trace.push(s.reward as f32);
            }
            trace
        };
        prop_assert_eq!(run(), run());
    }

    #[test]
    fn non_finite_actions_are_refused_and_change_nothing(
        id in env_strategy(),
        seed in any::<u64>(),
        bad in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
        slot in 0usize..MAX_ACT_DIM,
    ) {
        let spec = id.spec();
        let mut env = id.make();
        let mut obs = [0.0f32; MAX_OBS_DIM];
        env.reset(Some(seed), &mut obs[..spec.obs_dim]).unwrap();
        let before = env.state().to_vec();
        let mut action = [0.0f32; MAX_ACT_DIM];
        action[slot % spec.act_dim] = bad;
        prop_assert_eq!(
            env.step(&action[..spec.act_dim], &mut obs[..spec.obs_dim]),
            Err(EnvError::NonFiniteAction)
        );
        prop_assert_eq!(env.state(), &before[..]);
        prop_assert_eq!(env.elapsed_steps(), 0);
    }
}

#[test]
fn wrong_lengths_and_non_finite_states_are_typed_errors() {
    for id in EnvId::ALL {
        let spec = id.spec();
        let mut env = id.make();
        let mut obs = [0.0f32; MAX_OBS_DIM + 1];
        assert_eq!(
            env.reset(Some(0), &mut obs[..spec.obs_dim + 1]),
            Err(EnvError::ObservationLength {
                expected: spec.obs_dim,
                got: spec.obs_dim + 1
            })
        );
        env.reset(Some(0), &mut obs[..spec.obs_dim]).unwrap();
        assert_eq!(
            env.step(&[0.0; 3], &mut obs[..spec.obs_dim]),
            Err(EnvError::ActionLength {
                expected: spec.act_dim,
                got: 3
            })
        );
        let state = vec![0.0; spec.state_dim + 1];
        assert_eq!(
            env.reset_to_state(&state, &mut obs[..spec.obs_dim]),
            Err(EnvError::StateLength {
                expected: spec.state_dim,
                got: spec.state_dim + 1
            })
        );
        let mut state = vec![0.0; spec.state_dim];
        state[0] = f64::NAN;
        assert_eq!(
            env.reset_to_state(&state, &mut obs[..spec.obs_dim]),
            Err(EnvError::NonFiniteState)
        );
    }
}

#[test]
fn episodes_truncate_exactly_at_the_time_limit() {
    for id in EnvId::ALL {
        let spec = id.spec();
        let mut env = id.make();
        let mut obs = [0.0f32; MAX_OBS_DIM];
        env.reset(Some(1), &mut obs[..spec.obs_dim]).unwrap();
        let zero = [0.0f32; MAX_ACT_DIM];
        for t in 1..=spec.max_episode_steps {
            let step = env
                .step(&zero[..spec.act_dim], &mut obs[..spec.obs_dim])
                .unwrap();
            assert!(
                !step.terminated,
                "{}: zero action reached a terminal state",
                spec.name
            );
            assert_eq!(
                step.truncated,
                t == spec.max_episode_steps,
                "{} step {t}",
                spec.name
            );
        }
        assert_eq!(env.elapsed_steps(), spec.max_episode_steps);
    }
}
