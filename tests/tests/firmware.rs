//! The firmware under QEMU on every target (`firmware_sim::targets`): builds `firmware/` for
//! each core, runs it on its QEMU machine with `-icount`, and checks what it printed against
//! the host: int8 actions and filtered actions bit for bit, the closed-loop return exactly,
//! and the instruction counts, flash and RAM against the target's table in
//! `firmware/budgets.toml`.
//!
//! The `pixels` binary, a camera-fed policy (three convolutions over 64x64x9 frames), runs
//! on the cores with the flash for it and its golden images: its actions bit for bit against
//! the host's, and its instructions, flash and RAM against the same table.
//!
//! Ignored (the test counts say so) when `qemu-system-arm` is missing on a developer's
//! machine; under `CI=true` a missing QEMU fails it. `.ci/run` installs QEMU.

use std::collections::HashMap;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use controller::{Controller, mcu};
use deployment::Arithmetic;
use deployment::cost::{OpCount, PerPlant, TimingModel};
use deployment::mcu::{PIXEL_LAYERS, PIXEL_MAPS, PIXEL_PATCH, PIXEL_WIDTH};
use e2e_tests::{build_firmware, firmware_dir, fixture, target};
use envs::{Env, Episode, pendulum::Pendulum};
use firmware_sim::targets::TargetSpec;
use object::{Object, ObjectSection, ObjectSymbol};
use policy_core::golden::GoldenVectors;
use policy_core::{PixelPolicy, PixelScratch, Scratch};

/// The firmware's closed-loop episode: Gymnasium's 200 steps (longer episodes are cut there).
const EPISODE_STEPS: u32 = 200;
/// The most a closed-loop tick may cost against the core's inference plus filter: the rest
/// of the control task (sample checks, estimator, actuator limits) stays below 1.5 times
/// the policy's own cost.
const TICK_OVER_POLICY: f64 = 2.5;
/// A run that takes longer than this is hung.
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

fn run_qemu(spec: &TargetSpec, elf: &Path) -> (Option<i32>, String) {
    let mut child = spec
        .qemu(elf)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > QEMU_TIMEOUT {
            let _ = child.kill();
            panic!("QEMU did not finish within {QEMU_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

/// `key=value` fields of every line starting with `kind`.
fn records<'a>(stdout: &'a str, kind: &str) -> Vec<HashMap<&'a str, &'a str>> {
    stdout
        .lines()
        .filter(|l| l.split_whitespace().next() == Some(kind))
        .map(|l| {
            l.split_whitespace()
                .skip(1)
                .filter_map(|kv| kv.split_once('='))
                .collect()
        })
        .collect()
}

fn num(fields: &HashMap<&str, &str>, key: &str) -> u64 {
    let v = fields
        .get(key)
        .unwrap_or_else(|| panic!("no {key} in {fields:?}"));
    match v.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16).unwrap(),
        None => v.parse().unwrap(),
    }
}

/// Instructions per SysTick tick, from the firmware's calibration on a loop of known length.
fn instructions_per_systick(stdout: &str) -> f64 {
    let calib = &records(stdout, "calibration")[0];
    num(calib, "instructions") as f64 / num(calib, "ticks") as f64
}

/// `firmware/budgets.toml`.
fn budgets() -> toml::Value {
    toml::from_str(&std::fs::read_to_string(firmware_dir().join("budgets.toml")).unwrap()).unwrap()
}

/// The bytes of the embedded policy file (`firmware::POLICY`) in the ELF: flash less these
/// is the control task's own.
fn embedded_policy_bytes(elf: &Path) -> u64 {
    let data = std::fs::read(elf).unwrap();
    let file = object::File::parse(&*data).unwrap();
    file.symbols()
        .filter(|s| {
            rustc_demangle::demangle(s.name().unwrap_or(""))
                .to_string()
                .starts_with("firmware::POLICY")
        })
        .map(|s| s.size())
        .sum()
}

