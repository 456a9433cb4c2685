//! The VAE's convolutions with a faster weight gradient on the CPU.
//!
//! [`conv2d`] and [`conv_transpose2d`] run burn's [`Conv2d`] / [`ConvTranspose2d`] modules — the
//! same parameters, the same forward pass and input gradient — but on the CPU (`flex`) backend
//! their weight gradient comes from [`kernel::conv2d_weight_grad`] (batched im2col + GEMM,
//! spread over the threads) instead of burn's generic one, which was the largest single cost of
//! an ML-PTR-VAE step (docs/PERFORMANCE.md). The op is a backend extension with its own
//! backward pass on `Autodiff<Flex>`; on other devices (CUDA) and for layer options outside the
//! VAE's (groups, dilation, asymmetric padding) both functions are the modules' own `forward`.

pub mod kernel;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::{ConvOptions, ConvTransposeOptions, ModuleOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, DType, Dispatch, DispatchDevice, Flex, backend_extension};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::tensor::{Device, Tensor, TensorData};

use kernel::ConvGeometry;

/// Convolutions whose autodiff node computes the weight gradient with [`kernel`].
#[backend_extension(Flex, Autodiff)]
pub trait FastConvBackend: Backend {
    /// `conv2d(x, weight)` without bias.
    fn fast_conv2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, options: ConvOptions<2>) -> FloatTensor<Self> {
        Self::conv2d(x, weight, None, options)
    }

    /// `conv_transpose2d(x, weight)` without bias.
    fn fast_conv_transpose2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv_transpose2d(x, weight, None, options)
    }

    /// The weight gradient of `conv2d(x, ·)` for the output gradient `grad`; `weight` gives the
    /// shape (and is what burn's generic version takes).
    fn fast_conv2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d_weight_backward(x, weight, grad, options)
    }

    /// The weight gradient of `conv_transpose2d(x, ·)` for the output gradient `grad`.
    fn fast_conv_transpose2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv_transpose2d_weight_backward(x, weight, grad, options)
    }
}

/// A contiguous f32 copy (or view) of a flex tensor's values, with its shape.
fn f32_values(t: &FlexTensor) -> Option<(Vec<usize>, FlexTensor)> {
    if t.dtype() != DType::F32 {
        return None;
    }
    let t = t.to_contiguous();
    Some((t.layout().shape().to_vec(), t))
}

/// The weight gradient of a plain convolution (no dilation, one group) of `input` whose output
/// gradient is `out_grad`, shaped like `weight`, by [`kernel::conv2d_weight_grad`]; `None` for
/// what the kernel does not cover (another dtype, dilation or groups).
fn kernel_weight_grad(
    input: &FlexTensor,
    out_grad: &FlexTensor,
    weight: &FlexTensor,
    stride: [usize; 2],
    padding: [usize; 2],
    plain: bool,
) -> Option<FlexTensor> {
    let (true, Some((is, ic)), Some((gs, gc))) = (plain, f32_values(input), f32_values(out_grad)) else {
        return None;
    };
    let ws = weight.layout().shape().to_vec();
    let geo = ConvGeometry {
        batch: is[0],
        c_in: is[1],
        c_out: gs[1],
        input: [is[2], is[3]],
        output: [gs[2], gs[3]],
        kernel: [ws[2], ws[3]],
        stride,
        padding,
    };
    let values = kernel::conv2d_weight_grad(ic.storage::<f32>(), gc.storage::<f32>(), &geo);
    Some(FlexTensor::from_data(TensorData::new(values, ws)))
}

impl FastConvBackend for Flex {
    fn fast_conv2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let plain = options.dilation == [1, 1] && options.groups == 1;
        kernel_weight_grad(&x, &grad, &weight, options.stride, options.padding_begin(), plain)
            .unwrap_or_else(|| Self::conv2d_weight_backward(x, weight, grad, options))
    }

    fn fast_conv_transpose2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        // dW[ci, co, ky, kx] = Σ x[b, ci, i, j] · grad[b, co, i·s − p + ky, j·s − p + kx]: the
        // weight gradient of a convolution of `grad` (as input) whose output gradient is `x`.
        let plain = options.dilation == [1, 1] && options.groups == 1;
        kernel_weight_grad(&grad, &x, &weight, options.stride, options.padding, plain)
            .unwrap_or_else(|| Self::conv_transpose2d_weight_backward(x, weight, grad, options))
    }
}

