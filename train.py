"""Train psplat on a scene: `python train.py [group=option ...] [key=value ...]`, the same
command line as `psplat train ...` (psplat/cli.py: the config tree ships in psplat/conf).

Examples:
    python train.py                                   # embedded synthetic scene, 3DGS, torch rasterizer
    python train.py base=2dgs head.blend=label
    python train.py rasterizer=gsplat                 # CUDA machines
    python train.py -m experiment=blending            # an ablation sweep (Hydra multirun)
    python train.py --config-dir my_conf data=myroom  # my_conf/data/myroom.yaml beside psplat's groups

A bad scene, config value or output folder prints a short message and exits with status 2;
`--debug` or HYDRA_FULL_ERROR=1 shows the traceback.
"""

import sys

from psplat.cli import train_main

if __name__ == "__main__":
    sys.exit(train_main(prog="train.py"))
