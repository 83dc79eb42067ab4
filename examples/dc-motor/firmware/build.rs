//! cortex-m-rt's linker script for this crate's binary (the `firmware` crate's build script
//! puts the board's `memory.x` on the search path).
fn main() {
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
}
