//! Temporal comparisons: the supervision signal of probabilistic temporal ranking.
//!
//! Paper, section "Reward inference using temporal observation ranking": pairs of frames
//! `(t1, t2)` are drawn from one demonstration and labelled `g = 1` when `t2 ≥ t1` — later frames
//! are assumed better. A [`Comparison`] always reads "is frame `t2` preferred to frame `t1`?".

use std::path::Path;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::{Demonstrations, Error, Result};

/// One labelled comparison inside demonstration `demo`: `g` is true when frame `t2` is preferred
/// to frame `t1` (likelihood `Bernoulli(sigmoid(r_t2 − r_t1))`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Comparison {
    /// Demonstration index.
    pub demo: usize,
    /// First frame.
    pub t1: usize,
    /// Second frame.
    pub t2: usize,
    /// True when `t2` is preferred.
    pub g: bool,
}

/// A comparison between two rows of one flat table — frames numbered across all
/// demonstrations, or unique states — as the learners' objectives consume it: `g` is true when
/// row `second` is preferred to row `first`. [`Comparison`] is what users give (demonstration
/// and frame indices); this is the same comparison once the frames are laid out in one table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RowComparison {
    /// Row of the first frame (or state).
    pub first: usize,
    /// Row of the second.
    pub second: usize,
    /// True when `second` is preferred.
    pub g: bool,
}

impl RowComparison {
    /// `+1` when `second` is preferred, `−1` otherwise: the comparison's reward difference is
    /// `sign · (r_second − r_first)`.
    #[inline]
    pub fn sign(self) -> f64 {
        if self.g { 1.0 } else { -1.0 }
    }

    /// The label as a float, `1` when `second` is preferred.
    #[inline]
    pub fn label(self) -> f32 {
        if self.g { 1.0 } else { 0.0 }
    }
}

/// A list of comparisons, checked against the demonstrations they refer to.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Comparisons(Vec<Comparison>);

impl Comparisons {
    /// Wraps `list` after checking that every frame it names exists in `demos`.
    pub fn new(list: Vec<Comparison>, demos: &Demonstrations) -> Result<Self> {
        Self::checked(list, demos, |i| format!("comparison {i}"))
    }

    /// [`Comparisons::new`] with each comparison named by `name` (its index in `list`).
    fn checked(list: Vec<Comparison>, demos: &Demonstrations, name: impl Fn(usize) -> String) -> Result<Self> {
        if list.is_empty() {
            return Err(Error::InvalidData("no comparisons were given".into()));
        }
        for (i, c) in list.iter().enumerate() {
            let Some(traj) = demos.trajectories().get(c.demo) else {
                return Err(Error::InvalidData(format!(
                    "{} names demonstration {} but there are only {} (numbered from 0)",
                    name(i),
                    c.demo,
                    demos.len()
                )));
            };
            let t = traj.len();
            if c.t1 >= t || c.t2 >= t {
                return Err(Error::InvalidData(format!(
                    "{} names frames ({}, {}) of demonstration {} which has {t} frames (numbered from 0)",
                    name(i),
                    c.t1,
                    c.t2,
                    c.demo
                )));
            }
        }
        Ok(Self(list))
    }

    /// Reads a `demo,t1,t2,g` CSV (header required; `g` is 0 or 1, 1 when `t2` is preferred).
    pub fn read_csv(path: &Path, demos: &Demonstrations) -> Result<Self> {
        let mut reader =
            csv::ReaderBuilder::new().trim(csv::Trim::All).from_path(path).map_err(|e| csv_error(path, e))?;
        let headers = reader.headers().map_err(|e| csv_error(path, e))?.clone();
        let want = ["demo", "t1", "t2", "g"];
        let mut cols = [0usize; 4];
        for (k, name) in want.iter().enumerate() {
            cols[k] = headers
                .iter()
                .position(|h| h == *name)
                .ok_or_else(|| Error::format(path, format!("missing column `{name}` (expected demo,t1,t2,g)")))?;
        }
        let mut list = Vec::new();
        for (row, rec) in reader.records().enumerate() {
            let rec = rec.map_err(|e| csv_error(path, e))?;
            let field = |k: usize| -> Result<usize> {
                let text = rec.get(cols[k]).unwrap_or("");
                text.parse::<usize>().map_err(|_| {
                    Error::format(
                        path,
                        format!(
                            "row {}: `{}` = `{}` is not a non-negative integer",
                            row + 2,
                            want[k],
                            crate::error::quote(text)
                        ),
                    )
                })
            };
            let g = field(3)?;
            if g > 1 {
                return Err(Error::format(path, format!("row {}: g must be 0 or 1, got {g}", row + 2)));
            }
            list.push(Comparison { demo: field(0)?, t1: field(1)?, t2: field(2)?, g: g == 1 });
        }
        // Named by CSV line, as the parse errors above are (the header is line 1).
        Self::checked(list, demos, |i| format!("row {}", i + 2)).map_err(|e| e.in_file(path))
    }

