"""Runtime and compile time of this checkout against a reference commit, measured in the same session.

    python experiments/benchmarks/bench_vs_ref.py --ref 6bd4203 [--rounds 2] [--out results/vs_ref_cpu.json]

The reference is checked out with ``git worktree`` into a temporary folder; each benchmark script is
run from both trees (its own copy, so each imports its own ``jaxhybrid``) in alternating order, A B
A B..., so that load from other jobs on a shared machine hits both about equally. Reported per
measurement: the median over rounds of each tree's figure and the ratio new / reference.

Measured:
* ``bench_ik.py`` (COMAN, 700 steps, batch-last chain backend): compile seconds and ns per
  rollout-step at H = 32 and 1024;
* ``bench_hybrid.py`` (COMAN, H = 32, 10 updates, chain backend): compile seconds and the median
  wall time of one search call for 1 and 8 goals.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


def _run(tree: Path, script: str, args: list[str]) -> dict:
    out = Path(tempfile.mkstemp(suffix=".json")[1])
    env = dict(os.environ, PYTHONPATH=str(tree), JAX_COMPILATION_CACHE_DIR="", MPLBACKEND="Agg")
    cmd = [sys.executable, str(tree / "experiments" / "benchmarks" / script), *args, "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    if res.returncode:
        raise RuntimeError(f"{script} in {tree} failed:\n{res.stderr[-3000:]}")
    data = json.loads(out.read_text())
    out.unlink()
    return data


def _ik_figures(data: dict) -> dict:
    out = {}
    for row in data["rows"]:
        if row.get("variant") == "chain/batch-last":
            out[f"ik H={row['H']} ns/rollout-step"] = row["ns_per_rollout_step"]
            out[f"ik H={row['H']} compile s"] = row["compile_s"]
    return out


def _hybrid_figures(data: dict) -> dict:
    out = {}
    for row in data["rows"]:
        out[f"hybrid {row['goals']} goals wall s"] = row["wall_s"]
        out[f"hybrid {row['goals']} goals compile s"] = row["compile_s"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="git commit of the reference")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(HERE / "results" / "vs_ref_cpu.json"))
    args = ap.parse_args()
    ref_dir = Path(tempfile.mkdtemp(prefix="jaxhybrid_ref_")) / "ref"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(ref_dir), args.ref], check=True,
                   capture_output=True)
    trees = {"new": REPO, "ref": ref_dir}
    figures: dict = {"new": [], "ref": []}
    try:
        for r in range(args.rounds):
            order = ("ref", "new") if r % 2 == 0 else ("new", "ref")
            for name in order:
                t0 = time.perf_counter()
                fig = {}
                fig.update(_ik_figures(_run(trees[name], "bench_ik.py", ["--H", "32", "1024", "--backend", "chain",
                                                                         "--variants", "batch-last", "--runs", "5"])))
                fig.update(_hybrid_figures(_run(trees[name], "bench_hybrid.py", ["--goals", "1", "8", "--updates", "10",
                                                                                  "--repeats", "3"])))
                figures[name].append(fig)
                print(f"round {r} {name}: {time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.1f}", flush=True)
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(ref_dir)], capture_output=True)
    import numpy as np
    import jax

    table = {}
    for key in figures["new"][0]:
        new = float(np.median([f[key] for f in figures["new"]]))
        ref = float(np.median([f[key] for f in figures["ref"]]))
        table[key] = {"new": new, "ref": ref, "ratio": new / ref if ref else None}
        print(f"{key:36s} ref {ref:10.3f}  new {new:10.3f}  ratio {new / ref:5.2f}")
    result = {"what": "this checkout vs a reference commit, alternating runs in one session", "ref": args.ref,
              "table": table, "rounds": figures,
              "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "jax": jax.__version__,
                          "device": str(jax.devices()[0]), "dtype": "float32"},
              "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
