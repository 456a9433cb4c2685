//! GP-PTR end to end: recovery on monotone and exploratory demonstrations, determinism, save/load.

#![allow(clippy::unwrap_used)]

use ndarray::Array2;
use ptrank_core::metrics::spearman_rho;
use ptrank_core::{Demonstrations, RewardLearner, RewardModel, Trajectory, UncertainReward, rng_from_seed};
use ptrank_learn::{GpLtrConfig, GpPtr, GpPtrConfig, SavedModel};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

const GOAL: [f64; 2] = [1.0, 1.0];

fn true_reward(x: f64, y: f64) -> f64 {
    let d2 = (x - GOAL[0]).powi(2) + (y - GOAL[1]).powi(2);
    (-d2 / (2.0 * 0.6f64.powi(2))).exp()
}

/// Demonstrations that wander (reward goes up and down), then head for the goal and stay.
fn exploratory_demos(count: usize, seed: u64) -> Demonstrations {
    let mut rng = rng_from_seed(seed);
    let mut trajs = Vec::new();
    for _ in 0..count {
        let mut p = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
        let mut rows = Vec::new();
        let wander = rng.random_range(15..30);
        for _ in 0..wander {
            rows.push(p);
            for v in &mut p {
                let step: f64 = StandardNormal.sample(&mut rng);
                *v = (*v + 0.35 * step).clamp(-2.0, 2.0);
            }
        }
        let approach = 8;
        let from = p;
        for k in 1..=approach {
            let a = k as f64 / approach as f64;
            rows.push([from[0] + a * (GOAL[0] - from[0]), from[1] + a * (GOAL[1] - from[1])]);
        }
        for _ in 0..6 {
            let jx: f64 = StandardNormal.sample(&mut rng);
            let jy: f64 = StandardNormal.sample(&mut rng);
            rows.push([GOAL[0] + 0.1 * jx, GOAL[1] + 0.1 * jy]);
        }
        let obs = Array2::from_shape_fn((rows.len(), 2), |(t, k)| rows[t][k] as f32);
        trajs.push(Trajectory::from_states(obs).unwrap());
    }
    Demonstrations::new(trajs).unwrap()
}

/// A regular grid over the whole world.
fn grid() -> Array2<f32> {
    let n = 15;
    Array2::from_shape_fn((n * n, 2), |(i, k)| {
        let v = if k == 0 { i / n } else { i % n };
        (-2.0 + 4.0 * v as f64 / (n - 1) as f64) as f32
    })
}

fn agreement(model: &dyn RewardModel, states: &Array2<f32>) -> f64 {
    let pred = model.reward_batch(states.view()).unwrap();
    let truth: Vec<f64> = states.rows().into_iter().map(|r| true_reward(f64::from(r[0]), f64::from(r[1]))).collect();
    spearman_rho(pred.as_slice().unwrap(), &truth).unwrap()
}

fn quick() -> GpPtrConfig {
    let mut cfg = GpPtrConfig::default();
    cfg.pairs.count = Some(600);
    cfg.advi.max_iterations = 2000;
    cfg
}

#[test]
fn monotone_demonstrations_are_ranked_like_the_truth() {
    // States move steadily towards the goal: reward increases along every demonstration.
    let mut rng = rng_from_seed(11);
    let trajs = (0..4)
        .map(|_| {
            let start = [rng.random_range(-2.0..-1.0f64), rng.random_range(-2.0..2.0f64)];
            let obs = Array2::from_shape_fn((20, 2), |(t, k)| {
                let a = t as f64 / 19.0;
                (start[k] + a * (GOAL[k] - start[k])) as f32
            });
            Trajectory::from_states(obs).unwrap()
        })
        .collect();
    let demos = Demonstrations::new(trajs).unwrap();
    let model = quick().fit(&demos, &mut rng_from_seed(1)).unwrap();
    let states = demos.stacked_obs();
    let pred = model.reward_batch(states.view()).unwrap();
    let truth: Vec<f64> = states.rows().into_iter().map(|r| true_reward(f64::from(r[0]), f64::from(r[1]))).collect();
    let rho = spearman_rho(pred.as_slice().unwrap(), &truth).unwrap();
    assert!(rho >= 0.9, "Spearman {rho}");
}

