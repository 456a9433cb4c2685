#![allow(clippy::unwrap_used)]
//! The pairwise rating model: recovers a known order, matches the closed-form ADF update,
//! reads and writes its CSV files.

use ptrank_core::metrics::kendall_tau_b;
use ptrank_core::rng_from_seed;
use ptrank_learn::rating::{
    Preference, RatingConfig, RatingModel, Winner, normal_cdf, normal_pdf, read_preferences_csv, read_ratings_csv,
    simulate_comparisons, write_preferences_csv, write_ratings_csv,
};
use rand::RngExt;

#[test]
fn recovers_a_known_order_from_noisy_comparisons() {
    let mut rng = rng_from_seed(17);
    let quality: Vec<f64> = (0..50).map(|_| rng.random::<f64>() * 3.0).collect();
    let comparisons = simulate_comparisons(&quality, 2000, 0.5, &mut rng);
    // The annotators err: some comparisons go against the true order.
    let upsets = comparisons.iter().filter(|&&(a, b, a_won)| (quality[a] > quality[b]) != a_won).count();
    assert!(upsets > 100, "{upsets} upsets");
    let model = RatingConfig::default().fit_indices(50, &comparisons, &mut rng).unwrap();
    let tau = kendall_tau_b(&quality, model.means()).unwrap();
    assert!(tau > 0.8, "Kendall τ-b = {tau}");
    // EP sweeps beyond the first do not keep shrinking the uncertainty like re-running ADF would.
    let one = RatingConfig { passes: 1, ..RatingConfig::default() }.fit_indices(50, &comparisons, &mut rng).unwrap();
    let ten = RatingConfig { passes: 10, ..RatingConfig::default() }.fit_indices(50, &comparisons, &mut rng).unwrap();
    let mean_sd = |m: &RatingModel| m.sds().iter().sum::<f64>() / m.len() as f64;
    assert!((mean_sd(&ten) / mean_sd(&one) - 1.0).abs() < 0.5, "{} vs {}", mean_sd(&ten), mean_sd(&one));
    assert!(kendall_tau_b(&quality, ten.means()).unwrap() > 0.8);
}

#[test]
fn one_update_matches_the_closed_form() {
    let (beta, vw, vl) = (0.5f64, 1.0f64, 1.0f64);
    let cfg = RatingConfig { beta, ..RatingConfig::default() };
    let mut model = RatingModel::new(vec!["w".into(), "l".into()], &cfg).unwrap();
    // From the prior N(0, 1) for both: c² = 2β² + 2 = 2.5, t = 0, v = φ(0)/Φ(0) = 2φ(0) = √(2/π),
    // w = v², so μ_w = v/c = 0.504626504404032 and σ_w² = 1 − v²/2.5 = 0.7453520910529674
    // (evaluated in Python with math.sqrt and math.pi).
    model.update(0, 1).unwrap();
    assert!((model.means()[0] - 0.504_626_504_404_032).abs() < 1e-14);
    assert!((model.means()[1] + 0.504_626_504_404_032).abs() < 1e-14);
    assert!((model.sds()[0].powi(2) - 0.745_352_091_052_967_4).abs() < 1e-14);
    assert!((model.sds()[1].powi(2) - 0.745_352_091_052_967_4).abs() < 1e-14);
    let c2 = 2.0 * beta * beta + vw + vl;
    let v = normal_pdf(0.0) / normal_cdf(0.0);
    assert!((model.means()[0] - vw / c2.sqrt() * v).abs() < 1e-14);

    // A second update with unequal states: w now N(μ0, σ0²), l N(μ1, σ1²); l beats w (an upset).
    let (m0, s0) = (model.means()[0], model.sds()[0].powi(2));
    let (m1, s1) = (model.means()[1], model.sds()[1].powi(2));
    model.update(1, 0).unwrap();
    let c2 = 2.0 * beta * beta + s0 + s1;
    let c = c2.sqrt();
    let t = (m1 - m0) / c;
    let v = normal_pdf(t) / normal_cdf(t);
    let w = v * (v + t);
    assert!((model.means()[1] - (m1 + s1 / c * v)).abs() < 1e-14);
    assert!((model.means()[0] - (m0 - s0 / c * v)).abs() < 1e-14);
    assert!((model.sds()[1].powi(2) - s1 * (1.0 - s1 / c2 * w)).abs() < 1e-14);
    assert!((model.sds()[0].powi(2) - s0 * (1.0 - s0 / c2 * w)).abs() < 1e-14);
    // The upset moved the loser of the first game above its prior position.
    assert!(model.means()[1] > m1);
}

#[test]
fn fit_with_one_pass_and_no_shuffle_is_sequential_adf() {
    let p = |a: &str, b: &str, winner| Preference { a: a.into(), b: b.into(), winner };
    let comparisons = [p("x", "y", Winner::A), p("y", "z", Winner::B), p("x", "z", Winner::B)];
    let cfg = RatingConfig { passes: 1, shuffle: false, ..RatingConfig::default() };
    let fitted = cfg.fit(&comparisons, &mut rng_from_seed(0)).unwrap();
    let mut by_hand = RatingModel::new(vec!["x".into(), "y".into(), "z".into()], &cfg).unwrap();
    by_hand.update(0, 1).unwrap();
    by_hand.update(2, 1).unwrap();
    by_hand.update(2, 0).unwrap();
    for (f, h) in fitted.means().iter().zip(by_hand.means()).chain(fitted.sds().iter().zip(&by_hand.sds())) {
        assert!((f - h).abs() < 1e-12, "{f} vs {h}");
    }
    assert_eq!(fitted.ids(), by_hand.ids());
    let ratings = fitted.ratings();
    assert_eq!(ratings.iter().find(|r| r.rank == 1).unwrap().id, "z");
    assert_eq!(ratings.iter().find(|r| r.rank == 3).unwrap().id, "y");
    let normalised = fitted.normalised();
    assert_eq!(normalised.iter().copied().fold(f64::INFINITY, f64::min), 0.0);
    assert_eq!(normalised.iter().copied().fold(f64::NEG_INFINITY, f64::max), 1.0);
}