/// Flash (load image), static RAM and policy-core's code bytes from the ELF.
fn sizes(elf: &Path) -> (u64, u64, u64) {
    let data = std::fs::read(elf).unwrap();
    let file = object::File::parse(&*data).unwrap();
    let size = |name: &str| file.section_by_name(name).map_or(0, |s| s.size());
    let flash = size(".vector_table") + size(".text") + size(".rodata") + size(".data");
    let ram = size(".data") + size(".bss") + size(".uninit");
    let policy_core: u64 = file
        .symbols()
        .filter(|s| s.kind() == object::SymbolKind::Text)
        .filter(|s| {
            let name = rustc_demangle::demangle(s.name().unwrap_or("")).to_string();
            let name = name.trim_start_matches('<');
            ["policy_core::", "crc::", "postcard::"]
                .iter()
                .any(|p| name.starts_with(p))
        })
        .map(|s| s.size())
        .sum();
    (flash, ram, policy_core)
}

/// A rest-of-tick table with one plant's figure.
fn rest_of_tick(plant: &str, instructions: f64) -> PerPlant {
    let mut table = PerPlant::new();
    let name = heapless::String::try_from(plant).expect("a plant name fits");
    table.insert(name, instructions).expect("one plant fits");
    table
}

/// The timing model's figures as `firmware/timing.toml` writes them.
fn fitted(machine: &str, m: &TimingModel) -> String {
    let per_tick = m
        .per_tick
        .iter()
        .map(|(plant, c)| format!("{plant} = {c:.0}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!(
        "[{machine}]\nper_mac = {:.3}\nper_output = {:.1}\nper_inference = {:.0}\nper_filter_call = {:.0}\nper_tick = {{ {per_tick} }}",
        m.per_mac, m.per_output, m.per_inference, m.per_filter_call
    )
}

/// Checks `firmware/timing.toml`'s model for the target against the measured figures (those
/// `measured` has: the inference and filter terms with the pendulum's build, one plant's
/// `per_tick` with each plant's): a figure more than 2% (or 20 instructions, for the small
/// ones) away fails, with the figures to write there.
fn check_timing_model(
    spec: &TargetSpec,
    measured: &TimingModel,
    kernel_terms: bool,
    failures: &mut Vec<String>,
) {
    let Some(model) = spec.timing() else {
        failures.push(format!(
            "firmware/timing.toml has no model for {}; measured:\n{}",
            spec.machine,
            fitted(spec.machine, measured)
        ));
        return;
    };
    let mut merged = model.clone();
    if kernel_terms {
        (merged.per_mac, merged.per_output) = (measured.per_mac, measured.per_output);
        (merged.per_inference, merged.per_filter_call) =
            (measured.per_inference, measured.per_filter_call);
    }
    for (plant, c) in &measured.per_tick {
        merged
            .per_tick
            .insert(plant.clone(), *c)
            .expect("timing.toml's plants fit the model's table");
    }
    let fit = fitted(spec.machine, &merged);
    println!("measured timing model:\n{fit}");
    let within = |ours: f64, rel: f64, floor: f64| (rel * ours.abs()).max(floor);
    let mut pairs = Vec::new();
    if kernel_terms {
        pairs.extend([
            (
                "per_mac".to_string(),
                model.per_mac,
                measured.per_mac,
                within(measured.per_mac, 0.02, 0.0),
            ),
            (
                "per_output".into(),
                model.per_output,
                measured.per_output,
                within(measured.per_output, 0.02, 2.0),
            ),
            (
                "per_inference".into(),
                model.per_inference,
                measured.per_inference,
                within(measured.per_inference, 0.02, 20.0),
            ),
            (
                "per_filter_call".into(),
                model.per_filter_call,
                measured.per_filter_call,
                within(measured.per_filter_call, 0.02, 20.0),
            ),
        ]);
    }
    for (plant, ours) in &measured.per_tick {
        let theirs = model.per_tick.get(plant).copied().unwrap_or(f64::NAN);
        pairs.push((
            format!("per_tick.{plant}"),
            theirs,
            *ours,
            within(*ours, 0.02, 20.0),
        ));
    }
    for (key, theirs, ours, tolerance) in pairs {
        // A missing figure (NaN) fails too.
        if theirs.is_nan() || (theirs - ours).abs() > tolerance {
            failures.push(format!(
                "firmware/timing.toml [{}] {key} = {theirs} but the target measures {ours:.3}; the fitted model:\n{fit}",
                spec.machine
            ));
        }
    }
}

/// How far a figure may rise above its budget before the test fails: instruction counts move
/// by a few with code layout (SysTick resolves one instruction), a tick's by a little more, and
/// sizes by alignment when unrelated code changes.
fn slack(key: &str, budget: u64) -> u64 {
    match key {
        "tick_instructions" => budget / 1000,
        // Millions of instructions from ticks: the calibration's one-tick resolution is
        // 3 parts in a million of them.
        "pixel_inference_instructions" => budget / 100_000 + 16,
        k if k.ends_with("_instructions") => 16,
        _ => 128,
    }
}

/// Checks `figure` against the target's budget: above it by more than [`slack`] (or no
/// budget) fails, below it prints the new figure.
fn within_budget(
    budgets: &toml::Value,
    table: &str,
    key: &str,
    figure: u64,
    failures: &mut Vec<String>,
) {
    // `<machine>` or `<machine>.<plant>`.
    let Some(budget) = table
        .split('.')
        .try_fold(budgets, |t, name| t.get(name))
        .and_then(|t| t.get(key))
        .and_then(toml::Value::as_integer)
    else {
        failures.push(format!(
            "no budget [{table}] {key} in firmware/budgets.toml (measured {figure})"
        ));
        return;
    };
    let budget = budget as u64;
    println!("[{table}] {key}: {figure} (budget {budget})");
    if figure > budget + slack(key, budget) {
        failures.push(format!(
            "[{table}] {key} regressed: {figure} > budget {budget} + {}",
            slack(key, budget)
        ));
    } else if figure < budget {
        println!("  improvement: set [{table}] {key} = {figure} in firmware/budgets.toml");
    }
}

macro_rules! on_target {
    ($($name:ident: $machine:literal,)*) => {$(
        #[test]
        #[cfg_attr(
            no_qemu,
            ignore = "qemu-system-arm not found: install it (apt-get install -y qemu-system-arm, as .ci/run does)"
        )]
        fn $name() {
            bit_exact_and_within_budget($machine);
        }
    )*};
}

