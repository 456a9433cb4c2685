#![allow(clippy::unwrap_used)]
//! The control study end to end at CI size: expert → demonstrations → ML-PTR / GAIL / AIRL →
//! PPO, its output folder, and bit-equal reruns with one seed.

use ptrank_core::io::{ReadOptions, read_demonstrations};
use ptrank_experiments::control::{
    ControlMethod, ControlStudy, ControlTask, MethodRun, learning_curve, report, run_control,
};

#[test]
fn quick_acrobot_study_runs_end_to_end_and_reruns_bit_equal() {
    let study = ControlStudy::quick(ControlTask::Acrobot);
    let quiet = |_: &str| {};
    let a = run_control(&study, 3, &quiet).unwrap();
    assert_eq!(a.episodes.len(), study.demos);
    assert_eq!(a.runs.len(), study.methods.len() * study.seeds);
    for m in [ControlMethod::MlPtr, ControlMethod::Gail, ControlMethod::Airl] {
        let runs: Vec<_> = a.runs.iter().filter(|r| r.method == Some(m)).collect();
        assert_eq!(runs.len(), study.seeds);
        // Acrobot returns lie in [−500, 0]; every run logged its training curve.
        for r in runs {
            assert!((-500.0..=0.0).contains(&r.mean), "{r:?}");
            assert!(!r.curve.is_empty());
        }
    }
    let b = run_control(&study, 3, &quiet).unwrap();
    // Everything but the wall times.
    let untimed = |r: &MethodRun| MethodRun { seconds: 0.0, ..r.clone() };
    assert_eq!(untimed(&a.expert), untimed(&b.expert));
    assert_eq!(a.episodes, b.episodes);
    assert_eq!(a.runs.iter().map(untimed).collect::<Vec<_>>(), b.runs.iter().map(untimed).collect::<Vec<_>>());

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("control");
    report::write(&out, &study, 3, &a).unwrap();
    for f in
        ["summary.md", "results.csv", "curves.csv", "curves.png", "config.toml", "demos.npz", "demos-imitation.npz"]
    {
        assert!(out.join(f).is_file(), "{f}");
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    for row in ["Expert (PPO)", "ML-PTR (PPO)", "GAIL", "AIRL", "-81.6", "-292.8"] {
        assert!(summary.contains(row), "{row} missing:\n{summary}");
    }
    // Both demonstration files hold the recorded episodes.
    for f in ["demos.npz", "demos-imitation.npz"] {
        let d = read_demonstrations(&out.join(f), &ReadOptions::default()).unwrap();
        assert_eq!(d.len(), study.demos);
        for (t, e) in d.trajectories().iter().zip(&a.episodes) {
            assert_eq!(t.len(), e.len() + 1);
            assert_eq!(t.obs().as_slice().unwrap(), &e.obs[..]);
            let r: f64 = t.rewards().unwrap().sum();
            assert!((r - e.total_reward()).abs() < 1e-6);
        }
    }
    // The config written reads back as the same study.
    let text = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let back: ControlStudy = toml::from_str(&text).unwrap();
    assert_eq!(back, study);
}

#[test]
fn learning_curve_averages_the_last_ten_episodes_before_each_update() {
    use ptrank_policy::ppo::{EpisodeLog, LearnLog, UpdateLog};
    let ep = |timestep: u64, r: f64| EpisodeLog { timestep, env: 0, length: 1, true_return: r, learned_return: None };
    let up = |timestep: u64| UpdateLog {
        timestep,
        policy_loss: 0.0,
        value_loss: 0.0,
        entropy: 0.0,
        approx_kl: 0.0,
        clip_fraction: 0.0,
        explained_variance: 0.0,
    };
    let mut episodes: Vec<EpisodeLog> = (1..=12).map(|i| ep(i * 10, i as f64)).collect();
    episodes.push(ep(500, 100.0));
    let log = LearnLog { episodes, updates: vec![up(5), up(120), up(600)], timesteps: 600, stopped_early: false };
    let c = learning_curve(&log);
    // Nothing finished by step 5; by 120 episodes 3..=12 are the last ten (mean 7.5); by 600,
    // 4..=12 and 100.
    assert_eq!(c.len(), 2);
    assert_eq!(c[0], (120, 7.5));
    assert_eq!(c[1], (600, (4..=12).sum::<i32>() as f64 / 10.0 + 10.0));
}
