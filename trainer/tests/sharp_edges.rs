//! The command line as a hostile user drives it: a closed stdout, paths that are not files,
//! absurd counts, edited or non-finite records, outputs that exist, and messages that must
//! name the fault. Each case gives the documented outcome: exit 0, 1 or 2, one line naming
//! the file or value at fault, no panic, nothing outside the named output replaced.

mod common;
use common::TempPath;
use std::io::Read;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

/// Exit 2 with one line on stderr that contains `needle`.
fn refused(args: &[&str], needle: &str) -> String {
    let out = trainer(args);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    stderr
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A finished short run and its int8-only export, shared by the tests (made once).
struct Fixture {
    _root: tempfile::TempDir,
    run: PathBuf,
    policy: PathBuf,
    sweep: PathBuf,
    spec: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = tempfile::tempdir().unwrap();
        let run = root.path().join("run");
        let out = trainer(&[
            "train", "--out", s(&run), "--preset", "tiny", "--steps", "1200", "--eval-freq",
            "600", "--eval-episodes", "2", "--quiet",
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let policy = root.path().join("run.policy");
        let out = trainer(&[
            "export", "--run", s(&run), "--out", s(&policy), "--int8-only", "--episodes", "1",
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let spec = root.path().join("spec.toml");
        std::fs::write(
            &spec,
            "seeds = \"0..2\"\n[base]\npreset = \"tiny\"\nsteps = 400\nlearning_starts = 100\neval_freq = 400\neval_episodes = 1\n",
        )
        .unwrap();
        let sweep = root.path().join("sweep");
        let out = trainer(&["sweep", "--spec", s(&spec), "--out", s(&sweep), "--quiet"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        Fixture {
            _root: root,
            run,
            policy,
            sweep,
            spec,
        }
    })
}

/// Runs `args` with stdout a pipe whose reader is already gone: the command must end quietly
/// (exit 0 as if finished, or 141 as coreutils do), never with a panic.
fn with_closed_stdout(args: &[&str]) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    assert!(
        matches!(status.code(), Some(0 | 141)),
        "{args:?}: {status} {stderr}"
    );
}

#[test]
fn every_command_that_prints_ends_quietly_on_a_closed_pipe() {
    let f = fixture();
    let dir = TempPath::new("pipe");
    std::fs::create_dir_all(&*dir).unwrap();
    let actions = dir.join("actions.csv");
    std::fs::write(&actions, "0.5\n-0.5\n").unwrap();
    let exported = dir.join("again.policy");
    let train_out = dir.join("train");
    let report_out = dir.join("report");
    for args in [
        vec!["train", "--print-config", "--preset", "paper"],
        vec![
            "train",
            "--out",
            s(&train_out),
            "--preset",
            "tiny",
            "--steps",
            "300",
            "--quiet",
        ],
        vec!["eval", "--policy", s(&f.policy), "--episodes", "2"],
        vec!["eval", "--run", s(&f.run), "--episodes", "1", "--json"],
        vec![
            "baseline",
            "--controller",
            "random",
            "--env",
            "pendulum",
            "--episodes",
            "2",
        ],
        vec!["compare", s(&f.run), "--json"],
        vec!["compare", s(&f.run)],
        vec!["report", s(&f.sweep), "--out", s(&report_out)],
        vec!["scores", s(&f.sweep), "--episodes", "1"],
        vec!["sweep", "--out", s(&f.sweep), "--status"],
        vec![
            "sweep",
            "--spec",
            s(&f.spec),
            "--out",
            s(&f.sweep),
            "--quiet",
        ],
        vec![
            "export",
            "--run",
            s(&f.run),
            "--out",
            s(&exported),
            "--episodes",
            "1",
            "--force",
        ],
        vec!["rollout", "--env", "pendulum", "--actions", s(&actions)],
    ] {
        with_closed_stdout(&args);
    }
}

#[test]
fn counts_beyond_any_sensible_run_are_refused_before_anything_is_allocated() {
    let f = fixture();
    let huge = "18446744073709551615";
    let out = TempPath::new("never.policy");
    for args in [
        vec!["eval", "--policy", s(&f.policy), "--episodes", huge],
        vec![
            "baseline",
            "--controller",
            "random",
            "--env",
            "pendulum",
            "--episodes",
            huge,
        ],
        vec![
            "export",
            "--run",
            s(&f.run),
            "--out",
            s(&out),
            "--episodes",
            huge,
        ],
        vec!["scores", s(&f.sweep), "--episodes", huge],
    ] {
        refused(&args, "must be 1 to 100000");
    }
    assert!(!out.exists());
    refused(
        &["train", "--print-config", "--seed", "9223372036854775808"],
        "9223372036854775808 is not in 0..=9223372036854775807",
    );
}

#[test]
fn sweep_specs_too_large_or_contradictory_are_refused_in_well_under_a_second() {
    let dir = TempPath::new("specs");
    std::fs::create_dir_all(&*dir).unwrap();
    let spec = dir.join("spec.toml");
    for (text, needle) in [
        (
            "seeds = \"0..18446744073709551615\"\n",
            "more than the 10000",
        ),
        ("seeds = \"0..1000000000\"\n", "more than the 10000"),
        (
            "seeds = [0]\n[random]\nsamples = 1000000000000\ntau = { uniform = [0.001, 0.01] }\n",
            "a count from 1 to 10000",
        ),
        (
            "seeds = [18446744073709551615]\n",
            "beyond TOML's largest integer",
        ),
        ("seeds = [-1]\n", "-1 is not a seed"),
        (
            "seeds = \"0..100\"\n[grid]\ntau = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]\ngamma = [0.9, 0.91, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99]\nbatch_size = [16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192]\n",
            "100000 runs planned",
        ),
        (
            "seeds = [0]\ncases = [{ tau = 0.01 }]\n[grid]\ntau = [0.02]\n",
            "`tau` is set in both cases and [grid]",
        ),
        (
            "seeds = [0]\n[grid]\ntau = [0.02]\n[random]\nsamples = 2\ntau = { uniform = [0.001, 0.01] }\n",
            "`tau` is set in both [grid] and [random]",
        ),
    ] {
        std::fs::write(&spec, text).unwrap();
        let started = Instant::now();
        let out = dir.join("out");
        refused(&["sweep", "--spec", s(&spec), "--out", s(&out)], needle);
        assert!(started.elapsed() < Duration::from_secs(1), "{text}");
        assert!(!out.exists(), "{text}");
    }
}

#[test]
fn eval_f32_on_a_file_without_f32_weights_is_refused() {
    let f = fixture();
    refused(
        &["eval", "--policy", s(&f.policy), "--f32"],
        "--f32 needs the f32 weights",
    );
}

/// A copy of the fixture run in a fresh folder.
fn copied_run(name: &str) -> TempPath {
    let dir = TempPath::new(name);
    copy_run_into(&dir);
    dir
}

/// Copies the fixture run's files (not its lock) into `dir`, created if missing.
fn copy_run_into(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for entry in std::fs::read_dir(&fixture().run).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_file() && entry.file_name() != ".lock" {
            std::fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
        }
    }
}

/// A copy of the fixture sweep (plan, spec copy and finished runs) under a fresh folder.
fn copied_sweep(name: &str) -> (TempPath, PathBuf) {
    let root = TempPath::new(name);
    std::fs::create_dir_all(&*root).unwrap();
    let copy = root.join("sweep");
    let copied = Command::new("cp")
        .arg("-a")
        .arg(&fixture().sweep)
        .arg(&copy)
        .status()
        .unwrap();
    assert!(copied.success());
    (root, copy)
}

#[test]
fn an_edited_or_non_finite_metrics_row_is_refused_not_averaged() {
    let run = copied_run("edited");
    let path = run.join("metrics.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let eval = text.lines().find(|l| l.starts_with("eval,")).unwrap();
    let ret = eval.split(',').nth(3).unwrap();
    // An edited return (its checksum no longer matches).
    std::fs::write(&path, text.replacen(ret, "-1.0", 1)).unwrap();
    refused(&["compare", s(&run)], "checksum mismatch");
    refused(&["report", s(&run)], "checksum mismatch");
    // A NaN return with a valid checksum (a row no edit made).
    let cols: Vec<&str> = eval.rsplitn(2, ',').collect();
    let row = cols[1].replacen(ret, "NaN", 1);
    let sealed = trainer::train::sealed_row(&row);
    std::fs::write(&path, text.replacen(&format!("{eval}\n"), &sealed, 1)).unwrap();
    refused(&["compare", s(&run)], "not finite");
}

#[test]
fn a_run_reached_twice_through_links_is_counted_once() {
    let f = fixture();
    let root = TempPath::new("linked");
    std::fs::create_dir_all(&*root).unwrap();
    std::os::unix::fs::symlink(&f.sweep, root.join("sweep")).unwrap();
    std::os::unix::fs::symlink(&f.sweep, root.join("again")).unwrap();
    // A loop back to the folder itself.
    std::os::unix::fs::symlink(&*root, root.join("loop")).unwrap();
    let out = trainer(&["report", s(&root), "--json", "--out", s(&root.join("r"))]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let seeds = report["tables"][0]["rows"][0]["seeds"].as_u64().unwrap();
    assert_eq!(seeds, 2, "{report}");
}

#[test]
fn a_corrupt_summary_is_named_as_such_by_report_and_listed_by_scores() {
    let root = TempPath::new("corrupt-summary");
    std::fs::create_dir_all(&*root).unwrap();
    let good = root.join("a");
    let bad = root.join("b");
    for d in [&good, &bad] {
        copy_run_into(d);
    }
    std::fs::write(bad.join("summary.json"), "{ not json").unwrap();
    let out = trainer(&["report", s(&root), "--out", s(&root.join("r"))]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("summary.json is corrupt"),
        "{text}"
    );
    let out = trainer(&["scores", s(&root), "--episodes", "1"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("left out: ") && text.contains("summary.json is corrupt"),
        "{text}"
    );
}

#[test]
fn outputs_that_exist_or_are_not_files_are_refused_before_any_work() {
    let f = fixture();
    // A device: nothing replaced, nothing written beside it.
    refused(
        &["export", "--run", s(&f.run), "--out", "/dev/null"],
        "/dev/null: exists and is not a regular file",
    );
    assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
    assert!(!Path::new("/dev/null.golden").exists());
    // An existing file: refused without --force, replaced with it.
    let dir = TempPath::new("exists");
    std::fs::create_dir_all(&*dir).unwrap();
    let out = dir.join("p.policy");
    std::fs::write(&out, b"mine").unwrap();
    refused(
        &[
            "export",
            "--run",
            s(&f.run),
            "--out",
            s(&out),
            "--episodes",
            "1",
        ],
        "exists; pass --force to replace it",
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"mine");
    let o = trainer(&[
        "export",
        "--run",
        s(&f.run),
        "--out",
        s(&out),
        "--episodes",
        "1",
        "--force",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // More golden vectors than held-out states: refused, not silently fewer.
    refused(
        &[
            "export",
            "--run",
            s(&f.run),
            "--out",
            s(&dir.join("g.policy")),
            "--golden",
            "100000",
        ],
        "--golden 100000: the run has",
    );
}

#[test]
fn input_paths_that_are_not_regular_files_are_refused_without_blocking() {
    let f = fixture();
    let dir = TempPath::new("paths");
    std::fs::create_dir_all(&*dir).unwrap();
    let fifo = dir.join("fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let dangling = dir.join("dangling");
    std::os::unix::fs::symlink(dir.join("nowhere"), &dangling).unwrap();
    let folder = dir.join("folder");
    std::fs::create_dir(&folder).unwrap();
    let out = dir.join("o");
    // Outputs that are not files: a FIFO where a plot or a policy goes.
    let fifo_png = dir.join("fifo.png");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo_png)
            .status()
            .unwrap()
            .success()
    );
    for args in [
        vec!["compare", s(&f.run), "--plot", s(&fifo_png)],
        vec![
            "eval",
            "--run",
            s(&f.run),
            "--episodes",
            "1",
            "--q-vs-return",
            s(&fifo_png),
        ],
        vec!["export", "--run", s(&f.run), "--out", s(&fifo), "--force"],
    ] {
        let o = trainer(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("not a regular file"), "{args:?}: {err}");
    }
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    for bad in [s(&fifo), "/dev/zero", s(&folder), s(&dangling)] {
        let started = Instant::now();
        for args in [
            vec!["eval", "--policy", bad],
            vec!["eval", "--run", bad],
            vec!["export", "--run", bad, "--out", s(&out)],
            vec!["compare", bad],
            vec!["train", "--config", bad, "--print-config"],
            vec!["train", "--resume", bad],
            vec!["sweep", "--spec", bad, "--out", s(&out)],
            vec!["rollout", "--env", "pendulum", "--actions", bad],
        ] {
            let o = trainer(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
            assert!(err.contains(bad), "{args:?}: {err}");
        }
        assert!(started.elapsed() < Duration::from_secs(10), "{bad} blocked");
    }
}

#[test]
fn a_sweep_never_rewrites_a_damaged_plan_or_hides_started_runs() {
    let f = fixture();
    let (root, copy) = copied_sweep("sweeps");
    // Fewer seeds than the runs it started.
    let fewer = root.join("fewer.toml");
    let spec = std::fs::read_to_string(&f.spec).unwrap();
    std::fs::write(&fewer, spec.replace("\"0..2\"", "\"0..1\"")).unwrap();
    refused(
        &["sweep", "--spec", s(&fewer), "--out", s(&copy)],
        "no longer plans 1 run(s) this sweep has started",
    );
    // A plan.bin whose checksum fails: refused by the sweep as by --status.
    let plan = copy.join("plan.bin");
    let mut bytes = std::fs::read(&plan).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x40;
    std::fs::write(&plan, &bytes).unwrap();
    refused(
        &["sweep", "--spec", s(&f.spec), "--out", s(&copy)],
        "plan.bin",
    );
    assert_eq!(std::fs::read(&plan).unwrap(), bytes);
    // A sweep folder that does not exist is said to be missing.
    refused(
        &["sweep", "--out", s(&root.join("missing")), "--status"],
        "no such sweep folder",
    );
}

#[test]
fn resuming_restores_an_edited_config_and_clears_a_killed_write() {
    let run = copied_run("resume");
    let config = run.join("config.toml");
    let original = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, original.replace("tau = ", "tau = 0.5 # ")).unwrap();
    std::fs::write(run.join(".checkpoint.bin.Ab12Cd.bin"), b"half a checkpoint").unwrap();
    let out = trainer(&["train", "--resume", s(&run), "--quiet"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("rewritten"));
    assert_eq!(std::fs::read_to_string(&config).unwrap(), original);
    assert!(!run.join(".checkpoint.bin.Ab12Cd.bin").exists());
}

#[test]
fn a_sweep_whose_run_cannot_start_says_why() {
    let f = fixture();
    let (_root, copy) = copied_sweep("unwritable");
    // A file where a run's folder goes: the run cannot start, nor can its error.txt be
    // written (as in a read-only folder, which root would write through).
    let run = walk(&copy)
        .into_iter()
        .find(|p| p.ends_with("seed-1"))
        .unwrap();
    std::fs::remove_dir_all(&run).unwrap();
    std::fs::write(&run, b"in the way").unwrap();
    let o = trainer(&[
        "sweep",
        "--spec",
        s(&f.spec),
        "--out",
        s(&copy),
        "--jobs",
        "1",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("seed-1: failed: ") && err.contains("is a file"),
        "{err}"
    );
    assert!(!err.contains("resumes on the next call"), "{err}");
}

/// Every folder under `dir`.
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        if entry.file_type().unwrap().is_dir() {
            out.push(entry.path());
            out.extend(walk(&entry.path()));
        }
    }
    out
}

#[test]
fn a_plot_path_that_is_not_png_is_named() {
    let f = fixture();
    refused(
        &["compare", s(&f.run), "--plot", "curves.jpg"],
        "must name a .png file",
    );
}

mod random_specs {
    use proptest::prelude::*;
    use std::time::{Duration, Instant};
    use trainer::sweep::spec::{MAX_RUNS, Spec};

    /// `seeds` as a user might write it: a range (up to u64's end), or a list (negative and
    /// huge seeds among them).
    fn seeds() -> impl Strategy<Value = String> {
        prop_oneof![
            (any::<u64>(), any::<u64>()).prop_map(|(a, b)| format!("seeds = \"{a}..{b}\"")),
            (0u64..20, 0u64..20_000).prop_map(|(a, n)| format!("seeds = \"{a}..{}\"", a + n)),
            prop::collection::vec(-3i64..i64::MAX, 0..20).prop_map(|v| format!("seeds = {v:?}")),
        ]
    }

    /// `cases` (a top-level key) and the `[grid]` and `[random]` tables, drawing their fields
    /// from a small pool so that they overlap often, with counts from 0 to huge.
    fn blocks() -> impl Strategy<Value = (String, String)> {
        let field = prop::sample::select(vec!["tau", "gamma", "batch_size", "actor_lr"]);
        (
            prop::collection::vec((field.clone(), 0usize..12), 0..4),
            prop::collection::vec(field.clone(), 0..3),
            prop::option::of((prop::collection::vec(field, 1..3), 0u64..2_000_000_000_000)),
        )
            .prop_map(|(mut grid, mut cases, mut random)| {
                // A key twice in one table is TOML's own error; the overlaps worth drawing are
                // between the tables.
                grid.sort();
                grid.dedup_by_key(|(f, _)| *f);
                cases.sort();
                cases.dedup();
                if let Some((fields, _)) = random.as_mut() {
                    fields.sort();
                    fields.dedup();
                }
                let mut top = String::new();
                if !cases.is_empty() {
                    let case: Vec<String> = cases.iter().map(|f| format!("{f} = 0.5")).collect();
                    top += &format!("cases = [{{ {} }}]\n", case.join(", "));
                }
                let mut tables = String::new();
                if !grid.is_empty() {
                    tables += "[grid]\n";
                    for (f, n) in &grid {
                        let values: Vec<String> = (0..*n).map(|k| format!("{}", k + 1)).collect();
                        tables += &format!("{f} = [{}]\n", values.join(", "));
                    }
                }
                if let Some((fields, samples)) = random {
                    tables += &format!("[random]\nsamples = {samples}\n");
                    for f in fields {
                        tables += &format!("{f} = {{ uniform = [0.001, 0.01] }}\n");
                    }
                }
                (top, tables)
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Any spec is planned or refused, within a second (so within bounded memory), and a
        /// planned one never holds more than MAX_RUNS runs.
        #[test]
        fn any_spec_is_planned_or_refused_quickly(seeds in seeds(), (top, tables) in blocks()) {
            let text = format!("{seeds}\n{top}[base]\npreset = \"tiny\"\nsteps = 1000\n{tables}");
            let started = Instant::now();
            let planned = Spec::parse(&text).and_then(|s| s.expand());
            prop_assert!(started.elapsed() < Duration::from_secs(1), "{}", text);
            if let Ok(runs) = &planned {
                prop_assert!(!runs.is_empty() && runs.len() <= MAX_RUNS, "{}", text);
            }
        }
    }
}

#[test]
fn export_writes_the_policy_as_a_c_array_and_replaces_no_header_it_was_not_told_to() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.policy");
    let [h, c] = artifacts::c_array::paths(&out);
    std::fs::write(&h, b"mine").unwrap();
    let args = [
        "export",
        "--run",
        s(&f.run),
        "--out",
        s(&out),
        "--episodes",
        "1",
        "--c-array",
    ];
    refused(&args, "exists; pass --force to replace it");
    assert!(
        !out.exists() && !c.exists(),
        "nothing written when one output is refused"
    );
    assert_eq!(std::fs::read(&h).unwrap(), b"mine");
    let done = trainer(&[&args[..], &["--force"]].concat());
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let policy = std::fs::read(&out).unwrap();
    let header = std::fs::read_to_string(&h).unwrap();
    let source = std::fs::read_to_string(&c).unwrap();
    assert!(
        header.contains(&format!("#define RUN_POLICY_LEN {}u", policy.len())),
        "{header}"
    );
    let listed: Vec<u8> = source
        .split(|ch: char| !ch.is_ascii_alphanumeric())
        .filter_map(|t| t.strip_prefix("0x"))
        .map(|t| u8::from_str_radix(t, 16).unwrap())
        .collect();
    assert_eq!(listed, policy, "the array holds the file's bytes");
}