on_target! {
    cortex_m0_microbit: "microbit",
    cortex_m3_mps2_an385: "mps2-an385",
    cortex_m4f_netduinoplus2: "netduinoplus2",
    cortex_m7_mps2_an500: "mps2-an500",
    cortex_m33_mps2_an505: "mps2-an505",
    cortex_m55_mps3_an547: "mps3-an547",
}

fn bit_exact_and_within_budget(machine: &str) {
    e2e_tests::require_qemu();
    let spec = target(machine);
    let elf = build_firmware(machine, None).join("firmware");
    let (code, stdout) = run_qemu(spec, &elf);
    assert_eq!(code, Some(0), "firmware exited {code:?}:\n{stdout}");

    // The fixture deployment config is the pendulum scenario's, as `firmware-sim bundle`
    // writes it; the build embeds the same scenario's deployment for this core.
    let scenario = firmware_sim::scenario::Scenario::load("pendulum")
        .unwrap()
        .resolve()
        .unwrap();
    assert_eq!(
        fixture("pendulum.config"),
        scenario.deployment_bytes(true),
        "tests/fixtures/policies/pendulum.config is stale: run `firmware-sim bundle --scenario pendulum --out tests/fixtures/policies/pendulum.config --force`"
    );
    let config_bytes = e2e_tests::pendulum_deployment_for(machine);

    let policy_bytes = fixture("pendulum-td3-tiny-int8.policy");
    let golden_bytes = fixture("pendulum-td3-tiny.policy.golden");
    let mut controller = Controller::<{ mcu::LAYERS }, { mcu::WIDTH }, { mcu::QUEUE }>::boot(
        &policy_bytes,
        &config_bytes,
    )
    .unwrap();
    let policy = controller.policy().clone();
    let filter = controller.filter().unwrap().clone();
    let golden = GoldenVectors::parse(&golden_bytes).unwrap();
    let plant = Pendulum::default();
    let mut scratch = Scratch::<{ mcu::WIDTH }>::new();

    // Bit-exactness of every golden vector, int8 path and filter.
    let rows = records(&stdout, "golden");
    assert_eq!(rows.len(), golden.len(), "{stdout}");
    for (i, row) in rows.iter().enumerate() {
        let (mut obs, mut expected, mut action) = ([0.0f32; 3], [0u32; 1], [0.0f32; 1]);
        golden.get(i, &mut obs, &mut expected).unwrap();
        policy.act(&obs, &mut scratch, &mut action).unwrap();
        assert_eq!(num(row, "match"), 1, "golden {i} mismatched on the target");
        assert_eq!(
            num(row, "action_bits") as u32,
            action[0].to_bits(),
            "golden {i}: target vs host"
        );
        assert_eq!(
            action[0].to_bits(),
            expected[0],
            "golden {i}: host vs export"
        );
        let state = [
            libm::atan2(f64::from(obs[1]), f64::from(obs[0])),
            f64::from(obs[2]),
        ];
        let u = filter
            .filter_f32(&plant, &state, f64::from(action[0]))
            .unwrap()
            .u;
        assert_eq!(
            num(row, "filter_bits"),
            u.to_bits(),
            "golden {i}: filter, target vs host"
        );
    }

    // The build's kernel (SXTB16/SMLAD on cores with the DSP extension) gave the portable
    // kernel's integers on every random layer.
    let kernel = &records(&stdout, "kernel")[0];
    assert_eq!(
        kernel["name"],
        if spec.dsp { "dsp" } else { "portable" },
        "{machine}: the kernel built is not the one the core calls for"
    );
    assert!(num(kernel, "cases") >= 1000, "{kernel:?}");
    assert_eq!(
        num(kernel, "mismatches"),
        0,
        "{machine}: DSP kernel vs portable"
    );

    // The closed loop on the MCU returns exactly what the host computes.
    let mut env = Episode::new(Pendulum::default());
    let mut obs = [0.0f32; 3];
    env.reset(Some(0), &mut obs).unwrap();
    let mut ret = 0.0f64;
    controller.reset();
    for _ in 0..EPISODE_STEPS {
        let state = env.state().to_vec();
        let u = controller.tick(Some(&state)).command as f32;
        ret += env.step(&[u], &mut obs).unwrap().reward;
    }
    let closed = &records(&stdout, "closed_loop")[0];
    assert_eq!(
        num(closed, "return_bits"),
        ret.to_bits(),
        "closed-loop return: target vs host {ret}"
    );

    // Instructions from SysTick ticks, calibrated on a loop of known length.
    let per_tick = instructions_per_systick(&stdout);
    let summary = &records(&stdout, "golden_summary")[0];
    let inference = (num(summary, "ticks_max") as f64 * per_tick).round() as u64;
    let filter_instr = (num(summary, "filter_ticks_max") as f64 * per_tick).round() as u64;
    let macs = num(&records(&stdout, "boot")[0], "macs");
    let tick_instr = (num(closed, "tick_ticks_max") as f64 * per_tick).round() as u64;
    println!(
        "{} ({machine}): {per_tick:.3} instructions per SysTick tick; inference {inference} instructions for {macs} MACs = {:.2} per MAC; \
         filter {filter_instr}; closed-loop tick at most {tick_instr}",
        spec.core,
        inference as f64 / macs as f64,
    );
    let stack = num(&records(&stdout, "memory")[0], "stack_bytes");
    let (flash, static_ram, policy_core_code) = sizes(&elf);
    println!(
        "flash {flash} B, RAM {} B ({static_ram} static + {stack} stack), policy file {} B",
        static_ram + stack,
        policy_bytes.len()
    );

    // The timing model firmware-sim costs ticks with, fitted to this run's counts.
    let kernel_at = |inputs: u64| {
        let row = records(&stdout, "kernel_timing")
            .into_iter()
            .find(|r| num(r, "inputs") == inputs)
            .unwrap_or_else(|| panic!("no kernel timing for {inputs} inputs"));
        num(&row, "ticks") as f64 * per_tick
    };
    let (t64, t32) = (kernel_at(64), kernel_at(32));
    let per_mac = (t64 - t32) / (64.0 * 32.0);
    let row_overhead = (t64 - 64.0 * 64.0 * per_mac) / 64.0;
    let requant = num(&records(&stdout, "requant_timing")[0], "ticks") as f64 * per_tick / 64.0;
    let outputs: f64 = policy
        .header()
        .layers
        .iter()
        .map(|l| f64::from(l.outputs))
        .sum();
    let per_output = row_overhead + requant;
    let measured = TimingModel {
        per_mac,
        per_output,
        per_inference: inference as f64 - per_mac * macs as f64 - per_output * outputs,
        per_filter_call: filter_instr as f64,
        per_tick: rest_of_tick(
            "pendulum",
            tick_instr as f64 - (inference + filter_instr) as f64,
        ),
    };
    let mut failures = Vec::new();
    check_timing_model(spec, &measured, true, &mut failures);
    // The control task at the cost of its policy: a whole tick within 2.5 times the core's
    // inference and filter.
    let share = tick_instr as f64 / (inference + filter_instr) as f64;
    println!("tick = {share:.2} x (inference + filter)");
    if share > TICK_OVER_POLICY {
        failures.push(format!(
            "[{machine}] the tick ({tick_instr}) is {share:.2} times inference and filter ({}): more than {TICK_OVER_POLICY}",
            inference + filter_instr
        ));
    }

    let budgets = budgets();
    let pendulum = format!("{machine}.pendulum");
    for (table, key, figure) in [
        (machine, "inference_instructions", inference),
        (machine, "filter_instructions", filter_instr),
        (machine, "policy_core_code_bytes", policy_core_code),
        (&pendulum, "tick_instructions", tick_instr),
        (&pendulum, "flash_bytes", flash),
        (
            &pendulum,
            "task_flash_bytes",
            flash - embedded_policy_bytes(&elf),
        ),
        (&pendulum, "ram_bytes", static_ram + stack),
    ] {
        within_budget(&budgets, table, key, figure, &mut failures);
    }
    assert!(failures.is_empty(), "{failures:#?}");
    prediction_arithmetic_is_the_cheaper(spec, &elf.with_file_name("estimator"));
}

