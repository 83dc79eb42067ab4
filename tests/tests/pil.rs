//! Processor in the loop: the firmware's control task on the target, driven tick by tick by
//! firmware-sim, gives bit-identical commands, policy actions and status words to the
//! simulated firmware on every tick of 100 episodes (the deployment the core's own: its
//! prediction in Q16.16 on the M0 and M3), and every tick meets its deadline on the
//! core in the loop at that core's clock: the pendulum on every core, the pendulum-faults and
//! cartpole swing-up scenarios on the Cortex-M4F (`netduinoplus2`) and the Cortex-M7
//! (`mps2-an500`), each with the firmware built for its plant; bad bundles and bad frames are refused on the target with a typed answer, never a panic.
//!
//! Ignored (the counts say so) without `qemu-system-arm` on a developer's machine; under
//! `CI=true` a missing QEMU fails.

use controller::link::{LinkError, TargetFrame};
use e2e_tests::{build_firmware, fixture, require_qemu};
use firmware_sim::firmware::FilterKind;
use firmware_sim::pil::{Pil, PilError, Target};
use firmware_sim::scenario::Scenario;
use firmware_sim::sim::{RunOptions, run};

/// The PIL firmware for the plant of `scenario` on `machine`.
fn target(machine: &str, scenario: &str) -> Target {
    require_qemu();
    let plant = Scenario::load(scenario).unwrap().plant;
    // The pendulum's build is the firmware test's; another plant's links that plant.
    let build = (plant != "pendulum").then_some(scenario);
    Target::parse(
        &format!("qemu:{machine}"),
        &build_firmware(machine, build).join("pil"),
    )
    .unwrap()
}

fn in_the_loop(machine: &str, scenario_name: &str, policy: &str, episodes: u32) {
    // The deployment for the core in the loop: its `[mcu] target` that core's board (so the
    // prediction computes in Q16.16 on the M0 and M3).
    let mut scenario = Scenario::load(scenario_name).unwrap();
    scenario.mcu.target = machine.to_string();
    let scenario = scenario.resolve().unwrap();
    let options = RunOptions {
        episodes,
        filter: FilterKind::CbfQp,
        seed: 0,
        progress: false,
        target: Some(target(machine, scenario_name)),
    };
    let report = run(&scenario, &fixture(policy), &options).unwrap();
    let pil = report.pil.as_ref().expect("ran in the loop");
    let i = pil.instructions.expect("instructions measured");
    println!(
        "{machine} {}: {} of {} ticks bit-identical in {:.1} s; instructions per tick min {} median {} p99 {} max {}",
        scenario.scenario.name,
        pil.ticks - pil.mismatched_ticks,
        pil.ticks,
        pil.wall_s,
        i.min,
        i.median,
        i.p99,
        i.max
    );
    assert_eq!(
        pil.ticks,
        u64::from(episodes) * u64::from(scenario.scenario.ticks)
    );
    assert_eq!(pil.mismatched_ticks, 0, "{:?}", pil.first_mismatch);
    assert!(report.passed, "{:?}", report.failures);
    assert_eq!(pil.deadline_misses, 0, "at {} Hz", pil.clock_hz);
    assert!(pil.worst_tick_us <= pil.budget_us);
    assert!(i.min > 0 && i.min <= i.median && i.median <= i.p99 && i.p99 <= i.max);
}

macro_rules! in_the_loop {
    ($($name:ident: $machine:literal, $scenario:literal, $policy:literal, $episodes:literal;)*) => {$(
        #[test]
        #[cfg_attr(no_qemu, ignore = "qemu-system-arm not found")]
        fn $name() {
            in_the_loop($machine, $scenario, $policy, $episodes);
        }
    )*};
}

in_the_loop! {
    pendulum_on_cortex_m0: "microbit", "pendulum", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_on_cortex_m3: "mps2-an385", "pendulum", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_on_cortex_m4f: "netduinoplus2", "pendulum", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_on_cortex_m7: "mps2-an500", "pendulum", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_on_cortex_m33: "mps2-an505", "pendulum", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_on_cortex_m55: "mps3-an547", "pendulum", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_faults_on_cortex_m4f: "netduinoplus2", "pendulum-faults", "pendulum-td3-tiny-int8.policy", 100;
    pendulum_faults_on_cortex_m7: "mps2-an500", "pendulum-faults", "pendulum-td3-tiny-int8.policy", 100;
    cartpole_on_cortex_m4f: "netduinoplus2", "cartpole-swingup", "cartpole-td3-tiny-int8.policy", 100;
    cartpole_on_cortex_m7: "mps2-an500", "cartpole-swingup", "cartpole-td3-tiny-int8.policy", 100;
}

#[test]
#[cfg_attr(no_qemu, ignore = "qemu-system-arm not found")]
fn bad_bundles_and_frames_are_refused_on_the_target() {
    for machine in ["netduinoplus2", "microbit"] {
        bad_bundles_and_frames_are_refused_on(machine);
    }
}

