"""Sweeps over seeds and hyperparameters on Ray Tune, reported as ``trustrl study`` reports.

    python -m trustrl.sweep CONFIG --seeds 10 --param ppo.learning_rate=3e-4,1e-3 --out sweeps/lr
    python -m trustrl.sweep CONFIG --seeds 10 --address auto --out /shared/sweeps/lr   # a cluster

Each (variant, seed) is one Ray Tune trial with one CPU, running ``trustrl.train`` (in Rust, the
GIL released) into ``OUT/<variant>-s<seed>``, where a variant is the config with one value of every
``--param`` (the grid of all of them; its name lists the values, e.g.
``ppo-cartpole[ppo.learning_rate=0.001]``). Trials report their progress rows to Tune. When all are
done, the runs are reported by the same code as ``trustrl study`` (``study.md`` with interquartile
means, bootstrap intervals and probabilities of improvement against the first variant,
``study.json``, ``study.png`` and the others), into OUT.

Resumable: a trial that fails or is killed is retried by Tune (``--max-failures``) and resumes its
run from the run folder's last checkpoint; running the same command again keeps the finished runs
(their ``summary.json``) and resumes the rest. Locally, ``ray.init(num_cpus=...)`` starts a cluster
on this machine (no network). On a multi-node cluster (``ray start --head`` on one machine,
``ray start --address HEAD:6379`` on the others), pass ``--address auto`` (or ``HEAD:6379``) and an
``--out`` on a file system every node shares, since each trial writes its run folder where it runs.

Needs ``pip install "ray[tune]"``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import pathlib
import sys
import time
from typing import Any, Mapping, Optional, Sequence, Union

from . import _overrides, _toml_value, _train_toml, _trustrl, report


def _parse_value(text: str) -> Any:
    """A ``--param`` value as TOML reads it: a number or bool when it is one, else a string."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    if text in ("true", "false"):
        return text == "true"
    return text


def variants(stem: str, params: Mapping[str, Sequence[Any]]) -> list[tuple[str, dict[str, Any]]]:
    """The grid of ``params`` as ``(name, overrides)``; the bare config alone without params."""
    if not params:
        return [(stem, {})]
    keys = list(params)
    for k in keys:
        if not params[k]:
            raise ValueError(f"--param {k}: no values")
    out = []
    for values in itertools.product(*(params[k] for k in keys)):
        shown = [_toml_value(v).strip('"') for v in values]  # strings without their TOML quotes
        label = ",".join(f"{k}={v}" for k, v in zip(keys, shown))
        if "/" in label or os.sep in label:
            raise ValueError(f"--param values become folder names and cannot hold '/': {label}")
        out.append((f"{stem}[{label}]", dict(zip(keys, values))))
    return out


def _trial(trial_config: dict) -> None:
    """One Tune trial: one run, resumed where an earlier attempt of it stopped."""
    from ray import tune

    spec = trial_config["spec"]
    out = pathlib.Path(spec["dir"])
    if (out / "summary.json").exists():
        summary = json.loads((out / "summary.json").read_text())
    else:
        # A folder with a config.toml is an earlier attempt: resume it (from its checkpoint, or
        # from scratch if it was killed before the first); otherwise start afresh.
        resume = (out / "config.toml").exists()
        last = [0.0]

        def progress(timesteps: int, planned: int, episode_return: float, steps_per_s: float) -> None:
            # At most one report every 2 s: Tune's per-result processing costs more than a
            # trustrl PPO update, and a fast run logs hundreds of rows.
            now = time.monotonic()
            if now - last[0] >= 2.0:
                last[0] = now
                tune.report({"timesteps": timesteps, "episode_return": episode_return, "steps_per_s": steps_per_s})

        summary = _train_toml(
            spec["config"],
            spec["stem"],
            seed=spec["seed"],
            out=out,
            overrides=spec["overrides"],
            resume=resume,
            force=False,
            progress=progress,
        )
    tune.report({"timesteps": summary.get("timesteps", 0), "eval_mean_return": summary["eval_mean_return"], "done": True})


