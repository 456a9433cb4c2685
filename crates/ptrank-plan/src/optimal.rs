//! The optimal grid-world demonstrator: it knows the goal and walks a shortest path to it.

use ptrank_envs::{Cell, GridWorld};
use rand::Rng;

use crate::explorer::step_toward;

/// Walks a shortest (Manhattan) path from `start` to the goal, choosing at random between the
/// moves that shorten it (so different demonstrations between the same cells differ); returns
/// the visited cells, start and goal included.
pub fn optimal_demonstration(world: &GridWorld, start: Cell, rng: &mut dyn Rng) -> Vec<Cell> {
    let mut path = vec![start];
    let mut here = start;
    while here != world.goal {
        here = step_toward(world, here, world.goal, rng);
        path.push(here);
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptrank_core::rng_from_seed;

    #[test]
    fn optimal_paths_are_shortest() {
        let mut rng = rng_from_seed(1);
        for _ in 0..20 {
            let world = GridWorld::random(7, &mut rng);
            let start = world.random_cell(&mut rng);
            let path = optimal_demonstration(&world, start, &mut rng);
            let d = start.0.abs_diff(world.goal.0) + start.1.abs_diff(world.goal.1);
            assert_eq!(path.len(), d + 1);
            assert_eq!(*path.last().unwrap(), world.goal);
        }
    }
}
