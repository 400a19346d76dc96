# The paper's heads: semantic (label or feature blending) and query-guided instances.
# Each option is listed once, here (head.blend=feature, head.attention=global, ... on the command
# line); `parts` names the two heads' factories (Hydra _target_s, psplat/heads/panoptic.py), which
# read these options and conf/loss (the matching cost's weights, the boundary pixel weights).
name: panoptic
parts:
  semantic:
    _target_: psplat.heads.panoptic.semantic_head
  instance:
    _target_: psplat.heads.panoptic.instance_head
blend: label            # label (LB, the paper's) | feature (FB, the ablation)
attention: local        # local (view frustum only) | global (all Gaussians)
num_queries: auto       # auto: 1.2 x the instances estimated from the pseudo masks (docs/data.md) | an integer
semantic_dim: 16
semantic_hidden: 64
instance_dim: 32
temperature: 0.1        # softmax over queries of A/τ; see docs/instance_temperature.md
query_init: masks       # masks (k-means of back-projected pseudo-mask centres) | points (FPS over the Gaussians); docs/instance_queries.md
query_sigma: null       # initial query σ in metres; null = 0.75 x (scene volume / N)^(1/3)
query_max_sigma_ratio: null  # bound on each query σ axis, x its initial σ; null = unbounded (as in the paper); docs/instance_queries.md
class_prior_power: 0.1  # predicted class = argmax(log p - this x log(pseudo-mask class share)): thin / small classes keep their pixels under noisy masks; 0 = plain argmax (psplat/heads/class_prior.py, docs/robustness.md)
label_filter_px: 6      # predicted class / object probabilities guided-filtered by the RGB render (radius, px): boundaries snap to the image's edges; null = off (psplat/heads/label_filter.py, docs/robustness.md)
label_filter_eps: 1.0e-4  # the filter's ridge weight (colour units^2): smaller follows colour edges more closely
semantic_feature_lr: 5.0e-3
semantic_lr: 1.0e-3
instance_feature_lr: 5.0e-3
query_lr: 5.0e-3