#[derive(Debug)]
struct Conv2dBackward;

impl<B: Backend + FastConvBackend> Backward<B, 2> for Conv2dBackward {
    type State = (FloatTensor<B>, FloatTensor<B>, ConvOptions<2>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight, options) = ops.state;
        if let Some(node) = node_w {
            let dw = B::fast_conv2d_weight_grad(x.clone(), weight.clone(), grad.clone(), options.clone());
            grads.register::<B>(node.id, dw);
        }
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::conv2d_x_backward(x, weight, grad, options));
        }
    }
}

#[derive(Debug)]
struct ConvTranspose2dBackward;

impl<B: Backend + FastConvBackend> Backward<B, 2> for ConvTranspose2dBackward {
    type State = (FloatTensor<B>, FloatTensor<B>, ConvTransposeOptions<2>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight, options) = ops.state;
        if let Some(node) = node_w {
            let dw = B::fast_conv_transpose2d_weight_grad(x, weight.clone(), grad.clone(), options.clone());
            grads.register::<B>(node.id, dw);
        }
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::conv_transpose2d_x_backward(weight, grad, options));
        }
    }
}

impl<B: Backend + FastConvBackend, C: CheckpointStrategy> FastConvBackend for Autodiff<B, C> {
    fn fast_conv2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, options: ConvOptions<2>) -> FloatTensor<Self> {
        let ((xp, xn), (wp, wn)) = (x.into_parts(), weight.into_parts());
        match Conv2dBackward.prepare::<C>([xn, wn]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::conv2d(xp.clone(), wp.clone(), None, options.clone());
                prep.finish((xp, wp, options), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::conv2d(xp, wp, None, options)),
        }
    }

    fn fast_conv_transpose2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        let ((xp, xn), (wp, wn)) = (x.into_parts(), weight.into_parts());
        match ConvTranspose2dBackward.prepare::<C>([xn, wn]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::conv_transpose2d(xp.clone(), wp.clone(), None, options.clone());
                prep.finish((xp, wp, options), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::conv_transpose2d(xp, wp, None, options)),
        }
    }
}

/// Whether `device` is the CPU backend (with or without autodiff), where the extension runs.
fn on_flex(device: &Device) -> bool {
    matches!(device.clone().inner().as_dispatch(), DispatchDevice::Flex(_))
}

fn add_bias(y: Tensor<4>, bias: Option<Tensor<1>>) -> Tensor<4> {
    match bias {
        Some(b) => {
            let c = b.dims()[0];
            y + b.reshape([1, c, 1, 1])
        }
        None => y,
    }
}

/// `conv.forward(x)`, with the fast weight gradient on the CPU.
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let PaddingConfig2d::Explicit(top, left, bottom, right) = conv.padding else {
        return conv.forward(x);
    };
    if !on_flex(&x.device()) || conv.groups != 1 || conv.dilation != [1, 1] || top != bottom || left != right {
        return conv.forward(x);
    }
    let options = ConvOptions::new(conv.stride, [top, left], [1, 1], 1);
    let y = <Dispatch as FastConvBackend>::fast_conv2d(x.into_dispatch(), conv.weight.val().into_dispatch(), options);
    add_bias(Tensor::from_dispatch(y), conv.bias.as_ref().map(|b| b.val()))
}

