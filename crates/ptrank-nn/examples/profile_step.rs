//! Where an ML-PTR-VAE training step spends its time (forward and backward per part).
//!
//! `cargo run --release -p ptrank-nn --example profile_step -- [images] [side]`

use std::time::Instant;

use burn::nn::conv::{Conv2dConfig, ConvTranspose2dConfig};
use burn::nn::{LinearConfig, PaddingConfig2d};
use burn::tensor::{Distribution, Tensor};
use ptrank_nn::{Compute, ConvVaeConfig, ImageRewardNet, params};

fn time<F: FnMut()>(label: &str, reps: usize, mut f: F) {
    f();
    let start = Instant::now();
    for _ in 0..reps {
        f();
    }
    println!("{label:40} {:8.3} s", start.elapsed().as_secs_f64() / reps as f64);
}

fn main() {
    ptrank_nn::memory::keep_freed_memory();
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let n = args.first().copied().unwrap_or(256);
    let side = args.get(1).copied().unwrap_or(112);
    let ad = Compute::Cpu.training_device().unwrap_or_else(|e| panic!("{e}"));
    let cfg = ConvVaeConfig { image_size: side, ..ConvVaeConfig::default() };
    let net = params::seeded(1, &ad, |d| ImageRewardNet::new(&cfg, true, d));
    let x = Tensor::<4>::random([n, 1, side, side], Distribution::Uniform(0.0, 1.0), &ad);
    time("encoder forward", 1, || {
        let (m, _) = net.encoder.forward(x.clone());
        let _ = m.sum().into_scalar::<f32>();
    });
    time("encoder forward+backward", 1, || {
        let (m, _) = net.encoder.forward(x.clone());
        let _ = m.sum().backward();
    });
    let z = Tensor::<2>::random([n, cfg.latent], Distribution::Normal(0.0, 1.0), &ad).require_grad();
    let dec = net.decoder.as_ref().unwrap_or_else(|| panic!("decoder"));
    time("decoder forward", 1, || {
        let _ = dec.forward(z.clone()).sum().into_scalar::<f32>();
    });
    time("decoder forward+backward", 1, || {
        let _ = dec.forward(z.clone()).sum().backward();
    });
    let mut s = side;
    let mut c_in = 1;
    for c in [32, 64, 128, 256] {
        let conv = Conv2dConfig::new([c_in, c], [5, 5])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2))
            .init(&ad);
        let xi = Tensor::<4>::random([n, c_in, s, s], Distribution::Default, &ad).require_grad();
        time(&format!("conv {c_in}->{c} at {s} fwd+bwd"), 1, || {
            let _ = ptrank_nn::conv::conv2d(&conv, xi.clone()).sum().backward();
        });
        c_in = c;
        s /= 2;
    }
    let spec = [(256, 128, 5, 1), (128, 64, 5, 1), (64, 32, 6, 0), (32, 1, 6, 0)];
    let mut s = side / 16;
    for (ci, co, k, po) in spec {
        let deconv = ConvTranspose2dConfig::new([ci, co], [k, k])
            .with_stride([2, 2])
            .with_padding([2, 2])
            .with_padding_out([po, po])
            .init(&ad);
        let xi = Tensor::<4>::random([n, ci, s, s], Distribution::Default, &ad).require_grad();
        time(&format!("deconv {ci}->{co} k{k} at {s} fwd+bwd"), 1, || {
            let _ = ptrank_nn::conv::conv_transpose2d(&deconv, xi.clone()).sum().backward();
        });
        time(&format!("deconv {ci}->{co} k{k} at {s} fwd"), 1, || {
            let _ = ptrank_nn::conv::conv_transpose2d(&deconv, xi.clone()).sum().into_scalar::<f32>();
        });
        s *= 2;
    }
    let flat = 256 * (side / 16) * (side / 16);
    let lin = LinearConfig::new(flat, 1024).init(&ad);
    let xi = Tensor::<2>::random([n, flat], Distribution::Default, &ad).require_grad();
    time("linear 12544->1024 fwd+bwd", 1, || {
        let _ = lin.forward(xi.clone()).sum().backward();
    });
}
