//! Ratings from pairwise comparisons: the Bayesian pairwise ranking model the paper uses to turn
//! about 5000 human image comparisons into image ratings ("Reward inference evaluation"; Burke et
//! al. 2017, *Rapid probabilistic interest learning from domain-specific pairwise image
//! comparisons*), against which reward models are scored by Kendall τ and Spearman ρ.
//!
//! # Model
//! Every item `i` has a latent score `s_i ~ N(μ_i, σ_i²)`, a priori `N(0, 1)`. An annotator who
//! compares `a` with `b` perceives each with Gaussian noise of scale `β` and prefers the larger,
//! so `P(a preferred) = Φ((s_a − s_b) / (√2 β))` — a Thurstone case-V / TrueSkill likelihood.
//! Default `β = 0.5`: one prior standard deviation of score difference wins about 84 % of the
//! time (`Φ(1/√0.5)`), loose enough for the disagreements human annotators have.
//!
//! # Inference
//! Assumed-density filtering, as in TrueSkill (Herbrich et al. 2007): after winner `w` beat
//! loser `l`, with `c² = 2β² + σ_w² + σ_l²`, `t = (μ_w − μ_l)/c`, `v = φ(t)/Φ(t)` and
//! `w = v (v + t)`,
//! `μ_w += σ_w²/c · v`, `μ_l −= σ_l²/c · v`, `σ_w² *= 1 − σ_w²/c² · w`, `σ_l² *= 1 − σ_l²/c² · w`
//! ([`RatingModel::update`]). ADF depends on the order of the comparisons, so
//! [`RatingConfig::fit`] makes `passes` sweeps in a fresh seeded shuffle each: the first is
//! plain ADF, the later ones are expectation propagation (Minka 2001) — each comparison's earlier
//! contribution is divided out of both items before it is applied again, so repeating a sweep
//! refines the fit instead of counting the same evidence twice (the standard deviations stay
//! honest).
//!
//! # Ratings
//! [`RatingModel::normalised`] maps the means min–max onto `[0, 1]` over the rated items (the
//! scale on which the paper reports image ratings such as `0.254 ± 0.079`); the CSV written by
//! [`write_ratings_csv`] holds `image,rating_mean,rating_sd,rating,rank` with `rating` that
//! normalised mean and rank 1 the best image.
//!
//! ```
//! use ptrank_core::rng_from_seed;
//! use ptrank_learn::rating::{Preference, RatingConfig, Winner};
//!
//! let said = |a: &str, b: &str| Preference { a: a.into(), b: b.into(), winner: Winner::A };
//! let comparisons = [said("sharp", "blurry"), said("sharp", "dark"), said("dark", "blurry")];
//! let model = RatingConfig::default().fit(&comparisons, &mut rng_from_seed(0)).unwrap();
//! let best = model.ratings().into_iter().find(|r| r.rank == 1).unwrap();
//! assert_eq!(best.id, "sharp");
//! ```

mod csv;
mod normal;

use std::collections::HashMap;

use ptrank_core::{Error, Result};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

pub use csv::{read_preferences_csv, read_ratings_csv, write_preferences_csv, write_ratings_csv};
pub use normal::{normal_cdf, normal_pdf, truncation_v, truncation_w};

/// Which side of a comparison was preferred.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Winner {
    /// The first item.
    A,
    /// The second item.
    B,
}

/// One pairwise judgement between two items named by id (e.g. image file names).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Preference {
    /// The first item.
    pub a: String,
    /// The second item.
    pub b: String,
    /// Which one was preferred.
    pub winner: Winner,
}

/// Settings of the rating model; `Default` as documented in the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RatingConfig {
    /// Prior mean of every score.
    pub prior_mean: f64,
    /// Prior standard deviation of every score.
    pub prior_sd: f64,
    /// Per-item perception noise `β` of an annotator.
    pub beta: f64,
    /// Sweeps over the comparisons: 1 is ADF, more refine it by EP.
    pub passes: usize,
    /// Shuffle the comparisons (seeded) before every sweep; without it the first sweep is in
    /// the given order, as an online rater would see them.
    pub shuffle: bool,
}

impl Default for RatingConfig {
    fn default() -> Self {
        Self { prior_mean: 0.0, prior_sd: 1.0, beta: 0.5, passes: 3, shuffle: true }
    }
}