#[test]
fn exploratory_demonstrations_beat_time_index_regression() {
    // Three worlds; held-out states are frames of other exploratory demonstrations there.
    let (mut sum_ptr, mut sum_ltr) = (0.0, 0.0);
    for seed in [21u64, 31, 41] {
        let demos = exploratory_demos(5, seed);
        let states = exploratory_demos(5, seed + 1).stacked_obs();
        let ptr = quick().fit(&demos, &mut rng_from_seed(seed)).unwrap();
        let ltr = GpLtrConfig::default().fit(&demos, &mut rng_from_seed(seed)).unwrap();
        let (a_ptr, a_ltr) = (agreement(&ptr, &states), agreement(&ltr, &states));
        eprintln!("world {seed}: held-out Spearman GP-PTR {a_ptr:.3}, GP-LTR {a_ltr:.3}");
        assert!(a_ptr > a_ltr, "world {seed}: GP-PTR {a_ptr} vs GP-LTR {a_ltr}");
        sum_ptr += a_ptr;
        sum_ltr += a_ltr;
    }
    assert!(sum_ptr / 3.0 > sum_ltr / 3.0 + 0.08, "mean GP-PTR {} vs GP-LTR {}", sum_ptr / 3.0, sum_ltr / 3.0);
}

#[test]
fn same_seed_bit_equal_and_save_load_identical() {
    let demos = exploratory_demos(2, 5);
    let mut cfg = quick();
    cfg.advi.max_iterations = 300;
    let a = cfg.fit(&demos, &mut rng_from_seed(9)).unwrap();
    let b = cfg.fit(&demos, &mut rng_from_seed(9)).unwrap();
    assert_eq!(a.posterior(), b.posterior());
    assert!(a.posterior().is_some());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model");
    SavedModel::from(a.clone()).save(&path, Some(9)).unwrap();
    let loaded = SavedModel::load(&path).unwrap();
    let states = grid();
    let (m1, v1) = a.reward_moments(states.view()).unwrap();
    let (m2, v2) = loaded.reward_moments(states.view()).unwrap();
    assert_eq!(m1, m2);
    assert_eq!(v1, v2);
    // A second save of the same model writes the same bytes.
    let path2 = dir.path().join("model2");
    SavedModel::from(b).save(&path2, Some(9)).unwrap();
    assert_eq!(
        std::fs::read(path.join("weights.safetensors")).unwrap(),
        std::fs::read(path2.join("weights.safetensors")).unwrap()
    );
}

#[test]
fn predictive_variance_grows_away_from_the_data() {
    let demos = exploratory_demos(2, 6);
    let mut cfg = quick();
    cfg.advi.max_iterations = 300;
    let m = cfg.fit(&demos, &mut rng_from_seed(3)).unwrap();
    let near = demos.trajectories()[0].obs().slice(ndarray::s![0..1, ..]).to_owned();
    let far = Array2::from_elem((1, 2), 40.0f32);
    let (_, vn) = m.reward_moments(near.view()).unwrap();
    let (mf, vf) = m.reward_moments(far.view()).unwrap();
    assert!(vf[0] > vn[0]);
    // Far from all data the GP reverts to its prior: mean 0, variance k(x, x) = 1.
    assert!(mf[0].abs() < 1e-6 && (vf[0] - 1.0).abs() < 1e-6);
}

