//! Pendulum-v1 and Acrobot-v1 against gymnasium's own transitions.
//!
//! The fixtures under `tests/fixtures/` were recorded with gymnasium 1.4.0 / NumPy 2.4.6 by
//! `bench/fixtures/make_control_fixtures.py` (the first lines of each file name the versions):
//! whole Pendulum episodes from recorded start states with float64 actions, and single Acrobot
//! steps from set states. States and rewards must agree to 1e-9; the float32 observations must
//! be the same float32 numbers.
#![allow(clippy::unwrap_used)]

use ptrank_core::rng_from_seed;
use ptrank_envs::acrobot::{Acrobot, AcrobotAction, AcrobotDynamics, AcrobotEpisode, AcrobotState};
use ptrank_envs::control::{self, Action, ActionSpace, ControlEnv, ScanEpisode, Stepped, check_control_env};
use ptrank_envs::pendulum::{Pendulum, PendulumEpisode, PendulumState};
use ptrank_envs::{Environment, GridWorld, PhantomConfig, UltrasoundPhantom, check_environment};

const TOLERANCE: f64 = 1e-9;

/// The data rows of a fixture: `#` lines and the header dropped, fields split at commas.
fn rows(text: &str) -> Vec<Vec<&str>> {
    text.lines().filter(|l| !l.starts_with('#')).skip(1).map(|l| l.split(',').collect()).collect()
}

fn f64s(fields: &[&str]) -> Vec<f64> {
    fields.iter().map(|v| v.parse().unwrap()).collect()
}

fn f32s(fields: &[&str]) -> Vec<f32> {
    fields.iter().map(|v| v.parse().unwrap()).collect()
}

fn flag(field: &str) -> bool {
    match field {
        "0" => false,
        "1" => true,
        other => panic!("not a flag: {other}"),
    }
}

/// Largest absolute difference, and the number of float32 values that differ at all.
#[derive(Default, Debug)]
struct Errors {
    state: f64,
    reward: f64,
    observations_differing: usize,
}

impl Errors {
    fn state(&mut self, ours: &[f64], theirs: &[f64]) {
        for (a, b) in ours.iter().zip(theirs) {
            self.state = self.state.max((a - b).abs());
        }
    }

    fn observation(&mut self, ours: &[f32], theirs: &[f32]) {
        assert_eq!(ours.len(), theirs.len());
        self.observations_differing += ours.iter().zip(theirs).filter(|(a, b)| a != b).count();
    }

    fn reward(&mut self, ours: f64, theirs: f64) {
        self.reward = self.reward.max((ours - theirs).abs());
    }

    fn assert_within(&self, what: &str) {
        eprintln!("{what}: {self:?}");
        assert!(self.state <= TOLERANCE && self.reward <= TOLERANCE, "{what}: {self:?}");
        assert_eq!(self.observations_differing, 0, "{what}: {self:?}");
    }
}

