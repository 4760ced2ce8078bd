//! Multi-layer perceptrons: dense layers with activations, a forward pass that caches what the
//! backward pass needs, and a backward pass that returns parameter gradients and input gradients.
//!
//! Parameters live in one flat vector (layer by layer: weight `[out, in]` row-major, then bias
//! `[out]`), so optimizers, gradient clipping and target-network updates are loops over slices.

use crate::gemm::{gemm, GemmScratch, MatRef};
use crate::{Float, NnError};

/// Element-wise nonlinearity after a dense layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Tanh,
    Relu,
}

impl Activation {
    /// The name used in exported policies (`tanh`, `relu`, `identity`).
    pub fn name(self) -> &'static str {
        match self {
            Activation::Identity => "identity",
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
        }
    }
}

/// Shape and location of one dense layer inside the flat parameter vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layer {
    pub inputs: usize,
    pub outputs: usize,
    pub activation: Activation,
    /// Offset of the weight matrix `[outputs, inputs]` in the parameter vector.
    pub weight: usize,
    /// Offset of the bias `[outputs]` in the parameter vector.
    pub bias: usize,
}

/// An MLP: the layer shapes and the flat parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp<T: Float> {
    layers: Vec<Layer>,
    /// All weights and biases, see the module docs.
    pub params: Vec<T>,
}

/// Scratch memory for one batch size: every layer's output, kept by `forward` for `backward`.
#[derive(Debug, Clone)]
pub struct Workspace<T: Float> {
    capacity: usize,
    batch: usize,
    /// `acts[0]` is the input, `acts[l + 1]` the output of layer `l` (after its activation).
    acts: Vec<Vec<T>>,
    /// Two gradient buffers used alternately while walking back through the layers.
    grad_a: Vec<T>,
    grad_b: Vec<T>,
    gemm: GemmScratch<T>,
}

