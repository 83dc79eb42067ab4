//! Export: folding batch norm and observation normalisation is exact (policy-core's f32
//! path equals the trainer's own actor), int8 stays close to float, the golden vectors replay
//! bit for bit, and a policy file evaluates through `trainer eval --policy`.

mod common;
use common::TempPath;
use policy_core::golden::GoldenVectors;
use policy_core::{Policy, Scratch};
use std::path::Path;
use std::process::Command;
use trainer::config::{Config, Overrides};
use trainer::export::{ExportOptions, HostPolicy, export_run};
use trainer::train::{Run, RunOptions};

fn trained(name: &str, overrides: Overrides) -> TempPath {
    let dir = TempPath::new(name);
    let cfg = Config::resolve(
        None,
        &Overrides {
            preset: Some(trainer::config::Preset::Tiny),
            steps: Some(3000),
            eval_freq: Some(0),
            eval_episodes: Some(3),
            ..overrides
        },
    )
    .unwrap();
    Run::create(&dir, cfg)
        .unwrap()
        .train(&RunOptions {
            quiet: true,
            threads: 1,
        })
        .unwrap();
    dir
}

fn export(run: &Path, name: &str) -> (TempPath, trainer::export::ParityReport) {
    let out = TempPath::new(&format!("{name}.policy"));
    let options = ExportOptions {
        episodes: 3,
        ..ExportOptions::default()
    };
    let report = export_run(run, &out, &options).unwrap();
    (out, report)
}

#[test]
fn folding_is_exact_and_int8_stays_close() {
    // DrQ-v2's trunk (layer norm and tanh) is not folded: it goes into the file as it is.
    for (name, bn, norm, trunk) in [
        ("plain", false, false, 0),
        ("bn", true, false, 0),
        ("norm", false, true, 0),
        ("both", true, true, 0),
        ("trunk", false, true, 16),
        ("trunk-bn", true, false, 16),
    ] {
        let run = trained(
            name,
            Overrides {
                batch_norm: Some(bn),
                obs_norm: Some(norm),
                trunk: Some(trunk),
                seed: Some(1),
                ..Default::default()
            },
        );
        let (file, r) = export(&run, name);
        // The f32 path computes the folded network in f32: equal to the float actor up to
        // rounding, on held-out states and in whole episodes.
        assert!(
            r.f32_max_abs_error < 1e-3,
            "{name}: f32 path differs by {}",
            r.f32_max_abs_error
        );
        let f32_eval = r.f32_path.as_ref().unwrap();
        assert!(
            (f32_eval.eval_return_mean - r.float_actor.eval_return_mean).abs()
                < 1e-3 * r.float_actor.eval_return_mean.abs(),
            "{name}: {r:?}"
        );
        // int8: within a few percent of the action range on average (range 4 N·m).
        assert!(
            r.mean_abs_error < 0.1,
            "{name}: mean |int8 - float| {}",
            r.mean_abs_error
        );
        assert!(r.held_out_states > 100);
        let bytes = std::fs::read(&file).unwrap();
        let p = HostPolicy::load(&bytes).unwrap();
        assert_eq!(p.env(), "pendulum");
        assert_eq!(r.file_bytes, bytes.len());
        let first = if trunk > 0 {
            3 * trunk + trunk * 64
        } else {
            3 * 64
        };
        assert_eq!(r.macs, first + 64 * 64 + 64);
        let trunks = p
            .header()
            .layers
            .iter()
            .filter(|l| l.activation == policy_core::format::Activation::LayerNormTanh);
        assert_eq!(trunks.count(), usize::from(trunk > 0), "{name}");
    }
}

#[test]
fn golden_vectors_replay_bit_for_bit_and_fit_an_mcu_capacity() {
    let run = trained(
        "golden",
        Overrides {
            seed: Some(2),
            ..Default::default()
        },
    );
    let (file, _) = export(&run, "golden");
    let bytes = std::fs::read(&file).unwrap();
    let golden_bytes = std::fs::read(file.with_extension("policy.golden")).unwrap();
    let golden = GoldenVectors::parse(&golden_bytes).unwrap();
    assert_eq!(
        (golden.len(), golden.obs_dim(), golden.act_dim()),
        (64, 3, 1)
    );
    // An MCU-sized build (64 wide, 4 layers) loads it and gives the recorded bits.
    let p = Policy::<4, 64>::load(&bytes).unwrap();
    let mut scratch = Scratch::new();
    let (mut obs, mut bits, mut action) = ([0.0f32; 3], [0u32; 1], [0.0f32; 1]);
    for i in 0..golden.len() {
        golden.get(i, &mut obs, &mut bits).unwrap();
        p.act(&obs, &mut scratch, &mut action).unwrap();
        assert_eq!(action[0].to_bits(), bits[0], "record {i}");
    }
}

#[test]
fn eval_policy_runs_the_file_as_the_firmware_would() {
    let run = trained(
        "cli",
        Overrides {
            seed: Some(3),
            ..Default::default()
        },
    );
    let (file, report) = export(&run, "cli");
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "eval",
            "--policy",
            file.to_str().unwrap(),
            "--episodes",
            "3",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["eval_return_mean"].as_f64().unwrap(),
        report.int8_path.eval_return_mean
    );
    assert_eq!(v["episodes"], 3);
    // A corrupted file is refused with a one-line message and exit code 2.
    let mut bytes = std::fs::read(&file).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 0xff;
    let bad = file.with_extension("corrupt");
    std::fs::write(&bad, &bytes).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["eval", "--policy", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("CRC") && stderr.lines().count() == 1,
        "{stderr}"
    );
}
