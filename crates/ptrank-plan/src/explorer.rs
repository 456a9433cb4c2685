//! GP model-predictive exploration on the grid world: the demonstrator sees the true reward only
//! at cells it has visited, fits a GP to them (RBF kernel, bounded maximum-likelihood length
//! scale, fixed noise), walks one step toward the argmax of the upper confidence bound
//! `μ + β σ` (β = 1), and re-plans every step — so it searches before it exploits. It stops at the
//! goal or after a step cap.
//!
//! With `see_threshold > 0` the explorer cannot sense the target from afar: a visited cell whose
//! true reward is below the threshold reads 0, so until it comes close to the goal its GP sees a
//! flat reward and the upper confidence bound sends it to the least-known cells (a search), and
//! only once a cell reads above the threshold does it climb.

use ndarray::{Array1, Array2};
use ptrank_core::{Error, Result};
use ptrank_envs::{Cell, GridAction, GridWorld};
use ptrank_gp::{ExactGpConfig, KernelKind};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// The GP-MPC exploratory demonstrator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpMpcExplorer {
    /// UCB exploration weight β.
    pub beta: f64,
    /// GP settings (RBF, length-scale bounds in cells, fixed noise).
    pub gp: ExactGpConfig,
    /// Most steps before giving up; `None` means `4 · size²`.
    pub max_steps: Option<usize>,
    /// Smallest true reward the explorer can sense; a visited cell below it reads 0. 0 (the
    /// default) senses every reward, however small.
    pub see_threshold: f64,
}

impl Default for GpMpcExplorer {
    fn default() -> Self {
        Self {
            beta: 1.0,
            gp: ExactGpConfig {
                kernel: KernelKind::Rbf,
                lengthscale_bounds: (1.0, 10.0),
                noise: 1e-3,
                starts: 3,
                ..ExactGpConfig::default()
            },
            max_steps: None,
            see_threshold: 0.0,
        }
    }
}

impl GpMpcExplorer {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(Error::InvalidConfig(format!("explorer: beta = {} must be finite and ≥ 0", self.beta)));
        }
        if !(self.see_threshold.is_finite() && self.see_threshold >= 0.0) {
            return Err(Error::InvalidConfig(format!(
                "explorer: see_threshold = {} must be finite and ≥ 0",
                self.see_threshold
            )));
        }
        if self.max_steps == Some(0) {
            return Err(Error::InvalidConfig("explorer: max_steps must be at least 1".into()));
        }
        Ok(())
    }

    /// The reward the explorer reads at a visited cell.
    fn sensed(&self, world: &GridWorld, c: Cell) -> f64 {
        let r = world.reward(c);
        if r >= self.see_threshold { r } else { 0.0 }
    }

    /// Walks from `start` until the goal (or the step cap); returns the visited cells in order,
    /// the start included.
    pub fn demonstrate(&self, world: &GridWorld, start: Cell, rng: &mut dyn Rng) -> Result<Vec<Cell>> {
        self.validate()?;
        let cells = world.cells();
        let grid = GridWorld::observe_all(&cells).mapv(f64::from);
        let cap = self.max_steps.unwrap_or(4 * world.size * world.size);
        let mut path = vec![start];
        let mut seen: Vec<Cell> = vec![start];
        let mut here = start;
        while here != world.goal && path.len() <= cap {
            let x = Array2::from_shape_fn(
                (seen.len(), 2),
                |(i, k)| if k == 0 { seen[i].0 as f64 } else { seen[i].1 as f64 },
            );
            let y: Array1<f64> = seen.iter().map(|&c| self.sensed(world, c)).collect();
            let gp = self.gp.fit(x.view(), y.view())?;
            let (mean, var) = gp.predict(grid.view())?;
            let ucb: Vec<f64> = mean.iter().zip(&var).map(|(m, v)| m + self.beta * v.sqrt()).collect();
            // Ties (common early on, when many cells are equally unknown) break at random, and
            // between equals the nearest wins so the walk does not oscillate.
            let dist = |c: Cell| c.0.abs_diff(here.0) + c.1.abs_diff(here.1);
            // While every reading is 0 (nothing sensed yet, only possible with `see_threshold >
            // 0`) a visited cell has nothing more to show: the search goes to unvisited cells.
            // (A GP fitted to zeros takes its longest length scale, and its variance at a
            // visited cell can then exceed that at an unvisited one between visited cells.)
            let blind = y.iter().all(|&v| v == 0.0);
            let open = |c: &Cell| !blind || !seen.contains(c);
            let best =
                cells.iter().zip(&ucb).filter(|(c, _)| open(c)).map(|(_, u)| *u).fold(f64::NEG_INFINITY, f64::max);
            let candidates: Vec<Cell> =
                cells.iter().zip(&ucb).filter(|(c, u)| open(c) && **u >= best - 1e-9).map(|(c, _)| *c).collect();
            let nearest = candidates.iter().map(|&c| dist(c)).min().unwrap_or(0);
            let near: Vec<Cell> = candidates.into_iter().filter(|&c| dist(c) == nearest).collect();
            let target = near[rng.random_range(0..near.len())];
            here = step_toward(world, here, target, rng);
            path.push(here);
            if !seen.contains(&here) {
                seen.push(here);
            }
        }
        Ok(path)
    }
}

