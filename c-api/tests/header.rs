//! The committed header is what cbindgen makes of the crate's source. After changing the API:
//! `UPDATE_HEADER=1 cargo test -p ddpg-mcu-c --test header`, and commit `include/ddpg_mcu.h`.

use std::path::Path;

#[test]
fn the_committed_header_is_what_cbindgen_generates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen reads the crate")
        .write(&mut generated);
    let path = dir.join("include/ddpg_mcu.h");
    if std::env::var_os("UPDATE_HEADER").is_some() {
        let tmp = path.with_extension("h.tmp");
        std::fs::write(&tmp, &generated).expect("write the header");
        std::fs::rename(&tmp, &path).expect("replace the header");
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "include/ddpg_mcu.h is not what cbindgen makes of src/: run \
         UPDATE_HEADER=1 cargo test -p ddpg-mcu-c --test header"
    );
}
