//! A small fully connected network in `f64` with hand-written backpropagation, for the
//! low-dimensional baselines (T-REX and D-REX on grid states, behaviour cloning). Image models
//! live in `ptrank-nn`.

use ndarray::{Array1, Array2, ArrayView2, Axis};
use ptrank_gp::optim::AdamStep;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Leaky-ReLU slope for negative inputs (T-REX's networks use leaky ReLUs).
const LEAK: f64 = 0.01;

/// One dense layer `y = W x + b`, `W` of shape `out × in`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Weights.
    pub w: Array2<f64>,
    /// Biases.
    pub b: Array1<f64>,
}

/// A multilayer perceptron: leaky-ReLU hidden layers, linear output.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Layers, input first.
    pub layers: Vec<Dense>,
}

/// Activations kept by [`Mlp::forward`] for [`Mlp::backward`].
pub struct Cache {
    /// Input of every layer (the last entry is the output's input).
    inputs: Vec<Array2<f64>>,
    /// Pre-activations of every hidden layer.
    pre: Vec<Array2<f64>>,
}

impl Mlp {
    /// A network `sizes[0] → … → sizes[last]` with He-initialised weights and zero biases.
    pub fn new(sizes: &[usize], rng: &mut dyn Rng) -> Self {
        let layers = sizes
            .windows(2)
            .map(|w| {
                let (fan_in, fan_out) = (w[0], w[1]);
                let normal = Normal::new(0.0, (2.0 / fan_in.max(1) as f64).sqrt()).unwrap_or_else(|_| unreachable!());
                Dense {
                    w: Array2::from_shape_fn((fan_out, fan_in), |_| normal.sample(&mut *rng)),
                    b: Array1::zeros(fan_out),
                }
            })
            .collect();
        Self { layers }
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.layers.first().map_or(0, |l| l.w.ncols())
    }

    /// Outputs for the rows of `x` (`rows × out`) and the cache for backpropagation.
    pub fn forward(&self, x: ArrayView2<'_, f64>) -> (Array2<f64>, Cache) {
        let mut h = x.to_owned();
        let mut inputs = Vec::with_capacity(self.layers.len());
        let mut pre = Vec::with_capacity(self.layers.len());
        for (k, layer) in self.layers.iter().enumerate() {
            let z = h.dot(&layer.w.t()) + &layer.b;
            inputs.push(h);
            if k + 1 == self.layers.len() {
                return (z, Cache { inputs, pre });
            }
            h = z.mapv(|v| if v > 0.0 { v } else { LEAK * v });
            pre.push(z);
        }
        (h, Cache { inputs, pre })
    }

    /// Outputs only.
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Array2<f64> {
        self.forward(x).0
    }

    /// Gradients of `Σ d_out ⊙ output` with respect to every layer, in layer order.
    pub fn backward(&self, cache: &Cache, d_out: &Array2<f64>) -> Vec<Dense> {
        let mut grads = Vec::with_capacity(self.layers.len());
        let mut delta = d_out.clone();
        for k in (0..self.layers.len()).rev() {
            let input = &cache.inputs[k];
            grads.push(Dense { w: delta.t().dot(input), b: delta.sum_axis(Axis(0)) });
            if k > 0 {
                let back = delta.dot(&self.layers[k].w);
                let z = &cache.pre[k - 1];
                delta = ndarray::Zip::from(&back).and(z).map_collect(|g, z| if *z > 0.0 { *g } else { LEAK * g });
            }
        }
        grads.reverse();
        grads
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.layers.iter().map(|l| l.w.len() + l.b.len()).sum()
    }

