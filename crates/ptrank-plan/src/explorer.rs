//! GP model-predictive exploration on the grid world: the demonstrator sees the true reward only
//! at cells it has visited, fits a GP to them (RBF kernel, bounded maximum-likelihood length
//! scale, fixed noise), walks one step toward the argmax of the upper confidence bound
//! `μ + β σ` (β = 1), and re-plans every step — so it searches before it exploits. It stops at the
//! goal or after a step cap.

use ndarray::{Array1, Array2};
use ptrank_core::Result;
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
        }
    }
}

impl GpMpcExplorer {
    /// Walks from `start` until the goal (or the step cap); returns the visited cells in order,
    /// the start included.
    pub fn demonstrate(&self, world: &GridWorld, start: Cell, rng: &mut dyn Rng) -> Result<Vec<Cell>> {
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
            let y: Array1<f64> = seen.iter().map(|&c| world.reward(c)).collect();
            let gp = self.gp.fit(x.view(), y.view())?;
            let (mean, var) = gp.predict(grid.view())?;
            let ucb: Vec<f64> = mean.iter().zip(&var).map(|(m, v)| m + self.beta * v.sqrt()).collect();
            let best = ucb.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            // Ties (common early on, when many cells are equally unknown) break at random, and
            // between equals the nearest wins so the walk does not oscillate.
            let dist = |c: Cell| c.0.abs_diff(here.0) + c.1.abs_diff(here.1);
            let candidates: Vec<Cell> =
                cells.iter().zip(&ucb).filter(|(_, u)| **u >= best - 1e-9).map(|(c, _)| *c).collect();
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