/// A Pendulum fixture row: episode, g, t, θ, θ̇, action, θ', θ̇', obs ×3, reward, terminated,
/// truncated.
struct PendulumRow {
    episode: usize,
    g: f64,
    before: PendulumState,
    action: f64,
    after: [f64; 2],
    observation: Vec<f32>,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

fn pendulum_rows() -> Vec<PendulumRow> {
    rows(include_str!("fixtures/pendulum_v1.csv"))
        .into_iter()
        .map(|r| {
            assert_eq!(r.len(), 14);
            let x = f64s(&r[3..8]);
            PendulumRow {
                episode: r[0].parse().unwrap(),
                g: r[1].parse().unwrap(),
                before: PendulumState { theta: x[0], theta_dot: x[1], elapsed: r[2].parse().unwrap() },
                action: x[2],
                after: [x[3], x[4]],
                observation: f32s(&r[8..11]),
                reward: r[11].parse().unwrap(),
                terminated: flag(r[12]),
                truncated: flag(r[13]),
            }
        })
        .collect()
}

#[test]
fn pendulum_single_steps_match_gymnasium() {
    let rows = pendulum_rows();
    assert_eq!(rows.len(), 600);
    let mut errors = Errors::default();
    for row in &rows {
        let env = Pendulum { g: row.g, ..Pendulum::default() };
        let step = env.transition(&row.before, row.action);
        errors.state(&[step.state.theta, step.state.theta_dot], &row.after);
        errors.reward(step.reward, row.reward);
        errors.observation(&step.observation, &row.observation);
        assert_eq!((step.terminated, step.truncated), (row.terminated, row.truncated), "t = {}", row.before.elapsed);
    }
    errors.assert_within("Pendulum-v1 single steps");
}

#[test]
fn pendulum_whole_episodes_match_gymnasium() {
    let rows = pendulum_rows();
    let mut errors = Errors::default();
    for episode in 0..3 {
        let steps: Vec<&PendulumRow> = rows.iter().filter(|r| r.episode == episode).collect();
        assert_eq!(steps.len(), 200);
        let env = Pendulum { g: steps[0].g, ..Pendulum::default() };
        // Only the recorded start state and the actions go in; every later state is ours.
        let mut run = PendulumEpisode::new(env, steps[0].before);
        for row in &steps {
            let step = run.step(row.action);
            errors.state(&[step.state.theta, step.state.theta_dot], &row.after);
            errors.reward(step.reward, row.reward);
            errors.observation(&step.observation, &row.observation);
            assert_eq!((step.terminated, step.truncated), (row.terminated, row.truncated));
        }
        assert!(steps[199].truncated && run.state().elapsed == 200);
    }
    errors.assert_within("Pendulum-v1 whole episodes");
}

#[test]
fn acrobot_single_steps_match_gymnasium() {
    let rows = rows(include_str!("fixtures/acrobot_v1.csv"));
    assert_eq!(rows.len(), 200);
    let mut errors = Errors::default();
    let (mut terminal, mut nips) = (0, 0);
    let mut rng = rng_from_seed(0);
    for r in &rows {
        assert_eq!(r.len(), 18);
        let dynamics = match r[0] {
            "book" => AcrobotDynamics::Book,
            "nips" => AcrobotDynamics::Nips,
            other => panic!("unknown dynamics {other}"),
        };
        nips += usize::from(dynamics == AcrobotDynamics::Nips);
        let s = f64s(&r[1..5]);
        let action = AcrobotAction::from_index(r[5].parse().unwrap()).unwrap();
        let mut run = AcrobotEpisode::new(
            Acrobot { dynamics, ..Acrobot::default() },
            AcrobotState { theta1: 0.0, theta2: 0.0, dtheta1: 0.0, dtheta2: 0.0, elapsed: 0 },
        );
        // gymnasium's `env.unwrapped.state = s`.
        run.set_state(AcrobotState { theta1: s[0], theta2: s[1], dtheta1: s[2], dtheta2: s[3], elapsed: 0 });
        let step = run.step(action, &mut rng);
        let n = step.state;
        errors.state(&[n.theta1, n.theta2, n.dtheta1, n.dtheta2], &f64s(&r[6..10]));
        errors.observation(&step.observation, &f32s(&r[10..16]));
        errors.reward(step.reward, r[16].parse().unwrap());
        assert_eq!(step.terminated, flag(r[17]));
        terminal += usize::from(step.terminated);
    }
    // The fixture exercises both equations and the terminal test.
    assert!(terminal > 10 && nips > 10, "terminal {terminal}, nips {nips}");
    errors.assert_within("Acrobot-v1 single steps");
}

#[test]
fn both_pass_the_environment_checker() {
    check_environment(&Pendulum::default(), 1).unwrap();
    check_environment(&Pendulum { g: 9.81, torque_levels: 3, ..Pendulum::default() }, 2).unwrap();
    check_environment(&Acrobot::default(), 3).unwrap();
    check_environment(&Acrobot { dynamics: AcrobotDynamics::Nips, ..Acrobot::default() }, 4).unwrap();
    assert!(check_environment(&Pendulum { torque_levels: 0, ..Pendulum::default() }, 5).is_err());
}

#[test]
fn episodes_are_truncated_at_gymnasiums_time_limits() {
    let pendulum = Pendulum::default();
    let mut s = pendulum.reset(&mut rng_from_seed(6));
    for t in 1..=200 {
        let (next, _, done) = pendulum.step(&s, 0.0);
        assert_eq!(done, t == 200, "step {t}");
        s = next;
    }
    // From rest with no torque the acrobot never swings up, so it runs into the limit.
    let acrobot = Acrobot::default();
    let mut s = acrobot.reset(&mut rng_from_seed(7));
    for t in 1..=500 {
        let step = acrobot.transition(&s, AcrobotAction::NoTorque);
        assert!(!step.terminated);
        assert_eq!(step.truncated, t == 500, "step {t}");
        s = step.state;
    }
}

#[test]
fn resets_follow_gymnasiums_distributions() {
    let (pendulum, acrobot) = (Pendulum::default(), Acrobot::default());
    let mut rng = rng_from_seed(8);
    let (mut theta_max, mut speed_max, mut acrobot_max) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..2000 {
        let p = pendulum.reset(&mut rng);
        assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&p.theta) && p.elapsed == 0);
        assert!((-1.0..1.0).contains(&p.theta_dot));
        (theta_max, speed_max) = (theta_max.max(p.theta.abs()), speed_max.max(p.theta_dot.abs()));
        let a = acrobot.reset(&mut rng);
        for v in [a.theta1, a.theta2, a.dtheta1, a.dtheta2] {
            assert!(v.abs() <= 0.1 && v == v as f32 as f64, "{v}");
            acrobot_max = acrobot_max.max(v.abs());
        }
    }
    // The whole ranges are used.
    assert!(theta_max > 3.1 && speed_max > 0.99 && acrobot_max > 0.099);
    assert_eq!(pendulum.reset(&mut rng_from_seed(9)), pendulum.reset(&mut rng_from_seed(9)));
}