/// `deconv.forward(x)`, with the fast weight gradient on the CPU.
pub fn conv_transpose2d(deconv: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    if !on_flex(&x.device()) || deconv.groups != 1 || deconv.dilation != [1, 1] {
        return deconv.forward(x);
    }
    let options = ConvTransposeOptions::new(deconv.stride, deconv.padding, deconv.padding_out, [1, 1], 1);
    let y = <Dispatch as FastConvBackend>::fast_conv_transpose2d(
        x.into_dispatch(),
        deconv.weight.val().into_dispatch(),
        options,
    );
    add_bias(Tensor::from_dispatch(y), deconv.bias.as_ref().map(|b| b.val()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::{Conv2dConfig, ConvTranspose2dConfig};
    use burn::tensor::Distribution;

    fn values(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_else(|e| panic!("{e:?}"))
    }

    fn close(what: &str, ours: &[f32], theirs: &[f32]) {
        assert_eq!(ours.len(), theirs.len(), "{what}: lengths");
        let scale = theirs.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
            assert!((a - b).abs() <= 1e-5 * scale + 1e-6 * b.abs(), "{what}[{i}]: {a} vs burn's {b} (scale {scale})");
        }
    }

    /// Forward, input, weight and bias gradients of `ours` and `theirs` under a random
    /// upstream gradient, on the CPU with autodiff.
    fn compare(
        what: &str,
        x_shape: [usize; 4],
        ours: impl Fn(Tensor<4>) -> Tensor<4>,
        theirs: impl Fn(Tensor<4>) -> Tensor<4>,
        params: impl Fn() -> (Tensor<4>, Option<Tensor<1>>),
        device: &Device,
    ) {
        let x = Tensor::<4>::random(x_shape, Distribution::Normal(0.0, 1.0), device).require_grad();
        let up = Tensor::<4>::random(theirs(x.clone()).dims(), Distribution::Normal(0.0, 1.0), device);
        let run = |f: &dyn Fn(Tensor<4>) -> Tensor<4>| {
            let y = f(x.clone());
            let grads = (y.clone() * up.clone()).sum().backward();
            let (w, b) = params();
            let dx = values(x.grad(&grads).unwrap_or_else(|| panic!("{what}: no x grad")));
            let dw = values(w.grad(&grads).unwrap_or_else(|| panic!("{what}: no weight grad")));
            let db = b.map(|b| b.grad(&grads).unwrap_or_else(|| panic!("{what}: no bias grad")).into_data());
            (values(y), dx, dw, db.map(|d| d.try_to_vec::<f32>().unwrap_or_else(|e| panic!("{e:?}"))))
        };
        let a = run(&ours);
        let b = run(&theirs);
        close(&format!("{what} forward"), &a.0, &b.0);
        close(&format!("{what} input gradient"), &a.1, &b.1);
        close(&format!("{what} weight gradient"), &a.2, &b.2);
        close(&format!("{what} bias gradient"), &a.3.unwrap_or_default(), &b.3.unwrap_or_default());
    }

    #[test]
    fn every_vae_layer_matches_burns_own_forward_and_backward() {
        let device = Device::flex().autodiff();
        device.seed(3);
        // The encoder's four 5×5 stride-2 padding-2 layers, at a 32-pixel input (batch 3).
        let mut side = 32;
        let mut c_in = 1;
        for c_out in [32, 64, 128, 256] {
            let conv = Conv2dConfig::new([c_in, c_out], [5, 5])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2))
                .init(&device);
            let params = || (conv.weight.val(), conv.bias.as_ref().map(|b| b.val()));
            compare(
                &format!("conv {c_in}→{c_out} at {side}"),
                [3, c_in, side, side],
                |x| conv2d(&conv, x),
                |x| conv.forward(x),
                params,
                &device,
            );
            c_in = c_out;
            side /= 2;
        }
        // The decoder's transposed layers: 5×5 with output padding 1, 6×6 without.
        for (c_in, c_out, k, pad_out) in [(256, 128, 5, 1), (128, 64, 5, 1), (64, 32, 6, 0), (32, 1, 6, 0)] {
            let deconv = ConvTranspose2dConfig::new([c_in, c_out], [k, k])
                .with_stride([2, 2])
                .with_padding([2, 2])
                .with_padding_out([pad_out, pad_out])
                .init(&device);
            let params = || (deconv.weight.val(), deconv.bias.as_ref().map(|b| b.val()));
            compare(
                &format!("deconv {c_in}→{c_out} k{k} at {side}"),
                [3, c_in, side, side],
                |x| conv_transpose2d(&deconv, x),
                |x| deconv.forward(x),
                params,
                &device,
            );
            side *= 2;
        }
    }

    #[test]
    fn an_odd_input_and_no_bias_match_too() {
        let device = Device::flex().autodiff();
        device.seed(5);
        let conv = Conv2dConfig::new([3, 4], [5, 5])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2))
            .with_bias(false)
            .init(&device);
        compare(
            "odd conv",
            [2, 3, 13, 11],
            |x| conv2d(&conv, x),
            |x| conv.forward(x),
            || (conv.weight.val(), None),
            &device,
        );
        let deconv = ConvTranspose2dConfig::new([4, 3], [6, 6]).with_stride([2, 2]).with_padding([2, 2]).init(&device);
        compare(
            "odd deconv",
            [2, 4, 7, 5],
            |x| conv_transpose2d(&deconv, x),
            |x| deconv.forward(x),
            || (deconv.weight.val(), deconv.bias.as_ref().map(|b| b.val())),
            &device,
        );
    }
}
