//! Value iteration on deterministic tabular MDPs: greedy (hard) and soft (maximum-entropy)
//! planning, and the expected state-visitation frequencies max-entropy IRL needs.
//!
//! Conventions: the reward is a function of the state, `R(s)`, collected in every state the
//! agent occupies from the step after the start: a trajectory `s_0, s_1, …, s_H` earns
//! `Σ_{t=1..H} R(s_t)` over a finite horizon `H`, or `Σ_{t≥1} γ^{t−1} R(s_t)` discounted. The
//! start state is given, so its reward does not depend on the policy and is not counted.

use ndarray::ArrayView2;
use ptrank_core::{Error, Result, RewardModel, UncertainReward};
use ptrank_envs::{Cell, GridAction, GridWorld};
use serde::{Deserialize, Serialize};

/// A deterministic MDP with `n_states × n_actions` transitions `next[s · n_actions + a]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TabularMdp {
    /// Number of states.
    pub n_states: usize,
    /// Number of actions.
    pub n_actions: usize,
    /// Successor of each state–action pair.
    pub next: Vec<usize>,
}

impl TabularMdp {
    /// The grid world as an MDP: states are [`GridWorld::cells`] (index `x · size + y`), actions
    /// [`GridAction::ALL`].
    pub fn grid(world: &GridWorld) -> Self {
        let cells = world.cells();
        let n_actions = GridAction::ALL.len();
        let mut next = Vec::with_capacity(cells.len() * n_actions);
        for &c in &cells {
            for a in GridAction::ALL {
                next.push(grid_index(world, world.step(c, a)));
            }
        }
        Self { n_states: cells.len(), n_actions, next }
    }

    /// The grid world with a fifth action, *stay* (last), as in the grid worlds of the IRL
    /// literature (Levine et al.'s objectworld); max-ent IRL can then explain an agent that
    /// keeps to a cell.
    pub fn grid_with_stay(world: &GridWorld) -> Self {
        let four = Self::grid(world);
        let mut next = Vec::with_capacity(four.n_states * 5);
        for s in 0..four.n_states {
            next.extend_from_slice(&four.next[s * 4..s * 4 + 4]);
            next.push(s);
        }
        Self { n_states: four.n_states, n_actions: 5, next }
    }

    /// The successor of `s` under `a`.
    pub fn step(&self, s: usize, a: usize) -> usize {
        self.next[s * self.n_actions + a]
    }

    fn check_rewards(&self, rewards: &[f64]) -> Result<()> {
        if rewards.len() != self.n_states {
            return Err(Error::InvalidData(format!(
                "{} rewards for an MDP of {} states",
                rewards.len(),
                self.n_states
            )));
        }
        if rewards.iter().any(|r| !r.is_finite()) {
            return Err(Error::InvalidData("a state reward is not finite".into()));
        }
        Ok(())
    }
}

/// The state index of a grid cell in [`TabularMdp::grid`].
pub fn grid_index(world: &GridWorld, c: Cell) -> usize {
    c.0 * world.size + c.1
}

/// A reward model evaluated on every cell of a grid world, in [`TabularMdp::grid`] order.
pub fn grid_rewards(world: &GridWorld, model: &dyn RewardModel) -> Result<Vec<f64>> {
    let x = GridWorld::observe_all(&world.cells());
    Ok(model.reward_batch(x.view())?.to_vec())
}

/// Risk-aware rewards `mean + κ·std` on every cell (κ < 0 risk-averse, κ > 0 risk-seeking), as
/// the paper proposes for acting on an uncertain reward.
pub fn grid_rewards_risk_aware(world: &GridWorld, model: &dyn UncertainReward, kappa: f64) -> Result<Vec<f64>> {
    let x = GridWorld::observe_all(&world.cells());
    risk_aware(model, x.view(), kappa)
}

