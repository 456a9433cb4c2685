//! GAIL and AIRL: the discriminator separates expert from generator transitions, AIRL's reward
//! is its base shaped by its potential, GAIL's reward is softplus of the logit, a seed gives
//! bit-equal runs, and bad input is refused.

#![allow(clippy::unwrap_used)]

use ptrank_core::Silent;
use ptrank_envs::control::{ActionSpace, pendulum};
use ptrank_rl::adversarial::{AdversarialConfig, AdversarialKind, AdversarialTrainer};
use ptrank_rl::episodes::{ControlEpisode, record_episodes};
use ptrank_rl::ppo::{Ppo, PpoConfig, Transitions};

fn space() -> ActionSpace {
    ActionSpace::Box { low: vec![-2.0], high: vec![2.0] }
}

/// An episode of `steps` steps wandering around `(centre, centre / 2)` with actions near `centre`.
fn episode(steps: usize, centre: f32, phase: f32) -> ControlEpisode {
    let obs = (0..=steps)
        .flat_map(|i| {
            let x = (i as f32 * 0.37 + phase).sin() * 0.3;
            [centre + x, 0.5 * centre - x]
        })
        .collect();
    let actions = (0..steps).map(|i| (centre + 0.2 * (i as f32 * 0.91 + phase).cos()).clamp(-2.0, 2.0)).collect();
    ControlEpisode { obs_dim: 2, action_dim: 1, obs, actions, rewards: vec![0.0; steps], terminated: false }
}

/// Owned transitions, viewed as [`Transitions`].
struct Owned {
    obs_dim: usize,
    action_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    next_obs: Vec<f32>,
    dones: Vec<bool>,
    rewards: Vec<f64>,
}

impl Owned {
    fn view(&self) -> Transitions<'_> {
        Transitions {
            obs_dim: self.obs_dim,
            action_dim: self.action_dim,
            obs: &self.obs,
            actions: &self.actions,
            next_obs: &self.next_obs,
            dones: &self.dones,
            terminated: &self.dones,
            env_rewards: &self.rewards,
        }
    }

    /// The transitions of `episodes`, a step done every `done_every` steps.
    fn from_episodes(episodes: &[ControlEpisode], done_every: usize) -> Self {
        let (obs_dim, action_dim) = (episodes[0].obs_dim, episodes[0].action_dim);
        let mut o = Owned {
            obs_dim,
            action_dim,
            obs: Vec::new(),
            actions: Vec::new(),
            next_obs: Vec::new(),
            dones: Vec::new(),
            rewards: Vec::new(),
        };
        for ep in episodes {
            for t in 0..ep.len() {
                o.obs.extend_from_slice(ep.observation(t));
                o.actions.extend_from_slice(ep.action(t));
                o.next_obs.extend_from_slice(ep.observation(t + 1));
                o.dones.push((o.dones.len() + 1).is_multiple_of(done_every));
                o.rewards.push(0.0);
            }
        }
        o
    }
}

fn small_config() -> AdversarialConfig {
    AdversarialConfig { demo_batch_size: 64, gen_replay_buffer_capacity: 256, ..AdversarialConfig::default() }
}

/// A learner whose expert lives around +1 and whose buffer holds generator transitions around −1.
fn separated(kind: AdversarialKind) -> (AdversarialTrainer, Owned, Owned) {
    let expert = vec![episode(100, 1.0, 0.0), episode(100, 1.0, 1.3)];
    let mut trainer = AdversarialTrainer::new(small_config(), kind, 2, space(), &expert, 0.99, 3).unwrap();
    let generator = Owned::from_episodes(&[episode(150, -1.0, 0.4), episode(150, -1.0, 2.1)], 50);
    trainer.store_generator(&generator.view()).unwrap();
    (trainer, Owned::from_episodes(&expert, 100), generator)
}

fn check_separation(kind: AdversarialKind, agent: Option<&Ppo>, updates: u64) {
    let (mut trainer, expert, generator) = separated(kind);
    let stats: Vec<_> = (0..updates).map(|_| trainer.train_disc(agent).unwrap()).collect();
    let (first, last) = (stats[0], stats[stats.len() - 1]);
    assert!(last.loss < first.loss - 0.2, "{kind:?}: loss {} → {}", first.loss, last.loss);
    assert!(last.expert_accuracy >= 0.95 && last.generator_accuracy >= 0.95, "{kind:?}: {last:?}");
    assert!(last.expert_logit > 0.0 && last.generator_logit < 0.0, "{kind:?}: {last:?}");
    let on_expert = trainer.logits(agent, &expert.view()).unwrap();
    let on_generator = trainer.logits(agent, &generator.view()).unwrap();
    assert!(on_expert.iter().filter(|&&l| l > 0.0).count() as f64 >= 0.95 * on_expert.len() as f64);
    assert!(on_generator.iter().filter(|&&l| l < 0.0).count() as f64 >= 0.95 * on_generator.len() as f64);
    assert_eq!(trainer.disc_updates(), updates);
}