/// One item's rating.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rating {
    /// The item's id.
    pub id: String,
    /// Posterior mean score.
    pub mean: f64,
    /// Posterior standard deviation of the score.
    pub sd: f64,
    /// The mean mapped min–max onto `[0, 1]` over the rated items.
    pub normalised: f64,
    /// 1 for the highest mean; ties keep the items' order.
    pub rank: usize,
}

impl RatingConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if !self.prior_mean.is_finite() {
            return Err(Error::InvalidConfig("prior_mean must be finite".into()));
        }
        if !(self.prior_sd > 0.0 && self.prior_sd.is_finite()) {
            return Err(Error::InvalidConfig(format!("prior_sd = {} must be positive", self.prior_sd)));
        }
        if !(self.beta > 0.0 && self.beta.is_finite()) {
            return Err(Error::InvalidConfig(format!("beta = {} must be positive", self.beta)));
        }
        if self.passes == 0 {
            return Err(Error::InvalidConfig("passes must be at least 1".into()));
        }
        Ok(())
    }

    /// Rates the items named in `comparisons` (in order of first appearance).
    pub fn fit(&self, comparisons: &[Preference], rng: &mut dyn Rng) -> Result<RatingModel> {
        self.validate()?;
        let mut ids = Vec::new();
        let mut index = HashMap::new();
        let mut intern = |id: &str| {
            *index.entry(id.to_owned()).or_insert_with(|| {
                ids.push(id.to_owned());
                ids.len() - 1
            })
        };
        let indexed: Vec<(usize, usize, bool)> =
            comparisons.iter().map(|p| (intern(&p.a), intern(&p.b), p.winner == Winner::A)).collect();
        let mut model = RatingModel::new(ids, self)?;
        model.fit_sweeps(&indexed, self, rng)?;
        Ok(model)
    }

    /// Rates items `0..n_items` (ids `"0"`, `"1"`, …) from `(a, b, a_preferred)` triples such as
    /// [`simulate_comparisons`] makes; items never compared keep the prior.
    pub fn fit_indices(
        &self,
        n_items: usize,
        comparisons: &[(usize, usize, bool)],
        rng: &mut dyn Rng,
    ) -> Result<RatingModel> {
        self.validate()?;
        let mut model = RatingModel::new((0..n_items).map(|i| i.to_string()).collect(), self)?;
        model.fit_sweeps(comparisons, self, rng)?;
        Ok(model)
    }
}

/// Gaussian scores of rated items (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct RatingModel {
    ids: Vec<String>,
    index: HashMap<String, usize>,
    mean: Vec<f64>,
    var: Vec<f64>,
    prior: (f64, f64),
    beta: f64,
}

impl RatingModel {
    /// Items `ids` at the prior of `config`. Ids must be distinct.
    pub fn new(ids: Vec<String>, config: &RatingConfig) -> Result<Self> {
        config.validate()?;
        let mut index = HashMap::with_capacity(ids.len());
        for (i, id) in ids.iter().enumerate() {
            if index.insert(id.clone(), i).is_some() {
                return Err(Error::InvalidData(format!("item id `{id}` appears twice")));
            }
        }
        let prior = (config.prior_mean, config.prior_sd * config.prior_sd);
        Ok(Self { mean: vec![prior.0; ids.len()], var: vec![prior.1; ids.len()], ids, index, prior, beta: config.beta })
    }

    /// Rates the items named in `comparisons`; the same as [`RatingConfig::fit`].
    pub fn fit(comparisons: &[Preference], config: &RatingConfig, rng: &mut dyn Rng) -> Result<Self> {
        config.fit(comparisons, rng)
    }

    /// Rates items `0..n_items` from `(a, b, a_preferred)` triples; the same as
    /// [`RatingConfig::fit_indices`].
    pub fn fit_indices(
        n_items: usize,
        comparisons: &[(usize, usize, bool)],
        config: &RatingConfig,
        rng: &mut dyn Rng,
    ) -> Result<Self> {
        config.fit_indices(n_items, comparisons, rng)
    }

    /// Number of items.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether there are no items.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Item ids, in index order.
    pub fn ids(&self) -> &[String] {
        &self.ids
    }