/// `mean + κ·std` of an uncertain reward at the rows of `x`.
pub fn risk_aware(model: &dyn UncertainReward, x: ArrayView2<'_, f32>, kappa: f64) -> Result<Vec<f64>> {
    let (mean, var) = model.reward_moments(x)?;
    Ok(mean.iter().zip(&var).map(|(m, v)| m + kappa * v.max(0.0).sqrt()).collect())
}

/// The planning horizon.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Horizon {
    /// `H` steps, a time-dependent policy.
    Finite {
        /// Number of steps.
        steps: usize,
    },
    /// Infinite horizon with discount `γ < 1`, iterated until the values change by less than
    /// `tolerance` (or `max_sweeps`), a stationary policy.
    Discounted {
        /// Discount factor in `[0, 1)`.
        gamma: f64,
        /// Largest value change that counts as converged.
        tolerance: f64,
        /// Most sweeps.
        max_sweeps: usize,
    },
}

impl Horizon {
    fn validate(&self) -> Result<()> {
        match *self {
            Horizon::Finite { steps: 0 } => Err(Error::InvalidConfig("horizon must be at least 1 step".into())),
            Horizon::Discounted { gamma, tolerance, max_sweeps }
                if !(0.0..1.0).contains(&gamma) || tolerance.is_nan() || tolerance <= 0.0 || max_sweeps == 0 =>
            {
                Err(Error::InvalidConfig(format!(
                    "discounted horizon needs 0 ≤ γ < 1, tolerance > 0 and max_sweeps ≥ 1 (got γ {gamma}, tolerance {tolerance}, max_sweeps {max_sweeps})"
                )))
            }
            _ => Ok(()),
        }
    }
}

/// A greedy plan: per step (finite horizon) or stationary (discounted) values and actions.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// `values[t][s]`: the value of being in `s` with `H − t` steps to go (one row when stationary).
    pub values: Vec<Vec<f64>>,
    /// `actions[t][s]`: the greedy action (one row when stationary).
    pub actions: Vec<Vec<usize>>,
}

impl Plan {
    /// The action at step `t` in state `s`.
    pub fn action(&self, t: usize, s: usize) -> usize {
        let row = if self.actions.len() == 1 { 0 } else { t.min(self.actions.len() - 1) };
        self.actions[row][s]
    }

    /// The value of the start state `s` (finite horizon: with all steps to go).
    pub fn value(&self, s: usize) -> f64 {
        self.values[0][s]
    }

    /// The greedy trajectory of `steps` moves from `start`, the start included.
    pub fn rollout(&self, mdp: &TabularMdp, start: usize, steps: usize) -> Vec<usize> {
        let mut path = Vec::with_capacity(steps + 1);
        let mut s = start;
        path.push(s);
        for t in 0..steps {
            s = mdp.step(s, self.action(t, s));
            path.push(s);
        }
        path
    }
}

/// Hard (greedy) value iteration. Ties between actions go to the first in action order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValueIteration {
    /// The horizon.
    pub horizon: Horizon,
}

impl ValueIteration {
    /// Solves `mdp` for the state rewards `rewards`.
    pub fn solve(&self, mdp: &TabularMdp, rewards: &[f64]) -> Result<Plan> {
        self.horizon.validate()?;
        mdp.check_rewards(rewards)?;
        let backup = |v: &[f64], gamma: f64| -> (Vec<f64>, Vec<usize>) {
            let mut nv = vec![0.0; mdp.n_states];
            let mut na = vec![0; mdp.n_states];
            for s in 0..mdp.n_states {
                let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
                for a in 0..mdp.n_actions {
                    let s2 = mdp.step(s, a);
                    let q = rewards[s2] + gamma * v[s2];
                    if q > best {
                        best = q;
                        arg = a;
                    }
                }
                nv[s] = best;
                na[s] = arg;
            }
            (nv, na)
        };
        match self.horizon {
            Horizon::Finite { steps } => {
                let mut values = vec![vec![0.0; mdp.n_states]; steps + 1];
                let mut actions = vec![vec![0; mdp.n_states]; steps];
                for t in (0..steps).rev() {
                    let (v, a) = backup(&values[t + 1], 1.0);
                    values[t] = v;
                    actions[t] = a;
                }
                values.pop();
                Ok(Plan { values, actions })
            }
            Horizon::Discounted { gamma, tolerance, max_sweeps } => {
                let mut v = vec![0.0; mdp.n_states];
                let mut a = vec![0; mdp.n_states];
                for _ in 0..max_sweeps {
                    let (nv, na) = backup(&v, gamma);
                    let change = nv.iter().zip(&v).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
                    v = nv;
                    a = na;
                    if change < tolerance {
                        break;
                    }
                }
                Ok(Plan { values: vec![v], actions: vec![a] })
            }
        }
    }
}

