# @package _global_
# One kind of noise at a time, at 2x its default (the rest at 1x): which failure costs what.
#   python train.py -m experiment=robustness_kinds [trainer=fast]
experiment_name: robustness_kinds
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      data.synthetic.seed: 0,1,2,3,4
      data.synthetic.noise_kind: boundary,flip,miss,merge,depth
      data.synthetic.noise_scale: 2
      seed: 0,1,2
