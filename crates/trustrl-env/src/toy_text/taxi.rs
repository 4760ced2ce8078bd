//! Taxi-v4 (Dietterich 2000): pick up a passenger at one of four stands and drop them at another on a
//! 5×5 grid with walls. Port of Gymnasium 1.4.0 `taxi.py`, including its rainy variant; the
//! "fickle passenger" option is not ported.

use super::{Outcome, Table, Tabular, TabularModel};
use crate::physical_params;

physical_params! {
    /// Taxi's dynamics.
    pub struct TaxiParams {
        /// In the rainy variant, probability that a move goes where intended, default 0.8; each
        /// perpendicular direction gets half the rest. Ignored when the model is not rainy.
        rainy_probability: 0.8, [0.0, 1.0], "probability a rainy move goes where intended";
    }
}

const MAP: [&[u8]; 7] =
    [b"+---------+", b"|R: | : :G|", b"| : | : : |", b"| : : : : |", b"| | : | : |", b"|Y| : |B: |", b"+---------+"];
const LOCS: [(usize, usize); 4] = [(0, 0), (0, 4), (4, 0), (4, 3)];
const MAX_ROW: usize = 4;
const MAX_COL: usize = 4;

/// Whether the Taxi's moves are deterministic (dry) or may slide (rainy).
#[derive(Debug, Clone, Default)]
pub struct TaxiModel {
    pub is_rainy: bool,
}

/// Taxi-v4: observation `((row * 5 + col) * 5 + passenger) * 4 + destination`; actions 0 south,
/// 1 north, 2 east, 3 west, 4 pickup, 5 dropoff. `Info::action_mask` is set on every step.
pub type Taxi = Tabular<TaxiModel>;

impl Taxi {
    pub fn new() -> Self {
        Tabular::from_model(TaxiModel::default())
    }
}

impl Default for Taxi {
    fn default() -> Self {
        Self::new()
    }
}

/// Encodes `(row, col, passenger, destination)` as Gymnasium does.
pub fn encode(row: usize, col: usize, pass: usize, dest: usize) -> usize {
    ((row * 5 + col) * 5 + pass) * 4 + dest
}

/// Inverse of [`encode`].
pub fn decode(s: usize) -> (usize, usize, usize, usize) {
    (s / 100, (s / 20) % 5, (s / 4) % 5, s % 4)
}

fn open(row: usize, c: usize) -> bool {
    MAP[1 + row][c] == b':'
}

fn pickup(loc: (usize, usize), pass: usize, reward: f64) -> (usize, f64) {
    if pass < 4 && loc == LOCS[pass] {
        (4, reward)
    } else {
        (pass, -10.0)
    }
}

fn dropoff(loc: (usize, usize), pass: usize, dest: usize, reward: f64) -> (usize, f64, bool) {
    if loc == LOCS[dest] && pass == 4 {
        (dest, 20.0, true)
    } else if pass == 4 {
        match LOCS.iter().position(|&l| l == loc) {
            Some(i) => (i, reward, false),
            None => (pass, -10.0, false),
        }
    } else {
        (pass, -10.0, false)
    }
}

/// Gymnasium's `_calc_new_position` for the lateral outcomes of a rainy move.
fn lateral(row: usize, col: usize, (dr, dc): (isize, isize)) -> (usize, usize) {
    let nr = (row as isize + dr).clamp(0, MAX_ROW as isize) as usize;
    let nc = (col as isize + dc).clamp(0, MAX_COL as isize) as usize;
    if dc == 1 && !open(nr, 2 * nc) {
        return (row, col);
    }
    if dc == -1 && !open(nr, 2 * nc + 2) {
        return (row, col);
    }
    (nr, nc)
}

impl TabularModel for TaxiModel {
    type Params = TaxiParams;

