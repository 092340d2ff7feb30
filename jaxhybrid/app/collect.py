"""``jaxhybrid collect FOLDER``: one table and one figure from a hydra multirun or a sweep folder.

    jaxhybrid collect multirun/2026-01-01_12-00-00_ab12cd34 [--metric final_cost] [--against optimizer.c] [--out DIR]

It reads

* a **multirun** folder: job subfolders holding ``.hydra/overrides.yaml`` (and ``config.yaml``) and
  the run command's ``metrics.json``, in either shape: the paper experiment's
  (``goals.goalK.{baseline,hybrid,gradient,cmaes}``) or the general pipeline's
  (``methods.<name>.*``, one value per goal); a job subfolder may itself be a sweep folder;
* a **sweep** folder (``jaxhybrid sweep``): ``results.json`` with one row per combination.

and writes ``summary.csv`` and ``summary.md`` (one row per job x goal x method: the settings that
vary, final cost, goal error, joint RMS, wall time; failed jobs listed with their ``error.txt`` or
``traceback.txt``) and ``summary_<metric>_vs_<setting>.png`` into ``--out`` (default: the folder).

Joint RMS is in degrees against the reference the job had: the teacher's ground truth for the
paper experiment (RMS over time of the joint-space distance, as its ``metrics.json`` stores it)
and the sweep on the COMAN teacher; the mean demonstrated joint trajectory otherwise (RMS over time
and joints). The ``reference`` column says which.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

from jaxhybrid._files import atomic_write

log = logging.getLogger("jaxhybrid.app.collect")

METRICS = ("final_cost", "goal_error_mm", "joint_rms_deg", "wall_s")
FIXED = ("job", "goal", "method", "reference", "final_cost", "goal_error_mm", "joint_rms_deg", "wall_s")


def _read_overrides(job: Path) -> dict:
    """``key=value`` overrides of a hydra job (``.hydra/overrides.yaml``), values as written."""
    path = job / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return {}
    import yaml

    out = {}
    for item in yaml.safe_load(path.read_text()) or []:
        key, _, value = str(item).partition("=")
        out[key.lstrip("+~")] = value
    return out


def _mean(v):
    """A scalar from a number, a list of numbers or a ``{"mean": ...}`` statistics dict."""
    if v is None:
        return math.nan
    if isinstance(v, dict):
        return float(v.get("mean", math.nan))
    if isinstance(v, (list, tuple)):
        return float(np.mean(v)) if len(v) else math.nan
    return float(v)


def _goal_text(goal) -> str:
    return "[" + ", ".join(f"{float(x):g}" for x in goal) + "]"


def rows_from_metrics(metrics: dict) -> list[dict]:
    """Table rows (goal, method, scores) of one run command's ``metrics.json``, either shape."""
    rows = []
    if "goals" in metrics and isinstance(metrics["goals"], dict):  # the paper experiment
        wall = metrics.get("total_wall_s", math.nan)
        for gname, gm in metrics["goals"].items():
            goal = _goal_text(gm.get("goal", [])) if gm.get("goal") else gname
            for method, mm in gm.items():
                if not isinstance(mm, dict):
                    continue
                cost = mm.get("final_cost", mm.get("cost"))
                rms = mm.get("joint_rms_to_teacher_rad")
                rows.append({"goal": goal, "method": method, "reference": "teacher", "final_cost": _mean(cost),
                             "goal_error_mm": _mean(mm.get("goal_error_mm")),
                             "joint_rms_deg": math.degrees(_mean(rms)) if rms is not None else math.nan,
                             "wall_s": float(wall)})
    elif "methods" in metrics:  # the general pipeline (adapt_goals)
        goals = metrics.get("goals") or []
        for method, mm in metrics["methods"].items():
            n = len(mm.get("goal_error_mm", []))
            for g in range(n):
                pick = lambda k: (mm.get(k) or [math.nan] * n)[g]  # noqa: E731
                rows.append({"goal": _goal_text(goals[g]) if g < len(goals) else f"goal{g}", "method": method,
                             "reference": "demo_mean", "final_cost": float(pick("cost")),
                             "goal_error_mm": float(pick("goal_error_mm")),
                             "joint_rms_deg": float(pick("joint_rms_to_demo_mean_deg")),
                             "wall_s": float(mm.get("wall_s_with_compile", math.nan))})
    return rows


