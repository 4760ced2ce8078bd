use super::{ActOf, ObsOf, Wrapper};
use crate::{from_snapshot, to_snapshot, Env, EnvError, Phase, Reset, Result, Snapshot, Step};

/// Truncates episodes after `max_episode_steps` steps (Gymnasium's `TimeLimit`): the step that reaches
/// the limit has `truncated = true` (and keeps `terminated` as the environment said).
#[derive(Debug, Clone)]
pub struct TimeLimit<E> {
    env: E,
    max_episode_steps: u32,
    elapsed: u32,
    phase: Phase,
}

impl<E: Env> TimeLimit<E> {
    pub fn new(env: E, max_episode_steps: u32) -> Self {
        TimeLimit { env, max_episode_steps, elapsed: 0, phase: Phase::Fresh }
    }
    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> u32 {
        self.elapsed
    }
    pub fn into_inner(self) -> E {
        self.env
    }
}

impl<E: Env> Wrapper for TimeLimit<E> {
    inner_env!();
    fn on_reset(&mut self, seed: Option<u64>) -> Result<Reset<ObsOf<Self>>> {
        let r = self.env.reset(seed)?;
        self.elapsed = 0;
        self.phase = Phase::Running;
        Ok(r)
    }
    #[inline]
    fn on_step(&mut self, action: &ActOf<Self>) -> Result<Step<ObsOf<Self>>> {
        if self.phase == Phase::Ended {
            return Err(EnvError::EpisodeEnded);
        }
        let mut s = self.env.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_episode_steps {
            s.truncated = true;
        }
        self.phase = Phase::after(s.done());
        Ok(s)
    }
    /// Restoring a state makes the episode steppable again; the step counter is kept.
    fn on_set_state(&mut self, state: &[f64]) -> Result<()> {
        self.env.set_state(state)?;
        self.phase = Phase::Running;
        Ok(())
    }
    fn wrapped_max_episode_steps(&self) -> Option<u32> {
        Some(self.max_episode_steps)
    }
    fn on_snapshot(&self) -> Result<Snapshot> {
        to_snapshot(&(self.env.snapshot()?, &self.elapsed, &self.phase))
    }
    fn on_restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let inner: Snapshot;
        (inner, self.elapsed, self.phase) = from_snapshot(snapshot)?;
        self.env.restore(&inner)
    }
}
