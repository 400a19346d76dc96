# 2D Gaussian Splatting: oriented disks, ray-splat intersection (rasterizer's "2dgs" primitive);
# depth distortion + depth-normal consistency + sensor depth (weights in conf/loss).
name: 2dgs
params:               # the constructor call (Hydra _target_): base.params.<option>=...
  _target_: psplat.bases.gs2d.Gaussian2D
  normal_knn: 10      # neighbours for the PCA normals of the initial points
  init_opacity: 0.5
  init_scale: 1.0     # x mean distance to the 3 nearest points; disks need full size: flat, they leave holes at grazing views
  lr_means: 1.6e-4
  lr_scales: 5.0e-3
  lr_quats: 1.0e-3
  lr_opacities: 5.0e-2
  lr_colors: 1.0e-2
  sh_degree: ${oc.select:data.sh_degree,0}  # view-dependent colour: SH bands 1..sh_degree (0..3, bases/sh.py); data.sh_degree (3 in the real-data layouts) or 0