def rows_from_sweep(results: dict) -> tuple[list[dict], list[str]]:
    """Rows of a sweep's ``results.json`` and the names of its swept settings (more than one value)."""
    axes = results.get("axes", {})
    names = {"c": "c", "sigma_eps": "sigma_eps", "gamma": "gamma", "d_floor": "d_floor", "seeds": "seed"}
    varying = [names[a] for a in names if len(axes.get(a, [])) > 1]
    timing = results.get("timing", {})
    per_combo = (timing.get("compile_s", 0.0) + timing.get("run_s", 0.0)) / max(1, len(results.get("rows", [])))
    rows = []
    for r in results.get("rows", []):
        row = {k: (_goal_text(r[k]) if k == "gamma" else r[k]) for k in varying}
        row.update({"goal": _goal_text(r["goal"]), "method": "hybrid", "reference": results.get("reference", ""),
                    "final_cost": r["final_cost"], "goal_error_mm": r["goal_error_mm"],
                    "joint_rms_deg": r["joint_rms_deg"], "wall_s": per_combo})
        rows.append(row)
    return rows, varying


def _failure(job: Path) -> str | None:
    for name in ("error.txt", "traceback.txt"):
        if (job / name).is_file():
            text = (job / name).read_text().strip()
            last = text.splitlines()[-1] if text else ""
            return f"{name}: {last}"
    return None


def _is_sweep(folder: Path) -> bool:
    path = folder / "results.json"
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()).get("format") == "jaxhybrid-sweep"
    except (OSError, ValueError):
        return False


def _job_number(job: Path) -> int | None:
    """``hydra.job.num`` of a job folder (folders may be named by number or by config hash)."""
    if job.name.isdigit():
        return int(job.name)
    path = job / ".hydra" / "hydra.yaml"
    try:
        import yaml

        num = (yaml.safe_load(path.read_text()) or {}).get("hydra", {}).get("job", {}).get("num")
        return int(num) if num is not None else None
    except (OSError, ValueError, TypeError, AttributeError, ImportError):
        return None
    except Exception:  # a YAML error in a damaged file: order it last
        return None


def _job_folders(folder: Path) -> list[Path]:
    jobs = [p for p in folder.iterdir() if p.is_dir() and (p / ".hydra").is_dir()]
    nums = {p: _job_number(p) for p in jobs}
    return sorted(jobs, key=lambda p: (nums[p] is None, nums[p] if nums[p] is not None else 0, p.name))


def collect(folder) -> tuple[list[dict], list[str], list[dict]]:
    """Read a multirun or sweep folder.

    Returns:
        ``(rows, settings, failed)``: one dict per job x goal x method (plus the settings that vary),
        the names of those settings, and ``{"job", "error"}`` per failed job.

    Raises:
        InvalidInputError: naming ``folder`` when it holds neither a sweep nor hydra job folders.
    """
    from jaxhybrid.errors import InvalidInputError

    folder = Path(folder)
    if not folder.is_dir():
        raise InvalidInputError("folder", f"{folder} is not a folder")
    if _is_sweep(folder):
        rows, varying = rows_from_sweep(json.loads((folder / "results.json").read_text()))
        for r in rows:
            r["job"] = folder.name
        return rows, varying, []
    jobs = _job_folders(folder)
    if not jobs:
        raise InvalidInputError("folder", f"{folder} holds neither a sweep (results.json) nor hydra job folders "
                                          "(subfolders with .hydra/)")
    overrides = {job: _read_overrides(job) for job in jobs}
    keys = sorted({k for o in overrides.values() for k in o})
    varying = [k for k in keys if len({o.get(k) for o in overrides.values()}) > 1]
    rows, failed, inner_varying = [], [], []
    for job in jobs:
        settings = {k: overrides[job].get(k, "") for k in varying}
        err = _failure(job)
        if _is_sweep(job):
            sub, sub_varying = rows_from_sweep(json.loads((job / "results.json").read_text()))
            inner_varying += [k for k in sub_varying if k not in inner_varying]
        elif (job / "metrics.json").is_file():
            sub = rows_from_metrics(json.loads((job / "metrics.json").read_text()))
        else:
            sub = []
        if err or not sub:
            failed.append({"job": job.name, **settings, "error": err or "no metrics.json (killed or still running?)"})
            continue
        for r in sub:
            rows.append({"job": job.name, **settings, **r})
    return rows, varying + [k for k in inner_varying if k not in varying], failed


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return f"{v:.4g}"
    return str(v)