    /// Number of comparisons.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Iterates over the comparisons.
    pub fn iter(&self) -> std::slice::Iter<'_, Comparison> {
        self.0.iter()
    }

    /// The comparisons as a slice.
    pub fn as_slice(&self) -> &[Comparison] {
        &self.0
    }
}

pub(crate) fn csv_error(path: &Path, e: csv::Error) -> Error {
    match e.kind() {
        csv::ErrorKind::Io(_) => match e.into_kind() {
            csv::ErrorKind::Io(io) => Error::io(path, io),
            _ => Error::format(path, "unreadable CSV"),
        },
        csv::ErrorKind::UnequalLengths { pos, expected_len, len } => Error::format(
            path,
            format!(
                "ragged CSV: line {} has {len} fields but the header has {expected_len}",
                pos.as_ref().map_or(0, |p| p.line())
            ),
        ),
        _ => Error::format(path, format!("unreadable CSV: {e}")),
    }
}

/// How a comparison's two frames are drawn.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PairScheme {
    /// Two frames of one demonstration uniformly among the pairs the gap and tie policy admit,
    /// demonstrations given their share of `count` (`balanced`).
    #[default]
    Uniform,
    /// The PTR authors' control-task trainer (the PTR_RL code behind the paper's Table 3): for
    /// each comparison a demonstration uniformly at random (with replacement), then
    /// `t1 ~ U[0, T − 3]` and `t2 ~ U[t1, T − 2]` over its `T` frames — ties possible, the last
    /// frame (an episode's final observation) never drawn, pairs near the start more likely
    /// than under `uniform`. `min_gap`, `allow_ties` and `balanced` do not apply and must keep
    /// their defaults.
    Forward,
}

/// Draws temporal comparisons from demonstrations, seeded.
///
/// With the default [`PairScheme::Uniform`] each comparison picks two frames of one
/// demonstration uniformly at random, subject to the gap and tie policy, and orders them so
/// `t1 ≤ t2` with label `g = 1` (paper eq. for `g`); [`PairScheme::Forward`] is the authors'
/// control-task draw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PairSampler {
    /// How the two frames are drawn.
    pub scheme: PairScheme,
    /// Total number of comparisons; `None` draws 10 per frame (the paper's ultrasound set used
    /// ~50 000 pairs for ~5 000 images). `pairs` in model folders written before the rename.
    #[serde(alias = "pairs")]
    pub count: Option<usize>,
    /// Smallest allowed `t2 − t1`. With `allow_ties = false` it is at least 1.
    pub min_gap: usize,
    /// Allow `t1 = t2` (labelled 1, as the paper's `t2 ≥ t1` rule reads).
    pub allow_ties: bool,
    /// Also emit the swapped pair `(t2, t1)` labelled 0, so both classes appear.
    pub swapped: bool,
    /// Give every demonstration the same number of comparisons (otherwise proportional to the
    /// number of frames).
    pub balanced: bool,
}

impl Default for PairSampler {
    fn default() -> Self {
        Self { scheme: PairScheme::Uniform, count: None, min_gap: 1, allow_ties: false, swapped: false, balanced: true }
    }
}

impl PairSampler {
    /// Checks the settings against `demos`.
    pub fn validate(&self, demos: &Demonstrations) -> Result<()> {
        self.validate_lengths(&lengths_of(demos))
    }

