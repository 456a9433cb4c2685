//! With the `mujoco` feature, embeds an rpath to the folder of `libmujoco.so` (the
//! `MUJOCO_DYNAMIC_LINK_DIR` that mujoco-rs links from, set in `.cargo/config.toml`) into the
//! tests, examples, benches and binaries of the crate building it, so they run without
//! `LD_LIBRARY_PATH`. Link arguments do
//! not reach dependent crates, so every crate with MuJoCo binaries or tests names this file as
//! its `build` script (ptrank-envs, -policy, -experiments, -cli). Without the feature this does
//! nothing.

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
