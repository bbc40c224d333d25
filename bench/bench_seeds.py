"""Options judged on many seeds flown side by side: paired differences of the mean MAE against a baseline.

    .venv/bin/python bench/bench_seeds.py --scenario paper-targets --seeds 42,7,3,11,5,21 \
        --variant "base:" --variant "cusum: --localizer flow_scale.detect_scale_changes=true" --out runs/seeds

A closed-loop flight is chaotic: the same code and seed fly the same flight to the bit on one build, but any
change of the estimator moves a drone's MAE by ±0.1 m on some seeds, either way. One flight per option says
nothing; the same seeds flown with and without it, paired, do. Each ``--variant "LABEL: ARGS"`` is flown on
every seed by ``bench/bench_error_budget.py ARGS --set seed=N`` (``--jobs`` at a time; a run folder that already
has its metrics is not flown again, so an interrupted comparison resumes; one holding a flight without its
metrics — still flying elsewhere, or failed — is refused rather than flown into; a failed flight does not stop
the others, and is reported at the end with exit code 2), and the table gives each seed's mean
MAE over the drones, each variant's mean, worst drone and largest error, and its difference from the first
variant seed by seed: mean ± standard error and on how many seeds it was lower.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

log = logging.getLogger("bench_seeds")
_BUDGET = Path(__file__).with_name("bench_error_budget.py")


def _fail(message: str) -> None:
    """Bad input: one line saying what is wrong, exit code 2."""
    print(f"bench_seeds: {message}", file=sys.stderr)
    raise SystemExit(2)


def _variants(texts: list[str]) -> list[tuple[str, list[str]]]:
    """``"LABEL: ARGS"`` as (label, argv); the label names the variant's folder."""
    out = []
    for t in texts:
        label, sep, args = t.partition(":")
        label = label.strip()
        if not sep or not label or not label.replace("-", "").replace("_", "").isalnum():
            _fail(f"--variant {t!r}: expected \"LABEL: ARGS\" with a label of letters, digits, - or _ "
                  "(e.g. \"base:\" or \"cusum: --localizer flow_scale.detect_scale_changes=true\")")
        out.append((label, shlex.split(args)))
    if len({label for label, _ in out}) != len(out):
        _fail("--variant: each label must be different")
    return out


def _fly(scenario: str, seed: int, args: list[str], out: Path) -> str | None:
    """One flight by bench_error_budget.py into ``out`` (skipped if its metrics are there); None if it has its
    metrics, else why not (the other flights go on: each is resumable on its own)."""
    if (out / "metrics.json").exists():
        return None
    if out.exists() and any(out.iterdir()):  # a flight still writing there, or one that failed: not ours to mix
        return f"{out} holds a flight without its metrics (still flying, or failed): wait for it or remove it"
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, str(_BUDGET), "--scenario", scenario, "--set", f"seed={seed}", *args, "--out", str(out)]
    log.info("flying %s", " ".join(cmd[1:]))
    with open(out.parent / f"{out.name}.log", "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=False).returncode
    if rc != 0 or not (out / "metrics.json").exists():
        return f"the flight {out} failed (exit {rc}): see {out.parent / (out.name + '.log')}"
    return None


def _drone_figures(run: Path) -> tuple[list[float], list[float]]:
    """Per drone MAE and maximum error of a flown run folder, metres."""
    drones = json.loads((run / "metrics.json").read_text())["flight"]["drones"]
    return [drones[d]["mae_m"] for d in sorted(drones)], [drones[d]["max_m"] for d in sorted(drones)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper-targets")
    ap.add_argument("--seeds", default="42,7,3,11,5,21", help="comma-separated seeds")
    ap.add_argument("--variant", action="append", default=[], metavar='"LABEL: ARGS"',
                    help="bench_error_budget.py arguments of one variant; the first is the baseline")
    ap.add_argument("--jobs", type=int, default=2, help="flights at a time (one per core)")
    ap.add_argument("--out", required=True, help="folder of the run folders (LABEL/seedN)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        _fail(f"--seeds {args.seeds!r}: expected comma-separated integers, e.g. 42,7,3")
    variants = _variants(args.variant or ["base:"])
    if not seeds or args.jobs < 1:
        _fail("--seeds needs at least one seed and --jobs at least 1")
    out = Path(args.out)
    jobs = [(label, seed, argv) for seed in seeds for label, argv in variants]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        problems = [p for p in pool.map(lambda j: _fly(args.scenario, j[1], j[2], out / j[0] / f"seed{j[1]}"), jobs)
                    if p is not None]
    if problems:
        for p in problems[:-1]:
            log.error("%s", p)
        _fail(f"{len(problems)} flight(s) without metrics, the last: {problems[-1]}; run again to resume")
    figures = {(label, seed): _drone_figures(out / label / f"seed{seed}") for label, seed, _ in jobs}

    print(f"{args.scenario}, mean MAE over the drones per seed (m):")
    print(f"{'variant':12s}" + "".join(f"{s:>8d}" for s in seeds)
          + "    mean   worst  max     vs first: diff +- se, lower on")
    base = variants[0][0]
    for label, _ in variants:
        means = np.array([np.mean(figures[label, s][0]) for s in seeds])
        worst = max(max(figures[label, s][0]) for s in seeds)
        largest = max(max(figures[label, s][1]) for s in seeds)
        diff = means - np.array([np.mean(figures[base, s][0]) for s in seeds])
        se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
        vs = "" if label == base else f"   {diff.mean():+.3f} +- {se:.3f}, {int((diff < 0).sum())} of {len(seeds)}"
        print(f"{label:12s}" + "".join(f"{m:8.3f}" for m in means)
              + f"   {means.mean():.3f}  {worst:.3f}  {largest:.2f}{vs}")


if __name__ == "__main__":
    main()