    /// Checks the settings against demonstrations of these lengths.
    pub fn validate_lengths(&self, lengths: &[usize]) -> Result<()> {
        if self.count == Some(0) {
            return Err(Error::InvalidConfig("the number of pairs must be at least 1".into()));
        }
        if lengths.is_empty() {
            return Err(Error::InvalidData("no demonstrations to draw comparisons from".into()));
        }
        if self.scheme == PairScheme::Forward {
            let d = PairSampler::default();
            if self.min_gap != d.min_gap || self.allow_ties != d.allow_ties || self.balanced != d.balanced {
                return Err(Error::InvalidConfig(
                    "[pairs] min_gap, allow_ties and balanced do not apply to scheme = \"forward\" (it draws t2 ≥ t1, ties included, from a random demonstration); leave them out"
                        .into(),
                ));
            }
            if let Some((i, t)) = lengths.iter().enumerate().find(|(_, t)| **t < 3) {
                return Err(Error::InvalidData(format!(
                    "scheme = \"forward\" needs at least 3 frames per demonstration; demonstration {i} has {t}"
                )));
            }
        } else {
            let gap = self.effective_gap();
            for (i, &t) in lengths.iter().enumerate() {
                if gap >= t {
                    return Err(Error::InvalidConfig(format!(
                        "minimum gap {gap} cannot be met in demonstration {i}, which has {t} frames"
                    )));
                }
            }
        }
        let Some(frames) = lengths.iter().try_fold(0usize, |acc, &t| acc.checked_add(t)) else {
            return Err(Error::InvalidData("the demonstrations' lengths sum past the largest integer".into()));
        };
        let total = match self.count {
            Some(c) => Some(c),
            None => frames.checked_mul(10),
        };
        let limit = max_comparisons();
        match total {
            Some(total) if total.saturating_mul(1 + usize::from(self.swapped)) <= limit => Ok(()),
            _ => Err(Error::InvalidConfig(format!(
                "{} comparisons asked for; at most {limit} fit the memory bound (PTRANK_MAX_COMPARISONS overrides it)",
                total.map_or_else(|| "more than usize::MAX".to_string(), |t| t.to_string())
            ))),
        }
    }

    fn effective_gap(&self) -> usize {
        if self.allow_ties { self.min_gap } else { self.min_gap.max(1) }
    }

    /// Number of base comparisons per demonstration (before swapping).
    fn counts(&self, lengths: &[usize]) -> Vec<usize> {
        let frames: usize = lengths.iter().sum();
        let total = self.count.unwrap_or(10 * frames);
        let n = lengths.len();
        if self.balanced {
            (0..n).map(|i| total / n + usize::from(i < total % n)).collect()
        } else {
            // Largest-remainder apportionment by number of frames.
            let quotas: Vec<f64> = lengths.iter().map(|&t| total as f64 * t as f64 / frames as f64).collect();
            let mut counts: Vec<usize> = quotas.iter().map(|q| q.floor() as usize).collect();
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| {
                let fa = quotas[a] - quotas[a].floor();
                let fb = quotas[b] - quotas[b].floor();
                fb.total_cmp(&fa).then(a.cmp(&b))
            });
            // Floors never sum past the total; saturating in case rounding says otherwise.
            let missing = total.saturating_sub(counts.iter().sum::<usize>());
            for &i in order.iter().take(missing) {
                counts[i] += 1;
            }
            counts
        }
    }

    /// Samples comparisons from `demos`.
    pub fn sample(&self, demos: &Demonstrations, rng: &mut dyn Rng) -> Result<Comparisons> {
        let list = self.sample_lengths(&lengths_of(demos), rng)?;
        Comparisons::new(list, demos)
    }

    /// Samples comparisons from demonstrations of these lengths (the draws [`PairSampler::sample`]
    /// makes from demonstrations of the same lengths, without needing their frames).
    pub fn sample_lengths(&self, lengths: &[usize], rng: &mut dyn Rng) -> Result<Vec<Comparison>> {
        self.validate_lengths(lengths)?;
        if self.scheme == PairScheme::Forward {
            return Ok(self.sample_forward(lengths, rng));
        }
        let gap = self.effective_gap();
        let mut list = Vec::new();
        for (demo, (&t, count)) in lengths.iter().zip(self.counts(lengths)).enumerate() {
            for _ in 0..count {
                // Draw the gap's complement directly: t2 − t1 ≥ gap means t1 ∈ [0, t − gap) and
                // t2 ∈ [t1 + gap, t). Sampling an unordered pair uniformly among admissible ones:
                // rejection on the ordered pair keeps it uniform and terminates fast since
                // gap < t.
                let (t1, t2) = loop {
                    let a = rng.random_range(0..t);
                    let b = rng.random_range(0..t);
                    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
                    if hi - lo >= gap {
                        break (lo, hi);
                    }
                };
                list.push(Comparison { demo, t1, t2, g: true });
                if self.swapped {
                    list.push(Comparison { demo, t1: t2, t2: t1, g: false });
                }
            }
        }
        Ok(list)
    }
}