    fn build(&self, params: &TaxiParams) -> Table {
        let mut t = Table::new(500, 6);
        let mut count = 0.0;
        for row in 0..5 {
            for col in 0..5 {
                for pass in 0..5 {
                    for dest in 0..4 {
                        let s = encode(row, col, pass, dest);
                        if pass < 4 && pass != dest {
                            t.isd[s] += 1.0;
                            count += 1.0;
                        }
                        for a in 0..6 {
                            if self.is_rainy {
                                rainy(&mut t, params.rainy_probability, row, col, pass, dest, a);
                            } else {
                                dry(&mut t, row, col, pass, dest, a);
                            }
                        }
                    }
                }
            }
        }
        for p in &mut t.isd {
            *p /= count;
        }
        t
    }

    fn action_mask(&self, s: usize) -> Option<u64> {
        let (row, col, pass, dest) = decode(s);
        let mut m = 0u64;
        m |= (row < 4) as u64;
        m |= ((row > 0) as u64) << 1;
        m |= ((col < 4 && open(row, 2 * col + 2)) as u64) << 2;
        m |= ((col > 0 && open(row, 2 * col)) as u64) << 3;
        m |= ((pass < 4 && (row, col) == LOCS[pass]) as u64) << 4;
        m |= ((pass == 4 && ((row, col) == LOCS[dest] || LOCS.contains(&(row, col)))) as u64) << 5;
        Some(m)
    }
}

fn dry(t: &mut Table, row: usize, col: usize, pass: usize, dest: usize, a: usize) {
    let (mut nr, mut nc, mut np) = (row, col, pass);
    let mut reward = -1.0;
    let mut terminated = false;
    if a == 0 {
        nr = (row + 1).min(MAX_ROW);
    } else if a == 1 {
        nr = row.saturating_sub(1);
    }
    if a == 2 && open(row, 2 * col + 2) {
        nc = (col + 1).min(MAX_COL);
    } else if a == 3 && open(row, 2 * col) {
        nc = col.saturating_sub(1);
    } else if a == 4 {
        (np, reward) = pickup((row, col), np, reward);
    } else if a == 5 {
        (np, reward, terminated) = dropoff((row, col), np, dest, reward);
    }
    t.push(
        encode(row, col, pass, dest),
        a,
        Outcome { prob: 1.0, next_state: encode(nr, nc, np, dest), reward, terminated },
    );
}

fn rainy(t: &mut Table, p_move: f64, row: usize, col: usize, pass: usize, dest: usize, a: usize) {
    const MOVES: [[(isize, isize); 3]; 4] =
        [[(1, 0), (0, 1), (0, -1)], [(-1, 0), (0, -1), (0, 1)], [(0, 1), (-1, 0), (1, 0)], [(0, -1), (1, 0), (-1, 0)]];
    let s = encode(row, col, pass, dest);
    let (mut nr, mut nc, mut np) = (row, col, pass);
    let (mut left, mut right) = ((row, col), (row, col));
    let mut reward = -1.0;
    let mut terminated = false;
    let can_move = (a == 0 && row < MAX_ROW)
        || (a == 1 && row > 0)
        || (a == 2 && open(row, 2 * col + 2))
        || (a == 3 && open(row, 2 * col));
    if can_move {
        let (dr, dc) = MOVES[a][0];
        nr = (row as isize + dr).clamp(0, MAX_ROW as isize) as usize;
        nc = (col as isize + dc).clamp(0, MAX_COL as isize) as usize;
        left = lateral(row, col, MOVES[a][1]);
        right = lateral(row, col, MOVES[a][2]);
    } else if a == 4 {
        (np, reward) = pickup((row, col), np, reward);
    } else if a == 5 {
        (np, reward, terminated) = dropoff((row, col), np, dest, reward);
    }
    let intended = encode(nr, nc, np, dest);
    if a <= 3 {
        let lateral_p = (1.0 - p_move) / 2.0;
        t.push(s, a, Outcome { prob: p_move, next_state: intended, reward: -1.0, terminated });
        t.push(
            s,
            a,
            Outcome { prob: lateral_p, next_state: encode(left.0, left.1, np, dest), reward: -1.0, terminated },
        );
        t.push(
            s,
            a,
            Outcome { prob: lateral_p, next_state: encode(right.0, right.1, np, dest), reward: -1.0, terminated },
        );
    } else {
        t.push(s, a, Outcome { prob: 1.0, next_state: intended, reward, terminated });
    }
}
