//! The files the host commands (`trainer`, `firmware-sim`) read and write, and what their exit
//! status means: one definition of each, so that both commands behave the same.
//!
//! - [`read_bounded`]: reads a file only if it is a regular file no larger than a limit, so
//!   `/dev/zero` or a mistaken 10 GB path is a one-line error, not an out-of-memory kill.
//! - [`write_atomic`] and [`replace_with`]: a file is replaced whole or not at all (temporary
//!   file in the same folder, fsync, rename, fsync of the folder), with the permissions an
//!   ordinary `create` gives (0666 less the umask), not a temporary file's 0600.
//!   An existing path that is not a regular file (a device, a pipe, a folder) is never
//!   replaced; [`check_output`] also refuses an existing file a command would replace
//!   unless it was asked to (`--force`).
//! - [`c_array`]: a file's bytes as a C header and source, for C builds to embed.
//! - [`register_font`]: the embedded DejaVu Sans for PNG plots, so no system fonts are needed.
//! - [`exit`]: 0 ok, 1 the work ran and a check failed, 2 bad input or I/O.
//! - [`stdout`] and [`outln!`]: results on standard output; a reader that goes away (`| head`)
//!   ends the command quietly with [`exit::CLOSED`] instead of a panic.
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

pub mod c_array;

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
    /// Standard output's reader went away before the command finished (128 + SIGPIPE, the
    /// status coreutils and ripgrep end with then).
    pub const CLOSED: u8 = 141;
}

/// Results on standard output. A write to a closed pipe ends the process quietly with
/// [`exit::CLOSED`] (Rust's `println!` panics there); another write error is one line on
/// stderr and [`exit::BAD_INPUT`].
///
/// ```
/// artifacts::stdout::write("a result\n");
/// artifacts::outln!("{} of {}", 3, 4);
/// ```
pub mod stdout {
    use std::io::Write;

    /// Writes `text` to standard output and flushes it.
    pub fn write(text: &str) {
        let mut out = std::io::stdout().lock();
        match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                std::process::exit(i32::from(super::exit::CLOSED))
            }
            Err(e) => {
                eprintln!("standard output: {e}");
                std::process::exit(i32::from(super::exit::BAD_INPUT))
            }
        }
    }
}

/// `println!` through [`stdout::write`]: a closed pipe ends the command quietly.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::stdout::write(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` through [`stdout::write`].
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout::write(&format!($($arg)*))
    };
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

/// `text` for a one-line message on a terminal: control characters (a NUL, an escape, a
/// newline from a file's contents) are shown as escapes, not sent raw.
///
/// ```
/// assert_eq!(artifacts::printable("plant `a\0b\x1b[2J`"), "plant `a\\0b\\u{1b}[2J`");
/// ```
pub fn printable(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_debug().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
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
    // A FIFO with no writer blocks in open(): look before opening.
    if !std::fs::metadata(path).map_err(io)?.is_file() {
        return Err(ReadError::NotAFile {
            path: path.to_path_buf(),
        });
    }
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

/// Why an output path was refused before anything was written.
///
/// ```
/// let err = artifacts::check_output("/dev/null".as_ref(), true).unwrap_err();
/// assert_eq!(err.to_string(), "/dev/null: exists and is not a regular file; refusing to replace it");
/// ```
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A device, pipe, socket or folder is at the path.
    #[error("{path}: exists and is not a regular file; refusing to replace it")]
    NotAFile {
        /// The path.
        path: PathBuf,
    },
    /// A file is at the path and the command was not told to replace it.
    #[error("{path}: exists; pass --force to replace it")]
    Exists {
        /// The path.
        path: PathBuf,
    },
}

/// Checks that `path` can take a command's output: nothing there, or a regular file that
/// `force` allows replacing (a dangling symbolic link counts as nothing: the write replaces
/// the link, not its target).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("out.policy");
/// assert!(artifacts::check_output(&path, false).is_ok());
/// std::fs::write(&path, b"old").unwrap();
/// assert!(matches!(artifacts::check_output(&path, false), Err(artifacts::OutputError::Exists { .. })));
/// assert!(artifacts::check_output(&path, true).is_ok());
/// assert!(artifacts::check_output(dir.path(), true).is_err());
/// ```
pub fn check_output(path: &Path, force: bool) -> Result<(), OutputError> {
    let path_buf = || path.to_path_buf();
    // `metadata` follows a link: it fails for nothing there and for a dangling link.
    match std::fs::metadata(path) {
        Err(_) => Ok(()),
        Ok(m) if !m.is_file() => Err(OutputError::NotAFile { path: path_buf() }),
        Ok(_) if force => Ok(()),
        Ok(_) => Err(OutputError::Exists { path: path_buf() }),
    }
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
/// // A device is not replaced.
/// assert!(artifacts::write_atomic("/dev/null".as_ref(), b"x").is_err());
/// ```
pub fn replace_with(
    path: &Path,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    // A device node, pipe or folder at the path is never renamed over.
    // (The caller names the path.)
    if let Err(OutputError::NotAFile { .. }) = check_output(path, true) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "exists and is not a regular file; refusing to replace it",
        ));
    }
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

/// Removes the temporary files [`replace_with`] leaves in `dir` for the files `names` when
/// the process is killed mid-write (`.NAME.XXXXXX`); for a folder's owner, under its lock.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// std::fs::write(dir.path().join(".checkpoint.bin.a1B2c3.bin"), b"half").unwrap();
/// std::fs::write(dir.path().join("checkpoint.bin"), b"whole").unwrap();
/// artifacts::remove_temporaries(dir.path(), &["checkpoint.bin"]);
/// assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
/// ```
pub fn remove_temporaries(dir: &Path, names: &[&str]) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(file) = file.to_str() else { continue };
        let temporary = names
            .iter()
            .any(|n| file.starts_with(&format!(".{n}.")) && file.len() > n.len() + 2);
        if temporary && entry.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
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