#[test]
fn inducing_points_fit_twenty_thousand_latent_states_at_reduced_iterations() {
    // 20 000 distinct 16-d states on 20 drifting walks: reward should rise along each walk.
    let (n_demos, len, dim) = (20, 1000, 16);
    let mut rng = rng_from_seed(12);
    let drift: Vec<f64> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
    let trajs: Vec<Trajectory> = (0..n_demos)
        .map(|_| {
            let mut p: Vec<f64> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let rows: Vec<Vec<f64>> = (0..len)
                .map(|_| {
                    let row = p.clone();
                    for (v, d) in p.iter_mut().zip(&drift) {
                        let s: f64 = StandardNormal.sample(&mut rng);
                        *v += 0.002 * d + 0.01 * s;
                    }
                    row
                })
                .collect();
            Trajectory::from_states(Array2::from_shape_fn((len, dim), |(t, k)| rows[t][k] as f32)).unwrap()
        })
        .collect();
    let demos = Demonstrations::new(trajs).unwrap();
    let mut cfg = GpPtrConfig::default();
    cfg.pairs.count = Some(40_000);
    cfg.inducing.points = 64;
    cfg.inducing.batch = 128;
    cfg.inducing.max_iterations = 300;
    let model = cfg.fit(&demos, &mut rng_from_seed(1)).unwrap();
    let r = model.report();
    assert_eq!(r.unique_states, 20_000);
    assert_eq!(r.inducing_points, Some(64), "above 2000 states the fit switches to inducing points");
    assert!(model.posterior().is_none() && model.inducing_posterior().is_some());
    let first = demos.trajectories()[0].obs();
    let (mean, var) = model.reward_moments(first).unwrap();
    assert!(var.iter().all(|v| v.is_finite() && *v >= 0.0));
    let t: Vec<f64> = (0..len).map(|i| i as f64).collect();
    let rho = spearman_rho(mean.as_slice().unwrap(), &t).unwrap();
    assert!(rho > 0.8, "reward vs time along a walk: Spearman {rho}");
}

#[test]
fn inducing_point_model_saves_and_loads_with_identical_predictions() {
    let demos = exploratory_demos(4, 3);
    let mut cfg = GpPtrConfig { inference: ptrank_learn::gp_ptr::Inference::Inducing, ..GpPtrConfig::default() };
    cfg.inducing.points = 16;
    cfg.inducing.max_iterations = 300;
    let model = cfg.fit(&demos, &mut rng_from_seed(2)).unwrap();
    let again = cfg.fit(&demos, &mut rng_from_seed(2)).unwrap();
    assert_eq!(model.inducing_posterior(), again.inducing_posterior(), "same seed, same posterior");
    let dir = tempfile::tempdir().unwrap();
    SavedModel::from(model.clone()).save(dir.path(), Some(2)).unwrap();
    let loaded = SavedModel::load(dir.path()).unwrap();
    let x = demos.stacked_obs();
    assert_eq!(model.reward_moments(x.view()).unwrap(), loaded.reward_moments(x.view()).unwrap());

    // The per-state offsets travel with the model; a folder written before they existed (no
    // `states`, `offset_mean`, `offset_sd`) still loads, with the same predictions.
    let (manifest, mut store) = model.to_files(Some(2)).unwrap();
    let back = GpPtr::from_files(&manifest, store.clone(), dir.path()).unwrap();
    let offsets = &model.inducing_posterior().unwrap().offsets;
    assert_eq!(offsets.states.nrows(), model.report().unique_states);
    assert!(offsets.mean.iter().any(|e| *e != 0.0), "the fit moved the offsets");
    assert_eq!(&back.inducing_posterior().unwrap().offsets, offsets);
    assert!(model.config().inducing.offset_coupling && offsets.coupling.len() == offsets.states.nrows());
    for name in ["states", "offset_mean", "offset_sd", "offset_coupling"] {
        assert!(store.remove(name).is_some(), "{name} is saved");
    }
    // Older manifests have no `offset_coupling` key either.
    let mut manifest = manifest;
    manifest.config["inducing"].as_object_mut().unwrap().remove("offset_coupling").unwrap();
    let old = GpPtr::from_files(&manifest, store, dir.path()).unwrap();
    assert_eq!(old.inducing_posterior().unwrap().offsets.states.nrows(), 0);
    assert!(!old.config().inducing.offset_coupling, "an uncoupled posterior records offset_coupling = false");
    assert_eq!(old.reward_moments(x.view()).unwrap(), model.reward_moments(x.view()).unwrap());
}

