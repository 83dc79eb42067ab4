//! The paper's Table 1 anchors: iLQG planning with the plant's own model does the tasks and a
//! random policy does not, `trainer baseline` prints what `trainer eval` prints, and
//! `trainer scores` normalises a run's return between the two.

mod common;
use common::TempPath;
use std::process::{Command, Output};
use trainer::baseline::{Controller, evaluate_baseline, normalised_score};
use trainer::eval::EVAL_SEED_BASE;

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn ilqg_swings_the_pendulum_up_and_reaches_and_a_random_policy_does_neither() {
    let mean = |c, env: &str, episodes| {
        evaluate_baseline(c, &env.parse().unwrap(), episodes, EVAL_SEED_BASE)
            .unwrap()
            .eval_return_mean
    };
    // Pendulum: an episode spent upright costs about -120 (the swing-up itself); hanging or
    // spinning, below -900.
    let (ilqg, random) = (
        mean(Controller::Ilqg, "pendulum", 3),
        mean(Controller::Random, "pendulum", 3),
    );
    assert!(
        ilqg > -400.0 && random < -900.0,
        "iLQG {ilqg}, random {random}"
    );
    // Reacher: the fingertip on the target within the first steps.
    let (ilqg, random) = (
        mean(Controller::Ilqg, "reacher", 2),
        mean(Controller::Random, "reacher", 2),
    );
    assert!(
        ilqg > -8.0 && random < -30.0,
        "iLQG {ilqg}, random {random}"
    );
}

#[test]
fn baseline_prints_what_eval_prints_and_refuses_what_it_cannot_plan() {
    let run = |c| {
        json(&trainer(&[
            "baseline",
            "--controller",
            c,
            "--env",
            "pendulum",
            "--episodes",
            "2",
            "--json",
        ]))
    };
    let ilqg = run("ilqg");
    let keys: Vec<&String> = ilqg.as_object().unwrap().keys().collect();
    assert_eq!(
        keys,
        [
            "episodes",
            "eval_return_mean",
            "eval_return_std",
            "returns",
            "seed"
        ]
    );
    assert_eq!(ilqg["seed"], EVAL_SEED_BASE);
    assert_eq!(run("random"), run("random"), "the random policy is seeded");
    assert_eq!(ilqg, run("ilqg"), "the planner is deterministic");

    for (args, needle) in [
        (
            &["--controller", "ilqg", "--env", "gym:Pendulum-v1"][..],
            "gym:Pendulum-v1",
        ),
        (
            &["--controller", "ilqg", "--env", "pixels:pendulum"],
            "no plant state",
        ),
        (
            &[
                "--controller",
                "random",
                "--env",
                "pendulum",
                "--episodes",
                "0",
            ],
            "must be 1 to 100000",
        ),
        (&["--controller", "random", "--env", "walker"], "walker"),
    ] {
        let mut all = vec!["baseline"];
        all.extend_from_slice(args);
        let out = trainer(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.lines().count() == 1,
            "{args:?}: {err}"
        );
    }
}

#[test]
fn scores_normalise_a_runs_final_return_between_random_and_ilqg() {
    let dir = TempPath::new("scores");
    let run = dir.join("tiny");
    let out = trainer(&[
        "train",
        "--preset",
        "tiny",
        "--steps",
        "400",
        "--eval-episodes",
        "2",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = json(&trainer(&[
        "scores",
        dir.to_str().unwrap(),
        "--episodes",
        "2",
        "--json",
    ]));
    let anchors = &table["anchors"][0];
    assert_eq!(anchors["plant"], "pendulum");
    let random = anchors["random"]["eval_return_mean"].as_f64().unwrap();
    let ilqg = anchors["ilqg"]["eval_return_mean"].as_f64().unwrap();
    let row = &table["rows"][0];
    assert_eq!(
        (&row["observation"], &row["seeds"]),
        (&"state".into(), &1.into())
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let final_return = summary["eval_return_mean"].as_f64().unwrap();
    assert_eq!(row["final_iqm"].as_f64().unwrap(), final_return);
    let expected = normalised_score(final_return, random, ilqg);
    assert!((row["score"].as_f64().unwrap() - expected).abs() < 1e-12);
    assert!((expected - (final_return - random) / (ilqg - random)).abs() < 1e-12);

    let empty = TempPath::new("scores-empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = trainer(&["scores", empty.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}
