//! Timing regression tests in a user's own CI: a run's instructions per tick, flash and RAM
//! against an earlier run's `report.json` (`firmware-sim run --baseline OLD/report.json
//! --tolerance PCT`). A figure more than the tolerance above the baseline's fails the run.
//!
//! ```
//! use firmware_sim::baseline::Figures;
//! let old = Figures { tick_instructions: Some(12_000.0), tick_instructions_from: Some("model:netduinoplus2".into()), flash_bytes: Some(100_000), ram_bytes: Some(13_000) };
//! let new = Figures { tick_instructions: Some(12_500.0), ..old.clone() };
//! let checks = new.against(&old, 2.0).unwrap();
//! assert!(checks[0].failure.as_deref().unwrap().contains("+4.2%"));
//! assert!(checks[1].failure.is_none() && checks[2].failure.is_none());
//! ```

use serde::Deserialize;

use crate::report::{Check, Report};

/// The figures a baseline compares: the fields of `report.json` of the same names.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct Figures {
    /// Instructions of the worst tick.
    pub tick_instructions: Option<f64>,
    /// Where they come from: `qemu:<machine>` (measured) or `model:<machine>`.
    pub tick_instructions_from: Option<String>,
    /// Flash, bytes.
    pub flash_bytes: Option<u64>,
    /// RAM, bytes.
    pub ram_bytes: Option<u64>,
}

/// Why a baseline could not be compared with.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// The file is not a `firmware-sim run` report.
    #[error("baseline: {0}")]
    Unreadable(String),
    /// The two runs timed their ticks on different cores, or one measured and one modelled.
    #[error(
        "baseline: its ticks come from {baseline}, this run's from {current}: compare runs on the same target (--target, or the scenario's [mcu] target)"
    )]
    OtherTarget {
        /// The baseline's source.
        baseline: String,
        /// This run's.
        current: String,
    },
    /// The tolerance is negative or not a number.
    #[error("--tolerance must be a percentage of at least 0, got {0}")]
    Tolerance(f64),
}

impl Figures {
    /// This run's figures.
    pub fn of(report: &Report) -> Figures {
        Figures {
            tick_instructions: report.tick_instructions,
            tick_instructions_from: report.tick_instructions_from.clone(),
            flash_bytes: report.flash_bytes,
            ram_bytes: report.ram_bytes,
        }
    }

    /// A baseline from a `report.json`'s text.
    pub fn parse(json: &str) -> Result<Figures, BaselineError> {
        serde_json::from_str(json).map_err(|e| BaselineError::Unreadable(e.to_string()))
    }

    /// One check per figure against the baseline's, `tolerance` percent allowed above it.
    pub fn against(&self, baseline: &Figures, tolerance: f64) -> Result<Vec<Check>, BaselineError> {
        if tolerance.is_nan() || tolerance < 0.0 {
            return Err(BaselineError::Tolerance(tolerance));
        }
        if self.tick_instructions_from != baseline.tick_instructions_from {
            let name = |s: &Option<String>| s.clone().unwrap_or_else(|| "nowhere".into());
            return Err(BaselineError::OtherTarget {
                baseline: name(&baseline.tick_instructions_from),
                current: name(&self.tick_instructions_from),
            });
        }
        let bytes = |v: Option<u64>| v.map(|b| b as f64);
        let figures = [
            (
                "instructions per tick",
                self.tick_instructions,
                baseline.tick_instructions,
            ),
            (
                "flash bytes",
                bytes(self.flash_bytes),
                bytes(baseline.flash_bytes),
            ),
            (
                "RAM bytes",
                bytes(self.ram_bytes),
                bytes(baseline.ram_bytes),
            ),
        ];
        Ok(figures
            .into_iter()
            .map(|(what, now, then)| {
                let failure = match (now, then) {
                    (Some(now), Some(then)) => {
                        let change = if then > 0.0 { (now - then) / then * 100.0 } else { 0.0 };
                        (now > then * (1.0 + tolerance / 100.0)).then(|| {
                            format!(
                                "{what}: {now:.0} against the baseline's {then:.0}, {change:+.1}%, beyond the {tolerance}% tolerance"
                            )
                        })
                    }
                    (None, Some(_)) => Some(format!("{what}: this run has no figure to compare")),
                    _ => None,
                };
                Check {
                    name: format!("{what} within {tolerance}% of the baseline"),
                    failure,
                }
            })
            .collect())
    }
}

/// `report`'s checks as a JUnit XML document (GitLab's, Jenkins' and GitHub's test reporters
/// read it): one test suite named after the scenario, one test case per check.
pub fn junit(report: &Report) -> String {
    use quick_junit::{NonSuccessKind, TestCase, TestCaseStatus, TestSuite};
    let mut suite = TestSuite::new(format!("firmware-sim {}", report.scenario));
    for c in &report.checks {
        let status = match &c.failure {
            None => TestCaseStatus::success(),
            Some(why) => {
                let mut s = TestCaseStatus::non_success(NonSuccessKind::Failure);
                s.set_message(why.as_str());
                s
            }
        };
        suite.add_test_case(TestCase::new(c.name.as_str(), status));
    }
    let mut doc = quick_junit::Report::new("firmware-sim");
    doc.add_test_suite(suite);
    doc.to_string().unwrap_or_default()
}