/// The Cortex-M4F, and the micro:bit, whose 16 KiB of RAM leave the least room for a refusal.
fn bad_bundles_and_frames_are_refused_on(machine: &str) {
    let target = target(machine, "pendulum");
    let pendulum = Scenario::load("pendulum").unwrap().resolve().unwrap();
    let cartpole = Scenario::load("cartpole-swingup")
        .unwrap()
        .resolve()
        .unwrap();
    let policy = fixture("pendulum-td3-tiny-int8.policy");
    let refused = |policy: &[u8], config: &[u8]| match Pil::start(&target, policy, config) {
        Err(PilError::Refused(why)) => why,
        Err(e) => panic!("not a refusal: {e}"),
        Ok(_) => panic!("the target booted a bad bundle"),
    };
    // A bundle for another plant than the one this build links.
    let why = refused(&policy, &cartpole.deployment_bytes(true));
    assert!(why.contains("a plant this build has no model of"), "{why}");
    // A config with a bound of NaN (behind a valid CRC).
    let mut config = pendulum.deployment(true);
    if let Some(f) = config.filter.as_mut() {
        f.barriers[0] = safety_filter::Barrier::SwingRate {
            angle: 0,
            rate: 1,
            max_rate: f64::NAN,
            gravity_gain: 15.0,
        };
    }
    let mut bytes = vec![0u8; 1024];
    let n = deployment::encode(&config, &mut bytes).unwrap();
    let why = refused(&policy, &bytes[..n]);
    assert!(why.contains("barrier"), "{why}");
    // A policy wider than the compiled capacity (64): a 3-16-16-1 policy fits, a 96-wide
    // one does not.
    let wide = wide_policy();
    let why = refused(&wide, &pendulum.deployment_bytes(true));
    assert!(why.contains("width of 96"), "{why}");
    // A default export (its f32 weights in: 23,712 bytes) on the micro:bit: the boot frame
    // is longer than its buffer, and the message says by how much and what to do.
    if machine == "microbit" {
        let big = fixture("pendulum-td3-tiny.policy");
        match Pil::start(&target, &big, &pendulum.deployment_bytes(true)) {
            Err(e @ PilError::BootTooLong { .. }) => {
                let why = e.to_string();
                assert!(
                    why.contains("the policy file 23712")
                        && why.contains("Cortex-M0 (microbit)'s boot buffer (6400 bytes)")
                        && why.contains("--int8-only"),
                    "{why}"
                );
            }
            Err(e) => panic!("not the boot buffer's refusal: {e}"),
            Ok(_) => panic!("the micro:bit booted a 23 KB bundle"),
        }
    }

    // Bad frames after a good boot: each is answered with a typed refusal, and the next good
    // tick still works.
    let mut pil = Pil::start(&target, &policy, &pendulum.deployment_bytes(true)).unwrap();
    pil.send_raw(&[0x05, 0x01, 0x00]).unwrap(); // COBS says 4 bytes follow, a zero comes
    assert_eq!(
        pil.receive().unwrap(),
        TargetFrame::BadFrame(LinkError::Malformed)
    );
    pil.send_raw(&[0x02, 0x02, 0x00]).unwrap(); // a truncated tick frame
    assert_eq!(
        pil.receive().unwrap(),
        TargetFrame::BadFrame(LinkError::Malformed)
    );
    pil.send_raw(&[0x01; 300]).unwrap(); // longer than the receive buffer
    pil.send_raw(&[0x00]).unwrap();
    assert_eq!(
        pil.receive().unwrap(),
        TargetFrame::BadFrame(LinkError::TooLong)
    );
    let t = pil.tick(Some(&[3.1, 0.0])).unwrap();
    assert!(t.command.is_finite() && t.policy_action.is_finite());
}

/// A 3-96-1 pendulum policy: trained a few steps and exported, wider than the MCU build holds.
fn wide_policy() -> Vec<u8> {
    use trainer::config::{Config, Overrides, Preset};
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = Config::resolve(
        None,
        &Overrides {
            preset: Some(Preset::Tiny),
            steps: Some(200),
            actor_hidden: Some(vec![96]),
            eval_episodes: Some(1),
            ..Overrides::default()
        },
    )
    .unwrap();
    trainer::train::Run::create(&run_dir, cfg)
        .unwrap()
        .train(&trainer::train::RunOptions {
            quiet: true,
            threads: 1,
        })
        .unwrap();
    let out = dir.path().join("wide.policy");
    let options = trainer::export::ExportOptions {
        int8_only: true,
        episodes: 1,
        ..Default::default()
    };
    trainer::export::export_run(&run_dir, &out, &options).unwrap();
    std::fs::read(out).unwrap()
}
