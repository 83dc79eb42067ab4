//! Whole runs of the simulated firmware on a synthetic pendulum policy: report figures are
//! present and consistent, every fault gets its documented response, deadlines are enforced.

use firmware_sim::firmware::FilterKind;
use firmware_sim::report::Report;
use firmware_sim::scenario::{Fault, Scenario};
use firmware_sim::sim::{RunOptions, run};
use policy_core::testing::tiny_policy_bytes;

fn pendulum() -> Scenario {
    Scenario::load("pendulum").unwrap()
}

fn go(scenario: Scenario, filter: FilterKind, episodes: u32) -> Report {
    let resolved = scenario.resolve().unwrap();
    let bytes = tiny_policy_bytes();
    run(
        &resolved,
        &bytes,
        &RunOptions {
            episodes,
            filter,
            seed: 7,
            progress: false,
            target: None,
        },
    )
    .unwrap()
}

#[test]
fn report_figures_are_consistent() {
    let r = go(pendulum(), FilterKind::CbfQp, 5);
    assert!(r.passed, "{:?}", r.failures);
    assert_eq!((r.episodes, r.ticks_per_episode, r.violations), (5, 200, 0));
    // The first tick of each episode has no sample yet (one tick of sensor latency).
    assert_eq!(r.fallback_ticks, 5);
    let qp = r.qp.as_ref().unwrap();
    assert_eq!(qp.solves as u64, 5 * 199);
    assert_eq!(r.qp_p99_us, Some(qp.p99_us));
    assert!(qp.median_us <= qp.p99_us && qp.p99_us <= qp.max_us);
    // The embedded filter runs in f32: within its own rounding bound of clarabel's exact
    // answer on every tick, and that bound small.
    assert_eq!(r.embedded_beyond_bound, 0);
    assert!(
        r.embedded_max_diff <= r.embedded_max_bound,
        "{} > {}",
        r.embedded_max_diff,
        r.embedded_max_bound
    );
    assert!(r.embedded_max_bound < 1e-3, "{}", r.embedded_max_bound);
    assert!(r.interventions <= 5 * 199);
    let t = r.timing.unwrap();
    assert_eq!(t.ops.macs, 3 * 16 + 16 * 16 + 16);
    assert_eq!(r.deadline_misses, 0);
    assert!(t.tick_us < t.budget_us);

    let json: serde_json::Value = serde_json::to_value(&r).unwrap();
    for key in [
        "violations",
        "deadline_misses",
        "interventions",
        "qp_p99_us",
        "largest_correction",
        "infeasible_ticks",
    ] {
        assert!(json.get(key).is_some(), "report.json lacks {key}");
    }
    let dir = tempfile::tempdir().unwrap();
    r.write(dir.path()).unwrap();
    let back: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(back, json);
    assert!(
        std::fs::metadata(dir.path().join("trajectory.png"))
            .unwrap()
            .len()
            > 10_000
    );
}

#[test]
fn runs_are_deterministic_and_filters_agree() {
    let a = go(pendulum(), FilterKind::Embedded, 3);
    let b = go(pendulum(), FilterKind::Embedded, 3);
    // NaN marks ticks without a policy action, so compare bit patterns.
    let bits = |r: &Report| format!("{:?}", r.worst);
    assert!(bits(&a) == bits(&b), "two runs with one seed differ");
    let q = go(pendulum(), FilterKind::CbfQp, 3);
    let (ta, tq) = (a.worst.unwrap(), q.worst.unwrap());
    let max_diff = ta
        .u_command
        .iter()
        .zip(&tq.u_command)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(
        max_diff < 1e-5,
        "embedded and clarabel runs diverged by {max_diff}"
    );
    let none = go(pendulum(), FilterKind::None, 3);
    assert!(
        none.qp.is_none()
            && none.interventions == 0
            && none.timing.unwrap().cycles.filter_cycles == 0.0
    );
}

fn with_fault(fault: Fault) -> Scenario {
    let mut s = pendulum();
    s.faults = vec![fault];
    s
}

#[test]
fn a_run_in_which_the_policy_never_acted_fails() {
    // theta reads NaN on every tick: the firmware never has an estimate, so every tick
    // applies the safe action and nothing about the policy is checked.
    let r = go(
        with_fault(Fault::NonFiniteSensor {
            state: "theta".into(),
            start: 0,
            end: 200,
        }),
        FilterKind::Embedded,
        2,
    );
    assert_eq!((r.policy_ticks, r.violations), (0, 0));
    assert!(!r.passed);
    assert!(
        r.failures.iter().any(|f| f.contains("commanded no tick")),
        "{:?}",
        r.failures
    );
}

#[test]
fn a_non_finite_reading_is_predicted_then_the_safe_action() {
    // Within the prediction horizon (10 ticks): the firmware acts on its prediction.
    let r = go(
        with_fault(Fault::NonFiniteSensor {
            state: "thetadot".into(),
            start: 50,
            end: 56,
        }),
        FilterKind::CbfQp,
        4,
    );
    let f = &r.faults[0];
    assert_eq!(
        (f.active_ticks, f.predicted_ticks, f.safe_action_ticks),
        (24, 24, 0)
    );
    assert!(r.passed, "{:?}", r.failures);
    // Longer: after 10 predicted ticks it gives up and applies the safe action until the
    // sensor recovers.
    let r = go(
        with_fault(Fault::NonFiniteSensor {
            state: "thetadot".into(),
            start: 50,
            end: 80,
        }),
        FilterKind::CbfQp,
        4,
    );
    let f = &r.faults[0];
    assert_eq!(f.predicted_ticks, 4 * 10);
    assert_eq!(f.safe_action_ticks, 4 * 20);
}

