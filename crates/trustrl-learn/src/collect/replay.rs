//! The replay buffer every off-policy learner shares (DQN, DDPG, TD3, SAC): a ring of fixed capacity,
//! allocated once, sampled uniformly with replacement. Only termination is stored as "done":
//! truncated transitions keep bootstrapping from their next observation. Each transition also keeps
//! the records safety layers add ([`Flags`]: intervened, catastrophe).

use crate::alloc::{checked_len, try_vec};
use crate::collect::Flags;
use crate::runner::checkpoint::{Array, Checkpoint};
use crate::LearnError;
use rand::Rng;

/// Transitions `(obs, action, reward, cost, next_obs, terminated)`; actions are `act_dim` floats (a
/// discrete action is stored as its index).
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    costs: Vec<f32>,
    /// [`Flags`] as bits, and the next observation's action mask (all ones: none given).
    flags: Vec<u8>,
    next_masks: Vec<u64>,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions (at least 1); an error, not an abort, when the
    /// memory cannot be had (the capacity is the user's `buffer_size`).
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self, LearnError> {
        let capacity = capacity.max(1);
        let what = |part: &str| format!("the replay buffer's {part} ({capacity} transitions; lower buffer_size)");
        let floats = |dim: usize, part: &str| try_vec(checked_len(capacity, dim, &what(part))?, 0.0, &what(part));
        Ok(ReplayBuffer {
            obs_dim,
            act_dim,
            capacity,
            len: 0,
            next: 0,
            obs: floats(obs_dim, "observations")?,
            next_obs: floats(obs_dim, "next observations")?,
            actions: floats(act_dim, "actions")?,
            rewards: floats(1, "rewards")?,
            costs: floats(1, "costs")?,
            flags: try_vec(capacity, 0, &what("flags"))?,
            next_masks: try_vec(capacity, u64::MAX, &what("action masks"))?,
        })
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// Stores a transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, cost: f32, next_obs: &[f32], flags: Flags) {
        let (i, d, a) = (self.next, self.obs_dim, self.act_dim);
        self.obs[i * d..(i + 1) * d].copy_from_slice(obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(next_obs);
        self.actions[i * a..(i + 1) * a].copy_from_slice(action);
        self.rewards[i] = reward;
        self.costs[i] = cost;
        self.flags[i] = flags.bits();
        self.next_masks[i] = flags.next_mask.unwrap_or(u64::MAX);
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }
    /// Fills `idx` with uniform draws (with replacement) from the stored transitions.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, idx: &mut [usize]) {
        for k in idx.iter_mut() {
            *k = rng.random_range(0..self.len.max(1));
        }
    }
    /// Copies transitions `idx` into minibatch rows.
    pub fn gather(&self, idx: &[usize], obs: &mut [f32], actions: &mut [f32], next_obs: &mut [f32]) {
        let (d, a) = (self.obs_dim, self.act_dim);
        for (j, &k) in idx.iter().enumerate() {
            obs[j * d..(j + 1) * d].copy_from_slice(&self.obs[k * d..(k + 1) * d]);
            next_obs[j * d..(j + 1) * d].copy_from_slice(&self.next_obs[k * d..(k + 1) * d]);
            actions[j * a..(j + 1) * a].copy_from_slice(&self.actions[k * a..(k + 1) * a]);
        }
    }
    /// Reward and termination flag of transition `k`.
    pub fn reward_terminated(&self, k: usize) -> (f32, bool) {
        (self.rewards[k], self.flags(k).terminated)
    }

    /// The records of transition `k`.
    pub fn flags(&self, k: usize) -> Flags {
        let mask = self.next_masks[k];
        Flags::from_bits(self.flags[k], (mask != u64::MAX).then_some(mask))
    }

    /// Cost of transition `k`.
    pub fn cost(&self, k: usize) -> f32 {
        self.costs[k]
    }

    /// Writes the buffer into `ck` under `name.*`.
    pub fn save(&self, ck: &mut Checkpoint, name: &str) {
        ck.put_f32(&format!("{name}.obs"), &self.obs);
        ck.put_f32(&format!("{name}.next_obs"), &self.next_obs);
        ck.put_f32(&format!("{name}.actions"), &self.actions);
        ck.put_f32(&format!("{name}.rewards"), &self.rewards);
        ck.put_f32(&format!("{name}.costs"), &self.costs);
        // Under the old name: a checkpoint from before the other flags reads as terminated-only.
        ck.put(&format!("{name}.terminated"), Array::U8(self.flags.clone()));
        // Only where some transition has a mask: checkpoints of unmasked runs stay as they were.
        if self.next_masks.iter().any(|&m| m != u64::MAX) {
            let halves = self.next_masks.iter().flat_map(|&m| [m as u32, (m >> 32) as u32]).collect();
            ck.put(&format!("{name}.next_masks"), Array::U32(halves));
        }
        ck.put(&format!("{name}.len_next"), Array::U32(vec![self.len as u32, self.next as u32]));
    }
    /// Restores what [`ReplayBuffer::save`] wrote into a buffer of the same shape.
    pub fn load(&mut self, ck: &Checkpoint, name: &str) -> Result<(), LearnError> {
        ck.load_f32(&format!("{name}.obs"), &mut self.obs)?;
        ck.load_f32(&format!("{name}.next_obs"), &mut self.next_obs)?;
        ck.load_f32(&format!("{name}.actions"), &mut self.actions)?;
        ck.load_f32(&format!("{name}.rewards"), &mut self.rewards)?;
        ck.load_f32(&format!("{name}.costs"), &mut self.costs)?;
        let term = ck.u8(&format!("{name}.terminated"))?;
        match (term.len() == self.capacity, ck.u32(&format!("{name}.len_next"))?) {
            (true, &[len, next]) if (len as usize) <= self.capacity && (next as usize) < self.capacity => {
                self.flags.copy_from_slice(term);
                match ck.u32(&format!("{name}.next_masks")) {
                    Ok(h) if h.len() == 2 * self.capacity => {
                        for (m, p) in self.next_masks.iter_mut().zip(h.chunks_exact(2)) {
                            *m = p[0] as u64 | (p[1] as u64) << 32;
                        }
                    }
                    _ => self.next_masks.fill(u64::MAX),
                }
                (self.len, self.next) = (len as usize, next as usize);
                Ok(())
            }
            _ => Err(LearnError::Config(format!("checkpoint `{name}`: replay buffer of another capacity"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_newest_and_truncation_is_not_done() {
        let mut b = ReplayBuffer::new(3, 1, 2).unwrap();
        for i in 0..5 {
            let flags = Flags { terminated: i == 4, ..Flags::default() };
            b.push(&[i as f32], &[i as f32, -(i as f32)], i as f32, 0.5 * i as f32, &[i as f32 + 1.0], flags);
        }
        assert_eq!(b.len(), 3);
        let mut kept: Vec<f32> = b.obs.clone();
        kept.sort_by(f32::total_cmp);
        assert_eq!(kept, vec![2.0, 3.0, 4.0]);
        // Only the transition flagged terminated is stored as done.
        assert_eq!((0..3).filter(|&k| b.flags(k).terminated).count(), 1);
        let (mut o, mut a, mut n) = ([0.0; 2], [0.0; 4], [0.0; 2]);
        b.gather(&[0, 1], &mut o, &mut a, &mut n);
        assert_eq!((o, a, n), ([3.0, 4.0], [3.0, -3.0, 4.0, -4.0], [4.0, 5.0]));
        let mut ck = Checkpoint::new();
        b.save(&mut ck, "r");
        let mut back = ReplayBuffer::new(3, 1, 2).unwrap();
        back.load(&ck, "r").unwrap();
        assert_eq!(back.costs, b.costs);
        assert_eq!(back.cost(0), 1.5, "slot 0 holds transition 3");
        assert_eq!((back.obs, back.actions, back.len, back.next), (b.obs, b.actions, b.len, b.next));
        assert!(ReplayBuffer::new(4, 1, 2).unwrap().load(&ck, "r").is_err(), "another capacity is refused");
    }
}
