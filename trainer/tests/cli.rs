//! The `trainer` command as a user runs it: output against Gymnasium's own trajectories, and
//! one-line errors with exit code 2 for bad input.

mod common;
use common::TempPath;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/gymnasium")
        .join(name)
}

fn scratch(name: &str, contents: &str) -> TempPath {
    let path = TempPath::new(name);
    std::fs::write(&path, contents).unwrap();
    path
}

/// The action column(s) of a fixture, one action per line.
fn actions_of(csv: &str, act_dim: usize) -> String {
    csv.lines()
        .skip(2)
        .map(|l| {
            l.split(',')
                .skip(1)
                .take(act_dim)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn assert_csv_close(ours: &str, theirs: &str) {
    let (ours, theirs): (Vec<&str>, Vec<&str>) = (ours.lines().collect(), theirs.lines().collect());
    assert_eq!(ours.len(), theirs.len(), "row counts differ");
    assert_eq!(ours[0], theirs[0], "headers differ");
    for (a, b) in ours.iter().zip(&theirs).skip(1) {
        for (x, y) in a.split(',').zip(b.split(',')) {
            match (x.parse::<f64>(), y.parse::<f64>()) {
                (Ok(x), Ok(y)) => assert!((x - y).abs() <= 1e-6, "{a}\n{b}"),
                _ => assert_eq!(x, y, "{a}\n{b}"),
            }
        }
    }
}

#[test]
fn rollout_from_a_state_reproduces_gymnasium() {
    let expected = std::fs::read_to_string(fixture("pendulum_smooth.csv")).unwrap();
    let actions = scratch("pendulum_actions.csv", &actions_of(&expected, 1));
    let out = trainer(&[
        "rollout",
        "--env",
        "pendulum",
        "--init-state",
        "0.8605556614246863,-0.4604265724722594",
        "--actions",
        actions.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_csv_close(&String::from_utf8(out.stdout).unwrap(), &expected);
}

#[test]
fn rollout_from_a_seed_reproduces_gymnasium_and_stops_at_the_goal() {
    let expected = std::fs::read_to_string(fixture("mountain_car_overdrive_goal.csv")).unwrap();
    // Extra actions after the goal must not be used: the episode has terminated.
    let actions = format!("{}\n1.0\n1.0\n", actions_of(&expected, 1));
    let actions = scratch("car_actions.csv", &actions);
    let out = trainer(&[
        "rollout",
        "--env",
        "mountain-car",
        "--seed",
        "3",
        "--actions",
        actions.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_csv_close(&stdout, &expected);
    assert!(stdout.trim_end().ends_with(",true,false"));
}

#[test]
fn rollout_prints_every_action_column_for_two_dimensional_actions() {
    let actions = scratch("reacher_actions.csv", "0.5,-0.5\n1,1\n");
    let out = trainer(&[
        "rollout",
        "--env",
        "reacher",
        "--seed",
        "1",
        "--actions",
        actions.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    let mut lines = stdout.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,action0,action1,obs0,obs1,obs2,obs3,obs4,obs5,obs6,obs7,obs8,obs9,reward,terminated,truncated"
    );
    assert!(lines.next().unwrap().starts_with("-1,,,"));
    assert!(lines.next().unwrap().starts_with("0,0.5,-0.5,"));
    assert_eq!(stdout.lines().count(), 4);
}

#[test]
fn bad_input_is_one_line_on_stderr_and_exit_code_2() {
    let good = scratch("good.csv", "0.5\n");
    let bad_line = scratch("bad.csv", "0.5\n0.1,0.2\n");
    let nan_line = scratch("nan.csv", "0.5\nnan\n");
    let (good, bad_line, nan_line) = (
        good.to_str().unwrap(),
        bad_line.to_str().unwrap(),
        nan_line.to_str().unwrap(),
    );
    let full = TempPath::new("full");
    std::fs::create_dir_all(&full).unwrap();
    std::fs::write(full.join("keep.txt"), "mine").unwrap();
    let full = full.to_str().unwrap();
    let cases: [(&[&str], &str); 11] = [
        (
            &[
                "rollout",
                "--env",
                "pendulum",
                "--actions",
                good,
                "--render",
                full,
            ],
            "is not empty; frames go into a new or empty folder",
        ),
        (
            &[
                "rollout",
                "--env",
                "gym:Pendulum-v1",
                "--actions",
                good,
                "--render",
                "/tmp/frames",
            ],
            "--render draws the built-in plants only",
        ),
        (
            &["rollout", "--env", "walker", "--actions", good],
            "unknown environment \"walker\"; expected one of pendulum",
        ),
        // The workspace's trainer is built without the `gym` feature.
        (
            &["rollout", "--env", "gym:Pendulum-v1", "--actions", good],
            "built without Gymnasium support; build it with `--features gym`",
        ),
        (
            &[
                "rollout",
                "--env",
                "pendulum",
                "--init-state",
                "1,2,3",
                "--actions",
                good,
            ],
            "state has 3 components",
        ),
        (
            &[
                "rollout",
                "--env",
                "pendulum",
                "--init-state",
                "1,x",
                "--actions",
                good,
            ],
            "'x' is not a number",
        ),
        (
            &[
                "rollout",
                "--env",
                "pendulum",
                "--init-state",
                "1e300,1e300",
                "--actions",
                good,
            ],
            "beyond 1e6",
        ),
        (
            &["rollout", "--env", "pendulum", "--actions", "/dev/zero"],
            "not a regular file",
        ),
        (
            &[
                "rollout",
                "--env",
                "pendulum",
                "--actions",
                "/nonexistent/actions.csv",
            ],
            "/nonexistent/actions.csv",
        ),
        (
            &["rollout", "--env", "pendulum", "--actions", bad_line],
            "line 2: expected 1 comma-separated value(s), found 2",
        ),
        (
            &["rollout", "--env", "pendulum", "--actions", nan_line],
            "line 2: 'nan' is not a finite number",
        ),
    ];
    for (args, needle) in cases {
        let out = trainer(args);
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(
            out.stdout.is_empty(),
            "{args:?} printed a partial trajectory"
        );
    }
    assert_eq!(
        std::fs::read_dir(full).unwrap().count(),
        1,
        "frames beside the user's file"
    );
}

#[test]
fn rollout_render_writes_a_png_of_every_state() {
    use envs::Env;
    use envs::render::{Frame, Render, SIDE};
    let actions = scratch("swing.csv", "2.0\n2.0\n-2.0\n");
    let dir = TempPath::new("frames");
    let frames = dir.join("pendulum");
    let out = trainer(&[
        "rollout",
        "--env",
        "pendulum",
        "--init-state",
        "3.0,0.5",
        "--actions",
        actions.to_str().unwrap(),
        "--render",
        frames.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = std::fs::read_dir(&frames)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "frame-0000.png",
            "frame-0001.png",
            "frame-0002.png",
            "frame-0003.png"
        ]
    );
    // The first is the reset state's frame, decoded from the PNG byte for byte.
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(frames.join("frame-0000.png")).unwrap(),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut pixels).unwrap();
    assert_eq!((info.width, info.height), (SIDE as u32, SIDE as u32));
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let mut env = envs::EnvId::Pendulum.make_with(envs::math::Math::Host);
    env.reset_to_state(&[3.0, 0.5], &mut [0.0; 3]).unwrap();
    let mut frame = Frame::new();
    env.render(&mut frame);
    assert_eq!(&pixels[..], &frame.rgb()[..]);
    // The pendulum moves, so the frames differ.
    let bytes = |n: &str| std::fs::read(frames.join(n)).unwrap();
    assert_ne!(bytes("frame-0000.png"), bytes("frame-0003.png"));
}

#[test]
fn help_teaches_the_rollout_format() {
    let out = trainer(&["rollout", "--help"]);
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(help.contains("t=-1") && help.contains("--init-state") && help.contains("--seed"));
}
