//! CliffWalking-v1 (Sutton & Barto, Example 6.6): a 4×12 grid, start bottom-left, goal bottom-right,
//! the cells between them are a cliff (−100 and back to start). Port of Gymnasium 1.4.0 `cliffwalking.py`.

use super::{Outcome, Table, Tabular, TabularModel};
use crate::physical_params;

physical_params! {
    /// CliffWalking's dynamics.
    pub struct CliffWalkingParams {
        /// Probability that a move goes where intended, default 1 (Gymnasium's CliffWalking-v1). Below 1,
        /// each perpendicular direction gets half the rest (Gymnasium's slippery variant is 1/3 each).
        success_rate: 1.0, [0.0, 1.0], "probability a move goes where intended";
    }
}

const ROWS: usize = 4;
const COLS: usize = 12;
const START: usize = 3 * COLS;
/// UP, RIGHT, DOWN, LEFT as (row, col) deltas.
const MOVES: [(isize, isize); 4] = [(-1, 0), (0, 1), (1, 0), (0, -1)];

/// The CliffWalking MDP.
#[derive(Debug, Clone, Default)]
pub struct CliffWalkingModel;

/// CliffWalking-v1: observation = `row * 12 + col`, actions 0 up, 1 right, 2 down, 3 left.
pub type CliffWalking = Tabular<CliffWalkingModel>;

impl CliffWalking {
    pub fn new() -> Self {
        Tabular::from_model(CliffWalkingModel)
    }
}

impl Default for CliffWalking {
    fn default() -> Self {
        Self::new()
    }
}

impl TabularModel for CliffWalkingModel {
    type Params = CliffWalkingParams;

    fn build(&self, params: &CliffWalkingParams) -> Table {
        let mut t = Table::new(ROWS * COLS, 4);
        t.isd[START] = 1.0;
        let sr = params.success_rate;
        for s in 0..ROWS * COLS {
            let (r, c) = ((s / COLS) as isize, (s % COLS) as isize);
            for a in 0..4 {
                let deltas: Vec<(usize, f64)> = if sr == 1.0 {
                    vec![(a, 1.0)]
                } else {
                    vec![((a + 3) % 4, (1.0 - sr) / 2.0), (a, sr), ((a + 1) % 4, (1.0 - sr) / 2.0)]
                };
                for (m, prob) in deltas {
                    let nr = (r + MOVES[m].0).clamp(0, ROWS as isize - 1) as usize;
                    let nc = (c + MOVES[m].1).clamp(0, COLS as isize - 1) as usize;
                    let o = if nr == ROWS - 1 && (1..COLS - 1).contains(&nc) {
                        Outcome { prob, next_state: START, reward: -100.0, terminated: false }
                    } else {
                        let terminated = nr == ROWS - 1 && nc == COLS - 1;
                        Outcome { prob, next_state: nr * COLS + nc, reward: -1.0, terminated }
                    };
                    t.push(s, a, o);
                }
            }
        }
        t
    }
}
