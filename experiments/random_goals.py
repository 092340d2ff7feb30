"""The hybrid against the theta = 0 baseline on many random reachable goals.

    python experiments/random_goals.py                 # 100 goals, hand-shake, paper settings
    python experiments/random_goals.py task=striking num_goals=20
"""

import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from jaxhybrid.paper.experiment import run_random_goals  # noqa: E402


@hydra.main(config_path="../configs", config_name="random_goals", version_base="1.3")
def main(cfg: DictConfig) -> float:
    cfg = OmegaConf.to_container(cfg, resolve=True)
    num, seed = int(cfg.pop("num_goals")), int(cfg.pop("goal_seed"))
    res = run_random_goals(cfg, HydraConfig.get().runtime.output_dir, num, seed, progress=lambda s: print(s, flush=True))
    return res["fraction_hybrid_better"]


if __name__ == "__main__":
    main()
