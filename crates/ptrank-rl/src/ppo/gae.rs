//! Generalised advantage estimation (Schulman et al. 2016, *High-dimensional continuous control
//! using generalized advantage estimation*, eq. 16), as a pure function of one env's rollout.

use ptrank_core::{Error, Result};

/// Advantages and value targets of a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct Advantages {
    /// `Â_t = Σ_k (γλ)^k δ_{t+k}`, cut at episode ends.
    pub advantages: Vec<f64>,
    /// Value targets `Â_t + V(s_t)` (TD(λ) returns).
    pub returns: Vec<f64>,
}

/// GAE(γ, λ) for one env's consecutive steps `0..T`.
///
/// `rewards[t]` is the reward of step t (with `γ·V(s_{t+1})` already added when the step was
/// truncated rather than terminated, as SB3 bootstraps time limits), `values[t] = V(s_t)`,
/// `dones[t]` says that step t ended its episode, and `last_value = V(s_T)` is the value of the
/// observation after the last step (unused when that step ended an episode). With
/// `δ_t = r_t + γ (1 − done_t) V(s_{t+1}) − V(s_t)` the advantages follow the recursion
/// `Â_t = δ_t + γλ (1 − done_t) Â_{t+1}`.
pub fn gae(
    rewards: &[f64],
    values: &[f64],
    dones: &[bool],
    last_value: f64,
    gamma: f64,
    lambda: f64,
) -> Result<Advantages> {
    let n = rewards.len();
    if values.len() != n || dones.len() != n {
        return Err(Error::InvalidData(format!(
            "GAE needs as many values and done flags as rewards ({n} rewards, {} values, {} flags)",
            values.len(),
            dones.len()
        )));
    }
    let mut advantages = vec![0.0; n];
    let mut next_advantage = 0.0;
    let mut next_value = last_value;
    for t in (0..n).rev() {
        let live = if dones[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * live * next_value - values[t];
        next_advantage = delta + gamma * lambda * live * next_advantage;
        advantages[t] = next_advantage;
        next_value = values[t];
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    Ok(Advantages { advantages, returns })
}
