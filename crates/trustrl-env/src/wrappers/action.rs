use super::{ActOf, ObsOf, Wrapper};
use crate::{check_finite, BoxSpace, Env, EnvError, Result, Space, Step};

fn box_of(space: &Space) -> Result<BoxSpace> {
    space
        .as_box()
        .filter(|b| b.is_bounded())
        .cloned()
        .ok_or_else(|| EnvError::InvalidConfig(format!("needs a bounded Box action space, got {space}")))
}

/// Clips continuous actions into the action space before the environment sees them; advertises an
/// unbounded action space (Gymnasium's `ClipAction`).
#[derive(Debug, Clone)]
pub struct ClipAction<E> {
    env: E,
    bounds: BoxSpace,
    space: Space,
}

impl<E: Env> ClipAction<E>
where
    E::Act: AsMut<[f32]> + AsRef<[f32]>,
{
    pub fn new(env: E) -> Result<Self> {
        let bounds = box_of(env.action_space())?;
        let n = bounds.dim();
        let space = Space::Box(BoxSpace::uniform(n, f32::NEG_INFINITY, f32::INFINITY));
        Ok(ClipAction { env, bounds, space })
    }
}

impl<E: Env> Wrapper for ClipAction<E>
where
    E::Act: AsMut<[f32]> + AsRef<[f32]>,
{
    inner_env!();
    fn wrapped_action_space(&self) -> &Space {
        &self.space
    }
    fn on_step(&mut self, action: &ActOf<Self>) -> Result<Step<ObsOf<Self>>> {
        check_finite(action.as_ref())?;
        let mut a = action.clone();
        self.bounds.clip(a.as_mut());
        self.env.step(&a)
    }
}

/// Affinely maps actions from `[min, max]` (the policy's range, e.g. `[-1, 1]`) onto the environment's
/// bounded action space (Gymnasium's `RescaleAction`). Actions outside `[min, max]` are rejected,
/// as Gymnasium asserts.
#[derive(Debug, Clone)]
pub struct RescaleAction<E> {
    env: E,
    bounds: BoxSpace,
    space: Space,
}

impl<E: Env> RescaleAction<E>
where
    E::Act: AsMut<[f32]> + AsRef<[f32]>,
{
    pub fn new(env: E, min: f32, max: f32) -> Result<Self> {
        if !min.is_finite() || !max.is_finite() || min >= max {
            return Err(EnvError::InvalidConfig(format!("rescale range [{min}, {max}] must be finite with min < max")));
        }
        let bounds = box_of(env.action_space())?;
        let space = Space::Box(BoxSpace::uniform(bounds.dim(), min, max));
        Ok(RescaleAction { env, bounds, space })
    }
}

impl<E: Env> Wrapper for RescaleAction<E>
where
    E::Act: AsMut<[f32]> + AsRef<[f32]>,
{
    inner_env!();
    fn wrapped_action_space(&self) -> &Space {
        &self.space
    }
    fn on_step(&mut self, action: &ActOf<Self>) -> Result<Step<ObsOf<Self>>> {
        let src = self.space.as_box().expect("RescaleAction's own space is a Box");
        if !src.contains(action.as_ref()) {
            return Err(EnvError::InvalidAction(format!("{:?} is not in {}", action.as_ref(), self.space)));
        }
        let mut a = action.clone();
        for (i, v) in a.as_mut().iter_mut().enumerate() {
            let (lo, hi) = (self.bounds.low[i], self.bounds.high[i]);
            let (min, max) = (src.low[i], src.high[i]);
            *v = (lo + (hi - lo) * ((*v - min) / (max - min))).clamp(lo, hi);
        }
        self.env.step(&a)
    }
    fn wrapped_sample_action(&mut self) -> ActOf<Self> {
        let mut a = self.env.sample_action();
        let src = self.space.as_box().expect("RescaleAction's own space is a Box");
        for (i, v) in a.as_mut().iter_mut().enumerate() {
            let (lo, hi) = (self.bounds.low[i], self.bounds.high[i]);
            let (min, max) = (src.low[i], src.high[i]);
            *v = (min + (max - min) * ((*v - lo) / (hi - lo))).clamp(min, max);
        }
        a
    }
}