#[test]
fn collapsed_inducing_fit_ranks_saves_and_loads_and_refuses_the_stochastic_settings() {
    use ptrank_gp::ptr::InducingMethod;
    let demos = exploratory_demos(4, 3);
    let mut cfg = GpPtrConfig { inference: ptrank_learn::gp_ptr::Inference::Inducing, ..GpPtrConfig::default() };
    cfg.inducing.points = 16;
    cfg.inducing.method = InducingMethod::Collapsed;
    let model = cfg.fit(&demos, &mut rng_from_seed(2)).unwrap();
    // Ranks the grid like the truth, as the dense fit does on the same demonstrations (0.67).
    let dense = GpPtrConfig::default().fit(&demos, &mut rng_from_seed(2)).unwrap();
    let (a, d) = (agreement(&model, &grid()), agreement(&dense, &grid()));
    assert!(a > 0.6 && (a - d).abs() < 0.1, "rank agreement {a}, dense {d}");
    let dir = tempfile::tempdir().unwrap();
    SavedModel::from(model.clone()).save(dir.path(), Some(2)).unwrap();
    let loaded = SavedModel::load(dir.path()).unwrap();
    let x = demos.stacked_obs();
    assert_eq!(model.reward_moments(x.view()).unwrap(), loaded.reward_moments(x.view()).unwrap());
    let (manifest, store) = model.to_files(Some(2)).unwrap();
    let back = GpPtr::from_files(&manifest, store.clone(), dir.path()).unwrap();
    assert_eq!(back.config(), model.config(), "the folder records the collapsed method and its settings unchanged");
    assert!(back.config().inducing.warm_start);
    // A folder written before the warm start existed records the cold start it was fitted with.
    let mut old = manifest.clone();
    old.config["inducing"].as_object_mut().unwrap().remove("warm_start").unwrap();
    let old = GpPtr::from_files(&old, store, dir.path()).unwrap();
    assert!(!old.config().inducing.warm_start);
    assert_eq!(old.reward_moments(x.view()).unwrap(), model.reward_moments(x.view()).unwrap());
    assert_eq!(
        back.inducing_posterior(),
        model
            .inducing_posterior()
            .map(|q| {
                let mut q = q.clone();
                q.full_elbo_trace.clear();
                q
            })
            .as_ref()
    );
    // Settings only the stochastic fit reads are refused, not ignored.
    for (name, bad) in [
        (
            "batch",
            GpPtrConfig {
                inducing: ptrank_gp::ptr::InducingConfig { batch: 64, ..cfg.inducing.clone() },
                ..cfg.clone()
            },
        ),
        (
            "local_step",
            GpPtrConfig {
                inducing: ptrank_gp::ptr::InducingConfig {
                    local_step: false,
                    offset_coupling: false,
                    ..cfg.inducing.clone()
                },
                ..cfg.clone()
            },
        ),
    ] {
        let err = bad.fit(&demos, &mut rng_from_seed(2)).unwrap_err().to_string();
        assert!(err.contains(name) && err.contains("collapsed"), "{err}");
    }
}

