//! `ptrank fit` for the neural and VAE* learners: progress bar, checkpoints, resume, Ctrl-C.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use ptrank_core::io::{ReadOptions, read_demonstrations};
use ptrank_core::{Comparisons, Control, Observer, Progress, rng_from_seed};
use ptrank_learn::latent::LatentKind;
use ptrank_learn::neural::NeuralReport;
use ptrank_learn::{LatentConfig, MlPtrConfig, MlPtrVaeConfig, NeuralRun, SavedModel, VaeConfig};
use ptrank_nn::Compute;
use ptrank_nn::train::{Checkpointing, TrainConfig};

use crate::fit::{FitArgs, Learner, read_toml};
use crate::progress::BarObserver;

/// Settings of the neural learners.
#[derive(Debug, Args)]
pub struct NeuralArgs {
    /// Passes over the comparisons (frames for `vae`).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Side of the square input of the conv nets (a multiple of 16; the paper: 112). Frames are
    /// resized to it.
    #[arg(long)]
    pub image_size: Option<usize>,
    /// Checkpoint folder (replaced atomically at each checkpoint).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Steps between checkpoints (default: only at the end or when stopped).
    #[arg(long, default_value_t = 0)]
    pub checkpoint_every: usize,
    /// Continue from the checkpoint in --checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Where to train: cpu, cuda or cuda:N (cuda needs a build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// A `vae` model folder whose encoder the VAE* learners use (otherwise a VAE is trained first).
    #[arg(long)]
    pub encoder: Option<PathBuf>,
}

/// A progress bar that asks the loop to stop after Ctrl-C.
struct Interruptible {
    bar: BarObserver,
    stop: Arc<AtomicBool>,
}

impl Observer for Interruptible {
    fn observe(&mut self, p: &Progress<'_>) -> Control {
        self.bar.observe(p);
        if self.stop.load(Ordering::SeqCst) { Control::Stop } else { Control::Continue }
    }

    fn finish(&mut self, summary: &str) {
        self.bar.finish(summary);
    }
}

fn override_train(t: &mut TrainConfig, args: &FitArgs) {
    if let Some(e) = args.neural.epochs {
        t.epochs = e;
    }
    if let Some(b) = args.batch {
        t.batch = b;
    }
    if let Some(lr) = args.neural.lr {
        t.learning_rate = lr;
    }
}

fn config<T: serde::de::DeserializeOwned + Default>(args: &FitArgs) -> Result<T> {
    match &args.config {
        Some(p) => read_toml(p),
        None => Ok(T::default()),
    }
}

/// True for the learners this module fits.
pub fn handles(learner: Learner) -> bool {
    matches!(
        learner,
        Learner::MlPtr
            | Learner::MlPtrVae
            | Learner::Vae
            | Learner::GpPtrVae
            | Learner::LtrVae
            | Learner::TrexVae
            | Learner::ServoVae
            | Learner::GpMeVae
            | Learner::DeepMeVae
    )
}

