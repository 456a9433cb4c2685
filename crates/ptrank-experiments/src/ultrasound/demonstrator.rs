//! An exploratory scanning demonstrator that scans like a person (the paper's kinesthetic
//! demonstrations): it starts at a random pose above the phantom, presses into contact,
//! searches (sweeps and wanders, changing contact now and then, so quality dips), becomes greedy
//! once the target appears, and ends refining the view with small motions and contact changes.
//!
//! It watches the image as a sonographer watches the monitor: its "I can see the target"
//! signal is the simulator's ground-truth quality. Learners never see that signal.

use ptrank_core::{Error, Result};
use ptrank_envs::ultrasound::{Frame, UltrasoundPhantom};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// How the demonstrator scans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanDemonstratorConfig {
    /// Most frames per demonstration (the paper: ≈ 500 on average).
    pub frames: usize,
    /// Quality of the best view at which the demonstrator is satisfied: it then refines for
    /// `settle_frames` more frames and stops, so demonstrations differ in length.
    pub satisfied: f64,
    /// Frames of refining after it is satisfied.
    pub settle_frames: usize,
    /// Probe travel per frame while searching (m).
    pub search_step: f64,
    /// Probe travel per frame while homing in (m).
    pub greedy_step: f64,
    /// Probe travel per frame while refining (m).
    pub refine_step: f64,
    /// Quality at which the demonstrator "sees" the target.
    pub see_threshold: f64,
    /// Press depth it aims for in firm contact (m below the surface).
    pub press: f64,
    /// Chance per search frame of changing the press (light, firm or too hard).
    pub press_change: f64,
    /// Frames of homing in without improvement before it settles to refining.
    pub patience: usize,
    /// How far beyond the search volume it roams in x and y (m): a person starts anywhere over
    /// the phantom, not already above the target.
    pub roam: f64,
    /// Chance per frame, once the target is found, of an excursion: searching again for a
    /// better view for a while (the dips in quality of real demonstrations).
    pub excursion: f64,
    /// Frames an excursion lasts.
    pub excursion_frames: usize,
}

impl Default for ScanDemonstratorConfig {
    fn default() -> Self {
        Self {
            frames: 600,
            satisfied: 0.9,
            settle_frames: 80,
            search_step: 0.0012,
            greedy_step: 0.0008,
            refine_step: 0.0003,
            see_threshold: 0.05,
            press: 0.005,
            press_change: 0.04,
            patience: 25,
            roam: 0.03,
            excursion: 0.015,
            excursion_frames: 20,
        }
    }
}

impl ScanDemonstratorConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let ok = self.frames >= 2
            && pos(self.search_step)
            && pos(self.greedy_step)
            && pos(self.refine_step)
            && pos(self.press)
            && self.roam.is_finite()
            && self.roam >= 0.0
            && (0.0..=1.0).contains(&self.excursion);
        if !ok {
            return Err(Error::InvalidConfig("demonstrator: frames ≥ 2 and positive steps and press".into()));
        }
        if !(0.0..=1.0).contains(&self.press_change) || !(0.0..1.0).contains(&self.see_threshold) {
            return Err(Error::InvalidConfig("demonstrator: press_change in [0, 1], see_threshold in [0, 1)".into()));
        }
        Ok(())
    }
}

/// One demonstration: the poses visited and the frames seen there.
#[derive(Debug, Clone)]
pub struct ScanDemo {
    /// Probe poses (x, y, z in metres), one per frame.
    pub poses: Vec<[f64; 3]>,
    /// Frames rendered at those poses (with ground-truth quality).
    pub frames: Vec<Frame>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Approach,
    Search,
    Greedy,
    Refine,
}

struct Scanner<'a> {
    phantom: &'a UltrasoundPhantom,
    lo: [f64; 3],
    hi: [f64; 3],
    pose: [f64; 3],
    demo: ScanDemo,
}

impl Scanner<'_> {
    fn clamp(&self, p: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| p[i].clamp(self.lo[i], self.hi[i]))
    }

    fn visit(&mut self, p: [f64; 3]) -> f64 {
        self.pose = self.clamp(p);
        let frame = self.phantom.render(self.pose);
        let q = frame.quality;
        self.demo.poses.push(self.pose);
        self.demo.frames.push(frame);
        q
    }
}

