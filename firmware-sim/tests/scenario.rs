//! Scenario files: every built-in resolves, and each kind of bad value is rejected with a
//! message that names its field.

use firmware_sim::scenario::{BUILT_IN, Scenario};

fn error_of(text: &str) -> String {
    match Scenario::parse(text).and_then(Scenario::resolve) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn built_in_scenarios_resolve() {
    for (name, text) in BUILT_IN {
        let s = Scenario::parse(text).unwrap().resolve().unwrap();
        assert_eq!(s.scenario.name, name);
        assert!(s.substeps >= 1);
        // The shipped files on disk are the embedded ones.
        let on_disk = std::fs::read_to_string(format!("scenarios/{name}.toml")).unwrap();
        assert_eq!(on_disk, text);
    }
}

#[test]
fn bad_values_name_their_field() {
    let t = BUILT_IN[0].1;
    let edit = |from: &str, to: &str| {
        assert!(t.contains(from), "the pendulum scenario lacks `{from}`");
        t.replace(from, to)
    };
    let fault = |body: &str| format!("{t}\n[[faults]]\n{body}\n");
    let cases = [
        ("alpah", edit("alpha = 5.0", "alpah = 5.0")),
        ("plant", edit("plant = \"pendulum\"", "plant = \"acrobot\"")),
        (
            "control_period_s",
            edit("control_period_s = 0.05", "control_period_s = -0.05"),
        ),
        (
            "plant_dt_s",
            edit("plant_dt_s = 0.001", "plant_dt_s = 0.003"),
        ),
        ("ticks", edit("ticks = 200", "ticks = 0")),
        (
            "safe_action",
            edit("safe_action = [0.0]", "safe_action = [0.0, 1.0]"),
        ),
        (
            "mcu.target",
            edit("target = \"netduinoplus2\"", "target = \"esp32\""),
        ),
        (
            "mcu.clock_hz",
            edit(
                "budget_fraction = 0.5",
                "budget_fraction = 0.5\nclock_hz = 0.0",
            ),
        ),
        (
            "mcu.budget_fraction",
            edit("budget_fraction = 0.5", "budget_fraction = 1.5"),
        ),
        (
            "sensor.channels[1].state",
            edit("state = \"thetadot\", bits", "state = \"thetadott\", bits"),
        ),
        (
            "sensor.channels",
            edit("state = \"thetadot\", bits", "state = \"theta\", bits"),
        ),
        (
            "sensor.channels[0].bits",
            edit("bits = 12, low = -3.14", "bits = 40, low = -3.14"),
        ),
        (
            "actuator.rate_limit",
            edit("rate_limit = [40.0]", "rate_limit = [-1.0]"),
        ),
        (
            "safety.bounds[0].state",
            edit(
                "bounds = [{ state = \"thetadot\"",
                "bounds = [{ state = \"speed\"",
            ),
        ),
        (
            "safety.bounds[0].gravity_gain",
            edit("gravity_gain = 15.0", "gravity_gain = -15.0"),
        ),
        ("safety.margin", edit("margin = 0.1", "margin = 8.0")),
        ("safety.alpha", edit("alpha = 5.0", "alpha = -5.0")),
        (
            "initial.low",
            edit("low = [2.141592653589793, -6.8]", "low = [0.0]"),
        ),
        (
            "faults[0].start",
            fault("kind = \"dropped_samples\"\nstart = 5\nend = 5"),
        ),
        (
            "faults[0].mask",
            fault("kind = \"corrupt_policy\"\nbyte = 5\nmask = 0"),
        ),
        (
            "faults[0].end",
            fault("kind = \"dropped_samples\"\nstart = 5\nend = 201"),
        ),
        (
            "safe_action",
            edit("safe_action = [0.0]", "safe_action = [100.0]"),
        ),
        ("ticks", edit("ticks = 200", "ticks = 1000000000")),
        (
            "sensor.latency_ticks",
            edit("latency_ticks = 1", "latency_ticks = 200"),
        ),
        ("episodes", edit("episodes = 100", "episodes = 0")),
        (
            "estimator.arithmetic",
            format!("{t}\n[estimator]\narithmetic = \"f16\"\n"),
        ),
    ];
    for (field, text) in cases {
        let err = error_of(&text);
        assert!(err.contains(field), "expected `{field}` in: {err}");
        assert!(!err.contains('\n'), "one line: {err}");
    }
}

#[test]
fn the_prediction_computes_in_the_targets_cheaper_arithmetic_unless_the_scenario_says() {
    use deployment::Arithmetic;
    let t = BUILT_IN[0].1;
    let on = |target: &str, extra: &str| {
        let text = t.replace(
            "target = \"netduinoplus2\"",
            &format!("target = \"{target}\""),
        ) + extra;
        let s = Scenario::parse(&text).unwrap().resolve().unwrap();
        assert_eq!(s.deployment(true).prediction_arithmetic, s.arithmetic);
        s.arithmetic
    };
    assert_eq!(on("netduinoplus2", ""), Arithmetic::F32);
    assert_eq!(on("mps3-an547", ""), Arithmetic::F32);
    assert_eq!(on("microbit", ""), Arithmetic::Q16);
    assert_eq!(on("mps2-an385", ""), Arithmetic::Q16);
    let f32_on_m0 = "\n[estimator]\narithmetic = \"f32\"\n";
    assert_eq!(on("microbit", f32_on_m0), Arithmetic::F32);
    let q16_on_m4f = "\n[estimator]\narithmetic = \"q16\"\n";
    assert_eq!(on("netduinoplus2", q16_on_m4f), Arithmetic::Q16);
}

#[test]
fn unknown_scenario_is_not_found() {
    let err = Scenario::load("no-such-scenario").unwrap_err().to_string();
    assert!(
        err.contains("no-such-scenario") && err.contains("built in"),
        "{err}"
    );
}
