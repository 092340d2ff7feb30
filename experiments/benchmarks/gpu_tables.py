"""Markdown tables from the JSON that bench_gpu.py writes (for docs/gpu.md).

    python experiments/benchmarks/gpu_tables.py experiments/benchmarks/results/gpu_results.json
"""

import json
import sys


def _fmt(x, spec):
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def main(path):
    res = json.load(open(path))
    sec = res["sections"]
    env = sec.get("env", {})
    print(f"Device: {env.get('nvidia_smi')}; jax {env.get('jax')} ({env.get('platform')}), {env.get('dtype')}\n")
    chk = sec.get("pallas_check")
    if chk and "rows" in chk:
        print("| robot | null space | feedback | steps x H | max dq (rad) | max dx (m) | pass |\n|---|---|---|---|---|---|---|")
        for r in chk["rows"]:
            print(f"| {r['robot']}{' (vmap %d goals)' % r['goals'] if r.get('vmapped') else ''} | {r['nullspace']} | "
                  f"{r['feedback']} | {r['steps']} x {r['H']} | {_fmt(r.get('max_dq', r.get('error', '')), '.2e')} | "
                  f"{_fmt(r.get('max_dx', ''), '.2e')} | {r['pass']} |")
        print()
    pik = sec.get("pallas_ik")
    if pik and "rows" in pik:
        print("| backend | goals x H | launch (lanes/warps) | compile s | pass ms | us/step | rollout-steps/s |\n"
              "|---|---|---|---|---|---|---|")
        for r in pik["rows"]:
            if "run_s" not in r:
                print(f"| {r['variant']} | {r.get('goals')} x {r['H']} | | | {r.get('error', r.get('skipped', ''))[:80]} | | |")
                continue
            launch = f"{r['block_lanes']}/{r['num_warps']}" if "block_lanes" in r else "-"
            print(f"| {r['variant']} | {r['goals']} x {r['H']} | {launch} | {r['compile_s']:.1f} | {r['run_s'] * 1e3:.2f} | "
                  f"{r['us_per_step']:.1f} | {r['rollout_steps_per_s']:.3g} |")
        print()
    for name in ("bench_ik_chain", "bench_ik_mjx"):
        s = sec.get(name)
        if not s:
            continue
        rows = [r for r in (s.get("result", {}).get("rows") or s.get("rows_printed") or []) if "variant" in r]  # not the env line
        print(f"{name} (rc={s.get('rc')}):\n\n| variant | H | compile s | run ms | us/step | ns/rollout-step |\n|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['variant']} | {r['H']} | {r['compile_s']:.2f} | {r['run_s'] * 1e3:.2f} | {r['us_per_step']:.2f} | "
                  f"{r['ns_per_rollout_step']:.2f} |")
        print()
    s = sec.get("hybrid")
    if s:
        rows = s.get("result", {}).get("rows") or s.get("rows_printed") or []
        print(f"hybrid (rc={s.get('rc')}):\n\n| backend | goals x (H+1) x updates | compile s | wall s (runs) | rollout-steps/s |\n"
              "|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['backend']} | {r['goals']} x {r['rollouts'] + 1} x {r['updates']} | {r['compile_s']:.1f} | "
                  f"{r['wall_s']:.3f} ({len(r.get('walls_s', [1]))}) | {r['rollout_steps_per_s']:.3g} |")
        print()


if __name__ == "__main__":
    main(sys.argv[1])
