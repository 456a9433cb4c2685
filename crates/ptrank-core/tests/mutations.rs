//! A seeded mutation test of every demonstration reader (issue 16): valid files of each format
//! — ptrank `.npz`, imitation's legacy `.npz`, CSV, a PNG frame folder, imitation's `datasets`
//! folder — are damaged many ways (bytes flipped, set, inserted, duplicated, truncated), and
//! every read must return (a demonstration set or a one-line error) without a panic. The seed
//! is fixed, so a failure reproduces; the number of cases keeps it to a few seconds.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ndarray::Array2;
use ptrank_core::io::npz::{write_imitation_npz, write_npz};
use ptrank_core::io::{ReadOptions, read_demonstrations};
use ptrank_core::{Demonstrations, Trajectory, rng_from_seed};
use rand::{Rng, RngExt};

/// Damaged copies per format; `PTRANK_MUTATION_CASES` runs more (a longer local search).
fn cases() -> usize {
    std::env::var("PTRANK_MUTATION_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(250)
}

fn demos() -> Demonstrations {
    let traj = |n: usize, k: f32| {
        let obs = Array2::from_shape_fn((n, 3), |(t, j)| t as f32 * k + j as f32);
        Trajectory::from_states(obs)
            .unwrap()
            .with_actions(Array2::from_shape_fn((n - 1, 1), |(t, _)| t as f32))
            .unwrap()
            .with_rewards(ndarray::Array1::from_shape_fn(n - 1, |t| -(t as f64)))
            .unwrap()
    };
    Demonstrations::new(vec![traj(5, 0.5), traj(4, 2.0)]).unwrap()
}

fn mutate(bytes: &[u8], rng: &mut dyn Rng) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let n = b.len().max(1);
    for _ in 0..rng.random_range(1..4) {
        match rng.random_range(0..5) {
            0 => {
                let i = rng.random_range(0..n).min(b.len().saturating_sub(1));
                if let Some(x) = b.get_mut(i) {
                    *x ^= 1 << rng.random_range(0..8);
                }
            }
            1 => {
                let i = rng.random_range(0..n).min(b.len().saturating_sub(1));
                if let Some(x) = b.get_mut(i) {
                    *x = [0x00, 0xff, 0x7f, 0x80][rng.random_range(0..4)];
                }
            }
            2 => {
                let i = rng.random_range(0..=b.len());
                let extra: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random()).collect();
                b.splice(i..i, extra);
            }
            3 if !b.is_empty() => {
                let i = rng.random_range(0..b.len());
                let j = (i + rng.random_range(1..64)).min(b.len());
                let piece = b[i..j].to_vec();
                b.splice(i..i, piece);
            }
            _ => {
                let keep = rng.random_range(0..=b.len());
                b.truncate(keep);
            }
        }
    }
    b
}

/// Reads `path` after writing `bytes` to `target`, and checks the outcome.
fn read_damaged(target: &Path, bytes: &[u8], read_at: &Path, what: &str, case: usize) {
    std::fs::write(target, bytes).unwrap();
    let outcome = std::panic::catch_unwind(|| read_demonstrations(read_at, &ReadOptions::default()));
    match outcome {
        Err(_) => panic!("{what}, case {case}: the reader panicked"),
        Ok(Err(e)) => {
            let m = e.to_string();
            assert!(!m.contains('\n') && !m.is_empty(), "{what}, case {case}: message {m:?}");
        }
        Ok(Ok(d)) => assert!(!d.is_empty(), "{what}, case {case}: empty demonstrations returned"),
    }
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

#[test]
fn damaged_files_of_every_format_are_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rng_from_seed(16);
    let d = demos();

    let npz = dir.path().join("demos.npz");
    write_npz(&npz, &d).unwrap();
    let legacy = dir.path().join("legacy.npz");
    write_imitation_npz(&legacy, &d, &[true, false], false).unwrap();
    let csv = dir.path().join("demo.csv");
    std::fs::write(&csv, "x,y,z\n0,1,2\n0.5,1.5,2.5\n1,2,3\n").unwrap();
    let frames = dir.path().join("frames");
    let demo = frames.join("demo0");
    std::fs::create_dir_all(&demo).unwrap();
    for k in 0..2u8 {
        image::GrayImage::from_fn(6, 4, |x, y| image::Luma([(x * 10 + y + u32::from(k)) as u8]))
            .save(demo.join(format!("f{k}.png")))
            .unwrap();
    }
    let hf = dir.path().join("hf");
    std::fs::create_dir(&hf).unwrap();
    for f in ["state.json", "dataset_info.json", "data-00000-of-00001.arrow"] {
        std::fs::copy(fixture("imitation-hf-states").join(f), hf.join(f)).unwrap();
    }

    let singles = [("ptrank .npz", npz.clone()), ("imitation .npz", legacy.clone()), ("CSV", csv.clone())];
    for (what, path) in &singles {
        let good = std::fs::read(path).unwrap();
        let damaged = dir.path().join(format!("damaged.{}", path.extension().unwrap().to_str().unwrap()));
        for case in 0..cases() {
            read_damaged(&damaged, &mutate(&good, &mut rng), &damaged, what, case);
        }
    }
    let png = demo.join("f1.png");
    let good = std::fs::read(&png).unwrap();
    for case in 0..cases() {
        read_damaged(&png, &mutate(&good, &mut rng), &frames, "PNG frame folder", case);
    }
    for file in ["data-00000-of-00001.arrow", "state.json"] {
        let target = hf.join(file);
        let good = std::fs::read(&target).unwrap();
        for case in 0..cases() {
            read_damaged(&target, &mutate(&good, &mut rng), &hf, file, case);
        }
        std::fs::write(&target, good).unwrap();
    }
}
