//! The training loop shared by every net: seeded batch order, Adam/AdamW steps, observers for
//! progress and stopping, checkpoints every K steps, and resume.
//!
//! A step is a function of (net, optimiser state, step index): batch order comes from
//! [`crate::data::epoch_order`] and noise from [`crate::data::step_noise`], both seeded per
//! epoch/step. So a run resumed from a checkpoint takes exactly the steps the uninterrupted run
//! would have, and the same seed gives the same weights.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamConfig, AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use ptrank_core::io::write_dir_atomically;
use ptrank_core::{Control, Error, Observer, Progress, Result};
use serde::{Deserialize, Serialize};

use crate::data::epoch_order;

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// Adam (the paper's VAE).
    Adam,
    /// AdamW, decoupled weight decay (the paper's RewardNet).
    AdamW,
}

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training items.
    pub epochs: usize,
    /// Items (comparisons or frames) per step.
    pub batch: usize,
    /// Learning rate.
    pub learning_rate: f64,
    /// The optimiser.
    pub optimizer: OptimizerKind,
    /// AdamW's decoupled weight decay (PyTorch's default 0.01, which the authors' code used).
    pub weight_decay: f64,
    /// Adam's ε (PyTorch's 1e-8; burn's own default is 1e-5).
    pub epsilon: f64,
}

impl TrainConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if self.epochs == 0 || self.batch == 0 {
            return Err(Error::InvalidConfig("epochs and batch must be at least 1".into()));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let ok = positive(self.learning_rate)
            && positive(self.epsilon)
            && self.weight_decay.is_finite()
            && self.weight_decay >= 0.0;
        if !ok {
            return Err(Error::InvalidConfig(
                "learning_rate and epsilon must be positive and weight_decay non-negative".into(),
            ));
        }
        Ok(())
    }

    fn optimizer(&self) -> ModuleOptimizer {
        match self.optimizer {
            OptimizerKind::Adam => AdamConfig::new().with_epsilon(self.epsilon as f32).init(),
            OptimizerKind::AdamW => {
                AdamWConfig::new().with_epsilon(self.epsilon as f32).with_weight_decay(self.weight_decay as f32).init()
            }
        }
    }
}

/// Where and how often to checkpoint, and whether to resume.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Checkpointing {
    /// Checkpoint folder (replaced atomically at each checkpoint).
    pub dir: Option<PathBuf>,
    /// Steps between checkpoints (0: only when stopped early or at the end).
    pub every: usize,
    /// Continue from the checkpoint in `dir`.
    pub resume: bool,
}

/// What a training objective supplies: how many items there are, and the loss of a batch.
pub trait Objective {
    /// The net being trained.
    type Net: Module;
    /// Number of training items (one epoch visits each once).
    fn items(&self) -> usize;
    /// The loss of the items `batch` at step `step`, and named values to report.
    fn loss(
        &self,
        net: &Self::Net,
        batch: &[usize],
        step: u64,
        device: &Device,
    ) -> (Tensor<1>, Vec<(&'static str, f64)>);
    /// A name for checkpoints (a resumed run must train the same thing).
    fn name(&self) -> String;
}

/// What a training run reached.
#[derive(Debug)]
pub struct Trained<N> {
    /// The net (on the training device; call `valid()` for inference).
    pub net: N,
    /// Steps taken in total, counting those before a resume.
    pub steps: u64,
    /// Steps planned.
    pub total_steps: u64,
    /// Stopped by an observer before the planned steps.
    pub stopped_early: bool,
    /// Mean loss of each completed epoch of this run.
    pub epoch_losses: Vec<f64>,
    /// Step this run started from (0 unless resumed).
    pub resumed_from: u64,
}

#[derive(Debug, Serialize, Deserialize)]
struct CheckpointState {
    objective: String,
    seed: u64,
    items: usize,
    config: TrainConfig,
    step: u64,
}

const NET_FILE: &str = "net.bpk";
const OPTIMIZER_FILE: &str = "optimizer.bpk";
const STATE_FILE: &str = "state.json";

fn record_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::format(path, format!("cannot read checkpoint ({e})"))
}

fn save_checkpoint<N: Module>(dir: &Path, net: &N, optim: &ModuleOptimizer, state: &CheckpointState) -> Result<()> {
    let json = serde_json::to_string_pretty(state).map_err(|e| Error::InvalidData(e.to_string()))?;
    write_dir_atomically(dir, |tmp| {
        net.valid()
            .save_file(tmp.join(NET_FILE))
            .map_err(|e| Error::InvalidData(format!("cannot write {NET_FILE}: {e}")))?;
        optim
            .save(tmp.join(OPTIMIZER_FILE))
            .map_err(|e| Error::InvalidData(format!("cannot write {OPTIMIZER_FILE}: {e}")))?;
        std::fs::write(tmp.join(STATE_FILE), json).map_err(|e| Error::io(&tmp.join(STATE_FILE), e))
    })
}

fn load_checkpoint<N: Module>(
    dir: &Path,
    net: N,
    config: &TrainConfig,
    expect: &CheckpointState,
) -> Result<(N, ModuleOptimizer, u64)> {
    let spath = dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&spath).map_err(|e| Error::io(&spath, e))?;
    let state: CheckpointState =
        serde_json::from_str(&text).map_err(|e| Error::format(&spath, format!("not a ptrank checkpoint ({e})")))?;
    // Everything but the number of epochs must match: a resumed run may only run longer.
    let same = state.objective == expect.objective
        && state.seed == expect.seed
        && state.items == expect.items
        && TrainConfig { epochs: config.epochs, ..state.config.clone() } == *config;
    if !same {
        return Err(Error::format(
            &spath,
            format!(
                "checkpoint is of another run ({} on {} items, seed {}, batch {}, lr {}); this run is {} on {} items, seed {}, batch {}, lr {} (only epochs may change on resume)",
                state.objective,
                state.items,
                state.seed,
                state.config.batch,
                state.config.learning_rate,
                expect.objective,
                expect.items,
                expect.seed,
                config.batch,
                config.learning_rate
            ),
        ));
    }
    let npath = dir.join(NET_FILE);
    let net = net.try_load_file(&npath).map_err(|e| record_error(&npath, e))?;
    let opath = dir.join(OPTIMIZER_FILE);
    let optim = config.optimizer().load(&opath).map_err(|e| record_error(&opath, e))?;
    Ok((net, optim, state.step))
}