impl PairSampler {
    /// [`PairScheme::Forward`]'s draws (settings checked).
    fn sample_forward(&self, lengths: &[usize], rng: &mut dyn Rng) -> Vec<Comparison> {
        let frames: usize = lengths.iter().sum();
        let total = self.count.unwrap_or(10 * frames);
        let mut list = Vec::with_capacity(total * (1 + usize::from(self.swapped)));
        for _ in 0..total {
            let demo = rng.random_range(0..lengths.len());
            let t = lengths[demo];
            let t1 = rng.random_range(0..t - 2);
            let t2 = rng.random_range(t1..t - 1);
            list.push(Comparison { demo, t1, t2, g: true });
            if self.swapped {
                list.push(Comparison { demo, t1: t2, t2: t1, g: false });
            }
        }
        list
    }
}

fn lengths_of(demos: &Demonstrations) -> Vec<usize> {
    demos.trajectories().iter().map(|t| t.len()).collect()
}

/// Most comparisons one sampler draws: `PTRANK_MAX_COMPARISONS`, or 10⁸ (3.2 GB of comparisons,
/// ten per frame for ten million frames), so a typo cannot grow a list until the allocator aborts.
pub fn max_comparisons() -> usize {
    std::env::var("PTRANK_MAX_COMPARISONS").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(100_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Trajectory, rng_from_seed};
    use ndarray::Array2;

    fn demos(lengths: &[usize]) -> Demonstrations {
        let trajs = lengths
            .iter()
            .map(|&t| Trajectory::from_states(Array2::from_shape_fn((t, 1), |(i, _)| i as f32)).unwrap())
            .collect();
        Demonstrations::new(trajs).unwrap()
    }

    #[test]
    fn labels_follow_time_and_gap_holds() {
        let d = demos(&[20, 5]);
        let s = PairSampler { count: Some(400), min_gap: 3, ..Default::default() };
        let c = s.sample(&d, &mut rng_from_seed(1)).unwrap();
        assert_eq!(c.len(), 400);
        assert!(c.iter().all(|c| c.g && c.t2 >= c.t1 + 3));
        // Balanced: 200 per demonstration even though lengths differ.
        assert_eq!(c.iter().filter(|c| c.demo == 1).count(), 200);
    }

    #[test]
    fn absurd_pair_counts_are_refused_before_drawing() {
        let d = demos(&[10]);
        let s = PairSampler { count: Some(usize::MAX / 2), ..Default::default() };
        let e = s.sample(&d, &mut rng_from_seed(1)).unwrap_err().to_string();
        assert!(e.contains("comparisons asked for") && e.contains("PTRANK_MAX_COMPARISONS"), "{e}");
        // Lengths alone give the same draws as the demonstrations.
        let s = PairSampler { count: Some(30), swapped: true, ..Default::default() };
        let a = s.sample(&demos(&[7, 12]), &mut rng_from_seed(4)).unwrap();
        let b = s.sample_lengths(&[7, 12], &mut rng_from_seed(4)).unwrap();
        assert_eq!(a.as_slice(), &b[..]);
        assert!(s.sample_lengths(&[], &mut rng_from_seed(4)).is_err());
        // Lengths whose sum overflows are refused, not wrapped into huge apportioned counts.
        let s = PairSampler { count: Some(10), balanced: false, ..Default::default() };
        let e = s.sample_lengths(&[usize::MAX / 2 + 1, usize::MAX / 2 + 1, 5], &mut rng_from_seed(4)).unwrap_err();
        assert!(e.to_string().contains("sum past"), "{e}");
    }

    #[test]
    fn swapped_pairs_are_labelled_zero() {
        let d = demos(&[10]);
        let s = PairSampler { count: Some(50), swapped: true, ..Default::default() };
        let c = s.sample(&d, &mut rng_from_seed(2)).unwrap();
        assert_eq!(c.len(), 100);
        for w in c.as_slice().chunks(2) {
            assert!(w[0].g && !w[1].g && w[0].t1 == w[1].t2 && w[0].t2 == w[1].t1);
        }
    }

    #[test]
    fn ties_only_when_allowed() {
        let d = demos(&[3]);
        let no_ties = PairSampler { count: Some(300), min_gap: 0, ..Default::default() };
        assert!(no_ties.sample(&d, &mut rng_from_seed(3)).unwrap().iter().all(|c| c.t1 < c.t2));
        let ties = PairSampler { count: Some(300), min_gap: 0, allow_ties: true, ..Default::default() };
        assert!(ties.sample(&d, &mut rng_from_seed(3)).unwrap().iter().any(|c| c.t1 == c.t2));
    }

    #[test]
    fn proportional_counts_sum_to_total_and_follow_length() {
        let d = demos(&[30, 10]);
        let s = PairSampler { count: Some(101), balanced: false, ..Default::default() };
        let c = s.sample(&d, &mut rng_from_seed(4)).unwrap();
        assert_eq!(c.len(), 101);
        assert_eq!(c.iter().filter(|c| c.demo == 0).count(), 76);
    }

    #[test]
    fn same_seed_same_pairs_and_bad_settings_refused() {
        let d = demos(&[15, 15]);
        let s = PairSampler::default();
        assert_eq!(s.sample(&d, &mut rng_from_seed(5)).unwrap(), s.sample(&d, &mut rng_from_seed(5)).unwrap());
        assert_ne!(s.sample(&d, &mut rng_from_seed(5)).unwrap(), s.sample(&d, &mut rng_from_seed(6)).unwrap());
        assert!(PairSampler { count: Some(0), ..Default::default() }.validate(&d).is_err());
        assert!(PairSampler { min_gap: 15, ..Default::default() }.validate(&d).is_err());
    }

    #[test]
    fn forward_scheme_draws_the_authors_pairs() {
        let d = demos(&[6, 4]);
        let s = PairSampler { scheme: PairScheme::Forward, count: Some(4000), ..Default::default() };
        let c = s.sample(&d, &mut rng_from_seed(7)).unwrap();
        assert_eq!(c.len(), 4000);
        // t1 ∈ [0, T − 3], t2 ∈ [t1, T − 2]: ties happen, the last frame never appears.
        assert!(c.iter().all(|c| c.g && c.t1 <= c.t2 && c.t1 + 3 <= d.trajectories()[c.demo].len()));
        assert!(c.iter().all(|c| c.t2 + 2 <= d.trajectories()[c.demo].len()));
        assert!(c.iter().any(|c| c.t1 == c.t2));
        // Demonstrations drawn uniformly whatever their length; (t1, t2) = (0, 0) has
        // probability 1/(T−2) · 1/(T−1) = 1/20 in the 6-frame one.
        let first = c.iter().filter(|c| c.demo == 0).count();
        assert!((1800..2200).contains(&first), "{first}");
        let zero = c.iter().filter(|c| c.demo == 0 && c.t1 == 0 && c.t2 == 0).count() as f64 / first as f64;
        assert!((zero - 0.05).abs() < 0.02, "{zero}");
        // Settings it does not use are refused, and too-short demonstrations named.
        let bad = PairSampler { allow_ties: true, ..s.clone() };
        assert!(bad.validate(&d).unwrap_err().to_string().contains("do not apply"));
        let e = s.validate(&demos(&[5, 2])).unwrap_err().to_string();
        assert!(e.contains("demonstration 1 has 2"), "{e}");
        // Config spelling.
        let t: PairSampler = serde_json::from_str(r#"{"scheme": "forward", "count": 5}"#).unwrap();
        assert_eq!(t.scheme, PairScheme::Forward);
    }

    #[test]
    fn comparisons_outside_demos_are_refused() {
        let d = demos(&[4]);
        let bad = vec![Comparison { demo: 0, t1: 1, t2: 4, g: true }];
        assert!(Comparisons::new(bad, &d).is_err());
        let bad = vec![Comparison { demo: 1, t1: 1, t2: 2, g: true }];
        assert!(Comparisons::new(bad, &d).is_err());
    }
}
