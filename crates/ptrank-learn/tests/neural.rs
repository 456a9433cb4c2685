//! Neural and VAE* learners: fit, save → load ⇒ same predictions, and closed-form properties.

#![allow(clippy::unwrap_used)]

use ndarray::Array2;
use ptrank_core::{Demonstrations, RewardModel, Trajectory, UncertainReward, rng_from_seed};
use ptrank_learn::latent::LatentKind;
use ptrank_learn::{LatentConfig, MlPtrConfig, Run, SavedModel, VaeConfig};
use ptrank_nn::ConvVaeConfig;

fn state_demos() -> Demonstrations {
    let demo = |n: usize, shift: f32| {
        Trajectory::from_states(Array2::from_shape_fn((n, 2), |(t, j)| t as f32 / n as f32 + shift * j as f32)).unwrap()
    };
    Demonstrations::new(vec![demo(20, 0.1), demo(25, -0.2)]).unwrap()
}

fn image_demos(side: usize) -> Demonstrations {
    let demo = |n: usize| {
        let rows = Array2::from_shape_fn((n, side * side), |(t, i)| {
            let (r, c) = ((i / side) as f32, (i % side) as f32);
            let col = 3.0 + t as f32 * (side as f32 - 6.0) / (n - 1) as f32;
            0.02 + 0.95 * (-((r - side as f32 / 2.0).powi(2) + (c - col).powi(2)) / 12.0).exp()
        });
        Trajectory::new(rows, vec![side, side]).unwrap()
    };
    Demonstrations::new(vec![demo(12), demo(16)]).unwrap()
}

#[test]
fn ml_ptr_on_states_ranks_time_and_round_trips_through_a_model_folder() {
    let demos = state_demos();
    let mut cfg = MlPtrConfig::default();
    cfg.states.epochs = 30;
    cfg.states.learning_rate = 3e-3;
    let model = cfg.fit_run(&demos, None, &mut rng_from_seed(1), &mut Run::silent()).unwrap();
    let x = demos.trajectories()[0].obs();
    let r = model.reward_batch(x).unwrap();
    assert!(r[19] > r[0], "later states should score higher: {} vs {}", r[19], r[0]);
    let dir = tempfile::tempdir().unwrap();
    let saved = SavedModel::from(model);
    saved.save(&dir.path().join("m"), Some(1)).unwrap();
    let loaded = SavedModel::load(&dir.path().join("m")).unwrap();
    assert_eq!(loaded.learner(), "ml-ptr");
    assert_eq!(saved.reward_batch(x).unwrap(), loaded.reward_batch(x).unwrap());
}

#[test]
fn latent_learners_round_trip_and_servo_scores_final_frames_one() {
    let side = 16;
    let demos = image_demos(side);
    let mut cfg = LatentConfig {
        vae: VaeConfig {
            vae: ConvVaeConfig { image_size: side, latent: 4, dense: 32, reward_hidden: 8 },
            ..VaeConfig::default()
        },
        ..LatentConfig::default()
    };
    cfg.vae.train.epochs = 5;
    cfg.vae.train.batch = 8;
    cfg.gp_ptr.advi.max_iterations = 300;
    cfg.gp_me.iterations = 100;
    cfg.trex.epochs = 5;
    cfg.trex.pairs = 50;
    cfg.deep_me.iterations = 100;
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rng_from_seed(2);
    let mut run = Run::silent();
    let encoder = cfg.vae.fit_run(&demos, &mut rng, &mut run).unwrap().encoder().unwrap();
    for kind in [
        LatentKind::GpPtr,
        LatentKind::Servo,
        LatentKind::GpLtr,
        LatentKind::Trex,
        LatentKind::GpMe,
        LatentKind::DeepMe,
    ] {
        let m = cfg.fit_run(kind, &demos, Some(encoder.clone()), &mut rng, &mut run).unwrap();
        let path = dir.path().join(kind.learner());
        let saved = SavedModel::from(m);
        saved.save(&path, Some(2)).unwrap();
        let loaded = SavedModel::load(&path).unwrap();
        let x = demos.stacked_obs();
        assert_eq!(saved.reward_moments(x.view()).unwrap(), loaded.reward_moments(x.view()).unwrap(), "{kind:?}");
        if kind == LatentKind::Servo {
            for t in demos.trajectories() {
                let last = t.obs().slice(ndarray::s![t.len() - 1.., ..]).to_owned();
                let r = loaded.reward_batch(last.view()).unwrap();
                assert!((r[0] - 1.0).abs() < 1e-6, "a final frame is its own goal: {}", r[0]);
            }
        }
    }
}
