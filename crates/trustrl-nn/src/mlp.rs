//! Multi-layer perceptrons: dense layers with activations, a forward pass that caches what the
//! backward pass needs, and a backward pass that returns parameter gradients and input gradients.
//!
//! Parameters live in one flat vector (layer by layer: weight `[out, in]` row-major, then bias
//! `[out]`), so optimizers, gradient clipping and target-network updates are loops over slices.

use crate::gemm::{gemm_on, GemmScratch, MatRef};
use crate::team::{Shared, Team};
use crate::{Float, NnError};
use std::sync::Arc;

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
    /// Threads the large products are split over (none: this thread alone).
    team: Option<Arc<Team>>,
    /// One GEMM scratch per team thread, for passes split by rows.
    part_scratch: Vec<GemmScratch<T>>,
    /// The layers' output buffers, as the threads of a row-split pass see them (refilled per pass).
    act_ptrs: Vec<Shared<*mut T>>,
}

/// Smallest batch whose passes are split over a workspace's team (by rows forward, by tiles of
/// each product backward). Splitting one network's passes makes both cores read its weights, so
/// every optimizer step then moves the weights' cache lines between the cores; below a few hundred
/// FLOPs per weight (batch 64: 2.5× slower Adam steps in DQN) that costs more than the second core
/// saves. At any batch, a large layer's weight and input gradients are computed side by side (see
/// [`Mlp::backward`]), which reads no weight on the second core.
pub const SPLIT_MIN_BATCH: usize = 128;

/// Rows `[r0, r1)` of part `p` of `parts` over `batch` rows, in multiples of 8 (so that no part is
/// small enough to take a different GEMM path than the whole batch would).
fn part_rows(batch: usize, parts: usize, p: usize) -> (usize, usize) {
    let blocks = batch / 8;
    let r0 = blocks * p / parts * 8;
    let r1 = if p + 1 == parts { batch } else { blocks * (p + 1) / parts * 8 };
    (r0, r1)
}

impl<T: Float> Workspace<T> {
    /// Largest batch this workspace holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The output of the last [`Mlp::forward`] on this workspace (`batch × output_dim`).
    pub fn output(&self) -> &[T] {
        let last = self.acts.last().map_or(&[][..], |a| &a[..]);
        &last[..last.len() / self.capacity.max(1) * self.batch]
    }

    /// Splits this workspace's large products over `team` (or runs them on the calling thread
    /// with `None`, the default). Results are bitwise the same either way.
    pub fn set_team(&mut self, team: Option<Arc<Team>>) {
        let threads = team.as_ref().map_or(0, |t| t.threads());
        self.part_scratch = (0..threads)
            .map(|_| {
                let mut s = self.gemm.clone();
                s.reserve(self.capacity, self.acts.iter().map(|a| a.len() / self.capacity.max(1)).max().unwrap_or(1));
                s
            })
            .collect();
        self.act_ptrs = Vec::with_capacity(self.acts.len());
        self.team = team;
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
            team: None,
            part_scratch: Vec::new(),
            act_ptrs: Vec::new(),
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
        // With a team, a large batch is split by rows and each thread runs every layer on its
        // rows: rows are independent in a forward pass, and each thread's rows stay in its cache.
        let team = ws.team.as_deref().filter(|t| {
            t.threads() > 1
                && batch >= SPLIT_MIN_BATCH
                && self.forward_flops(batch) >= 2.0 * crate::gemm::SPLIT_FLOPS as f64
        });
        if let Some(team) = team {
            let parts = team.threads().min(batch / 8);
            ws.act_ptrs.clear();
            ws.act_ptrs.extend(ws.acts.iter_mut().map(|a| Shared(a.as_mut_ptr())));
            let (acts, scratch) = (&ws.act_ptrs, Shared(ws.part_scratch.as_mut_ptr()));
            team.run(&|p| {
                if p >= parts {
                    return;
                }
                let (r0, r1) = part_rows(batch, parts, p);
                // SAFETY: part `p` alone uses scratch `p` and rows [r0, r1) of every layer's
                // buffer (each holds `capacity ≥ batch` rows); `run` returns after every part.
                let scratch = unsafe { &mut *scratch.get().add(p) };
                for (l, layer) in self.layers.iter().enumerate() {
                    let (i, o) = (layer.inputs, layer.outputs);
                    let input = unsafe { std::slice::from_raw_parts(acts[l].get().add(r0 * i), (r1 - r0) * i) };
                    let out = unsafe { std::slice::from_raw_parts_mut(acts[l + 1].get().add(r0 * o), (r1 - r0) * o) };
                    self.dense_forward(layer, input, out, r1 - r0, scratch, None);
                }
            });
            return Ok(&ws.acts[self.layers.len()][..batch * self.output_dim()]);
        }
        for (l, layer) in self.layers.iter().enumerate() {
            let (head, tail) = ws.acts.split_at_mut(l + 1);
            let input = &head[l][..batch * layer.inputs];
            let out = &mut tail[0][..batch * layer.outputs];
            self.dense_forward(layer, input, out, batch, &mut ws.gemm, None);
        }
        Ok(&ws.acts[self.layers.len()][..batch * self.output_dim()])
    }

