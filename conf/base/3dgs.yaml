# 3D Gaussian Splatting (ellipsoids, EWA splatting). Registry name == file stem.
name: 3dgs
params:
  init_opacity: 0.5
  init_scale: 0.5     # x mean distance to the 3 nearest points (smaller = fewer fragments, faster CPU steps)
  lr_means: 1.6e-4   # x scene scale, decayed to trainer.means_lr_final_ratio over training
  lr_scales: 5.0e-3
  lr_quats: 1.0e-3
  lr_opacities: 5.0e-2
  lr_colors: 1.0e-2
# gsplat DefaultStrategy (clone / split / prune), with a cap on the Gaussian count.
densify:
  enabled: true
  max_gaussians: 40000
  refine_start_iter: 300
  refine_stop_iter: 1500
  refine_every: 100
  reset_every: 1000000   # no opacity reset in short CPU schedules
  grow_grad2d: 2.0e-4
  prune_opa: 0.005
