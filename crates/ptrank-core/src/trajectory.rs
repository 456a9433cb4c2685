//! Demonstrations: validated sequences of observations.
//!
//! Validation happens at construction (after imitation's `Trajectory.__post_init__`), so a
//! learner never meets a malformed trajectory.

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};

use crate::error::{Error, Result};

/// One demonstration: `T ≥ 2` observations, each flattened to a row of `obs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    obs: Array2<f32>,
    obs_shape: Vec<usize>,
    actions: Option<Array2<f32>>,
    rewards: Option<Array1<f64>>,
    poses: Option<Array2<f64>>,
}

impl Trajectory {
    /// Builds a trajectory from flattened observations `obs` (`[T, prod(obs_shape)]`).
    ///
    /// Errors when `T < 2`, when a value is NaN or infinite, or when the row length does not
    /// match `obs_shape`.
    pub fn new(obs: Array2<f32>, obs_shape: Vec<usize>) -> Result<Self> {
        let t = obs.nrows();
        if t < 2 {
            return Err(Error::InvalidData(format!(
                "a demonstration has {t} frame{}; at least 2 are needed to rank frames in time",
                if t == 1 { "" } else { "s" }
            )));
        }
        let dim: usize = obs_shape.iter().product();
        if obs_shape.is_empty() || dim == 0 {
            return Err(Error::InvalidData(format!(
                "observations of shape {obs_shape:?} hold no values; an observation needs at least one"
            )));
        }
        if dim != obs.ncols() {
            return Err(Error::InvalidData(format!(
                "observation rows have {} values but the observation shape {:?} holds {dim}",
                obs.ncols(),
                obs_shape
            )));
        }
        if let Some((row, col)) = first_non_finite(obs.view()) {
            return Err(Error::InvalidData(format!(
                "observation at frame {row}, element {col} is not finite ({})",
                obs[[row, col]]
            )));
        }
        Ok(Self { obs, obs_shape, actions: None, rewards: None, poses: None })
    }

    /// Builds a trajectory of 1-D state vectors (`obs_shape = [d]`).
    pub fn from_states(states: Array2<f32>) -> Result<Self> {
        let d = states.ncols();
        Self::new(states, vec![d])
    }

    /// Attaches actions, one row per transition (`T − 1` rows) or per frame (`T` rows).
    pub fn with_actions(mut self, actions: Array2<f32>) -> Result<Self> {
        self.check_per_step("actions", actions.nrows())?;
        if let Some((row, col)) = first_non_finite(actions.view()) {
            return Err(Error::InvalidData(format!("action at step {row}, element {col} is not finite")));
        }
        self.actions = Some(actions);
        Ok(self)
    }

    /// Attaches true rewards, one per frame (`T`) or per transition (`T − 1`).
    pub fn with_rewards(mut self, rewards: Array1<f64>) -> Result<Self> {
        self.check_per_step("rewards", rewards.len())?;
        if let Some(i) = rewards.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidData(format!("reward at step {i} is not finite")));
        }
        self.rewards = Some(rewards);
        Ok(self)
    }

    /// Attaches poses (e.g. probe positions), one row per frame.
    pub fn with_poses(mut self, poses: Array2<f64>) -> Result<Self> {
        if poses.nrows() != self.len() {
            return Err(Error::InvalidData(format!(
                "poses have {} rows but the demonstration has {} frames",
                poses.nrows(),
                self.len()
            )));
        }
        if poses.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidData("a pose value is not finite".into()));
        }
        self.poses = Some(poses);
        Ok(self)
    }

    fn check_per_step(&self, what: &str, n: usize) -> Result<()> {
        let t = self.len();
        if n == t || n + 1 == t {
            Ok(())
        } else {
            Err(Error::InvalidData(format!(
                "{what} have {n} rows but the demonstration has {t} frames (expected {t} or {})",
                t - 1
            )))
        }
    }

    /// Number of frames `T`.
    pub fn len(&self) -> usize {
        self.obs.nrows()
    }

    /// Always false: a trajectory holds at least two frames.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Flattened observations, `[T, prod(obs_shape)]`.
    pub fn obs(&self) -> ArrayView2<'_, f32> {
        self.obs.view()
    }

    /// One flattened observation.
    pub fn frame(&self, t: usize) -> ArrayView1<'_, f32> {
        self.obs.index_axis(Axis(0), t)
    }

    /// Shape of one observation, e.g. `[112, 112]` for gray images or `[2]` for grid cells.
    pub fn obs_shape(&self) -> &[usize] {
        &self.obs_shape
    }

    /// Actions, if recorded.
    pub fn actions(&self) -> Option<ArrayView2<'_, f32>> {
        self.actions.as_ref().map(|a| a.view())
    }

    /// True rewards, if recorded (evaluation only; learners never read them).
    pub fn rewards(&self) -> Option<ArrayView1<'_, f64>> {
        self.rewards.as_ref().map(|a| a.view())
    }

    /// Poses, if recorded.
    pub fn poses(&self) -> Option<ArrayView2<'_, f64>> {
        self.poses.as_ref().map(|a| a.view())
    }
}

