//! Framework-neutral policy export: `policy.safetensors` + `policy.json` (format `trustrl-policy/1`).
//!
//! `policy.json`:
//! - `format`: `"trustrl-policy/1"`; `env`: the environment ID;
//! - `observation.normalize`: `null`, or `{mean, var, epsilon, clip}` applied as
//!   `clip((obs − mean) / sqrt(var + epsilon), −clip, clip)`;
//! - `layers`: in order, `{weight, bias, activation}` with tensor names (weight shape `[out, in]`,
//!   `y = activation(W·x + b)`, activation one of `tanh`, `relu`, `identity`);
//! - `action`: `{"kind": "argmax"}` for discrete actions, `{"kind": "tanh", "low", "high"}`
//!   (`low + (tanh(y) + 1)/2 · (high − low)`) or `{"kind": "clip", "low", "high"}` for continuous,
//!   where `y` is the last layer's output (the deterministic action).
//!
//! Tensor names are stable: `layers.{i}.weight`, `layers.{i}.bias` (float32, little-endian).

use crate::LearnError;
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde_json::{json, Value};
use std::path::Path;
use trustrl_env::wrappers::{ObsNormStats, RunningMeanStd};
use trustrl_nn::{Activation, Mlp};

pub const FORMAT: &str = "trustrl-policy/1";

/// How the last layer's output becomes an action.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionHead {
    Argmax,
    Tanh { low: Vec<f32>, high: Vec<f32> },
    Clip { low: Vec<f32>, high: Vec<f32> },
}

fn err(e: impl std::fmt::Display) -> LearnError {
    LearnError::Io(e.to_string())
}

