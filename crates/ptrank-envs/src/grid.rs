//! A deterministic N×N grid world with a Gaussian point attractor around a goal cell.

use ndarray::Array2;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// A cell `(x, y)`, `0 ≤ x, y < size`.
pub type Cell = (usize, usize);

/// The four moves; walls clamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum GridAction {
    /// `y + 1`.
    Up,
    /// `y − 1`.
    Down,
    /// `x − 1`.
    Left,
    /// `x + 1`.
    Right,
}

impl GridAction {
    /// All actions, in a fixed order.
    pub const ALL: [GridAction; 4] = [GridAction::Up, GridAction::Down, GridAction::Left, GridAction::Right];
}

/// Largest grid side the learners and studies accept: 200 × 200 = 40 000 cells, whose GP-ME-IRL
/// kernel matrix alone is 12.8 GB.
pub const MAX_GRID_SIZE: usize = 200;

/// The grid world.
///
/// True reward: `peak · exp(−‖c − goal‖² / (2 width²))` in cell units. Defaults (by
/// [`GridWorld::random`]): peak 1, width 1.5 cells — a point attractor that is near zero a few
/// cells away, so an explorer has to search for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridWorld {
    /// Cells per side.
    pub size: usize,
    /// Goal cell (the reward peak).
    pub goal: Cell,
    /// Reward at the goal.
    pub peak: f64,
    /// Width of the Gaussian attractor, in cells.
    pub width: f64,
}

impl GridWorld {
    /// A world of side `size` with the goal drawn uniformly.
    pub fn random(size: usize, rng: &mut dyn Rng) -> Self {
        let size = size.max(2);
        let goal = (rng.random_range(0..size), rng.random_range(0..size));
        Self { size, goal, peak: 1.0, width: 1.5 }
    }

    /// True reward of a cell.
    pub fn reward(&self, c: Cell) -> f64 {
        let dx = c.0 as f64 - self.goal.0 as f64;
        let dy = c.1 as f64 - self.goal.1 as f64;
        self.peak * (-(dx * dx + dy * dy) / (2.0 * self.width * self.width)).exp()
    }

    /// The deterministic transition.
    pub fn step(&self, c: Cell, a: GridAction) -> Cell {
        let last = self.size - 1;
        match a {
            GridAction::Up => (c.0, (c.1 + 1).min(last)),
            GridAction::Down => (c.0, c.1.saturating_sub(1)),
            GridAction::Left => (c.0.saturating_sub(1), c.1),
            GridAction::Right => ((c.0 + 1).min(last), c.1),
        }
    }

    /// Every cell in row-major order of `(x, y)`: index `x · size + y`.
    pub fn cells(&self) -> Vec<Cell> {
        (0..self.size).flat_map(|x| (0..self.size).map(move |y| (x, y))).collect()
    }

    /// A uniformly random cell.
    pub fn random_cell(&self, rng: &mut dyn Rng) -> Cell {
        (rng.random_range(0..self.size), rng.random_range(0..self.size))
    }

    /// The observation of a cell: its coordinates as a 2-vector (the paper's state).
    pub fn observe(c: Cell) -> [f32; 2] {
        [c.0 as f32, c.1 as f32]
    }

    /// Observations of many cells, one row each.
    pub fn observe_all(cells: &[Cell]) -> Array2<f32> {
        Array2::from_shape_fn((cells.len(), 2), |(i, k)| Self::observe(cells[i])[k])
    }
}

impl crate::check::Environment for GridWorld {
    type State = Cell;
    type Action = GridAction;

    /// A uniformly random cell.
    fn reset(&self, rng: &mut dyn Rng) -> Cell {
        self.random_cell(rng)
    }

    fn actions(&self) -> Vec<GridAction> {
        GridAction::ALL.to_vec()
    }

    /// Deterministic move; the reward is the true reward of the cell entered; the episode ends
    /// at the goal.
    fn step(&self, state: &Cell, action: GridAction) -> (Cell, f64, bool) {
        let next = GridWorld::step(self, *state, action);
        (next, self.reward(next), next == self.goal)
    }

    fn observe(&self, state: &Cell) -> Vec<f32> {
        Self::observe(*state).to_vec()
    }

    fn obs_dim(&self) -> usize {
        2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_world_passes_the_environment_checker() {
        let mut rng = ptrank_core::rng_from_seed(3);
        for size in [2, 5, 10] {
            let w = GridWorld::random(size, &mut rng);
            crate::check::check_environment(&w, 7).unwrap();
        }
    }

    #[test]
    fn the_checker_catches_a_broken_environment() {
        /// Rewards become NaN far from the goal.
        struct Broken(GridWorld);
        impl crate::check::Environment for Broken {
            type State = Cell;
            type Action = GridAction;
            fn reset(&self, rng: &mut dyn Rng) -> Cell {
                self.0.random_cell(rng)
            }
            fn actions(&self) -> Vec<GridAction> {
                GridAction::ALL.to_vec()
            }
            fn step(&self, s: &Cell, a: GridAction) -> (Cell, f64, bool) {
                let n = self.0.step(*s, a);
                (n, if n.0 > 3 { f64::NAN } else { 0.0 }, false)
            }
            fn observe(&self, s: &Cell) -> Vec<f32> {
                GridWorld::observe(*s).to_vec()
            }
            fn obs_dim(&self) -> usize {
                2
            }
        }
        let w = GridWorld { size: 8, goal: (0, 0), peak: 1.0, width: 1.0 };
        let err = crate::check::check_environment(&Broken(w), 1).unwrap_err();
        assert!(err.contains("not finite"), "{err}");
    }

    #[test]
    fn walls_clamp_and_moves_are_unit_steps() {
        let w = GridWorld { size: 3, goal: (1, 1), peak: 1.0, width: 1.0 };
        assert_eq!(w.step((2, 2), GridAction::Right), (2, 2));
        assert_eq!(w.step((2, 2), GridAction::Up), (2, 2));
        assert_eq!(w.step((0, 0), GridAction::Down), (0, 0));
        assert_eq!(w.step((1, 1), GridAction::Left), (0, 1));
        assert_eq!(w.cells().len(), 9);
    }

    #[test]
    fn reward_peaks_at_goal_and_decays() {
        let w = GridWorld { size: 9, goal: (4, 4), peak: 1.0, width: 1.5 };
        assert_eq!(w.reward((4, 4)), 1.0);
        assert!((w.reward((5, 4)) - (-1.0 / 4.5f64).exp()).abs() < 1e-15);
        assert!(w.reward((0, 0)) < 0.01);
    }
}
