# @package _global_
# The room x noise ladder (docs/robustness.md): rooms (data.synthetic.seed: layout, colours,
# camera path and masks) x pseudo-mask + depth noise (0, 1, 2, 3 x the default rates) x model seeds.
#   python train.py -m experiment=robustness [trainer=fast] [hydra/launcher=parallel]
#   python -m psplat.tools.robustness multirun/<date>/<time> --heldout 5,6,7,8,9 --png ladder.png --per-class
# Rooms 5-9 (experiment=robustness_heldout) are never used for tuning.
experiment_name: robustness
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      data.synthetic.seed: 0,1,2,3,4
      data.synthetic.noise_scale: 0,1,2,3
      seed: 0,1,2