    /// The index of item `id`.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.index.get(id).copied()
    }

    /// Posterior means, in index order.
    pub fn means(&self) -> &[f64] {
        &self.mean
    }

    /// Posterior standard deviations, in index order.
    pub fn sds(&self) -> Vec<f64> {
        self.var.iter().map(|v| v.sqrt()).collect()
    }

    /// One ADF update after item `winner` was preferred to item `loser` (module docs).
    pub fn update(&mut self, winner: usize, loser: usize) -> Result<()> {
        self.check_pair(winner, loser)?;
        let ((mw, vw), (ml, vl)) =
            adf_update((self.mean[winner], self.var[winner]), (self.mean[loser], self.var[loser]), self.beta);
        (self.mean[winner], self.var[winner], self.mean[loser], self.var[loser]) = (mw, vw, ml, vl);
        Ok(())
    }

    /// [`update`](Self::update) by id; an id not seen before joins at the prior.
    pub fn record(&mut self, winner: &str, loser: &str) -> Result<()> {
        let (w, l) = (self.intern(winner), self.intern(loser));
        self.update(w, l)
    }

    /// Probability that an annotator prefers item `a` to item `b` under the posterior.
    pub fn preference_probability(&self, a: usize, b: usize) -> Result<f64> {
        self.check_pair(a, b)?;
        let c = (2.0 * self.beta * self.beta + self.var[a] + self.var[b]).sqrt();
        Ok(normal_cdf((self.mean[a] - self.mean[b]) / c))
    }

    /// Means mapped min–max onto `[0, 1]`, in index order; all 0.5 when the means are equal
    /// (nothing tells the items apart).
    pub fn normalised(&self) -> Vec<f64> {
        let lo = self.mean.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.mean.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = hi - lo;
        if span > 0.0 && span.is_finite() {
            self.mean.iter().map(|m| (m - lo) / span).collect()
        } else {
            vec![0.5; self.mean.len()]
        }
    }

    /// Every item's rating, in index order.
    pub fn ratings(&self) -> Vec<Rating> {
        let normalised = self.normalised();
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.sort_by(|&a, &b| self.mean[b].total_cmp(&self.mean[a]));
        let mut rank = vec![0; self.len()];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r + 1;
        }
        (0..self.len())
            .map(|i| Rating {
                id: self.ids[i].clone(),
                mean: self.mean[i],
                sd: self.var[i].sqrt(),
                normalised: normalised[i],
                rank: rank[i],
            })
            .collect()
    }

    fn intern(&mut self, id: &str) -> usize {
        if let Some(&i) = self.index.get(id) {
            return i;
        }
        self.ids.push(id.to_owned());
        self.index.insert(id.to_owned(), self.ids.len() - 1);
        self.mean.push(self.prior.0);
        self.var.push(self.prior.1);
        self.ids.len() - 1
    }

    fn check_pair(&self, a: usize, b: usize) -> Result<()> {
        let n = self.len();
        if a >= n || b >= n {
            return Err(Error::InvalidData(format!("comparison ({a}, {b}) names an item beyond the {n} rated")));
        }
        if a == b {
            return Err(Error::InvalidData(format!("comparison compares item `{}` with itself", self.ids[a])));
        }
        Ok(())
    }

    /// ADF on the first sweep, EP on the rest: each comparison keeps the Gaussian message it
    /// last sent to both items (natural parameters: precision, precision × mean), removed before
    /// the comparison is applied again.
    fn fit_sweeps(
        &mut self,
        comparisons: &[(usize, usize, bool)],
        cfg: &RatingConfig,
        rng: &mut dyn Rng,
    ) -> Result<()> {
        for &(a, b, _) in comparisons {
            self.check_pair(a, b)?;
        }
        let mut messages = vec![[0.0f64; 4]; comparisons.len()];
        let mut order: Vec<usize> = (0..comparisons.len()).collect();
        for _ in 0..cfg.passes {
            if cfg.shuffle {
                shuffle(&mut order, rng);
            }
            for &k in &order {
                let (a, b, a_won) = comparisons[k];
                let (w, l) = if a_won { (a, b) } else { (b, a) };
                let msg = &mut messages[k];
                let cavity_w = divide((self.mean[w], self.var[w]), msg[0], msg[1]);
                let cavity_l = divide((self.mean[l], self.var[l]), msg[2], msg[3]);
                let (new_w, new_l) = adf_update(cavity_w, cavity_l, self.beta);
                let (pw, tw) = message(cavity_w, new_w);
                let (pl, tl) = message(cavity_l, new_l);
                *msg = [pw, tw, pl, tl];
                (self.mean[w], self.var[w]) = multiply(cavity_w, pw, tw);
                (self.mean[l], self.var[l]) = multiply(cavity_l, pl, tl);
            }
        }
        if self.mean.iter().chain(&self.var).any(|v| !v.is_finite()) || self.var.iter().any(|&v| v <= 0.0) {
            return Err(Error::Numerical("the rating model produced a non-finite or non-positive score".into()));
        }
        Ok(())
    }
}