#[test]
fn pendulum_clips_the_torque() {
    let env = Pendulum::default();
    let s = PendulumState { theta: 1.0, theta_dot: -0.5, elapsed: 3 };
    assert_eq!(env.transition(&s, 7.0), env.transition(&s, 2.0));
    assert_eq!(env.transition(&s, -2.5), env.transition(&s, -2.0));
    assert_ne!(env.transition(&s, 1.0), env.transition(&s, 2.0));
    // and the speed
    let fast = PendulumState { theta: 1.5, theta_dot: 7.9, elapsed: 0 };
    assert_eq!(env.transition(&fast, 2.0).state.theta_dot, 8.0);
}

#[test]
fn acrobot_torque_noise_is_drawn_by_the_episode_only() {
    let state = AcrobotState { theta1: 0.3, theta2: -0.2, dtheta1: 0.1, dtheta2: 0.0, elapsed: 0 };
    let noisy = Acrobot { torque_noise_max: 0.5, ..Acrobot::default() };
    let exact = noisy.transition(&state, AcrobotAction::PositiveTorque);
    let run =
        |seed| AcrobotEpisode::new(noisy.clone(), state).step(AcrobotAction::PositiveTorque, &mut rng_from_seed(seed));
    assert_eq!(run(1), run(1));
    assert_ne!(run(1).state, exact.state);
    // The noise stays within ±0.5 N m: the result lies between the steps with torques 0.5 and 1.5.
    let (low, high) = (noisy.transition_with_torque(&state, 0.5), noisy.transition_with_torque(&state, 1.5));
    let d = run(1).state.dtheta2;
    assert!(d > low.state.dtheta2.min(high.state.dtheta2) && d < low.state.dtheta2.max(high.state.dtheta2));
    // Without noise the episode draws nothing and equals the pure step.
    let quiet = Acrobot::default();
    assert_eq!(
        AcrobotEpisode::new(quiet.clone(), state).step(AcrobotAction::PositiveTorque, &mut rng_from_seed(1)),
        quiet.transition(&state, AcrobotAction::PositiveTorque)
    );
}

#[test]
fn control_envs_follow_the_contract() {
    let mut rng = rng_from_seed(5);
    let cases: [(Box<dyn ControlEnv>, Action, Action, usize); 2] = [
        (control::pendulum(), Action::Continuous(vec![0.5]), Action::Discrete(0), 200),
        (control::acrobot(), Action::Discrete(2), Action::Continuous(vec![1.0]), 500),
    ];
    for (mut env, good, bad, limit) in cases {
        env.action_space().validate().unwrap();
        assert!(env.action_space().contains(&good) && !env.action_space().contains(&bad));
        let obs = env.reset(&mut rng);
        assert_eq!(obs.len(), env.obs_dim());
        assert!(env.step(&bad, &mut rng).is_err());
        let mut steps = 0;
        loop {
            let s = env.step(&good, &mut rng).unwrap();
            steps += 1;
            assert_eq!(s.obs.len(), env.obs_dim());
            assert!(s.obs.iter().all(|v| v.is_finite()) && s.reward.is_finite());
            if s.terminated || s.truncated {
                assert!(s.terminated || steps == limit);
                break;
            }
            assert!(steps < limit);
        }
    }
    assert_eq!(control::acrobot().action_space(), ActionSpace::Discrete(3));
    assert!(control::pendulum().step(&Action::Continuous(vec![f64::NAN]), &mut rng).is_err());
}