    fn dense_forward(
        &self,
        layer: &Layer,
        input: &[T],
        out: &mut [T],
        batch: usize,
        scratch: &mut GemmScratch<T>,
        team: Option<&Team>,
    ) {
        let (i, o) = (layer.inputs, layer.outputs);
        let w = &self.params[layer.weight..layer.weight + i * o];
        let b = &self.params[layer.bias..layer.bias + o];
        // out[batch×o] = input[batch×i] · Wᵀ (W stored [o×i]), then bias and activation in one
        // pass: `t + b` is `b + t`, the sum a bias-initialized accumulating product would make.
        let x = MatRef { data: input, rs: i, cs: 1 };
        let wt = MatRef { data: w, rs: 1, cs: i };
        gemm_on(team, scratch, batch, i, o, x, wt, out, o, false);
        let act = layer.activation;
        crate::float::wide(
            #[inline(always)]
            || {
                for row in out.chunks_exact_mut(o) {
                    let row = row.iter_mut().zip(b);
                    match act {
                        Activation::Identity => row.for_each(|(v, &bj)| *v += bj),
                        Activation::Tanh => row.for_each(|(v, &bj)| *v = (*v + bj).tanh_act()),
                        Activation::Relu => row.for_each(|(v, &bj)| *v = (*v + bj).max(T::ZERO)),
                    }
                }
            },
        );
    }

    /// Backward pass for the batch of the last [`Mlp::forward`] on `ws`, given `dy = ∂L/∂output`.
    ///
    /// Writes `∂L/∂params` into `grads` (overwriting; same layout as `params`) when given, and
    /// `∂L/∂input` into `dx` when given (what an actor trained through a critic needs). Allocates
    /// nothing. With a team on `ws`, a layer whose products reach [`crate::gemm::SPLIT_FLOPS`]
    /// computes its weight gradient on a worker while this thread computes its input gradient.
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
        let Workspace { acts, grad_a, grad_b, gemm: scratch, team, part_scratch, .. } = ws;
        // A large layer's two gradient products (∂W, ∂input) run side by side on a team, each whole
        // on one thread: the result is the same, and only the layer's input and ∂Z are read on
        // both cores (splitting each product would share the weights too, and at small batches
        // every optimizer step would then move them between the cores). Products computed alone
        // are split over the team at large batches.
        let pair = team.as_deref().filter(|t| t.threads() > 1);
        let team = team.as_deref().filter(|_| batch >= SPLIT_MIN_BATCH);
        // `cur` holds ∂L/∂(layer output after activation), then in place ∂L/∂(pre-activation).
        let (mut cur, mut next) = (&mut grad_a[..], &mut grad_b[..]);
        cur[..dy.len()].copy_from_slice(dy);
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let (i, o) = (layer.inputs, layer.outputs);
            let out = &acts[l + 1][..batch * o];
            let dz = &mut cur[..batch * o];
            crate::float::wide(
                #[inline(always)]
                || match layer.activation {
                    Activation::Identity => {}
                    Activation::Tanh => dz.iter_mut().zip(out).for_each(|(g, &a)| *g *= T::ONE - a * a),
                    // A select, not a conditional store: it vectorizes and never mispredicts (a ReLU
                    // mask is a coin flip per unit).
                    Activation::Relu => {
                        dz.iter_mut().zip(out).for_each(|(g, &a)| *g = if a > T::ZERO { *g } else { T::ZERO })
                    }
                },
            );
            let (input, dz) = (&acts[l][..batch * i], &*dz);
            // dW[o×i] = dZᵀ[o×batch] · input[batch×i], and the bias gradient (column sums of dZ).
            let weight_grads = |g: &mut [T], scratch: &mut GemmScratch<T>, team: Option<&Team>| {
                let (gw, gb) = g[layer.weight..layer.bias + o].split_at_mut(i * o);
                let dzt = MatRef { data: dz, rs: 1, cs: o };
                gemm_on(team, scratch, o, batch, i, dzt, MatRef { data: input, rs: i, cs: 1 }, gw, i, false);
                gb.fill(T::ZERO);
                crate::float::wide(
                    #[inline(always)]
                    || {
                        for row in dz.chunks_exact(o) {
                            gb.iter_mut().zip(row).for_each(|(b, &d)| *b += d);
                        }
                    },
                );
            };
            // dInput[batch×i] = dZ[batch×o] · W[o×i]: into `next` for the layer below, or into `dx`.
            let w = &self.params[layer.weight..layer.weight + i * o];
            let input_grads = |dst: &mut [T], scratch: &mut GemmScratch<T>, team: Option<&Team>| {
                let (dzr, wr) = (MatRef { data: dz, rs: o, cs: 1 }, MatRef { data: w, rs: i, cs: 1 });
                gemm_on(team, scratch, batch, o, i, dzr, wr, dst, i, false);
            };
            let dst: Option<&mut [T]> = if l > 0 { Some(&mut next[..batch * i]) } else { dx.as_deref_mut() };
            match (grads.as_deref_mut(), dst, pair) {
                (Some(g), Some(dst), Some(pair)) if 2 * batch * i * o >= crate::gemm::SPLIT_FLOPS => {
                    let s1 = &mut part_scratch[1];
                    pair.join(|| input_grads(dst, scratch, None), || weight_grads(g, s1, None));
                }
                (g, dst, _) => {
                    if let Some(g) = g {
                        weight_grads(g, scratch, team);
                    }
                    match dst {
                        Some(dst) => input_grads(dst, scratch, team),
                        None => break,
                    }
                }
            }
            std::mem::swap(&mut cur, &mut next);
        }
        Ok(())
    }
}