/// The ADF step of the module docs on `(mean, variance)` of winner and loser.
fn adf_update(winner: (f64, f64), loser: (f64, f64), beta: f64) -> ((f64, f64), (f64, f64)) {
    let ((mw, vw), (ml, vl)) = (winner, loser);
    let c2 = 2.0 * beta * beta + vw + vl;
    let c = c2.sqrt();
    let t = (mw - ml) / c;
    let (v, w) = (truncation_v(t), truncation_w(t));
    ((mw + vw / c * v, vw * (1.0 - vw / c2 * w)), (ml - vl / c * v, vl * (1.0 - vl / c2 * w)))
}

/// `N(mean, var)` divided by a Gaussian message of precision `p` and precision-mean `tau`.
fn divide((mean, var): (f64, f64), p: f64, tau: f64) -> (f64, f64) {
    let precision = 1.0 / var - p;
    (((mean / var) - tau) / precision, 1.0 / precision)
}

/// `N(mean, var)` multiplied by a Gaussian message.
fn multiply((mean, var): (f64, f64), p: f64, tau: f64) -> (f64, f64) {
    let precision = 1.0 / var + p;
    (((mean / var) + tau) / precision, 1.0 / precision)
}

/// The message that turns `cavity` into `updated`. Moment matching a truncated Gaussian never
/// widens it, so the precision is non-negative up to rounding, which the clamp removes (keeping
/// every cavity at least as precise as the prior).
fn message(cavity: (f64, f64), updated: (f64, f64)) -> (f64, f64) {
    let p = (1.0 / updated.1 - 1.0 / cavity.1).max(0.0);
    let precision = 1.0 / cavity.1 + p;
    // Keep the updated mean exactly: τ chosen so that (cavity τ + τ_msg)/precision = mean.
    (p, updated.0 * precision - cavity.0 / cavity.1)
}

/// Fisher–Yates with the given RNG.
fn shuffle(v: &mut [usize], rng: &mut dyn Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// Simulated annotators: `n` comparisons of uniformly random distinct pairs `(a, b)` of the
/// items with true `quality`; `a` is preferred with probability `Φ((q_a − q_b) / noise)` (a
/// Thurstone model: each judgement compares the qualities after independent Gaussian noise of
/// variance `noise²/2` per item, so it matches the rating model with `β = noise/√2`). Returns
/// `(a, b, a_preferred)`.
///
/// A `noise` that is not positive (or NaN) is a noiseless annotator, who prefers the better item
/// and flips a fair coin between equals or when a quality is NaN; an infinite one always flips
/// the coin. Fewer than two items give no comparisons.
pub fn simulate_comparisons(quality: &[f64], n: usize, noise: f64, rng: &mut dyn Rng) -> Vec<(usize, usize, bool)> {
    let m = quality.len();
    if m < 2 {
        return Vec::new();
    }
    (0..n)
        .map(|_| {
            let a = rng.random_range(0..m);
            let b = (a + rng.random_range(1..m)) % m;
            let d = quality[a] - quality[b];
            let p = if noise > 0.0 {
                normal_cdf(d / noise)
            } else if d > 0.0 {
                1.0
            } else if d < 0.0 {
                0.0
            } else {
                0.5
            };
            let p = if p.is_nan() { 0.5 } else { p };
            let u: f64 = rng.random();
            (a, b, u < p)
        })
        .collect()
}