def sweep(
    config: Union[str, os.PathLike],
    *,
    out: Union[str, os.PathLike],
    seeds: int = 5,
    params: Optional[Mapping[str, Sequence[Any]]] = None,
    overrides: Optional[Mapping[str, Any]] = None,
    num_cpus: Optional[int] = None,
    address: Optional[str] = None,
    max_failures: int = 2,
    cost_limit: float = 25.0,
    episodes: Optional[int] = None,
    bootstrap_reps: Optional[int] = None,
    bootstrap_seed: int = 0,
) -> dict:
    """Runs the sweep described in the module docs and returns the study report (``study.json``
    as a dict with ``table``). ``params`` maps config keys to the values to sweep; ``overrides``
    are set in every trial; ``num_cpus`` sizes a local cluster (default: all cores) and
    ``address`` joins an existing one instead."""
    if seeds < 1:
        raise ValueError("seeds must be at least 1")
    path = pathlib.Path(config)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e}") from None
    out = pathlib.Path(out).resolve()
    grid = [
        (name, seed, {**(overrides or {}), **o})
        for name, o in variants(path.stem, params or {})
        for seed in range(seeds)
    ]
    # Each variant's config is checked before any trial starts (a typo would fail every trial).
    for name, seed, o in grid[::seeds]:
        try:
            _trustrl.check_config(text, _overrides(o))
        except ValueError as e:
            raise ValueError(f"{name}: {e}") from None
    out.mkdir(parents=True, exist_ok=True)
    specs = [
        {"config": text, "stem": path.stem, "seed": seed, "overrides": o, "dir": str(out / f"{name}-s{seed}")}
        for name, seed, o in grid
    ]
    # Ray is imported only once the sweep is known to be well formed.
    try:
        import ray
        from ray import tune
    except ImportError:
        raise RuntimeError('the sweep runs on Ray Tune: pip install "ray[tune]"') from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    try:
        tuner = tune.Tuner(
            tune.with_resources(_trial, {"cpu": 1}),
            param_space={"spec": tune.grid_search(specs)},
            tune_config=tune.TuneConfig(max_concurrent_trials=num_cpus, reuse_actors=False),
            run_config=tune.RunConfig(
                name="tune",
                storage_path=str(out / "_ray"),
                failure_config=tune.FailureConfig(max_failures=max_failures),
                verbose=0,
            ),
        )
        results = tuner.fit()
    finally:
        if started:
            ray.shutdown()
    failed = [r for r in results if r.error is not None]
    if failed:
        raise RuntimeError(f"{len(failed)} trial(s) failed after {max_failures} retries: {failed[0].error}")
    return report(
        [(name, seed, out / f"{name}-s{seed}") for name, seed, _ in grid],
        out=out,
        cost_limit=cost_limit,
        episodes=episodes,
        bootstrap_reps=bootstrap_reps,
        bootstrap_seed=bootstrap_seed,
    )


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m trustrl.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="a training config (TOML)")
    p.add_argument("--out", required=True, help="sweep folder: one run folder per trial, and the report")
    p.add_argument("--seeds", type=int, default=5, help="seeds 0..N per variant (default 5)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2,...", help="a key to sweep (repeatable; the grid of all)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a key set in every trial (repeatable)")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local Ray cluster = trials at a time (default: all)")
    p.add_argument("--address", help="join a running Ray cluster (auto, or HEAD:6379) instead of starting one")
    p.add_argument("--max-failures", type=int, default=2, help="retries of a failed trial, each resuming its checkpoint")
    p.add_argument("--cost-limit", type=float, default=25.0, help="the report's cost limit (default 25)")
    p.add_argument("--episodes", type=int, help="count successes and violations over the first N training episodes")
    a = p.parse_args(argv)
    params: dict[str, list[Any]] = {}
    sets: dict[str, Any] = {}
    try:
        for item, into in [(x, params) for x in a.param] + [(x, sets) for x in a.set]:
            key, sep, values = item.partition("=")
            if not sep or not key:
                raise ValueError(f"{item!r}: expected KEY=VALUE")
            if into is params:
                params[key] = [_parse_value(v) for v in values.split(",")]
            else:
                sets[key] = _parse_value(values)
        result = sweep(
            a.config, out=a.out, seeds=a.seeds, params=params, overrides=sets, num_cpus=a.num_cpus,
            address=a.address, max_failures=a.max_failures, cost_limit=a.cost_limit, episodes=a.episodes,
        )
    except (ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, ValueError) else 1
    print(result["table"])
    print(f"wrote {a.out} (study.md, study.json, study.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
