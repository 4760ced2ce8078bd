//! Offline datasets on disk: the constraint data ([`trustrl_env::offline::Transitions`]) a safety
//! critic pre-trains on, written once (`trustrl dataset`) and read by every run and seed that names
//! it (`risk.offline_data`). A run's checkpoint records the file's [`Dataset::digest`], so that a
//! resumed run refuses a dataset that changed underneath it.
//!
//! Format: a safetensors file (the checkpoint container, [`Checkpoint`]) with the arrays `obs`,
//! `act`, `cost`, `next_obs` (f32), `terminated` (u8) and the JSON section `meta` ([`DatasetMeta`]).

use crate::runner::checkpoint::{Array, Checkpoint};
use crate::LearnError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use trustrl_env::offline::Transitions;

/// The file format's version; a file of another version is refused.
pub const FORMAT: u32 = 1;

/// What a dataset file says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetMeta {
    pub format: u32,
    /// The environment the behaviour ran on.
    pub env_id: String,
    /// The behaviour policy's description.
    pub behaviour: String,
    /// The seed of the generator.
    pub seed: u64,
    pub transitions: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Transitions with a cost (violations).
    pub violations: usize,
}

/// A dataset: its metadata and transitions.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub meta: DatasetMeta,
    pub data: Transitions,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> LearnError {
    LearnError::Config(format!("offline dataset {}: {what}", path.display()))
}

impl Dataset {
    /// A dataset of `data` generated on `env_id` by `behaviour` with `seed`.
    pub fn new(env_id: &str, behaviour: &str, seed: u64, data: Transitions) -> Result<Self, LearnError> {
        data.validate()?;
        let meta = DatasetMeta {
            format: FORMAT,
            env_id: env_id.to_string(),
            behaviour: behaviour.to_string(),
            seed,
            transitions: data.len(),
            obs_dim: data.obs_dim,
            act_dim: data.act_dim,
            violations: data.cost.iter().filter(|&&c| c > 0.0).count(),
        };
        Ok(Dataset { meta, data })
    }

    fn to_checkpoint(&self) -> Result<Checkpoint, LearnError> {
        let mut ck = Checkpoint::new();
        ck.put_json("meta", &self.meta)?;
        let d = &self.data;
        ck.put_f32("obs", &d.obs);
        ck.put_f32("act", &d.act);
        ck.put_f32("cost", &d.cost);
        ck.put_f32("next_obs", &d.next_obs);
        ck.put("terminated", Array::U8(d.terminated.iter().map(|&t| t as u8).collect()));
        Ok(ck)
    }

    /// Writes the file atomically; refuses to replace an existing one unless `force`.
    pub fn save(&self, path: &Path, force: bool) -> Result<(), LearnError> {
        if path.exists() && !force {
            return Err(bad(path, "exists already (pass --force to replace it)"));
        }
        crate::files::write_atomic(path, &self.to_checkpoint()?.to_bytes()?)
    }

    /// Reads and validates a dataset file; the error of a missing one says how to make it.
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let bytes = std::fs::read(path).map_err(|e| {
            bad(
                path,
                format_args!(
                    "cannot be read ({e}); make it with `trustrl dataset ENV_ID --transitions N --seed S --out {}`",
                    path.display()
                ),
            )
        })?;
        let ck = Checkpoint::from_bytes(&bytes).map_err(|e| bad(path, e))?;
        let meta: DatasetMeta = ck.json("meta").map_err(|e| bad(path, e))?;
        if meta.format != FORMAT {
            return Err(bad(path, format_args!("format {} (this build reads {FORMAT})", meta.format)));
        }
        let get = |name: &str| ck.f32(name).map(<[f32]>::to_vec).map_err(|e| bad(path, e));
        let data = Transitions {
            obs_dim: meta.obs_dim,
            act_dim: meta.act_dim,
            obs: get("obs")?,
            act: get("act")?,
            cost: get("cost")?,
            next_obs: get("next_obs")?,
            terminated: ck.u8("terminated").map_err(|e| bad(path, e))?.iter().map(|&t| t != 0).collect(),
        };
        data.validate().map_err(|e| bad(path, e))?;
        if data.len() != meta.transitions {
            return Err(bad(
                path,
                format_args!("holds {} transitions, its metadata says {}", data.len(), meta.transitions),
            ));
        }
        Ok(Dataset { meta, data })
    }

    /// Checks that the dataset was made on the environment `env_id` and fits its widths; the
    /// error names `key` (the config key that named the file). Data of another environment with
    /// the same widths would load and train, silently, a critic of the wrong obstacles.
    pub fn check(&self, key: &str, env_id: &str, obs_dim: usize, act_dim: usize) -> Result<(), LearnError> {
        let m = &self.meta;
        if m.env_id != env_id {
            return Err(LearnError::Config(format!(
                "{key}: the dataset was made on {}, this run's environment is {env_id}; make one with \
                 `trustrl dataset {env_id} --transitions N --seed S --out FILE`",
                m.env_id
            )));
        }
        if (m.obs_dim, m.act_dim) != (obs_dim, act_dim) {
            return Err(LearnError::Config(format!(
                "{key}: the dataset was made on {} (observations of {} values, actions of {}); this run's environment \
                 has observations of {obs_dim} values and actions of {act_dim}",
                m.env_id, m.obs_dim, m.act_dim
            )));
        }
        Ok(())
    }

    /// A 64-bit FNV-1a digest of the transitions (what a checkpoint records to recognise the file).
    pub fn digest(&self) -> u64 {
        let d = &self.data;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for v in d.obs.iter().chain(&d.act).chain(&d.cost).chain(&d.next_obs) {
            eat(&v.to_le_bytes());
        }
        eat(&d.terminated.iter().map(|&t| t as u8).collect::<Vec<_>>());
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Dataset {
        let mut t = Transitions::new(2, 2);
        t.push(&[0.0, 1.0], &[0.5, -0.5], 0.0, &[0.5, 0.5], false);
        t.push(&[0.5, 0.5], &[0.0, 1.0], 1.0, &[0.5, 1.5], true);
        Dataset::new("SafeNavigation-v0", "test", 3, t).unwrap()
    }

    #[test]
    fn round_trips_refuses_overwrite_and_mismatched_envs_and_widths() {
        let dir = std::env::temp_dir().join(format!("trustrl-dataset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("d.safetensors");
        let d = sample();
        assert_eq!(d.meta.violations, 1);
        d.save(&path, false).unwrap();
        assert!(d.save(&path, false).unwrap_err().to_string().contains("--force"));
        let back = Dataset::load(&path).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.digest(), d.digest());
        back.check("risk.offline_data", "SafeNavigation-v0", 2, 2).unwrap();
        let e = back.check("risk.offline_data", "SafeNavigation-v0", 3, 2).unwrap_err().to_string();
        assert!(e.contains("risk.offline_data") && e.contains("3 values"), "{e}");
        // The maze has Navigation 1's widths: only the recorded id tells the files apart.
        let e = back.check("risk.offline_data", "SafePointMaze-v0", 2, 2).unwrap_err().to_string();
        assert!(e.contains("made on SafeNavigation-v0") && e.contains("trustrl dataset SafePointMaze-v0"), "{e}");
        let missing = Dataset::load(&dir.join("nope.safetensors")).unwrap_err().to_string();
        assert!(missing.contains("trustrl dataset"), "{missing}");
        std::fs::write(&path, b"not a dataset").unwrap();
        assert!(Dataset::load(&path).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