#[test]
fn every_environment_passes_the_control_checker() {
    check_control_env(control::pendulum().as_mut(), 1, 200).unwrap();
    check_control_env(control::acrobot().as_mut(), 2, 500).unwrap();
    let world = GridWorld::random(6, &mut rng_from_seed(3));
    check_control_env(&mut Stepped::new(world.clone(), (0, 0), 30).unwrap(), 3, 30).unwrap();
    let start = Environment::reset(&Pendulum::default(), &mut rng_from_seed(4));
    check_control_env(&mut Stepped::new(Pendulum::default(), start, 500).unwrap(), 4, 500).unwrap();
    let phantom = UltrasoundPhantom::new(&PhantomConfig { image_size: 24, ..PhantomConfig::default() }, 5).unwrap();
    check_control_env(&mut ScanEpisode::new(phantom.clone(), 4).unwrap(), 5, 4).unwrap();
    // The checker fails: an episode longer than the bound it is given.
    let err = check_control_env(&mut ScanEpisode::new(phantom, 6).unwrap(), 5, 4).unwrap_err();
    assert!(err.contains("did not end within 4 steps"), "{err}");
}

#[test]
fn the_scanner_moves_the_probe_to_the_pose_and_scores_the_frame() {
    let phantom = UltrasoundPhantom::new(&PhantomConfig { image_size: 24, ..PhantomConfig::default() }, 7).unwrap();
    let mut env = ScanEpisode::new(phantom.clone(), 3).unwrap();
    let mut rng = rng_from_seed(0);
    env.reset(&mut rng);
    let [x, y, _] = phantom.target_center();
    let pose = [x, y, phantom.surface_z() - 0.005];
    let step = env.step(&Action::Continuous(pose.to_vec()), &mut rng).unwrap();
    let frame = phantom.render(pose);
    assert_eq!((step.obs, step.reward), (frame.pixels, frame.quality));
    assert!(step.reward > 0.3 && !step.truncated);
    // A pose outside the search volume is clamped to it.
    let (lo, _) = phantom.search_volume();
    env.step(&Action::Continuous(vec![-1.0, -1.0, -1.0]), &mut rng).unwrap();
    assert_eq!(env.pose(), lo);
    assert!(env.step(&Action::Continuous(pose.to_vec()), &mut rng).unwrap().truncated);
}

#[test]
fn a_stepped_grid_world_follows_its_pure_step() {
    let world = GridWorld::random(5, &mut rng_from_seed(8));
    let mut env = Stepped::new(world.clone(), (2, 2), 10).unwrap();
    let actions = world.actions();
    let mut rng = rng_from_seed(1);
    let mut state = (2, 2);
    for i in [0usize, 1, 2, 3, 1] {
        let (next, reward, _) = Environment::step(&world, &state, actions[i]);
        let s = env.step(&Action::Discrete(i), &mut rng).unwrap();
        assert_eq!((s.obs, s.reward), (Environment::observe(&world, &next), reward));
        state = next;
    }
    assert_eq!(*env.state(), state);
    assert!(env.step(&Action::Discrete(actions.len()), &mut rng).is_err());
}

#[test]
fn a_stepped_time_limit_is_a_truncation_not_a_terminal_state() {
    // Stepped over the explicit-state pendulum: its 200-step limit truncates (PPO bootstraps
    // there), it never terminates; a shorter Stepped limit truncates first.
    let pendulum = Pendulum { torque_levels: 3, ..Pendulum::default() };
    let start = Environment::reset(&pendulum, &mut rng_from_seed(2));
    for (limit, ends_at) in [(500, 200), (50, 50)] {
        let mut env = Stepped::new(pendulum.clone(), start, limit).unwrap();
        let mut rng = rng_from_seed(3);
        env.reset(&mut rng);
        let mut t = 0;
        loop {
            let s = env.step(&Action::Discrete(1), &mut rng).unwrap();
            t += 1;
            assert!(!s.terminated);
            if s.truncated {
                break;
            }
        }
        assert_eq!(t, ends_at);
    }
    assert!(Stepped::new(pendulum, start, 0).is_err());
}
