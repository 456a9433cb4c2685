//! What a learned Pendulum reward prefers: its values on the (θ, θ̇) grid, summarised by the
//! states a balancing and a spinning policy live in. `Pendulum-v1` observes
//! `(cos θ, sin θ, θ̇)` with θ = 0 upright and |θ̇| ≤ 8; a policy that balances sits at
//! (0, 0), one that spins at full speed sweeps every θ at |θ̇| ≈ 8. If the reward of upright and
//! still is below the mean reward along a full-speed spin, PPO learns to spin.

use anyhow::Result;
use ndarray::Array2;
use ptrank_core::RewardModel;

/// θ grid points over [−π, π].
pub const THETAS: usize = 73;
/// θ̇ grid points over [−8, 8].
pub const SPEEDS: usize = 33;
/// Pendulum-v1's speed limit.
pub const MAX_SPEED: f64 = 8.0;

/// A learned reward on the Pendulum grid.
#[derive(Debug, Clone, PartialEq)]
pub struct PendulumProbe {
    /// R(upright, still): where the task's reward is highest.
    pub upright_still: f64,
    /// R(upright, θ̇ = +8): upright but at full speed.
    pub upright_fast: f64,
    /// R(hanging, still): the start of an episode.
    pub hanging_still: f64,
    /// The mean reward over θ at |θ̇| = 8, the better of the two directions: what a policy
    /// spinning at full speed collects per step.
    pub spin: f64,
    /// The grid's best state `(θ, θ̇, R)`.
    pub best: (f64, f64, f64),
    /// Standard deviation of the reward over the grid (the unit the margins are read in).
    pub spread: f64,
    /// The grid: θ rows × θ̇ columns.
    pub grid: Array2<f64>,
}

impl PendulumProbe {
    /// `(upright_still − spin) / spread`: positive when balancing pays more than spinning.
    pub fn balance_margin(&self) -> f64 {
        (self.upright_still - self.spin) / self.spread.max(1e-12)
    }

    /// θ of grid row `i`.
    pub fn theta(i: usize) -> f64 {
        -std::f64::consts::PI + 2.0 * std::f64::consts::PI * i as f64 / (THETAS - 1) as f64
    }

    /// θ̇ of grid column `j`.
    pub fn speed(j: usize) -> f64 {
        -MAX_SPEED + 2.0 * MAX_SPEED * j as f64 / (SPEEDS - 1) as f64
    }
}

fn obs(theta: f64, speed: f64) -> [f32; 3] {
    [theta.cos() as f32, theta.sin() as f32, speed as f32]
}

/// Probes `model` (a reward of Pendulum observations) on the grid.
pub fn pendulum_probe(model: &dyn RewardModel) -> Result<PendulumProbe> {
    let mut rows = Vec::with_capacity(THETAS * SPEEDS * 3 + 9);
    for i in 0..THETAS {
        for j in 0..SPEEDS {
            rows.extend(obs(PendulumProbe::theta(i), PendulumProbe::speed(j)));
        }
    }
    let pi = std::f64::consts::PI;
    for (t, s) in [(0.0, 0.0), (0.0, MAX_SPEED), (pi, 0.0)] {
        rows.extend(obs(t, s));
    }
    let x = Array2::from_shape_vec((rows.len() / 3, 3), rows)?;
    let r = model.reward_batch(x.view())?;
    let n = THETAS * SPEEDS;
    let grid = Array2::from_shape_vec((THETAS, SPEEDS), r.iter().take(n).copied().collect())?;
    // Rows 0 and THETAS − 1 are the same state (θ = ±π): the spin mean counts it once.
    let spin_at = |j: usize| (0..THETAS - 1).map(|i| grid[(i, j)]).sum::<f64>() / (THETAS - 1) as f64;
    let spin = spin_at(0).max(spin_at(SPEEDS - 1));
    let mut best = (0.0, 0.0, f64::NEG_INFINITY);
    for ((i, j), &v) in grid.indexed_iter() {
        if v > best.2 {
            best = (PendulumProbe::theta(i), PendulumProbe::speed(j), v);
        }
    }
    let mean = grid.mean().unwrap_or(0.0);
    let spread = (grid.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    Ok(PendulumProbe { upright_still: r[n], upright_fast: r[n + 1], hanging_still: r[n + 2], spin, best, spread, grid })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, ArrayView2};

    /// Gymnasium's reward −(θ² + 0.1 θ̇²) (torque left out).
    struct TaskReward;

    impl RewardModel for TaskReward {
        fn reward_batch(&self, x: ArrayView2<'_, f32>) -> ptrank_core::Result<Array1<f64>> {
            Ok(x.rows()
                .into_iter()
                .map(|o| {
                    let th = f64::from(o[1]).atan2(f64::from(o[0]));
                    -(th * th + 0.1 * f64::from(o[2]).powi(2))
                })
                .collect())
        }
    }

    #[test]
    fn the_task_reward_prefers_balancing() {
        let p = pendulum_probe(&TaskReward).unwrap();
        assert!(p.upright_still.abs() < 1e-6);
        assert!((p.upright_fast + 6.4).abs() < 1e-4);
        assert!((p.hanging_still + std::f64::consts::PI.powi(2)).abs() < 1e-4);
        // Spinning: −(mean θ² over [−π, π) + 6.4) ≈ −(π²/3 + 6.4).
        assert!((p.spin + std::f64::consts::PI.powi(2) / 3.0 + 6.4).abs() < 0.02, "{}", p.spin);
        assert!(p.best.0.abs() < 1e-9 && p.best.1.abs() < 1e-9);
        assert!(p.balance_margin() > 1.0);
    }
}