    /// Whether the network has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Adam ([`AdamStep`], the workspace's one Adam) with decoupled weight decay (AdamW,
/// Loshchilov & Hutter 2019; 0 for plain Adam) for an [`Mlp`]: weight decay on the weights only.
/// It descends by ascending along the negated gradient (its moments are stored negated), which
/// is exact in floating point.
#[derive(Debug, Clone)]
pub struct MlpAdam {
    adam: AdamStep,
    weight_decay: f64,
    m: Vec<Dense>,
    v: Vec<Dense>,
}

impl MlpAdam {
    /// An optimiser for `net` at learning rate `lr`.
    pub fn new(net: &Mlp, lr: f64, weight_decay: f64) -> Self {
        let zeros = |net: &Mlp| {
            net.layers.iter().map(|l| Dense { w: Array2::zeros(l.w.raw_dim()), b: Array1::zeros(l.b.len()) }).collect()
        };
        Self { adam: AdamStep::new(lr), weight_decay, m: zeros(net), v: zeros(net) }
    }

    /// One descent step on `grads` (of a loss to minimise).
    pub fn step(&mut self, net: &mut Mlp, grads: &[Dense]) {
        self.adam.begin();
        let (adam, decay) = (&self.adam, self.adam.lr() * self.weight_decay);
        let update = |p: &mut f64, m: &mut f64, v: &mut f64, g: f64, decayed: bool| {
            if decayed {
                *p -= decay * *p;
            }
            adam.ascend(p, m, v, -g);
        };
        for (k, g) in grads.iter().enumerate() {
            let layer = &mut net.layers[k];
            ndarray::Zip::from(&mut layer.w)
                .and(&mut self.m[k].w)
                .and(&mut self.v[k].w)
                .and(&g.w)
                .for_each(|p, m, v, g| update(p, m, v, *g, true));
            ndarray::Zip::from(&mut layer.b)
                .and(&mut self.m[k].b)
                .and(&mut self.v[k].b)
                .and(&g.b)
                .for_each(|p, m, v, g| update(p, m, v, *g, false));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptrank_core::rng_from_seed;

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = rng_from_seed(2);
        let net = Mlp::new(&[3, 5, 4, 2], &mut rng);
        let x = Array2::from_shape_fn((6, 3), |(i, j)| ((i * 3 + j) as f64 * 0.37).sin());
        let d_out = Array2::from_shape_fn((6, 2), |(i, j)| ((i + 2 * j) as f64 * 0.91).cos());
        let loss = |n: &Mlp| (n.predict(x.view()) * &d_out).sum();
        let (_, cache) = net.forward(x.view());
        let grads = net.backward(&cache, &d_out);
        let h = 1e-6;
        for (k, grad) in grads.iter().enumerate() {
            for idx in [(0, 0), (1, 2)] {
                if idx.0 >= net.layers[k].w.nrows() || idx.1 >= net.layers[k].w.ncols() {
                    continue;
                }
                let (mut up, mut dn) = (net.clone(), net.clone());
                up.layers[k].w[idx] += h;
                dn.layers[k].w[idx] -= h;
                let fd = (loss(&up) - loss(&dn)) / (2.0 * h);
                assert!((fd - grad.w[idx]).abs() < 1e-6 * fd.abs().max(1.0), "layer {k} w{idx:?}");
            }
            let (mut up, mut dn) = (net.clone(), net.clone());
            up.layers[k].b[0] += h;
            dn.layers[k].b[0] -= h;
            let fd = (loss(&up) - loss(&dn)) / (2.0 * h);
            assert!((fd - grad.b[0]).abs() < 1e-6 * fd.abs().max(1.0), "layer {k} b");
        }
    }

    #[test]
    fn adam_fits_a_line() {
        let mut rng = rng_from_seed(3);
        let mut net = Mlp::new(&[1, 16, 1], &mut rng);
        let x = Array2::from_shape_fn((20, 1), |(i, _)| i as f64 / 10.0 - 1.0);
        let y = x.mapv(|v| 2.0 * v + 0.5);
        let mut opt = MlpAdam::new(&net, 1e-2, 0.0);
        for _ in 0..2000 {
            let (out, cache) = net.forward(x.view());
            let d = (&out - &y) * (2.0 / 20.0);
            let g = net.backward(&cache, &d);
            opt.step(&mut net, &g);
        }
        let err = (net.predict(x.view()) - &y).mapv(|v| v * v).mean().unwrap();
        assert!(err < 1e-3, "mse {err}");
    }
}