/// One move that shortens the Manhattan distance to `target` (random axis when both do); a
/// random move when already there.
pub(crate) fn step_toward(world: &GridWorld, here: Cell, target: Cell, rng: &mut dyn Rng) -> Cell {
    let mut moves = Vec::with_capacity(2);
    if target.0 > here.0 {
        moves.push(GridAction::Right);
    } else if target.0 < here.0 {
        moves.push(GridAction::Left);
    }
    if target.1 > here.1 {
        moves.push(GridAction::Up);
    } else if target.1 < here.1 {
        moves.push(GridAction::Down);
    }
    if moves.is_empty() {
        moves.extend(GridAction::ALL);
    }
    world.step(here, moves[rng.random_range(0..moves.len())])
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptrank_core::rng_from_seed;

    #[test]
    fn explorer_reaches_the_goal_with_unit_steps() {
        let mut rng = rng_from_seed(3);
        for _ in 0..5 {
            let world = GridWorld::random(8, &mut rng);
            let start = world.random_cell(&mut rng);
            let path = GpMpcExplorer::default().demonstrate(&world, start, &mut rng).unwrap();
            assert_eq!(*path.last().unwrap(), world.goal);
            for w in path.windows(2) {
                assert!(w[0].0.abs_diff(w[1].0) + w[0].1.abs_diff(w[1].1) <= 1);
            }
        }
    }

    #[test]
    fn a_blind_explorer_searches_unvisited_cells_until_it_steps_on_the_goal() {
        // Above the peak nothing is ever sensed: the walk is a pure search. It must end at the
        // goal within the cap in every world (a search that returned to visited cells got stuck
        // in 15 % of demonstrations before), and its first visits cover new ground: the cells
        // it has seen grow by one at least every `size` steps on average.
        let mut rng = rng_from_seed(8);
        let explorer = GpMpcExplorer { see_threshold: 2.0, ..GpMpcExplorer::default() };
        let (mut frames, mut distinct) = (0, 0);
        for _ in 0..12 {
            let world = GridWorld::random(6, &mut rng);
            let start = loop {
                let c = world.random_cell(&mut rng);
                if c != world.goal {
                    break c;
                }
            };
            let path = explorer.demonstrate(&world, start, &mut rng).unwrap();
            assert_eq!(*path.last().unwrap(), world.goal, "stopped after {} frames", path.len());
            frames += path.len();
            distinct += path.iter().collect::<std::collections::BTreeSet<_>>().len();
        }
        assert!(frames < 6 * distinct, "{frames} frames for {distinct} distinct cells");
    }

    #[test]
    fn a_threshold_hides_small_rewards_only() {
        let world = GridWorld { size: 8, goal: (4, 4), peak: 1.0, width: 1.5 };
        let e = GpMpcExplorer { see_threshold: 0.75, ..GpMpcExplorer::default() };
        assert_eq!(e.sensed(&world, (4, 4)), 1.0);
        assert_eq!(e.sensed(&world, (4, 5)), world.reward((4, 5)));
        assert!(world.reward((5, 5)) > 0.6);
        assert_eq!(e.sensed(&world, (5, 5)), 0.0);
        assert_eq!(GpMpcExplorer::default().sensed(&world, (0, 0)), world.reward((0, 0)));
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            let e = GpMpcExplorer { see_threshold: bad, ..GpMpcExplorer::default() };
            let err = e.demonstrate(&world, (0, 0), &mut rng_from_seed(0)).unwrap_err().to_string();
            assert!(err.contains("see_threshold"), "{err}");
        }
        let e = GpMpcExplorer { max_steps: Some(0), ..GpMpcExplorer::default() };
        assert!(e.validate().unwrap_err().to_string().contains("max_steps"));
    }

    #[test]
    fn explorer_searches_before_it_exploits() {
        // From far away the path is longer than the shortest one on average.
        let mut rng = rng_from_seed(4);
        let (mut walked, mut shortest) = (0, 0);
        for _ in 0..5 {
            let world = GridWorld::random(10, &mut rng);
            let start = world.random_cell(&mut rng);
            let path = GpMpcExplorer::default().demonstrate(&world, start, &mut rng).unwrap();
            walked += path.len() - 1;
            shortest += start.0.abs_diff(world.goal.0) + start.1.abs_diff(world.goal.1);
        }
        assert!(walked > shortest, "walked {walked}, shortest {shortest}");
    }
}
