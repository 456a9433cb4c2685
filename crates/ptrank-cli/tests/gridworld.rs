//! `ptrank reproduce` and the baseline learners of `ptrank fit`, end to end at smoke size.

#![allow(clippy::unwrap_used)]

use std::path::Path;

mod common;
use common::{ok, ptrank, s};

/// A study small enough for CI: 6×6 grids, short fits.
fn smoke_config(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("study.toml");
    std::fs::write(
        &p,
        "size = 6\nenvs = 3\ntrials = 5\n[gp_ptr.advi]\nmax_iterations = 400\n[gp_me_irl]\niterations = 100\n[trex]\nepochs = 5\n[drex.trex]\nepochs = 5\n",
    )
    .unwrap();
    p
}

#[test]
fn reproduce_gridworld_smoke_writes_a_well_formed_summary_and_shards_merge() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = smoke_config(dir.path());
    let full = dir.path().join("full");
    ok(&ptrank(&["reproduce", "gridworld", "--demos", "exploratory", "--config", s(&cfg), "--out", s(&full)]));
    let results = std::fs::read_to_string(full.join("results.csv")).unwrap();
    let mut lines = results.lines();
    assert_eq!(lines.next(), Some("env,method,trial,return"));
    assert_eq!(lines.count(), 3 * 5 * 7);
    let summary = std::fs::read_to_string(full.join("summary.md")).unwrap();
    for m in ["gp-ptr", "gp-me-irl", "gp-ltr", "t-rex", "d-rex", "oracle", "random"] {
        assert!(summary.contains(&format!("| {m} | ")), "{m} missing from\n{summary}");
    }
    assert!(summary.contains("7.42 ± 4.82"), "the paper's numbers sit beside ours");
    assert!(full.join("reward_maps_env0.png").is_file() && full.join("config.toml").is_file());
    // Two shards merged give the same results as one run.
    let (a, b, merged) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("merged"));
    for (shard, out) in [("0/2", &a), ("1/2", &b)] {
        ok(&ptrank(&[
            "reproduce",
            "gridworld",
            "--demos",
            "exploratory",
            "--config",
            s(&cfg),
            "--shard",
            shard,
            "--out",
            s(out),
        ]));
    }
    ok(&ptrank(&["reproduce", "merge", s(&a), s(&b), "--out", s(&merged)]));
    let sorted = |p: &Path| {
        let text = std::fs::read_to_string(p).unwrap();
        let mut v: Vec<String> = text.lines().skip(1).map(String::from).collect();
        v.sort();
        v
    };
    assert_eq!(sorted(&merged.join("results.csv")), sorted(&full.join("results.csv")));
    // Merging a shard twice is refused.
    let out = ptrank(&["reproduce", "merge", s(&a), s(&a), "--out", s(&dir.path().join("twice"))]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("more than one shard"));
}

#[test]
fn bad_shard_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = ptrank(&["reproduce", "gridworld", "--demos", "optimal", "--shard", "3/2", "--out", s(dir.path())]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 ≤ i < n"));
}

#[test]
fn sweep_by_count_writes_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = smoke_config(dir.path());
    let out = dir.path().join("sweep");
    let text = ok(&ptrank(&[
        "reproduce",
        "gridworld-sweep",
        "--by",
        "count",
        "--counts",
        "2,4",
        "--envs",
        "2",
        "--config",
        s(&cfg),
        "--out",
        s(&out),
    ]));
    assert!(text.contains("| demonstrations |"), "{text}");
    assert!(out.join("sweep.png").is_file() && out.join("sweep.csv").is_file());
}

#[test]
fn every_baseline_fits_saves_and_reloads_with_identical_predictions() {
    let dir = tempfile::tempdir().unwrap();
    // Grid demonstrations: two walks on a 5×5 grid.
    let demos = dir.path().join("demos");
    std::fs::create_dir_all(&demos).unwrap();
    std::fs::write(demos.join("a.csv"), "x,y\n0,0\n1,0\n2,0\n2,1\n3,1\n3,2\n").unwrap();
    std::fs::write(demos.join("b.csv"), "x,y\n4,4\n3,4\n3,3\n3,2\n").unwrap();
    for learner in ["gp-ltr", "gp-me-irl", "t-rex", "d-rex"] {
        let model = dir.path().join(learner);
        let grid: &[&str] = if matches!(learner, "gp-me-irl" | "d-rex") { &["--grid-size", "5"] } else { &[] };
        let mut args = vec!["fit", "--demos", s(&demos), "--learner", learner, "--out", s(&model)];
        args.extend_from_slice(grid);
        ok(&ptrank(&args));
        let first = ok(&ptrank(&["predict", "--model", s(&model), "--obs", s(&demos)]));
        let again = ok(&ptrank(&["predict", "--model", s(&model), "--obs", s(&demos)]));
        assert_eq!(first, again);
        assert_eq!(first.lines().count(), 1 + 10, "{learner}: {first}");
        let manifest = std::fs::read_to_string(model.join("model.json")).unwrap();
        assert!(manifest.contains(&format!("\"learner\": \"{learner}\"")), "{manifest}");
    }
    // Off-grid states are refused by the learners that need the grid.
    let out = ptrank(&[
        "fit",
        "--demos",
        s(&demos),
        "--learner",
        "gp-me-irl",
        "--grid-size",
        "3",
        "--out",
        s(&dir.path().join("x")),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a cell"));
    assert!(!dir.path().join("x").exists());
}
