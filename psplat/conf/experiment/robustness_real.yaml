# @package _global_
# A small real RGB-D capture, reproduced by the generator: 20 frames along a ~0.3 m camera path
# (scene scale ~0.18), sensor depth with blob holes and a 3.5 m range.
#   python train.py experiment=robustness_real [trainer=fast]
experiment_name: robustness_real
optimized_metric: test/psnr
data:
  synthetic:
    num_frames: 20
    loops: 0.035
    pose_jitter_m: 0.005
    depth_hole_rate: 0.3
    depth_max_m: 3.5
  # The fix measured in docs/robustness.md (+6 dB held-out PSNR); false reproduces the underfit.
  init:
    fill_holes: true
hydra:
  sweeper:
    params:
      seed: 0,1,2
