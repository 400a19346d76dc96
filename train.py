"""Train psplat on a scene: `python train.py [group=option ...] [key=value ...]`.

Examples:
    python train.py                                   # embedded synthetic scene, 3DGS, torch rasterizer
    python train.py base=2dgs head.blend=label
    python train.py rasterizer=gsplat                 # CUDA machines
    python train.py -m experiment=blending            # an ablation sweep (Hydra multirun)
"""

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float:
    from psplat.train.job import train

    metrics = train(cfg)
    # The value a Hydra sweeper would optimise.
    return float(metrics.get(cfg.get("optimized_metric", "test/psnr"), float("nan")))


if __name__ == "__main__":
    main()
