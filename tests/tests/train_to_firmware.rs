//! The whole path: train a small policy, export it, and run it as the firmware would, through
//! the safety filter, on a scenario whose bound the unfiltered policy breaks. It is the
//! README's main job, command for command, and the figures the README and BENCHMARKS.md's
//! firmware-sim table quote from it are checked against what it gives.

use firmware_sim::firmware::FilterKind;
use firmware_sim::scenario::Scenario;
use firmware_sim::sim::{RunOptions, run};
use trainer::config::{Config, Overrides};
use trainer::export::{ExportOptions, export_run};
use trainer::train::{Run, RunOptions as TrainOptions};

#[test]
fn trained_policy_runs_filtered_in_the_firmware_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    // The README's main job: `trainer train --env pendulum --preset tiny --algo td3 --steps
    // 10000 --seed 0` (the RLtools configuration), then `trainer export`.
    let cfg = Config::resolve(
        None,
        &Overrides {
            preset: Some(trainer::config::Preset::Tiny),
            env: Some(trainer::environment::EnvName::Native(envs::EnvId::Pendulum)),
            algo: Some(trainer::config::Algo::Td3),
            steps: Some(10_000),
            seed: Some(0),
            ..Overrides::default()
        },
    )
    .unwrap();
    let summary = Run::create(&run_dir, cfg)
        .unwrap()
        .train(&TrainOptions {
            quiet: true,
            threads: 1,
        })
        .unwrap();
    assert!(
        summary.eval_return_mean > -400.0,
        "training failed: {}",
        summary.eval_return_mean
    );

    let policy = dir.path().join("pendulum.policy");
    let parity = export_run(&run_dir, &policy, &ExportOptions::default()).unwrap();
    assert!(
        parity.max_abs_error < 2.0 && parity.int8_return_change.relative.abs() < 0.05,
        "{parity:?}"
    );

    // Loaded from the file's bytes, as the firmware does.
    let bytes = std::fs::read(&policy).unwrap();
    let scenario = Scenario::load("pendulum").unwrap().resolve().unwrap();
    // The README's main job: 100 episodes, seed 0.
    let options = |filter| RunOptions {
        episodes: 100,
        filter,
        seed: 0,
        progress: false,
        target: None,
    };

    let unfiltered = run(&scenario, &bytes, &options(FilterKind::None)).unwrap();
    assert!(
        unfiltered.violations > 0,
        "the scenario should be one the bare policy breaks"
    );
    assert!(!unfiltered.passed);

    let filtered = run(&scenario, &bytes, &options(FilterKind::CbfQp)).unwrap();
    assert!(filtered.passed, "{:?}", filtered.failures);
    assert_eq!((filtered.violations, filtered.deadline_misses), (0, 0));
    assert_eq!(filtered.policy_env, "pendulum");
    assert!(filtered.interventions > 0);
    let qp = filtered.qp.as_ref().unwrap();
    assert_eq!(qp.solves as u64, 100 * 199);
    // The embedded filter (f32, rounding bounded) against clarabel on the exact conditions:
    // never beyond its own bound, and that bound small.
    assert_eq!(filtered.embedded_beyond_bound, 0);
    assert!(filtered.embedded_max_diff <= filtered.embedded_max_bound);
    assert!(filtered.embedded_max_bound < 1e-3);
    // The bound leaves room for the task: the filtered policy's return is no more than 10%
    // worse than the unfiltered one's (returns are negative costs).
    let (with, without) = (
        filtered.task_return.unwrap().mean,
        unfiltered.task_return.unwrap().mean,
    );
    assert!(
        (with - without) / without.abs() > -0.10,
        "filtered {with} against unfiltered {without}"
    );
    let timing = filtered.timing.unwrap();
    assert_eq!(timing.ops.macs, 3 * 64 + 64 * 64 + 64);

    // The README quotes these figures from this job: they must be what it gives.
    let readme = std::fs::read_to_string(e2e_tests::repo_root().join("README.md")).unwrap();
    let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    let quoted = format!(
        "(seed 0: {} violating ticks in {} of 100 episodes, task return {:.1})",
        unfiltered.violations, unfiltered.violation_episodes, without
    );
    assert!(readme.contains(&quoted), "README.md should say {quoted}");
    let better = ((with - without) / without.abs() * 100.0).round();
    let quoted = format!("the task return is {with:.1}, {better}% better");
    assert!(readme.contains(&quoted), "README.md should say {quoted}");

    // And BENCHMARKS.md's firmware-sim table, the job's two rows (the timing columns vary).
    let benchmarks = std::fs::read_to_string(e2e_tests::repo_root().join("BENCHMARKS.md")).unwrap();
    let row = |start: &str| {
        benchmarks
            .lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("BENCHMARKS.md has no row starting {start}"))
            .to_string()
    };
    let job = row("| pendulum, \\|w\\| <= 7.9 rad/s");
    let quoted = format!(
        "| none | {} ({} of 100) | {:.4} rad/s | - | - | {without:.2} |",
        unfiltered.violations, unfiltered.violation_episodes, unfiltered.worst_violation
    );
    assert!(
        job.contains(&quoted),
        "BENCHMARKS.md's row should say {quoted}: {job}"
    );
    let quoted = format!(
        "| same | cbf-qp | **0** | 0 | {} of 19,900 | 0 | **{with:.2}** ({better}% better) |",
        filtered.interventions
    );
    assert!(
        row("| same | cbf-qp | **0** | 0 |").starts_with(&quoted),
        "BENCHMARKS.md should say {quoted}"
    );
}