/// The deployment's default arithmetic for this core (`deployment::Arithmetic::for_board`) is
/// the one `src/bin/estimator.rs` measures cheaper for the pendulum's prediction step there,
/// and both stay close to the step in f64.
fn prediction_arithmetic_is_the_cheaper(spec: &TargetSpec, elf: &Path) {
    let (code, stdout) = run_qemu(spec, elf);
    assert_eq!(code, Some(0), "estimator exited {code:?}:\n{stdout}");
    let row = &records(&stdout, "estimator")[0];
    let (single, fixed) = (num(row, "f32_instructions"), num(row, "q16_instructions"));
    let error = |key: &str| row[key].parse::<f64>().unwrap();
    println!(
        "{} ({}): the pendulum's prediction step {single} instructions in f32, {fixed} in Q16.16; \
         errors against f64 {:.1e} / {:.1e} rad and {:.1e} / {:.1e} rad/s",
        spec.core,
        spec.machine,
        error("f32_error_theta"),
        error("q16_error_theta"),
        error("f32_error_rate"),
        error("q16_error_rate"),
    );
    let cheaper = if fixed < single {
        Arithmetic::Q16
    } else {
        Arithmetic::F32
    };
    assert_eq!(Arithmetic::for_board(spec), cheaper, "{}", spec.machine);
    assert!(error("f32_error_theta") < 1e-6 && error("f32_error_rate") < 1e-6);
    assert!(error("q16_error_theta") < 3e-4 && error("q16_error_rate") < 5e-4);
}

