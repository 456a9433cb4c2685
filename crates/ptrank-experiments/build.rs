//! With the `mujoco` feature, embeds an rpath to the folder of `libmujoco.so` (the
//! `MUJOCO_DYNAMIC_LINK_DIR` that mujoco-rs links from, set in `.cargo/config.toml`) into this
//! crate's tests, examples and benches, so they run without `LD_LIBRARY_PATH`. Link arguments do
//! not reach dependent crates: a binary of another crate needs the same lines in its own build
//! script. Without the feature this does nothing.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR").unwrap_or_default();
    if dir.is_empty() || !std::path::Path::new(&dir).join("libmujoco.so").is_file() {
        eprintln!(
            "the `mujoco` feature needs libmujoco.so in MUJOCO_DYNAMIC_LINK_DIR ('{dir}'): run scripts/setup-mujoco.sh"
        );
        std::process::exit(1);
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
}