#[test]
fn gail_discriminator_learns_to_separate_expert_from_generator() {
    check_separation(AdversarialKind::Gail, None, 100);
}

#[test]
fn airl_discriminator_learns_to_separate_expert_from_generator() {
    let agent = Ppo::new(PpoConfig::default(), 2, space(), 0).unwrap();
    // AIRL's logit carries −ln π (≈ +1.4 for these actions under the untrained policy), which f
    // has to outweigh on the generator rows: it takes longer from the same start.
    check_separation(AdversarialKind::Airl, Some(&agent), 300);
}

#[test]
fn airl_reward_is_the_base_reward_shaped_by_the_potential() {
    let agent = Ppo::new(PpoConfig::default(), 2, space(), 0).unwrap();
    let (mut trainer, _, _) = separated(AdversarialKind::Airl);
    for _ in 0..5 {
        trainer.train_disc(Some(&agent)).unwrap();
    }
    let gamma = 0.99;
    let mut t = Owned::from_episodes(&[episode(40, 0.2, 0.7)], 3);
    let before = trainer.weights();
    let f = trainer.reward_train(&t.view()).unwrap();
    let g = trainer.reward_test(&t.view()).unwrap();
    let h_now = trainer.potential(&t.obs).unwrap();
    let h_next = trainer.potential(&t.next_obs).unwrap();
    assert_eq!(trainer.weights(), before, "evaluation must not touch the running statistics");
    assert!(h_now.iter().any(|h| h.abs() > 1e-3), "a trained potential is not zero");
    for i in 0..f.len() {
        let keep = if t.dones[i] { 0.0 } else { 1.0 };
        let want = g[i] + gamma * keep * h_next[i] - h_now[i];
        assert!((f[i] - want).abs() <= 1e-5 * (1.0 + want.abs()), "row {i}: f {} vs {want}", f[i]);
    }
    // done = true drops h(s'): moving s' changes f only where the episode goes on.
    t.next_obs.iter_mut().for_each(|v| *v += 5.0);
    let moved = trainer.reward_train(&t.view()).unwrap();
    for i in 0..f.len() {
        if t.dones[i] {
            assert_eq!(moved[i].to_bits(), f[i].to_bits(), "row {i} is done: s' must not matter");
        } else {
            assert!((moved[i] - f[i]).abs() > 1e-7, "row {i} goes on: s' must matter");
        }
    }
    // AIRL's logit is f − ln π.
    let logits = trainer.logits(Some(&agent), &t.view()).unwrap();
    let log_pi = agent.log_prob(&t.obs, &t.actions).unwrap();
    for i in 0..f.len() {
        assert!((logits[i] - (moved[i] - log_pi[i])).abs() < 1e-9);
    }
}

#[test]
fn gail_reward_is_softplus_of_the_logit() {
    let (mut trainer, expert, generator) = separated(AdversarialKind::Gail);
    for _ in 0..20 {
        trainer.train_disc(None).unwrap();
    }
    for t in [expert.view(), generator.view()] {
        let logits = trainer.logits(None, &t).unwrap();
        let train = trainer.reward_train(&t).unwrap();
        let test = trainer.reward_test(&t).unwrap();
        assert_eq!(train, test, "GAIL's test reward is its train reward");
        for (l, r) in logits.iter().zip(&train) {
            let want = -(1.0 / (1.0 + l.exp())).ln(); // −log(1 − σ(L))
            assert!((r - want).abs() <= 1e-12 * (1.0 + want.abs()), "logit {l}: reward {r} vs {want}");
            assert!(*r > 0.0);
        }
    }
}

/// A tiny GAIL or AIRL run on the pendulum: what must repeat bit for bit.
fn tiny_run(kind: AdversarialKind, seed: u64) -> (String, String, Vec<u64>, String, String) {
    let env = pendulum();
    let (d, space) = (env.obs_dim(), env.action_space());
    let expert_agent = Ppo::new(PpoConfig::default(), d, space.clone(), 100).unwrap();
    let expert = record_episodes(&expert_agent, pendulum().as_mut(), 1, false, 3).unwrap();
    let config = PpoConfig { n_steps: 64, batch_size: 32, n_epochs: 1, total_timesteps: 128, ..PpoConfig::default() };
    let mut ppo = Ppo::new(config.clone(), d, space.clone(), seed).unwrap();
    let adv = AdversarialConfig {
        demo_batch_size: 32,
        gen_replay_buffer_capacity: 64,
        n_disc_updates_per_round: 2,
        ..AdversarialConfig::default()
    };
    let mut trainer = AdversarialTrainer::new(adv, kind, d, space, &expert, config.gamma, seed).unwrap();
    let (log, stats) = trainer.train(&mut ppo, vec![pendulum()], &mut Silent).unwrap();
    assert_eq!(stats.rounds.len(), 2, "one round per rollout");
    assert_eq!(trainer.disc_updates(), 4);
    assert_eq!(trainer.buffer_len(), 64);
    assert_eq!(log.updates.len(), 2);
    let t = Owned::from_episodes(&expert, usize::MAX);
    let rewards = trainer.reward_test(&t.view()).unwrap().iter().map(|r| r.to_bits()).collect();
    (
        format!("{log:?}"),
        format!("{stats:?}"),
        rewards,
        format!("{:?}", ppo.weights()),
        format!("{:?}", trainer.weights()),
    )
}