macro_rules! cartpole_on_target {
    ($($name:ident: $machine:literal,)*) => {$(
        #[test]
        #[cfg_attr(
            no_qemu,
            ignore = "qemu-system-arm not found: install it (apt-get install -y qemu-system-arm, as .ci/run does)"
        )]
        fn $name() {
            cartpole_closed_loop_within_budget($machine);
        }
    )*};
}

cartpole_on_target! {
    cartpole_cortex_m0_microbit: "microbit",
    cartpole_cortex_m3_mps2_an385: "mps2-an385",
    cartpole_cortex_m4f_netduinoplus2: "netduinoplus2",
    cartpole_cortex_m7_mps2_an500: "mps2-an500",
    cartpole_cortex_m33_mps2_an505: "mps2-an505",
    cartpole_cortex_m55_mps3_an547: "mps3-an547",
}

/// The firmware built for the cartpole swing-up deployment (it links the cartpole's model
/// alone) flies the cartpole in closed loop on the core: its return bit for bit against the
/// host's, its worst tick against the timing model's cartpole figure and the budgets.
fn cartpole_closed_loop_within_budget(machine: &str) {
    use envs::cartpole_swingup::CartpoleSwingup;
    e2e_tests::require_qemu();
    let spec = target(machine);
    let elf = build_firmware(machine, Some("cartpole-swingup")).join("firmware");
    let (code, stdout) = run_qemu(spec, &elf);
    assert_eq!(code, Some(0), "firmware exited {code:?}:\n{stdout}");
    let scenario = firmware_sim::scenario::Scenario::load("cartpole-swingup")
        .unwrap()
        .resolve()
        .unwrap();
    let policy_bytes = fixture(e2e_tests::policy_for("cartpole-swingup"));
    let config = scenario.deployment_bytes(true);
    let mut controller = Controller::<
        { mcu::LAYERS },
        { mcu::WIDTH },
        { mcu::QUEUE },
        Episode<CartpoleSwingup>,
    >::boot(&policy_bytes, &config)
    .unwrap();
    let mut env = Episode::new(CartpoleSwingup::default());
    let mut obs = [0.0f32; 5];
    env.reset(Some(0), &mut obs).unwrap();
    let mut ret = 0.0f64;
    controller.reset();
    for _ in 0..EPISODE_STEPS {
        let state = env.state().to_vec();
        let u = controller.tick(Some(&state)).command as f32;
        ret += env.step(&[u], &mut obs).unwrap().reward;
    }
    let closed = &records(&stdout, "closed_loop")[0];
    assert_eq!(closed["plant"], "cartpole-swingup");
    assert_eq!(
        num(closed, "return_bits"),
        ret.to_bits(),
        "closed-loop return: target vs host {ret}"
    );
    let per_tick = instructions_per_systick(&stdout);
    let tick_instr = (num(closed, "tick_ticks_max") as f64 * per_tick).round() as u64;
    let model = spec.timing().expect("a timing model for every target");
    let ops = OpCount::of(controller.policy().header());
    let inference = model.inference(ops);
    let rest = tick_instr as f64 - inference - model.per_filter_call;
    println!(
        "{} ({machine}): cartpole closed-loop tick at most {tick_instr} instructions; modelled inference {inference:.0}, filter {:.0}, rest {rest:.0}",
        spec.core, model.per_filter_call
    );
    let measured = TimingModel {
        per_tick: rest_of_tick("cartpole-swingup", rest),
        ..model
    };
    let mut failures = Vec::new();
    check_timing_model(spec, &measured, false, &mut failures);
    let budgets = budgets();
    let stack = num(&records(&stdout, "memory")[0], "stack_bytes");
    let (flash, static_ram, _) = sizes(&elf);
    let cartpole = format!("{machine}.cartpole-swingup");
    for (key, figure) in [
        ("tick_instructions", tick_instr),
        ("task_flash_bytes", flash - embedded_policy_bytes(&elf)),
        ("ram_bytes", static_ram + stack),
    ] {
        within_budget(&budgets, &cartpole, key, figure, &mut failures);
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

macro_rules! camera_on_target {
    ($($name:ident: $machine:literal,)*) => {$(
        #[test]
        #[cfg_attr(
            no_qemu,
            ignore = "qemu-system-arm not found: install it (apt-get install -y qemu-system-arm, as .ci/run does)"
        )]
        fn $name() {
            camera_policy_bit_exact_and_within_budget($machine);
        }
    )*};
}