#[test]
fn a_stuck_sensor_is_detected_against_the_prediction() {
    let r = go(
        with_fault(Fault::StuckSensor {
            state: "theta".into(),
            start: 60,
            end: 68,
        }),
        FilterKind::CbfQp,
        4,
    );
    let f = &r.faults[0];
    assert!(f.predicted_ticks > 0, "a stuck angle was never rejected");
    assert!(r.passed, "{:?}", r.failures);
}

#[test]
fn dropped_samples_are_predicted() {
    let r = go(
        with_fault(Fault::DroppedSamples { start: 30, end: 36 }),
        FilterKind::Embedded,
        4,
    );
    let f = &r.faults[0];
    assert_eq!(
        (f.active_ticks, f.predicted_ticks, f.safe_action_ticks),
        (24, 24, 0)
    );
    assert!(r.passed, "{:?}", r.failures);
}

#[test]
fn a_saturated_actuator_runs_to_the_end() {
    let r = go(
        with_fault(Fault::SaturatedActuator {
            limit: 0.5,
            start: 0,
            end: 200,
        }),
        FilterKind::CbfQp,
        3,
    );
    assert_eq!(r.faults[0].active_ticks, 600);
    let worst = r.worst.unwrap();
    assert!(worst.u_applied.iter().all(|u| u.abs() <= 0.5));
}

#[test]
fn a_corrupted_policy_never_boots() {
    let len = tiny_policy_bytes().len();
    for byte in (0..len).step_by(97).chain([len - 1]) {
        for mask in [0x01u8, 0x80] {
            let r = go(
                with_fault(Fault::CorruptPolicy { byte, mask }),
                FilterKind::CbfQp,
                2,
            );
            assert!(!r.boot.ok, "byte {byte} ^ {mask:#x} booted");
            assert!(r.passed && r.episodes == 0 && r.worst.is_none());
        }
    }
}

#[test]
fn deadline_misses_fail_the_run() {
    let mut s = pendulum();
    s.mcu.clock_hz = Some(1e5);
    let r = go(s, FilterKind::Embedded, 2);
    assert_eq!(r.deadline_misses, 400);
    assert!(!r.passed && r.failures.iter().any(|f| f.contains("deadline")));
}

/// The pendulum deployment on each of the six cores at the clock its board runs: every tick
/// meets its deadline with the 64-64 actor's cost (the fixture's 4,352 MACs) and the filter.
#[test]
fn the_pendulum_deployment_meets_its_deadline_on_every_core_at_its_clock() {
    let policy = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/policies/pendulum-td3-tiny-int8.policy"),
    )
    .unwrap();
    for target in firmware_sim::targets::TARGETS {
        let mut s = pendulum();
        s.mcu.target = target.machine.to_string();
        let resolved = s.resolve().unwrap();
        let r = run(
            &resolved,
            &policy,
            &RunOptions {
                episodes: 2,
                filter: FilterKind::Embedded,
                seed: 0,
                progress: false,
                target: None,
            },
        )
        .unwrap();
        let t = r.timing.unwrap();
        println!(
            "{} at {} MHz: {:.0} us of {:.0} us",
            target.machine,
            target.clock_hz / 1_000_000,
            t.tick_us,
            t.budget_us
        );
        assert!(t.cycles.io_measured, "{}", target.machine);
        assert_eq!(r.deadline_misses, 0, "{}", target.machine);
        assert!(r.passed, "{}: {:?}", target.machine, r.failures);
    }
}

#[test]
fn a_plant_that_is_not_the_model_is_drawn_per_episode_and_the_firmware_keeps_the_model() {
    use firmware_sim::world::World;
    use rand::SeedableRng;
    let mut scenario = Scenario::load("pendulum").unwrap();
    scenario.mismatch.insert("m".into(), [0.7, 1.3]);
    scenario.mismatch.insert("actuator_gain".into(), [0.9, 0.9]);
    let scenario = scenario.resolve().unwrap();
    let draw = |stream: u64| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        rng.set_stream(stream);
        World::start(&scenario, scenario.env.clone(), rng)
            .unwrap()
            .mismatch()
            .to_vec()
    };
    let (a, b) = (draw(0), draw(1));
    assert_eq!(a, draw(0), "the same episode draws the same plant");
    assert_eq!(a[0], ("actuator_gain".to_string(), 0.9));
    assert!(a[1].0 == "m" && (0.7..1.3).contains(&a[1].1), "{a:?}");
    assert_ne!(a[1].1, b[1].1, "each episode draws its own");
    // The heavier plant changes the world, not the firmware's model: the run still boots
    // and its return moves.
    let bytes = std::fs::read("../tests/fixtures/policies/pendulum-td3-tiny.policy").unwrap();
    let options = RunOptions {
        episodes: 5,
        filter: FilterKind::Embedded,
        seed: 0,
        progress: false,
        target: None,
    };
    let nominal = Scenario::load("pendulum").unwrap().resolve().unwrap();
    let r0 = run(&nominal, &bytes, &options)
        .unwrap()
        .task_return
        .unwrap()
        .mean;
    let r1 = run(&scenario, &bytes, &options)
        .unwrap()
        .task_return
        .unwrap()
        .mean;
    assert_ne!(r0, r1);
}
