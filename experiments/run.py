"""Main command: the paper's experiment from the hydra config (``python experiments/run.py``).

Writes figures and ``metrics.json`` into hydra's output folder (``outputs/<task>/<date>``).
"""

import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from jaxhybrid.paper.experiment import run_experiment  # noqa: E402


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    out_dir = HydraConfig.get().runtime.output_dir
    metrics = run_experiment(OmegaConf.to_container(cfg, resolve=True), out_dir, progress=lambda s: print(s, flush=True))
    # the sweep objective: mean final/initial cost ratio over goals
    ratios = [g["hybrid"]["final_over_initial_cost"] for g in metrics["goals"].values()]
    return float(sum(ratios) / len(ratios))


if __name__ == "__main__":
    main()