// The M0's 16 KiB of RAM cannot hold the policy's 47,920-byte scratch.
camera_on_target! {
    pixels_cortex_m3_mps2_an385: "mps2-an385",
    pixels_cortex_m4f_netduinoplus2: "netduinoplus2",
    pixels_cortex_m7_mps2_an500: "mps2-an500",
    pixels_cortex_m33_mps2_an505: "mps2-an505",
    pixels_cortex_m55_mps3_an547: "mps3-an547",
}

/// The firmware's capacities (`deployment::mcu`), which its export named.
type Camera<'a> = PixelPolicy<'a, PIXEL_LAYERS, PIXEL_WIDTH, PIXEL_MAPS, PIXEL_PATCH>;

fn camera_policy_bit_exact_and_within_budget(machine: &str) {
    e2e_tests::require_qemu();
    let spec = target(machine);
    let elf = spec
        .build_firmware_with(&firmware_dir(), "pixels")
        .unwrap_or_else(|e| panic!("{e}"))
        .join("pixels");
    let (code, stdout) = run_qemu(spec, &elf);
    assert_eq!(code, Some(0), "pixels firmware exited {code:?}:\n{stdout}");

    let policy_bytes = fixture("pendulum-drq-int8.policy");
    let golden_bytes = fixture("pendulum-drq-int8.policy.golden");
    let parity: serde_json::Value =
        serde_json::from_slice(&fixture("pendulum-drq-int8.policy.parity.json")).unwrap();
    assert_eq!(
        parity["scratch"], "PixelPolicy<4, 1568, 37952, 288> with PixelScratch<1568, 37952, 288>",
        "the firmware's capacities are not the ones the export reports"
    );
    let policy = Camera::load(&policy_bytes).unwrap();
    let golden = GoldenVectors::parse(&golden_bytes).unwrap();
    let mut scratch = Box::new(PixelScratch::new());
    let rows = records(&stdout, "golden");
    assert_eq!(rows.len(), golden.len(), "{stdout}");
    assert!(golden.len() >= 8, "{} golden images", golden.len());
    for (i, row) in rows.iter().enumerate() {
        let (mut expected, mut action) = ([0u32; 1], [0.0f32; 1]);
        let image = golden.image(i, &mut expected).unwrap();
        policy.act(image, &mut scratch, &mut action).unwrap();
        assert_eq!(
            num(row, "match"),
            1,
            "golden image {i} mismatched on the target"
        );
        assert_eq!(
            num(row, "action_bits") as u32,
            action[0].to_bits(),
            "golden image {i}: target vs host"
        );
        assert_eq!(
            action[0].to_bits(),
            expected[0],
            "golden image {i}: host vs export"
        );
    }

    let per_tick = instructions_per_systick(&stdout);
    let summary = &records(&stdout, "golden_summary")[0];
    let inference = (num(summary, "ticks_max") as f64 * per_tick).round() as u64;
    let macs = num(&records(&stdout, "boot")[0], "macs");
    assert_eq!(macs as usize, policy.macs());
    let stack = num(&records(&stdout, "memory")[0], "stack_bytes");
    let (flash, static_ram, _) = sizes(&elf);
    println!(
        "{} ({machine}): camera policy inference {inference} instructions for {macs} MACs = {:.3} per MAC; \
         flash {flash} B, RAM {} B ({static_ram} static + {stack} stack)",
        spec.core,
        inference as f64 / macs as f64,
        static_ram + stack,
    );
    let budgets = budgets();
    let mut failures = Vec::new();
    for (key, figure) in [
        ("pixel_inference_instructions", inference),
        ("pixel_flash_bytes", flash),
        ("pixel_ram_bytes", static_ram + stack),
    ] {
        within_budget(&budgets, machine, key, figure, &mut failures);
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
