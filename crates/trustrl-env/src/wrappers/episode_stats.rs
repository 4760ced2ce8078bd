use super::{ActOf, ObsOf, Wrapper};
use crate::{from_snapshot, to_snapshot, Env, EpisodeSummary, Reset, Result, Snapshot, Step};
use std::collections::VecDeque;

/// Records each episode's return, cost and length (Gymnasium's `RecordEpisodeStatistics`, plus cost).
///
/// The step that ends an episode carries the summary in `info.episode`; the last `buffer_length`
/// summaries are kept in [`EpisodeStats::recent`].
#[derive(Debug, Clone)]
pub struct EpisodeStats<E> {
    env: E,
    current: EpisodeSummary,
    recent: VecDeque<EpisodeSummary>,
    buffer_length: usize,
    episodes: u64,
}

impl<E: Env> EpisodeStats<E> {
    /// Keeps the last 100 episodes, as Gymnasium does.
    pub fn new(env: E) -> Self {
        Self::with_buffer(env, 100)
    }
    pub fn with_buffer(env: E, buffer_length: usize) -> Self {
        EpisodeStats { env, current: EpisodeSummary::default(), recent: VecDeque::new(), buffer_length, episodes: 0 }
    }
    /// Summaries of the most recent finished episodes, oldest first.
    pub fn recent(&self) -> &VecDeque<EpisodeSummary> {
        &self.recent
    }
    /// Number of finished episodes.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }
}

impl<E: Env> Wrapper for EpisodeStats<E> {
    inner_env!();
    fn on_reset(&mut self, seed: Option<u64>) -> Result<Reset<ObsOf<Self>>> {
        self.current = EpisodeSummary::default();
        self.env.reset(seed)
    }
    #[inline]
    fn on_step(&mut self, action: &ActOf<Self>) -> Result<Step<ObsOf<Self>>> {
        let mut s = self.env.step(action)?;
        self.current.ret += s.reward;
        self.current.cost += s.cost;
        self.current.length += 1;
        if s.done() {
            s.info.episode = Some(Box::new(self.current));
            if self.buffer_length > 0 {
                if self.recent.len() == self.buffer_length {
                    self.recent.pop_front();
                }
                self.recent.push_back(self.current);
            }
            self.episodes += 1;
            self.current = EpisodeSummary::default();
        }
        Ok(s)
    }
    fn on_snapshot(&self) -> Result<Snapshot> {
        to_snapshot(&(self.env.snapshot()?, &self.current, &self.recent, &self.episodes))
    }
    fn on_restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let inner: Snapshot;
        (inner, self.current, self.recent, self.episodes) = from_snapshot(snapshot)?;
        self.env.restore(&inner)
    }
}