fn first_non_finite(a: ArrayView2<'_, f32>) -> Option<(usize, usize)> {
    a.indexed_iter().find(|(_, v)| !v.is_finite()).map(|(ix, _)| ix)
}

/// A non-empty set of trajectories sharing one observation shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstrations {
    trajectories: Vec<Trajectory>,
}

impl Demonstrations {
    /// Validates that there is at least one trajectory and that all share one observation shape.
    pub fn new(trajectories: Vec<Trajectory>) -> Result<Self> {
        let Some(first) = trajectories.first() else {
            return Err(Error::InvalidData("no demonstrations were given".into()));
        };
        for (i, t) in trajectories.iter().enumerate() {
            if t.obs_shape() != first.obs_shape() {
                return Err(Error::InvalidData(format!(
                    "demonstration {i} has observations of shape {:?} but demonstration 0 has {:?}",
                    t.obs_shape(),
                    first.obs_shape()
                )));
            }
        }
        Ok(Self { trajectories })
    }

    /// The trajectories, in order.
    pub fn trajectories(&self) -> &[Trajectory] {
        &self.trajectories
    }

    /// Number of demonstrations.
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    /// Always false: there is at least one demonstration.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Shape of one observation.
    pub fn obs_shape(&self) -> &[usize] {
        self.trajectories[0].obs_shape()
    }

    /// Length of a flattened observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_shape().iter().product()
    }

    /// Total number of frames over all demonstrations.
    pub fn total_frames(&self) -> usize {
        self.trajectories.iter().map(Trajectory::len).sum()
    }

    /// All frames stacked in demonstration order, `[total_frames, obs_dim]`.
    pub fn stacked_obs(&self) -> Array2<f32> {
        let mut out = Array2::zeros((self.total_frames(), self.obs_dim()));
        let mut row = 0;
        for t in &self.trajectories {
            out.slice_mut(ndarray::s![row..row + t.len(), ..]).assign(&t.obs());
            row += t.len();
        }
        out
    }

    /// Row of frame `t` of demonstration `demo` in [`Demonstrations::stacked_obs`].
    pub fn global_index(&self, demo: usize, t: usize) -> usize {
        self.trajectories[..demo].iter().map(Trajectory::len).sum::<usize>() + t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn rejects_short_and_non_finite() {
        assert!(Trajectory::from_states(array![[1.0f32]]).is_err());
        assert!(Trajectory::from_states(array![[1.0f32], [f32::NAN]]).is_err());
        assert!(Trajectory::from_states(array![[1.0f32], [f32::INFINITY]]).is_err());
        assert!(Trajectory::from_states(array![[1.0f32], [2.0]]).is_ok());
    }

    #[test]
    fn rejects_mixed_shapes_and_empty_sets() {
        let a = Trajectory::from_states(array![[1.0f32], [2.0]]).unwrap();
        let b = Trajectory::from_states(array![[1.0f32, 0.0], [2.0, 0.0]]).unwrap();
        assert!(Demonstrations::new(vec![a.clone(), b]).is_err());
        assert!(Demonstrations::new(vec![]).is_err());
        let d = Demonstrations::new(vec![a.clone(), a]).unwrap();
        assert_eq!(d.total_frames(), 4);
        assert_eq!(d.global_index(1, 1), 3);
        assert_eq!(d.stacked_obs()[[3, 0]], 2.0);
    }

    #[test]
    fn per_step_lengths_are_checked() {
        let a = Trajectory::from_states(array![[1.0f32], [2.0], [3.0]]).unwrap();
        assert!(a.clone().with_rewards(array![1.0, 2.0]).is_ok());
        assert!(a.clone().with_rewards(array![1.0]).is_err());
        assert!(a.with_poses(array![[0.0], [1.0]]).is_err());
    }
}