def table_columns(settings: list[str]) -> list[str]:
    return ["job", *settings, *FIXED[1:]]


def to_csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({c: r.get(c, "") for c in columns})
    return buf.getvalue()


def to_markdown(rows: list[dict], columns: list[str], failed: list[dict], title: str) -> str:
    lines = [f"# {title}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    if failed:
        lines += ["", f"## Failed jobs ({len(failed)})", ""]
        lines += [f"- job {f['job']}: {f['error']}" for f in failed]
    return "\n".join(lines) + "\n"


def _as_number(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def figure(path: Path, rows: list[dict], metric: str, against: str) -> None:
    """``metric`` against the setting ``against``: one series per method (mean over the other settings,
    every job as a dot); a categorical axis when the setting is not numeric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = [r.get(against, "") for r in rows]
    numeric = all(_as_number(v) is not None for v in values)
    cats = sorted(set(map(str, values)), key=lambda s: (_as_number(s) is None, _as_number(s) or 0.0, s))
    xpos = (lambda v: float(v)) if numeric else (lambda v: float(cats.index(str(v))))
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for method in sorted({r["method"] for r in rows}):
        pts = [(xpos(r.get(against, "")), r[metric]) for r in rows if r["method"] == method
               and isinstance(r.get(metric), (int, float)) and math.isfinite(r[metric])]
        if not pts:
            continue
        x, y = np.asarray(pts).T
        dots = ax.scatter(x, y, s=14, alpha=0.5)
        ux = np.unique(x)
        ax.plot(ux, [np.mean(y[x == u]) for u in ux], "-o", color=dots.get_facecolor()[0][:3], label=method)
    if numeric and len({_as_number(v) for v in values}) > 2 and min(_as_number(v) for v in values) > 0:
        vals = sorted({_as_number(v) for v in values})
        if vals[-1] / vals[0] >= 20:
            ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(range(len(cats)), cats, rotation=20)
    ax.set_xlabel(against)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} against {against} (dots: jobs or combinations; line: mean)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """``jaxhybrid collect FOLDER [--metric M] [--against SETTING] [--out DIR]``; returns the exit code."""
    from jaxhybrid.errors import JaxHybridError

    parser = argparse.ArgumentParser(prog="jaxhybrid collect", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="a hydra multirun folder or a jaxhybrid sweep folder")
    parser.add_argument("--metric", default="final_cost", choices=METRICS, help="the figure's y axis")
    parser.add_argument("--against", default=None, help="the setting on the figure's x axis "
                                                        "(default: the first setting that varies)")
    parser.add_argument("--out", default=None, help="output folder (default: FOLDER)")
    args = parser.parse_args(argv)
    try:
        rows, settings, failed = collect(args.folder)
    except JaxHybridError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    against = args.against or (settings[0] if settings else "goal")
    if against not in settings + ["goal", "method", "job"]:
        # the full key of the command line names a sweep's axis too (optimizer.c -> c), and the short one
        # a multirun's setting (c -> optimizer.c)
        leaf = against.split(".")[-1]
        same = [n for n in settings if n.split(".")[-1] == leaf or (leaf == "seed" and n == "seeds")]
        if len(same) == 1:
            against = same[0]
    if against not in settings + ["goal", "method", "job"]:
        print(f"error: --against {against!r} is not a setting of this folder; settings that vary: "
              f"{', '.join(settings) or 'none'} (or goal, method, job)", file=sys.stderr)
        return 2
    out = Path(args.out or args.folder)
    out.mkdir(parents=True, exist_ok=True)
    columns = table_columns(settings)
    with atomic_write(out / "summary.csv") as tmp:
        tmp.write_text(to_csv(rows, columns))
    if failed:
        with atomic_write(out / "failed.csv") as tmp:
            tmp.write_text(to_csv(failed, ["job", *settings, "error"]))
    with atomic_write(out / "summary.md") as tmp:
        tmp.write_text(to_markdown(rows, columns, failed, f"Summary of {Path(args.folder).name}"))
    fig_path = out / f"summary_{args.metric}_vs_{against.replace('/', '_')}.png"
    if rows:
        figure(fig_path, rows, args.metric, against)
    print(f"{len(rows)} rows from {len({r['job'] for r in rows})} job(s), {len(failed)} failed; "
          f"written {out / 'summary.csv'}, {out / 'summary.md'}" + (f", {fig_path}" if rows else ""))
    return 0
