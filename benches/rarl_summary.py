"""Worst-case robustness of RARL against plain PPO from `trustrl stress` reports (issue 15).

Usage: python3 benches/rarl_summary.py R_RANDOM METHOD BASELINE STRESS_JSON...

Per run the worst cell's mean return, normalized as (R - R_random) / (R_nominal - R_random):
R_random the mean return of a uniformly random policy (for Pendulum-v1 -1229.2, 1,000 episodes,
printed by `delay_table`), R_nominal the BASELINE runs' interquartile mean at
the nominal cell. Prints per report and group the IQM with a 95 % percentile bootstrap interval
(5,000 resamples, seed 0) and the ratio of METHOD's IQM to BASELINE's with its
interval (groups resampled independently). Pure standard library.
"""
import json
import random
import sys


def iqm(v):
    v = sorted(v)
    k = len(v) // 4
    mid = v[k:len(v) - k]
    return sum(mid) / len(mid)


def boot(groups, stat, reps=5000, seed=0):
    r = random.Random(seed)
    vals = sorted(stat([[r.choice(g) for _ in g] for g in groups]) for _ in range(reps))
    return vals[int(0.025 * (reps - 1))], vals[int(0.975 * (reps - 1))]


r_random, method, baseline = float(sys.argv[1]), sys.argv[2], sys.argv[3]
for path in sys.argv[4:]:
    d = json.load(open(path))
    worst, nominal = {}, {}
    for run in d["runs"]:
        g = run["name"].rsplit("-s", 1)[0]
        worst.setdefault(g, []).append(run["cells"][run["worst_cell"]]["mean_return"])
        nominal.setdefault(g, []).append(run["nominal"]["mean_return"])
    names = [method, baseline]
    r_nominal = iqm(nominal[baseline])
    norm = {g: [(x - r_random) / (r_nominal - r_random) for x in v] for g, v in worst.items()}
    print(f"{path}: R_random {r_random}, R_nominal {r_nominal:.1f} ({baseline}, nominal IQM)")
    for g in names:
        lo, hi = boot([norm[g]], lambda s: iqm(s[0]))
        print(f"  {g}: n={len(norm[g])} worst cell return IQM {iqm(worst[g]):.1f}, normalized {iqm(norm[g]):.3f} [{lo:.3f}, {hi:.3f}]")
    a, b = norm[names[0]], norm[names[1]]
    lo, hi = boot([a, b], lambda s: iqm(s[0]) / iqm(s[1]))
    print(f"  ratio {names[0]} / {names[1]}: {iqm(a) / iqm(b):.2f} [{lo:.2f}, {hi:.2f}]")