#[test]
fn same_seed_same_ratings() {
    let mut rng = rng_from_seed(2);
    let quality: Vec<f64> = (0..20).map(f64::from).collect();
    let comparisons = simulate_comparisons(&quality, 300, 2.0, &mut rng);
    let fit = |seed| RatingConfig::default().fit_indices(20, &comparisons, &mut rng_from_seed(seed)).unwrap();
    assert_eq!(fit(4), fit(4));
}

#[test]
fn csv_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = |a: &str, b: &str, winner| Preference { a: a.into(), b: b.into(), winner };
    let comparisons = vec![
        p("f1.png", "f2.png", Winner::B),
        p("f2.png", "odd, name.png", Winner::A),
        p("f1.png", "f3.png", Winner::A),
    ];
    let path = dir.path().join("pairs.csv");
    write_preferences_csv(&path, &comparisons).unwrap();
    assert_eq!(read_preferences_csv(&path).unwrap(), comparisons);

    // Winners given by name, other columns and column order are fine.
    let named = dir.path().join("named.csv");
    std::fs::write(&named, "annotator,winner,image_a,image_b\nann1,f2.png,f1.png,f2.png\nann2, A ,f2.png,f3.png\n")
        .unwrap();
    let read = read_preferences_csv(&named).unwrap();
    assert_eq!(read, vec![p("f1.png", "f2.png", Winner::B), p("f2.png", "f3.png", Winner::A)]);

    let model = RatingConfig::default().fit(&comparisons, &mut rng_from_seed(1)).unwrap();
    let out = dir.path().join("ratings.csv");
    write_ratings_csv(&out, &model.ratings()).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("image,rating_mean,rating_sd,rating,rank\n"));
    let mut back = read_ratings_csv(&out).unwrap();
    back.sort_by_key(|r| model.index_of(&r.id));
    assert_eq!(back, model.ratings());
}

#[test]
fn malformed_comparison_files_are_refused_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("empty.csv", "", "empty file"),
        ("blank.csv", "\n  \n", "empty file"),
        ("header_only.csv", "image_a,image_b,winner\n", "no comparisons"),
        ("no_winner.csv", "image_a,image_b\nx,y\n", "missing column `winner`"),
        ("short.csv", "image_a,image_b,winner\nx,y,a\nx,y\n", "line 3: 2 fields"),
        ("unknown.csv", "image_a,image_b,winner\nx,y,a\nx,y,z\n", "line 3: winner `z` is neither"),
        ("self.csv", "image_a,image_b,winner\nx,x,a\n", "line 2: compares `x` with itself"),
        ("quote.csv", "image_a,image_b,winner\n\"x,y,a\n", "line 2: unterminated"),
    ];
    for (name, text, says) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let err = read_preferences_csv(&path).unwrap_err().to_string();
        assert!(err.contains(name) && err.contains(says), "{name}: {err}");
        assert!(!err.contains('\n'));
    }
    let missing = read_preferences_csv(&dir.path().join("absent.csv")).unwrap_err().to_string();
    assert!(missing.contains("absent.csv"), "{missing}");
}

#[test]
fn bad_inputs_are_refused() {
    let mut rng = rng_from_seed(0);
    assert!(simulate_comparisons(&[1.0], 10, 0.5, &mut rng).is_empty());
    assert!(RatingConfig::default().fit_indices(3, &[(0, 3, true)], &mut rng).is_err());
    assert!(RatingConfig::default().fit_indices(3, &[(1, 1, true)], &mut rng).is_err());
    assert!(RatingConfig { beta: 0.0, ..RatingConfig::default() }.fit_indices(3, &[], &mut rng).is_err());
    assert!(RatingModel::new(vec!["a".into(), "a".into()], &RatingConfig::default()).is_err());
    // A noiseless annotator always prefers the better item.
    let noiseless = simulate_comparisons(&[0.0, 1.0, 2.0], 50, 0.0, &mut rng);
    assert_eq!(noiseless.len(), 50);
    assert!(noiseless.iter().all(|&(a, b, a_won)| a != b && a_won == (a > b)));
}

#[test]
fn simulated_annotators_follow_the_thurstone_probability() {
    let comparisons = simulate_comparisons(&[0.0, 0.5], 20_000, 1.0, &mut rng_from_seed(9));
    let better_won = comparisons.iter().filter(|&&(a, _, a_won)| a_won == (a == 1)).count();
    // Φ(0.5) = 0.6914624612740131 (Python: 0.5 * math.erfc(-0.5 / math.sqrt(2))); 20 000 draws
    // give a standard error of 0.0033.
    let rate = better_won as f64 / comparisons.len() as f64;
    assert!((rate - 0.691_462_461_274_013_1).abs() < 0.015, "{rate}");
}
