//! The paper's ultrasound study on the simulated phantom: exploratory scanning demonstrations,
//! reward learning from their frames, the rating model, and BO-UCB scanning trials.

pub mod demonstrator;
pub mod figures;
pub mod report;
pub mod study;

use std::io::Write;
use std::path::Path;

use ndarray::{Array1, Array2};
use ptrank_core::io::npz::write_npz;
use ptrank_core::io::write_dir_atomically;
use ptrank_core::{Demonstrations, Error, Result, Trajectory, rng_from_seed};
use ptrank_envs::ultrasound::{PhantomConfig, UltrasoundPhantom};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use demonstrator::{ScanDemo, ScanDemonstratorConfig, demonstrate};

/// What `ptrank simulate demos` makes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulateConfig {
    /// Demonstrations (the paper: 10).
    pub count: usize,
    /// The phantom (each demonstration scans its own seeded instance).
    pub phantom: PhantomConfig,
    /// The demonstrator.
    pub demonstrator: ScanDemonstratorConfig,
}

impl Default for SimulateConfig {
    fn default() -> Self {
        Self { count: 10, phantom: PhantomConfig::default(), demonstrator: ScanDemonstratorConfig::default() }
    }
}

/// Seed of the phantom that demonstration `d` of a run seeded `seed` scans.
pub fn demo_phantom_seed(seed: u64, d: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(d as u64)
}

/// Simulates `config.count` demonstrations, each on its own phantom (seeded from `seed` and the
/// demonstration's index, so any one can be regenerated alone), in parallel.
pub fn simulate(config: &SimulateConfig, seed: u64) -> Result<Vec<ScanDemo>> {
    if config.count == 0 {
        return Err(Error::InvalidConfig("count must be at least 1".into()));
    }
    config.phantom.validate()?;
    config.demonstrator.validate()?;
    (0..config.count)
        .into_par_iter()
        .map(|d| {
            let phantom = UltrasoundPhantom::new(&config.phantom, demo_phantom_seed(seed, d))?;
            let mut rng = rng_from_seed(demo_phantom_seed(seed, d).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5eed);
            demonstrate(&phantom, &config.demonstrator, &mut rng)
        })
        .collect()
}

/// The demonstrations as ptrank trajectories: frames `[side, side]`, poses, and the ground-truth
/// quality as `rewards` (for evaluation only).
pub fn to_demonstrations(demos: &[ScanDemo], side: usize) -> Result<Demonstrations> {
    let trajectories = demos
        .iter()
        .map(|d| {
            let n = d.frames.len();
            let obs =
                Array2::from_shape_vec((n, side * side), d.frames.iter().flat_map(|f| f.pixels.clone()).collect())
                    .map_err(|e| Error::InvalidData(e.to_string()))?;
            let poses = Array2::from_shape_fn((n, 3), |(t, k)| d.poses[t][k]);
            let quality: Array1<f64> = d.frames.iter().map(|f| f.quality).collect();
            Trajectory::new(obs, vec![side, side])?.with_poses(poses)?.with_rewards(quality)
        })
        .collect::<Result<Vec<_>>>()?;
    Demonstrations::new(trajectories)
}

/// A gray PNG of a `[side, side]` frame in [0, 1].
pub fn write_png(path: &Path, pixels: &[f32], side: usize) -> Result<()> {
    let img = image::GrayImage::from_fn(side as u32, side as u32, |x, y| {
        image::Luma([(pixels[y as usize * side + x as usize].clamp(0.0, 1.0) * 255.0).round() as u8])
    });
    img.save(path).map_err(|e| Error::format(path, format!("cannot write PNG: {e}")))
}

/// Writes a demonstrations folder: `demoNNN/frameNNNNN.png` + `demoNNN/poses.csv` (readable by
/// `ptrank fit --demos DIR`), `demos.npz` (frames, poses, ground truth as `rewards`),
/// `truth.csv` (`demo,t,value`, for `ptrank evaluate --truth`) and `simulate.toml`. Atomic.
pub fn write_demo_folder(dir: &Path, demos: &[ScanDemo], config: &SimulateConfig, seed: u64) -> Result<()> {
    let side = config.phantom.image_size;
    let all = to_demonstrations(demos, side)?;
    let toml_text = format!(
        "# ptrank simulate demos, seed {seed}\n{}",
        toml::to_string(config).map_err(|e| Error::InvalidData(e.to_string()))?
    );
    write_dir_atomically(dir, |tmp| {
        let mut truth = String::from("demo,t,value\n");
        for (d, demo) in demos.iter().enumerate() {
            let sub = tmp.join(format!("demo{d:03}"));
            std::fs::create_dir_all(&sub).map_err(|e| Error::io(&sub, e))?;
            let mut poses = String::from("x,y,z\n");
            for (t, (frame, pose)) in demo.frames.iter().zip(&demo.poses).enumerate() {
                write_png(&sub.join(format!("frame{t:05}.png")), &frame.pixels, side)?;
                poses.push_str(&format!("{},{},{}\n", pose[0], pose[1], pose[2]));
                truth.push_str(&format!("{d},{t},{}\n", frame.quality));
            }
            std::fs::write(sub.join("poses.csv"), poses).map_err(|e| Error::io(&sub.join("poses.csv"), e))?;
        }
        write_npz(&tmp.join("demos.npz"), &all)?;
        let mut f = std::fs::File::create(tmp.join("truth.csv")).map_err(|e| Error::io(&tmp.join("truth.csv"), e))?;
        f.write_all(truth.as_bytes()).map_err(|e| Error::io(&tmp.join("truth.csv"), e))?;
        std::fs::write(tmp.join("simulate.toml"), toml_text).map_err(|e| Error::io(&tmp.join("simulate.toml"), e))
    })
}
