//! The explicit-state environment interface (the grid world, the pendulum and the acrobot; the
//! step interface every environment implements is [`crate::ControlEnv`]), and the checker
//! they pass (in the spirit of gymnasium's `check_env`): seeded resets are reproducible,
//! observations have the declared width and are finite, rewards are finite, and stepping is a
//! pure function of state and action.

use std::fmt::Debug;

use ptrank_core::rng_from_seed;
use rand::{Rng, RngExt};

/// An environment with explicit state: `step` is a function of `(state, action)`, so planners
/// and demonstrators can branch from any state.
pub trait Environment {
    /// The full state.
    type State: Clone + PartialEq + Debug;
    /// An action.
    type Action: Copy + Debug;

    /// A start state drawn from `rng`.
    fn reset(&self, rng: &mut dyn Rng) -> Self::State;
    /// The actions available (the same in every state).
    fn actions(&self) -> Vec<Self::Action>;
    /// The next state, the reward collected on entering it, and whether the episode ended.
    fn step(&self, state: &Self::State, action: Self::Action) -> (Self::State, f64, bool);
    /// The observation of a state (what demonstrations record), `obs_dim` values.
    fn observe(&self, state: &Self::State) -> Vec<f32>;
    /// Width of an observation.
    fn obs_dim(&self) -> usize;
    /// Whether an episode that `step` ended at `state` ended by its time limit only — not at a
    /// terminal state — so that a learner should bootstrap the state's value. Default: the
    /// environment has no time limit.
    fn time_limit_reached(&self, _state: &Self::State) -> bool {
        false
    }
}

/// Checks an environment; the error names the first property that fails.
pub fn check_environment<E: Environment>(env: &E, seed: u64) -> Result<(), String> {
    let actions = env.actions();
    if actions.is_empty() {
        return Err("the environment offers no actions".into());
    }
    let (a, b) = (env.reset(&mut rng_from_seed(seed)), env.reset(&mut rng_from_seed(seed)));
    if a != b {
        return Err(format!("reset is not reproducible from one seed: {a:?} vs {b:?}"));
    }
    let mut rng = rng_from_seed(seed ^ 0x5EED);
    for episode in 0..5 {
        let mut s = env.reset(&mut rng);
        for t in 0..200 {
            let obs = env.observe(&s);
            if obs.len() != env.obs_dim() {
                return Err(format!("observation has {} values, obs_dim says {}", obs.len(), env.obs_dim()));
            }
            if obs.iter().any(|v| !v.is_finite()) {
                return Err(format!("episode {episode} step {t}: observation {obs:?} is not finite"));
            }
            let action = actions[rng.random_range(0..actions.len())];
            let (next, reward, done) = env.step(&s, action);
            if env.step(&s, action) != (next.clone(), reward, done) && reward.is_finite() {
                return Err(format!("step from {s:?} with {action:?} is not a function of state and action"));
            }
            if !reward.is_finite() {
                return Err(format!("episode {episode} step {t}: reward {reward} is not finite"));
            }
            if done {
                break;
            }
            s = next;
        }
    }
    Ok(())
}