impl<T: Float> Workspace<T> {
    /// Largest batch this workspace holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

impl<T: Float> Mlp<T> {
    /// An MLP with layer widths `sizes` (input first) and one activation per layer, all parameters 0.
    pub fn new(sizes: &[usize], activations: &[Activation]) -> Result<Self, NnError> {
        if sizes.len() < 2 || activations.len() != sizes.len() - 1 || sizes.contains(&0) {
            return Err(NnError::Shape(format!(
                "need at least 2 positive sizes and one activation per layer, got sizes {sizes:?} and {} activations",
                activations.len()
            )));
        }
        let mut layers = Vec::with_capacity(activations.len());
        let mut off = 0;
        for (w, &activation) in sizes.windows(2).zip(activations) {
            let (inputs, outputs) = (w[0], w[1]);
            layers.push(Layer { inputs, outputs, activation, weight: off, bias: off + inputs * outputs });
            off += inputs * outputs + outputs;
        }
        Ok(Mlp { layers, params: vec![T::ZERO; off] })
    }

    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }
    pub fn input_dim(&self) -> usize {
        self.layers[0].inputs
    }
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }
    pub fn num_params(&self) -> usize {
        self.params.len()
    }
    /// Largest layer width, inputs included.
    fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.inputs.max(l.outputs)).max().unwrap_or(0)
    }

    /// Floating-point operations of one forward pass over `batch` rows (2 per multiply-add).
    pub fn forward_flops(&self, batch: usize) -> f64 {
        self.layers.iter().map(|l| 2.0 * (batch * l.inputs * l.outputs) as f64).sum()
    }

    /// Floating-point operations of a forward and a backward pass (parameter gradients, and input
    /// gradients for every layer but the first) over `batch` rows.
    pub fn train_flops(&self, batch: usize) -> f64 {
        let f = |l: &Layer| 2.0 * (batch * l.inputs * l.outputs) as f64;
        self.layers.iter().enumerate().map(|(k, l)| if k == 0 { 2.0 * f(l) } else { 3.0 * f(l) }).sum()
    }

    /// Scratch memory for batches of up to `capacity` rows.
    pub fn workspace(&self, capacity: usize) -> Workspace<T> {
        let mut acts = vec![vec![T::ZERO; capacity * self.input_dim()]];
        acts.extend(self.layers.iter().map(|l| vec![T::ZERO; capacity * l.outputs]));
        let g = capacity * self.max_width();
        let mut ws = Workspace {
            capacity,
            batch: 0,
            acts,
            grad_a: vec![T::ZERO; g],
            grad_b: vec![T::ZERO; g],
            gemm: GemmScratch::default(),
        };
        ws.gemm.reserve(capacity, self.max_width());
        ws
    }

    /// Forward pass of `x` (`batch × input_dim`, row-major); returns the output (`batch × output_dim`)
    /// and keeps every layer's output in `ws` for [`Mlp::backward`]. Allocates nothing.
    pub fn forward<'w>(&self, ws: &'w mut Workspace<T>, x: &[T]) -> Result<&'w [T], NnError> {
        let batch = x.len() / self.input_dim();
        if batch * self.input_dim() != x.len()
            || batch == 0
            || batch > ws.capacity
            || ws.acts.len() != self.layers.len() + 1
        {
            return Err(NnError::Shape(format!(
                "input of {} values is not a batch of 1..={} rows of {} (or the workspace is for another net)",
                x.len(),
                ws.capacity,
                self.input_dim()
            )));
        }
        ws.batch = batch;
        ws.acts[0][..x.len()].copy_from_slice(x);
        for (l, layer) in self.layers.iter().enumerate() {
            let (head, tail) = ws.acts.split_at_mut(l + 1);
            let input = &head[l][..batch * layer.inputs];
            let out = &mut tail[0][..batch * layer.outputs];
            self.dense_forward(layer, input, out, batch, &mut ws.gemm);
        }
        Ok(&ws.acts[self.layers.len()][..batch * self.output_dim()])
    }

    fn dense_forward(&self, layer: &Layer, input: &[T], out: &mut [T], batch: usize, scratch: &mut GemmScratch<T>) {
        let (i, o) = (layer.inputs, layer.outputs);
        let w = &self.params[layer.weight..layer.weight + i * o];
        let b = &self.params[layer.bias..layer.bias + o];
        for row in out.chunks_exact_mut(o) {
            row.copy_from_slice(b);
        }
        // out[batch×o] += input[batch×i] · Wᵀ, W stored [o×i].
        let x = MatRef { data: input, rs: i, cs: 1 };
        let wt = MatRef { data: w, rs: 1, cs: i };
        gemm(scratch, batch, i, o, x, wt, out, o, true);
        match layer.activation {
            Activation::Identity => {}
            Activation::Tanh => crate::float::tanh_in_place(out),
            Activation::Relu => out.iter_mut().for_each(|v| *v = v.max(T::ZERO)),
        }
    }

    /// Backward pass for the batch of the last [`Mlp::forward`] on `ws`, given `dy = ∂L/∂output`.
    ///
    /// Writes `∂L/∂params` into `grads` (overwriting; same layout as `params`) when given, and
    /// `∂L/∂input` into `dx` when given (what an actor trained through a critic needs). Allocates
    /// nothing.
    pub fn backward(
        &self,
        ws: &mut Workspace<T>,
        dy: &[T],
        mut grads: Option<&mut [T]>,
        mut dx: Option<&mut [T]>,
    ) -> Result<(), NnError> {
        let batch = ws.batch;
        if batch == 0 || dy.len() != batch * self.output_dim() {
            return Err(NnError::Shape(format!(
                "dy has {} values, expected {} (run forward first)",
                dy.len(),
                batch * self.output_dim()
            )));
        }
        if grads.as_ref().is_some_and(|g| g.len() != self.params.len()) {
            return Err(NnError::Shape(format!("grads must have {} values", self.params.len())));
        }
        if dx.as_ref().is_some_and(|d| d.len() != batch * self.input_dim()) {
            return Err(NnError::Shape(format!("dx must have {} values", batch * self.input_dim())));
        }
        let Workspace { acts, grad_a, grad_b, gemm: scratch, .. } = ws;
        // `cur` holds ∂L/∂(layer output after activation), then in place ∂L/∂(pre-activation).
        let (mut cur, mut next) = (&mut grad_a[..], &mut grad_b[..]);
        cur[..dy.len()].copy_from_slice(dy);
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let (i, o) = (layer.inputs, layer.outputs);
            let out = &acts[l + 1][..batch * o];
            let dz = &mut cur[..batch * o];
            match layer.activation {
                Activation::Identity => {}
                Activation::Tanh => dz.iter_mut().zip(out).for_each(|(g, &a)| *g *= T::ONE - a * a),
                // A select, not a conditional store: it vectorizes and never mispredicts (a ReLU
                // mask is a coin flip per unit).
                Activation::Relu => {
                    dz.iter_mut().zip(out).for_each(|(g, &a)| *g = if a > T::ZERO { *g } else { T::ZERO })
                }
            }
            let input = &acts[l][..batch * i];
            if let Some(g) = grads.as_deref_mut() {
                let (gw, gb) = g[layer.weight..layer.bias + o].split_at_mut(i * o);
                // dW[o×i] = dZᵀ[o×batch] · input[batch×i]
                let dzt = MatRef { data: &*dz, rs: 1, cs: o };
                gemm(scratch, o, batch, i, dzt, MatRef { data: input, rs: i, cs: 1 }, gw, i, false);
                gb.fill(T::ZERO);
                for row in dz.chunks_exact(o) {
                    gb.iter_mut().zip(row).for_each(|(b, &d)| *b += d);
                }
            }
            // dInput[batch×i] = dZ[batch×o] · W[o×i]: into `next` for the layer below, or into `dx`.
            let w = &self.params[layer.weight..layer.weight + i * o];
            let dst: &mut [T] = if l > 0 {
                &mut next[..batch * i]
            } else if let Some(d) = dx.as_deref_mut() {
                d
            } else {
                break;
            };
            gemm(
                scratch,
                batch,
                o,
                i,
                MatRef { data: &*dz, rs: o, cs: 1 },
                MatRef { data: w, rs: i, cs: 1 },
                dst,
                i,
                false,
            );
            std::mem::swap(&mut cur, &mut next);
        }
        Ok(())
    }
}
