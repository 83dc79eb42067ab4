//! A file's bytes as C, so that a C build embeds a policy or a deployment config without
//! `xxd`: `OUT.h` declares `const uint8_t NAME[NAME_LEN]` and `OUT.c` defines it, aligned for
//! policy-core's in-place word loads of the weights. `NAME` is the file's name with every
//! character other than a letter or digit made `_` (`pendulum.policy`: `pendulum_policy`).
//!
//! ```
//! use std::path::Path;
//! let [(h, header), (c, source)] = artifacts::c_array::render(Path::new("out/pendulum.policy"), b"DPOL", "trainer export");
//! assert_eq!((h.to_str(), c.to_str()), (Some("out/pendulum.policy.h"), Some("out/pendulum.policy.c")));
//! assert!(header.contains("#define PENDULUM_POLICY_LEN 4u"));
//! assert!(header.contains("extern const uint8_t pendulum_policy[PENDULUM_POLICY_LEN];"));
//! assert!(source.contains("#include \"pendulum.policy.h\""));
//! assert!(source.contains("0x44, 0x50, 0x4f, 0x4c,"));
//! ```

use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Alignment of the array, bytes: policy-core reads a policy's weights in place with word
/// loads (4-byte `WEIGHTS_ALIGN`, and LDRD on the DSP cores); 16 leaves room for any core.
pub const ALIGN: usize = 16;

/// The header's and the source's paths for `out`: `OUT.h` and `OUT.c`.
pub fn paths(out: &Path) -> [PathBuf; 2] {
    ["h", "c"].map(|ext| {
        let mut p = out.as_os_str().to_owned();
        p.push(".");
        p.push(ext);
        PathBuf::from(p)
    })
}

/// The C identifier of `out`'s bytes.
pub fn identifier(out: &Path) -> String {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let mut id: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !id.starts_with(|c: char| c.is_ascii_alphabetic()) {
        id.insert_str(0, "file_");
    }
    id
}

/// The header and the source (each with its path) that embed `bytes`, the contents of
/// `out`, naming `written_by` as their author.
pub fn render(out: &Path, bytes: &[u8], written_by: &str) -> [(PathBuf, String); 2] {
    let [h_path, c_path] = paths(out);
    let id = identifier(out);
    let upper = id.to_ascii_uppercase();
    let file = out
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let header = format!(
        "/* {file} as a C array, written by `{written_by}`: do not edit. */\n\
         #ifndef {upper}_H\n\
         #define {upper}_H\n\
         \n\
         #include <stdint.h>\n\
         \n\
         /* Bytes in {id}. */\n\
         #define {upper}_LEN {len}u\n\
         \n\
         /* The file's bytes, aligned to {ALIGN} bytes: pass them to the loader in place. */\n\
         extern const uint8_t {id}[{upper}_LEN];\n\
         \n\
         #endif /* {upper}_H */\n",
        len = bytes.len(),
    );
    let h_name = h_path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let mut source = format!(
        "/* {file} as a C array, written by `{written_by}`: do not edit. */\n\
         #include \"{h_name}\"\n\
         \n\
         _Alignas({ALIGN}) const uint8_t {id}[{upper}_LEN] = {{\n"
    );
    for row in bytes.chunks(16) {
        source.push_str("   ");
        for b in row {
            // Writing to a String cannot fail.
            let _ = write!(source, " 0x{b:02x},");
        }
        source.push('\n');
    }
    source.push_str("};\n");
    [(h_path, header), (c_path, source)]
}
