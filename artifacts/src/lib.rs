//! The files the host commands (`trainer`, `firmware-sim`) read and write, and what their exit
//! status means: one definition of each, so that both commands behave the same.
//!
//! - [`read_bounded`]: reads a file only if it is a regular file no larger than a limit, so
//!   `/dev/zero` or a mistaken 10 GB path is a one-line error, not an out-of-memory kill.
//! - [`write_atomic`] and [`replace_with`]: a file is replaced whole or not at all (temporary
//!   file in the same folder, fsync, rename, fsync of the folder), with the permissions an
//!   ordinary `create` gives (0666 less the umask), not a temporary file's 0600.
//! - [`register_font`]: the embedded DejaVu Sans for PNG plots, so no system fonts are needed.
//! - [`exit`]: 0 ok, 1 the work ran and a check failed, 2 bad input or I/O.
//!
//! Not here: what the files hold (each command's own modules).
//!
//! ```
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("report.json");
//! artifacts::write_atomic(&path, b"{}").unwrap();
//! assert_eq!(artifacts::read_bounded(&path, 1024).unwrap(), b"{}");
//! assert!(artifacts::read_bounded(&path, 1).is_err());
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Exit statuses, the same in every command.
///
/// ```
/// assert_eq!((artifacts::exit::OK, artifacts::exit::CHECK_FAILED, artifacts::exit::BAD_INPUT), (0, 1, 2));
/// ```
pub mod exit {
    /// Everything ran and every check held.
    pub const OK: u8 = 0;
    /// The work ran and a check failed (a bound, a deadline, a parity or agreement check).
    pub const CHECK_FAILED: u8 = 1;
    /// Bad input (arguments, files, values) or an I/O error: the work could not run.
    pub const BAD_INPUT: u8 = 2;
}

/// Parses the command line; a usage error (an unknown flag, a value not among the possible
/// ones) is printed as one line on stderr and exits with [`exit::BAD_INPUT`], like every
/// other bad input. `--help` and `--version` print and exit 0 as usual.
pub fn parse_args<C: clap::Parser>(command: &str) -> C {
    match C::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprintln!(
                "{command}: {}",
                one_line_usage_error(&e.render().to_string())
            );
            std::process::exit(i32::from(exit::BAD_INPUT));
        }
    }
}

/// Folds clap's multi-line error into one line, without its "error:" prefix and the hint to
/// try `--help`.
///
/// ```
/// let text = "error: invalid value 'walker' for '--env <ENV>'\n  [possible values: pendulum, reacher]\n\nFor more information, try '--help'.\n";
/// assert_eq!(
///     artifacts::one_line_usage_error(text),
///     "invalid value 'walker' for '--env <ENV>' [possible values: pendulum, reacher]"
/// );
/// ```
pub fn one_line_usage_error(text: &str) -> String {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
        .map(|l| l.strip_prefix("error: ").unwrap_or(l))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Why a file could not be read.
///
/// ```
/// let err = artifacts::read_bounded("/dev/zero".as_ref(), 1 << 20).unwrap_err();
/// assert_eq!(err.to_string(), "/dev/zero: not a regular file");
/// ```
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Opening or reading failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// A folder, device or pipe where a file was expected.
    #[error("{path}: not a regular file")]
    NotAFile {
        /// The path.
        path: PathBuf,
    },
    /// Larger than anything of its kind can sensibly be.
    #[error("{path}: larger than {limit} bytes, the most a file of this kind can be")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The limit, bytes.
        limit: u64,
    },
}

/// Reads `path` whole if it is a regular file of at most `limit` bytes.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let err = artifacts::read_bounded(dir.path(), 10).unwrap_err();
/// assert!(matches!(err, artifacts::ReadError::NotAFile { .. }));
/// ```
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>, ReadError> {
    let io = |source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(ReadError::NotAFile {
            path: path.to_path_buf(),
        });
    }
    let too_large = || ReadError::TooLarge {
        path: path.to_path_buf(),
        limit,
    };
    if meta.len() > limit {
        return Err(too_large());
    }
    // The file may grow between the metadata and the read: the read is bounded too.
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(limit + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_large());
    }
    Ok(bytes)
}

/// Replaces `path` with `bytes` atomically.
///
/// ```
/// use std::os::unix::fs::PermissionsExt;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("a.txt");
/// artifacts::write_atomic(&path, b"hello").unwrap();
/// artifacts::write_atomic(&path, b"world").unwrap();
/// assert_eq!(std::fs::read(&path).unwrap(), b"world");
/// // The permissions of a file written with `std::fs::write` (0644 under umask 022).
/// std::fs::write(dir.path().join("plain"), b"").unwrap();
/// let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode();
/// assert_eq!(mode(&path), mode(&dir.path().join("plain")));
/// ```
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    replace_with(path, |tmp| {
        let mut f = std::fs::OpenOptions::new().write(true).open(tmp)?;
        f.write_all(bytes)
    })
}

/// Replaces `path` atomically with the file that `write` creates at the temporary path it is
/// given (for writers that take a path, such as a PNG encoder). Nothing is left behind if
/// `write` fails.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("plot.png");
/// let err = artifacts::replace_with(&path, |_| Err(std::io::Error::other("no plot")));
/// assert!(err.is_err() && !path.exists());
/// assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
/// ```
pub fn replace_with(
    path: &Path,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    // The same extension as the target: writers such as image encoders choose the format
    // by it.
    let suffix = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| format!(".{e}"))
        .unwrap_or_default();
    // Created 0666 less the umask, as `File::create` would; tempfile's default is 0600.
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(&suffix)
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
        .tempfile_in(dir)?;
    write(tmp.path())?;
    tmp.as_file().sync_all()?;
    // A writer that replaced the file at the path (rather than writing into it) leaves the
    // handle pointing at the old inode: sync what is at the path now.
    std::fs::File::open(tmp.path())?.sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    // Make the rename itself durable.
    if let Ok(d) = std::fs::File::open(dir) {
        d.sync_all()?;
    }
    Ok(())
}

/// Registers the embedded DejaVu Sans as plotters' `sans-serif` (once per process).
///
/// ```
/// artifacts::register_font();
/// artifacts::register_font(); // idempotent
/// ```
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid; failing here would be a packaging bug.
        let _ = plotters::style::register_font(
            "sans-serif",
            plotters::style::FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}
