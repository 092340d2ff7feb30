"""Compile time of the main command (``jaxhybrid run``, paper defaults), cold and on a warm cache.

    python experiments/benchmarks/bench_compile.py [--repeats 1] [--out experiments/benchmarks/results/compile_cpu.json]

Each measurement is a fresh process (``--child``), as a user's run is: the first with an empty
persistent compilation cache (cold), the next ones with the cache the first one filled (warm).
A child does what ``jaxhybrid run`` does before and around its computations, without running
the 250 updates: it switches on the cache like the command line (``cli.enable_compile_cache``),
fits the model (``experiment.prepare``: the EM fits, the teacher, the problems), then compiles
every function of ``experiment.stage_functions`` (baseline, one chunk of the search, gradient,
CMA-ES, the one evaluation call that also feeds the figures) with ``lower().compile()``.

Reported per stage: wall seconds, the process's CPU seconds (less sensitive to other jobs on a
shared machine) and the seconds JAX itself reports for tracing, lowering and XLA compilation
(``jax.monitoring``), plus the persistent cache's hits and misses. The JSON records the machine,
its load and the versions next to the numbers.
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
TARGETS = {"cold_total_compile_s": 30.0, "warm_total_compile_s": 5.0}


def child(cache: str) -> dict:
    sys.path.insert(0, str(REPO))
    import jax

    from jaxhybrid import cli
    from jaxhybrid.paper import experiment

    events: dict = {}

    def on_duration(name, secs, **kw):
        events[name] = events.get(name, 0.0) + secs

    def on_event(name, **kw):
        if "compilation_cache" in name:
            events[name] = events.get(name, 0) + 1

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    jax.monitoring.register_event_listener(on_event)
    cli.enable_compile_cache(cache)
    stages = {}

    def measure(name, fn):
        before = dict(events)
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        stages[name] = {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
                        **{k.rsplit("/", 1)[-1]: v - before.get(k, 0) for k, v in events.items()
                           if v != before.get(k, 0)}}
        return out

    cfg = experiment.merge(experiment.DEFAULTS, {})
    tmp = tempfile.mkdtemp(prefix="bench_compile_")
    st = measure("prepare (EM fits, teacher, problems)", lambda: experiment.prepare(cfg, tmp, progress=lambda s: None,
                                                                                   resume=False))
    from jaxhybrid.app.export_cache import compile_exported

    # as the command does: through the traced programs kept beside the cache (jax.export)
    for name, (fn, args) in experiment.stage_functions(st).items():
        measure(name, lambda: compile_exported(fn, args, name=name, key=experiment.program_key(st.cfg),
                                               folder=experiment.export_folder())[0])
    # the registry methods the command runs beside the paper's (the recommended fusion): compiled and run
    # over the goals in the evaluation stage (their run is well under a second)
    measure("registry methods (" + ", ".join(m for m in experiment.REGISTRY_METHODS if m in cfg["methods"]) + ")",
            lambda: experiment.registry_methods(st))
    total = {k: sum(s.get(k, 0.0) for s in stages.values()) for k in
             ("wall_s", "cpu_s", "backend_compile_duration", "jaxpr_trace_duration", "jaxpr_to_mlir_module_duration",
              "cache_hits", "cache_misses")}
    return {"stages": stages, "total": total}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--cache", default=None, help="cache folder (default: a fresh temporary one)")
    ap.add_argument("--repeats", type=int, default=1, help="warm runs after the cold one")
    ap.add_argument("--out", default=str(HERE / "results" / "compile_cpu.json"))
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.cache)))
        return 0
    cache = args.cache or tempfile.mkdtemp(prefix="jaxhybrid_cache_")
    runs = []
    for i in range(1 + args.repeats):
        load = os.getloadavg()
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, __file__, "--child", "--cache", cache], capture_output=True, text=True,
                             env=dict(os.environ, MPLBACKEND="Agg"))
        if res.returncode:
            print(res.stderr[-3000:], file=sys.stderr)
            return res.returncode
        out = json.loads(res.stdout.strip().splitlines()[-1])
        out.update(kind="cold" if i == 0 else "warm", process_wall_s=time.perf_counter() - t0, loadavg_before=load)
        runs.append(out)
        print(f"{out['kind']}: total {out['total']['wall_s']:.1f} s wall, {out['total']['cpu_s']:.1f} s CPU "
              f"(XLA {out['total']['backend_compile_duration']:.1f} s); load {load[0]:.1f}")
        for name, s in out["stages"].items():
            print(f"  {name:40s} {s['wall_s']:7.1f} s wall {s['cpu_s']:7.1f} s CPU")
    import jax

    warm = [r["total"]["wall_s"] for r in runs[1:]]
    result = {
        "what": "compile time of `jaxhybrid run` (paper defaults), fresh process each; cold = empty persistent cache",
        "targets": TARGETS,
        "cold_total_compile_s": runs[0]["total"]["wall_s"],
        "warm_total_compile_s": sorted(warm)[len(warm) // 2] if warm else None,
        "runs": runs,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "jax": jax.__version__, "device": str(jax.devices()[0])},
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
