# @package _global_
# The paper's Table IV: global vs local cross attention, on 3DGS and 2DGS, with peak memory
# and step time (train/peak_mem_mb, train/step_ms in each run's metrics.json):
#   python train.py -m experiment=attention [trainer=fast] [hydra/launcher=parallel]
defaults:
  - override /head: panoptic
experiment_name: attention
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      base: 3dgs,2dgs
      head.attention: global,local