#[test]
fn auto_picks_dense_by_memory_and_projected_time() {
    use ptrank_gp::ptr::AdviConfig;
    use ptrank_learn::gp_ptr::AutoRule;
    let advi = AdviConfig::default();
    let rule = AutoRule::default();
    // The reference machine's cost model: 0.21 GiB and 4.8 min at N = 2000.
    let (gib, minutes) = AutoRule::dense_cost(2000, &advi);
    assert!((gib - 0.2086).abs() < 1e-3 && (minutes - 4.8).abs() < 1e-9, "{gib} GiB, {minutes} min");
    // N = 3000 (0.47 GiB, 16 min) stays dense; 3300 (21.6 min) is over the 20 minutes.
    assert!(rule.dense_fits(3000, &advi) && !rule.dense_fits(3300, &advi));
    // Either bound alone switches.
    assert!(!AutoRule { max_gib: 0.4, ..rule.clone() }.dense_fits(3000, &advi));
    assert!(AutoRule { max_minutes: 30.0, ..rule.clone() }.dense_fits(3300, &advi));
    // A lower iteration cap shortens the projection; memory then binds (0.83 vs 1.06 GiB).
    let short = AdviConfig { max_iterations: 100, ..advi.clone() };
    assert!(rule.dense_fits(4000, &short) && !rule.dense_fits(4500, &short));

    // End to end: bounds below a 40-state fit's cost switch it to inducing points.
    let demos = exploratory_demos(2, 3);
    assert!(!GpPtrConfig::default().uses_inducing(&demos).unwrap());
    let mut cfg =
        GpPtrConfig { auto: AutoRule { max_minutes: 1e-12, ..AutoRule::default() }, ..GpPtrConfig::default() };
    cfg.inducing.points = 8;
    cfg.inducing.max_iterations = 50;
    assert!(cfg.uses_inducing(&demos).unwrap());
    assert_eq!(cfg.fit(&demos, &mut rng_from_seed(1)).unwrap().report().inducing_points, Some(8));
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let cfg = GpPtrConfig { auto: AutoRule { max_gib: bad, ..AutoRule::default() }, ..GpPtrConfig::default() };
        assert!(cfg.validate().unwrap_err().to_string().contains("max_gib"), "{bad}");
    }
}

#[test]
fn at_training_states_posterior_gives_each_fitted_state_its_own_reward_and_travels_in_the_folder() {
    use ptrank_gp::ptr::{AtTrainingStates, RewardCov};
    let demos = exploratory_demos(2, 5);
    let mut cfg = quick();
    cfg.advi.max_iterations = 300;
    cfg.at_training_states = AtTrainingStates::Posterior;
    let model = cfg.fit(&demos, &mut rng_from_seed(9)).unwrap();
    let smooth = GpPtrConfig { at_training_states: AtTrainingStates::Smooth, ..cfg.clone() }
        .fit(&demos, &mut rng_from_seed(9))
        .unwrap();
    assert_eq!(model.posterior(), smooth.posterior(), "the setting changes predictions, not the fit");
    // At the training states: q(r)'s mean and variance (states are stored as f64 of the f32 frames).
    let post = model.posterior().unwrap();
    let x = post.x.mapv(|v| v as f32);
    let (m, v) = model.reward_moments(x.view()).unwrap();
    let RewardCov::Diagonal(s2) = &post.reward_cov else { panic!("mean-field by default") };
    assert_eq!((&m, &v), (&post.reward_mean, s2));
    assert_ne!(m, smooth.reward_moments(x.view()).unwrap().0);
    // Elsewhere the smooth prediction.
    let states = grid();
    assert_eq!(model.reward_moments(states.view()).unwrap(), smooth.reward_moments(states.view()).unwrap());
    // Saved and loaded; a folder written before the key existed predicts "smooth".
    let dir = tempfile::tempdir().unwrap();
    SavedModel::from(model.clone()).save(dir.path(), Some(9)).unwrap();
    let loaded = SavedModel::load(dir.path()).unwrap();
    assert_eq!(loaded.reward_moments(x.view()).unwrap(), (m, v));
    let (mut manifest, store) = model.to_files(Some(9)).unwrap();
    assert_eq!(manifest.config["at_training_states"], "posterior");
    manifest.config.as_object_mut().unwrap().remove("at_training_states").unwrap();
    let old = GpPtr::from_files(&manifest, store, dir.path()).unwrap();
    assert_eq!(old.config().at_training_states, AtTrainingStates::Smooth);
    assert_eq!(old.reward_moments(x.view()).unwrap(), smooth.reward_moments(x.view()).unwrap());
}
