//! Kendall τ-b and Spearman ρ against scipy's values (`tests/fixtures/make_rank_metrics.py`,
//! scipy 1.17.1, committed output `tests/fixtures/rank_metrics.json`).

#![allow(clippy::unwrap_used)]

use ptrank_core::metrics::{kendall_tau_b, spearman_rho};
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    name: String,
    x: Vec<f64>,
    y: Vec<f64>,
    kendall_tau_b: f64,
    spearman_rho: f64,
}

#[derive(Deserialize)]
struct NanCase {
    name: String,
    x: Vec<f64>,
    y: Vec<f64>,
}

#[derive(Deserialize)]
struct Fixtures {
    cases: Vec<Case>,
    nan_cases: Vec<NanCase>,
}

fn fixtures() -> Fixtures {
    let text = include_str!("fixtures/rank_metrics.json");
    serde_json::from_str(text).expect("fixture parses")
}

#[test]
fn agree_with_scipy_including_ties() {
    let f = fixtures();
    assert!(f.cases.len() >= 10);
    for c in &f.cases {
        let tau = kendall_tau_b(&c.x, &c.y).unwrap_or_else(|| panic!("{}: tau undefined", c.name));
        let rho = spearman_rho(&c.x, &c.y).unwrap_or_else(|| panic!("{}: rho undefined", c.name));
        assert!((tau - c.kendall_tau_b).abs() < 1e-12, "{}: tau {tau} vs scipy {}", c.name, c.kendall_tau_b);
        assert!((rho - c.spearman_rho).abs() < 1e-12, "{}: rho {rho} vs scipy {}", c.name, c.spearman_rho);
    }
}

#[test]
fn undefined_where_scipy_returns_nan() {
    for c in fixtures().nan_cases {
        assert_eq!(kendall_tau_b(&c.x, &c.y), None, "{}", c.name);
        assert_eq!(spearman_rho(&c.x, &c.y), None, "{}", c.name);
    }
}