/// Trains `net` on `objective`. Reports to `observer` after every step; when it asks to stop,
/// a checkpoint is written (if a folder is set) and the net reached so far is returned.
pub fn train<O: Objective>(
    objective: &O,
    net: O::Net,
    config: &TrainConfig,
    seed: u64,
    checkpoints: &Checkpointing,
    device: &Device,
    observer: &mut dyn Observer,
) -> Result<Trained<O::Net>> {
    config.validate()?;
    let items = objective.items();
    if items == 0 {
        return Err(Error::InvalidData("nothing to train on (no comparisons or frames)".into()));
    }
    let per_epoch = items.div_ceil(config.batch) as u64;
    let total = per_epoch * config.epochs as u64;
    let mut state = CheckpointState { objective: objective.name(), seed, items, config: config.clone(), step: 0 };
    let (mut net, mut optim, start) = match (&checkpoints.dir, checkpoints.resume) {
        (Some(dir), true) => load_checkpoint(dir, net, config, &state)?,
        (None, true) => return Err(Error::InvalidConfig("resume needs a checkpoint folder".into())),
        _ => (net, config.optimizer(), 0),
    };
    if start > total {
        return Err(Error::InvalidConfig(format!(
            "the checkpoint is at step {start}, past this run's {total} steps (raise the epochs)"
        )));
    }
    let mut epoch_losses = Vec::new();
    let (mut sum, mut count) = (0.0, 0usize);
    let mut order = Vec::new();
    let mut order_epoch = u64::MAX;
    let mut step = start;
    let mut stopped = false;
    while step < total {
        let epoch = step / per_epoch;
        if epoch != order_epoch {
            order = epoch_order(seed, epoch, items);
            order_epoch = epoch;
        }
        let pos = (step % per_epoch) as usize * config.batch;
        let batch = &order[pos..(pos + config.batch).min(items)];
        let (loss, mut values) = objective.loss(&net, batch, step, device);
        let loss_value = f64::from(loss.clone().into_scalar::<f32>());
        if !loss_value.is_finite() {
            return Err(Error::Numerical(format!(
                "the training loss became {loss_value} at step {step} (lower the learning rate)"
            )));
        }
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(config.learning_rate, net, grads);
        step += 1;
        sum += loss_value;
        count += 1;
        if step % per_epoch == 0 {
            epoch_losses.push(sum / count as f64);
            (sum, count) = (0.0, 0);
        }
        values.insert(0, ("loss", loss_value));
        values.push(("epoch", (epoch + 1) as f64));
        let control = observer.observe(&Progress { iteration: step as usize, total: total as usize, values: &values });
        state.step = step;
        let due = checkpoints.every > 0 && step.is_multiple_of(checkpoints.every as u64);
        let stop = control == Control::Stop;
        if let Some(dir) = &checkpoints.dir
            && (due || stop || step == total)
        {
            save_checkpoint(dir, &net, &optim, &state)?;
        }
        if stop {
            stopped = step < total;
            break;
        }
    }
    observer.finish(&format!("{step}/{total} steps"));
    Ok(Trained { net, steps: step, total_steps: total, stopped_early: stopped, epoch_losses, resumed_from: start })
}