/// Writes `policy.safetensors` and `policy.json` for `net` into `dir`.
pub fn write_policy(
    dir: &Path,
    env: &str,
    net: &Mlp<f32>,
    action: &ActionHead,
    normalize: Option<&ObsNormStats>,
) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(err)?;
    let mut bytes: Vec<(String, Vec<u8>, Vec<usize>)> = Vec::new();
    let mut layers = Vec::new();
    for (i, l) in net.layers().iter().enumerate() {
        let w = &net.params[l.weight..l.weight + l.inputs * l.outputs];
        let b = &net.params[l.bias..l.bias + l.outputs];
        let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        bytes.push((format!("layers.{i}.weight"), le(w), vec![l.outputs, l.inputs]));
        bytes.push((format!("layers.{i}.bias"), le(b), vec![l.outputs]));
        layers.push(json!({
            "weight": format!("layers.{i}.weight"),
            "bias": format!("layers.{i}.bias"),
            "activation": l.activation.name(),
        }));
    }
    let views = bytes
        .iter()
        .map(|(n, b, s)| TensorView::new(Dtype::F32, s.clone(), b).map(|v| (n.clone(), v)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(err)?;
    let st = safetensors::serialize(views, None).map_err(err)?;
    crate::files::write_atomic(&dir.join("policy.safetensors"), &st)?;
    let action = match action {
        ActionHead::Argmax => json!({"kind": "argmax"}),
        ActionHead::Tanh { low, high } => json!({"kind": "tanh", "low": low, "high": high}),
        ActionHead::Clip { low, high } => json!({"kind": "clip", "low": low, "high": high}),
    };
    let doc = json!({
        "format": FORMAT,
        "env": env,
        "observation": {"normalize": normalize.map(|n| json!({
            "mean": n.rms.mean, "var": n.rms.var, "epsilon": n.epsilon, "clip": n.clip,
        }))},
        "layers": layers,
        "action": action,
    });
    crate::files::write_atomic(&dir.join("policy.json"), serde_json::to_string_pretty(&doc).map_err(err)?.as_bytes())?;
    Ok(())
}

/// `net` with its last layer cut to its first `n` outputs (a SAC actor's mean head, without the
/// log-std outputs).
pub fn first_outputs(net: &Mlp<f32>, n: usize) -> Mlp<f32> {
    let layers = net.layers();
    let mut sizes: Vec<usize> = std::iter::once(net.input_dim()).chain(layers.iter().map(|l| l.outputs)).collect();
    let last = sizes.len() - 1;
    sizes[last] = n.min(sizes[last]);
    let acts: Vec<Activation> = layers.iter().map(|l| l.activation).collect();
    let Ok(mut cut) = Mlp::new(&sizes, &acts) else { return net.clone() };
    for (src, dst) in layers.iter().zip(cut.layers().to_vec()) {
        // Weight rows are outputs: the first `dst.outputs` rows and biases carry over.
        let w = dst.inputs * dst.outputs;
        cut.params[dst.weight..dst.weight + w].copy_from_slice(&net.params[src.weight..src.weight + w]);
        cut.params[dst.bias..dst.bias + dst.outputs].copy_from_slice(&net.params[src.bias..src.bias + dst.outputs]);
    }
    cut
}

/// Reads an exported policy as a ready-to-run [`crate::policy::Policy`] (network, normalization and
/// action head), with its `policy.json`.
pub fn load_policy(dir: &Path) -> Result<(Value, crate::policy::Policy), LearnError> {
    let (doc, net) = read_policy(dir)?;
    let bound = |k: &str| -> Result<Vec<f32>, LearnError> {
        let v = doc["action"][k].as_array().ok_or_else(|| err(format!("policy.json: action without `{k}`")))?;
        Ok(v.iter().filter_map(Value::as_f64).map(|x| x as f32).collect())
    };
    let head = match doc["action"]["kind"].as_str() {
        Some("argmax") => ActionHead::Argmax,
        Some("tanh") => ActionHead::Tanh { low: bound("low")?, high: bound("high")? },
        Some("clip") => ActionHead::Clip { low: bound("low")?, high: bound("high")? },
        other => return Err(err(format!("policy.json: unknown action kind {other:?}"))),
    };
    let policy = crate::policy::Policy::new(net, normalization(&doc), head);
    Ok((doc, policy))
}

/// The observation normalization of a read-back `policy.json`, if any.
pub fn normalization(doc: &Value) -> Option<ObsNormStats> {
    let n = &doc["observation"]["normalize"];
    let vec = |k: &str| n[k].as_array().map(|a| a.iter().filter_map(Value::as_f64).collect::<Vec<f64>>());
    let (mean, var) = (vec("mean")?, vec("var")?);
    Some(ObsNormStats {
        rms: RunningMeanStd { mean, var, count: 0.0 },
        epsilon: n["epsilon"].as_f64()?,
        clip: n["clip"].as_f64(),
    })
}

/// Reads an exported policy back: its `policy.json` and the network it describes.
pub fn read_policy(dir: &Path) -> Result<(Value, Mlp<f32>), LearnError> {
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("policy.json")).map_err(err)?).map_err(err)?;
    if doc["format"] != FORMAT {
        return Err(LearnError::Io(format!("{}: not a {FORMAT} policy", dir.display())));
    }
    let bytes = std::fs::read(dir.join("policy.safetensors")).map_err(err)?;
    let st = SafeTensors::deserialize(&bytes).map_err(err)?;
    let layers = doc["layers"].as_array().ok_or_else(|| err("policy.json: `layers` is not a list"))?;
    let mut sizes = Vec::new();
    let mut acts = Vec::new();
    let mut tensors = Vec::new();
    for l in layers {
        let name = |k: &str| l[k].as_str().ok_or_else(|| err(format!("layer without `{k}`")));
        let w = st.tensor(name("weight")?).map_err(err)?;
        let b = st.tensor(name("bias")?).map_err(err)?;
        let (out, inp) = match w.shape() {
            [o, i] => (*o, *i),
            s => return Err(err(format!("weight shape {s:?} is not [out, in]"))),
        };
        if sizes.is_empty() {
            sizes.push(inp);
        }
        sizes.push(out);
        acts.push(match name("activation")? {
            "tanh" => Activation::Tanh,
            "relu" => Activation::Relu,
            "identity" => Activation::Identity,
            other => return Err(err(format!("unknown activation `{other}`"))),
        });
        let f =
            |v: &[u8]| v.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect::<Vec<f32>>();
        tensors.push((f(w.data()), f(b.data())));
    }
    let mut net = Mlp::new(&sizes, &acts).map_err(err)?;
    for (l, (w, b)) in net.layers().to_vec().iter().zip(tensors) {
        net.params[l.weight..l.weight + w.len()].copy_from_slice(&w);
        net.params[l.bias..l.bias + b.len()].copy_from_slice(&b);
    }
    Ok((doc, net))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_written_policy_reads_back_identically() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        let mut net = Mlp::<f32>::new(&[4, 8, 2], &[Activation::Tanh, Activation::Identity]).unwrap();
        net.init_default(&mut rng);
        let dir = std::env::temp_dir().join(format!("trustrl-export-{}", std::process::id()));
        write_policy(&dir, "CartPole-v1", &net, &ActionHead::Argmax, None).unwrap();
        let (doc, back) = read_policy(&dir).unwrap();
        assert_eq!(back, net);
        assert_eq!(doc["format"], FORMAT);
        assert_eq!(doc["layers"][0]["weight"], "layers.0.weight");
        assert_eq!(doc["action"]["kind"], "argmax");
        assert!(doc["observation"]["normalize"].is_null());
        assert!(normalization(&doc).is_none());
        let stats = ObsNormStats {
            rms: RunningMeanStd { mean: vec![1.0; 4], var: vec![4.0; 4], count: 9.0 },
            epsilon: 1e-8,
            clip: Some(10.0),
        };
        write_policy(&dir, "CartPole-v1", &net, &ActionHead::Argmax, Some(&stats)).unwrap();
        let (doc, _) = read_policy(&dir).unwrap();
        let back = normalization(&doc).unwrap();
        assert_eq!(
            (back.rms.mean, back.rms.var, back.epsilon, back.clip),
            (stats.rms.mean, stats.rms.var, 1e-8, Some(10.0))
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
