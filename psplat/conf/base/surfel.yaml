# LI-GS-style Gaussian surfels: flattened 3D Gaussians (third scale pinned), normal = short axis,
# rendered by the 3DGS path; supervised by sensor depth and depth-normal consistency
# (weights loss.weights.depth / loss.weights.normal).
name: surfel
params:               # the constructor call (Hydra _target_): base.params.<option>=...
  _target_: psplat.bases.surfel.GaussianSurfel
  thickness: 1.0e-3   # the pinned third scale, metres
  normal_knn: 10      # neighbours for the PCA normals of the initial points
  # points (one surfel per point) | planar (one surfel per flat voxel, LI-GS-style: 25k -> 8.7k
  # initial surfels here, but at 800 steps it cost 4 dB PSNR and 10 PQ; see docs/bases.md)
  init: points
  planar:             # used by init=planar (psplat/bases/planar_init.py)
    voxel: 0.3        # metres
    flatness: 0.2     # max sqrt(λ_min/λ_mid) of a voxel's points
    min_points: 6
    spread: 1.5       # surfel σ / the points' in-plane std
  init_opacity: 0.5
  init_scale: 0.5     # x mean distance to the 3 nearest points (smaller = fewer fragments, faster CPU steps)
  lr_means: 1.6e-4
  lr_scales: 5.0e-3
  lr_quats: 1.0e-3
  lr_opacities: 5.0e-2
  lr_colors: 1.0e-2
  sh_degree: ${oc.select:data.sh_degree,0}  # view-dependent colour: SH bands 1..sh_degree (0..3, bases/sh.py); data.sh_degree (3 in the real-data layouts) or 0
