//! A short training from pixels as a user runs it (`trainer train --preset pixels`, and
//! `--preset drq` with its shared encoder and random shifts): the run's episodes are the pixel
//! task's, it learns on its convolutional networks, its actor exports to an int8 policy file
//! with convolutions that acts as the float actor does, and a run killed mid-way, with frames
//! in its replay memory, resumes to exactly the uninterrupted run.

mod common;
use common::TempPath;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};
use trainer::export::HostPolicy;

/// A preset on pendulum, short: 100 random steps, then its updates (260 at batch 16 for
/// `pixels`; 130 at batch 32 for `drq`, which updates every other step).
const SHORT: &[&str] = &[
    "--steps",
    "360",
    "--learning-starts",
    "100",
    "--eval-freq",
    "120",
    "--eval-episodes",
    "1",
    "--checkpoint-freq",
    "120",
    "--seed",
    "3",
    "--quiet",
];

fn train_args(out: &Path, preset: &[&str]) -> Vec<String> {
    let mut args = vec![
        "train".to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(preset.iter().chain(SHORT).map(|s| s.to_string()));
    args
}

const PIXELS: &[&str] = &["--preset", "pixels"];
const DRQ: &[&str] = &["--preset", "drq", "--batch-size", "32"];

fn trainer(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

/// metrics.csv without its two wall-clock columns and the checksum over them.
fn metrics_without_wall_clock(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplitn(4, ',').nth(3).unwrap().to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn a_pixel_run_trains_and_resumes_after_kill_9_exactly() {
    trains_exports_and_resumes_after_kill_9(PIXELS, &["batch_size = 16"], 3);
}

#[test]
fn a_drq_run_trains_and_resumes_after_kill_9_exactly() {
    // Its actor has the trunk in front of the paper's three layers.
    trains_exports_and_resumes_after_kill_9(DRQ, &["shared_encoder = true", "trunk = 50"], 4);
}

fn trains_exports_and_resumes_after_kill_9(preset: &[&str], in_config: &[&str], layers: usize) {
    let whole = TempPath::new(&format!("{}-whole", preset[1]));
    let out = trainer(&train_args(&whole, preset));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metrics = metrics_without_wall_clock(&whole);
    // Pendulum's 200 plant steps are 67 agent steps of 3; every episode row says so, and the
    // updates left losses in them.
    let episodes: Vec<&str> = metrics
        .lines()
        .filter(|l| l.starts_with("episode,"))
        .collect();
    assert_eq!(episodes.len(), 360 / 67);
    for row in &episodes {
        let cols: Vec<&str> = row.split(',').collect();
        assert_eq!(cols[5], "67", "{row}");
    }
    let last: Vec<&str> = episodes.last().unwrap().split(',').collect();
    assert!(last[6].parse::<f64>().unwrap().is_finite(), "{metrics}");
    let config = std::fs::read_to_string(whole.join("config.toml")).unwrap();
    for line in in_config.iter().chain(&["env = \"pixels:pendulum\""]) {
        assert!(config.lines().any(|l| l == *line), "{line} not in {config}");
    }
    exports_to_an_int8_camera_policy(&whole, layers);

    let killed = TempPath::new(&format!("{}-killed", preset[1]));
    let mut child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(train_args(&killed, preset))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill once a checkpoint with frames in it is on disk: the step-0 checkpoint holds one
    // frame, the step-120 one 120 more (12 KiB each).
    let checkpoint = killed.join("checkpoint.bin");
    let size = || std::fs::metadata(&checkpoint).map_or(0, |m| m.len());
    let start = Instant::now();
    while size() == 0 && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let first = size();
    while size() < first + 100 * 12_288 && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let was_interrupted = !killed.join("summary.json").exists();
    let resumed = trainer(&[
        "train".into(),
        "--resume".into(),
        killed.display().to_string(),
        "--quiet".into(),
    ]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert_eq!(metrics_without_wall_clock(&killed), metrics);
    assert!(
        was_interrupted,
        "the run finished before it could be killed; the test proved nothing"
    );
}

#[test]
fn observation_normalisation_is_refused_on_pixels() {
    let out = trainer(&[
        "train".into(),
        "--preset".into(),
        "pixels".into(),
        "--obs-norm".into(),
        "true".into(),
        "--out".into(),
        TempPath::new("pixels-norm").display().to_string(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("obs_norm") && err.lines().count() == 1,
        "{err}"
    );
}

/// `trainer export` of the short run: a policy file with the three convolutions and `layers`
/// layers, whose int8 path follows the float actor (batch norms folded per filter, calibrated
/// on pixel rollouts, quantised per filter; a trunk's layer norm as it is) and whose golden
/// images replay bit for bit.
fn exports_to_an_int8_camera_policy(run: &Path, layers: usize) {
    let policy = run.join("camera.policy");
    let export = trainer(&[
        "export".into(),
        "--run".into(),
        run.display().to_string(),
        "--out".into(),
        policy.display().to_string(),
        "--episodes".into(),
        "3".into(),
        "--golden".into(),
        "4".into(),
    ]);
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let bytes = std::fs::read(&policy).unwrap();
    let loaded = HostPolicy::load(&bytes).unwrap();
    let h = loaded.header();
    assert!(loaded.sees_images() && !h.has_f32);
    assert_eq!(
        (h.convs.len(), h.layers.len(), h.obs_dim),
        (3, layers, 64 * 64 * 9)
    );
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("camera.policy.parity.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        report["scratch"],
        format!("PixelPolicy<{layers}, 1568, 37952, 288> with PixelScratch<1568, 37952, 288>")
    );
    assert!(report["f32_path"].is_null());
    // Pendulum's torque spans 4 N m; the int8 actor's actions on the run's own frames stay
    // close to the float actor's (a wrong fold, layout or scale puts them metres apart).
    let mean = report["mean_abs_error"].as_f64().unwrap();
    let float = report["float_actor"]["eval_return_mean"].as_f64().unwrap();
    let int8 = report["int8_path"]["eval_return_mean"].as_f64().unwrap();
    println!(
        "camera policy: mean |int8 - float| {mean:.4} N m; return float {float:.2}, int8 {int8:.2}"
    );
    assert!(mean < 0.1, "mean action error {mean}");
    assert!(
        (int8 - float).abs() < 0.05 * float.abs(),
        "return float {float}, int8 {int8}"
    );
    let golden = std::fs::read(run.join("camera.policy.golden")).unwrap();
    let golden = policy_core::golden::GoldenVectors::parse(&golden).unwrap();
    assert!(golden.is_images() && golden.len() == 4);
    let mut scratch = trainer::export::HostScratch::new();
    for i in 0..golden.len() {
        let (mut bits, mut action) = ([0u32], [0.0f32]);
        let image = golden.image(i, &mut bits).unwrap();
        let obs: Vec<f32> = image.iter().map(|b| f32::from(*b) / 255.0).collect();
        loaded.act(&obs, &mut scratch, &mut action).unwrap();
        assert_eq!(action[0].to_bits(), bits[0], "golden image {i}");
    }
}
