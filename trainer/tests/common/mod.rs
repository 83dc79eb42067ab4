//! Test scaffolding shared by the integration tests.

use std::path::{Path, PathBuf};

/// A path that does not exist yet, inside a temporary directory removed when the test ends
/// (pass or fail), so runs never pile up in the system's temp folder.
pub struct TempPath {
    _root: tempfile::TempDir,
    path: PathBuf,
}

impl TempPath {
    /// `name` inside a fresh temporary directory.
    pub fn new(name: &str) -> TempPath {
        let root = tempfile::Builder::new()
            .prefix("trainer-test-")
            .tempdir()
            .unwrap();
        let path = root.path().join(name);
        TempPath { _root: root, path }
    }
}

impl std::ops::Deref for TempPath {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for TempPath {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}
