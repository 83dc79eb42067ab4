//! Writes any file as a C array, as `trainer export --c-array` writes a policy: `c-array IN
//! OUT` writes OUT.h and OUT.c, the array named after OUT's file name (the C firmware's
//! Makefile embeds a policy's golden vectors so).
//!
//! ```sh
//! cargo run -q -p artifacts --example c-array -- runs/pendulum.policy.golden build/golden
//! ```

use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, out] = &args[..] else {
        eprintln!("usage: c-array IN OUT   (writes OUT.h and OUT.c)");
        std::process::exit(2);
    };
    let bytes = match artifacts::read_bounded(Path::new(input), 64 << 20) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("c-array: {e}");
            std::process::exit(2);
        }
    };
    for (path, text) in artifacts::c_array::render(Path::new(out), &bytes, "c-array") {
        if let Err(e) = artifacts::write_atomic(&path, text.as_bytes()) {
            eprintln!("c-array: {}: {e}", path.display());
            std::process::exit(2);
        }
    }
}