/// A soft (maximum-entropy) plan: `policy[t][s · A + a] = π_t(a | s)` (one row when stationary).
#[derive(Debug, Clone, PartialEq)]
pub struct SoftPlan {
    /// Soft values `V_t(s) = log Σ_a exp Q_t(s, a)` (one row when stationary).
    pub values: Vec<Vec<f64>>,
    /// Action probabilities.
    pub policy: Vec<Vec<f64>>,
    /// The horizon it was planned for.
    pub horizon: Horizon,
}

/// Soft value iteration: `Q_t(s, a) = R(s') + γ V_{t+1}(s')`, `V_t = log Σ_a exp Q_t`,
/// `π_t(a | s) = exp(Q_t(s, a) − V_t(s))` (Ziebart et al. 2008, the backward pass of
/// maximum-entropy IRL).
pub fn soft_value_iteration(mdp: &TabularMdp, rewards: &[f64], horizon: Horizon) -> Result<SoftPlan> {
    horizon.validate()?;
    mdp.check_rewards(rewards)?;
    let na = mdp.n_actions;
    let backup = |v: &[f64], gamma: f64| -> (Vec<f64>, Vec<f64>) {
        let mut nv = vec![0.0; mdp.n_states];
        let mut pi = vec![0.0; mdp.n_states * na];
        let mut q = vec![0.0; na];
        for s in 0..mdp.n_states {
            for (a, qa) in q.iter_mut().enumerate() {
                let s2 = mdp.step(s, a);
                *qa = rewards[s2] + gamma * v[s2];
            }
            let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = q.iter().map(|x| (x - m).exp()).sum();
            let lse = m + z.ln();
            nv[s] = lse;
            for a in 0..na {
                pi[s * na + a] = (q[a] - lse).exp();
            }
        }
        (nv, pi)
    };
    match horizon {
        Horizon::Finite { steps } => {
            let mut values = vec![vec![0.0; mdp.n_states]; steps + 1];
            let mut policy = vec![Vec::new(); steps];
            for t in (0..steps).rev() {
                let (v, pi) = backup(&values[t + 1], 1.0);
                values[t] = v;
                policy[t] = pi;
            }
            values.pop();
            Ok(SoftPlan { values, policy, horizon })
        }
        Horizon::Discounted { gamma, tolerance, max_sweeps } => {
            let mut v = vec![0.0; mdp.n_states];
            let mut pi = vec![1.0 / na as f64; mdp.n_states * na];
            for _ in 0..max_sweeps {
                let (nv, npi) = backup(&v, gamma);
                let change = nv.iter().zip(&v).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
                v = nv;
                pi = npi;
                if change < tolerance {
                    break;
                }
            }
            Ok(SoftPlan { values: vec![v], policy: vec![pi], horizon })
        }
    }
}

