//! Hyperparameter schedules (SB3 zoo's constant and `lin_X`), shared by every learner.

use serde::{Deserialize, Serialize};

/// How a hyperparameter changes over training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Fixed.
    #[default]
    Constant,
    /// Linearly from its value to 0 over training (SB3 zoo's `lin_X`).
    Linear,
}

impl Schedule {
    /// The value at `progress_remaining` (1 at the start of training, 0 at the end).
    pub fn at(self, value: f64, progress_remaining: f64) -> f64 {
        match self {
            Schedule::Constant => value,
            Schedule::Linear => value * progress_remaining,
        }
    }
}
