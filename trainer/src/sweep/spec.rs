//! The sweep spec, a TOML file, and its expansion into planned runs.
//!
//! ```toml
//! seeds = "0..10"            # a half-open range, or a list: [0, 3, 7]
//! threads = 1                # per run (trainer train --threads); default 1
//!
//! [base]                     # config fields every run starts from, as in a --config file
//! preset = "tiny"
//! algo = "td3"
//! steps = 10000
//!
//! cases = [{}, { batch_norm = false }]   # optional: settings side by side (not combined)
//!
//! [grid]                     # optional: every combination of these values, for each case
//! env = ["pendulum", "cartpole-swingup"]
//! tau = [0.005, 0.01]
//!
//! [random]                   # optional: settings drawn at random, for each grid point
//! samples = 4
//! seed = 0
//! actor_lr = { log_uniform = [1e-4, 1e-3] }
//! noise_sigma = { uniform = [0.05, 0.3] }
//! batch_size = { choice = [64, 100, 256] }
//! ```
//!
//! Runs are settings x seeds, a setting being a case, a grid point and a random draw. Its
//! folder is named after its case's and grid values (`batch_norm=false,tau=0.01`, `base`
//! with neither), with `sample-K` for its random draw; each
//! seed's run is `seed-N` inside it.

use crate::config::{Config, ConfigError, Overrides};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::ops::Range;

/// The most runs a sweep may plan: more than a Slurm array takes by default (1,001), less
/// than a folder listing a person can read.
pub const MAX_RUNS: usize = 10_000;
/// The longest setting folder name before it is replaced by `setting-K` (file systems allow
/// 255 bytes).
const MAX_NAME_LEN: usize = 120;

