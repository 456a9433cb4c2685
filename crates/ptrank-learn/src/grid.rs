//! Grid-world demonstrations as paths of cells, for the learners that need the grid MDP
//! (GP-ME-IRL, D-REX).

use ptrank_core::{Demonstrations, Error, Result};
use ptrank_envs::{Cell, GridAction};

/// The move from `a` to the neighbouring cell `b`, if `b` is one.
pub fn move_between(a: Cell, b: Cell) -> Option<GridAction> {
    match (b.0 as i64 - a.0 as i64, b.1 as i64 - a.1 as i64) {
        (0, 1) => Some(GridAction::Up),
        (0, -1) => Some(GridAction::Down),
        (-1, 0) => Some(GridAction::Left),
        (1, 0) => Some(GridAction::Right),
        _ => None,
    }
}

/// Demonstrations of `[x, y]` grid states as paths of cells, checked against the grid.
pub fn grid_paths(demos: &Demonstrations, size: usize) -> Result<Vec<Vec<Cell>>> {
    if demos.obs_dim() != 2 {
        return Err(Error::InvalidData(format!(
            "grid learners need states [x, y]; observations have {} values",
            demos.obs_dim()
        )));
    }
    let ok = |v: f32| v >= 0.0 && v.fract() == 0.0 && (v as usize) < size;
    demos
        .trajectories()
        .iter()
        .enumerate()
        .map(|(d, traj)| {
            (0..traj.len())
                .map(|t| {
                    let f = traj.frame(t);
                    if ok(f[0]) && ok(f[1]) {
                        Ok((f[0] as usize, f[1] as usize))
                    } else {
                        Err(Error::InvalidData(format!(
                            "demonstration {d} frame {t}: ({}, {}) is not a cell of a {size}×{size} grid",
                            f[0], f[1]
                        )))
                    }
                })
                .collect()
        })
        .collect()
}

/// [`grid_paths`], also checking that consecutive frames are one move apart, or the same cell
/// on the border (a move into a wall; there is no stay action).
pub fn grid_walks(demos: &Demonstrations, size: usize) -> Result<Vec<Vec<Cell>>> {
    let paths = grid_paths(demos, size)?;
    let on_border = |c: Cell| c.0 == 0 || c.1 == 0 || c.0 + 1 == size || c.1 + 1 == size;
    for (d, p) in paths.iter().enumerate() {
        for (t, w) in p.windows(2).enumerate() {
            let stays = w[0] == w[1];
            if (stays && !on_border(w[0])) || (!stays && move_between(w[0], w[1]).is_none()) {
                return Err(Error::InvalidData(format!(
                    "demonstration {d} frame {}: {:?} is not one move from {:?}",
                    t + 1,
                    w[1],
                    w[0]
                )));
            }
        }
    }
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_between_neighbours() {
        assert_eq!(move_between((1, 1), (1, 2)), Some(GridAction::Up));
        assert_eq!(move_between((1, 1), (0, 1)), Some(GridAction::Left));
        assert_eq!(move_between((1, 1), (1, 1)), None);
        assert_eq!(move_between((1, 1), (3, 1)), None);
    }
}