/// Scans `phantom` once.
pub fn demonstrate(
    phantom: &UltrasoundPhantom,
    config: &ScanDemonstratorConfig,
    rng: &mut dyn Rng,
) -> Result<ScanDemo> {
    config.validate()?;
    let (mut lo, mut hi) = phantom.search_volume();
    let surface = phantom.surface_z();
    let container = phantom.config().container;
    for i in 0..2 {
        lo[i] = (lo[i] - config.roam).max(0.01 * container[i]);
        hi[i] = (hi[i] + config.roam).min(0.99 * container[i]);
    }
    let start = [rng.random_range(lo[0]..hi[0]), rng.random_range(lo[1]..hi[1]), (surface + 0.01).min(hi[2])];
    let mut s = Scanner { phantom, lo, hi, pose: start, demo: ScanDemo { poses: Vec::new(), frames: Vec::new() } };
    let mut phase = Phase::Approach;
    let mut press = config.press * rng.random_range(0.6..1.4);
    let mut heading: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let mut best = (start, 0.0f64);
    let mut since_best = 0usize;
    let mut unseen = 0usize;
    let mut excursion_left = 0usize;
    let mut stop_at = config.frames;
    let mut q = s.visit(start);
    while s.demo.frames.len() < stop_at {
        if phase == Phase::Refine && best.1 >= config.satisfied && stop_at == config.frames {
            stop_at = (s.demo.frames.len() + config.settle_frames).min(config.frames);
        }
        let p = s.pose;
        match phase {
            Phase::Approach => {
                let target_z = surface - press;
                let z = (p[2] - 0.001).max(target_z);
                q = s.visit([p[0], p[1], z]);
                if z <= target_z + 1e-9 {
                    phase = Phase::Search;
                }
            }
            Phase::Search => {
                // A wandering sweep: the heading drifts, and turns back at the volume's walls.
                heading += rng.random_range(-0.35..0.35);
                let mut next =
                    [p[0] + config.search_step * heading.cos(), p[1] + config.search_step * heading.sin(), p[2]];
                for i in 0..2 {
                    if next[i] <= lo[i] || next[i] >= hi[i] {
                        heading += std::f64::consts::PI * rng.random_range(0.6..1.4);
                        next[i] = p[i];
                    }
                }
                if rng.random_bool(config.press_change) {
                    // Pressing lighter or harder, as a person does when the image is poor.
                    press = (config.press * rng.random_range(0.1..2.6)).max(0.0003);
                }
                next[2] = surface - press;
                q = s.visit(next);
                if excursion_left > 0 {
                    excursion_left -= 1;
                    if excursion_left == 0 {
                        // Back to the best view found so far, and homing in again from there.
                        phase = Phase::Greedy;
                        since_best = 0;
                        if s.demo.frames.len() < stop_at {
                            q = s.visit(best.0);
                        }
                    }
                } else if q > config.see_threshold {
                    phase = Phase::Greedy;
                    best = (s.pose, q);
                    since_best = 0;
                }
            }
            Phase::Greedy | Phase::Refine => {
                let step = if phase == Phase::Greedy { config.greedy_step } else { config.refine_step };
                let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let dz = if rng.random_bool(0.25) { rng.random_range(-1.0..1.0) * step } else { 0.0 };
                let from = if rng.random_bool(0.7) { best.0 } else { p };
                q = s.visit([from[0] + step * a.cos(), from[1] + step * a.sin(), from[2] + dz]);
                if q > best.1 {
                    best = (s.pose, q);
                    since_best = 0;
                } else {
                    since_best += 1;
                }
                if phase == Phase::Greedy && since_best > config.patience {
                    phase = Phase::Refine;
                }
                if rng.random_bool(config.excursion) {
                    phase = Phase::Search;
                    excursion_left = config.excursion_frames;
                    heading = rng.random_range(0.0..std::f64::consts::TAU);
                    continue;
                }
                unseen = if q < config.see_threshold { unseen + 1 } else { 0 };
                if phase == Phase::Greedy && unseen > 15 && best.1 < 2.0 * config.see_threshold {
                    // A false alarm: back to searching.
                    phase = Phase::Search;
                }
            }
        }
    }
    let _ = q;
    Ok(s.demo)
}