/// Why a spec was refused.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The TOML is malformed, has an unknown key, or a value of the wrong type.
    #[error("{0}")]
    Toml(String),
    /// `seeds` is neither a range `"A..B"` with A < B nor a list of seeds.
    #[error("seeds: {0}")]
    Seeds(String),
    /// `[grid]` is present with no field, a field with no value, or `cases` is empty.
    #[error("grid: {0}")]
    EmptyGrid(String),
    /// A `[random]` entry is not a distribution, or its bounds are wrong.
    #[error("random.{field}: {reason}")]
    Random {
        /// The field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// `seed` is set in `[base]`, `[grid]` or `cases`: seeds come from `seeds`.
    #[error("{0}: `seed` is set by the spec's `seeds`, not as a config field")]
    SeedField(&'static str),
    /// A run's configuration is refused.
    #[error("run {run}: {source}")]
    Config {
        /// The run's folder inside the sweep.
        run: String,
        /// Why.
        source: ConfigError,
    },
    /// Two settings get the same folder name.
    #[error("settings {0:?} and {1:?} map to the same folder name; rename a value")]
    NameClash(String, String),
    /// More than [`MAX_RUNS`] runs (the count saturates: it is checked before any is made).
    #[error("{0} runs planned, more than the {MAX_RUNS} a sweep takes")]
    TooMany(usize),
    /// A field is set in two of `cases`, `[grid]` and `[random]`: which value a run takes
    /// would be one of them silently, and its folder name could say the other.
    #[error("`{field}` is set in both {first} and {second}; set each field in one of them")]
    Overlap {
        /// The field.
        field: String,
        /// Where it is set first.
        first: &'static str,
        /// And again.
        second: &'static str,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    /// A range `"A..B"` or a list of seeds (read by [`seeds_of`]).
    seeds: toml::Value,
    #[serde(default = "one")]
    threads: u16,
    #[serde(default)]
    base: toml::Table,
    grid: Option<toml::Table>,
    random: Option<toml::Table>,
    cases: Option<Vec<toml::Table>>,
}

fn one() -> u16 {
    1
}

/// A distribution a `[random]` field is drawn from.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Distribution {
    Uniform([f64; 2]),
    LogUniform([f64; 2]),
    Choice(Vec<toml::Value>),
}

impl Distribution {
    fn check(&self) -> Result<(), String> {
        match self {
            Distribution::Uniform([lo, hi]) if !(lo.is_finite() && hi.is_finite() && lo < hi) => {
                Err(format!(
                    "uniform needs finite bounds low < high, got [{lo}, {hi}]"
                ))
            }
            Distribution::LogUniform([lo, hi]) if !(*lo > 0.0 && hi.is_finite() && lo < hi) => Err(
                format!("log_uniform needs bounds 0 < low < high, got [{lo}, {hi}]"),
            ),
            Distribution::Choice(v) if v.is_empty() => Err("choice has no values".into()),
            _ => Ok(()),
        }
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> toml::Value {
        match self {
            Distribution::Uniform([lo, hi]) => rng.random_range(*lo..*hi).into(),
            Distribution::LogUniform([lo, hi]) => rng.random_range(lo.ln()..hi.ln()).exp().into(),
            Distribution::Choice(v) => v[rng.random_range(0..v.len())].clone(),
        }
    }
}

/// A parsed spec.
#[derive(Clone, Debug)]
pub struct Spec {
    /// The seeds, in order.
    pub seeds: Vec<u64>,
    /// Threads per run.
    pub threads: u16,
    base: toml::Table,
    cases: Vec<toml::Table>,
    grid: Vec<(String, Vec<toml::Value>)>,
    random: Option<RandomDraws>,
}

/// The `[random]` block: `samples` draws of every field, from a generator seeded with `seed`.
#[derive(Clone, Debug)]
struct RandomDraws {
    samples: usize,
    seed: u64,
    fields: Vec<(String, Distribution)>,
}

/// One run of a sweep, as planned.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRun {
    /// Its folder inside the sweep's, e.g. `env=pendulum,tau=0.01/seed-3`.
    pub dir: String,
    /// Its full configuration.
    pub config: Config,
}

/// The spec's `seeds`: a range `"A..B"` or a non-empty list of seeds, each 0 to `i64::MAX`
/// (TOML's largest integer), at most [`MAX_RUNS`] of them.
fn seeds_of(value: toml::Value) -> Result<Vec<u64>, SpecError> {
    let list = match value {
        toml::Value::String(text) => return Ok(seed_range(&text)?.collect()),
        toml::Value::Array(list) => list,
        other => {
            return Err(SpecError::Seeds(format!(
                "{other} is neither a range like \"0..10\" nor a list like [0, 1, 2]"
            )));
        }
    };
    if list.is_empty() {
        return Err(SpecError::Seeds("the list is empty".into()));
    }
    if list.len() > MAX_RUNS {
        return Err(SpecError::TooMany(list.len()));
    }
    list.into_iter()
        .map(|v| match v {
            toml::Value::Integer(n) if n >= 0 => Ok(n as u64),
            other => Err(SpecError::Seeds(format!(
                "{other} is not a seed: seeds are whole numbers from 0 to {} (TOML's largest integer)",
                i64::MAX
            ))),
        })
        .collect()
}

/// Parses `"A..B"` (A < B) into a range.
fn seed_range(text: &str) -> Result<Range<u64>, SpecError> {
    let bad = || {
        SpecError::Seeds(format!(
            "{text:?} is not a range; write \"0..10\" (seeds 0 to 9) or a list like [0, 1, 2]"
        ))
    };
    let (a, b) = text.split_once("..").ok_or_else(bad)?;
    let (a, b) = (a.trim().parse::<u64>(), b.trim().parse::<u64>());
    match (a, b) {
        (Ok(a), Ok(b)) if a < b && b - a > MAX_RUNS as u64 => Err(SpecError::TooMany(
            usize::try_from(b - a).unwrap_or(usize::MAX),
        )),
        (Ok(a), Ok(b)) if a < b && b - 1 > i64::MAX as u64 => Err(SpecError::Seeds(format!(
            "{text:?} goes beyond seed {} (TOML's largest integer)",
            i64::MAX
        ))),
        (Ok(a), Ok(b)) if a < b => Ok(a..b),
        (Ok(a), Ok(b)) => Err(SpecError::Seeds(format!(
            "{text:?} is empty: the range {a}..{b} holds no seed"
        ))),
        _ => Err(bad()),
    }
}

impl Spec {
    /// Parses a spec's text.
    ///
    /// ```
    /// use trainer::sweep::spec::Spec;
    /// let spec = Spec::parse("seeds = \"0..3\"\n[base]\npreset = \"tiny\"\n[grid]\ntau = [0.005, 0.01]").unwrap();
    /// let runs = spec.expand().unwrap();
    /// assert_eq!(runs.len(), 6);
    /// assert_eq!(runs[4].dir, "tau=0.01/seed-1");
    /// assert!(Spec::parse("seeds = \"3..1\"").unwrap_err().to_string().contains("empty"));
    /// ```
    pub fn parse(text: &str) -> Result<Spec, SpecError> {
        let file: SpecFile = toml::from_str(text).map_err(|e| {
            let at = e
                .span()
                .map(|s| format!(" (line {})", text[..s.start].lines().count().max(1)))
                .unwrap_or_default();
            // toml's words for an integer beyond i64 ("u64 value was too large") name a type
            // the spec never mentions.
            let message = match e.message().trim_end() {
                m if m.contains("value was too large") => {
                    format!("an integer beyond TOML's largest integer, {}", i64::MAX)
                }
                m => m.to_string(),
            };
            SpecError::Toml(format!("{message}{at}"))
        })?;
        let seeds = seeds_of(file.seeds)?;
        let mut unique = seeds.clone();
        unique.sort_unstable();
        unique.dedup();
        if unique.len() != seeds.len() {
            return Err(SpecError::Seeds("a seed appears twice".into()));
        }
        if file.threads == 0 || file.threads > 2 {
            return Err(SpecError::Toml(format!(
                "threads: {} (a run uses 1 or 2)",
                file.threads
            )));
        }
        if file.base.contains_key("seed") {
            return Err(SpecError::SeedField("base"));
        }
        let grid = match file.grid {
            None => Vec::new(),
            Some(t) if t.is_empty() => {
                return Err(SpecError::EmptyGrid(
                    "[grid] names no field; give each field a list of values, or leave it out"
                        .into(),
                ));
            }
            Some(t) => t
                .into_iter()
                .map(|(field, values)| match values {
                    _ if field == "seed" => Err(SpecError::SeedField("grid")),
                    toml::Value::Array(v) if v.is_empty() => {
                        Err(SpecError::EmptyGrid(format!("`{field}` has no values")))
                    }
                    toml::Value::Array(v) => Ok((field, v)),
                    other => Err(SpecError::EmptyGrid(format!(
                        "`{field}` must be a list of values, got {other}"
                    ))),
                })
                .collect::<Result<_, _>>()?,
        };
        let random = file.random.map(parse_random).transpose()?;
        let cases = match file.cases {
            None => vec![toml::Table::new()],
            Some(c) if c.is_empty() => {
                return Err(SpecError::EmptyGrid(
                    "cases is an empty list; give at least one case ({} is the base), or leave it out"
                        .into(),
                ));
            }
            Some(c) if c.iter().any(|t| t.contains_key("seed")) => {
                return Err(SpecError::SeedField("cases"));
            }
            Some(c) => c,
        };
        let grid_fields: Vec<&String> = grid.iter().map(|(f, _)| f).collect();
        let random_fields: Vec<&String> = random
            .iter()
            .flat_map(|r| r.fields.iter().map(|(f, _)| f))
            .collect();
        let case_fields: Vec<&String> = cases.iter().flat_map(|c| c.keys()).collect();
        for (first, a, second, b) in [
            ("cases", &case_fields, "[grid]", &grid_fields),
            ("cases", &case_fields, "[random]", &random_fields),
            ("[grid]", &grid_fields, "[random]", &random_fields),
        ] {
            if let Some(field) = a.iter().find(|f| b.contains(f)) {
                return Err(SpecError::Overlap {
                    field: field.to_string(),
                    first,
                    second,
                });
            }
        }
        // The size of the plan, before any of it is made.
        let settings = grid
            .iter()
            .map(|(_, v)| v.len())
            .chain(random.iter().map(|r| r.samples))
            .fold(cases.len(), usize::saturating_mul);
        let total = settings.saturating_mul(seeds.len());
        if total > MAX_RUNS {
            return Err(SpecError::TooMany(total));
        }
        Ok(Spec {
            seeds,
            threads: file.threads,
            cases,
            base: file.base,
            grid,
            random,
        })
    }

    /// The runs: every setting (grid point, then random draw) with every seed, each
    /// configuration resolved and checked.
    pub fn expand(&self) -> Result<Vec<PlannedRun>, SpecError> {
        let mut settings: Vec<(String, toml::Table)> = self
            .cases
            .iter()
            .map(|case| {
                let name = case
                    .iter()
                    .map(|(f, v)| format!("{f}={}", value_name(v)))
                    .collect::<Vec<_>>()
                    .join(",");
                (name, case.clone())
            })
            .collect();
        for (field, values) in &self.grid {
            settings = settings
                .into_iter()
                .flat_map(|(name, table)| {
                    values.iter().map(move |v| {
                        let mut t = table.clone();
                        t.insert(field.clone(), v.clone());
                        (extended(&name, format!("{field}={}", value_name(v))), t)
                    })
                })
                .collect();
        }
        if let Some(RandomDraws {
            samples,
            seed,
            fields,
        }) = &self.random
        {
            let mut rng = ChaCha8Rng::seed_from_u64(*seed);
            let draws: Vec<toml::Table> = (0..*samples)
                .map(|_| {
                    fields
                        .iter()
                        .map(|(f, d)| (f.clone(), d.draw(&mut rng)))
                        .collect()
                })
                .collect();
            settings = settings
                .into_iter()
                .flat_map(|(name, table)| {
                    draws.iter().enumerate().map(move |(k, draw)| {
                        let mut t = table.clone();
                        t.extend(draw.clone());
                        (extended(&name, format!("sample-{k}")), t)
                    })
                })
                .collect();
        }
        let total = settings.len() * self.seeds.len();
        if total > MAX_RUNS {
            return Err(SpecError::TooMany(total));
        }
        let mut folders: Vec<(String, String)> = Vec::with_capacity(settings.len());
        for (k, (name, _)) in settings.iter().enumerate() {
            let folder = folder_name(name, k);
            if let Some((other, _)) = folders.iter().find(|(_, f)| *f == folder) {
                return Err(SpecError::NameClash(other.clone(), name.clone()));
            }
            folders.push((name.clone(), folder));
        }
        let mut runs = Vec::with_capacity(total);
        for ((_, setting), (_, folder)) in settings.iter().zip(&folders) {
            for &seed in &self.seeds {
                let dir = format!("{folder}/seed-{seed}");
                let mut table = self.base.clone();
                table.extend(setting.clone());
                table.insert("seed".into(), toml::Value::Integer(seed as i64));
                let config = Config::resolve_table(table, &Overrides::default(), None).map_err(
                    |source| SpecError::Config {
                        run: dir.clone(),
                        source,
                    },
                )?;
                runs.push(PlannedRun { dir, config });
            }
        }
        Ok(runs)
    }
}

fn parse_random(mut table: toml::Table) -> Result<RandomDraws, SpecError> {
    let bad = |field: &str, reason: String| SpecError::Random {
        field: field.into(),
        reason,
    };
    let samples = match table.remove("samples") {
        Some(toml::Value::Integer(n)) if n > 0 && n as u64 <= MAX_RUNS as u64 => n as usize,
        Some(other) => {
            return Err(bad(
                "samples",
                format!("a count from 1 to {MAX_RUNS}, got {other}"),
            ));
        }
        None => return Err(bad("samples", "missing: how many settings to draw".into())),
    };
    let seed = match table.remove("seed") {
        Some(toml::Value::Integer(n)) if n >= 0 => n as u64,
        Some(other) => return Err(bad("seed", format!("a seed of the draws, got {other}"))),
        None => 0,
    };
    if table.is_empty() {
        return Err(bad("", "no field to draw".into()));
    }
    let fields = table
        .into_iter()
        .map(|(field, value)| {
            let d: Distribution = value.try_into().map_err(|e: toml::de::Error| {
                bad(
                    &field,
                    format!(
                        "{}; write {{ uniform = [lo, hi] }}, {{ log_uniform = [lo, hi] }} or {{ choice = [...] }}",
                        e.message()
                    ),
                )
            })?;
            d.check().map_err(|r| bad(&field, r))?;
            Ok((field, d))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(RandomDraws {
        samples,
        seed,
        fields,
    })
}

/// A setting's name with one more part: `name,part`, or `part` for the empty name.
fn extended(name: &str, part: String) -> String {
    if name.is_empty() {
        part
    } else {
        format!("{name},{part}")
    }
}

/// A value as it reads in a folder name: strings bare, lists joined by `-`.
fn value_name(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Array(a) => a.iter().map(value_name).collect::<Vec<_>>().join("-"),
        other => other.to_string(),
    }
}

/// A setting's folder: its name with every character outside `[A-Za-z0-9._=,+-]` as `_`,
/// `base` when empty, `setting-K` when too long.
fn folder_name(name: &str, k: usize) -> String {
    if name.is_empty() {
        return "base".into();
    }
    if name.len() > MAX_NAME_LEN {
        return format!("setting-{k}");
    }
    name.chars()
        .map(|c| match c {
            'A'..='Z' | 'a'..='z' | '0'..='9' | '.' | '_' | '=' | ',' | '+' | '-' => c,
            _ => '_',
        })
        .collect()
}
