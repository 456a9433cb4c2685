#![allow(clippy::unwrap_used)]
//! The control study end to end at CI size: expert → demonstrations → ML-PTR / GAIL / AIRL →
//! PPO, its output folder, and bit-equal reruns with one seed.

use ptrank_core::io::{ReadOptions, read_demonstrations};
use ptrank_envs::control::ActionSpace;
use ptrank_experiments::control::{
    ControlMethod, ControlStudy, ControlTask, MethodRun, learning_curve, record_demos, report, run_control,
    run_control_with,
};
use ptrank_rl::Ppo;

#[test]
fn quick_acrobot_study_runs_end_to_end_and_reruns_bit_equal() {
    let study = ControlStudy::quick(ControlTask::Acrobot);
    let quiet = |_: &str| {};
    let a = run_control(&study, 3, &quiet).unwrap();
    assert_eq!(a.episodes.len(), study.demos);
    assert_eq!(a.runs.len(), study.methods.len() * study.seeds);
    // One run per method and seed, each with finite returns and a logged training curve.
    for m in [ControlMethod::MlPtr, ControlMethod::Gail, ControlMethod::Airl] {
        let mut seeds: Vec<usize> = a.runs.iter().filter(|r| r.method == Some(m)).map(|r| r.seed).collect();
        seeds.sort_unstable();
        assert_eq!(seeds, (0..study.seeds).collect::<Vec<_>>(), "{m:?}");
    }
    for r in std::iter::once(&a.expert).chain(&a.runs) {
        assert!(r.mean.is_finite() && r.std.is_finite() && r.std >= 0.0 && !r.curve.is_empty(), "{r:?}");
    }
    // Acrobot pays −1 a step and 0 on the step that lifts the tip above the goal line; a recorded
    // episode ends exactly there (its last frame above the line, none before) or at 500 steps.
    for (i, e) in a.episodes.iter().enumerate() {
        let height = |t: usize| {
            let o: Vec<f64> = e.observation(t).iter().map(|&v| f64::from(v)).collect();
            // −cos θ₁ − cos(θ₁ + θ₂) from [cos θ₁, sin θ₁, cos θ₂, sin θ₂, …].
            -o[0] - (o[0] * o[2] - o[1] * o[3])
        };
        let (last, before) = e.rewards.split_last().unwrap();
        assert!(before.iter().all(|&r| r == -1.0), "episode {i}: rewards {:?}", e.rewards);
        assert_eq!(*last, if e.terminated { 0.0 } else { -1.0 }, "episode {i}: terminated {}", e.terminated);
        assert!(e.terminated || e.len() == 500, "episode {i}: {} steps without reaching the goal", e.len());
        assert!(e.len() <= 500, "episode {i}: {} steps", e.len());
        for t in 0..e.len() {
            assert!(height(t) <= 1.0 + 1e-4, "episode {i}: frame {t} of {} is above the goal ({})", e.len(), height(t));
        }
        if e.terminated {
            assert!(height(e.len()) > 1.0 - 1e-4, "episode {i}: ended at height {}", height(e.len()));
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
    // results.csv: the expert, then every run, with its returns exactly (f64 Display round-trips).
    let results = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mut lines = results.lines();
    assert_eq!(lines.next(), Some("method,seed,mean_return,std_return,seconds"));
    let rows: Vec<(String, usize, f64, f64)> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 5, "{l}");
            (f[0].to_string(), f[1].parse().unwrap(), f[2].parse().unwrap(), f[3].parse().unwrap())
        })
        .collect();
    let expected: Vec<(String, usize, f64, f64)> =
        std::iter::once(&a.expert).chain(&a.runs).map(|r| (r.label().to_string(), r.seed, r.mean, r.std)).collect();
    assert_eq!(rows, expected, "results.csv:\n{results}");
    let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    let points: usize = std::iter::once(&a.expert).chain(&a.runs).map(|r| r.curve.len()).sum();
    assert_eq!(curves.lines().count(), 1 + points, "{curves}");
    // summary.md: the expert's row, each method's best seed and mean over seeds, and the
    // demonstrations' mean return, as computed from the runs.
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let e = &a.expert;
    let row = format!("| Expert (PPO) | {:.1} ± {:.1} | (one expert) |", e.mean, e.std);
    assert!(summary.contains(&row), "`{row}` missing:\n{summary}");
    for m in &study.methods {
        let means: Vec<f64> = a.runs.iter().filter(|r| r.method == Some(*m)).map(|r| r.mean).collect();
        let n = means.len() as f64;
        let best = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mean = means.iter().sum::<f64>() / n;
        let std = (means.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        let line = summary
            .lines()
            .find(|l| l.starts_with(&format!("| {} | ", m.label())))
            .unwrap_or_else(|| panic!("no row for {}:\n{summary}", m.label()));
        assert!(
            line.starts_with(&format!("| {} | {best:.1} ± ", m.label()))
                && line.contains(&format!(") | {mean:.1} ± {std:.1} |")),
            "{line}: expected best {best:.1}, mean {mean:.1} ± {std:.1} over the seeds' {means:?}"
        );
    }
    let demo_mean = a.episodes.iter().map(|e| e.total_reward()).sum::<f64>() / a.episodes.len() as f64;
    let line = format!("Mean return of the demonstrations: {demo_mean:.1}.");
    assert!(summary.contains(&line), "`{line}` missing:\n{summary}");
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
    // The saved expert, given back, records the same demonstrations and the methods learn the same.
    let expert = Ppo::load(&out.join("expert")).unwrap();
    let c = run_control_with(&study, 3, Some(expert), &quiet).unwrap();
    assert_eq!(c.episodes, a.episodes);
    assert_eq!(a.runs.iter().map(untimed).collect::<Vec<_>>(), c.runs.iter().map(untimed).collect::<Vec<_>>());
    assert_eq!((c.expert.mean, c.expert.std), (a.expert.mean, a.expert.std));
    assert!(c.expert.curve.is_empty(), "a given expert has no training curve");
    let pendulum = Ppo::new(study.expert.clone(), 3, ptrank_envs::control::pendulum().action_space(), 0).unwrap();
    assert!(run_control_with(&study, 3, Some(pendulum), &quiet).is_err());
    // Demonstrations follow their seed: the same seed records the same episodes, another seed
    // other start states.
    let agent =
        Ppo::new(study.expert.clone(), a.episodes[0].obs_dim, ActionSpace::Discrete(a.episodes[0].action_dim), 0)
            .unwrap();
    let (x, y, z) = (
        record_demos(&study, &agent, 2, 1).unwrap(),
        record_demos(&study, &agent, 2, 1).unwrap(),
        record_demos(&study, &agent, 2, 2).unwrap(),
    );
    assert_eq!(x, y);
    assert!(
        x.iter().zip(&z).all(|(p, q)| p.observation(0) != q.observation(0)),
        "seeds 1 and 2 start from {:?} and {:?}",
        x.iter().map(|e| e.observation(0)).collect::<Vec<_>>(),
        z.iter().map(|e| e.observation(0)).collect::<Vec<_>>()
    );
}

#[test]
fn learning_curve_averages_the_last_ten_episodes_before_each_update() {
    use ptrank_rl::ppo::{EpisodeLog, LearnLog, UpdateLog};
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