/// Runs `ptrank fit` for a neural or VAE* learner.
pub fn run(args: &FitArgs) -> Result<()> {
    // Ctrl-C asks the training loop to stop after its current step, write a checkpoint and the
    // model reached so far. Installed first, so an early Ctrl-C is never lost.
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second handler cannot be installed in one process; the first one stays in force.
        let _ = ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                // A second Ctrl-C, or one outside a training loop that never looked: abort.
                eprintln!("interrupted");
                std::process::exit(130);
            }
            eprintln!("stopping after this step (Ctrl-C again to abort without writing)");
        });
    }
    if args.inducing.is_some() || args.iterations.is_some() || args.grid_size.is_some() {
        bail!("--inducing, --iterations and --grid-size do not apply to {:?}", args.learner);
    }
    let n = &args.neural;
    if n.resume && n.checkpoint.is_none() {
        bail!("--resume needs --checkpoint DIR");
    }
    let latent_kind = match args.learner {
        Learner::GpPtrVae => Some(LatentKind::GpPtr),
        Learner::LtrVae => Some(LatentKind::Ltr),
        Learner::TrexVae => Some(LatentKind::Trex),
        Learner::ServoVae => Some(LatentKind::Servo),
        Learner::GpMeVae => Some(LatentKind::GpMe),
        Learner::DeepMeVae => Some(LatentKind::DeepMe),
        _ => None,
    };
    if n.encoder.is_some() && latent_kind.is_none() {
        bail!(
            "--encoder applies to the VAE* learners (gp-ptr-vae, ltr-vae, trex-vae, servo-vae, gp-me-vae, deep-me-vae)"
        );
    }
    if args.comparisons.is_some() && !matches!(args.learner, Learner::MlPtr | Learner::MlPtrVae) {
        bail!("--comparisons applies to gp-ptr, ml-ptr and ml-ptr-vae");
    }
    let compute = Compute::parse(&n.device)?;
    let demos = read_demonstrations(&args.demos, &ReadOptions { keep_color: args.color })?;
    let comparisons = match &args.comparisons {
        Some(p) => Some(Comparisons::read_csv(p, &demos)?),
        None => None,
    };
    let mut observer = Interruptible { bar: BarObserver::new(&format!("{:?}", args.learner), 1), stop };
    let mut run = NeuralRun {
        checkpoints: Checkpointing { dir: n.checkpoint.clone(), every: n.checkpoint_every, resume: n.resume },
        compute,
        observer: Some(&mut observer),
    };
    let mut rng = rng_from_seed(args.seed);
    let start = Instant::now();
    let pairs_override = args.pairs;
    let (model, toml_text, report): (SavedModel, String, Option<NeuralReport>) = match args.learner {
        Learner::MlPtr => {
            let mut c: MlPtrConfig = config(args)?;
            if let Some(p) = pairs_override {
                c.pairs.pairs = Some(p);
            }
            if let Some(s) = n.image_size {
                c.vae.image_size = s;
            }
            override_train(&mut c.states, args);
            override_train(&mut c.images, args);
            let m = c
                .fit_run(&demos, comparisons.as_ref(), &mut rng, &mut run)
                .with_context(|| args.demos.display().to_string())?;
            let r = m.report().clone();
            (SavedModel::Neural(m), toml::to_string(&c)?, Some(r))
        }
        Learner::MlPtrVae => {
            let mut c: MlPtrVaeConfig = config(args)?;
            if let Some(p) = pairs_override {
                c.pairs.pairs = Some(p);
            }
            if let Some(s) = n.image_size {
                c.vae.image_size = s;
            }
            override_train(&mut c.train, args);
            let m = c
                .fit_run(&demos, comparisons.as_ref(), &mut rng, &mut run)
                .with_context(|| args.demos.display().to_string())?;
            let r = m.report().clone();
            (SavedModel::Neural(m), toml::to_string(&c)?, Some(r))
        }
        Learner::Vae => {
            if pairs_override.is_some() {
                bail!("--pairs does not apply to vae (it trains on frames)");
            }
            let mut c: VaeConfig = config(args)?;
            if let Some(s) = n.image_size {
                c.vae.image_size = s;
            }
            override_train(&mut c.train, args);
            let m = c.fit_run(&demos, &mut rng, &mut run).with_context(|| args.demos.display().to_string())?;
            let r = m.report().clone();
            (SavedModel::Neural(m), toml::to_string(&c)?, Some(r))
        }
        _ => {
            let kind = latent_kind.context("not a VAE* learner")?;
            let mut c: LatentConfig = config(args)?;
            if let Some(p) = pairs_override {
                c.gp_ptr.pairs.pairs = Some(p);
            }
            if let Some(s) = n.image_size {
                c.vae.vae.image_size = s;
            }
            override_train(&mut c.vae.train, args);
            let encoder = match &n.encoder {
                Some(dir) => match SavedModel::load(dir)? {
                    SavedModel::Neural(m) if m.learner() == ptrank_learn::neural::VAE => m.encoder(),
                    other => bail!(
                        "{}: a `{}` model, not a vae (fit one with --learner vae)",
                        dir.display(),
                        other.learner()
                    ),
                },
                None => {
                    eprintln!("no --encoder: training a VAE on the frames first");
                    None
                }
            };
            let m = c
                .fit_run(kind, &demos, encoder, &mut rng, &mut run)
                .with_context(|| args.demos.display().to_string())?;
            (SavedModel::Latent(m), toml::to_string(&c)?, None)
        }
    };
    model.save_with(&args.out, Some(args.seed), &[("config.toml", toml_text)])?;
    println!(
        "fitted {} on {} demonstrations ({} frames) in {:.2}s",
        model.learner(),
        demos.len(),
        demos.total_frames(),
        start.elapsed().as_secs_f64()
    );
    if let Some(r) = report {
        let loss = r.final_loss.map_or("n/a".to_string(), |l| format!("{l:.4}"));
        println!("{} training items; steps {}/{}; last epoch loss {loss}", r.items, r.steps, r.total_steps);
        if r.stopped_early {
            match &n.checkpoint {
                Some(dir) => println!("stopped early: continue with --resume --checkpoint {}", dir.display()),
                None => println!("stopped early (no --checkpoint was given, so this run cannot be resumed)"),
            }
        }
    }
    println!("model written to {}", args.out.display());
    Ok(())
}
