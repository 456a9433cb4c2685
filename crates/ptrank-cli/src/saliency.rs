//! `ptrank saliency`: gradient-of-reward maps overlaid on the frames (the paper's Fig. 1d).

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use image::{Rgb, RgbImage};
use ptrank_core::Error;
use ptrank_core::io::{ReadOptions, read_demonstrations, write_dir_atomically};
use ptrank_learn::SavedModel;

/// Saliency maps of an image reward model.
#[derive(Debug, Args)]
pub struct SaliencyArgs {
    /// Model folder of an image reward net (ml-ptr on images, ml-ptr-vae).
    #[arg(long)]
    pub model: PathBuf,
    /// Frames: any demonstrations path `fit --demos` takes (`--obs` is an older name).
    #[arg(long, alias = "obs")]
    pub demos: PathBuf,
    /// Output folder (written atomically): `demo000/frame00000.png`, … — the frame in gray with
    /// |∂ reward / ∂ pixel| in red-to-yellow on top.
    #[arg(long)]
    pub out: PathBuf,
    /// Keep RGB frames as three channels (if the model was fitted on them).
    #[arg(long)]
    pub color: bool,
    /// Scale factor of the written images.
    #[arg(long, default_value_t = 2)]
    pub scale: u32,
}

/// The frame in gray with the saliency (normalised by the frame's 99th percentile) as a
/// red-to-yellow overlay.
fn overlay(frame: &[f32], map: &[f32], side: usize, scale: u32) -> RgbImage {
    let mut sorted: Vec<f32> = map.to_vec();
    sorted.sort_by(f32::total_cmp);
    let top = sorted[(sorted.len() * 99 / 100).min(sorted.len() - 1)].max(f32::MIN_POSITIVE);
    let s = scale.max(1);
    RgbImage::from_fn(side as u32 * s, side as u32 * s, |x, y| {
        let i = (y / s) as usize * side + (x / s) as usize;
        let g = frame[i].clamp(0.0, 1.0);
        let a = (map[i] / top).clamp(0.0, 1.0);
        let alpha = 0.75 * a.sqrt();
        let mix = |base: f32, heat: f32| ((base * (1.0 - alpha) + heat * alpha) * 255.0).round() as u8;
        Rgb([mix(g, 1.0), mix(g, a), mix(g, 0.0)])
    })
}

/// Runs `ptrank saliency`.
pub fn run(args: &SaliencyArgs) -> Result<()> {
    crate::output::folder(&args.out, &[Some(&args.model), Some(&args.demos)])?;
    let model = SavedModel::load(&args.model)?;
    let Some(net) = model.downcast_ref::<ptrank_learn::NeuralModel>() else {
        bail!(
            "{}: a `{}` model; saliency maps need an image reward net (ml-ptr on images, ml-ptr-vae)",
            args.model.display(),
            model.learner()
        );
    };
    let demos = read_demonstrations(&args.demos, &ReadOptions { keep_color: args.color })?;
    if demos.obs_shape() != net.obs_shape() {
        bail!(
            "{}: frames have shape {:?} but the model was fitted on {:?}",
            args.demos.display(),
            demos.obs_shape(),
            net.obs_shape()
        );
    }
    let mut maps = Vec::new();
    for traj in demos.trajectories() {
        maps.push(net.saliency(traj.obs()).map_err(|e| anyhow::anyhow!("{}: {e}", args.demos.display()))?);
    }
    let mut written = 0;
    write_dir_atomically(&args.out, |tmp| {
        for (d, sal) in maps.iter().enumerate() {
            let dir = tmp.join(format!("demo{d:03}"));
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            for t in 0..sal.frames.nrows() {
                let img = overlay(
                    sal.frames.row(t).as_slice().unwrap_or(&[]),
                    sal.maps.row(t).as_slice().unwrap_or(&[]),
                    sal.side,
                    args.scale,
                );
                let path = dir.join(format!("frame{t:05}.png"));
                img.save(&path).map_err(|e| Error::format(&path, format!("cannot write PNG: {e}")))?;
                written += 1;
            }
        }
        Ok(())
    })?;
    println!("{written} saliency maps written to {}", args.out.display());
    Ok(())
}