#[test]
fn same_seed_gives_bit_equal_runs_on_pendulum() {
    for kind in [AdversarialKind::Gail, AdversarialKind::Airl] {
        let a = tiny_run(kind, 7);
        let b = tiny_run(kind, 7);
        assert!(a == b, "{kind:?}: two runs with seed 7 differ");
        let c = tiny_run(kind, 8);
        assert_ne!(a.4, c.4, "{kind:?}: another seed should give other discriminator weights");
        assert_ne!(a.2, c.2, "{kind:?}: another seed should give other rewards");
    }
}

fn error_of<T: std::fmt::Debug>(r: ptrank_core::Result<T>) -> String {
    r.unwrap_err().to_string()
}

#[test]
fn bad_input_is_refused_with_a_clear_error() {
    let cfg = small_config();
    let new = |expert: &[ControlEpisode], d: usize, space: ActionSpace| {
        AdversarialTrainer::new(cfg.clone(), AdversarialKind::Gail, d, space, expert, 0.99, 0)
    };
    let good = vec![episode(100, 1.0, 0.0)];
    assert!(error_of(new(&[], 2, space())).contains("no expert episodes"));
    assert!(error_of(new(&good, 3, space())).contains("expert episode 0 has observations of length 2"));
    let wide = ActionSpace::Box { low: vec![-1.0; 2], high: vec![1.0; 2] };
    assert!(error_of(new(&good, 2, wide)).contains("actions of width 1"));
    assert!(error_of(new(&[episode(10, 1.0, 0.0)], 2, space())).contains("fewer than demo_batch_size 64"));
    let mut nan = episode(100, 1.0, 0.0);
    nan.obs[7] = f32::NAN;
    assert!(error_of(new(&[good[0].clone(), nan], 2, space())).contains("expert episode 1"));
    let mut discrete = episode(100, 1.0, 0.0);
    discrete.actions.iter_mut().for_each(|a| *a = 0.5);
    assert!(error_of(new(&[discrete], 2, ActionSpace::Discrete(1))).contains("not a one-hot row"));
    assert!(
        error_of(AdversarialTrainer::new(cfg.clone(), AdversarialKind::Airl, 2, space(), &good, 1.5, 0))
            .contains("gamma")
    );
    let zero = AdversarialConfig { demo_batch_size: 0, ..cfg.clone() };
    assert!(
        error_of(AdversarialTrainer::new(zero, AdversarialKind::Gail, 2, space(), &good, 0.99, 0))
            .contains("at least 1")
    );
    let unknown = serde_json::from_str::<AdversarialConfig>(r#"{"demo_batch": 8}"#);
    assert!(unknown.is_err(), "unknown settings must be refused");
    let parsed: AdversarialConfig = serde_json::from_str(r#"{"demo_batch_size": 8}"#).unwrap();
    assert_eq!(parsed, AdversarialConfig { demo_batch_size: 8, ..AdversarialConfig::default() });

    let mut gail = new(&good, 2, space()).unwrap();
    assert!(error_of(gail.train_disc(None)).contains("replay buffer is empty"));
    assert!(error_of(gail.potential(&[0.0, 0.0])).contains("no potential"));
    let mut wrong = Owned::from_episodes(&good, 10);
    wrong.obs_dim = 3;
    assert!(error_of(gail.store_generator(&wrong.view())).contains("observations of length 3"));
    let mut short = Owned::from_episodes(&good, 10);
    short.next_obs.pop();
    assert!(error_of(gail.reward_train(&short.view())).contains("100 transitions need 200 observation"));

    let mut airl = AdversarialTrainer::new(cfg, AdversarialKind::Airl, 2, space(), &good, 0.99, 0).unwrap();
    airl.store_generator(&Owned::from_episodes(&good, 10).view()).unwrap();
    assert!(error_of(airl.train_disc(None)).contains("pass the agent"));
    let other = Ppo::new(PpoConfig::default(), 3, space(), 0).unwrap();
    assert!(error_of(airl.train_disc(Some(&other))).contains("the agent has observations of length 3"));
}
