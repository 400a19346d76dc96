# 3D Gaussian Splatting (ellipsoids, EWA splatting). Registry name == file stem.
name: 3dgs
params:               # the constructor call (Hydra _target_): base.params.<option>=...
  _target_: psplat.bases.gs3d.Gaussian3D
  init_opacity: 0.5
  init_scale: 0.5     # x mean distance to the 3 nearest points (smaller = fewer fragments, faster CPU steps)
  lr_means: 1.6e-4   # x scene scale, decayed to trainer.means_lr_final_ratio over training
  lr_scales: 5.0e-3
  lr_quats: 1.0e-3
  lr_opacities: 5.0e-2
  lr_colors: 1.0e-2
  sh_degree: ${oc.select:data.sh_degree,0}  # view-dependent colour: SH bands 1..sh_degree (0..3, bases/sh.py); data.sh_degree (3 in the real-data layouts) or 0
