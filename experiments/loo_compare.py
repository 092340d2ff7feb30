"""Per-fold comparison of ``jaxhybrid evaluate`` folders (their ``folds.csv``).

    python experiments/loo_compare.py MAIN [OTHER ...] [--method fusion]

Prints, for MAIN, on how many folds ``--method`` is at or below the best of theta0 / joint_prior /
the mean of the other demos / the joint pDMP alone (each fold's E_q, degrees), and for every OTHER
folder (the same evaluation with another setting: EM tolerance, GMM states) the largest and median
per-fold change of E_q of each method.
"""

from __future__ import annotations

import argparse
import collections
import csv
from pathlib import Path

import numpy as np

REFERENCES = ("theta0", "joint_prior", "mean_of_demos", "joint_pdmp")


def load(folder) -> dict:
    """method -> fold -> mean E_q over seeds (degrees)."""
    acc = collections.defaultdict(lambda: collections.defaultdict(list))
    with open(Path(folder) / "folds.csv") as fh:
        for r in csv.DictReader(fh):
            acc[r["method"]][r["fold"]].append(float(r["E_q_deg"]))
    return {m: {f: float(np.mean(v)) for f, v in folds.items()} for m, folds in acc.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("main")
    ap.add_argument("others", nargs="*")
    ap.add_argument("--method", default="fusion")
    a = ap.parse_args(argv)
    main_ = load(a.main)
    folds = list(main_[a.method])
    best = np.array([min(main_[m][f] for m in REFERENCES if m in main_) for f in folds])
    v = np.array([main_[a.method][f] for f in folds])
    print(f"{a.main}: {len(folds)} folds; {a.method} <= best reference on {int(np.sum(v <= best + 1e-6))}, "
          f"median E_q {np.median(v):.2f} deg")
    for other in a.others:
        o = load(other)
        for m in sorted(set(o) & set(main_)):
            if m in ("mean_of_demos",):
                continue
            d = np.array([abs(o[m][f] - main_[m][f]) for f in folds])
            print(f"{other}: {m}: largest |change of E_q| {d.max():.2f} deg, median {np.median(d):.2f}, "
                  f"median E_q {np.median([o[m][f] for f in folds]):.2f}")


if __name__ == "__main__":
    main()