/// Expected state-visitation frequencies of a soft plan from the start distribution `start`
/// (the forward pass of maximum-entropy IRL): `D_{t+1}(s') = Σ_{s,a} D_t(s) π_t(a|s) [s' = next(s, a)]`,
/// summed over the visited steps `t = 1..H` (finite horizon; they sum to `H` for a probability
/// `start`), or weighted by `γ^{t−1}` up to `sweeps` steps (discounted), matching the reward
/// convention of this module.
pub fn visitation_frequencies(mdp: &TabularMdp, plan: &SoftPlan, start: &[f64], sweeps: usize) -> Result<Vec<f64>> {
    if start.len() != mdp.n_states {
        return Err(Error::InvalidData(format!(
            "start distribution over {} states, MDP has {}",
            start.len(),
            mdp.n_states
        )));
    }
    let (steps, gamma) = match plan.horizon {
        Horizon::Finite { steps } => (steps, 1.0),
        Horizon::Discounted { .. } if sweeps == 0 => {
            return Err(Error::InvalidConfig("discounted visitation frequencies need at least one step".into()));
        }
        Horizon::Discounted { gamma, .. } => (sweeps, gamma),
    };
    let na = mdp.n_actions;
    let mut d = start.to_vec();
    let mut total = vec![0.0; mdp.n_states];
    let mut weight = 1.0;
    for t in 0..steps {
        let pi = &plan.policy[if plan.policy.len() == 1 { 0 } else { t }];
        let mut next = vec![0.0; mdp.n_states];
        for s in 0..mdp.n_states {
            if d[s] == 0.0 {
                continue;
            }
            for a in 0..na {
                next[mdp.step(s, a)] += d[s] * pi[s * na + a];
            }
        }
        for (acc, v) in total.iter_mut().zip(&next) {
            *acc += weight * v;
        }
        weight *= gamma;
        d = next;
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corridor_world() -> GridWorld {
        GridWorld { size: 3, goal: (2, 2), peak: 1.0, width: 1.0 }
    }

    #[test]
    fn value_iteration_solves_a_hand_worked_3x3_case() {
        // Reward 1 in the corner (2, 2), 0 elsewhere. From (0, 0) the corner is 4 moves away,
        // so with 5 steps the best return is 2 (arrive at step 4, stay for step 5); from
        // (1, 2) it is 1 move away: 5.
        let world = corridor_world();
        let mdp = TabularMdp::grid(&world);
        let mut r = vec![0.0; 9];
        r[grid_index(&world, (2, 2))] = 1.0;
        let plan = ValueIteration { horizon: Horizon::Finite { steps: 5 } }.solve(&mdp, &r).unwrap();
        assert_eq!(plan.value(grid_index(&world, (0, 0))), 2.0);
        assert_eq!(plan.value(grid_index(&world, (1, 2))), 5.0);
        assert_eq!(plan.value(grid_index(&world, (2, 2))), 5.0);
        let path = plan.rollout(&mdp, grid_index(&world, (0, 0)), 5);
        assert_eq!(*path.last().unwrap(), grid_index(&world, (2, 2)));
        let earned: f64 = path[1..].iter().map(|&s| r[s]).sum();
        assert_eq!(earned, 2.0);
        // Discounted: V(corner) = 1/(1 − γ); one move away: the same (the move lands on it).
        let gamma = 0.5;
        let plan = ValueIteration { horizon: Horizon::Discounted { gamma, tolerance: 1e-12, max_sweeps: 1000 } }
            .solve(&mdp, &r)
            .unwrap();
        let v = |c| plan.value(grid_index(&world, c));
        assert!((v((2, 2)) - 2.0).abs() < 1e-9);
        assert!((v((1, 2)) - 2.0).abs() < 1e-9);
        assert!((v((0, 0)) - gamma.powi(3) * 2.0).abs() < 1e-9);
    }

    #[test]
    fn visitation_frequencies_sum_to_the_horizon_and_match_monte_carlo() {
        use rand::RngExt;
        let world = GridWorld { size: 4, goal: (3, 1), peak: 1.0, width: 1.0 };
        let mdp = TabularMdp::grid(&world);
        let r: Vec<f64> = world.cells().iter().map(|&c| 2.0 * world.reward(c)).collect();
        let steps = 6;
        let plan = soft_value_iteration(&mdp, &r, Horizon::Finite { steps }).unwrap();
        for row in &plan.policy {
            for s in 0..mdp.n_states {
                let total: f64 = row[s * 4..s * 4 + 4].iter().sum();
                assert!((total - 1.0).abs() < 1e-12);
            }
        }
        let mut start = vec![0.0; mdp.n_states];
        start[0] = 0.5;
        start[5] = 0.5;
        let d = visitation_frequencies(&mdp, &plan, &start, 0).unwrap();
        assert!((d.iter().sum::<f64>() - steps as f64).abs() < 1e-9);
        let mut rng = ptrank_core::rng_from_seed(4);
        let runs = 40_000;
        let mut counts = vec![0.0; mdp.n_states];
        for _ in 0..runs {
            let mut s = if rng.random_bool(0.5) { 0 } else { 5 };
            for pi in plan.policy.iter().take(steps) {
                let u: f64 = rng.random();
                let mut acc = 0.0;
                let mut a = 3;
                for k in 0..4 {
                    acc += pi[s * 4 + k];
                    if u < acc {
                        a = k;
                        break;
                    }
                }
                s = mdp.step(s, a);
                counts[s] += 1.0 / runs as f64;
            }
        }
        for s in 0..mdp.n_states {
            assert!((counts[s] - d[s]).abs() < 0.03, "state {s}: MC {} vs exact {}", counts[s], d[s]);
        }
    }

    /// Two candidate goals: (0, 2) certain and worth 1, (2, 0) worth 1.2 but very uncertain.
    struct TwoGoals;

    impl RewardModel for TwoGoals {
        fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<ndarray::Array1<f64>> {
            Ok(self.reward_moments(x)?.0)
        }
    }

    impl UncertainReward for TwoGoals {
        fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(ndarray::Array1<f64>, ndarray::Array1<f64>)> {
            let cell = |i: usize| (x[[i, 0]] as usize, x[[i, 1]] as usize);
            let mean = (0..x.nrows()).map(|i| match cell(i) {
                (0, 2) => 1.0,
                (2, 0) => 1.2,
                _ => 0.0,
            });
            let var = (0..x.nrows()).map(|i| if cell(i) == (2, 0) { 1.0 } else { 0.01 });
            Ok((mean.collect(), var.collect()))
        }
    }

    #[test]
    fn risk_aware_rewards_steer_away_from_or_towards_uncertainty() {
        let world = corridor_world();
        let mdp = TabularMdp::grid(&world);
        let vi = ValueIteration { horizon: Horizon::Finite { steps: 6 } };
        let end = |kappa: f64| {
            let r = grid_rewards_risk_aware(&world, &TwoGoals, kappa).unwrap();
            let path = vi.solve(&mdp, &r).unwrap().rollout(&mdp, grid_index(&world, (0, 0)), 6);
            world.cells()[*path.last().unwrap()]
        };
        assert_eq!(end(0.0), (2, 0), "the mean prefers the larger reward");
        assert_eq!(end(-1.0), (0, 2), "risk-averse: the certain one");
        assert_eq!(end(1.0), (2, 0), "risk-seeking: the uncertain one");
        assert_eq!(grid_rewards(&world, &TwoGoals).unwrap()[grid_index(&world, (2, 0))], 1.2);
    }

    #[test]
    fn bad_rewards_and_horizons_are_refused() {
        let mdp = TabularMdp::grid(&corridor_world());
        let vi = ValueIteration { horizon: Horizon::Finite { steps: 3 } };
        assert!(vi.solve(&mdp, &[0.0; 4]).is_err());
        assert!(vi.solve(&mdp, &[f64::NAN; 9]).is_err());
        assert!(ValueIteration { horizon: Horizon::Finite { steps: 0 } }.solve(&mdp, &[0.0; 9]).is_err());
    }
}
