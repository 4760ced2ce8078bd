//! FrozenLake-v1 and FrozenLake8x8-v1: cross a frozen lake from S to G without falling into a hole H;
//! on slippery ice a move may slide sideways. Port of Gymnasium 1.4.0 `frozen_lake.py`.

use super::{Outcome, Table, Tabular, TabularModel};
use crate::physical_params;

physical_params! {
    /// FrozenLake's dynamics.
    pub struct FrozenLakeParams {
        /// Probability that a move on slippery ice goes where intended, default 1/3; each perpendicular
        /// direction gets half the rest. Ignored when the model is not slippery.
        success_rate: 1.0 / 3.0, [0.0, 1.0], "probability a slippery move goes where intended";
    }
}

/// Gymnasium's "4x4" map.
pub const MAP_4X4: [&str; 4] = ["SFFF", "FHFH", "FFFH", "HFFG"];
/// Gymnasium's "8x8" map.
pub const MAP_8X8: [&str; 8] =
    ["SFFFFFFF", "FFFFFFFF", "FFFHFFFF", "FFFFFHFF", "FFFHFFFF", "FHHFFFHF", "FHFFHFHF", "FFFHFFFG"];

/// A FrozenLake map and whether its ice is slippery.
#[derive(Debug, Clone)]
pub struct FrozenLakeModel {
    pub desc: Vec<Vec<u8>>,
    pub is_slippery: bool,
}

/// FrozenLake: observation = `row * ncol + col`, actions 0 left, 1 down, 2 right, 3 up.
pub type FrozenLake = Tabular<FrozenLakeModel>;

impl FrozenLake {
    /// A lake from map rows of `S`, `F`, `H`, `G`.
    pub fn with_map(rows: &[&str], is_slippery: bool) -> Self {
        Tabular::from_model(FrozenLakeModel { desc: rows.iter().map(|r| r.as_bytes().to_vec()).collect(), is_slippery })
    }
    /// FrozenLake-v1 (4×4).
    pub fn new_4x4(is_slippery: bool) -> Self {
        Self::with_map(&MAP_4X4, is_slippery)
    }
    /// FrozenLake8x8-v1.
    pub fn new_8x8(is_slippery: bool) -> Self {
        Self::with_map(&MAP_8X8, is_slippery)
    }
}

impl TabularModel for FrozenLakeModel {
    type Params = FrozenLakeParams;

    fn build(&self, params: &FrozenLakeParams) -> Table {
        let nrow = self.desc.len();
        let ncol = self.desc.first().map_or(0, |r| r.len());
        let mut t = Table::new(nrow * ncol, 4);
        let starts = self.desc.iter().flatten().filter(|&&c| c == b'S').count() as f64;
        for (i, &c) in self.desc.iter().flatten().enumerate() {
            t.isd[i] = if c == b'S' { 1.0 / starts } else { 0.0 };
        }
        let success_rate = params.success_rate;
        let fail_rate = (1.0 - success_rate) / 2.0;
        let inc = |row: usize, col: usize, a: usize| match a {
            0 => (row, col.saturating_sub(1)),
            1 => ((row + 1).min(nrow - 1), col),
            2 => (row, (col + 1).min(ncol - 1)),
            _ => (row.saturating_sub(1), col),
        };
        let outcome = |row: usize, col: usize, a: usize, prob: f64| {
            let (nr, nc) = inc(row, col, a);
            let letter = self.desc[nr][nc];
            let reward = if letter == b'G' { 1.0 } else { 0.0 };
            Outcome { prob, next_state: nr * ncol + nc, reward, terminated: letter == b'G' || letter == b'H' }
        };
        for row in 0..nrow {
            for col in 0..ncol {
                let s = row * ncol + col;
                for a in 0..4 {
                    let letter = self.desc[row][col];
                    if letter == b'G' || letter == b'H' {
                        t.push(s, a, Outcome { prob: 1.0, next_state: s, reward: 0.0, terminated: true });
                    } else if self.is_slippery {
                        for b in [(a + 3) % 4, a, (a + 1) % 4] {
                            t.push(s, a, outcome(row, col, b, if b == a { success_rate } else { fail_rate }));
                        }
                    } else {
                        t.push(s, a, outcome(row, col, a, 1.0));
                    }
                }
            }
        }
        t
    }
}
