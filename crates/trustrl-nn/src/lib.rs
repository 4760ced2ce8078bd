//! # trustrl-nn
//!
//! trustrl's small, allocation-free MLP engine. On the 64-wide networks most RL on a CPU uses, the
//! general frameworks spend most of an update on per-op overhead; this engine is a few dense layers
//! over a GEMM kernel with all memory allocated up front.
//!
//! Principal types: [`Mlp`] (layer shapes + one flat parameter vector) with [`Mlp::forward`] and
//! [`Mlp::backward`] (parameter **and** input gradients) over a [`Workspace`] sized for a batch;
//! [`Adam`], [`RmsProp`] (behind [`Optimizer`]), [`clip_grad_norm`], [`hard_update`],
//! [`polyak_update`] over flat slices; orthogonal and PyTorch-default initialization; FLOP counts
//! for reporting ([`Mlp::train_flops`]); [`mod@bench`], the update benchmarks behind `trustrl bench nn`.
//! Generic over [`Float`] (`f32` to train, `f64` for gradient checks).
//!
//! Two cores: a [`Team`] of persistent threads ([`Team::run`], [`Team::join`], [`join`]) that a
//! [`Workspace`] ([`Workspace::set_team`]) and the optimizers ([`Adam::step_on`],
//! [`clip_grad_norm_on`]) split work over: GEMM products by blocks of output tiles, forward passes
//! by rows, optimizer passes by fixed blocks of parameters; learners run independent networks side
//! by side with [`join`]. Every split leaves each value's arithmetic as on one thread, so results
//! are bitwise the same on any team (`tests/threads.rs`). Splits happen only where they pay: a
//! product is split at [`gemm::SPLIT_FLOPS`] and [`SPLIT_MIN_BATCH`] rows; at any batch, a layer
//! whose products reach [`gemm::SPLIT_FLOPS`] computes its weight and input gradients side by side
//! ([`Mlp::backward`]).
//!
//! GEMM: [`gemm`], our own register-tiled kernel (AVX-512 or AVX2+FMA, chosen at run time). Both
//! pure-Rust GEMM crates measured here (`matrixmultiply` 0.3, `gemm` 0.19; 69–75 GFLOP/s
//! single-threaded on 256³ and 64³ products on this machine) allocate their packing buffers on every
//! call, which an allocation-free update cannot have; ours keeps its scratch in the [`Workspace`].

pub mod bench;
mod float;
pub mod gemm;
mod init;
mod mlp;
mod optim;
mod team;

pub use float::Float;
pub use init::{normal, orthogonal};
pub use mlp::{Activation, Layer, Mlp, Workspace, SPLIT_MIN_BATCH};
pub use optim::{
    clip_grad_norm, clip_grad_norm_on, grad_norm, grad_norm_on, hard_update, polyak_update, Adam, Optimizer, RmsProp,
};
pub use team::{join, Team};

/// Errors of the engine: shapes that do not fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NnError {
    #[error("shape mismatch: {0}")]
    Shape(String),
}
