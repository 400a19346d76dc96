# @package _global_
# Rooms never tuned on (report them apart: psplat.tools.robustness --heldout 5,6,7,8,9).
# 5-7 since the first stop (room 6's training masks were read at the ninth); 8-9 since the tenth.
#   python train.py -m experiment=robustness_heldout [trainer=fast]
experiment_name: robustness_heldout
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      data.synthetic.seed: 5,6,7,8,9
      data.synthetic.noise_scale: 1,2
      seed: 0,1,2
