# @package _global_
# View-dependent highlights and per-frame exposure / white balance on the training frames (the
# held-out frames keep the nominal exposure), with and without SH colour and exposure compensation.
#   python train.py -m experiment=robustness_appearance [trainer=fast]
experiment_name: robustness_appearance
optimized_metric: test/psnr
data:
  synthetic:
    specular: 1.0
    exposure_std: 0.3
hydra:
  sweeper:
    params:
      appearance: none,gain    # gain: closed-form per-image gain from the views' overlap (affine: learned, slower)
      base.params.sh_degree: 0,3
      seed: 0,1,2
